"""Legendre collocation of the optimal-control state on a uniform mesh (docs/model.md §7).

``intervals`` equal intervals of width h, each carrying a degree-``degree``
polynomial of the state through its start point τ₀ = 0 and the Legendre (Gauss)
points τ₁ … τ_d; the control has one value per Gauss point, so it is a degree
d − 1 polynomial per interval. Pure NumPy: the tables, the node layout and the
interpolants of a solution. The NLP built on them is in :mod:`.ocp`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["Mesh", "collocation_tables", "STATES"]

Array = NDArray[np.float64]

#: State components, in order.
STATES = ("x", "y", "theta", "kappa", "dkappa", "moment", "dmoment")
NX = len(STATES)
IX, IY, ITH, IK, IDK, IM, IDM = range(NX)
#: Largest Legendre degree of the collocation polynomials.
MAX_DEGREE = 9


@lru_cache(maxsize=16)
def collocation_tables(degree: int) -> tuple[Array, Array, Array, Array]:
    """(τ, C, D, w) for Legendre collocation of ``degree`` d on [0, 1].

    τ = (0, τ₁ … τ_d) with τ_j the Gauss–Legendre points; ℓ_r the Lagrange basis
    on τ. ``C[r, j] = ℓ_r'(τ_j)`` (state derivative at the collocation points),
    ``D[r] = ℓ_r(1)`` (end of interval), ``w`` the Gauss weights (sum 1).
    """
    g, gw = np.polynomial.legendre.leggauss(degree)
    tau = np.concatenate([[0.0], (g + 1.0) / 2.0])
    C = np.zeros((degree + 1, degree + 1))
    D = np.zeros(degree + 1)
    for r in range(degree + 1):
        p = np.poly1d([1.0])
        for q in range(degree + 1):
            if q != r:
                p *= np.poly1d([1.0, -tau[q]]) / (tau[r] - tau[q])
        D[r] = p(1.0)
        C[r] = p.deriv()(tau)
    for a in (tau, C, D, gw):
        a.setflags(write=False)
    return tau, C, D, gw / 2.0


def _lagrange(nodes: Array, t: Array) -> Array:
    """Lagrange basis on ``nodes`` at points t: shape (len(t), len(nodes))."""
    t = np.asarray(t, dtype=float)[:, None]
    L = np.ones((t.shape[0], nodes.size))
    for r in range(nodes.size):
        for q in range(nodes.size):
            if q != r:
                L[:, r] *= (t[:, 0] - nodes[q]) / (nodes[r] - nodes[q])
    return L


@dataclass(frozen=True)
class Mesh:
    """The collocation mesh: ``intervals`` × (start + ``degree`` Gauss points) + head.

    Node i = k (d + 1) + j is σ = (k + τ_j)/N; the last node is σ = 1.
    """

    intervals: int
    degree: int

    @property
    def size(self) -> int:
        return self.intervals * (self.degree + 1) + 1

    @property
    def sigma(self) -> Array:
        tau = collocation_tables(self.degree)[0]
        k = np.arange(self.intervals)[:, None]
        return np.append(((k + tau[None, :]) / self.intervals).ravel(), 1.0)

    @property
    def collocation_index(self) -> Array:
        """Node indices of the Gauss points, interval by interval (N·d,)."""
        d = self.degree
        k = np.arange(self.intervals)[:, None]
        return (k * (d + 1) + np.arange(1, d + 1)[None, :]).ravel()

    @property
    def start_index(self) -> Array:
        """Node indices of the interval starts and the head (N + 1,)."""
        return np.arange(self.intervals + 1) * (self.degree + 1)

    @property
    def quadrature(self) -> Array:
        """Weights on all nodes (Gauss at the collocation points, 0 elsewhere)."""
        q = np.zeros(self.size)
        q[self.collocation_index] = np.tile(collocation_tables(self.degree)[3],
                                            self.intervals) / self.intervals
        return q

    def interpolate(self, table: Array, s: Array) -> Array:
        """Evaluate the per-interval state polynomials (node table (size, c)) at s."""
        s = np.asarray(s, dtype=float)
        N, d = self.intervals, self.degree
        k = np.clip(np.floor(s * N).astype(int), 0, N - 1)
        t = s * N - k
        L = _lagrange(collocation_tables(d)[0], t)
        idx = k[:, None] * (d + 1) + np.arange(d + 1)[None, :]
        return np.einsum("ir,irc->ic", L, table[idx])

    def interpolate_control(self, u: Array, s: Array) -> Array:
        """Evaluate the per-interval control polynomials (values (N·d,)) at s."""
        s = np.asarray(s, dtype=float)
        N, d = self.intervals, self.degree
        k = np.clip(np.floor(s * N).astype(int), 0, N - 1)
        t = s * N - k
        L = _lagrange(collocation_tables(d)[0][1:], t)
        return np.einsum("ir,ir->i", L, u.reshape(N, d)[k])
