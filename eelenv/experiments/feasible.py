"""The feasibility strategy (docs/model.md §2.4): which bound sets admit a solution along Λ_D.

At each Λ_D of a line the bound sets are solved from the tightest to the loosest,
each warm-started from its own solution at the previous Λ_D and from the solutions
of the tighter sets at this Λ_D (feasible for the looser set too); the cheapest
success is kept, and only if none succeeds are the cold forward and reclining
guesses tried. The walk along Λ_D is a :func:`~eelenv.posture.stepper.walk` whose
point is the column of all sets at one Λ_D.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..posture.stepper import walk
from .lines import solve_point
from .paper import BOUND_SETS
from .post import contains
from .records import ARRAYS, absmax

__all__ = ["best_of", "feasibility_line", "tightness"]


@dataclass
class _Column:
    """The solutions (set name → successful posture) and records at one Λ_D."""

    solutions: dict[str, Any] = field(default_factory=dict)
    records: list[dict[str, Any]] = field(default_factory=list)


def feasibility_line(drags: Sequence[float], buoyancy: float, target_angle: float,
                     head_x: float, head_y: float, fixed: Mapping[str, Any], *,
                     bound_sets: Mapping[str, Mapping[str, float]] | None = None,
                     arrays: bool = False) -> dict[str, Any]:
    """Feasibility (Ipopt success) and cost along Λ_D for each bound set (docs/model.md §2.4).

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
    order = sorted(sets, key=lambda k: tightness(sets[k]), reverse=True)
    t0 = time.perf_counter()

    def column(d: float, prev: _Column) -> _Column:
        here = _Column()
        for name in order:
            kw = {**dict(fixed), **dict(sets[name]), "buoyancy": float(buoyancy),
                  "target_angle": float(target_angle), "alpha": math.inf,
                  "head_x": float(head_x), "head_y": float(head_y), "drag": d}
            warm: list[tuple[str, Any]] = []
            if name in prev.solutions:
                warm.append(("previous drag", prev.solutions[name]))
            warm += [(f"solution of {k}", here.solutions[k]) for k in order
                     if k in here.solutions and contains(sets[name], sets[k])]
            p, how, attempts = best_of(warm, d, kw)
            if p is None or not p.success:
                p2, how, n2 = best_of([("forward", "forward"), ("reclining", "reclining")],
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
                   "max_moment": absmax(p.moment), "max_kappa": absmax(p.kappa),
                   "admissible": bool(p.admissible), "solve_time": float(p.solve_time)}
            if arrays and p.success:
                rec.update({k: np.asarray(getattr(p, k)).tolist() for k in ARRAYS})
            here.records.append(rec)
            if p.success:
                here.solutions[name] = p
        return here

    # Every column is kept; a set that failed at one Λ_D has no own warm start at the next.
    line = walk(column, [float(v) for v in drags], _Column(), parameter="drag",
                accept=lambda c: True, stop_on_failure=False)
    points = [rec for col in line.postures for rec in col.records]
    return {"points": points, "elapsed": time.perf_counter() - t0}


def best_of(starts: Sequence[tuple[str, Any]], drag: float, kw: Mapping[str, Any], *,
             first: bool = False) -> tuple[Any, str, int]:
    """Solve from each start; the cheapest success (or the first, or the last failure)."""
    best, how, n = None, "", 0
    for name, g in starts:
        n += 1
        p = solve_point("drag", drag, g, kw)
        if p.success and (best is None or not best.success or p.cost < best.cost):
            best, how = p, name
            if first:
                break
        elif best is None or (not best.success and not p.success):
            best = p
    return best, how, n


def tightness(bounds: Mapping[str, float]) -> int:
    return sum(math.isfinite(float(v)) for v in bounds.values())
