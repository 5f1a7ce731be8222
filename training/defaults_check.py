"""SB3 with its library defaults on the hold tasks: does it beat doing nothing?

    python -m eelenv.training.defaults_check --out results/sb3_defaults
    python -m eelenv.training.defaults_check --algos ppo --tasks forward --steps 1e5

For every (algorithm, task, seed): ``ALGO("MlpPolicy", make_vec_env(ENV_ID, n_envs=4,
env_kwargs=task)).learn(steps)`` with no hyperparameter of ours, then the
deterministic policy scored by :func:`eelenv.baselines.scoring.evaluate` on the
held-out seeds, beside the zero action (the passive controller) and uniformly
random actions. torch runs on ``--threads`` threads (1 by default, as the training runs
do: SB3's small networks on a 2-core machine train 8-10x slower with torch's default
thread count; write ``torch.set_num_threads(1)`` before copying the line above). Each
run writes ``<algo>-<task>-<seed>.json`` atomically and is
skipped when that file exists, so a killed check resumes where it stopped. The
table prints cost rate, survival and the mean return H(1 − ĉ/C) (the env's return,
:func:`eelenv.dynamics.outcome.cost_rate_of_return`).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "run_one", "trivial_references"]

ALGOS = ("ppo", "sac")
TASKS = ("default", "forward")


def _ret(score: Any, scene: Any) -> float:
    return float(scene.horizon * (1.0 - score.cost_rate / scene.reward_clip))


def trivial_references(task: str, seeds: Sequence[int]) -> dict[str, Any]:
    """Zero action and uniformly random actions on the held-out seeds."""
    from eelenv.baselines import Passive, evaluate
    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    scene = scene_of(task)
    rng = np.random.default_rng(0)

    def random_policy(obs: np.ndarray) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, (np.atleast_2d(obs).shape[0], scene.actuators))

    out = {}
    for name, pol in (("zero", Passive(build_task(scene))), ("random", random_policy)):
        s = evaluate(pol, scene, seeds=seeds, kicks=0, growth_rate=False, name=name,
                     normalise_score=False)
        out[name] = {"cost_rate": s.cost_rate, "survival": s.survival,
                     "return": _ret(s, scene)}
    return out


def run_one(algo: str, task: str, seed: int, steps: int, seeds: Sequence[int],
            threads: int = 1) -> dict[str, Any]:
    """Train ``algo`` with SB3's defaults on ``task`` and score it (deterministic), with
    torch on ``threads`` threads."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    from eelenv.baselines import evaluate
    from eelenv.envs.registration import ENV_ID
    from eelenv.tasks import SCENES, scene_of

    torch.set_num_threads(threads)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    venv = make_vec_env(ENV_ID, n_envs=4, seed=seed, env_kwargs=dict(SCENES[task]))
    t0 = time.perf_counter()
    model = cls("MlpPolicy", venv, seed=seed, verbose=0)
    model.learn(int(steps))
    seconds = time.perf_counter() - t0
    scene = scene_of(task)
    s = evaluate(model, scene, seeds=seeds, kicks=0, growth_rate=False, name=algo,
                 normalise_score=False)
    return {"algo": algo, "task": task, "seed": seed, "steps": int(steps),
            "episodes": len(seeds), "threads": threads, "train_seconds": seconds,
            "cost_rate": s.cost_rate,
            "survival": s.survival, "return": _ret(s, scene)}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.defaults_check",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS,
                    help="algorithms (default: %(default)s)")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS,
                    help="named tasks of eelenv.tasks (default: %(default)s)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0],
                    help="training seeds (default: %(default)s)")
    ap.add_argument("--steps", type=float, default=1e5,
                    help="env steps per run (default: %(default)g)")
    ap.add_argument("--episodes", type=int, default=32,
                    help="held-out evaluation episodes (default: %(default)s)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (default: %(default)s; torch's own default is "
                         "several times slower for these networks)")
    ap.add_argument("--out", default="results/sb3_defaults",
                    help="folder of the per-run JSON (default: %(default)s)")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.episodes < 1 or args.threads < 1:
        ap.error("--steps, --episodes and --threads must be positive")
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.io import atomic_write_json

    seeds = DEFAULT_SEEDS[:args.episodes]
    out = Path(args.out)
    rows = []
    for task in args.tasks:
        ref_path = out / f"references-{task}-{args.episodes}.json"
        if ref_path.exists():
            refs = json.loads(ref_path.read_text())
        else:
            refs = trivial_references(task, seeds)
            atomic_write_json(ref_path, refs)
        for algo in args.algos:
            for seed in args.seeds:
                path = out / f"{algo}-{task}-{seed}.json"
                r = json.loads(path.read_text()) if path.exists() else None
                if r is not None and (r.get("steps"), r.get("episodes")) != (
                        int(args.steps), args.episodes):
                    print(f"{path}: made with other settings, running it again")
                    r = None
                if r is None:
                    print(f"training {algo} on {task}, seed {seed}, {args.steps:g} steps …",
                          flush=True)
                    r = run_one(algo, task, seed, int(args.steps), seeds, args.threads)
                    atomic_write_json(path, r)
                rows.append((task, algo, seed, r, refs))
    print(f"\n{'task':8} {'policy':10} {'seed':>4} {'cost':>7} {'surv':>6} {'return':>8}"
          f"  beats zero?")
    for task in args.tasks:
        refs = next(rf for t, *_, rf in rows if t == task) if rows else {}
        for name in ("zero", "random"):
            if name in refs:
                v = refs[name]
                print(f"{task:8} {name:10} {'':>4} {v['cost_rate']:7.3f} {v['survival']:6.2f}"
                      f" {v['return']:8.1f}")
        for t, algo, seed, r, rf in rows:
            if t == task:
                beats = r["return"] > rf["zero"]["return"]
                print(f"{task:8} {algo:10} {seed:>4} {r['cost_rate']:7.3f} {r['survival']:6.2f}"
                      f" {r['return']:8.1f}  {'yes' if beats else 'NO'}"
                      f"  ({r['train_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
