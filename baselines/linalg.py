"""Linear-quadratic building blocks: discrete LQR, steady-state Kalman filter, targets.

Pure NumPy/SciPy on matrices; the controllers in this package build the
matrices from the env's own dynamics (:class:`eelenv.dynamics.task.TaskDynamics`).
"""

from __future__ import annotations

import math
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
                  q: Array, r: Array, forcing: Array | None = None, *,
                  x_bound: float | None = None, x_rows: int | None = None,
                  u_bound: float | None = None) -> tuple[Array, Array]:
    """Best steady state (x*, u*) of the affine-quadratic problem.

    Minimises xᵀQx + uᵀRu + 2xᵀNu + 2qᵀx + 2rᵀu subject to x = A x + B u + c
    (c = ``forcing``, default 0), by its KKT system when unbounded. With the affine
    terms, the average-cost optimal policy is u = u* − K (x − x*).

    ``x_bound`` (on the first ``x_rows`` entries of x) and ``u_bound`` bound the
    target: |x_i| ≤ x_bound, |u_j| ≤ u_bound. When the unbounded target breaks
    them, x = (I − A)⁻¹(B u + c) is eliminated and the small QP in u is solved
    (SLSQP); a target the controller cannot hold (outside the held range, or
    beyond the actuators) is never returned. Raises ValueError if the bounded
    problem has no solution.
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
    x, u = sol[:n], sol[n:n + m]
    rows = n if x_rows is None else x_rows
    xb = math.inf if x_bound is None else float(x_bound)
    ub = math.inf if u_bound is None else float(u_bound)
    if np.abs(x[:rows]).max(initial=0.0) <= xb and np.abs(u).max(initial=0.0) <= ub:
        return x, u
    from scipy.optimize import minimize

    # x = S u + s: reduce to the inputs.
    S = np.linalg.solve(np.eye(n) - A, B)
    s = np.linalg.solve(np.eye(n) - A, c)
    Hu = S.T @ Q @ S + R + S.T @ Nm + Nm.T @ S
    Hu = Hu + Hu.T  # gradient of the quadratic form is Hu u
    gu = 2 * (S.T @ Q @ s + Nm.T @ s + S.T @ q + r)
    cons = []
    if math.isfinite(xb):
        Sr, sr = S[:rows], s[:rows]
        cons.append({"type": "ineq", "fun": lambda v: np.concatenate([xb - Sr @ v - sr,
                                                                      xb + Sr @ v + sr]),
                     "jac": lambda v: np.vstack([-Sr, Sr])})
    bounds = [(-ub, ub)] * m if math.isfinite(ub) else None
    u0 = np.zeros(m)  # x = s: feasible when the forcing alone keeps x in bounds
    scale = 1.0 / max(np.abs(Hu).max(), np.abs(gu).max(), 1e-300)  # SLSQP wants O(1)
    Hs, gs = Hu * scale, gu * scale
    res = minimize(lambda v: 0.5 * v @ Hs @ v + gs @ v, u0, jac=lambda v: Hs @ v + gs,
                   method="SLSQP", bounds=bounds, constraints=cons,
                   options={"ftol": 1e-15, "maxiter": 1000})
    v = np.asarray(res.x, dtype=float)
    xv = S @ v + s
    tol = 1e-7 * max(1.0, xb if math.isfinite(xb) else 1.0)
    if (not res.success or np.abs(xv[:rows]).max(initial=0.0) > xb + tol
            or np.abs(v).max(initial=0.0) > ub + tol):
        raise ValueError(f"no steady target within |x| ≤ {xb:g}, |u| ≤ {ub:g}: {res.message}")
    return xv, v
