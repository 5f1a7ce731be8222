"""Shared by the benchmarks: median wall time, checking where the report goes (before
the work) and writing it."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_json
from ..validation import check_out_dir


def median_time(fn: Callable[[], Any], repeats: int = 3) -> tuple[float, Any]:
    """(median seconds over ``repeats`` calls after one warm-up call, its value)."""
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def nonlinear_rung_ids() -> list[str]:
    """The ids of the task ladder's nonlinear rungs, in ladder order."""
    from ..tasks import LADDER, scene_of

    return [r.id for r in LADDER if scene_of(r.scene).dynamics == "nonlinear"]


def write_report(out: str | None, report: Any) -> None:
    """Write ``report`` as JSON atomically (``out`` None: nothing) and say where."""
    if out:
        atomic_write_json(out, report)
        print(f"\nwrote {out}")


def check_report_path(out: str | None) -> None:
    """Before the work: the folder of the report ``out`` (the command's ``--out``) can
    be created and written, else ``ValueError`` naming ``--out`` (``out`` None: nothing
    is written, nothing to check)."""
    if out:
        check_out_dir(Path(out).parent, "--out")
