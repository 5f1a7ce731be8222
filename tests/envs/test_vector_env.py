"""Native batched GardenEel-v1 and the SB3 adapter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from eelenv.envs import register_envs
from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.envs.vector import GardenEelVectorEnv

register_envs()


def batched_rollout(venv, seed, actions, infos=None):
    """Observations, rewards, terminations, truncations; each step's info is
    appended to ``infos`` if given."""
    obs, _ = venv.reset(seed=seed)
    O, R, T, U = [obs], [], [], []
    for a in actions:
        obs, r, term, trunc, info = venv.step(a)
        O.append(obs)
        R.append(r)
        T.append(term)
        U.append(trunc)
        if infos is not None:
            infos.append(info)
    return np.array(O), np.array(R), np.array(T), np.array(U)


def test_make_vec_uses_the_native_entry_point():
    venv = gym.make_vec("GardenEel-v1", num_envs=16)
    assert isinstance(venv.unwrapped, GardenEelVectorEnv)
    assert venv.observation_space.shape == (16, 17)
    assert venv.action_space.shape == (16, 4)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


@pytest.mark.parametrize("env_id, dynamics", [
    ("GardenEel-v1", "linear"), ("GardenEel-v1", "nonlinear"),
    ("GardenEel-v0", "linear"),  # the superseded id, its "cost" reward and penalty
])
def test_copy_i_reproduces_the_single_env_seeded_s_plus_i(env_id, dynamics):
    """Per-copy seeding with autoreset (NEXT_STEP): copy i of a batch seeded s is the
    single env seeded s + i, episode after episode, observations, rewards and every
    info entry (same arithmetic up to BLAS summation order; the single env orders
    its read-out rows differently)."""
    steps = 150
    acts = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, 4, 4)).astype(np.float32)
    infos = []
    O, R, T, U = batched_rollout(gym.make_vec(env_id, num_envs=4, dynamics=dynamics),
                                 100, acts, infos)
    assert (T | U)[:, 2].sum() >= 2  # several episodes in the comparison
    env = gym.make(env_id, dynamics=dynamics)
    obs, _ = env.reset(seed=102)
    so, sr = [obs], []
    done = False
    compared = 0
    for i in range(steps):
        if done:
            obs, _ = env.reset()
            so.append(obs)
            sr.append(0.0)
            done = False
            continue
        obs, r, term, trunc, info = env.step(acts[i, 2])
        so.append(obs)
        sr.append(r)
        done = term or trunc
        if not term:  # (the batch sanitises a lost copy's numbers; the cost is the same)
            for k, v in info.items():
                assert infos[i][k][2] == pytest.approx(v, rel=1e-12, abs=1e-10), k
            compared += 1
    assert compared > 15
    assert np.allclose(np.array(so), O[:, 2], rtol=0, atol=1e-10)
    assert np.allclose(np.array(sr), R[:, 2], rtol=1e-12, atol=1e-10)


def test_same_seed_bitwise_identical_and_independent_of_batch_size():
    acts = np.random.default_rng(1).uniform(-0.3, 0.3, (60, 8, 4)).astype(np.float32)
    a = batched_rollout(GardenEelVectorEnv(num_envs=8), 5, acts)
    b = batched_rollout(GardenEelVectorEnv(num_envs=8), 5, acts)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    c = batched_rollout(GardenEelVectorEnv(num_envs=3), 5, acts[:, :3])
    assert np.allclose(c[0], a[0][:, :3], rtol=0, atol=1e-10)
    assert not np.array_equal(a[0][:, 0], a[0][:, 1])


def test_next_step_autoreset_semantics():
    venv = GardenEelVectorEnv(num_envs=2, horizon=3, base="passive")
    venv.reset(seed=0)
    zero = np.zeros((2, 4), np.float32)
    for _ in range(2):
        _, _, term, trunc, _ = venv.step(zero)
        assert not (term | trunc).any()
    _, _, term, trunc, _ = venv.step(zero)
    assert trunc.all() and not term.any()
    obs, r, term, trunc, info = venv.step(zero)  # the reset step
    assert np.all(r == 0.0) and not (term | trunc).any() and not info["_cost"].any()
    # The reset step returns the first observation of each copy's second episode.
    from eelenv.envs.garden_eel import GardenEelEnv

    single = GardenEelEnv(horizon=3, base="passive")
    single.reset(seed=1)
    assert np.allclose(obs[1], single.reset()[0], rtol=0, atol=1e-12)


def test_same_step_autoreset_gives_final_obs():
    venv = GardenEelVectorEnv(num_envs=3, horizon=2, base="passive",
                              autoreset_mode="SameStep")
    venv.reset(seed=0)
    zero = np.zeros((3, 4), np.float32)
    venv.step(zero)
    obs, _, _, trunc, info = venv.step(zero)
    assert trunc.all() and info["_final_obs"].all()
    assert info["final_obs"][0].shape == (17,)
    assert not np.array_equal(info["final_obs"][0], obs[0])


def test_non_finite_actions_raise():
    venv = GardenEelVectorEnv(num_envs=4)
    venv.reset(seed=0)
    a = np.zeros((4, 4), np.float32)
    a[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 4), np.float32))
    with pytest.raises(ValueError, match="num_envs"):
        GardenEelVectorEnv(num_envs=0)


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
def test_a_hundred_thousand_random_batched_steps_stay_finite(dynamics):
    N = 1024 if dynamics == "linear" else 256
    steps = 100_000 // N
    venv = GardenEelVectorEnv(num_envs=N, dynamics=dynamics)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(steps):
        obs, r, term, trunc, info = venv.step(rng.uniform(-1, 1, (N, 4)).astype(np.float32))
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        assert venv.single_observation_space.contains(obs[0])
        for k in ("cost", "deviation", "drag_force", "head_angle"):
            assert np.isfinite(info[k]).all()
        ends += int((term | trunc).sum())
    assert ends > 0


def test_sb3_trains_on_the_adapter():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from eelenv.envs.sb3 import GardenEelSB3VecEnv

    venv = GardenEelSB3VecEnv(num_envs=8, seed=0, horizon=20)
    obs = venv.reset()
    assert obs.shape == (8, 17)
    obs, rew, done, infos = venv.step(np.zeros((8, 4), np.float32))
    assert rew.dtype == np.float32 and len(infos) == 8 and "cost" in infos[0]
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0)
    model.learn(512)
    # Terminal observations are passed the SB3 way.
    for _ in range(25):
        obs, rew, done, infos = venv.step(np.zeros((8, 4), np.float32))
        if done.any():
            i = int(np.nonzero(done)[0][0])
            assert infos[i]["terminal_observation"].shape == (17,)
            assert "TimeLimit.truncated" in infos[i]
            break
    else:
        raise AssertionError("no episode ended in 25 steps of a 20-step horizon")


def test_reset_options_match_the_single_env():
    from eelenv.envs.garden_eel import GardenEelEnv
    from eelenv.envs.vector import GardenEelVectorEnv

    venv = GardenEelVectorEnv(num_envs=3, flow_amplitude=0.05)
    n = venv.task.n
    kick = 0.1 * np.sin(0.5 * np.pi * np.arange(1, n + 1) / n)
    obs_v, _ = venv.reset(seed=[7, 8, 9], options={"dtheta": kick, "flow": 0.02})
    env = GardenEelEnv(flow_amplitude=0.05)
    obs_s, _ = env.reset(seed=8, options={"dtheta": kick, "flow": 0.02})
    assert np.allclose(obs_v[1], obs_s, atol=1e-6)
    a = np.full((3, venv.task.k), 1e-3, dtype=np.float32)  # small: no episode ends
    for _ in range(5):
        obs_v, _, term_v, _, _ = venv.step(a)
        obs_s, _, term_s, _, _ = env.step(a[1])
        assert not term_v[1] and not term_s
    assert np.allclose(obs_v[1], obs_s, atol=1e-5)
    with pytest.raises(ValueError, match="dtheta"):
        venv.reset(options={"dtheta": np.zeros(n + 1)})
    with pytest.raises(ValueError, match="unknown reset option"):
        venv.reset(options={"kick": 1.0})


def test_episode_starts_match_the_single_env_with_copies_out_of_step():
    """The default scene (flow, unstable base): copies lose the posture at different
    steps, so their rings are topped up from different episodes. The observation a
    copy gets at each autoreset is the single env's start of that seed and episode."""
    N, seed = 4, 70
    venv = GardenEelVectorEnv(num_envs=N)
    obs, _ = venv.reset(seed=seed)
    starts = [[o] for o in obs]
    rng = np.random.default_rng(5)
    done = np.zeros(N, bool)
    for _ in range(300):
        obs, _, term, trunc, _ = venv.step(rng.uniform(-0.05, 0.05, (N, 4)).astype(np.float32))
        for i in np.nonzero(done)[0]:
            starts[i].append(obs[i])
        done = term | trunc
    counts = [len(s) for s in starts]
    assert min(counts) > 9 and len(set(counts)) > 1  # past a top-up, out of step
    for i in range(N):
        env = gym.make("GardenEel-v1")
        want = [env.reset(seed=seed + i)[0]] + [env.reset()[0] for _ in range(counts[i] - 1)]
        np.testing.assert_allclose(np.array(starts[i]), np.array(want), rtol=0, atol=1e-6)


def test_a_clipped_reward_is_exactly_zero():
    # The base posture's own cost rate is 1 in these units: clipped at C = 0.08, so
    # r = 1 − min(1, 0.08)/0.08 = 0 exactly, in both envs.
    kw = {"reward_clip": 0.08, "horizon": 1, "flow_amplitude": 0.0, "init_amplitude": 0.0}
    venv = GardenEelVectorEnv(num_envs=3, **kw)
    venv.reset(seed=0)
    _, r, term, *_ = venv.step(np.zeros((3, 4), np.float32))
    env = GardenEelEnv(**kw)
    env.reset(seed=0)
    _, r1, term1, *_ = env.step(np.zeros(4, np.float32))
    assert not term.any() and not term1
    assert np.all(r == 0.0) and r1 == 0.0


def test_episode_starts_match_the_single_env_across_many_ring_top_ups():
    """Horizon 2: every copy starts an episode every 3 steps, so the ring of
    pre-drawn starts (8 a copy) is topped up several times; every start is the
    single env's start of the same seed and episode."""
    N, seed, episodes = 3, 40, 30
    still = {"horizon": 2, "base": "passive", "flow_amplitude": 0.0}  # nothing ends early
    venv = GardenEelVectorEnv(num_envs=N, **still)
    obs, _ = venv.reset(seed=seed)
    starts = [obs]
    zero = np.zeros((N, 4), np.float32)
    for _ in range(episodes - 1):
        venv.step(zero)
        venv.step(zero)
        obs, r, *_ = venv.step(zero)  # the autoreset step: next episode's first obs
        assert np.all(r == 0.0)
        starts.append(obs)
    got = np.array(starts)  # (episodes, N, obs_dim)
    for i in range(N):
        env = gym.make("GardenEel-v1", **still)
        want = [env.reset(seed=seed + i)[0]] + [env.reset()[0] for _ in range(episodes - 1)]
        np.testing.assert_allclose(got[:, i], np.array(want), rtol=0, atol=1e-6)
    assert not np.allclose(got[0], got[1])


def test_bad_reset_options_leave_the_batch_as_it_was():
    """A refused reset changes nothing a user sees: the batch goes on exactly as a
    twin that never received it (states, times, episode counts, noise streams)."""
    venv, twin = GardenEelVectorEnv(num_envs=3), GardenEelVectorEnv(num_envs=3)
    for v in (venv, twin):
        v.reset(seed=0)
        for _ in range(3):
            v.step(np.zeros((3, 4), np.float32))
    n = venv.task.n
    for options in ({"kick": 1.0}, {"dtheta": np.zeros(n), "flow": np.nan},
                    {"dtheta": np.zeros(n + 2)}):
        with pytest.raises(ValueError, match="option"):
            venv.reset(seed=5, options=options)
    a = np.full((3, 4), 0.3, np.float32)
    for _ in range(5):
        got, want = venv.step(a), twin.step(a)
        for g, w in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(g, w)
        for key in want[4]:
            np.testing.assert_array_equal(got[4][key], want[4][key])


def test_same_step_final_obs_is_the_last_observation_of_the_episode():
    """SameStep autoreset: ``final_obs[i]`` is what the single env seeded s + i
    observes at the end of its episode, the returned obs is its next episode's
    first observation, and copies that did not end get None. Copy 1 is kicked
    hard so it terminates at once; the others run on."""
    from eelenv.envs.garden_eel import GardenEelEnv

    horizon, seed = 6, 40
    venv = GardenEelVectorEnv(num_envs=3, horizon=horizon, autoreset_mode="SameStep")
    venv.reset(seed=seed)
    acts = np.zeros((horizon, 3, 4), np.float32)
    acts[:, 1] = 1.0  # full actuation drives copy 1 off the base
    single = [GardenEelEnv(horizon=horizon) for _ in range(3)]
    first = [e.reset(seed=seed + i)[0] for i, e in enumerate(single)]
    ended_at = {}
    for t in range(horizon):
        obs, r, term, trunc, info = venv.step(acts[t])
        for i, e in enumerate(single):
            if i in ended_at:
                continue
            o, ri, te, tr, _ = e.step(acts[t, i])
            assert r[i] == pytest.approx(ri, abs=1e-6) and (te, tr) == (term[i], trunc[i])
            if te or tr:
                ended_at[i] = t
                assert info["_final_obs"][i]
                np.testing.assert_allclose(info["final_obs"][i], o, rtol=0, atol=1e-6)
                np.testing.assert_allclose(obs[i], e.reset()[0], rtol=0, atol=1e-6)
                assert not np.allclose(obs[i], first[i])  # a new episode, new start
        if "final_obs" in info:
            for i in range(3):
                if not (term[i] or trunc[i]):
                    assert info["final_obs"][i] is None and not info["_final_obs"][i]
    # Copy 0 is truncated at the horizon; copies 1 (kicked) and 2 (the unstable base,
    # seed 42) terminate at steps 0 and 1.
    assert ended_at == {0: horizon - 1, 1: 0, 2: 1}
