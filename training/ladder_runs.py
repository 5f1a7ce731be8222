"""Run a plan of (algorithm, rung, seed) training runs, resumably, then aggregate them.

    python -m eelenv.training.ladder_runs --algos ppo sac td3 --rungs GardenEelForward-v0 \\
        --seeds 0 1 2 --timesteps 1e5 --eval-freq 5e3 --out runs/ladder-small

Each run is its own ``python -m eelenv.training.train`` process in
``OUT/<algo>/<rung>/seed<k>``: one at a time by default, ``--workers N`` at a time, or
each as a task on a Dask cluster (``--scheduler ADDRESS``, the sweeps' executor:
:func:`eelenv.workers.executor`), so a cluster runs the plan in the time of its longest
run. A run ends when the process that started it does, even by ``kill -9`` (the plan,
a local worker or a Dask worker); a task whose Dask worker dies is run again by
another worker, and resumes from the run's checkpoint. A run whose ``summary.json``
reports at least the plan's steps is skipped; one with a checkpoint is continued with ``--resume``
(a killed plan, re-run with the same arguments, loses at most the current run's
steps since its last checkpoint); a larger ``--timesteps`` extends finished runs.
A run that fails is reported (its exit status) and the plan goes on; the command
exits 1 if any failed. ``--archive DIR`` copies each finished run's record
(``summary.json``, ``eval.csv``: :mod:`eelenv.training.archive`) into ``DIR`` as
soon as it finishes, so the plan's results outlive the run folders. At the end
:mod:`eelenv.training.aggregate` scores the plan's finished runs into
``OUT/aggregate`` (``--no-aggregate``: not).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from eelenv.validation import int_arg
from eelenv.workers import die_with_parent

from .config import MAX_TIMESTEPS

__all__ = ["build_parser", "execute", "main", "plan", "run_dir", "status"]

#: A step count on the command line: a whole number ≥ 0 (1e5 or 100000).
_WHOLE = int_arg(lo=0)


def run_dir(out: str | Path, algo: str, rung: str, seed: int) -> Path:
    """The folder of one run of the plan."""
    return Path(out) / algo / rung / f"seed{seed}"


def status(run: Path, timesteps: int | None) -> str:
    """"done" (summary with ≥ ``timesteps`` steps), "resume" (a checkpoint) or "new"."""
    from .train import CHECKPOINT, PREVIOUS

    summary = run / "summary.json"
    if summary.exists():
        try:
            steps = int(json.loads(summary.read_text())["steps"])
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{summary}: not a summary.json of train.py ({e!r})") from None
        if timesteps is None or steps >= timesteps:
            return "done"
    if (run / CHECKPOINT).exists() or (run / PREVIOUS).exists():
        return "resume"
    return "new"


def plan(algos: Sequence[str], rungs: Sequence[str], seeds: Sequence[int]
         ) -> list[tuple[str, str, int]]:
    """Every (algorithm, rung id, seed), checked: ``ValueError`` naming the flag."""
    from eelenv.tasks import rung_of

    from .algos import ALGOS

    for a in algos:
        if a not in ALGOS:
            raise ValueError(f"--algos: {a!r} is not one of {ALGOS}")
    ids = []
    for r in rungs:
        try:
            ids.append(rung_of(r).id)
        except ValueError as e:
            raise ValueError(f"--rungs: {e}") from None
    if any(s < 0 for s in seeds):
        raise ValueError(f"--seeds: seeds must be non-negative, got {list(seeds)}")
    for flag, v in (("--algos", algos), ("--rungs", ids), ("--seeds", seeds)):
        if not v or len(set(v)) != len(v):
            raise ValueError(f"{flag}: give each value once, got {list(v)}")
    return [(a, r, s) for a in algos for r in ids for s in seeds]


def _command(args: argparse.Namespace, algo: str, rung: str, seed: int, run: Path
             ) -> list[str]:
    """The train command of one run (``--resume`` is added when it starts: :func:`execute`)."""
    cmd = [sys.executable, "-m", "eelenv.training.train", "--algo", algo, "--scene", rung,
           "--seed", str(seed), "--out", str(run), "--no-progress",
           "--threads", str(args.threads)]
    for flag, v in (("--timesteps", args.timesteps), ("--eval-freq", args.eval_freq),
                    ("--eval-episodes", args.eval_episodes),
                    ("--checkpoint-freq", args.checkpoint_freq)):
        if v is not None:
            cmd += [flag, str(v)]
    if args.hyperparams_dir is not None:
        cmd += ["--hyperparams", str(Path(args.hyperparams_dir) / f"{algo}.yml")]
    return cmd


def execute(cmd: Sequence[str], run: str, timesteps: int | None) -> int:
    """Run one training run to its end: its exit status. Whether it resumes is decided
    here, when it starts (a task run again after its worker died finds the checkpoint
    the killed run left). The train process dies with the process running this."""
    st = status(Path(run), timesteps)
    if st == "done":
        return 0
    full = [*cmd, *(["--resume"] if st == "resume" else [])]
    return subprocess.run(full, check=False,
                          preexec_fn=functools.partial(die_with_parent, os.getpid())
                          ).returncode


def _archive(run: Path, into: str, head: str) -> str | None:
    """Archive one finished run; a refusal (a different record there) is returned."""
    from .archive import archive

    try:
        done = archive([run], into)
    except ValueError as e:
        print(f"{head}: NOT ARCHIVED: {e}", flush=True)
        return f"{run} (not archived: {e})"
    if done["written"]:
        print(f"{head}: archived into {done['written'][0]}", flush=True)
    return None


def build_parser() -> argparse.ArgumentParser:
    """The ``eelenv ladder-runs`` command line."""
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.ladder_runs",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--algos", nargs="+", required=True, metavar="ALGO")
    ap.add_argument("--rungs", nargs="+", required=True, metavar="RUNG",
                    help="ladder ids or scene names")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], metavar="SEED")
    ap.add_argument("--out", required=True, metavar="DIR")
    ap.add_argument("--timesteps", type=int_arg(lo=0, hi=MAX_TIMESTEPS), default=None,
                    metavar="N",
                    help="env steps per run (default: each YAML's n_timesteps)")
    ap.add_argument("--eval-freq", type=_WHOLE, default=None, metavar="N")
    ap.add_argument("--eval-episodes", type=int, default=None, metavar="N")
    ap.add_argument("--checkpoint-freq", type=_WHOLE, default=None, metavar="N")
    ap.add_argument("--hyperparams-dir", default=None, metavar="DIR",
                    help="a folder of <algo>.yml files (default: training/hyperparams)")
    ap.add_argument("--threads", type=int, default=1, metavar="N",
                    help="torch threads of each run (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=1, metavar="N",
                    help="runs at a time on this machine (default: %(default)s)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a Dask scheduler: run each run as a task on that cluster")
    ap.add_argument("--archive", default=None, metavar="DIR",
                    help="copy each finished run's record into DIR (e.g. docs/runs/ladder)")
    ap.add_argument("--dry-run", action="store_true", help="print what would run")
    ap.add_argument("--no-aggregate", action="store_true")
    return ap


def _run_jobs(jobs: list[tuple[str, Path, list[str]]], args: argparse.Namespace,
              counts: dict[str, int], failed: list[str]) -> None:
    """Start or resume every run of ``jobs`` (head, run folder, command), ``--workers`` at
    a time or on the ``--scheduler``'s cluster; a failed run is counted and listed in
    ``failed``, a finished one archived (``--archive``)."""
    import concurrent.futures as cf

    from eelenv.workers import executor

    with executor(args.scheduler, args.workers) as (ex, _):
        futures = {ex.submit(execute, cmd, str(run), args.timesteps): (head, run)
                   for head, run, cmd in jobs}
        for fut in cf.as_completed(futures):
            head, run = futures[fut]
            try:
                rc = fut.result()
            except Exception as exc:  # the task itself failed (not the run)
                rc, why = -1, f"{type(exc).__name__}: {exc}"
            else:
                why = f"exit {rc}"
            if rc != 0:
                counts["failed"] += 1
                failed.append(f"{run} ({why})")
                print(f"{head}: FAILED ({why})", flush=True)
                continue
            print(f"{head}: finished", flush=True)
            if args.archive is not None:
                refused = _archive(run, args.archive, head)
                if refused:
                    counts["failed"] += 1
                    failed.append(refused)


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        todo = plan(args.algos, args.rungs, args.seeds)
    except ValueError as e:
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    if args.workers < 1 or args.threads < 1:
        ap.exit(2, f"{ap.prog}: error: --workers and --threads must be at least 1\n")
    # absolute: a Dask worker runs in a folder of its own (it needs this filesystem)
    args.out = str(Path(args.out).resolve())
    if args.hyperparams_dir is not None:
        args.hyperparams_dir = str(Path(args.hyperparams_dir).resolve())
    counts: dict[str, int] = {"done": 0, "resume": 0, "new": 0, "failed": 0}
    failed: list[str] = []
    t0 = time.perf_counter()
    jobs = []  # (head, run, command) of every run to start or resume
    for i, (algo, rung, seed) in enumerate(todo, 1):
        run = run_dir(args.out, algo, rung, seed)
        st = status(run, args.timesteps)
        counts[st] += 1
        head = f"[{i}/{len(todo)}] {algo} {rung} seed {seed}"
        if st == "done":
            print(f"{head}: finished, skipped", flush=True)
            if args.archive is not None and not args.dry_run:
                refused = _archive(run, args.archive, head)
                if refused:
                    counts["failed"] += 1
                    failed.append(refused)
            continue
        cmd = _command(args, algo, rung, seed, run)
        print(f"{head}: {'resuming' if st == 'resume' else 'starting'}: {' '.join(cmd)}"
              + (" --resume" if st == "resume" else ""), flush=True)
        jobs.append((head, run, cmd))
    if jobs and not args.dry_run:
        _run_jobs(jobs, args, counts, failed)
    print(f"plan: {len(todo)} runs; {counts['done']} already finished, {counts['resume']} "
          f"resumed, {counts['new']} started, {counts['failed']} failed "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    for f in failed:
        print(f"  failed: {f}")
    if not args.dry_run and not args.no_aggregate:
        finished = [run_dir(args.out, a, r, s) for a, r, s in todo
                    if status(run_dir(args.out, a, r, s), args.timesteps) == "done"]
        if finished:
            from .aggregate import main as aggregate

            aggregate([*map(str, finished), "--out", str(Path(args.out) / "aggregate")])
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
