"""The task ladder: every rung is a registered id backed by its scene preset, and each
one passes the checks GardenEel-v1 passes (check_env, determinism, batch == single)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import eelenv  # noqa: F401  (registers the ids)
from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.envs.vector import GardenEelVectorEnv
from eelenv.scene import Scene
from eelenv.tasks import LADDER, SCENES, ladder_scenes, rung_of, scene_of

IDS = [r.id for r in LADDER]


def test_the_ladder_is_a_list_of_distinct_registered_ids_with_presets():
    assert len(set(IDS)) == len(IDS) and len(set(ladder_scenes())) == len(IDS)
    assert IDS[:2] == ["GardenEelForward-v0", "GardenEel-v1"]  # the two hold rungs first
    assert [r.hard for r in LADDER[:2]] == [False, False]
    assert {r.scene for r in LADDER if r.hard} >= {"gusts", "weak"}
    for r in LADDER:
        assert r.scene in SCENES
        assert gym.spec(r.id).kwargs == {"task": r.scene}
        assert rung_of(r.id) is rung_of(r.scene) is r


@pytest.mark.parametrize("rung", LADDER, ids=IDS)
def test_make_builds_the_preset_and_keywords_override_it(rung):
    env = gym.make(rung.id)
    assert env.unwrapped.scene == scene_of(rung.scene)
    other = gym.make(rung.id, horizon=77, max_deviation=0.4).unwrapped.scene
    assert other == scene_of(rung.scene, horizon=77, max_deviation=0.4)
    given = Scene(actuator_scale=3.0)  # a scene given replaces the preset
    assert gym.make(rung.id, scene=given).unwrapped.scene == given
    venv = gym.make_vec(rung.id, num_envs=3, max_episode_steps=50)
    assert venv.unwrapped.scene == scene_of(rung.scene, horizon=50)


def test_gusts_v1_is_gusts_v0_with_error_control_only_and_v0_is_as_published():
    """GardenEelGusts-v1 (issue 24) follows v0 on the ladder and differs from it by the
    error control alone; v0 keeps the fields it was published with (3 automatic
    sub-steps, no error control)."""
    i = IDS.index("GardenEelGusts-v0")
    assert IDS[i + 1] == "GardenEelGusts-v1" and LADDER[i + 1].hard
    v0 = gym.make("GardenEelGusts-v0").unwrapped.scene
    v1 = gym.make("GardenEelGusts-v1").unwrapped.scene
    assert v1.substep_tol is not None and v1 != v0
    assert v1.replace(substep_tol=None) == v0
    assert (v0.dynamics, v0.flow_amplitude, v0.max_deviation) == ("nonlinear", 0.2, 1.0)
    assert v0.substep_tol is None and v0.substeps is None
    env = gym.make("GardenEelGusts-v1")
    env.reset(seed=0)
    assert env.unwrapped.task.propagator.tol == v1.substep_tol  # the env steps with it


def test_unknown_rungs_and_tasks_are_errors_naming_them():
    with pytest.raises(ValueError, match="no ladder rung 'GardenEelNope-v0'"):
        rung_of("GardenEelNope-v0")
    from eelenv.envs.registration import make_env

    with pytest.raises(ValueError, match="scene must be one of .*'nope'"):
        make_env(task="nope")


@pytest.mark.parametrize("rung", LADDER, ids=IDS)
def test_every_rung_passes_gymnasium_and_sb3_check_env(rung):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(gym.make(rung.id).unwrapped, skip_render_check=True)
    sb3_check_env(GardenEelEnv(scene=scene_of(rung.scene)), warn=True)


def _run(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("rung", LADDER, ids=IDS)
def test_every_rung_is_deterministic_per_seed_and_its_batch_copies_are_the_single_env(rung):
    env = gym.make(rung.id)
    k = env.action_space.shape[0]
    acts = np.random.default_rng(3).uniform(-0.2, 0.2, (60, k)).astype(np.float32)
    o1, r1 = _run(env, 11, acts)
    o2, r2 = _run(gym.make(rung.id), 11, acts)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    o3, _ = _run(gym.make(rung.id), 12, acts)
    assert not np.array_equal(o1[:5], o3[:5])
    # copy 1 of a batch seeded [12, 11] is the single env seeded 11
    venv = GardenEelVectorEnv(num_envs=2, scene=scene_of(rung.scene))
    obs, _ = venv.reset(seed=[12, 11])
    steps = len(r1)
    vo, vr = [obs[1]], []
    for t in range(steps):
        obs, r, term, trunc, _ = venv.step(np.stack([acts[t], acts[t]]))
        vo.append(obs[1])
        vr.append(r[1])
    assert np.allclose(np.array(vo), o1, rtol=0, atol=1e-9)
    assert np.allclose(np.array(vr), r1, rtol=1e-12, atol=1e-10)
