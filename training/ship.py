"""Ship a trained policy for a scene: pick it among runs, fold its normalisation, score it.

    python -m eelenv.training.ship runs/ladder/*/GardenEelWeak-v0/seed* [--dry-run]

The runs (``train.py`` folders, one scene) compete on their **validation** cost: the
lowest ``best_val_cost_rate`` of ``eval.csv``, the cost of the model kept in
``best/`` on the validation seeds (``callbacks.VALIDATION_SEEDS``). The held-out
seeds only report, so the choice does not look at the leaderboard's episodes.

The chosen ``best/model.zip`` is written to ``eelenv/data/<algo>_<scene>.zip`` with
its observation normalisation folded into the weights
(:func:`eelenv.policies.fold_policy_file`): stock ``SAC.load(path)`` (or PPO, TD3,
TQC, RecurrentPPO) acts on the env's raw observations. A policy of another
algorithm shipped for the same scene is replaced (said so). Both the unfolded and
the folded policy are scored on the held-out seeds the leaderboard's way
(:func:`eelenv.baselines.scoring.evaluate`: passive 0, the task's expert 1); they
differ only where VecNormalize's clip would have bound. ``<algo>_<scene>.command.txt``
records the runs, the choice, the commands and both scores.

The names that make the shipped files' names, ``algo`` and ``scene`` of the run's
``config.json``, must be known ones (:func:`eelenv.training.config.record_name`, as the
archive checks its records), so nothing is written outside DIR; a name that is not is
a ``ValueError`` naming the file and the field. The shipped files change together, once
the fold, both scores and the command file are done: the files replaced or removed are
kept until the last step has worked and put back if one fails, so a failed ship leaves
them the bytes they were.

The policy already shipped for the scene (any algorithm) competes too: it is
evaluated on the same validation seeds, and when none of the runs beats its cost
nothing is written (``--no-incumbent``: the runs alone). So shipping from a new
batch of runs cannot replace a better policy trained earlier.
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from eelenv.io import read_json_object

__all__ = ["choose", "incumbent", "main"]


def _candidate(run: Path) -> dict[str, Any]:
    cfg_path, csv_path = run / "config.json", run / "eval.csv"
    model = run / "best" / "model.zip"
    for p in (cfg_path, csv_path, model, run / "best" / "step.json", run / "summary.json"):
        if not p.exists():
            raise ValueError(f"{run}: no {p.relative_to(run)} (not a finished train.py run)")
    from .config import record_name

    cfg = read_json_object(cfg_path)
    # names that make the shipped files' names: known ones only (no path in them)
    algo = record_name(cfg.get("algo"), "algo", record=cfg_path, field="algo")
    scene = record_name(cfg.get("scene"), "scene", record=cfg_path, field="scene")
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows or "best_val_cost_rate" not in rows[-1]:
        raise ValueError(f"{csv_path}: no validation costs (best_val_cost_rate)")
    val = float(rows[-1]["best_val_cost_rate"])
    if not math.isfinite(val):
        raise ValueError(f"{csv_path}: validation cost {val} is not finite")
    return {"run": run, "algo": algo, "scene": scene, "seed": cfg.get("seed"),
            "scene_kwargs": cfg.get("scene_kwargs") or {}, "val_cost": val, "model": model,
            "config": cfg}


def choose(runs: Sequence[str | Path]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The run with the lowest validation cost, and every candidate (``ValueError``
    for runs of several scenes, of a modified scene, or unfinished)."""
    cands = [_candidate(Path(r)) for r in runs]
    if not cands:
        raise ValueError("give at least one run folder")
    scenes = {c["scene"] for c in cands}
    if len(scenes) != 1:
        raise ValueError(f"the runs are of several scenes: {sorted(scenes)}")
    if any(c["scene_kwargs"] for c in cands):
        raise ValueError("a run of a modified scene (scene_kwargs) is not the named task")
    return min(cands, key=lambda c: c["val_cost"]), cands


def incumbent(scene_name: str, data: Path) -> dict[str, Any] | None:
    """The policy shipped for ``scene_name`` in ``data`` with its validation cost, or
    None when there is none. Evaluated as train.py's validation evaluates a run."""
    from eelenv.baselines.scoring import evaluate
    from eelenv.policies import ALGOS, load_policy
    from eelenv.tasks import scene_of
    from eelenv.training.callbacks import VALIDATION_SEEDS

    found = [(a, data / f"{a}_{scene_name}.zip") for a in ALGOS
             if (data / f"{a}_{scene_name}.zip").exists()]
    if not found:
        return None
    if len(found) > 1:
        raise ValueError(f"{data}: several policies shipped for {scene_name!r}: "
                         f"{[p.name for _, p in found]}")
    algo, path = found[0]
    v = evaluate(load_policy(path), scene_of(scene_name), seeds=VALIDATION_SEEDS, kicks=0,
                 growth_rate=False, name=f"{algo} (shipped)", normalise_score=False)
    if v.status != "ok" or not math.isfinite(v.cost_rate):
        raise ValueError(f"{path}: the shipped policy's validation cost is {v.cost_rate} "
                         f"({v.status}: {v.note})")
    return {"algo": algo, "path": path, "val_cost": float(v.cost_rate)}


def _git_commit() -> str:
    """This checkout's commit, "+dirty" with uncommitted changes ("unknown" outside git)."""
    here = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                           text=True, check=False, cwd=here)
        d = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, check=False, cwd=here)
    except OSError:
        return "unknown"
    return (r.stdout.strip() or "unknown") + ("+dirty" if d.stdout.strip() else "")


def clip_binding(policy: Any, scene: Any, seeds: Sequence[int]) -> tuple[int, int]:
    """(steps where VecNormalize's clip binds, live steps) of ``policy`` (a
    :class:`~eelenv.policies.NormalizedPolicy` with statistics) on the episodes of
    ``seeds``: the steps on which the folded policy may act differently."""
    import numpy as np

    from eelenv.baselines.rollout import play
    from eelenv.envs.vector import GardenEelVectorEnv

    env = GardenEelVectorEnv(num_envs=len(seeds), scene=scene)
    try:
        obs, _ = env.reset(seed=list(seeds))
        bound = total = 0
        for s in play(policy, env, obs):
            z = np.abs((np.asarray(s.obs, dtype=np.float64) - policy.mean) / policy.std)
            bound += int((z.max(axis=1) > policy.clip_obs)[s.live].sum())
            total += int(s.live.sum())
    finally:
        env.close()
    return bound, total


def _record(run: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The run's ``summary.json`` and ``best/step.json``, with the entries the command
    file states checked (``ValueError`` naming the file and the entry)."""
    out = []
    for path, keys in ((run / "summary.json", ("steps", "train_seconds")),
                       (run / "best" / "step.json", ("step",))):
        rec = read_json_object(path)
        for k in keys:
            v = rec.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{path}: {k} {v!r} is not a finite number")
        out.append(rec)
    return out[0], out[1]


def _install(staged: Sequence[Path], data: Path, remove: Sequence[Path], keep: Path) -> None:
    """Move the ``staged`` files into ``data`` and delete ``remove``, all or nothing.

    Every file replaced or deleted is first copied into ``keep`` (a folder in ``data``);
    if a step fails, each is put back and the files that were new are removed, so the
    shipped files are the bytes they were, and the error is raised."""
    import os
    import shutil

    targets = [data / p.name for p in staged] + [p for p in remove
                                                 if p not in {data / q.name for q in staged}]
    saved: dict[Path, Path] = {}
    for i, dst in enumerate(targets):
        if dst.exists():
            saved[dst] = Path(shutil.copy2(dst, keep / f"{i}-{dst.name}"))
    try:
        for p in staged:
            os.replace(p, data / p.name)
        for p in remove:
            p.unlink(missing_ok=True)
    except BaseException:
        for dst in targets:
            if dst in saved:
                os.replace(saved[dst], dst)
            else:
                dst.unlink(missing_ok=True)
        raise


def _score_line(s: Any) -> str:
    lo, hi = s.score_ci
    return (f"score {s.score:.4g} [{lo:.4g}, {hi:.4g}], survival {s.survival:.2g}, "
            f"cost rate {s.cost_rate:.4g}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.ship",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN", help="train.py run folders, one scene")
    ap.add_argument("--data", default=None, metavar="DIR",
                    help="where to write (default: the package's eelenv/data)")
    ap.add_argument("--no-incumbent", action="store_true",
                    help="do not let the policy already shipped for the scene compete")
    ap.add_argument("--dry-run", action="store_true", help="choose and print only")
    args = ap.parse_args(argv)
    import eelenv

    data = Path(args.data) if args.data else Path(eelenv.__file__).resolve().parent / "data"
    try:
        best, cands = choose(args.runs)
        summary, step = _record(best["run"])
        held = None if args.no_incumbent else incumbent(best["scene"], data)
    except ValueError as e:
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    for c in sorted(cands, key=lambda c: c["val_cost"]):
        mark = "*" if c is best else " "
        print(f"{mark} {c['algo']:>12} seed {c['seed']}: validation cost {c['val_cost']:.5g}"
              f"  ({c['run']})")
    if held is not None:
        print(f"  {held['algo']:>12} shipped: validation cost {held['val_cost']:.5g}"
              f"  ({held['path']})")
        if held["val_cost"] <= best["val_cost"]:
            print(f"the shipped {held['path'].name} is as good or better on the validation "
                  f"seeds than every run given: it stays, nothing written")
            return 0
    if args.dry_run:
        return 0

    print(_ship(best, cands, held, summary, step, data))
    return 0


def _ship(best: dict[str, Any], cands: Sequence[dict[str, Any]], held: dict[str, Any] | None,
          summary: dict[str, Any], step: dict[str, Any], data: Path) -> str:
    """Fold, score and install the chosen run's policy under ``data`` (every shipped
    file changes only once all of it worked, and all together), replacing another
    algorithm's policy of the scene; returns the command file's text."""
    import tempfile

    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate
    from eelenv.io import atomic_write_bytes
    from eelenv.policies import (
        ALGOS,
        LEGACY_SIDECAR_SUFFIX,
        fold_policy_file,
        load_policy,
        sidecar_path,
    )
    from eelenv.tasks import scene_of
    from eelenv.training.callbacks import VALIDATION_SEEDS

    from .config import inside

    scene_name, algo = best["scene"], best["algo"]
    record = best["run"] / "config.json"
    dst = inside(data, f"{algo}_{scene_name}.zip", record=record, field="algo, scene")
    replaced = [other for other in ALGOS
                if other != algo and (data / f"{other}_{scene_name}.zip").exists()]
    remove = [inside(data, p.name, record=record, field="scene")
              for other in replaced
              for p in (data / f"{other}_{scene_name}.zip",
                        sidecar_path(data / f"{other}_{scene_name}.zip"),
                        data / f"{other}_{scene_name}{LEGACY_SIDECAR_SUFFIX}",
                        data / f"{other}_{scene_name}.command.txt")]
    # the same algorithm's sidecar under its name from before the rename goes too
    remove.append(inside(data, f"{algo}_{scene_name}{LEGACY_SIDECAR_SUFFIX}", record=record,
                         field="algo, scene"))
    commit = _git_commit()  # before this command changes eelenv/data (not "+dirty" for that)
    scene = scene_of(scene_name)
    unfolded = load_policy(best["model"])
    # fold, score and write the command file in a temporary folder; the shipped files
    # change only once all of it worked, and all together (_install)
    with tempfile.TemporaryDirectory(dir=data, prefix=".ship-") as tmp:
        staged = fold_policy_file(best["model"], Path(tmp) / dst.name)
        raw = evaluate(unfolded, scene, seeds=DEFAULT_SEEDS, kicks=0, growth_rate=False,
                       name="unfolded")
        folded = evaluate(load_policy(staged), scene, seeds=DEFAULT_SEEDS, kicks=0,
                          growth_rate=False, name="folded")
        bound, live = clip_binding(unfolded, scene, DEFAULT_SEEDS)
        text = _command_text(best, cands, held, summary, step, commit=commit, dst=dst,
                             raw=raw, folded=folded, bound=bound, live=live,
                             clip_obs=unfolded.clip_obs, validation=VALIDATION_SEEDS,
                             held_out=DEFAULT_SEEDS)
        command = Path(tmp) / dst.with_suffix(".command.txt").name
        atomic_write_bytes(command, text.encode())
        keep = Path(tmp) / "replaced"
        keep.mkdir()
        _install([staged, sidecar_path(staged), command], data, remove, keep)
    for other in replaced:
        print(f"replaced the {other} policy shipped for {scene_name!r} "
              f"({other}_{scene_name}.zip)")
    return text


def _command_text(best: dict[str, Any], cands: Sequence[dict[str, Any]],
                  held: dict[str, Any] | None, summary: dict[str, Any],
                  step: dict[str, Any], *, commit: str, dst: Path, raw: Any, folded: Any,
                  bound: int, live: int, clip_obs: float, validation: Sequence[int],
                  held_out: Sequence[int]) -> str:
    """The ``<algo>_<scene>.command.txt`` of a ship: the runs, the choice, the commands
    and both scores."""
    scene_name, algo = best["scene"], best["algo"]
    cfg = best["config"]
    train_cmd = f"python -m eelenv.training.train --algo {algo} --scene {scene_name}"
    for flag, key in (("--seed", "seed"), ("--timesteps", "timesteps"),
                      ("--n-envs", "n_envs"), ("--eval-freq", "eval_freq"),
                      ("--eval-episodes", "eval_episodes"),
                      ("--checkpoint-freq", "checkpoint_freq"),
                      ("--hyperparams", "hyperparams"), ("--out", "out")):
        if cfg.get(key) is not None:
            v = cfg[key]
            train_cmd += f" {flag} {v:g}" if isinstance(v, (int, float)) else f" {flag} {v}"
    val = f"{validation[0]}-{validation[-1]}"
    ranked = sorted(cands, key=lambda c: c["val_cost"])
    lines = [
        f"{dst.name}: {algo} (stable-baselines3 / sb3-contrib) on the scene {scene_name!r}; "
        f"shipped at eelenv commit {commit}.",
        "",
        "Trained by (one of the runs below; hyperparameters: the YAML named, or "
        "training/hyperparams/<algo>.yml's entry for the rung):",
        "",
        f"    {train_cmd}",
        "",
        f"best/ saved at step {step['step']} of {summary['steps']} "
        f"({summary['train_seconds']:.0f} s of training incl. evaluations).",
        f"Chosen among these runs by the validation cost of their best/ model "
        f"(seeds {val}; never the held-out ones):",
        "",
        *[f"    {c['algo']} seed {c['seed']}: {c['val_cost']:.5g}"
          + ("  <- chosen" if c is best else "") for c in ranked],
        *([] if held is None else
          [f"    the policy shipped before ({held['path'].name}): {held['val_cost']:.5g}"]),
        "",
        "Shipped with the observation normalisation folded into the weights by",
        "",
        f"    python -m eelenv.training.ship {' '.join(str(c['run']) for c in cands)}",
        "",
        f"Held-out seeds ({held_out[0]}-{held_out[-1]}), the leaderboard's score "
        "(passive 0, the task's expert 1):",
        f"    unfolded (VecNormalize with its clip): {_score_line(raw)}",
        f"    folded (this file):                    {_score_line(folded)}",
        f"VecNormalize's clip (|z| <= {clip_obs:g}), which the folded policy no "
        f"longer applies, binds on {bound} of {live} held-out steps of the unfolded policy.",
        "",
        "Load it with stock SB3 on the plain env, e.g.",
        "",
        f"    model = {algo.upper() if algo != 'recurrentppo' else 'RecurrentPPO'}"
        f".load('{dst.name}')",
        "",
        "or with eelenv.policies.load_policy(path) (no unpickling; checks the sidecar's "
        "SHA-256).",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
