"""The exposed-length trade-off of docs/model.md §2.2.

An eel of total length L in a flow v chooses how much of itself, l ∈ [0, L], to
expose. Holding the proprioceptive forward-facing posture (θ(1) = π) at the
rescaled load Λ̄_D(l) = Λ_D(l, v)/(1 + g) (g = B_a/B_p), under the drag ceiling

    Λ̄_D ∫₀¹ sin²θ dσ ≤ D_max   (25 by default),

it can maximise (i) the exposed length l, or (ii) the head height l·y(1). Λ̄_D
grows like v² l³, so both optima fall as a power of v once the ceiling binds.

For each speed the posture is followed up in l (warm-started), the ceiling
crossing is located by root finding and the head-height optimum by a bounded
scalar search, both on direct solves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..units import PHYSICAL, Physical
from ..validation import check_finite, check_int
from .equilibrium import proprioceptive
from .result import Posture

__all__ = ["ExposureTradeoff", "exposure_tradeoff", "local_slopes"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ExposureTradeoff:
    """Optimal exposed lengths against flow speed.

    Attributes
    ----------
    speed : ndarray (k,)
        Flow speeds (m/s).
    longest : ndarray (k,)
        (i) the largest exposed length (m) within the drag ceiling.
    highest : ndarray (k,)
        (ii) the exposed length (m) that maximises the head height.
    head_height : ndarray (k,)
        The head height l·y(1) (m) at ``highest``.
    ceiling_binds : ndarray of bool (k,)
        Whether the drag ceiling (not the total length) limits (i).
    success : bool
    message : str
    """

    speed: Array
    longest: Array
    highest: Array
    head_height: Array
    ceiling_binds: NDArray[np.bool_]
    total_length: float
    drag_ceiling: float
    gain: float
    success: bool = True
    message: str = ""
    postures: list[Posture] = field(default_factory=list, repr=False)

    def power_law(self, which: str = "longest", window: tuple[float, float] | None = None
                  ) -> tuple[float, tuple[float, float]]:
        """Least-squares slope of log l against log v over ``window`` (m/s).

        The default window is the speeds where the ceiling binds. Returns
        (slope, window used). Report it with :func:`local_slopes` (docs/model.md §7).
        """
        y = getattr(self, which)
        v = self.speed
        if window is None:
            sel = self.ceiling_binds & (v > 0)
            if sel.sum() < 2:
                raise ValueError("fewer than two speeds where the ceiling binds")
            window = (float(v[sel].min()), float(v[sel].max()))
        sel = (v >= window[0]) & (v <= window[1]) & (v > 0) & (y > 0)
        if sel.sum() < 2:
            raise ValueError(f"fewer than two speeds in window {window}")
        slope = np.polyfit(np.log(v[sel]), np.log(y[sel]), 1)[0]
        return float(slope), window


def local_slopes(x: Array, y: Array) -> Array:
    """d log y / d log x by centred differences (one-sided at the ends)."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return np.gradient(ly, lx)


def exposure_tradeoff(speeds: Sequence[float] | Array, *, total_length: float = 1.0,
                      drag_ceiling: float = 25.0, gain: float = 0.0,
                      buoyancy: bool = False, physical: Physical = PHYSICAL,
                      samples: int = 48, xtol: float = 1e-10,
                      progress: bool = False) -> ExposureTradeoff:
    """Optimal exposed length against flow speed (docs/model.md §2.2).

    Parameters
    ----------
    speeds : array_like (k,)
        Flow speeds v > 0 in m/s.
    total_length : float
        L in metres (l ≤ L).
    drag_ceiling : float
        D_max in Λ̄_D ∫ sin²θ ≤ D_max.
    gain : float
        B_a/B_p of the proprioceptive law; the loads are divided by 1 + gain.
    buoyancy : bool
        Include Λ̄_B(l) (∝ l³) as well; by default the trade-off is drag-only.
    physical : Physical
        Constants for the unit conversion.
    samples : int
        Points of the warm-started march in l for each speed.
    xtol : float
        Tolerance (in m) on the located lengths.
    """
    v_arr = np.atleast_1d(np.asarray(speeds, dtype=float))
    if v_arr.ndim != 1 or v_arr.size == 0 or np.any(~np.isfinite(v_arr)) or np.any(v_arr <= 0):
        raise ValueError("speeds must be a non-empty 1-D array of positive finite values")
    L = check_finite(total_length, "total_length", nonnegative=True)
    if L == 0:
        raise ValueError("total_length must be positive")
    Dmax = check_finite(drag_ceiling, "drag_ceiling", nonnegative=True)
    g = check_finite(gain, "gain", nonnegative=True)
    samples = check_int(samples, "samples", lo=4, exact=True)
    longest, highest, height, binds = [], [], [], []
    ok, notes = True, []
    postures: list[Posture] = []
    it = v_arr
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(v_arr, desc="exposure trade-off", unit="speed")
    for v in it:
        cD = physical.drag_per_length_cubed(float(v)) / (1 + g)
        cB = physical.buoyancy(1.0) / (1 + g) if buoyancy else 0.0
        lmax, lbest, hbest, bind, p, note = _one_speed(cD, cB, L, Dmax, samples, xtol)
        longest.append(lmax)
        highest.append(lbest)
        height.append(hbest)
        binds.append(bind)
        if p is not None:
            postures.append(p)
        if note:
            ok = False
            notes.append(f"v={v:g}: {note}")
    return ExposureTradeoff(
        speed=v_arr, longest=np.array(longest), highest=np.array(highest),
        head_height=np.array(height), ceiling_binds=np.array(binds, dtype=bool),
        total_length=L, drag_ceiling=Dmax, gain=g, success=ok,
        message="; ".join(notes) if notes else "all speeds solved", postures=postures)


def _one_speed(cD: float, cB: float, L: float, Dmax: float, samples: int, xtol: float
               ) -> tuple[float, float, float, bool, Posture | None, str]:
    """(longest l, head-height l, head height, ceiling binds, posture, failure note)."""
    from scipy.optimize import brentq, minimize_scalar

    def solve(length: float, guess: Posture | None) -> Posture:
        return proprioceptive(cD * length**3, cB * length**3, guess=guess)

    def dragforce(p: Posture) -> float:
        return p.drag * p.effective_length

    # March in l up to L or to the ceiling, warm-starting each solve.
    ls = L * np.linspace(0.0, 1.0, samples + 1)[1:] ** (1 / 3)  # uniform in Λ̄
    last: Posture | None = None
    table: list[tuple[float, Posture]] = []
    crossed = False
    note = ""
    for length in ls:
        p = solve(float(length), last)
        if not p.success:
            note = f"solve failed at l={length:.4g} ({p.message})"
            break
        table.append((float(length), p))
        last = p
        if dragforce(p) > Dmax:
            crossed = True
            break
    if not table:
        return math.nan, math.nan, math.nan, False, None, note
    if crossed and len(table) >= 2:
        (l0, p0), (l1, _) = table[-2], table[-1]
        lmax = brentq(lambda x: dragforce(solve(x, p0)) - Dmax, l0, l1, xtol=xtol)
    elif crossed:
        lmax = brentq(lambda x: dragforce(solve(x, None)) - Dmax, 0.0, table[0][0], xtol=xtol)
    else:
        lmax = L if len(table) == len(ls) else table[-1][0]
    # (ii) maximise l·y(1) on (0, lmax], starting near the best tabulated point.
    cands = [(length * p.head_height, i) for i, (length, p) in enumerate(table)
             if length <= lmax]
    idx = max(cands)[1] if cands else 0
    lbest, pbest = table[idx]
    lo = table[idx - 1][0] if idx > 0 else 0.0
    hi = min(table[idx + 1][0], lmax) if idx + 1 < len(table) else lmax
    hi = max(hi, min(lbest, lmax))
    res = minimize_scalar(lambda x: -x * solve(x, pbest).head_height,
                          bounds=(max(lo, 1e-9), hi), method="bounded",
                          options={"xatol": xtol})
    lh = float(res.x)
    # The optimum may sit at the end of the interval.
    best = max((lh * solve(lh, pbest).head_height, lh),
               (lmax * solve(lmax, pbest).head_height, lmax))
    return lmax, best[1], best[0], crossed, solve(best[1], pbest), note
