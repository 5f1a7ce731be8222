"""Fast stress suite for the env: property-based scenes and adversarial actions.

Every step gives finite float32 observations inside the space, a finite reward
inside its documented bounds, and consistent termination flags — for random,
saturated and adversarial (bang-bang, growing-mode) actions, in both dynamics.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

gym = pytest.importorskip("gymnasium")

import eelenv  # noqa: E402,F401 - registers GardenEel-v1
from eelenv.scene import Scene  # noqa: E402

FIELDS = {
    "drag": st.one_of(st.floats(0, 1e4), st.just(-1.0), st.just(math.nan)),
    "flow_amplitude": st.one_of(st.floats(0, 0.5), st.just(0.9), st.just(-0.1)),
    "actuators": st.one_of(st.integers(1, 8), st.just(0), st.just(2.5)),
    "sensors": st.one_of(st.integers(1, 16), st.just(-3)),
    "dt": st.one_of(st.floats(1e-4, 0.05), st.just(0.0), st.just(math.inf)),
    "horizon": st.one_of(st.integers(1, 500), st.just(0)),
    "max_deviation": st.one_of(st.floats(0.1, 2.0), st.just(0.0)),
    "sense": st.sampled_from(["angle", "curvature", "both", "smell"]),
    "dynamics": st.sampled_from(["linear", "nonlinear", "quantum"]),
}


@settings(max_examples=80, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(FIELDS)), st.none(), max_size=4).flatmap(
    lambda keys: st.fixed_dictionaries({k: FIELDS[k] for k in keys})))
def test_scene_validation_names_the_field(kwargs):
    try:
        sc = Scene(**kwargs)
    except ValueError as e:
        assert any(k in str(e) for k in kwargs), (kwargs, str(e))
        return
    for k, v in kwargs.items():
        got = getattr(sc, k)
        assert got == v or (isinstance(v, float) and got == pytest.approx(v))


def _check_step(env, obs, r, term, trunc, info):
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert np.all(np.isfinite(obs))
    assert math.isfinite(r) and 0.0 <= r <= 1.0
    task = env.unwrapped.task
    C = env.unwrapped.scene.reward_clip
    if term:
        assert r == 0.0 and info["deviation"] > env.unwrapped.scene.max_deviation
    else:
        # r = 1 − min(c/c_ref, C)/C while held (docs/model.md §4), c = c_M + c_θ.
        assert info["cost"] == pytest.approx(info["cost_actuation"] + info["cost_angle"],
                                             rel=1e-6)
        assert r == pytest.approx(1.0 - min(info["cost"] / task.cost_ref, C) / C, abs=1e-6)
    assert not (term and trunc)
    for k in ("cost", "cost_actuation", "cost_angle", "head_angle", "drag_force",
              "deviation", "flow_speed"):
        assert math.isfinite(info[k]), k


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), style=st.sampled_from(
    ["random", "saturated", "huge", "bang-bang", "zero"]))
def test_adversarial_actions_stay_finite(dynamics, seed, style):
    env = gym.make("GardenEel-v1", dynamics=dynamics, horizon=120)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    k = env.action_space.shape[0]
    for t in range(120):
        if style == "random":
            a = rng.uniform(-1, 1, k)
        elif style == "saturated":
            a = np.sign(rng.standard_normal(k))
        elif style == "huge":
            a = rng.standard_normal(k) * 1e12  # clipped to the box
        elif style == "bang-bang":
            a = np.full(k, 1.0 if (t // 5) % 2 else -1.0)
        else:
            a = np.zeros(k)
        obs, r, term, trunc, info = env.step(a.astype(np.float32))
        _check_step(env, obs, r, term, trunc, info)
        if term or trunc:
            obs, _ = env.reset()
    env.close()


def test_growing_mode_drive_terminates_cleanly():
    """Push along the unstable direction every step: the posture is lost, visibly."""
    env = gym.make("GardenEel-v1", flow_amplitude=0.0)
    obs, _ = env.reset(seed=0)
    for _ in range(400):
        obs, r, term, trunc, info = env.step(np.ones(4, dtype=np.float32))
        _check_step(env, obs, r, term, trunc, info)
        if term:
            assert info["deviation"] > env.unwrapped.scene.max_deviation
            break
    assert term


def test_float32_observations_have_no_subnormals_or_overflow():
    env = gym.make("GardenEel-v1")
    env.action_space.seed(1)  # reproducible: a failure names the actions that caused it
    obs, _ = env.reset(seed=1)
    tiny = np.finfo(np.float32).tiny
    for _ in range(200):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        nz = obs[obs != 0]
        assert np.all(np.abs(nz) >= tiny) and np.all(np.abs(obs) <= 10.0)
        if term or trunc:
            obs, _ = env.reset()
