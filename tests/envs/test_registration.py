"""GardenEel-v1's registration: the episode length asked of Gymnasium is the one run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eelenv  # noqa: F401  (registers GardenEel-v1)
from eelenv.scene import Scene

#: A stable scene (passive base, weak flow): episodes end only by truncation.
CALM = {"base": "passive", "flow_amplitude": 0.02}


def wrappers(env):
    names = []
    while isinstance(env, gym.Wrapper):
        names.append(type(env).__name__)
        env = env.env
    return names


def episode_length(env, limit=2000):
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    for t in range(1, limit + 1):
        _, _, term, trunc, _ = env.step(a)
        assert not term
        if trunc:
            return t
    raise AssertionError("no truncation")


def test_default_make_adds_no_time_limit_and_runs_the_scene_horizon():
    env = gym.make("GardenEel-v1", **CALM)
    assert "TimeLimit" not in wrappers(env)  # no per-step wrapper cost
    assert env.unwrapped.scene.horizon == 400 == episode_length(env)


@pytest.mark.parametrize("steps", [450, 37])
def test_max_episode_steps_of_make_is_the_horizon(steps):
    env = gym.make("GardenEel-v1", max_episode_steps=steps, **CALM)
    assert env.unwrapped.scene.horizon == steps and env.spec.max_episode_steps == steps
    assert episode_length(env) == steps
    again = gym.make(env.spec)  # a spec read back from the env makes the same env
    assert again.unwrapped.scene.horizon == steps


def test_max_episode_steps_replaces_the_horizon_of_a_given_scene():
    env = gym.make("GardenEel-v1", scene=Scene(**CALM, horizon=50), max_episode_steps=70)
    assert episode_length(env) == 70


def test_max_episode_steps_minus_one_is_no_time_limit():
    env = gym.make("GardenEel-v1", max_episode_steps=-1, **CALM)
    assert "TimeLimit" not in wrappers(env) and episode_length(env) == 400


@pytest.mark.parametrize("make", [
    lambda **kw: gym.make("GardenEel-v1", **kw),
    lambda **kw: gym.make_vec("GardenEel-v1", num_envs=2, **kw),
    lambda **kw: gym.make_vec("GardenEel-v1", num_envs=2, vectorization_mode="sync", **kw),
])
def test_disagreeing_horizon_and_max_episode_steps_raise(make):
    with pytest.raises(ValueError, match=r"max_episode_steps=1000 disagrees with horizon=400"):
        make(horizon=400, max_episode_steps=1000)
    with pytest.raises(ValueError, match=r"max_episode_steps must be an integer in \[1, .*got 0"):
        make(max_episode_steps=0)
    make(horizon=300, max_episode_steps=300).close()  # agreeing is fine


@pytest.mark.parametrize("mode", ["vector_entry_point", "sync"])
def test_make_vec_truncates_at_max_episode_steps(mode):
    venv = gym.make_vec("GardenEel-v1", num_envs=3, vectorization_mode=mode,
                        max_episode_steps=450, **CALM)
    venv.reset(seed=0)
    a = np.zeros(venv.action_space.shape, np.float32)
    for t in range(1, 451):
        _, _, term, trunc, _ = venv.step(a)
        assert not term.any()
        assert trunc.all() == (t == 450) and trunc.any() == (t == 450)
    venv.close()


def test_human_render_without_a_display_warns_once(monkeypatch):
    """No DISPLAY here, so matplotlib falls back to Agg: say nothing is shown, once."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from eelenv.envs import rendering

    monkeypatch.setattr(plt, "get_backend", lambda: "agg")
    monkeypatch.setattr(rendering, "_warned_headless", False)
    env = gym.make("GardenEel-v1", render_mode="human")
    with pytest.warns(UserWarning, match="render_mode='human' but matplotlib has no "
                                         "display \\(backend 'agg'\\): nothing is shown"):
        env.reset(seed=0)  # human mode renders from reset and step
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.step(np.zeros(4, np.float32))
        other = gym.make("GardenEel-v1", render_mode="human")  # once per process
        other.reset(seed=0)
        assert env.render() is None
    env.close()
    other.close()
    assert rendering.has_display("TkAgg") and rendering.has_display("qtagg")
    assert not rendering.has_display("Agg") and not rendering.has_display("svg")


def test_gym_make_still_has_the_locals_the_entry_point_reads():
    """make_env reads max_episode_steps (and the spec's default) from gym.make's
    frame, because gym.make never passes it to the env. If a Gymnasium release
    renames those locals this fails, instead of the horizon silently staying 400."""
    from gymnasium.envs import registration as reg

    assert {"max_episode_steps", "env_spec"} <= set(reg.make.__code__.co_varnames)


def test_an_episode_length_too_long_names_max_episode_steps():
    with pytest.raises(ValueError, match="max_episode_steps"):
        gym.make("GardenEel-v1", max_episode_steps=10**12)
    with pytest.raises(ValueError, match="max_episode_steps"):
        gym.make_vec("GardenEel-v1", num_envs=2, max_episode_steps=10**12)


@pytest.mark.parametrize("num_envs", [2**63, 2**21, 0, 2.0, True])
def test_a_batch_size_out_of_range_names_num_envs(num_envs):
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("GardenEel-v1", num_envs=num_envs)
