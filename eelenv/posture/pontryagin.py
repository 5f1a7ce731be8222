"""Pontryagin's necessary conditions for the unconstrained optimal posture.

An independent check of :func:`eelenv.posture.control.optimal` when no path
bound is active (𝒦 = ℳ = 𝒰 = ∞), the head position is free and j_R = M² + εu²
with ε > 0 (docs/model.md §2.3). With the Hamiltonian

    H = M² + εu² + p_x cos θ + p_y sin θ + p_θ κ + p_κ κ' + p_κ' (F(θ) − u)
        + p_M M' + p_M' u,

stationarity ∂H/∂u = 0 gives the control

    u* = (p_κ' − p_M') / (2ε),

and the costates obey p' = −∂H/∂X. x and y enter neither the cost nor a
terminal condition, so p_x = p_y = 0 and

    p_θ'  = −p_κ' F'(θ),   p_κ' = −p_θ,   p_κ'' = −p_κ,
    p_M'  = −2M,           p_M''= −p_M,

(p_κ' is the costate of κ', written ``pdk`` below). Transversality:

* σ = 0: θ(0) = π/2 fixed; κ, κ', M, M' free, so p_κ = p_κ' = p_M = p_M' = 0.
* σ = 1: the tip conditions ψ₁ = κ + M = 0, ψ₂ = κ' + M' = 0 give
  p_κ = p_M (= ν₁) and p_κ' = p_M' (= ν₂); and either θ(1) = θ* (α = ∞) or
  p_θ(1) = 2α (θ(1) − θ*).

That is a two-point boundary-value problem of 10 first-order equations
(θ, κ, κ', M, M', p_θ, p_κ, p_κ', p_M, p_M') with 5 + 5 conditions, solved here
with :func:`scipy.integrate.solve_bvp`. The load is F(θ) from
:class:`eelenv.posture.model.Load` (the one definition).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..validation import check_finite
from .model import BASE_ANGLE, Load
from .result import Posture, SolverError

__all__ = ["pontryagin"]

Array = NDArray[np.float64]

# Order of the BVP unknowns.
_TH, _K, _DK, _M, _DM, _PTH, _PK, _PDK, _PM, _PDM = range(10)


def _guess_from_posture(p: Posture, s: Array, eps: float) -> Array:
    """States from a posture; costates rebuilt from the adjoint equations.

    Integrating p_M' = −2M, p_M'' = −p_M from σ = 0 and using p_κ' = p_M' + 2εu
    gives the costates exactly if the posture is optimal; it is only a guess.
    """
    from scipy.integrate import cumulative_trapezoid

    smp = p.at(s)
    Y = np.zeros((10, s.size))
    Y[_TH], Y[_K], Y[_M] = smp.theta, smp.kappa, smp.moment
    Y[_DK] = np.gradient(smp.kappa, s)
    Y[_DM] = np.gradient(smp.moment, s)
    u = np.interp(s, p.sigma, p.control) if p.control is not None else np.gradient(Y[_DM], s)
    Y[_PM] = -2 * cumulative_trapezoid(Y[_M], s, initial=0.0)
    Y[_PDM] = -cumulative_trapezoid(Y[_PM], s, initial=0.0)
    Y[_PDK] = Y[_PDM] + 2 * eps * u
    Y[_PK] = -np.gradient(Y[_PDK], s)
    Y[_PTH] = -np.gradient(Y[_PK], s)
    return Y


def pontryagin(drag: float, buoyancy: float = 0.0, *, target_angle: float = math.pi,
               alpha: float = math.inf, eps: float = 0.01, guess: Posture | None = None,
               tol: float = 1e-8, nodes: int = 400, max_nodes: int = 50_000,
               raise_on_failure: bool = False) -> Posture:
    """Solve the Pontryagin BVP of the unbounded problem with ``solve_bvp``.

    Parameters
    ----------
    drag, buoyancy : float
        Λ_D ≥ 0 and Λ_B.
    target_angle, alpha, eps : float
        θ*, α (``inf``: hard θ(1) = θ*) and ε > 0 of J = ∫(M² + εu²) + α(θ(1) − θ*)².
    guess : Posture, optional
        Start (e.g. the collocation optimum). Without one: the arc
        θ = π/2 + (θ* − π/2)σ, zero moment and zero costates.
    tol, nodes, max_nodes :
        ``solve_bvp`` tolerance, initial and largest mesh size.

    Returns
    -------
    Posture
        ``kind="optimal"``, ``method="pontryagin (solve_bvp)"``; the costates are
        in ``extra["costates"]`` (rows p_θ, p_κ, p_κ', p_M, p_M' on ``sigma``).
        ``at(s)`` uses the solver's C¹ cubic interpolant.
    """
    from scipy.integrate import solve_bvp

    drag, buoyancy, target_angle, alpha, eps = _checked(drag, buoyancy, target_angle, alpha,
                                                        eps)
    load = Load(drag=drag, buoyancy=buoyancy)
    hard = math.isinf(alpha)
    t0 = time.perf_counter()
    rhs, bc = _equations(load, target_angle, alpha, eps, hard)
    s = np.linspace(0.0, 1.0, nodes)
    Y0 = _guess_from_posture(guess, s, eps) if guess is not None else _arc_guess(s, target_angle)
    sol = solve_bvp(rhs, bc, s, Y0, tol=tol, bc_tol=tol, max_nodes=max_nodes)

    sg = sol.x
    Y = sol.y
    J_run = _running_cost(sol, eps)
    J_term = 0.0 if hard else alpha * float((Y[_TH, -1] - target_angle) ** 2)
    fine, xf, yf = _head_path(sol)

    def interpolant(sv: Array) -> Array:
        Z = sol.sol(sv)
        return np.column_stack([Z[_TH], Z[_K], np.interp(sv, fine, xf),
                                np.interp(sv, fine, yf), Z[_M]])

    u = (Y[_PDK] - Y[_PDM]) / (2 * eps)
    status = "converged" if sol.status == 0 else f"solve_bvp status {sol.status}"
    result = Posture(
        sigma=sg, theta=Y[_TH], kappa=Y[_K], x=np.interp(sg, fine, xf),
        y=np.interp(sg, fine, yf), moment=Y[_M], control=u, kind="optimal",
        params={"drag": drag, "buoyancy": buoyancy, "target_angle": target_angle,
                "alpha": alpha, "eps": eps, "curvature_bound": math.inf,
                "moment_bound": math.inf, "control_bound": math.inf},
        success=bool(sol.success), status=status, message=str(sol.message),
        cost=J_run + J_term, running_cost=J_run, terminal_cost=J_term,
        residual=float(np.max(sol.rms_residuals)), iterations=int(sol.niter),
        solve_time=time.perf_counter() - t0,
        method=f"pontryagin (solve_bvp, tol={tol:g}, {sg.size} nodes)",
        extra={"costates": Y[_PTH:], "sol": sol}, _interpolant=interpolant,
    )
    if raise_on_failure and not result.success:
        raise SolverError(f"Pontryagin BVP failed: {sol.message}", result)
    return result


def _checked(drag: float, buoyancy: float, target_angle: float, alpha: float,
             eps: float) -> tuple[float, float, float, float, float]:
    """Check the load and cost arguments of :func:`pontryagin` (``eps`` must be > 0)."""
    drag = check_finite(drag, "drag", nonnegative=True)
    buoyancy = check_finite(buoyancy, "buoyancy")
    target_angle = check_finite(target_angle, "target_angle")
    alpha = check_finite(alpha, "alpha", nonnegative=True, allow_inf=True)
    eps = check_finite(eps, "eps", nonnegative=True)
    if eps <= 0:
        raise ValueError(f"eps must be positive for the Pontryagin control, got {eps!r}")
    return drag, buoyancy, target_angle, alpha, eps


def _equations(load: Load, target_angle: float, alpha: float, eps: float, hard: bool
               ) -> tuple[Callable[[Array, Array], Array], Callable[[Array, Array], Array]]:
    """The BVP's right-hand side and boundary conditions, for ``solve_bvp``."""

    def rhs(s: Array, Y: Array) -> Array:
        th = Y[_TH]
        u = (Y[_PDK] - Y[_PDM]) / (2 * eps)
        return np.vstack([
            Y[_K], Y[_DK], load.force(th) - u, Y[_DM], u,
            -Y[_PDK] * load.dforce(th), -Y[_PTH], -Y[_PK], -2 * Y[_M], -Y[_PM],
        ])

    def bc(a: Array, b: Array) -> Array:
        end = b[_TH] - target_angle if hard else b[_PTH] - 2 * alpha * (b[_TH] - target_angle)
        return np.array([
            a[_TH] - BASE_ANGLE, a[_PK], a[_PDK], a[_PM], a[_PDM],
            b[_K] + b[_M], b[_DK] + b[_DM], b[_PK] - b[_PM], b[_PDK] - b[_PDM], end,
        ])

    return rhs, bc


def _arc_guess(s: Array, target_angle: float) -> Array:
    """The default start: the arc θ = π/2 + (θ* − π/2)σ, zero moment and costates."""
    Y0 = np.zeros((10, s.size))
    Y0[_TH] = BASE_ANGLE + (target_angle - BASE_ANGLE) * s
    Y0[_K] = target_angle - BASE_ANGLE
    Y0[_M] = -Y0[_K]
    return Y0


def _running_cost(sol: Any, eps: float) -> float:
    """∫(M² + εu²) dσ of the BVP solution by 6-point Gauss panels on its mesh."""
    panels = np.linspace(0.0, 1.0, 2 * sol.x.size + 1)
    g, gw = np.polynomial.legendre.leggauss(6)
    a, b = panels[:-1, None], panels[1:, None]
    sq = (a + (b - a) * (g[None, :] + 1) / 2).ravel()
    wq = ((b - a) * gw[None, :] / 2).ravel()
    Yq = sol.sol(sq)
    uq = (Yq[_PDK] - Yq[_PDM]) / (2 * eps)
    return float(wq @ (Yq[_M] ** 2 + eps * uq ** 2))


def _head_path(sol: Any) -> tuple[Array, Array, Array]:
    """x(σ), y(σ) of the BVP solution on a fine grid: (grid, x, y), fourth order."""
    from scipy.integrate import cumulative_trapezoid

    fine = np.linspace(0.0, 1.0, max(40 * sol.x.size, 20001))
    thf = sol.sol(fine)[_TH]
    xf = cumulative_trapezoid(np.cos(thf), fine, initial=0.0)
    yf = cumulative_trapezoid(np.sin(thf), fine, initial=0.0)
    # Trapezoid plus its end correction (h²/12)(f'(0) − f'(1)) is fourth order.
    hstep = fine[1] - fine[0]
    kq = sol.sol(fine)[_K]
    xf = xf + hstep ** 2 / 12 * (-np.sin(thf[0]) * kq[0] + np.sin(thf) * kq)
    yf = yf + hstep ** 2 / 12 * (np.cos(thf[0]) * kq[0] - np.cos(thf) * kq)
    return fine, xf, yf
