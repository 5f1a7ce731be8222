"""``eelenv sweep NAME [--quick] [--out PATH] [--scheduler ADDR] [--workers N]
[--no-progress]``: run the paper's sweeps and summarise them.

NAME is one of ``branches, alpha, buoyancy, moment-bound, feasibility`` or ``all``.
``--out`` is the journal (default ``results[/quick]/NAME.jsonl``; a directory for
``all``); a summary of the located jumps and crossovers is printed and written next
to it as ``NAME.summary.json``. Rerunning the same command reuses every finished
line. Scripts that call these functions with ``workers > 1`` need the usual
``if __name__ == "__main__":`` guard. ``python -m eelenv.experiments`` is the same
command.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..io import atomic_write_bytes
from ..sweeps import check_journal, to_jsonable
from ..validation import check_int, check_out_dir
from .paper import EXPERIMENTS, default_out

__all__ = ["build_parser", "main", "run", "summary"]


def summary(name: str, data: Mapping[str, Any]) -> dict[str, Any]:
    """The located jumps / crossovers of an experiment, without the point data."""
    keep = ("out", "elapsed", "computed", "reused", "failed_lines", "line_time", "jumps",
            "segments", "crossovers", "smallest_feasible", "counts", "violations")
    s: dict[str, Any] = {"experiment": name}
    s.update({k: data[k] for k in keep if k in data})
    return to_jsonable(s)


def _write_json(path: Path, obj: Any) -> None:
    """The summary file, atomically (NaN and ∞ as JSON's NaN/Infinity, UTF-8)."""
    atomic_write_bytes(path, json.dumps(to_jsonable(obj), indent=1, allow_nan=True,
                                        ensure_ascii=False).encode("utf-8"))


def _print_summary(s: Mapping[str, Any]) -> None:
    print(f"== {s['experiment']}: {s.get('computed', 0)} line(s) computed, "
          f"{s.get('reused', 0)} reused, {s.get('elapsed', 0.0):.1f} s -> {s.get('out')}")
    for k, err in (s.get("failed_lines") or {}).items():
        print(f"   FAILED {k}: {err}")
    for k, seg in (s.get("segments") or {}).items():
        path = ", ".join(f"{g['branch']} [{g['from']:.6g} … {g['to']:.6g}]"
                         for g in seg["branch"])
        bad = [g for g in seg["admissible"] if not g["admissible"]]
        lost = ("; NOT admissible in " + ", ".join(f"[{g['from']:.6g} … {g['to']:.6g}]"
                                                   for g in bad)) if bad else ""
        print(f"   {k}: {path}{lost}")
    for k, js in (s.get("jumps") or {}).items():
        for j in js:
            kind = "continuous change" if j["continuous"] else "jump"
            print(f"   {k}: {kind} {j['from']} -> {j['to']} in "
                  f"[{j['interval'][0]:.6g}, {j['interval'][1]:.6g}] "
                  f"(max|Δθ| = {j['distance']:.3g} rad, coarse step {j['step']:.3g}"
                  f"{' decades' if j.get('log') else ''})")
        if not js:
            print(f"   {k}: no jump")
    for c in s.get("crossovers") or []:
        print(f"   crossover at {c['value']:.6g} (between {c['between']}): "
              f"{c['cheaper_after']} cheaper above")
    if "smallest_feasible" in s:
        for k, v in s["smallest_feasible"].items():
            print(f"   {k}: smallest ℳ solved = {v:g}")
    if "counts" in s:
        for k, c in s["counts"].items():
            print(f"   feasible points at {k}: {c}")
        print(f"   nesting violations (tighter feasible, looser not): "
              f"{len(s.get('violations', []))}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="eelenv sweep",
        description="Regenerate the paper's sweep data (docs/model.md §6) as resumable journals, "
                    "and print and write a summary of the located jumps and crossovers.")
    ap.add_argument("name", help=f"the experiment: one of {sorted(EXPERIMENTS)}, or 'all'")
    ap.add_argument("--quick", action="store_true",
                    help="coarse, fast grids (the CI pass; journals under results/quick/)")
    ap.add_argument("--out", default=None,
                    help="journal file (a directory for 'all'); default "
                         "results[/quick]/NAME.jsonl. A rerun reuses its finished lines")
    ap.add_argument("--scheduler", default=None,
                    help="address of a Dask scheduler to run the lines on (default: local)")
    ap.add_argument("--workers", type=int, default=None,
                    help="number of local worker processes (default: one per CPU)")
    ap.add_argument("--no-progress", dest="progress", action="store_false",
                    help="do not show a progress bar")
    return ap


def run(name: str, *, quick: bool = False, out: str | os.PathLike[str] | None = None,
        scheduler: str | None = None, workers: int | None = None,
        progress: bool = True) -> dict[str, dict[str, Any]]:
    """Run one experiment (or ``"all"``), write summaries; returns ``{name: data}``."""
    if name != "all" and name not in EXPERIMENTS:
        raise ValueError(f"experiment name must be one of {sorted(EXPERIMENTS)} or 'all', "
                         f"got {name!r}")
    if workers is not None:
        workers = check_int(workers, "workers", lo=1)
    names = list(EXPERIMENTS) if name == "all" else [name]
    paths = {}
    for n in names:  # every journal's folder and file checked before any work
        if name == "all":
            base = Path(out) if out is not None else default_out(n, quick).parent
            path = base / f"{n}.jsonl"
        else:
            path = Path(out) if out is not None else default_out(n, quick)
        check_out_dir(path.parent, "--out")
        check_journal(path)
        paths[n] = path
    results = {}
    for n, path in paths.items():
        data = EXPERIMENTS[n](quick=quick, out=path, scheduler=scheduler, workers=workers,
                              progress=progress)
        s = summary(n, data)
        _write_json(path.with_name(path.stem + ".summary.json"), s)
        _print_summary(s)
        results[n] = data
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """``eelenv sweep NAME [--quick] [--out PATH] ...``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        res = run(args.name, quick=args.quick, out=args.out, scheduler=args.scheduler,
                  workers=args.workers, progress=args.progress)
    except ValueError as e:
        print(f"eelenv sweep: error: {e}", file=sys.stderr)
        return 2
    return 0 if all(not d.get("failed_lines") for d in res.values()) else 1
