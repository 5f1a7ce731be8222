"""The one episode loop (``eelenv.baselines.rollout.play``): the same transitions as a
loop written out by hand, one episode on a single env, every copy's first episode on
a batched env, and its arguments checked at the call."""

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from eelenv.baselines import LQR, Passive  # noqa: E402
from eelenv.baselines.rollout import play  # noqa: E402
from eelenv.envs.garden_eel import GardenEelEnv  # noqa: E402
from eelenv.envs.vector import GardenEelVectorEnv  # noqa: E402
from eelenv.validation import FieldError  # noqa: E402

SEEDS = [3_000_000, 3_000_001, 3_000_002, 3_000_003]


def _by_hand(policy, env, obs, steps):
    """The loop ``play`` replaces, written out: (rewards, observations, last step's
    terminated, truncated)."""
    state, start, rewards, seen = None, True, [], []
    for _ in range(steps):
        a, state = policy.predict(obs, state, episode_start=start, deterministic=True)
        start = False
        obs, r, term, trunc, _ = env.step(np.asarray(a, dtype=np.float64))
        rewards.append(r)
        seen.append(obs)
        if term or trunc:
            break
    return rewards, seen, term, trunc


@pytest.mark.parametrize("scene, horizon", [("default", 60), ("gusts-v1", 400)])
def test_a_single_env_plays_the_hand_written_loop(named_scene, task_of, scene, horizon):
    sc = named_scene(scene, horizon=horizon)
    policy = LQR(task_of(sc), shape_weight=3000.0) if scene == "default" else Passive(task_of(sc))
    want_env, got_env = GardenEelEnv(scene=sc), GardenEelEnv(scene=sc)
    want = _by_hand(policy, want_env, want_env.reset(seed=SEEDS[0])[0], horizon + 5)
    obs, _ = got_env.reset(seed=SEEDS[0])
    steps = list(play(policy, got_env, obs))
    assert [s.reward for s in steps] == want[0]  # bit for bit
    assert all(np.array_equal(s.next_obs, o) for s, o in zip(steps, want[1], strict=True))
    assert [s.t for s in steps] == list(range(1, len(steps) + 1))
    assert (steps[-1].terminated, steps[-1].truncated) == want[2:]
    assert not any(s.terminated or s.truncated for s in steps[:-1])  # stops at the end
    if scene == "default":
        assert len(steps) == horizon and steps[-1].truncated  # held: truncated at H
    else:
        assert steps[-1].terminated and len(steps) < horizon  # passive loses the gusts
    # each step's obs is the one the action was chosen on: the previous next_obs
    assert all(a.next_obs is b.obs for a, b in zip(steps, steps[1:]))


def test_steps_stops_the_play_early_and_is_checked_at_the_call(named_scene, task_of):
    sc = named_scene("default")
    env = GardenEelEnv(scene=sc)
    obs, _ = env.reset(seed=SEEDS[0])
    policy = LQR(task_of(sc), shape_weight=3000.0)  # holds the 400 steps
    assert len(list(play(policy, env, obs, steps=7))) == 7
    for bad in (0, -1, 2.5, True, "3"):
        with pytest.raises(FieldError, match="steps"):
            play(policy, env, obs, steps=bad)  # not at the first step


def test_stop_at_end_false_steps_a_fixed_count_past_the_end(named_scene, task_of):
    """Passive loses the Gusts body before 120 steps; with ``stop_at_end=False`` the
    play goes on to exactly the steps asked, the end's step the same as the stopping
    play's, and it is refused without ``steps`` or on a batched env."""
    sc = named_scene("gusts-v1", horizon=400)
    policy = Passive(task_of(sc))
    env, again = GardenEelEnv(scene=sc), GardenEelEnv(scene=sc)
    ended = list(play(policy, env, env.reset(seed=SEEDS[0])[0]))
    assert ended[-1].terminated and len(ended) < 120
    on = list(play(policy, again, again.reset(seed=SEEDS[0])[0], steps=120, stop_at_end=False))
    assert len(on) == 120 and on[len(ended) - 1].terminated
    assert [s.reward for s in on[:len(ended)]] == [s.reward for s in ended]
    with pytest.raises(ValueError, match="pass steps"):
        play(policy, env, env.reset(seed=SEEDS[0])[0], stop_at_end=False)
    venv = GardenEelVectorEnv(num_envs=2, scene=sc)
    with pytest.raises(ValueError, match="a single env"):
        play(policy, venv, venv.reset(seed=SEEDS[:2])[0], steps=5, stop_at_end=False)


def test_a_batched_env_plays_every_copys_first_episode(named_scene, task_of):
    """Passive on Gusts loses its copies at different steps: each copy's live steps
    are its own single-env episode, and the play ends with the last one."""
    sc = named_scene("gusts-v1")
    policy = Passive(task_of(sc))
    lengths, returns = [], []
    for seed in SEEDS:
        env = GardenEelEnv(scene=sc)
        steps = list(play(policy, env, env.reset(seed=seed)[0]))
        lengths.append(len(steps))
        returns.append(sum(s.reward for s in steps))
    assert len(set(lengths)) > 1  # the copies end at different steps
    venv = GardenEelVectorEnv(num_envs=len(SEEDS), scene=sc)
    obs, _ = venv.reset(seed=SEEDS)
    got = np.zeros(len(SEEDS))
    count = np.zeros(len(SEEDS), dtype=int)
    steps = list(play(policy, venv, obs))
    for s in steps:
        got[s.live] += s.reward[s.live]
        count += s.live
        assert s.action.shape == (len(SEEDS), sc.actuators)
    assert len(steps) == max(lengths)  # ends once every first episode has ended
    assert count.tolist() == lengths
    np.testing.assert_allclose(got, returns, rtol=1e-12)


def test_a_batch_of_one_is_the_single_envs_action_and_bind_env_is_called(named_scene):
    sc = named_scene("default", horizon=3)

    class OneRow:
        bound = None

        def bind_env(self, env):
            self.bound = env

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            assert obs.ndim == 1 and isinstance(episode_start, bool)
            return np.full((1, sc.actuators), 0.25, dtype=np.float32), state

    policy, env = OneRow(), GardenEelEnv(scene=sc)
    steps = list(play(policy, env, env.reset(seed=1)[0]))
    assert policy.bound is env
    assert steps[-1].terminated or (len(steps) == 3 and steps[-1].truncated)
    assert all(s.action.shape == (sc.actuators,) for s in steps)
    assert all(s.action.dtype == np.float64 and (s.action == 0.25).all() for s in steps)
    assert all(s.predict_seconds >= 0 and s.step_seconds > 0 for s in steps)
