"""Minari datasets of controller rollouts, for offline RL and imitation.

    python -m eelenv.training.datasets                  # every task × policy, 32 episodes
    python -m eelenv.training.datasets --task forward --policy proprioceptive --episodes 64

One dataset per (task, policy): ``eelenv/<task>/<policy>-v0`` in Minari's dataset
folder (``MINARI_DATASETS_PATH``, or ``--root``). Episode i starts from
``reset(seed=first_seed + i)`` of the task's own env (``GardenEel-v1`` with the
task's scene), so every episode can be replayed exactly; the seeds, the scene, the
controller's settings and the code version (eelenv's version and git commit) are
recorded in the dataset's description as JSON after the line ``provenance:`` and
read back by :func:`provenance`. The default first seed, 3 000 000, is disjoint
from the training, validation and held-out seeds.

Policies: ``expert`` (the comparison's expert, the receding-horizon optimum on the
env's own model) and ``proprioceptive`` (the law δM = g δκ with the gain tuned on
the training seeds, as the comparison does).
"""

from __future__ import annotations

import argparse
import json
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FIRST_SEED", "POLICIES", "dataset_id", "main", "make_dataset", "provenance",
           "replay"]

FIRST_SEED = 3_000_000
POLICIES = ("expert", "proprioceptive")


def dataset_id(task: str, policy: str) -> str:
    return f"eelenv/{task}/{policy}-v0"


def _controller(task_name: str, policy: str) -> tuple[Any, dict[str, Any]]:
    """The comparison's controller named ``policy`` (tuned as ``compare`` tunes it) and
    its settings (for the provenance)."""
    from eelenv.baselines.compare import comparison_controllers

    from eelenv.tasks import scene_of

    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    ctrl = comparison_controllers(scene_of(task_name)).get(policy)
    if ctrl is None:
        raise ValueError(f"the {policy} controller does not apply to task {task_name!r}")
    settings = {k: v for k, v in vars(ctrl).items()
                if isinstance(v, (int, float, str, bool)) and not k.startswith("_")}
    return ctrl, {"class": type(ctrl).__name__, **settings}


def _commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def make_dataset(task: str, policy: str, episodes: int = 32, first_seed: int = FIRST_SEED,
                 root: str | None = None) -> Any:
    """Record ``episodes`` episodes of ``policy`` on ``task`` as a Minari dataset.

    The episodes are written as Minari ``EpisodeBuffer``s (observations, actions,
    rewards, terminations, truncations and the reset seed of each), the env as
    ``gym.make(ENV_ID, **SCENES[task])`` so that ``dataset.recover_environment()``
    rebuilds it.
    """
    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    import eelenv
    from eelenv.envs.registration import ENV_ID
    from eelenv.tasks import SCENES

    if task not in SCENES:
        raise ValueError(f"task must be one of {list(SCENES)}, got {task!r}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    _set_root(root)
    ctrl, settings = _controller(task, policy)
    env = gym.make(ENV_ID, **SCENES[task])
    buffers = []
    for i in range(episodes):
        obs, _ = env.reset(seed=first_seed + i)
        O, A, R, Te, Tr = [obs], [], [], [], []
        state, start = None, True
        while True:
            a, state = ctrl.predict(obs, state, episode_start=start, deterministic=True)
            start = False
            a = np.asarray(a, dtype=np.float32).reshape(env.action_space.shape)
            obs, r, term, trunc, _ = env.step(a)
            O.append(obs)
            A.append(a)
            R.append(r)
            Te.append(term)
            Tr.append(trunc)
            if term or trunc:
                break
        buffers.append(EpisodeBuffer(id=i, seed=first_seed + i, observations=O, actions=A,
                                     rewards=R, terminations=Te, truncations=Tr, infos={}))
    prov = {"task": task, "policy": policy, "episodes": episodes, "first_seed": first_seed,
            "scene_overrides": dict(SCENES[task]), "controller": settings,
            "eelenv_version": eelenv.__version__, "commit": _commit(), "env_id": ENV_ID}
    description = (f"{policy} rollouts on the eelenv task {task!r} ({ENV_ID}); episode i "
                   f"starts from reset(seed={first_seed} + i).\nprovenance: "
                   + json.dumps(prov, sort_keys=True))
    import warnings

    with warnings.catch_warnings():  # Minari asks for a contact e-mail; there is none
        warnings.filterwarnings("ignore", message=".*author_email", category=UserWarning)
        ds = minari.create_dataset_from_buffers(
            dataset_id=dataset_id(task, policy), buffer=buffers, env=env, eval_env=env.spec,
            algorithm_name=policy, description=description, author="eelenv",
            code_permalink="eelenv.training.datasets")
    env.close()
    return ds


def _set_root(root: str | None) -> None:
    if root is not None:
        import os

        os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())


def provenance(dataset: Any) -> dict[str, Any]:
    """The provenance JSON recorded in a dataset's description."""
    text = dataset.storage.metadata.get("description") or ""
    marker = "\nprovenance: "
    if marker not in text:
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} has no provenance record")
    return json.loads(text.split(marker, 1)[1])


def replay(dataset: Any, episode: int) -> tuple[np.ndarray, np.ndarray]:
    """Step the dataset's own env (``recover_environment``) with episode ``episode``'s
    actions from its recorded seed; returns the observations and rewards it gives."""
    ep = next(iter(dataset.iterate_episodes([episode])))
    seed = dataset.storage.get_episode_metadata([episode])
    seed = next(iter(seed))["seed"]
    env = dataset.recover_environment()
    obs, _ = env.reset(seed=int(seed))
    observations, rewards = [obs], []
    for a in ep.actions:
        obs, r, *_ = env.step(a)
        observations.append(obs)
        rewards.append(r)
    env.close()
    return np.array(observations), np.array(rewards)


def main(argv: Sequence[str] | None = None) -> int:
    from eelenv.tasks import SCENES

    ap = argparse.ArgumentParser(prog="python -m eelenv.training.datasets",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", choices=[*SCENES, "all"], default="all",
                    help="named task (default: %(default)s)")
    ap.add_argument("--policy", choices=[*POLICIES, "all"], default="all",
                    help="the controller recorded (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=32,
                    help="episodes (default: %(default)s)")
    ap.add_argument("--first-seed", type=int, default=FIRST_SEED,
                    help="episode i starts from reset(seed=FIRST_SEED + i) "
                         "(default: %(default)s)")
    ap.add_argument("--root", default=None,
                    help="Minari dataset folder (default: MINARI_DATASETS_PATH or ~/.minari)")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be at least 1")
    tasks = list(SCENES) if args.task == "all" else [args.task]
    policies = list(POLICIES) if args.policy == "all" else [args.policy]
    for task in tasks:
        for policy in policies:
            ds = make_dataset(task, policy, args.episodes, args.first_seed, args.root)
            print(f"wrote {ds.spec.dataset_id}: {ds.total_episodes} episodes, "
                  f"{ds.total_steps} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
