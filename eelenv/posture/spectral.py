"""Chebyshev numerics on the unit interval σ ∈ [0, 1].

Everything here is a pure function of the resolution ``n`` and is cached, so a
scene or a continuation builds its operators once.

Nodes are the Chebyshev–Lobatto points mapped to [0, 1] and ordered from the base
(σ = 0) to the head (σ = 1), both ends included::

    σ_j = (1 − cos(π j / n)) / 2,   j = 0 … n.

The solvers work in an *integral* formulation: they take the highest derivative as
unknown and integrate it with :func:`integration_matrix`, which is exact for
polynomials of degree ≤ n and far better conditioned than differentiating three
times (docs/model.md §7).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from ..validation import check_int

__all__ = [
    "MIN_RESOLUTION",
    "nodes",
    "integration_matrix",
    "tail_integration_matrix",
    "differentiation_matrix",
    "quadrature_weights",
    "coefficients",
    "coefficient_tail",
    "interpolate",
    "interpolation_matrix",
    "check_resolution",
]

#: Smallest resolution (number of intervals between nodes) the solvers accept.
MIN_RESOLUTION = 8
#: Largest resolution, beyond which dense operators stop making sense here.
MAX_RESOLUTION = 2048

Array = NDArray[np.float64]


def check_resolution(n: object, name: str = "n") -> int:
    """Validate a resolution argument and return it as ``int``.

    Raises
    ------
    ValueError
        If ``n`` is not an integer in ``[MIN_RESOLUTION, MAX_RESOLUTION]``; the
        message names the argument.
    """
    return check_int(n, name, lo=MIN_RESOLUTION, hi=MAX_RESOLUTION, exact=True)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def nodes(n: int) -> Array:
    """Chebyshev–Lobatto nodes on [0, 1], shape ``(n + 1,)``, base first."""
    j = np.arange(n + 1)
    s = 0.5 * (1.0 - np.cos(np.pi * j / n))
    s[0], s[-1] = 0.0, 1.0
    # Symmetrise so that σ_j + σ_{n-j} = 1 to round-off.
    s = 0.5 * (s + (1.0 - s[::-1]))
    return _readonly(s)


@lru_cache(maxsize=64)
def _vandermonde(n: int) -> Array:
    """T_k(x_j) for x = 2σ − 1, shape ``(n + 1, n + 1)``."""
    x = 2.0 * nodes(n) - 1.0
    return np.cos(np.outer(np.arccos(np.clip(x, -1.0, 1.0)), np.arange(n + 1)))


@lru_cache(maxsize=64)
def _values_to_coefficients(n: int) -> Array:
    """Matrix C with ``C @ f`` = Chebyshev coefficients of the interpolant of f.

    Uses the discrete orthogonality of T_k on Lobatto points (exact, no solve).
    """
    T = _vandermonde(n)
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    C = (2.0 / n) * (T * w[:, None]).T  # rows k, columns j
    C[0] *= 0.5
    C[-1] *= 0.5
    return _readonly(C)


def coefficients(values: Array) -> Array:
    """Chebyshev coefficients of the interpolant through ``values`` on :func:`nodes`.

    ``values`` has shape ``(n + 1,)`` or ``(n + 1, m)``.
    """
    n = values.shape[0] - 1
    return _values_to_coefficients(n) @ values


def coefficient_tail(values: Array, k: int = 4) -> float:
    """Size of the last ``k`` Chebyshev coefficients relative to the largest.

    A cheap, standard resolution check: for a resolved smooth function it is at
    round-off level; a large tail means the grid is too coarse.
    """
    c = np.abs(coefficients(np.asarray(values, dtype=float)))
    if c.ndim > 1:
        c = c.max(axis=1)
    scale = max(float(c.max()), 1e-300)
    return float(c[-k:].max() / scale)


@lru_cache(maxsize=64)
def integration_matrix(n: int) -> Array:
    """Matrix Q with ``(Q @ f)_i = ∫_0^{σ_i} f(s) ds``, exact for degree ≤ n."""
    # Integrate the coefficient series: ∫T_k dx = T_{k+1}/(2(k+1)) − T_{k−1}/(2(k−1)).
    m = n + 1
    P = np.zeros((m + 1, m))  # coefficients of the integral (degree n + 1)
    P[1, 0] = 1.0
    if m > 1:
        P[2, 1] = 0.25
    for k in range(2, m):
        P[k + 1, k] += 1.0 / (2 * (k + 1))
        P[k - 1, k] -= 1.0 / (2 * (k - 1))
    x = 2.0 * nodes(n) - 1.0
    T = np.cos(np.outer(np.arccos(np.clip(x, -1.0, 1.0)), np.arange(m + 1)))
    Q = T @ P @ _values_to_coefficients(n)
    Q -= Q[0]  # integral from σ = 0 (x = −1)
    Q *= 0.5  # dσ = dx / 2
    return _readonly(Q)


@lru_cache(maxsize=64)
def tail_integration_matrix(n: int) -> Array:
    """Matrix R with ``(R @ f)_i = ∫_{σ_i}^1 f(s) ds``."""
    Q = integration_matrix(n)
    return _readonly(Q[-1][None, :] - Q)


@lru_cache(maxsize=64)
def quadrature_weights(n: int) -> Array:
    """Clenshaw–Curtis weights: ``w @ f ≈ ∫_0^1 f``."""
    return _readonly(integration_matrix(n)[-1].copy())


@lru_cache(maxsize=64)
def differentiation_matrix(n: int) -> Array:
    """Chebyshev differentiation matrix on :func:`nodes` (d/dσ)."""
    s = nodes(n)
    c = np.ones(n + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(n + 1)
    dS = s[:, None] - s[None, :]
    D = np.outer(c, 1.0 / c) / (dS + np.eye(n + 1))
    D -= np.diag(D.sum(axis=1))  # negative-sum trick for accuracy
    return _readonly(D)


@lru_cache(maxsize=64)
def _barycentric_weights(n: int) -> Array:
    w = (-1.0) ** np.arange(n + 1)
    w[0] *= 0.5
    w[-1] *= 0.5
    return _readonly(w)


def interpolation_matrix(n: int, s: Array) -> Array:
    """Matrix E with ``E @ f`` = interpolant of f (on :func:`nodes`) at points s."""
    s = np.atleast_1d(np.asarray(s, dtype=float))
    x = nodes(n)
    w = _barycentric_weights(n)
    diff = s[:, None] - x[None, :]
    exact = diff == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        r = w / diff
        E = r / r.sum(axis=1, keepdims=True)
    hit = exact.any(axis=1)
    if hit.any():
        E[hit] = exact[hit].astype(float)
    return E


def interpolate(values: Array, s: Array | float) -> Array:
    """Barycentric interpolation of nodal ``values`` at arbitrary σ in [0, 1]."""
    values = np.asarray(values, dtype=float)
    E = interpolation_matrix(values.shape[0] - 1, np.asarray(s, dtype=float))
    out = E @ values
    return out
