"""Noisy sensing (``sensor_noise``, ``flow_noise``) and the lagged flow entry
(``flow_sensing="last"``): GardenEelSparse-v1's observation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eelenv  # noqa: F401
from eelenv.tasks import scene_of

V1 = "GardenEelSparse-v1"
N = 256


def _rollout(scene, steps, seed=100):
    """Observations, flow speeds and rewards of N copies under zero action."""
    env = gym.make_vec("GardenEel-v1", num_envs=N, vectorization_mode="vector_entry_point",
                       scene=scene)
    obs, _ = env.reset(seed=seed)
    O, F, R = [obs], [], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(np.zeros((N, env.task.k), np.float32))
        O.append(obs)
        F.append(info["flow_speed"])
        R.append(r)
    return np.array(O, dtype=float), np.array(F), np.array(R)


def test_the_noise_is_gaussian_with_the_scenes_sigma_and_changes_nothing_else():
    """Same seeds with and without noise: the observations differ by independent
    N(0, σ²) noise (σ = sensor_noise on the angles, flow_noise on the flow), and the
    rewards, hence every start, flow and state, are the same to the bit."""
    noisy = scene_of("sparse-v1")
    exact = noisy.replace(sensor_noise=0.0, flow_noise=0.0)
    steps = 6  # (zero action: every copy still held, nothing clipped)
    On, _, Rn = _rollout(noisy, steps)
    Oe, _, Re = _rollout(exact, steps)
    assert np.array_equal(Rn, Re)
    d = (On - Oe).reshape(-1, On.shape[-1])
    sigma = np.array([noisy.sensor_noise] * 2 + [noisy.flow_noise])
    count = d.shape[0]
    assert np.abs(d.mean(axis=0)).max() < 4 * sigma.max() / np.sqrt(count)
    assert d.std(axis=0) == pytest.approx(sigma, rel=0.06)  # 6 % ≈ 4/√(2·1792)
    z = d / sigma
    corr = np.corrcoef(z.T)
    assert np.abs(corr - np.eye(3)).max() < 4 / np.sqrt(count)
    # independent in time too: the lag-one correlation of each entry
    zt = (On - Oe) / sigma
    lag1 = (zt[1:] * zt[:-1]).mean()
    assert abs(lag1) < 4 / np.sqrt(zt[1:].size)


def test_the_lagged_flow_entry_is_the_speed_of_the_step_just_taken():
    """flow_sensing="last": the observation after a step reports that step's speed
    (info["flow_speed"], what acted on the body) and, on reset, nothing; "next" reports
    the coming step's (the speed the next info will show)."""
    base = scene_of("sparse-v1").replace(sensor_noise=0.0, flow_noise=0.0)
    scale = 1.0 / base.flow_amplitude
    O, F, R = _rollout(base, 5)
    held = (R > 0).all(axis=0)  # copies that no step ended (zero action: most)
    assert held.sum() > N // 2
    assert np.all(O[0, :, -1] == 0.0)
    np.testing.assert_allclose(O[1:, held, -1], (F[:, held] - 1.0) * scale, rtol=1e-6,
                               atol=1e-6)
    On, Fn, _ = _rollout(base.replace(flow_sensing="next"), 5)
    np.testing.assert_allclose(On[:-1, held, -1], (Fn[:, held] - 1.0) * scale, rtol=1e-6,
                               atol=1e-6)
    assert np.array_equal(F[:, held], Fn[:, held])  # the same current either way


def test_sparse_v1_single_env_draws_what_its_batch_copies_draw_across_resets():
    """Bit for bit, with noise and the lagged flow, through episode ends (NEXT_STEP
    autoreset) and a reset with options."""
    V = gym.make_vec(V1, num_envs=3, vectorization_mode="vector_entry_point")
    singles = [gym.make(V1).unwrapped for _ in range(3)]
    o, _ = V.reset(seed=10)
    assert np.array_equal(o, np.array([s.reset(seed=10 + i)[0] for i, s in enumerate(singles)]))
    rng = np.random.default_rng(0)
    done, ends = [False] * 3, 0
    for _ in range(200):
        a = rng.uniform(-0.3, 0.3, (3, 4)).astype(np.float32)
        o, *_ = V.step(a)
        for i, s in enumerate(singles):
            if done[i]:
                oi, _ = s.reset()
                done[i], ends = False, ends + 1
            else:
                oi, _, term, trunc, _ = s.step(a[i])
                done[i] = term or trunc
            assert np.array_equal(oi, o[i])
    assert ends > 3
    x = np.full(V.unwrapped.task.n, 0.01)
    ov, _ = V.reset(options={"dtheta": np.tile(x, (3, 1)), "flow": np.full(3, 0.05)})
    os_ = [s.reset(options={"dtheta": x, "flow": 0.05})[0] for s in singles]
    assert np.array_equal(ov, np.array(os_))


def test_a_long_episode_draws_the_same_noise_past_its_first_block():
    """The single env draws its noise in blocks of CHUNK + 1 steps from the episode's
    noise seed, then again from that seed: an episode held (by LQR) past the first
    block sees, step for step, what its copy in the batch sees."""
    pytest.importorskip("casadi")
    from eelenv.baselines.controllers import LQR
    from eelenv.dynamics.task import CHUNK

    single = gym.make(V1).unwrapped
    V = gym.make_vec(V1, num_envs=1, vectorization_mode="vector_entry_point")
    ctrl = LQR(single.task, shape_weight=1000.0)
    o1, _ = single.reset(seed=1)
    ov, _ = V.reset(seed=1)
    state, steps = None, 0
    for steps in range(1, 3 * CHUNK + 1):
        a, state = ctrl.predict(o1, state=state, episode_start=np.array([steps == 1]))
        o1, _, term, trunc, _ = single.step(a)
        ov, _, tv, _, _ = V.step(a[None])
        assert np.array_equal(o1, ov[0]), steps
        if term or trunc:
            break
    assert steps > 2 * CHUNK  # past the first and second blocks


@pytest.mark.parametrize("field", ["sensor_noise", "flow_noise"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), 11.0, "x"])
def test_a_bad_noise_sigma_is_an_error_naming_it(field, value):
    with pytest.raises(ValueError, match=field):
        gym.make(V1, **{field: value})


def test_a_bad_flow_sensing_is_an_error_naming_it():
    with pytest.raises(ValueError, match="flow_sensing"):
        gym.make(V1, flow_sensing="present")


def test_the_largest_noise_keeps_observations_finite_and_inside_the_space():
    env = gym.make(V1, sensor_noise=10.0, flow_noise=10.0)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        assert env.observation_space.contains(obs) and np.isfinite(obs).all()
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            obs, _ = env.reset()


def test_a_restored_batched_env_draws_the_noise_of_the_state_it_was_given():
    """The per-copy noise seed is derived state (from key and episode), not stored:
    a fresh env given another's state (a training checkpoint) continues its noise."""
    make = lambda: gym.make_vec(V1, num_envs=4, vectorization_mode="vector_entry_point")  # noqa: E731
    a = np.zeros((4, 4), np.float32)
    env = make()
    env.reset(seed=3)
    for _ in range(20):  # past the first episode ends (zero action)
        env.step(a)
    state = env.unwrapped.get_state()
    want = [env.step(a)[0] for _ in range(5)]
    fresh = make()
    fresh.reset(seed=99)
    fresh.unwrapped.set_state(state)
    got = [fresh.step(a)[0] for _ in range(5)]
    assert all(np.array_equal(w, g) for w, g in zip(want, got))
