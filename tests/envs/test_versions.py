"""Every id eelenv has published still makes and steps; GardenEel-v0 is v0 as published.

GardenEel-v0 is superseded by GardenEel-v1 (the env card's version table) but kept, as
Gymnasium keeps ``CartPole-v0`` beside ``-v1``: results published on it stay
reproducible. Its definition: the unstable hold of GardenEel-v1 with actions twice
the moment (actuator scale 20) and the "cost" reward, r = −min(c/c_ref, C) while held
and −C·(H − t + 1) on the step t that loses the posture.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import eelenv
from eelenv.dynamics.outcome import cost_rate_of_return
from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.tasks import LADDER, SUPERSEDED, published_ids

ROOT = Path(__file__).resolve().parents[2]


def test_published_ids_are_the_ladder_and_the_superseded_ones():
    assert published_ids() == tuple(r.id for r in LADDER) + ("GardenEel-v0",)
    assert len(set(published_ids())) == len(published_ids())
    assert {s.successor for s in SUPERSEDED} <= set(published_ids())


@pytest.mark.parametrize("env_id", published_ids())
def test_every_published_id_makes_and_steps(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, r, term, trunc, _ = env.step(env.action_space.sample() * 0.1)
        assert np.isfinite(r) and env.observation_space.contains(obs)
        if term or trunc:
            obs, _ = env.reset()
    venv = gym.make_vec(env_id, num_envs=3)
    venv.reset(seed=3)
    _, r, _, _, _ = venv.step(np.zeros(venv.action_space.shape, np.float32))
    assert r.shape == (3,) and np.isfinite(r).all()


def test_v0_check_env_gymnasium_and_sb3():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(gym.make("GardenEel-v0").unwrapped, skip_render_check=True)
    sb3_check_env(gym.make("GardenEel-v0").unwrapped, warn=True)


def test_v0_is_v1_with_the_published_scale_and_reward():
    v0, v1 = gym.make("GardenEel-v0").unwrapped, gym.make("GardenEel-v1").unwrapped
    assert v0.scene.actuator_scale == 20.0 == 2 * v1.scene.actuator_scale
    assert v0.scene.reward == "cost" and v1.scene.reward == "bounded"
    assert v0.scene.replace(actuator_scale=10.0, reward="bounded") == v1.scene
    assert v0.observation_space == v1.observation_space
    assert v0.action_space == v1.action_space


def v0_episode(env, seed, policy):
    obs, _ = env.reset(seed=seed)
    rewards, costs, held = [], [], []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        rewards.append(r)
        costs.append(info["cost"])
        held.append(not term)
        if term or trunc:
            return np.array(rewards), np.array(costs), np.array(held)


@pytest.mark.parametrize("policy", [
    lambda obs: np.zeros(4, np.float32),  # passive: loses the unstable hold in steps
    lambda obs: np.clip(-3.0 * obs[[1, 3, 5, 7]], -1, 1).astype(np.float32),
])
def test_v0_episode_pays_the_published_reward_and_scores_the_v1_cost_rate(policy):
    """A real episode of GardenEel-v0: each held step pays −min(c/c_ref, 10), the losing
    step −10·(400 − t + 1), from the env's own ``info["cost"]``; the return's cost rate
    (ĉ = −R/H) is that of the same episode run under v1's bounded reward at v0's scale
    (ĉ = C(1 − R/H)): the reward changed, the scored task did not."""
    env = gym.make("GardenEel-v0").unwrapped
    H, C, c_ref = env.scene.horizon, env.scene.reward_clip, env.task.cost_ref
    rewards, costs, held = v0_episode(env, 11, policy)
    t = len(rewards)
    expected = -np.minimum(costs / c_ref, C)
    if not held[-1]:
        expected[-1] = -C * (H - t + 1)
    assert rewards == pytest.approx(expected, rel=1e-13, abs=0)
    # the bounded reward on the same episode (same scale, same seed, same actions)
    bounded = GardenEelEnv(scene=env.scene.replace(reward="bounded"))
    r1, c1, h1 = v0_episode(bounded, 11, policy)
    assert (h1 == held).all() and c1 == pytest.approx(costs, rel=1e-13)
    rate0 = cost_rate_of_return(rewards.sum(), H, C, "cost")
    rate1 = cost_rate_of_return(r1.sum(), H, C, "bounded")
    assert rate0 == pytest.approx(rate1, rel=1e-12)
    assert rate0 == pytest.approx((np.minimum(costs[held] / c_ref, C).sum()
                                   + C * (H - held.sum())) / H, rel=1e-12)


def test_v0_loses_the_passive_episode_with_the_published_penalty():
    rewards, _, held = v0_episode(gym.make("GardenEel-v0").unwrapped, 11,
                                  lambda obs: np.zeros(4, np.float32))
    assert not held[-1] and len(rewards) < 100
    assert rewards[-1] == -10.0 * (400 - len(rewards) + 1) <= -3000.0
    assert ((rewards[:-1] < 0) & (rewards[:-1] >= -10)).all()


def test_v0_is_seeded_deterministic():
    acts = np.random.default_rng(2).uniform(-1, 1, (40, 4)).astype(np.float32)

    def run():
        env = gym.make("GardenEel-v0")
        out = [env.reset(seed=7)[0]]
        for a in acts:
            obs, r, term, trunc, _ = env.step(a)
            out += [obs, np.array([r])]
            if term or trunc:
                out.append(env.reset()[0])
        return np.concatenate(out)

    assert np.array_equal(run(), run())


def test_cost_rate_of_return_names_a_bad_reward_form():
    with pytest.raises(ValueError, match="reward"):
        cost_rate_of_return(1.0, 400, 10.0, "negative")
    with pytest.raises(ValueError, match="reward"):
        eelenv.Scene(reward="negative")


def test_v0_warns_once_that_v1_is_recommended_and_why():
    """Gymnasium's deprecation warning (a DeprecationWarning, "WARN: …"), once per
    process however often v0 is made; v0 still works, also with every warning an error
    (python -W error), as Gymnasium's own deprecation warnings do."""
    code = ("import warnings, gymnasium as gym, eelenv\n"
            "warnings.simplefilter('always')\n"
            "for _ in range(3):\n"
            "    env = gym.make('GardenEel-v0')\n"
            "    env.reset(seed=0)\n"
            "    env.step(env.action_space.sample())\n"
            "gym.make_vec('GardenEel-v0', num_envs=2).reset(seed=0)\n"
            "gym.make('GardenEel-v1')\n")
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    ours = [line for line in out.stderr.splitlines()
            if "DeprecationWarning" in line and "kept as published" in line]
    assert len(ours) == 1, out.stderr
    assert "GardenEel-v1 is recommended" in ours[0]
    assert "[0, 1]" in ours[0]  # the why
    out = subprocess.run([sys.executable, "-W", "error", "-c", "import gymnasium as gym, "
                          "eelenv; gym.make('GardenEel-v0').reset(seed=0)"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr  # -W error alone: shown, not raised
    assert "WARN: GardenEel-v0 is kept as published" in out.stderr


def test_env_card_version_table_lists_every_published_id():
    card = GardenEelEnv.__doc__
    table = card[card.index("## Version History"):]
    for env_id in published_ids():
        assert f"`{env_id}`" in table, env_id


def test_the_benchmark_scores_v0_on_the_same_cost_rate_as_its_bounded_twin():
    """The scoring reads an episode's cost rate from its return with the scene's reward
    form: GardenEel-v0 and the same scene under the bounded reward score the same
    cost rates episode by episode (a controller's number does not depend on the
    reward's form)."""
    from eelenv.baselines.scoring import evaluate

    v0 = gym.make("GardenEel-v0").unwrapped.scene
    twin = v0.replace(reward="bounded")
    gain = lambda obs: np.clip(-2.0 * obs[..., [1, 3, 5, 7]], -1, 1)  # noqa: E731
    a = evaluate(gain, v0, seeds=range(5), kicks=0, growth_rate=False,
                 normalise_score=False)
    b = evaluate(gain, twin, seeds=range(5), kicks=0, growth_rate=False,
                 normalise_score=False)
    assert a.cost_rate == pytest.approx(b.cost_rate, rel=1e-12)
    assert 1.0 < a.cost_rate <= v0.reward_clip  # a rate, not a return of thousands
    assert a.survival == b.survival
