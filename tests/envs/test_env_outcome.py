"""The step's outcome (reward, cost parts, termination) against references written
from the equations, and the envs' refusal of bad input before anything changes."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

from eelenv.dynamics.outcome import StepOutcome, cost_rate_of_return
from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.envs.vector import GardenEelVectorEnv
from eelenv.posture import spectral

QUIET = {"flow_amplitude": 0.0, "init_amplitude": 0.0}


def _cost_from_the_shape(env, a):
    """c = ∫(M² + εu²) + w(θ(1) − θ*)² written from the definitions: M = M₀ + δM with
    δM = scale Σ aᵢ exp(−(σ − cᵢ)²/2w²), u = M'' (differentiated by the Chebyshev
    matrix of the storage grid, not the env's read-out), θ(1) from the state."""
    sc, base = env.scene, env.task.base
    s = base.sigma
    m = s.size - 1
    c = (np.arange(sc.actuators) + 0.5) / sc.actuators
    bumps = np.exp(-0.5 * ((s[:, None] - c[None, :]) / sc.actuator_width) ** 2)
    dM = sc.actuator_scale * bumps @ np.clip(a, -1, 1)
    D = spectral.differentiation_matrix(m)
    du = D @ (D @ dM)
    w = spectral.quadrature_weights(m)
    M = base.moment + dM
    u = base.control + du
    act = float(w @ (M * M + sc.eps * u * u))
    head = base.theta[-1] + env.dtheta[-1]
    return act, sc.angle_weight * (head - sc.target_angle) ** 2, head


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
def test_reward_and_costs_away_from_the_base_match_the_definition(dynamics):
    env = GardenEelEnv(dynamics=dynamics, flow_amplitude=0.05, init_amplitude=0.1)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    C = env.scene.reward_clip
    c_ref = env.task.cost_ref
    # small actions, then one beyond [−1, 1] (the env clips it; so does the reference)
    for a in [*rng.uniform(-0.05, 0.05, (4, 4)), np.array([0.02, -1.7, 0.03, 1.2])]:
        _, r, term, _, info = env.step(a)
        act, ang, head = _cost_from_the_shape(env, a)
        assert info["cost_actuation"] == pytest.approx(act, rel=1e-9)
        assert info["cost_angle"] == pytest.approx(ang, rel=1e-8, abs=1e-12)
        assert info["head_angle"] == pytest.approx(head, abs=1e-12)
        want = 0.0 if term else 1.0 - min((act + ang) / c_ref, C) / C
        assert r == pytest.approx(want, abs=1e-12)
        assert ang > 1e-6  # away from the base: the angle term counts


def test_termination_fires_exactly_beyond_the_held_range():
    out = StepOutcome(cost_moment0=1.0, head0=0.0, angle_weight=1.0, cost_ref=1.0,
                      reward_clip=10.0, max_deviation=0.5)
    dev = np.array([0.5, np.nextafter(0.5, 1.0), 0.49, np.nan, np.inf])
    *_, held, reward = out(np.zeros(5), np.zeros(5), np.zeros(5), dev, np)
    assert held.tolist() == [True, False, True, False, False]
    np.testing.assert_array_equal(reward, [0.9, 0.0, 0.9, 0.0, 0.0])
    # the env terminates on exactly that rule, including just past the limit
    env = gym.make("GardenEel-v1", flow_amplitude=0.0)
    seen = []
    for seed in range(6):
        env.reset(seed=seed)
        for _ in range(400):
            *_, term, trunc, info = env.step(np.zeros(4, np.float32))
            seen.append((info["deviation"], term))
            if term or trunc:
                break
    devs = np.array([d for d, _ in seen])
    terms = np.array([t for _, t in seen])
    np.testing.assert_array_equal(terms, devs > 0.5)
    assert ((devs > 0.5) & (devs < 0.55)).any()  # a threshold moved by 10 % is caught


@pytest.mark.parametrize("name", ["default", "forward"])
def test_the_return_gives_the_scored_cost_rate(name, named_scene, task_of):
    """ĉ = C(1 − R/H) equals the mean over the horizon of min(c/c_ref, C), with C
    for every step from the loss on (written out per step here)."""
    scene = named_scene(name)
    env = GardenEelEnv(scene=scene)
    env.reset(seed=1)
    sc, c_ref = env.scene, task_of(scene).cost_ref
    R, charged = 0.0, []
    for _ in range(sc.horizon):
        _, r, term, trunc, info = env.step(np.zeros(4))
        R += r
        if term:
            charged += [sc.reward_clip] * (sc.horizon - len(charged))
            break
        charged.append(min(info["cost"] / c_ref, sc.reward_clip))
    assert len(charged) == sc.horizon
    assert cost_rate_of_return(R, sc.horizon, sc.reward_clip) == pytest.approx(
        np.mean(charged), rel=1e-12)


@pytest.mark.parametrize("make", [lambda: GardenEelEnv(),
                                  lambda: GardenEelVectorEnv(num_envs=2)])
def test_step_before_reset_is_refused(make):
    env = make()
    shape = (4,) if isinstance(env, GardenEelEnv) else (2, 4)
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(np.zeros(shape))


@pytest.mark.parametrize("seed", [2**64, -1, 5.0, True, "3"])
def test_bad_seeds_are_refused_before_anything_changes(seed):
    env = GardenEelEnv()
    first, _ = env.reset(seed=7)
    env.step(np.zeros(4))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)
    # nothing was reseeded: the next episode is the one that would have come
    nxt, _ = env.reset()
    ref = GardenEelEnv()
    ref.reset(seed=7)
    np.testing.assert_array_equal(nxt, ref.reset()[0])
    venv = GardenEelVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=seed)


def test_batched_seeds_are_checked_copy_by_copy():
    venv = GardenEelVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match=r"seed\[2\]"):
        venv.reset(seed=[1, 2, 3.0])
    with pytest.raises(ValueError, match="seed \\+ num_envs"):
        venv.reset(seed=2**64 - 2)


def test_a_used_batched_env_follows_a_new_seed():
    venv = GardenEelVectorEnv(num_envs=2)
    venv.reset(seed=1)
    for _ in range(3):
        venv.step(np.zeros((2, 4)))
    obs, _ = venv.reset(seed=11)
    fresh, _ = GardenEelVectorEnv(num_envs=2).reset(seed=11)
    np.testing.assert_array_equal(obs, fresh)
    other, _ = GardenEelVectorEnv(num_envs=2).reset(seed=1)
    assert not np.array_equal(obs, other)


def test_complex_actions_are_refused_by_both_envs():
    env, venv = GardenEelEnv(), GardenEelVectorEnv(num_envs=2)
    env.reset(seed=0)
    venv.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning either
        with pytest.raises(ValueError, match="real"):
            env.step(np.zeros(4, complex))
        with pytest.raises(ValueError, match="real"):
            venv.step(np.zeros((2, 4), complex))
    # integer actions are real numbers: accepted, as floats
    assert math.isfinite(env.step(np.zeros(4, int))[1])


@pytest.mark.parametrize("flow", [1e10, -1.5, 10.5])
def test_reset_flow_option_is_bounded(flow):
    for env in (GardenEelEnv(), GardenEelVectorEnv(num_envs=2)):
        with pytest.raises(ValueError, match=r"options\['flow'\]"):
            env.reset(seed=0, options={"flow": flow})


@pytest.mark.parametrize("field,value", [("actuator_scale", 1e200), ("reward_clip", 1e306),
                                         ("angle_weight", 1e300)])
def test_scene_bounds_keep_the_outcome_finite(field, value):
    with pytest.raises(ValueError, match=field):
        GardenEelEnv(**{field: value})


def test_largest_allowed_fields_give_finite_rewards_in_both_envs():
    kw = {"actuator_scale": 1e4, "reward_clip": 1e6, "angle_weight": 1e8}
    env, venv = GardenEelEnv(**kw), GardenEelVectorEnv(num_envs=2, **kw)
    env.reset(seed=0)
    venv.reset(seed=0)
    a = np.ones(4)
    _, r, *_ = env.step(a)
    _, rv, *_ = venv.step(np.tile(a, (2, 1)))
    assert 0.0 <= r <= 1.0 and np.all((rv >= 0.0) & (rv <= 1.0))
    assert r == rv[0]


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
def test_a_non_finite_state_reports_the_same_in_both_envs(dynamics):
    """A diverged state: terminated, reward 0, finite observation, and the same info
    (cost parts and head angle reported as 0 where non-finite) in both envs."""
    kw = {"dynamics": dynamics, "max_deviation": 10.0}
    env, venv = GardenEelEnv(**kw), GardenEelVectorEnv(num_envs=1, **kw)
    big = np.full(env.task.n, 1e300)
    env.reset(seed=0, options={"dtheta": big})
    venv.reset(seed=0, options={"dtheta": big})
    obs, r, term, _, info = env.step(np.zeros(4))
    vobs, vr, vterm, _, vinfo = venv.step(np.zeros((1, 4)))
    assert term and vterm[0] and r == 0.0 and vr[0] == 0.0
    assert np.isfinite(obs).all() and np.isfinite(vobs).all()
    for k in ("cost", "cost_actuation", "cost_angle", "head_angle"):
        assert math.isfinite(info[k]) and info[k] == vinfo[k][0], k
