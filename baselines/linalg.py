"""Linear-quadratic building blocks: discrete LQR, steady-state Kalman filter, targets.

Pure NumPy/SciPy on matrices; the controllers in this package build the
matrices from the env's own dynamics (:class:`eelenv.dynamics.task.TaskDynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["LQRGain", "dlqr", "kalman_gain", "steady_target", "spectral_radius"]


def spectral_radius(A: Array) -> float:
    """max |eig(A)| (< 1: the discrete closed loop is stable)."""
    return float(np.abs(np.linalg.eigvals(A)).max())


@dataclass(frozen=True)
class LQRGain:
    """u = −K x minimises Σ xᵀQx + uᵀRu + 2xᵀNu for x₊ = A x + B u.

    Attributes
    ----------
    K : (m, n) gain.  P : (n, n) cost-to-go.  rho : spectral radius of A − BK.
    """

    K: Array
    P: Array
    rho: float


def dlqr(A: Array, B: Array, Q: Array, R: Array, N: Array | None = None) -> LQRGain:
    """Infinite-horizon discrete LQR through the discrete algebraic Riccati equation.

    Raises
    ------
    ValueError
        When the Riccati equation has no stabilising solution (the pair (A, B) is
        not stabilisable, or the cost is not positive enough), with the reason.
    """
    from scipy.linalg import solve_discrete_are

    n, m = B.shape
    if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m):
        raise ValueError(f"inconsistent shapes A{A.shape} B{B.shape} Q{Q.shape} R{R.shape}")
    Nm = np.zeros((n, m)) if N is None else N
    Qs, Rs = 0.5 * (Q + Q.T), 0.5 * (R + R.T)
    try:
        P = solve_discrete_are(A, B, Qs, Rs, s=Nm)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"no stabilising LQR solution: {exc}") from exc
    K = np.linalg.solve(Rs + B.T @ P @ B, B.T @ P @ A + Nm.T)
    rho = spectral_radius(A - B @ K)
    if not np.all(np.isfinite(K)) or rho >= 1.0:
        raise ValueError(f"LQR closed loop is not stable (spectral radius {rho:.6g})")
    return LQRGain(K=K, P=0.5 * (P + P.T), rho=rho)


def kalman_gain(A: Array, C: Array, W: Array, V: Array) -> tuple[Array, Array]:
    """Steady-state Kalman (predictor-corrector) gain for x₊ = Ax + w, y = Cx + v.

    Returns (L, S): the measurement-update gain L = S Cᵀ (C S Cᵀ + V)⁻¹ with S
    the steady prior covariance (dual Riccati equation).
    """
    from scipy.linalg import solve_discrete_are

    try:
        S = solve_discrete_are(A.T, C.T, 0.5 * (W + W.T), 0.5 * (V + V.T))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"no steady-state Kalman filter: {exc}") from exc
    L = S @ C.T @ np.linalg.inv(C @ S @ C.T + V)
    return L, 0.5 * (S + S.T)


def steady_target(A: Array, B: Array, Q: Array, R: Array, N: Array | None,
                  q: Array, r: Array, forcing: Array | None = None) -> tuple[Array, Array]:
    """Best steady state (x*, u*) of the affine-quadratic problem.

    Minimises xᵀQx + uᵀRu + 2xᵀNu + 2qᵀx + 2rᵀu subject to x = A x + B u + c
    (c = ``forcing``, default 0) by its KKT system. With the affine terms, the
    average-cost optimal policy is u = u* − K (x − x*).
    """
    n, m = B.shape
    Nm = np.zeros((n, m)) if N is None else N
    c = np.zeros(n) if forcing is None else forcing
    Z = np.zeros((n, n))
    KKT = np.block([
        [Q, Nm, (np.eye(n) - A).T],
        [Nm.T, R, -B.T],
        [np.eye(n) - A, -B, Z],
    ])
    rhs = np.concatenate([-q, -r, c])
    sol = np.linalg.lstsq(KKT, rhs, rcond=None)[0]
    return sol[:n], sol[n:n + m]
