"""Post-processing of sweep records: columns, crossovers, segments, nesting.

Pure functions of the journal's point records (:mod:`.records`), so figures and
summaries can be made from a journal alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..sweeps import SweepResult
from .records import ARRAYS

__all__ = ["contains", "crossovers", "jumps_of", "nesting_violations", "point_columns",
           "segments", "segments_of"]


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
    keys = [k for k in (pts[0] if pts else {}) if k not in ARRAYS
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
                if contains(bl, bt):
                    out.append({"point": list(k), "feasible": tight, "infeasible": loose})
    return out


def contains(loose: Mapping[str, float], tight: Mapping[str, float]) -> bool:
    """Every bound of ``loose`` is at least the same bound of ``tight``."""
    return all(float(loose.get(k, math.inf)) >= float(tight.get(k, math.inf))
               for k in set(loose) | set(tight))




def jumps_of(res: SweepResult) -> dict[str, list[dict[str, Any]]]:
    return {k: r.get("jumps", []) for k, r in res.results.items()}


def segments_of(res: SweepResult) -> dict[str, dict[str, list[dict[str, Any]]]]:
    return {k: {"branch": segments(r["points"]),
                "admissible": segments(r["points"], "admissible")}
            for k, r in res.results.items() if "jumps" in r}
