"""The paper's sweeps (docs/model.md §6): their settings, grids and lines, and how to run them.

Every experiment is a list of independent *lines* (:class:`eelenv.sweeps.Line`,
one line = one :func:`~eelenv.experiments.lines.optimal_line` or
:func:`~eelenv.experiments.feasible.feasibility_line`) run by
:func:`eelenv.sweeps.run_sweep` — in parallel, locally or on Dask — and journalled
to a JSON Lines file as they finish, so a killed run resumes. Each experiment
function returns the journal's records post-processed (:mod:`.post`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..sweeps import Line, SweepResult, run_sweep
from ..validation import check_choice
from .post import crossovers, jumps_of, nesting_violations, point_columns, segments_of

__all__ = ["BOUND_SETS", "EXPERIMENTS", "PAPER", "alpha", "alpha_lines", "branches",
           "branches_lines", "buoyancy", "buoyancy_lines", "default_out", "feasibility",
           "feasibility_lines", "moment_bound", "moment_bound_lines"]

#: Paper settings of the optimal-control problem (docs/model.md §2.3).
PAPER: dict[str, Any] = {"eps": 0.01, "curvature_bound": 28.0, "moment_bound": math.inf,
                         "control_bound": 600.0, "intervals": 100, "degree": 3}
#: Bound sets of the feasibility diagram (docs/model.md §2.4): ℳ_b = 35, 𝒦_b = 13.
BOUND_SETS: dict[str, dict[str, float]] = {
    "B1": {"moment_bound": math.inf, "curvature_bound": math.inf},
    "B2": {"moment_bound": math.inf, "curvature_bound": 13.0},
    "B3": {"moment_bound": 35.0, "curvature_bound": math.inf},
    "B4": {"moment_bound": 35.0, "curvature_bound": 13.0},
}
# Tasks by import path (stable: a line's fingerprint, and so resuming, depends on it).
_OPTIMAL_LINE = "eelenv.experiments:optimal_line"
_FEASIBILITY_LINE = "eelenv.experiments:feasibility_line"


def _grid(lo: float, hi: float, step: float) -> list[float]:
    n = max(1, int(round(abs(hi - lo) / step)))
    return [float(v) for v in np.linspace(lo, hi, n + 1)]


def _path(name: str, lo: float, hi: float, step: float, **other: float
          ) -> list[dict[str, float]]:
    """An approach path: ``name`` from lo to hi (other parameters held)."""
    return [{name: v, **other} for v in _grid(lo, hi, step)]


#: Λ_D path up to the forward branch at large drag (the cold forward guess misses it).
def _forward_path(drag: float, quick: bool, **other: float) -> list[dict[str, float]]:
    return _path("drag", 5.0, drag, 50.0 if quick else 25.0, **other)


def _run(name: str, lines: list[Line], out: str | os.PathLike[str] | None, quick: bool,
         scheduler: Any, workers: int | None, progress: bool) -> SweepResult:
    path = Path(out) if out is not None else default_out(name, quick)
    return run_sweep(lines, out=path, scheduler=scheduler, workers=workers,
                     progress=progress, desc=name)


def default_out(name: str, quick: bool) -> Path:
    return Path("results") / ("quick" if quick else "") / f"{name}.jsonl"


def _common(res: SweepResult) -> dict[str, Any]:
    failed = {k: res.records[k].get("error") for k in res.failed}
    line_time = {k: r.get("elapsed") for k, r in res.records.items()}
    return {"out": str(res.out), "elapsed": res.elapsed, "computed": len(res.computed),
            "reused": len(res.reused), "failed_lines": failed, "line_time": line_time,
            "segments": segments_of(res)}


def branches_lines(*, quick: bool = False, drag_min: float = 5.0, drag_max: float = 400.0,
                   step: float | None = None, refine: float | None = None,
                   arrays: bool = True, spectrum: bool = True, **overrides: Any
                   ) -> list[Line]:
    """Lines of the Λ_D sweep: up from ``drag_min`` (forward), down from ``drag_max``."""
    step = step if step is not None else (50.0 if quick else 5.0)
    refine = refine if refine is not None else (10.0 if quick else 0.5)
    fixed = {**PAPER, "buoyancy": 0.0, "target_angle": math.pi, "alpha": math.inf,
             **overrides}
    up = _grid(drag_min, drag_max, step)
    common = {"parameter": "drag", "fixed": fixed, "refine": refine, "arrays": arrays,
              "spectrum": spectrum}
    return [Line("branches/up", _OPTIMAL_LINE, {**common, "values": up, "guess": "forward"}),
            Line("branches/down", _OPTIMAL_LINE,
                 {**common, "values": up[::-1], "guess": "reclining"})]


def branches(*, quick: bool = False, out: str | os.PathLike[str] | None = None,
             scheduler: Any = None, workers: int | None = None, progress: bool = True,
             **kw: Any) -> dict[str, Any]:
    """Both branches vs Λ_D at the paper settings (docs/model.md §2.3, Fig. 3a–c).

    The upward sweep starts forward at small Λ_D, the downward one reclining at
    ``drag_max`` (400); each is warm-started and labels every point. Keyword
    arguments go to :func:`branches_lines` (``drag_min, drag_max, step, refine,
    arrays, spectrum`` and overrides of the paper settings).

    Returns
    -------
    dict
        ``up`` / ``down``: columns (:func:`point_columns`) of each sweep; ``jumps``:
        per sweep, the located label flips; ``points``: the raw point records.
    """
    res = _run("branches", branches_lines(quick=quick, **kw), out, quick, scheduler,
               workers, progress)
    r = res.results
    return {**_common(res),
            "up": point_columns(r["branches/up"]["points"]) if "branches/up" in r else {},
            "down": point_columns(r["branches/down"]["points"]) if "branches/down" in r
            else {},
            "jumps": jumps_of(res),
            "points": {k: v["points"] for k, v in r.items()}}


def alpha_lines(*, quick: bool = False, drag: float = 300.0, alpha_min: float = 1e-2,
                alpha_max: float = 1e4, per_decade: int | None = None,
                refine: float | None = None, arrays: bool = True, spectrum: bool = False,
                **overrides: Any) -> list[Line]:
    """Lines of the α sweep at Λ_D = ``drag``, θ* = π, in log α.

    ``alpha/up`` starts from the passive filament at ``alpha_min`` (the least-effort
    posture when the head angle hardly matters); ``alpha/down`` from the reclining
    guess at ``alpha_max``; ``alpha/forward-down`` from the forward branch at
    ``alpha_max``, reached by a Λ_D walk.
    """
    per_decade = per_decade or (2 if quick else 8)
    refine = refine if refine is not None else (0.25 if quick else 0.02)
    decades = math.log10(alpha_max / alpha_min)
    vals = [float(v) for v in np.geomspace(alpha_min, alpha_max,
                                           int(round(decades * per_decade)) + 1)]
    fixed = {**PAPER, "drag": float(drag), "buoyancy": 0.0, "target_angle": math.pi,
             **overrides}
    common = {"parameter": "alpha", "fixed": fixed, "log": True, "refine": refine,
              "arrays": arrays, "spectrum": spectrum}
    return [Line("alpha/up", _OPTIMAL_LINE, {**common, "values": vals, "guess": "passive"}),
            Line("alpha/down", _OPTIMAL_LINE,
                 {**common, "values": vals[::-1], "guess": "reclining"}),
            Line("alpha/forward-down", _OPTIMAL_LINE,
                 {**common, "values": vals[::-1], "guess": "forward",
                  "approach": _forward_path(drag, quick, alpha=alpha_max)})]


def alpha(*, quick: bool = False, out: str | os.PathLike[str] | None = None,
          scheduler: Any = None, workers: int | None = None, progress: bool = True,
          **kw: Any) -> dict[str, Any]:
    """The α sweep at Λ_D = 300, θ* = π (docs/model.md §6, Fig. 3d): J, J_R, J_T and θ(1) vs α.

    Returns
    -------
    dict
        ``up`` / ``down`` columns (``value`` is α), ``jumps`` per sweep.
    """
    res = _run("alpha", alpha_lines(quick=quick, **kw), out, quick, scheduler, workers,
               progress)
    r = res.results
    return {**_common(res),
            **{k.split("/")[1]: point_columns(v["points"]) for k, v in r.items()},
            "jumps": jumps_of(res), "points": {k: v["points"] for k, v in r.items()}}


def buoyancy_lines(*, quick: bool = False, drag: float = 160.0, buoyancy_min: float = -20.0,
                   buoyancy_max: float = 60.0, step: float | None = None,
                   refine: float | None = None, arrays: bool = True, spectrum: bool = False,
                   **overrides: Any) -> list[Line]:
    """Lines of the Λ_B sweep at Λ_D = ``drag`` with 𝒰 = ∞: each start, both ways.

    Forward starts are reached by a Λ_D walk at Λ_B = 0, then a Λ_B walk to the
    line's first value; reclining starts are cold. A line's name gives its start
    *guess*, not the branch found: where the reclining branch does not exist (Λ_B ≲ −9
    at Λ_D = 160) the reclining guess lands forward; the point labels and the
    summary's ``segments`` say what was found.
    """
    step = step if step is not None else (20.0 if quick else 2.0)
    refine = refine if refine is not None else (5.0 if quick else 0.25)
    vals = _grid(buoyancy_min, buoyancy_max, step)
    fixed = {**PAPER, "control_bound": math.inf, "drag": float(drag),
             "target_angle": math.pi, "alpha": math.inf, **overrides}
    common = {"parameter": "buoyancy", "fixed": fixed, "refine": refine, "arrays": arrays,
              "spectrum": spectrum}
    lines = []
    for guess in ("forward", "reclining"):
        for way, v in (("up", vals), ("down", vals[::-1])):
            extra: dict[str, Any] = {}
            if guess == "forward":
                extra["approach"] = (_forward_path(drag, quick, buoyancy=0.0)
                                     + _path("buoyancy", 0.0, v[0], step))
            lines.append(Line(f"buoyancy/{guess}-{way}", _OPTIMAL_LINE,
                              {**common, "values": v, "guess": guess, **extra}))
    return lines


def buoyancy(*, quick: bool = False, out: str | os.PathLike[str] | None = None,
             scheduler: Any = None, workers: int | None = None, progress: bool = True,
             **kw: Any) -> dict[str, Any]:
    """Optimal postures at Λ_D = 160, 𝒰 = ∞, Λ_B swept both ways from both starts.

    Returns
    -------
    dict
        Columns per line (``value`` is Λ_B), ``jumps`` per line and ``crossovers``:
        where reclining becomes the cheaper branch (:func:`crossovers` over all lines).
    """
    res = _run("buoyancy", buoyancy_lines(quick=quick, **kw), out, quick, scheduler,
               workers, progress)
    r = res.results
    allpts = [p for v in r.values() for p in v["points"]]
    return {**_common(res), "lines": {k: point_columns(v["points"]) for k, v in r.items()},
            "jumps": jumps_of(res), "crossovers": crossovers(allpts),
            "points": {k: v["points"] for k, v in r.items()}}


def moment_bound_lines(*, quick: bool = False, drag: float = 300.0,
                       values: Sequence[float] | None = None,
                       starts: Sequence[str] = ("reclining", "forward"), max_iter: int = 500,
                       arrays: bool = True, spectrum: bool = False, **overrides: Any
                       ) -> list[Line]:
    """Lines of the ℳ sweep at Λ_D = ``drag``: from ℳ = ∞ down, on each branch.

    One line per start in ``starts`` (forward is reached by a Λ_D walk). A line stops
    after two consecutive failed points (past the smallest feasible ℳ); Ipopt is
    capped at ``max_iter`` iterations per attempt.
    """
    if values is None:
        values = ([math.inf, 30.0, 20.0, 8.0] if quick else
                  [math.inf, 60.0, 50.0, 40.0, 35.0, 32.5, 30.0, 27.5, 25.0, 22.5, 20.0,
                   17.5, 15.0, 12.5, 10.0, 9.0, 8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0])
    fixed = {**PAPER, "drag": float(drag), "buoyancy": 0.0, "target_angle": math.pi,
             "alpha": math.inf, "ipopt_options": {"max_iter": int(max_iter)}, **overrides}
    fixed.pop("moment_bound", None)
    for g in starts:
        check_choice(g, "starts[…]", ("forward", "reclining"))
    vals = [float(v) for v in values]
    return [Line(f"moment-bound/{g}", _OPTIMAL_LINE,
                 {"parameter": "moment_bound", "values": vals, "guess": g, "fixed": fixed,
                  "arrays": arrays, "spectrum": spectrum, "max_failures": 2,
                  **({"approach": _forward_path(drag, quick)} if g == "forward" else {})})
            for g in starts]


def moment_bound(*, quick: bool = False, out: str | os.PathLike[str] | None = None,
                 scheduler: Any = None, workers: int | None = None, progress: bool = True,
                 **kw: Any) -> dict[str, Any]:
    """The moment bound ℳ varied at Λ_D = 300 (docs/model.md §6): J(ℳ), shapes, M, u, κ.

    Returns
    -------
    dict
        Columns per line (``value`` is ℳ) and ``smallest_feasible``: per line, the
        smallest ℳ with a successful solve.
    """
    res = _run("moment-bound", moment_bound_lines(quick=quick, **kw), out, quick, scheduler,
               workers, progress)
    r = res.results
    smallest = {}
    for k, v in r.items():
        ok = [p["value"] for p in v["points"] if p["success"]]
        smallest[k] = min(ok) if ok else math.nan
    return {**_common(res), "lines": {k: point_columns(v["points"]) for k, v in r.items()},
            "smallest_feasible": smallest, "jumps": jumps_of(res),
            "points": {k: v["points"] for k, v in r.items()}}


def feasibility_lines(*, quick: bool = False, drags: Sequence[float] | None = None,
                      buoyancies: Sequence[float] | None = None,
                      target_angles: Sequence[float] | None = None,
                      head_xs: Sequence[float] | None = None, head_y: float = 0.5,
                      control_bound: float = math.inf, max_iter: int = 500,
                      arrays: bool = False, **overrides: Any) -> list[Line]:
    """One line per (head x(1), Λ_B, θ*), sweeping Λ_D over all bound sets.

    𝒰 = ``control_bound`` (∞: the sets bound only ℳ and 𝒦); Ipopt is capped at
    ``max_iter`` iterations per attempt.
    """
    if drags is None:
        drags = [50.0, 200.0] if quick else [0.0, 25.0, 50.0, 100.0, 150.0, 200.0, 250.0,
                                             300.0, 350.0, 400.0]
    if buoyancies is None:
        buoyancies = [0.0] if quick else [-20.0, 0.0, 20.0, 40.0]
    if target_angles is None:
        target_angles = ([math.pi / 2, math.pi] if quick else
                         [float(a) for a in np.linspace(math.pi / 4, 7 * math.pi / 4, 7)])
    if head_xs is None:
        head_xs = [0.0] if quick else [0.0, 0.15]
    fixed = {**PAPER, "control_bound": float(control_bound),
             "ipopt_options": {"max_iter": int(max_iter)}, **overrides}
    for k in ("moment_bound", "curvature_bound"):
        fixed.pop(k, None)
    lines = []
    for hx in head_xs:
        for lb in buoyancies:
            for th in target_angles:
                key = f"feasibility/x{hx:g}/B{lb:g}/theta{th:.4f}"
                lines.append(Line(key, _FEASIBILITY_LINE, {
                    "drags": [float(d) for d in drags], "buoyancy": float(lb),
                    "target_angle": float(th), "head_x": float(hx), "head_y": float(head_y),
                    "fixed": fixed, "arrays": arrays}))
    return lines


def feasibility(*, quick: bool = False, out: str | os.PathLike[str] | None = None,
                scheduler: Any = None, workers: int | None = None, progress: bool = True,
                **kw: Any) -> dict[str, Any]:
    """Feasibility diagram over (Λ_D, Λ_B, θ*) with x(1) = 0 (and 0.15), y(1) = 0.5.

    Returns
    -------
    dict
        ``table``: columns over all (line, Λ_D, set) records; ``counts``: feasible
        points per (x(1), set); ``violations``: grid points feasible under a tighter
        set but not under a looser one (should be empty).
    """
    res = _run("feasibility", feasibility_lines(quick=quick, **kw), out, quick, scheduler,
               workers, progress)
    pts = [p for v in res.results.values() for p in v["points"]]
    cols = point_columns(pts, refine=False)
    counts: dict[str, dict[str, int]] = {}
    for p in pts:
        c = counts.setdefault(f"x={p['head_x_target']:g}", {})
        c[p["set"]] = c.get(p["set"], 0) + int(p["feasible"])
    return {**_common(res), "table": cols, "counts": counts,
            "violations": nesting_violations(pts), "points": pts}


EXPERIMENTS: dict[str, Callable[..., dict[str, Any]]] = {
    "branches": branches,
    "alpha": alpha,
    "buoyancy": buoyancy,
    "moment-bound": moment_bound,
    "feasibility": feasibility,
}
