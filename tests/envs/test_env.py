"""GardenEel-v1 (single): conformance, known answers at the base posture, episode ends."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from eelenv.envs import register_envs
from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.scene import BasePosture

register_envs()
ROOT = Path(__file__).resolve().parents[2]
QUIET = {"flow_amplitude": 0.0, "init_amplitude": 0.0}


def rollout(env, seed, steps, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards, ends = [], []
    for i in range(steps):
        obs, r, term, trunc, info = env.step(actions[i])
        out.append(obs)
        rewards.append(r)
        ends.append((term, trunc))
        if term or trunc:
            out.append(env.reset()[0])
    return np.array(out), np.array(rewards), ends


def test_registration_is_idempotent_and_string_id_works():
    register_envs()
    register_envs()
    env = gym.make("GardenEel-v1")
    assert isinstance(env.unwrapped, GardenEelEnv)
    code = ("import gymnasium as gym\nenv = gym.make('eelenv:GardenEel-v1')\n"
            "print(type(env.unwrapped).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "GardenEelEnv"


@pytest.mark.parametrize("kwargs", [{}, {"dynamics": "nonlinear"},
                                    {"base": "passive", "sense": "angle"}])
def test_gymnasium_and_sb3_check_env(kwargs):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("GardenEel-v1", **kwargs)
    check_env(env.unwrapped, skip_render_check=True)
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(GardenEelEnv(**kwargs), warn=True)


def test_spaces():
    env = gym.make("GardenEel-v1")
    a, o = env.action_space, env.observation_space
    assert a.dtype == np.float32 and o.dtype == np.float32
    assert a.shape == (4,) and np.all(a.low == -1) and np.all(a.high == 1)
    assert o.shape == (17,) and np.isfinite(o.low).all() and np.isfinite(o.high).all()
    assert gym.make("GardenEel-v1", sense="angle", sensors=5).observation_space.shape == (6,)


def test_same_seed_gives_bitwise_identical_trajectories():
    acts = np.random.default_rng(0).uniform(-0.05, 0.05, (300, 4)).astype(np.float32)
    o1, r1, e1 = rollout(gym.make("GardenEel-v1"), 7, 300, acts)
    o2, r2, e2 = rollout(gym.make("GardenEel-v1"), 7, 300, acts)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and e1 == e2
    o3, _, _ = rollout(gym.make("GardenEel-v1"), 8, 300, acts)
    assert not np.array_equal(o1[:10], o3[:10])
    n1, rn1, _ = rollout(gym.make("GardenEel-v1", dynamics="nonlinear"), 3, 100, acts)
    n2, rn2, _ = rollout(gym.make("GardenEel-v1", dynamics="nonlinear"), 3, 100, acts)
    assert np.array_equal(n1, n2) and np.array_equal(rn1, rn2)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(bad):
    env = gym.make("GardenEel-v1")
    env.reset(seed=0)
    a = np.zeros(4, np.float32)
    a[2] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, np.float32))


def test_actions_are_clipped():
    e1, e2 = GardenEelEnv(), GardenEelEnv()
    e1.reset(seed=1)
    e2.reset(seed=1)
    big = np.array([5.0, -3.0, 0.5, 1.0], np.float32)
    assert np.array_equal(e1.step(big)[0], e2.step(np.clip(big, -1, 1))[0])


def test_base_posture_known_answers():
    """At the base (no perturbation, no flow, zero action) the cost rate is the
    optimal posture's J = ∫(M² + εu²) (α = ∞, θ(1) = θ*), its own reference rate, so
    the reward is 1 − 1/C (C = reward_clip = 10), the head angle is π and the drag
    force is Λ_D ∫sin²θ₀ of the base."""
    env = GardenEelEnv(**QUIET)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    base = env.task.base
    # 1.1e-5 measured: the env's n = 16 quadrature of the base stored at n = 64.
    assert info["cost_actuation"] == pytest.approx(base.params["cost"], rel=5e-5)
    assert info["cost_angle"] == pytest.approx(0.0, abs=1e-8)
    assert r == pytest.approx(1.0 - 1.0 / 10.0, abs=1e-12)
    assert info["head_angle"] == pytest.approx(math.pi, abs=1e-10)  # 1.2e-14 measured
    from eelenv.posture import spectral

    w = spectral.quadrature_weights(base.sigma.size - 1)
    assert info["drag_force"] == pytest.approx(300.0 * w @ np.sin(base.theta) ** 2,
                                               rel=3e-7)  # 3.5e-8 measured
    assert info["deviation"] == 0.0 and not term and not trunc
    assert np.all(obs == 0.0)


def test_truncated_at_horizon_on_a_stable_base():
    env = gym.make("GardenEel-v1", base="passive", horizon=50, flow_amplitude=0.02)
    env.reset(seed=0)
    for i in range(50):
        _, r, term, trunc, info = env.step(np.zeros(4, np.float32))
        assert not term
        assert trunc == (i == 49)
        # r = 1 − min(c/c_ref, C)/C with C = 10
        assert r == pytest.approx(1.0 - min(info["cost"] / env.unwrapped.task.cost_ref,
                                            10.0) / 10.0, abs=1e-12)
        assert 0.0 < r <= 1.0


def test_terminated_when_the_unstable_default_posture_is_lost():
    """The default (optimal reclining) base is linearly unstable: without control
    the posture is lost; the step that loses it earns nothing (reward 0), every
    step before it earned a positive reward."""
    env = gym.make("GardenEel-v1", flow_amplitude=0.0)
    env.reset(seed=0)
    rewards = []
    for _ in range(400):
        _, r, term, trunc, info = env.step(np.zeros(4, np.float32))
        rewards.append(r)
        if term:
            break
    assert term and not trunc and info["deviation"] > 0.5
    assert rewards[-1] == 0.0 and all(r > 0.0 for r in rewards[:-1])


def test_growth_at_the_leading_eigenvalue_of_the_default_base():
    """Zero action, no flow: the env's deviation grows at Re λ₁ of posture.stability
    for the shipped default base (the verdict is the spectrum's: unstable)."""
    from eelenv.posture.model import Load
    from eelenv.posture.stability import spectrum_of

    env = GardenEelEnv(flow_amplitude=0.0, max_deviation=5.0)
    base: BasePosture = env.task.base
    from eelenv.posture import spectral

    m = base.sigma.size - 1
    spec = spectrum_of(lambda s: spectral.interpolate(base.theta, s), Load(drag=300.0),
                       n=48, max_n=96, rtol=1e-6, modes=False)
    assert spec.success
    lam = spec.leading
    x0 = 1e-4 * np.sin(0.5 * np.pi * spectral.nodes(env.task.n)[1:])
    env.reset(seed=0, options={"dtheta": x0, "flow": 0.0})
    norms = []
    for _ in range(80):
        env.step(np.zeros(4, np.float32))
        norms.append(np.linalg.norm(env.dtheta))
    rate = math.log(norms[79] / norms[39]) / (40 * env.scene.dt)
    assert lam.real > 0 and m > 0
    assert rate == pytest.approx(lam.real, rel=2e-5)  # 2.7e-6 measured


def test_rgb_render_and_nothing_rendered_without_mode():
    """Frames show the state: the eel (tab:brown) over the base posture's ghost (0.75
    grey), which a perturbation uncovers; equal states give equal frames."""
    env = gym.make("GardenEel-v1")
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None  # no render mode: nothing is drawn
    pytest.importorskip("matplotlib")
    frames = []
    for dtheta in (0.0, 0.0, 0.4):
        env = gym.make("GardenEel-v1", render_mode="rgb_array", **QUIET)
        n = env.unwrapped.task.n
        env.reset(seed=0, options={"dtheta": np.full(n, dtheta), "flow": 0.0})
        frames.append(env.render())
        env.close()
    base, again, bent = frames
    assert base.dtype == np.uint8 and base.shape == (280, 480, 3)
    np.testing.assert_array_equal(base, again)

    def count(frame, rgb):
        return int((np.abs(frame.astype(int) - rgb).max(axis=2) <= 8).sum())

    brown, grey = (140, 86, 75), (191, 191, 191)
    assert count(base, brown) > 500 and count(bent, brown) > 500
    # At the base the eel covers its ghost but for the rim of the wider ghost line and
    # the legend's sample (584 grey pixels); bent by 0.4 rad, the ghost shows (1962).
    assert count(bent, grey) > 2 * count(base, grey) > 0


def test_invalid_arguments_raise_value_error_naming_the_field():
    with pytest.raises(ValueError, match="drag"):
        gym.make("GardenEel-v1", drag=-5.0)
    with pytest.raises(ValueError, match="wobble"):
        gym.make("GardenEel-v1", wobble=1)
    with pytest.raises(ValueError, match="render_mode"):
        GardenEelEnv(render_mode="ansi")


def test_random_steps_stay_finite():
    env = gym.make("GardenEel-v1", dynamics="nonlinear")
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and math.isfinite(r)
        assert all(math.isfinite(v) for v in info.values())
        if term or trunc:
            env.reset()


@pytest.mark.slow
def test_a_million_random_steps_stay_finite():
    env = gym.make("GardenEel-v1")
    env.action_space.seed(1)
    env.reset(seed=1)
    acts = np.random.default_rng(1).uniform(-1, 1, (4096, 4)).astype(np.float32)
    bad = 0
    for i in range(1_000_000):
        obs, r, term, trunc, info = env.step(acts[i % 4096])
        bad += (not np.isfinite(obs).all()) or (not math.isfinite(r))
        if term or trunc:
            env.reset()
    assert bad == 0


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
def test_a_copied_env_continues_like_the_original(dynamics):
    """deepcopy and pickle: the step's buffer views are rebuilt, not cut loose."""
    import copy
    import pickle

    env = GardenEelEnv(dynamics=dynamics)
    env.reset(seed=4)
    acts = np.random.default_rng(2).uniform(-0.2, 0.2, (60, 4)).astype(np.float32)
    for a in acts[:10]:
        env.step(a)
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    runs = []
    for e in [env, *copies]:
        out = []
        for a in acts[10:]:
            obs, r, term, trunc, _ = e.step(a)
            out.append(np.append(obs, r))
            if term or trunc:
                out.append(np.append(e.reset()[0], 0.0))
        runs.append(np.array(out))
    assert len(runs[0]) > 50  # episodes ended and restarted in the comparison
    for other in runs[1:]:
        np.testing.assert_array_equal(other, runs[0])


def test_bad_reset_options_are_refused_before_anything_changes():
    """A refused reset changes nothing a user sees: the env goes on exactly as a twin
    that never received it (state, time, episode count and noise stream)."""
    env, twin = GardenEelEnv(), GardenEelEnv()
    for e in (env, twin):
        e.reset(seed=1)
        for _ in range(3):
            e.step(np.zeros(4, np.float32))
    n = env.task.n
    for options in ({"kick": 1.0}, {"dtheta": np.full(n, np.nan)}, {"dtheta": np.zeros(n + 1)},
                    {"flow": float("inf")}):
        with pytest.raises(ValueError, match="option"):
            env.reset(options=options)
    a = np.full(4, 0.3, np.float32)
    for _ in range(5):
        got, want = env.step(a), twin.step(a)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:4] == want[1:4] and got[4] == want[4]
    # The next episode (seeded from the episode counter) is the same too.
    np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])


#: Reset options a careless or hostile caller passes (issue 25.10): each a ValueError
#: naming ``options`` (and the key), never a TypeError, numpy's message, or a value
#: taken with its imaginary part dropped.
BAD_OPTIONS = [
    5, ["dtheta"], "dtheta", {"dtheta": {}}, {"dtheta": "abc"}, {"flow": 0.1 + 5j},
    {"dtheta": np.full(24, 0.01 + 0.01j)}, {"flow": [[0.1, 0.2], [0.3]]}, {3: 0.1},
]


@pytest.fixture(scope="module")
def every_id_env():
    from eelenv.tasks import published_ids

    return {i: (gym.make(i).unwrapped, gym.make_vec(i, num_envs=2).unwrapped)
            for i in published_ids()}


@pytest.mark.parametrize("options", BAD_OPTIONS, ids=repr)
def test_bad_reset_options_name_options_for_every_id(every_id_env, options):
    for env_id, (env, venv) in every_id_env.items():
        for e in (env, venv):
            with pytest.raises(ValueError, match="options") as err:
                e.reset(seed=0, options=options)
            if isinstance(options, dict) and isinstance(next(iter(options)), str):
                assert repr(next(iter(options))) in str(err.value), (env_id, err.value)


def test_empty_or_none_options_are_the_random_start():
    env = GardenEelEnv()
    a = env.reset(seed=4)[0]
    for options in (None, {}):
        np.testing.assert_array_equal(env.reset(seed=4, options=options)[0], a)


def test_an_episode_records_as_video(tmp_path):
    """gymnasium's RecordVideo on the env's rgb_array frames (the `video` extra brings
    moviepy): one mp4 per episode with a frame per step and the reset frame."""
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    env = RecordVideo(gym.make("GardenEel-v1", render_mode="rgb_array", max_episode_steps=12),
                      str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        done, steps = term or trunc, steps + 1
    env.close()
    (video,) = tmp_path.glob("*.mp4")
    clip = VideoFileClip(str(video))
    try:
        assert round(clip.duration * clip.fps) == steps + 1
        assert tuple(clip.size) == env.unwrapped.render().shape[1::-1]
    finally:
        clip.close()
