"""One sweep line: the optimal posture followed along a parameter, jumps located.

A line is a warm-started :func:`~eelenv.posture.stepper.walk` of
:func:`eelenv.posture.control.optimal` through given values. It labels every point
by the sign of x(1) (docs/model.md §2.3). Where two consecutive successful points differ in
label, or their shapes differ by more than ``jump_angle`` radians (max over σ of
|Δθ|), the step is bisected — warm-starting from the last point before the change,
so the refinement follows the old branch as far as it goes — until the interval is
shorter than ``refine``, and the interval ``[last on the old branch, first on the
new one]`` is reported. If the shapes on both sides of the final interval still
differ by more than ``jump_angle`` it is a jump; otherwise the change was steep but
continuous (``"continuous": true``). Where the jump happens depends on the path and
step (docs/model.md §7), so each reported jump carries the step it was found with.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

from ..posture.stepper import shape_distance, walk
from ..validation import check_choice
from .records import point_record

__all__ = ["optimal_line", "solve_point"]


def solve_point(parameter: str, value: float, guess: Any, fixed: Mapping[str, Any]) -> Any:
    """:func:`~eelenv.posture.control.optimal` with ``parameter`` = ``value`` and the
    other arguments ``fixed`` (which holds ``drag`` unless it is the parameter)."""
    from ..posture.control import optimal

    kw = dict(fixed)
    kw[parameter] = value
    drag = kw.pop("drag")
    return optimal(drag, guess=guess, **kw)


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
    check_choice(guess, "guess", ("forward", "reclining", "passive"))
    t0 = time.perf_counter()
    vals = [float(v) for v in values]
    if not vals:
        raise ValueError("values must not be empty")
    start, approach_ok, start_branch = _approach(parameter, vals[0], guess, fixed, approach)

    def jumped(last: Any, p: Any) -> bool:
        return p.branch != last.branch or shape_distance(last, p) > jump_angle

    line = walk(lambda v, g: solve_point(parameter, v, g, fixed), vals, start,
                parameter=parameter, retry=lambda last: last.branch, jumped=jumped,
                refine=refine, log=log, jump_angle=jump_angle, stop_on_failure=False,
                max_failures=max_failures)
    return {"parameter": parameter, **_records(line, parameter, arrays=arrays,
                                               spectrum=spectrum),
            "approach_ok": approach_ok, "start_branch": start_branch,
            "elapsed": time.perf_counter() - t0}


def _approach(parameter: str, value: float, guess: str, fixed: Mapping[str, Any],
              approach: Sequence[Mapping[str, float]] | None) -> tuple[Any, bool, str]:
    """Walk the approach from ``guess`` to the line's first point: (start, all ok, branch)."""
    start: Any = guess
    if guess == "passive":
        from ..posture import passive

        first = {**dict(fixed), parameter: value}
        start = passive(float(first["drag"]), float(first.get("buoyancy", 0.0)))
    # The approach: warm steps through the overrides, going on past failures.
    steps = [dict(s) for s in approach or ()]

    def approach_solve(i: float, g: Any) -> Any:
        kw = {**dict(fixed), parameter: value,
              **{k: float(v) for k, v in steps[int(i)].items()}}
        return solve_point("drag", float(kw["drag"]), g, kw)

    path = walk(approach_solve, range(len(steps)), start, parameter="approach step",
                stop_on_failure=False)
    approach_ok = all(n["accepted"] for n in path.notes)
    start = path.last if path.last is not None else start
    start_branch = start.branch if not isinstance(start, str) else start
    return start, approach_ok, start_branch


def _records(line: Any, parameter: str, *, arrays: bool, spectrum: bool) -> dict[str, Any]:
    """The walked line's ``points``, ``jumps`` and ``failures`` entries of the result."""
    points = [point_record(p, parameter, v, arrays=arrays, spectrum=spectrum,
                           refine=n["refine"], retried=n["retried"])
              for v, p, n in zip(line.points, line.postures, line.notes)]
    jumps = [{**j.record(), "cost_before": j.before.cost, "cost_after": j.after.cost}
             for j in line.jumps]
    failures = sum(not n["accepted"] and not n["refine"] for n in line.notes)
    return {"points": points, "jumps": jumps, "failures": failures}
