"""Whether a shape is admissible: above the seabed and not crossing itself.

The one definition of a nonlinear rung's ``termination="admissible"`` (docs/model.md
§2.5): :meth:`Admissibility.inadmissibility` is > 0 iff part of the body is below the
seabed or the body crosses itself, and :meth:`Admissibility.seabed_clearance` is its
seabed half, which the Switch planner and the shooting ceiling use as a constraint
(with a margin, in CasADi). Built once per scene by
:attr:`eelenv.dynamics.task.TaskDynamics.admissibility`; the compiled kernels
(:mod:`eelenv.dynamics._kernels`) do the same test row by row.

Never imports gymnasium.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral
from .nonlinear import KERNEL_COLUMNS, compiled_kernels
from .step_model import NUMPY

__all__ = ["BOX_SPLIT", "Admissibility"]

Array = NDArray[np.float64]

_HALF_PI = 0.5 * math.pi  # θ(0)
#: From this many rows on, the crossing test's box filter takes the y gaps first
#: (one row: fewer operations with all four gaps at once; 1024 rows: half the time).
BOX_SPLIT = 16


class Admissibility:
    """The seabed and self-crossing tests of shapes θ = θ₀ + δθ on a scene's nodes.

    Parameters
    ----------
    theta0, sigma : ndarray, shape (n + 1,)
        The base posture and the Chebyshev nodes, base → head (θ₀(0) = π/2).
    use_kernels : bool
        Test up to ``KERNEL_COLUMNS`` rows with the compiled kernel (the propagator's
        backend is "numba"); larger batches always go through NumPy.

    Attributes
    ----------
    n : int
    theta0_inner, sigma_inner : ndarray, shape (n,)
        θ₀ and σ on σ_1 … σ_n.
    position_rows : (ndarray (n, n), ndarray (n,))
        (Q[1:, 1:], Q[1:, 0]) of the integration matrix Q: ∫₀^σᵢ f for f on
        σ_1 … σ_n, and f(0) = 1's share (sin θ(0) = 1; cos θ(0) = 0).
    base_is_wide : bool
        Whether θ₀'s range with θ(0) = π/2 is at least π (see :meth:`inadmissibility`).
    far_pairs : (ndarray, ndarray)
        Segment pairs (i, j), j ≥ i + 2 (adjacent segments share an end point).
    box_pairs : (ndarray, ndarray)
        Indices into the (x block, y block) rows of the box test: hiⱼ − loᵢ and
        hiᵢ − loⱼ in x, then in y, for the far pairs.
    """

    def __init__(self, theta0: Array, sigma: Array, *, use_kernels: bool) -> None:
        theta0, sigma = np.asarray(theta0, dtype=float), np.asarray(sigma, dtype=float)
        if theta0.ndim != 1 or theta0.shape != sigma.shape or theta0.size < 3:
            raise ValueError(f"theta0 and sigma must be (n + 1,) node values with n >= 2, "
                             f"got shapes {theta0.shape} and {sigma.shape}")
        self.n = n = theta0.size - 1
        self.theta0_inner = np.ascontiguousarray(theta0[1:])
        self.sigma_inner = np.ascontiguousarray(sigma[1:])
        self.use_kernels = bool(use_kernels)
        Q = spectral.integration_matrix(n)
        self.position_rows = (np.ascontiguousarray(Q[1:, 1:]), np.ascontiguousarray(Q[1:, 0]))
        self.base_is_wide = bool(max(theta0.max(), _HALF_PI)
                                 - min(theta0.min(), _HALF_PI) >= math.pi)
        I, J = np.triu_indices(n, k=2)
        self.far_pairs = (I, J)
        self.box_pairs = (np.concatenate([J, I, J + n, I + n]),
                          np.concatenate([I, J, I + n, J + n]))

    def seabed_clearance(self, x: Any, margin: float = 0.0, xp: Any = NUMPY) -> Any:
        """y(σᵢ) − margin·σᵢ at σ_1 … σ_n of the shapes θ = θ₀ + δθ (y = ∫₀^σ sin θ):
        the seabed half of :meth:`inadmissibility` (margin 0) and, with a margin, the
        Switch planner's constraint (docs/model.md §2.5). NumPy (the default): rows
        ``x`` (N, n) → (N, n); CasADi (``xp=step_model.casadi_namespace()``): columns
        (n, N) → (n, N)."""
        Qs, q0 = self.position_rows
        th = xp.const(self.theta0_inner) + x
        ys = xp.apply(xp.const(Qs), xp.sin(th)) + xp.per_node(q0, th)
        if margin:
            ys = ys - xp.per_node(margin * self.sigma_inner, th)
        return ys

    def inadmissibility(self, x: Array) -> Array:
        """How inadmissible the shapes θ = θ₀ + δθ are: > 0 iff part of the body is
        below the seabed or the body crosses itself (NaN for a non-finite shape).

        ``x``: rows of δθ on σ_1 … σ_n, shape (N, n). On the Chebyshev nodes, with
        y(σ) = ∫₀^σ sin θ and x(σ) = ∫₀^σ cos θ (θ(0) = π/2)::

            m = −min_{i ≥ 1} y(σᵢ)               (the seabed: m > 0 iff some yᵢ < 0),
            m = max(m, 1)   if two non-adjacent segments of the node polyline cross.

        The crossing test runs only on rows whose angle range max θ − min θ is at
        least π: a curve whose tangent angles lie in an open interval shorter than π
        is a graph over one direction and cannot cross itself. Where the base itself
        spans π or more (Switch's reclining start: 3.39 rad), shapes near it all pass,
        so the range is not computed and every row is tested (the same answers: the
        crossing test is exact on its own, the range only skips it).

        With the propagator's backend "numba", up to ``KERNEL_COLUMNS`` rows (a single
        env's step) are tested by a compiled kernel doing the same, row by row
        (:mod:`eelenv.dynamics._kernels`; equal to rounding in y, the same crossings).
        """
        X = np.atleast_2d(x)
        if X.shape[0] <= KERNEL_COLUMNS and self.use_kernels:
            out = np.empty(X.shape[0])  # the same test, compiled (dynamics._kernels)
            Qs, q0 = self.position_rows
            compiled_kernels().inadmissibility(X, self.theta0_inner, Qs, q0,
                                      self.base_is_wide, out)
            return out
        th = X + self.theta0_inner
        ys = self.seabed_clearance(X)  # y(σ_1 … σ_n), (N, n)
        m = -ys.min(axis=1)
        if self.base_is_wide:
            cross = self.crosses(th, ys)
            if cross.any():
                m[cross] = np.maximum(m[cross], 1.0)
            return m
        rng = np.maximum(th.max(axis=1), _HALF_PI) - np.minimum(th.min(axis=1), _HALF_PI)
        wide = np.nonzero(~(rng < math.pi))[0]  # NaN: checked too (and stays NaN)
        if wide.size:
            cross = self.crosses(th[wide], ys[wide])
            m[wide[cross]] = np.maximum(m[wide[cross]], 1.0)
        return m

    def crosses(self, th: Array, ys: Array) -> NDArray[np.bool_]:
        """Whether the polyline through the nodes pᵢ = (x, y)(σᵢ), i = 0 … n, of each
        row crosses itself.

        Segments i and j ≥ i + 2 (aᵢ → aᵢ + uᵢ) cross properly when each one's end
        points lie strictly on opposite sides of the other's line::

            sᵢⱼ = uᵢ × (aⱼ − aᵢ),  tᵢⱼ = sᵢⱼ + uᵢ × uⱼ = uᵢ × (aⱼ + uⱼ − aᵢ),
            cross ⇔ sᵢⱼ tᵢⱼ < 0 and sⱼᵢ tⱼᵢ < 0,

        with u × w = u_x w_y − u_y w_x. Only pairs whose bounding boxes overlap are
        tested (a proper crossing lies inside both closed boxes)::

            hiⱼ − loᵢ ≥ 0 and hiᵢ − loⱼ ≥ 0 in x and in y

        (all four at once for a few rows, the y gaps first for a batch: the same
        pairs), with lo, hi a segment's smallest and largest end coordinate (exact: min and
        max round nothing). On the Switch rung's drooping, S-shaped bodies no pair
        survives (3000 states of random-action episodes: none), so a row costs a
        dozen array operations. Element-wise (no matrix product across rows), so a
        row's answer does not depend on its batch.
        """
        Qs, _ = self.position_rows
        N, n = th.shape
        P = np.zeros((N, 2, n + 1))  # node coordinates (x, y), p₀ = 0
        P[:, 0, 1:] = np.cos(th) @ Qs.T
        P[:, 1, 1:] = ys
        # per segment (x block, then y block): hi and −lo, shape (N, 2n)
        hi = np.maximum(P[:, :, :-1], P[:, :, 1:]).reshape(N, 2 * n)
        neg_lo = np.minimum(P[:, :, :-1], P[:, :, 1:]).reshape(N, 2 * n)
        np.negative(neg_lo, out=neg_lo)
        first, second = self.box_pairs
        # (NaN: no overlap, and the row stays NaN)
        if N < BOX_SPLIT:  # a few rows: the four gaps of every pair at once
            gap = np.take(hi, first, axis=1)
            gap += np.take(neg_lo, second, axis=1)  # (N, 4 · pairs)
            rows, cols = np.nonzero(gap.reshape(N, 4, -1).min(axis=1) >= 0.0)
        else:  # a batch: the y gaps first, the x gaps of the pairs overlapping in y
            m = first.size // 4
            gap = np.take(hi, first[2 * m:], axis=1)
            gap += np.take(neg_lo, second[2 * m:], axis=1)  # (N, 2 · pairs)
            rows, cols = np.nonzero(np.minimum(gap[:, :m], gap[:, m:]) >= 0.0)
            i, j = first[m + cols], first[cols]  # (first = [J, I, J + n, I + n])
            gx = np.minimum(hi[rows, j] + neg_lo[rows, i], hi[rows, i] + neg_lo[rows, j])
            keep = gx >= 0.0
            rows, cols = rows[keep], cols[keep]
        out = np.zeros(N, dtype=bool)
        if rows.size == 0:
            return out
        I, J = self.far_pairs
        i, j = I[cols], J[cols]
        px, py = P[:, 0], P[:, 1]
        ux, uy = np.diff(px, axis=1), np.diff(py, axis=1)
        axi, ayi, uxi, uyi = px[rows, i], py[rows, i], ux[rows, i], uy[rows, i]
        dx, dy = px[rows, j] - axi, py[rows, j] - ayi
        uxj, uyj = ux[rows, j], uy[rows, j]
        uu = uxi * uyj - uyi * uxj  # uᵢ × uⱼ
        s_ij = uxi * dy - uyi * dx
        s_ji = uyj * dx - uxj * dy  # uⱼ × (aᵢ − aⱼ)
        hit = (s_ij * (s_ij + uu) < 0) & (s_ji * (s_ji - uu) < 0)
        out[rows[hit]] = True
        return out

