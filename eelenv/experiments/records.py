"""The record of one point of a sweep line: scalars, optional fields and spectrum.

A point record is the JSON-able dict the journal stores for one optimal posture:
J, J_R, J_T, x(1), y(1), θ(1), branch label, admissibility, max|M|, max|κ|, max|u|,
Ipopt status, iterations and time, the start (``guess``, ``warm_start``), the
constraint violation, the bounds, flags of the line (``refine``, ``retried``), the
spectral abscissa of the linearised operator (docs/model.md §3) and, when asked for, the
fields on the collocation nodes (``ARRAYS``), so figures can be drawn from the
journal alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["ARRAYS", "absmax", "point_record", "spectrum_record"]

#: Fields of a posture stored per point (on the collocation nodes).
ARRAYS = ("sigma", "theta", "kappa", "x", "y", "moment", "control")


def absmax(a: Any) -> float:
    """max |a| (NaN for None or empty)."""
    return float(np.max(np.abs(a))) if a is not None and len(a) else math.nan


def point_record(p: Any, parameter: str, value: float, *, arrays: bool, spectrum: bool,
                 **flags: Any) -> dict[str, Any]:
    """The record of one optimal posture (scalars, optional fields and spectrum)."""
    st = p.stats
    rec: dict[str, Any] = {
        "parameter": parameter, "value": float(value),
        "drag": p.drag, "buoyancy": p.buoyancy,
        "success": bool(p.success), "status": p.status,
        "cost": p.cost, "running_cost": p.running_cost, "terminal_cost": p.terminal_cost,
        "head_x": p.head_x, "head_y": p.head_height, "head_angle": p.head_angle,
        "branch": p.branch, "admissible": bool(p.admissible),
        "max_moment": absmax(p.moment), "max_kappa": absmax(p.kappa),
        "max_control": absmax(p.control),
        "iterations": int(p.iterations), "solve_time": float(p.solve_time),
        "guess": st.guess if st is not None else "",
        "warm_start": bool(st is not None and st.warm_start),
        "constraint_violation": float(st.constraint_violation) if st is not None else math.nan,
    }
    for k in ("alpha", "target_angle", "moment_bound", "curvature_bound", "control_bound"):
        if k in p.params:
            rec[k] = float(p.params[k])
    rec.update(flags)
    if spectrum:
        rec.update(spectrum_record(p))
    if arrays:
        for name in ARRAYS:
            a = getattr(p, name)
            rec[name] = None if a is None else np.asarray(a, float).tolist()
    return rec


def spectrum_record(p: Any) -> dict[str, Any]:
    """Spectral abscissa of the linearised operator about p (docs/model.md §3), M held fixed.

    The base shape of a collocation solution is piecewise polynomial, so the
    eigenvalues converge algebraically in the Chebyshev resolution: they are
    confirmed to 1e-6 between grids, and ``spectrum_ok`` says whether the leading
    four were.
    """
    if not p.success:
        return {"abscissa": math.nan, "spectrum_ok": False, "eigenvalues": []}
    from ..posture import stability

    try:
        sp = stability(p, count=4, rtol=1e-6, max_n=256, modes=False)
    except (ValueError, np.linalg.LinAlgError) as e:
        return {"abscissa": math.nan, "spectrum_ok": False, "eigenvalues": [],
                "spectrum_message": str(e)}
    ev = [[float(z.real), float(z.imag)] for z in sp.eigenvalues[:4]]
    return {"abscissa": sp.abscissa, "spectrum_ok": bool(sp.success), "eigenvalues": ev,
            "spectrum_message": sp.message}
