"""The paper's sweep data (SPEC §6): optimal postures along Λ_D, α, Λ_B, ℳ and the
feasibility diagram, as resumable parallel sweeps.

Every experiment is a list of independent *lines* run by :func:`eelenv.sweeps.run_sweep`
(one line = one warm-started continuation of :func:`eelenv.posture.control.optimal`
along one parameter; lines run in parallel, locally or on Dask), journalled to a JSON
Lines file as they finish, so a killed run resumes. Each point of a line records the
scalars of the posture (J, J_R, J_T, x(1), y(1), θ(1), branch label, max|M|, max|κ|,
max|u|, Ipopt status and time, the spectral abscissa of the linearised operator) and,
unless ``arrays=False``, its fields on the collocation nodes (σ, θ, κ, x, y, M, u), so
the figures can be drawn from the journal alone.

Branch jumps
------------
A line labels every point by the sign of x(1) (SPEC §2.3). Where two consecutive
successful points differ in label, or their shapes differ by more than ``jump_angle``
radians (max over σ of |Δθ|), the line bisects the step — warm-starting from the last
point before the change, so the refinement follows the old branch as far as it goes —
until the interval is shorter than ``refine``, and reports the interval
``[last on the old branch, first on the new one]``. If the shapes on both sides of the
final interval still differ by more than ``jump_angle`` it is a jump; otherwise the
change was steep but continuous (``"continuous": true``). Where the jump happens depends
on the path and step (SPEC §7), so each reported jump carries the step it was found with.

Command line
------------
``python -m eelenv.experiments NAME [--quick] [--out PATH] [--scheduler ADDR]
[--workers N] [--no-progress]`` with NAME in ``branches, alpha, buoyancy,
moment-bound, feasibility, all``. ``--out`` is the journal (default
``results[/quick]/NAME.jsonl``; a directory for ``all``); a summary of the located
jumps and crossovers is printed and written next to it as ``NAME.summary.json``.
Rerunning the same command reuses every finished line. Scripts that call these
functions with ``workers > 1`` need the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .sweeps import Line, SweepResult, run_sweep, to_jsonable

__all__ = [
    "EXPERIMENTS",
    "PAPER",
    "BOUND_SETS",
    "alpha",
    "branches",
    "buoyancy",
    "crossovers",
    "feasibility",
    "feasibility_line",
    "main",
    "moment_bound",
    "optimal_line",
    "point_columns",
    "segments",
]

#: Paper settings of the optimal-control problem (SPEC §2.3).
PAPER: dict[str, Any] = {"eps": 0.01, "curvature_bound": 28.0, "moment_bound": math.inf,
                         "control_bound": 600.0, "intervals": 100, "degree": 3}
#: Bound sets of the feasibility diagram (SPEC §2.4): ℳ_b = 35, 𝒦_b = 13.
BOUND_SETS: dict[str, dict[str, float]] = {
    "B1": {"moment_bound": math.inf, "curvature_bound": math.inf},
    "B2": {"moment_bound": math.inf, "curvature_bound": 13.0},
    "B3": {"moment_bound": 35.0, "curvature_bound": math.inf},
    "B4": {"moment_bound": 35.0, "curvature_bound": 13.0},
}
# Tasks by import path: this module may run as __main__ (python -m eelenv.experiments).
_OPTIMAL_LINE = "eelenv.experiments:optimal_line"
_FEASIBILITY_LINE = "eelenv.experiments:feasibility_line"
_ARRAYS = ("sigma", "theta", "kappa", "x", "y", "moment", "control")


# ----------------------------------------------------------------------------------
# One point
# ----------------------------------------------------------------------------------
def _solve(parameter: str, value: float, guess: Any, fixed: Mapping[str, Any]) -> Any:
    from .posture.control import optimal

    kw = dict(fixed)
    kw[parameter] = value
    drag = kw.pop("drag")
    return optimal(drag, guess=guess, **kw)


def _absmax(a: Any) -> float:
    return float(np.max(np.abs(a))) if a is not None and len(a) else math.nan


def _point(p: Any, parameter: str, value: float, *, arrays: bool, spectrum: bool,
           **flags: Any) -> dict[str, Any]:
    """The record of one optimal posture (scalars, optional fields and spectrum)."""
    rec: dict[str, Any] = {
        "parameter": parameter, "value": float(value),
        "drag": p.drag, "buoyancy": p.buoyancy,
        "success": bool(p.success), "status": p.status,
        "cost": p.cost, "running_cost": p.running_cost, "terminal_cost": p.terminal_cost,
        "head_x": p.head_x, "head_y": p.head_height, "head_angle": p.head_angle,
        "branch": p.branch, "admissible": bool(p.admissible),
        "max_moment": _absmax(p.moment), "max_kappa": _absmax(p.kappa),
        "max_control": _absmax(p.control),
        "iterations": int(p.iterations), "solve_time": float(p.solve_time),
        "guess": p.stats.guess if p.stats is not None else "",
        "warm_start": bool(p.stats is not None and p.stats.warm_start),
        "constraint_violation": (float(p.stats.constraint_violation) if p.stats is not None
                                 else math.nan),
    }
    for k in ("alpha", "target_angle", "moment_bound", "curvature_bound", "control_bound"):
        if k in p.params:
            rec[k] = float(p.params[k])
    rec.update(flags)
    if spectrum:
        rec.update(_spectrum(p))
    if arrays:
        for name in _ARRAYS:
            a = getattr(p, name)
            rec[name] = None if a is None else np.asarray(a, float).tolist()
    return rec


def _spectrum(p: Any) -> dict[str, Any]:
    """Spectral abscissa of the linearised operator about p (SPEC §3), M held fixed.

    The base shape of a collocation solution is piecewise polynomial, so the
    eigenvalues converge algebraically in the Chebyshev resolution: they are
    confirmed to 1e-6 between grids, and ``spectrum_ok`` says whether the leading
    four were.
    """
    if not p.success:
        return {"abscissa": math.nan, "spectrum_ok": False, "eigenvalues": []}
    from .posture import stability

    try:
        sp = stability(p, count=4, rtol=1e-6, max_n=256, modes=False)
    except (ValueError, np.linalg.LinAlgError) as e:
        return {"abscissa": math.nan, "spectrum_ok": False, "eigenvalues": [],
                "spectrum_message": str(e)}
    ev = [[float(z.real), float(z.imag)] for z in sp.eigenvalues[:4]]
    return {"abscissa": sp.abscissa, "spectrum_ok": bool(sp.success), "eigenvalues": ev,
            "spectrum_message": sp.message}


def _shape_distance(a: Any, b: Any) -> float:
    """max over σ of |θ_a − θ_b| (both on the collocation nodes of the same mesh)."""
    ta, tb = np.asarray(a.theta), np.asarray(b.theta)
    if ta.shape != tb.shape:
        s = np.linspace(0.0, 1.0, 201)
        ta, tb = a.at(s).theta, b.at(s).theta
    return float(np.max(np.abs(ta - tb)))


# ----------------------------------------------------------------------------------
# One line: warm-started continuation with jump refinement
# ----------------------------------------------------------------------------------
def optimal_line(parameter: str, values: Sequence[float], guess: str,
                 fixed: Mapping[str, Any], *,
                 approach: Sequence[Mapping[str, float]] | None = None,
                 log: bool = False, refine: float = 0.0, jump_angle: float = 1.0,
                 arrays: bool = True, spectrum: bool = True,
                 max_failures: int | None = None) -> dict[str, Any]:
    """Follow the optimal posture along ``values`` of ``parameter``, warm-started.

    Parameters
    ----------
    parameter : str
        Argument of :func:`eelenv.posture.control.optimal` to vary (``"drag"``,
        ``"alpha"``, ``"buoyancy"``, ``"moment_bound"``, …).
    values : sequence of float, shape (k,)
        Values in sweep order (up or down).
    guess : {"forward", "reclining", "passive"}
        Start of the first solve (``"passive"``: the passive filament at the first
        point's Λ); later solves start from the previous successful posture
        (primal-dual warm start). A failed warm solve is retried cold from the label
        of the last successful point.
    fixed : mapping
        The other arguments of ``optimal`` (``drag`` unless it is swept).
    approach : sequence of mapping, optional
        A path walked first, warm-started from ``guess``: each item overrides
        parameters (e.g. ``{"drag": 50.0, "buoyancy": 0.0}``) of the line's first
        point for one solve. It reaches a start on a branch a cold guess misses,
        e.g. the forward branch at large Λ_D (the cold forward guess lands
        elsewhere there). Not recorded as points; ``approach_ok`` says whether every
        step succeeded and ``start_branch`` where it arrived.
    log : bool
        Bisect jumps in log(value) (for α).
    refine : float
        Bisect a jump until the interval is shorter than this (in value, or in
        log10(value) when ``log``); 0 disables refinement.
    jump_angle : float
        max|Δθ| (rad) between consecutive points that counts as a jump.
    arrays, spectrum : bool
        Record the fields on the nodes / the stability spectrum of each point.
    max_failures : int, optional
        Stop after this many consecutive failed points (e.g. past the end of
        feasibility in a bound sweep).

    Returns
    -------
    dict
        ``points`` (list of point records in sweep order; refinement points have
        ``"refine": true``), ``jumps`` (list of ``{from, to, between, interval,
        distance, continuous, step}``), ``failures`` and ``elapsed``.
    """
    if guess not in ("forward", "reclining", "passive"):
        raise ValueError(f"guess must be 'forward', 'reclining' or 'passive', got {guess!r}")
    t0 = time.perf_counter()
    vals = [float(v) for v in values]
    if not vals:
        raise ValueError("values must not be empty")
    points: list[dict[str, Any]] = []
    jumps: list[dict[str, Any]] = []
    last = None  # last successful posture
    last_v = math.nan
    failures = consecutive = 0
    start: Any = guess
    if guess == "passive":
        from .posture import passive

        first = {**dict(fixed), parameter: vals[0]}
        start = passive(float(first["drag"]), float(first.get("buoyancy", 0.0)))
    approach_ok = True
    for step in approach or ():
        kw = {**dict(fixed), parameter: vals[0], **{k: float(v) for k, v in step.items()}}
        p = _solve("drag", float(kw["drag"]), start, kw)
        if p.success:
            start = p
        approach_ok = approach_ok and bool(p.success)
    start_branch = start.branch if not isinstance(start, str) else start

    def record(p: Any, v: float, **flags: Any) -> None:
        points.append(_point(p, parameter, v, arrays=arrays, spectrum=spectrum, **flags))

    for v in vals:
        p = _solve(parameter, v, last if last is not None else start, fixed)
        retried = False
        if not p.success and last is not None:
            p2 = _solve(parameter, v, last.branch, fixed)
            retried = True
            if p2.success:
                p = p2
        if not p.success:
            record(p, v, refine=False, retried=retried)
            failures += 1
            consecutive += 1
            if max_failures is not None and consecutive >= max_failures:
                break
            continue
        consecutive = 0
        if last is not None:
            d = _shape_distance(last, p)
            if p.branch != last.branch or d > jump_angle:
                jumps.append(_refine_jump(parameter, last, last_v, p, v, fixed, log=log,
                                          refine=refine, jump_angle=jump_angle,
                                          record=record))
        record(p, v, refine=False, retried=retried)
        last, last_v = p, v
    return {"parameter": parameter, "points": points, "jumps": jumps,
            "failures": failures, "approach_ok": approach_ok, "start_branch": start_branch,
            "elapsed": time.perf_counter() - t0}


def _refine_jump(parameter: str, lo: Any, a: float, hi: Any, b: float,
                 fixed: Mapping[str, Any], *, log: bool, refine: float, jump_angle: float,
                 record: Callable[..., None]) -> dict[str, Any]:
    """Bisect [a, b] (lo at a, hi at b) to the last point that stays on lo's branch."""
    step = abs(math.log10(b / a)) if log else abs(b - a)
    label_flip = lo.branch != hi.branch

    def width(x: float, y: float) -> float:
        return abs(math.log10(y / x)) if log else abs(y - x)

    while refine > 0 and width(a, b) > refine:
        m = math.sqrt(a * b) if log else 0.5 * (a + b)
        p = _solve(parameter, m, lo, fixed)
        if not p.success:
            p2 = _solve(parameter, m, lo.branch, fixed)
            p = p2 if p2.success else p
        if not p.success:  # cannot tell the side: shrink from the new-branch end
            record(p, m, refine=True, retried=True)
            b = m
            continue
        record(p, m, refine=True, retried=False)
        if label_flip:
            same = p.branch == lo.branch
        else:
            same = _shape_distance(p, lo) < _shape_distance(p, hi)
        if same:
            lo, a = p, m
        else:
            hi, b = p, m
    d = _shape_distance(lo, hi)
    return {"from": lo.branch, "to": hi.branch, "between": [a, b],
            "interval": sorted([a, b]), "location": math.sqrt(a * b) if log else 0.5 * (a + b),
            "distance": d, "continuous": bool(d <= jump_angle), "label_flip": label_flip,
            "step": step, "log": log, "cost_before": lo.cost, "cost_after": hi.cost}


# ----------------------------------------------------------------------------------
# Feasibility lines
# ----------------------------------------------------------------------------------
def feasibility_line(drags: Sequence[float], buoyancy: float, target_angle: float,
                     head_x: float, head_y: float, fixed: Mapping[str, Any], *,
                     bound_sets: Mapping[str, Mapping[str, float]] | None = None,
                     arrays: bool = False) -> dict[str, Any]:
    """Feasibility (Ipopt success) and cost along Λ_D for each bound set (SPEC §2.4).

    θ(0) = π/2, θ(1) = ``target_angle``, x(1) = ``head_x``, y(1) = ``head_y``, all hard.
    At each Λ_D the sets are solved from the tightest (𝓑₄) to the loosest (𝓑₁). Each
    set is warm-started from its own solution at the previous Λ_D and from the
    solutions of the tighter sets at this Λ_D (feasible for the looser set too), and
    the cheapest success is kept; only if none succeeds are the cold forward and
    reclining guesses tried. A point is *feasible* when an attempt succeeds, so a
    reported infeasible point means "no attempt converged", the usual numerical
    meaning of infeasibility. ``fixed`` may cap Ipopt (``ipopt_options``), which
    bounds the time an infeasible point costs.

    Returns
    -------
    dict
        ``points``: one record per (Λ_D, set) with ``feasible``, ``cost``, ``status``,
        ``attempts`` and ``guess`` (which start succeeded).
    """
    sets = dict(bound_sets or BOUND_SETS)
    order = sorted(sets, key=lambda k: _tightness(sets[k]), reverse=True)
    prev: dict[str, Any] = {}
    points = []
    t0 = time.perf_counter()
    for d in [float(v) for v in drags]:
        here: dict[str, Any] = {}
        for name in order:
            kw = {**dict(fixed), **dict(sets[name]), "buoyancy": float(buoyancy),
                  "target_angle": float(target_angle), "alpha": math.inf,
                  "head_x": float(head_x), "head_y": float(head_y), "drag": d}
            warm: list[tuple[str, Any]] = []
            if name in prev:
                warm.append(("previous drag", prev[name]))
            warm += [(f"solution of {k}", here[k]) for k in order
                     if k in here and _contains(sets[name], sets[k])]
            p, how, attempts = _best_of(warm, d, kw)
            if p is None or not p.success:
                p2, how, n2 = _best_of([("forward", "forward"), ("reclining", "reclining")],
                                       d, kw, first=True)
                attempts += n2
                p = p2 if p2 is not None and (p is None or p2.success) else p
            assert p is not None
            rec = {"drag": d, "buoyancy": float(buoyancy), "target_angle": float(target_angle),
                   "head_x_target": float(head_x), "head_y_target": float(head_y),
                   "set": name, **{k: float(v) for k, v in sets[name].items()},
                   "feasible": bool(p.success), "status": p.status,
                   "cost": p.cost if p.success else math.nan, "attempts": attempts,
                   "guess": how,
                   "max_moment": _absmax(p.moment), "max_kappa": _absmax(p.kappa),
                   "admissible": bool(p.admissible), "solve_time": float(p.solve_time)}
            if arrays and p.success:
                rec.update({k: np.asarray(getattr(p, k)).tolist() for k in _ARRAYS})
            points.append(rec)
            if p.success:
                here[name] = prev[name] = p
            else:
                prev.pop(name, None)
    return {"points": points, "elapsed": time.perf_counter() - t0}


def _best_of(starts: Sequence[tuple[str, Any]], drag: float, kw: Mapping[str, Any], *,
             first: bool = False) -> tuple[Any, str, int]:
    """Solve from each start; the cheapest success (or the first, or the last failure)."""
    best, how, n = None, "", 0
    for name, g in starts:
        n += 1
        p = _solve("drag", drag, g, kw)
        if p.success and (best is None or not best.success or p.cost < best.cost):
            best, how = p, name
            if first:
                break
        elif best is None or (not best.success and not p.success):
            best = p
    return best, how, n


def _tightness(bounds: Mapping[str, float]) -> int:
    return sum(math.isfinite(float(v)) for v in bounds.values())


def _contains(loose: Mapping[str, float], tight: Mapping[str, float]) -> bool:
    """Every bound of ``loose`` is at least the same bound of ``tight``."""
    return all(float(loose.get(k, math.inf)) >= float(tight.get(k, math.inf))
               for k in set(loose) | set(tight))


# ----------------------------------------------------------------------------------
# Post-processing
# ----------------------------------------------------------------------------------
def point_columns(points: Sequence[Mapping[str, Any]], *, refine: bool = True
                  ) -> dict[str, np.ndarray]:
    """Scalar fields of point records as columns (arrays of shape (k,)).

    Parameters
    ----------
    points : sequence of dict
    refine : bool
        Include jump-refinement points; the columns are then sorted by ``value``
        in the sweep's direction, as if they had been solved in that order.
    """
    pts = [p for p in points if refine or not p.get("refine", False)]
    if refine and len(pts) > 1:
        main_vals = [p["value"] for p in points if not p.get("refine", False)]
        up = len(main_vals) < 2 or main_vals[-1] >= main_vals[0]
        pts = sorted(pts, key=lambda p: p["value"], reverse=not up)
    keys = [k for k in (pts[0] if pts else {}) if k not in _ARRAYS
            and not isinstance(pts[0][k], (list, dict))]
    cols: dict[str, np.ndarray] = {}
    for k in keys:
        vals = [p.get(k) for p in pts]
        if all(isinstance(v, (bool, np.bool_)) for v in vals):
            cols[k] = np.array(vals, dtype=bool)
        elif all(isinstance(v, (int, float)) or v is None for v in vals):
            cols[k] = np.array([math.nan if v is None else v for v in vals], dtype=float)
        else:
            cols[k] = np.array(vals, dtype=object)
    return cols


def crossovers(points: Sequence[Mapping[str, Any]], *, key: str = "value"
               ) -> list[dict[str, float]]:
    """Where the reclining branch becomes cheaper than the forward one (and back).

    At every value where both branches were found (successful points of any line),
    ΔJ = min J_reclining − min J_forward; a sign change between neighbouring values
    is located by linear interpolation of ΔJ.

    Returns
    -------
    list of dict
        ``{value, cheaper_after, between: [a, b]}`` per sign change, in increasing
        ``key``.
    """
    best: dict[str, dict[float, float]] = {"forward": {}, "reclining": {}}
    for p in points:
        if not p.get("success") or p.get("cost") is None:
            continue
        d = best[p["branch"]]
        v = float(p[key])
        d[v] = min(d.get(v, math.inf), float(p["cost"]))
    both = sorted(set(best["forward"]) & set(best["reclining"]))
    dj = [best["reclining"][v] - best["forward"][v] for v in both]
    out = []
    for i in range(len(both) - 1):
        if dj[i] == 0 or dj[i] * dj[i + 1] < 0:
            a, b = both[i], both[i + 1]
            x = a if dj[i] == 0 else a + (b - a) * dj[i] / (dj[i] - dj[i + 1])
            out.append({"value": x, "between": [a, b],
                        "cheaper_after": "reclining" if dj[i + 1] < 0 else "forward"})
    return out


def segments(points: Sequence[Mapping[str, Any]], key: str = "branch"
             ) -> list[dict[str, Any]]:
    """Runs of equal ``key`` (branch label, admissibility) along a sweep.

    Successful points only, refinement points included, in sweep order (see
    :func:`point_columns`). Returns ``[{key: label, "from": v0, "to": v1, "points": k}]``.
    """
    cols = point_columns([p for p in points if p.get("success")])
    out: list[dict[str, Any]] = []
    if not cols:
        return out
    for v, lab in zip(cols["value"].tolist(), cols[key].tolist()):
        if out and out[-1][key] == lab:
            out[-1]["to"] = v
            out[-1]["points"] += 1
        else:
            out.append({key: lab, "from": v, "to": v, "points": 1})
    return out


def _jumps_of(res: SweepResult) -> dict[str, list[dict[str, Any]]]:
    return {k: r.get("jumps", []) for k, r in res.results.items()}


def _segments_of(res: SweepResult) -> dict[str, dict[str, list[dict[str, Any]]]]:
    return {k: {"branch": segments(r["points"]),
                "admissible": segments(r["points"], "admissible")}
            for k, r in res.results.items() if "jumps" in r}


# ----------------------------------------------------------------------------------
# The experiments
# ----------------------------------------------------------------------------------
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
    path = Path(out) if out is not None else _default_out(name, quick)
    return run_sweep(lines, out=path, scheduler=scheduler, workers=workers,
                     progress=progress, desc=name)


def _default_out(name: str, quick: bool) -> Path:
    return Path("results") / ("quick" if quick else "") / f"{name}.jsonl"


def _common(res: SweepResult) -> dict[str, Any]:
    failed = {k: res.records[k].get("error") for k in res.failed}
    line_time = {k: r.get("elapsed") for k, r in res.records.items()}
    return {"out": str(res.out), "elapsed": res.elapsed, "computed": len(res.computed),
            "reused": len(res.reused), "failed_lines": failed, "line_time": line_time,
            "segments": _segments_of(res)}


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
    """Both branches vs Λ_D at the paper settings (SPEC §2.3, Fig. 3a–c).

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
            "jumps": _jumps_of(res),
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
    """The α sweep at Λ_D = 300, θ* = π (SPEC §6, Fig. 3d): J, J_R, J_T and θ(1) vs α.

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
            "jumps": _jumps_of(res), "points": {k: v["points"] for k, v in r.items()}}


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
            "jumps": _jumps_of(res), "crossovers": crossovers(allpts),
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
        if g not in ("forward", "reclining"):
            raise ValueError(f"starts must hold 'forward' or 'reclining', got {g!r}")
    vals = [float(v) for v in values]
    return [Line(f"moment-bound/{g}", _OPTIMAL_LINE,
                 {"parameter": "moment_bound", "values": vals, "guess": g, "fixed": fixed,
                  "arrays": arrays, "spectrum": spectrum, "max_failures": 2,
                  **({"approach": _forward_path(drag, quick)} if g == "forward" else {})})
            for g in starts]


def moment_bound(*, quick: bool = False, out: str | os.PathLike[str] | None = None,
                 scheduler: Any = None, workers: int | None = None, progress: bool = True,
                 **kw: Any) -> dict[str, Any]:
    """The moment bound ℳ varied at Λ_D = 300 (SPEC §6): J(ℳ), shapes, M, u, κ.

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
            "smallest_feasible": smallest, "jumps": _jumps_of(res),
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


def nesting_violations(points: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Grid points feasible under a set but infeasible under a set that contains it."""
    by: dict[tuple, dict[str, Mapping[str, Any]]] = {}
    for p in points:
        k = (p["head_x_target"], p["buoyancy"], p["target_angle"], p["drag"])
        by.setdefault(k, {})[p["set"]] = p
    out = []
    for k, sets in by.items():
        for loose, pl in sets.items():
            for tight, pt in sets.items():
                if loose == tight or pl["feasible"] or not pt["feasible"]:
                    continue
                bl = {b: pl[b] for b in ("moment_bound", "curvature_bound")}
                bt = {b: pt[b] for b in ("moment_bound", "curvature_bound")}
                if _contains(bl, bt):
                    out.append({"point": list(k), "feasible": tight, "infeasible": loose})
    return out


# ----------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------
EXPERIMENTS: dict[str, Callable[..., dict[str, Any]]] = {
    "branches": branches,
    "alpha": alpha,
    "buoyancy": buoyancy,
    "moment-bound": moment_bound,
    "feasibility": feasibility,
}


def summary(name: str, data: Mapping[str, Any]) -> dict[str, Any]:
    """The located jumps / crossovers of an experiment, without the point data."""
    keep = ("out", "elapsed", "computed", "reused", "failed_lines", "line_time", "jumps",
            "segments", "crossovers", "smallest_feasible", "counts", "violations")
    s: dict[str, Any] = {"experiment": name}
    s.update({k: data[k] for k in keep if k in data})
    return to_jsonable(s)


def _write_json_atomic(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(to_jsonable(obj), f, indent=1, allow_nan=True, ensure_ascii=False)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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
    ap = argparse.ArgumentParser(prog="python -m eelenv.experiments",
                                 description="Regenerate the paper's sweep data (SPEC §6).")
    ap.add_argument("name", help=f"one of {sorted(EXPERIMENTS)} or 'all'")
    ap.add_argument("--quick", action="store_true", help="coarse, fast pass")
    ap.add_argument("--out", default=None,
                    help="journal file (a directory for 'all'); default results[/quick]/")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address")
    ap.add_argument("--workers", type=int, default=None, help="local processes")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    return ap


def run(name: str, *, quick: bool = False, out: str | os.PathLike[str] | None = None,
        scheduler: str | None = None, workers: int | None = None,
        progress: bool = True) -> dict[str, dict[str, Any]]:
    """Run one experiment (or ``"all"``), write summaries; returns ``{name: data}``."""
    if name != "all" and name not in EXPERIMENTS:
        raise ValueError(f"experiment name must be one of {sorted(EXPERIMENTS)} or 'all', "
                         f"got {name!r}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    names = list(EXPERIMENTS) if name == "all" else [name]
    results = {}
    for n in names:
        if name == "all":
            base = Path(out) if out is not None else _default_out(n, quick).parent
            path = base / f"{n}.jsonl"
        else:
            path = Path(out) if out is not None else _default_out(n, quick)
        data = EXPERIMENTS[n](quick=quick, out=path, scheduler=scheduler, workers=workers,
                              progress=progress)
        s = summary(n, data)
        _write_json_atomic(path.with_name(path.stem + ".summary.json"), s)
        _print_summary(s)
        results[n] = data
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eelenv.experiments NAME [--quick] [--out PATH] ...``; exit status."""
    args = build_parser().parse_args(argv)
    try:
        res = run(args.name, quick=args.quick, out=args.out, scheduler=args.scheduler,
                  workers=args.workers, progress=args.progress)
    except ValueError as e:
        print(f"eelenv.experiments: error: {e}", file=sys.stderr)
        return 2
    return 0 if all(not d.get("failed_lines") for d in res.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
