"""Knife edges: which held-out episodes of the reference controllers flip with rounding.

A reference episode on a knife edge is held on one machine and lost on another (a
different BLAS, another thread count, a compiler's summation order), and a score
normalised by a recomputed reference would move with it. The shipped references
(:mod:`eelenv.baselines.references`) fix the scores; this benchmark measures how
fragile each reference controller's outcomes are, per rung, on the 32 held-out seeds:

* **perturbed start**: the episode run again from its start δθ moved by 1e-12 rad (a
  fixed random direction per seed, the same flow): rounding's size, not a new task;
* **two BLAS threads**: the episode run again in a process with
  ``OPENBLAS_NUM_THREADS=2`` (and ``OMP_NUM_THREADS=2``), which sums the batched
  products in another order.

Each is compared with the shipped episodes (held ↔ lost: a flip), beside the plain
recomputation in this process (1 thread), whose flips are the machine's own drift. A
seed whose outcome flips under either is marked chaotic for that controller.

``python -m eelenv.bench.knife_edges --tasks ladder --out results/knife_edges.json``
writes the JSON and, beside it, the table docs/ladder.md shows (``knife_edges.md``;
``--no-markdown``: the JSON only, as ``eelenv tables --run`` writes it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The size of the start perturbation (rad, max over nodes).
PERTURBATION = 1e-12
#: The reference controllers measured.
CONTROLLERS = ("passive", "expert")


def _episodes(name: str, controller: str, seeds: Sequence[int], offset: float = 0.0
              ) -> list[bool]:
    """Held (True) or lost per episode of ``controller`` on the preset ``name``, from
    starts moved by ``offset`` (rad) in a fixed random direction per seed."""
    from eelenv.baselines.compare import build_controller
    from eelenv.baselines.references import reference_scores
    from eelenv.baselines.scoring import episode_metrics
    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    scene = scene_of(name)
    refs = reference_scores(scene, seeds)
    if isinstance(refs, str):
        raise RuntimeError(refs)
    ctrl = build_controller(scene, controller, refs["tuned"], name)
    shift = None
    if offset:
        n = build_task(scene).n
        z = np.random.default_rng(20261224).standard_normal((len(seeds), n))
        shift = offset * z / np.abs(z).max(axis=1, keepdims=True)
    r = episode_metrics(ctrl, scene, seeds, start_offset=shift)
    return [not bool(f) for f in r["failed"]]


def _flips(now: Sequence[bool], shipped: Sequence[bool], seeds: Sequence[int]
           ) -> list[int]:
    return [int(s) for s, a, b in zip(seeds, now, shipped) if a != b]


def _in_two_threads(name: str, controller: str, seeds: Sequence[int]) -> list[bool]:
    """:func:`_episodes` in a child process with two BLAS threads (fixed at its start)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2",
           "MKL_NUM_THREADS": "2"}
    cmd = [sys.executable, "-m", "eelenv.bench.knife_edges", "--worker", name, controller,
           ",".join(map(str, seeds))]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"the two-thread run of {controller} on {name} failed: "
                           f"{out.stderr.strip().splitlines()[-1:]}")
    return [bool(v) for v in json.loads(out.stdout.strip().splitlines()[-1])]


def shipped_sha(name: str) -> str:
    """The SHA-256 of the references shipped for the preset ``name`` (what a rung's
    flips are counted against: a rung measured against other references is stale)."""
    from eelenv.baselines.references import shipped_path

    return str(json.loads(shipped_path(name).read_text(encoding="utf-8")).get("sha256", ""))


def _resumed(out: Path | None, seeds: Sequence[int],
             shas: dict[str, str]) -> dict[str, Any]:
    """The rungs already measured in a report at ``out`` with these seeds, this
    perturbation and the same shipped references (``shas``: rung id -> SHA-256), which a
    run killed part-way resumes from; empty otherwise."""
    if out is None or not out.is_file():
        return {}
    try:
        old = json.loads(out.read_text())
    except (OSError, ValueError):
        return {}
    if (not isinstance(old, dict) or old.get("seeds") != list(seeds)
            or old.get("perturbation") != PERTURBATION
            or not isinstance(old.get("rungs"), dict)):
        return {}
    measured = old.get("references") if isinstance(old.get("references"), dict) else {}
    return {k: v for k, v in old["rungs"].items()
            if isinstance(v, dict) and set(v) == set(CONTROLLERS)
            and k in shas and measured.get(k) == shas[k]}


def run(names: Sequence[str], seeds: Sequence[int] | None = None, *,
        show: bool = True, out: Path | None = None, fresh: bool = False) -> dict[str, Any]:
    """The flips of every reference controller on every preset in ``names``.

    With ``out``, the report is written there (atomically) after each rung, and the
    rungs a previous run already measured there, with the same seeds and against the
    same shipped references (their SHA-256, kept per rung in ``report["references"]``),
    are kept, not rerun (``fresh``: every rung is measured again).
    """
    from eelenv.baselines.references import shipped_references
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.io import atomic_write_json
    from eelenv.progress import progress
    from eelenv.tasks import rung_of, scene_of

    seeds = tuple(DEFAULT_SEEDS if seeds is None else seeds)
    shas = {rung_of(n).id: shipped_sha(n) for n in names}
    done = {} if fresh else _resumed(out, seeds, shas)
    report: dict[str, Any] = {"seeds": list(seeds), "perturbation": PERTURBATION,
                              "rungs": {}, "references": {}}
    with progress(total=len(names) * len(CONTROLLERS), desc="knife edges", unit="run",
                  enabled=show) as bar:
        for name in names:
            rid = rung_of(name).id
            if rid in done:
                report["rungs"][rid] = done[rid]
                report["references"][rid] = shas[rid]
                bar.update(len(CONTROLLERS))
                continue
            shipped = shipped_references(scene_of(name), seeds)
            if shipped is None:
                raise ValueError(f"tasks: no shipped references for {name!r} on these seeds "
                                 "(python -m eelenv.baselines.references writes them)")
            rows = {}
            for c in CONTROLLERS:
                held = shipped[c].episode_held
                here = _flips(_episodes(name, c, seeds), held, seeds)
                moved = _flips(_episodes(name, c, seeds, PERTURBATION), held, seeds)
                threads = _flips(_in_two_threads(name, c, seeds), held, seeds)
                rows[c] = {"held_shipped": int(sum(held)), "flipped_here": here,
                           "flipped_perturbed": moved, "flipped_two_threads": threads,
                           "chaotic": sorted(set(moved) | set(threads) | set(here))}
                bar.update(1)
                bar.set_postfix_str(f"{name}: {c}")
            report["rungs"][rid] = rows
            report["references"][rid] = shas[rid]
            if out is not None:
                atomic_write_json(out, report)
    return report


def table(report: dict[str, Any]) -> str:
    """The report as the markdown table docs/ladder.md shows, with a line naming the
    ladder's rungs it does not cover yet (a run stopped part-way)."""
    from eelenv.tasks import LADDER

    n = len(report["seeds"])
    lines = ["| task | controller | held (shipped) | flips here (1 thread) | flips, start "
             f"+{report['perturbation']:g} | flips, 2 BLAS threads | chaotic seeds |",
             "|---|---|---|---|---|---|---|"]
    for rung, rows in report["rungs"].items():
        for c, r in rows.items():
            lines.append(f"| `{rung}` | {c} | {r['held_shipped']}/{n} | "
                         f"{len(r['flipped_here'])} | {len(r['flipped_perturbed'])} | "
                         f"{len(r['flipped_two_threads'])} | "
                         f"{', '.join(map(str, r['chaotic'])) or '—'} |")
    missing = [r.id for r in LADDER if r.id not in report["rungs"]]
    if missing:
        lines += ["", "Not measured yet: " + ", ".join(f"`{m}`" for m in missing)
                  + " (`python -m eelenv.bench.knife_edges --tasks ladder --out "
                  "docs/results/knife_edges.json --no-markdown` resumes the run)."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from eelenv.io import atomic_write_bytes, atomic_write_json
    from eelenv.tasks import LADDER, rung_of
    from eelenv.validation import check_out_dir

    ap = argparse.ArgumentParser(prog="python -m eelenv.bench.knife_edges",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["ladder"],
                    help="presets or ladder ids ('ladder': every rung)")
    ap.add_argument("--out", default="results/knife_edges.json",
                    help="the JSON report (the markdown table beside it)")
    ap.add_argument("--no-markdown", dest="markdown", action="store_false",
                    help="write the JSON only (docs/results: eelenv tables renders the "
                         "table in docs/ladder.md)")
    ap.add_argument("--fresh", action="store_true",
                    help="measure every rung again (default: resume the rungs already in "
                         "--out, measured against the same shipped references)")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:  # a child of _in_two_threads: print the held flags as JSON
        name, controller, seeds = args.worker
        print(json.dumps(_episodes(name, controller, [int(s) for s in seeds.split(",")])))
        return 0
    try:
        names = ([r.scene for r in LADDER] if args.tasks == ["ladder"]
                 else [rung_of(t).scene for t in args.tasks])
        out = Path(args.out)
        check_out_dir(out.parent, "--out")
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    rep = run(names, out=out, fresh=args.fresh)
    atomic_write_json(out, rep)
    if args.markdown:
        atomic_write_bytes(out.with_suffix(".md"), (table(rep) + "\n").encode())
    print(table(rep))
    print(f"\nwrote {out}" + (f" and {out.with_suffix('.md')}" if args.markdown else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
