"""Equilibrium shapes: the passive filament and the proprioceptive feedback law.

Both solve the shape equation (E) of :mod:`eelenv.posture.model`,

    θ''' = F(θ; Λ) = Λ_B cos θ − Λ_D sin²θ,   θ(0) = π/2,  θ''(1) = 0,

closed at the tip by either

* ``"free"`` — θ'(1) = 0, no tip moment (passive filament, docs/model.md §2.1), or
* ``"angle"`` — θ(1) = θ_tip, the head held at an angle (the proprioceptive
  "forward-facing" conditions with θ_tip = π, docs/model.md §2.2, where Λ is the rescaled
  Λ̄ = Λ B_p/(B_p + B_a)).

Default method (``"spectral"``): the unknown is w = θ''' on n + 1 Chebyshev nodes,
integrated with the boundary conditions built in::

    θ'' = −R w,   θ' = c + R R w,   θ = π/2 + c σ + Q R R w,

(Q integrates from the base, R to the tip; c = θ'(1) is 0 for a free tip and an
unknown fixed by θ(1) = θ_tip otherwise), and Newton's method solves
w − F(θ(w)) = 0. The Jacobian I − diag(F'(θ)) ∂θ/∂w is a compact perturbation of
the identity, so the iteration is well conditioned at any resolution. The
resolution doubles until the Chebyshev tail of θ is below ``tol``.

Cross-check (``method="solve_bvp"``): :func:`scipy.integrate.solve_bvp` on the
first-order system (θ, θ', θ'').
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..validation import check_choice, check_finite, check_int
from . import spectral
from .model import BASE_ANGLE, Load
from .model import integral_operators as _operators
from .result import Posture, SolverError, SpectralSolution
from .stepper import Relative, adaptive

__all__ = ["passive", "proprioceptive", "equilibrium", "check_tol", "DEFAULT_TOL",
           "MIN_TOL"]

Array = NDArray[np.float64]
Tip = Literal["free", "angle"]
Method = Literal["spectral", "solve_bvp"]

#: Default accuracy target (Chebyshev tail of θ and Newton residual scale).
DEFAULT_TOL = 1e-11
#: Smallest accepted tol: below it Newton's update test asks for less than the
#: round-off of θ (|u| up to ~1e4 at large loads).
MIN_TOL = 1e-14
#: Largest residual of w − F(θ(w)) between the nodes (on the 2n grid), relative
#: to 1 + Λ_D + |Λ_B|, of a solution the automatic resolution calls resolved; the
#: resolved solutions measured stay below 1e-9 (passive Λ_D ≤ 1e4, |Λ_B| ≤ 100;
#: proprioceptive Λ̄_D ≤ 400, θ(1) ≤ 30), an unresolved one (θ(1) = 1000) is ~1.
BETWEEN_NODES_TOL = 1e-6
_START_RESOLUTION = 24
_MAX_AUTO_RESOLUTION = 512
#: Largest change of θ (rad) accepted in one continuation step.
_MAX_ANGLE_STEP = 0.3
#: Largest Λ_D + |Λ_B| solved by Newton straight from the zero-load shape.
_DIRECT_LOAD = 20.0
_MAX_HOMOTOPY_STEPS = 400


# ----------------------------------------------------------------------------------
# The discrete problem
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Problem:
    """Residual and Jacobian of the collocated shape equation at resolution n."""

    n: int
    tip: Tip
    tip_angle: float

    @property
    def size(self) -> int:
        return self.n + 1 + (self.tip == "angle")

    def theta(self, u: Array) -> Array:
        return BASE_ANGLE + _operators(self.n, self.tip)[0] @ u

    def residual(self, u: Array, load: Load) -> Array:
        th = self.theta(u)
        g = u[: self.n + 1] - load.force(th)
        if self.tip == "angle":
            g = np.append(g, th[-1] - self.tip_angle)
        return g

    def jacobian(self, u: Array, load: Load) -> Array:
        A = _operators(self.n, self.tip)[0]
        th = self.theta(u)
        J = -load.dforce(th)[:, None] * A
        J[:, : self.n + 1] += np.eye(self.n + 1)
        if self.tip == "angle":
            J = np.vstack([J, A[-1]])
        return J

    def dparam(self, u: Array, name: str) -> Array:
        """∂G/∂Λ for a load parameter (the residual is linear in Λ), or ∂G/∂θ_tip."""
        if name == "tip_angle":
            if self.tip != "angle":
                raise ValueError("tip_angle is a parameter only of the angled tip")
            g = np.zeros(self.size)
            g[-1] = -1.0
            return g
        g = -Load.dforce_dparam(self.theta(u), name)
        if self.tip == "angle":
            g = np.append(g, 0.0)
        return g

    def zero_load_guess(self) -> Array:
        """The exact solution at zero load: upright, or a uniform arc to θ_tip."""
        u = np.zeros(self.size)
        if self.tip == "angle":
            u[-1] = self.tip_angle - BASE_ANGLE
        return u

    def resample(self, u: Array, n_new: int) -> Array:
        """Interpolate the unknown to another resolution."""
        w = spectral.interpolate(u[: self.n + 1], spectral.nodes(n_new))
        return np.append(w, u[self.n + 1:]) if self.tip == "angle" else w

    def posture(self, u: Array, load: Load, *, kind: str, params: dict[str, Any],
                success: bool, message: str, status: str, solve_time: float,
                iterations: int, residual: float, gain: float | None) -> Posture:
        n = self.n
        A, Ak = _operators(n, self.tip)
        s = spectral.nodes(n)
        Q = spectral.integration_matrix(n)
        th = BASE_ANGLE + A @ u
        ka = Ak @ u
        x = Q @ np.cos(th)
        y = Q @ np.sin(th)
        moment = gain * ka if gain is not None else None
        cols = [th, ka, x, y] + ([moment] if moment is not None else [])
        table = np.column_stack(cols)

        def interpolant(sq: Array, _t: Array = table, _n: int = n) -> Array:
            return spectral.interpolation_matrix(_n, sq) @ _t

        return Posture(
            sigma=s, theta=th, kappa=ka, x=x, y=y, moment=moment, kind=kind,
            params=params, success=success, message=message, status=status,
            solve_time=solve_time, iterations=iterations, residual=residual,
            method=f"spectral(n={n})", quadrature=spectral.quadrature_weights(n),
            spectral=SpectralSolution(n=n, unknown=u.copy(), tip=self.tip,
                                      tail=spectral.coefficient_tail(th)),
            _interpolant=interpolant,
        )


@dataclass
class _NewtonResult:
    u: Array
    converged: bool
    iterations: int
    residual: float
    message: str


def _newton(problem: _Problem, u0: Array, load: Load, *, tol: float,
            maxiter: int = 50) -> _NewtonResult:
    """Damped Newton on the collocated equations.

    Converged when the update is below ``tol`` relative to the size of u (after at
    least one step) and the residual is small; the step is halved while the
    residual norm grows (Armijo-style backtracking), so a poor guess fails
    visibly instead of wandering.
    """
    u = np.array(u0, dtype=float)
    g = problem.residual(u, load)
    gnorm = float(np.linalg.norm(g, np.inf))
    scale = 1.0 + load.drag + abs(load.buoyancy)
    if not np.isfinite(gnorm):
        return _NewtonResult(u, False, 0, gnorm, "non-finite residual at the initial guess")
    for it in range(1, maxiter + 1):
        try:
            du = np.linalg.solve(problem.jacobian(u, load), -g)
        except np.linalg.LinAlgError:
            return _NewtonResult(u, False, it, gnorm, "singular Jacobian (at a fold?)")
        lam = 1.0
        while True:
            u_new = u + lam * du
            g_new = problem.residual(u_new, load)
            gn_new = float(np.linalg.norm(g_new, np.inf))
            if np.isfinite(gn_new) and (gn_new <= (1 - 1e-4 * lam) * gnorm
                                        or gn_new <= 1e3 * tol * scale):
                break
            lam *= 0.5
            if lam < 1e-4:
                return _NewtonResult(u, False, it, gnorm,
                                     "line search failed: no descent from this guess")
        u, g, gnorm = u_new, g_new, gn_new
        step = lam * float(np.linalg.norm(du, np.inf))
        if step <= tol * (1.0 + float(np.linalg.norm(u, np.inf))) and gnorm <= 1e3 * tol * scale:
            return _NewtonResult(u, True, it, gnorm, f"converged in {it} Newton iterations")
    return _NewtonResult(u, False, maxiter, gnorm, f"no convergence in {maxiter} iterations")


# ----------------------------------------------------------------------------------
# Public solvers
# ----------------------------------------------------------------------------------
def _check_tip(tip: object) -> Tip:
    return check_choice(tip, "tip", ("free", "angle"))


def _check_guess_samples(guess: object) -> Array:
    """θ samples of a guess that is not a Posture (``ValueError`` naming ``guess``)."""
    bad = ValueError(f"guess must be a Posture or a 1-D array of at least 2 finite θ "
                     f"samples, got {guess!r}")
    if isinstance(guess, (str, bytes)):
        raise bad
    try:
        th = np.asarray(guess, dtype=float)
    except (TypeError, ValueError):
        raise bad from None
    if th.ndim != 1 or th.size < 2 or not np.all(np.isfinite(th)):
        raise bad
    return th


def check_tol(tol: object) -> float:
    """The Newton/resolution tolerance, in [MIN_TOL, 1) (``ValueError`` naming tol)."""
    t = check_finite(tol, "tol", nonnegative=True)
    if not MIN_TOL <= t < 1:
        raise ValueError(f"tol must be in [{MIN_TOL:g}, 1), got {tol!r}")
    return t


def _between_nodes(problem: _Problem, u: Array, load: Load) -> float:
    """max |w − F(θ(w))| on the 2n grid (u interpolated), relative to 1 + Λ_D + |Λ_B|.

    Newton makes the residual vanish at the n + 1 nodes only; between them it
    measures whether the polynomial solution resolves the equation.
    """
    fine = _Problem(2 * problem.n, problem.tip, problem.tip_angle)
    r = fine.residual(problem.resample(u, fine.n), load)
    return float(np.max(np.abs(r))) / (1.0 + load.drag + abs(load.buoyancy))


def _initial_unknown(problem: _Problem, guess: object) -> Array | None:
    """Turn a guess (None, Posture, or θ samples) into the unknown u."""
    if guess is None:
        return None
    if isinstance(guess, Posture):
        sol = guess.spectral
        if sol is not None and sol.tip == problem.tip:
            if sol.n == problem.n:
                return np.array(sol.unknown, dtype=float)
            return _Problem(int(sol.n), problem.tip, problem.tip_angle).resample(
                np.asarray(sol.unknown), problem.n)
        th = guess.at(spectral.nodes(problem.n)).theta
    else:
        th = _check_guess_samples(guess)
        th = np.interp(spectral.nodes(problem.n), np.linspace(0, 1, th.size), th)
    # Least-squares fit of u to the sampled θ (the map u -> θ is linear).
    A = _operators(problem.n, problem.tip)[0]
    u, *_ = np.linalg.lstsq(A, th - BASE_ANGLE, rcond=None)
    return np.asarray(u, dtype=np.float64)


#: Initial mesh of :func:`scipy.integrate.solve_bvp` (``bvp_nodes``): at least 3 points
#: (2 end points and one inside), at most 10⁵ (the collocation system grows with it).
MIN_BVP_NODES, MAX_BVP_NODES = 3, 100_000


def equilibrium(load: Load, *, tip: Tip = "free", tip_angle: float = math.pi,
                n: int | None = None, tol: float = DEFAULT_TOL, guess: object = None,
                method: Method = "spectral", kind: str = "equilibrium",
                gain: float | None = None, params: dict[str, Any] | None = None,
                raise_on_failure: bool = False, bvp_nodes: int = 200) -> Posture:
    """Solve θ''' = F(θ; Λ) with the base upright and a free or angled tip.

    Parameters
    ----------
    load : Load
        Drag and buoyancy (already rescaled by the caller where that applies).
    tip : {"free", "angle"}
        Tip condition besides θ''(1) = 0: θ'(1) = 0 or θ(1) = ``tip_angle``.
    n : int, optional
        Chebyshev resolution; by default it doubles from 24 until the Chebyshev
        tail of θ is below ``tol`` (up to 512).
    tol : float
        Accuracy target in [1e-14, 1): Newton update and Chebyshev tail (spectral)
        or the ``tol`` of :func:`scipy.integrate.solve_bvp`. With the automatic
        resolution a solution also counts as resolved only when the residual
        between the nodes (on the 2n grid) is below 1e-6 (1 + Λ_D + |Λ_B|); one
        that is not by n = 512 is reported as failed.
    guess : Posture or array_like, optional
        Starting shape. Without one, Newton starts from the exact zero-load
        solution and, if that fails, follows the load up from zero (homotopy).
    method : {"spectral", "solve_bvp"}
    gain : float, optional
        B_a/B_p ≥ 0 of a proprioceptive moment (``moment`` = gain·κ), as
        :func:`proprioceptive` takes it.
    bvp_nodes : int
        The initial mesh of ``method="solve_bvp"`` (:data:`MIN_BVP_NODES` …
        :data:`MAX_BVP_NODES`).
    raise_on_failure : bool
        Raise :class:`SolverError` instead of returning ``success=False``.

    Notes
    -----
    Every bad argument is a ``ValueError`` naming it (a load that is not a
    :class:`Load`, a negative gain, a mesh too small or too large).
    """
    if not isinstance(load, Load):
        raise ValueError(f"load must be a Load (eelenv.posture.model.Load(drag=..., "
                         f"buoyancy=...)), got {type(load).__name__} {load!r}")
    tip = _check_tip(tip)
    tip_angle = check_finite(tip_angle, "tip_angle")
    tol = check_tol(tol)
    if gain is not None:
        gain = check_finite(gain, "gain", nonnegative=True)
    bvp_nodes = check_int(bvp_nodes, "bvp_nodes", lo=MIN_BVP_NODES, hi=MAX_BVP_NODES)
    check_choice(method, "method", ("spectral", "solve_bvp"))
    if n is not None:
        n = spectral.check_resolution(n, "n")
    params = dict(params or {"drag": load.drag, "buoyancy": load.buoyancy})
    t0 = time.perf_counter()
    if method == "solve_bvp":
        result = _solve_bvp(load, tip, tip_angle, tol=tol, guess=guess, kind=kind,
                            gain=gain, params=params, nodes=bvp_nodes)
    else:
        result = _solve_spectral(load, tip, tip_angle, n=n, tol=tol, guess=guess,
                                 kind=kind, gain=gain, params=params)
    result = result.replace(solve_time=time.perf_counter() - t0)
    if raise_on_failure and not result.success:
        raise SolverError(f"{kind} solve failed: {result.message}", result)
    return result


def _solve_spectral(load: Load, tip: Tip, tip_angle: float, *, n: int | None,
                    tol: float, guess: object, kind: str, gain: float | None,
                    params: dict[str, Any]) -> Posture:
    auto = n is None
    # Boundary layers have width ~ Λ^{-1/3}: start finer for large loads.
    scale = load.drag + abs(load.buoyancy)
    n_cur = (_START_RESOLUTION * (1 if scale < 50 else 2 if scale < 2000 else 4)
             if auto else int(n))  # type: ignore[arg-type]
    if auto and isinstance(guess, Posture) and guess.spectral is not None:
        n_cur = max(n_cur, int(guess.spectral.n))
    problem = _Problem(n_cur, tip, tip_angle)
    u0 = _initial_unknown(problem, guess)
    total_it = 0
    note = ""
    res = None
    if u0 is not None:
        res = _newton(problem, u0, load, tol=tol)
        total_it += res.iterations
    if res is None or not res.converged:
        # From the zero-load shape Newton is only trusted for small loads: for
        # large ones it can converge to a distant (looped) solution, so follow
        # the load up from zero instead.
        if scale <= _DIRECT_LOAD:
            res0 = _newton(problem, problem.zero_load_guess(), load, tol=tol)
            total_it += res0.iterations
        else:
            res0 = _NewtonResult(problem.zero_load_guess(), False, 0, math.inf, "")
        while not res0.converged:
            res0, k = _homotopy(problem, load, tol=tol)
            total_it += res0.iterations
            note = f" (reached by continuation from zero load in {k} steps)"
            if res0.converged or not auto or problem.n >= 4 * _START_RESOLUTION:
                break
            problem = _Problem(2 * problem.n, tip, tip_angle)  # retry finer
        res = res0
    unresolved = ""
    while res.converged and auto:
        tail = spectral.coefficient_tail(problem.theta(res.u))
        between = _between_nodes(problem, res.u, load) if tail <= tol else math.nan
        if (tail <= tol and between <= BETWEEN_NODES_TOL) or problem.n >= _MAX_AUTO_RESOLUTION:
            if tail > tol:
                note += f"; resolution capped at n={problem.n} (Chebyshev tail {tail:.1e})"
            between = _between_nodes(problem, res.u, load) if math.isnan(between) else between
            if between > BETWEEN_NODES_TOL:
                # Solved at the nodes but not between them: not a solution to report.
                unresolved = (f"not resolved: Newton converged on n={problem.n} nodes but "
                              f"the residual between them is {between:.2g} (1 + Λ_D + |Λ_B|) "
                              f"> {BETWEEN_NODES_TOL:g} (1 + Λ_D + |Λ_B|) at the largest "
                              f"resolution tried; ")
            break
        u_next = problem.resample(res.u, 2 * problem.n)
        problem = _Problem(2 * problem.n, tip, tip_angle)
        res = _newton(problem, u_next, load, tol=tol)
        total_it += res.iterations
    if unresolved:
        res = _NewtonResult(res.u, False, res.iterations, res.residual,
                            unresolved + res.message)
    status = "converged" if res.converged else "failed"
    return problem.posture(res.u, load, kind=kind, params=params, success=res.converged,
                           message=res.message + note, status=status, solve_time=0.0,
                           iterations=total_it, residual=res.residual, gain=gain)


def _homotopy(problem: _Problem, load: Load, *, tol: float) -> tuple[_NewtonResult, int]:
    """Follow the load t·Λ up from near zero to t = 1 (used when Newton fails).

    Steps are geometric in t (the shapes change on the scale Λ^{1/3}): the first
    trial is t = 1/max(Λ_D + |Λ_B|, 1), then t → min(1, r t) with r = 2 growing by
    1.5 (to 4) after easy steps (≤ 4 Newton iterations) and r − 1 halving after a
    failure or a shape change above 0.3 rad, so the path stays on the branch
    connected to the zero-load solution (:class:`~eelenv.posture.stepper.Relative`).
    Returns the last Newton result and the number of attempts.
    """
    scale = load.drag + abs(load.buoyancy)
    state = {"u": problem.zero_load_guess(), "its": 0, "res": None,
             "last": _NewtonResult(problem.zero_load_guess(), False, 0, math.inf,
                                   "homotopy did not start")}

    def attempt(t: float, t_next: float) -> tuple[bool, bool]:
        res = _newton(problem, state["u"], load.scaled(t_next), tol=tol)
        state["its"] += res.iterations
        state["res"] = res
        jump = float(np.max(np.abs(problem.theta(res.u) - problem.theta(state["u"]))))
        if res.converged and jump <= _MAX_ANGLE_STEP:
            state["u"], state["last"] = res.u, res
            return True, res.iterations <= 4
        return False, False

    out = adaptive(attempt, 0.0, 1.0, Relative(min(1.0, 1.0 / max(scale, 1.0))),
                   max_attempts=_MAX_HOMOTOPY_STEPS)
    k, its, last, res = out.attempts, state["its"], state["last"], state["res"]
    if out.status == "reached":
        last.iterations = its
        return last, k
    if out.status == "stalled":
        why = res.message if not res.converged else "shape jumped"
        return (_NewtonResult(state["u"], False, its, res.residual,
                              f"homotopy stalled at {out.value:.6g} of the load "
                              f"(a fold?): {why}"), k)
    return _NewtonResult(state["u"], False, its, last.residual, "homotopy: too many steps"), k


def _solve_bvp(load: Load, tip: Tip, tip_angle: float, *, tol: float, guess: object,
               kind: str, gain: float | None, params: dict[str, Any],
               nodes: int) -> Posture:
    """Cross-check: solve_bvp on Y = (θ, θ', θ'', x, y), x' = cos θ, y' = sin θ."""
    from scipy.integrate import solve_bvp

    def rhs(s: Array, Y: Array) -> Array:
        return np.vstack([Y[1], Y[2], load.force(Y[0]), np.cos(Y[0]), np.sin(Y[0])])

    def bc(ya: Array, yb: Array) -> Array:
        third = yb[1] if tip == "free" else yb[0] - tip_angle
        return np.array([ya[0] - BASE_ANGLE, yb[2], third, ya[3], ya[4]])

    s = np.linspace(0.0, 1.0, nodes)
    if isinstance(guess, Posture):
        smp = guess.at(s)
        th, ka, xg, yg = smp.theta, smp.kappa, smp.x, smp.y
    else:
        if guess is not None:
            g = np.asarray(guess, dtype=float)
            th = np.interp(s, np.linspace(0, 1, g.size), g)
        elif tip == "free":
            th = np.full_like(s, BASE_ANGLE)
        else:
            th = BASE_ANGLE + (tip_angle - BASE_ANGLE) * s
        ka = np.gradient(th, s)
        xg, yg = np.cumsum(np.cos(th)) / nodes, np.cumsum(np.sin(th)) / nodes
    Y0 = np.vstack([th, ka, np.gradient(ka, s), xg, yg])
    scale = load.drag + abs(load.buoyancy)
    if guess is None and scale > _DIRECT_LOAD:
        # Independent homotopy for the cross-check (it shares nothing with the
        # spectral path): raise the load geometrically along the ray t·Λ, each
        # solve warm-started from the previous mesh and solution.
        full = load
        x_mesh, Y = s, Y0
        t0 = 2.0 / scale
        for t in np.geomspace(t0, 1.0, 2 + int(np.ceil(np.log(1 / t0) / np.log(1.4)))):
            load = full.scaled(float(t))
            sol = solve_bvp(rhs, bc, x_mesh, Y, tol=max(tol, 1e-6), max_nodes=20000)
            if not sol.success:
                break
            x_mesh, Y = sol.x, sol.y
        load = full
        sol = solve_bvp(rhs, bc, x_mesh, Y, tol=tol, max_nodes=100000, bc_tol=tol)
    else:
        sol = solve_bvp(rhs, bc, s, Y0, tol=tol, max_nodes=100000, bc_tol=tol)
    sg = sol.x
    th, ka, x, y = sol.y[0], sol.y[1], sol.y[3], sol.y[4]
    moment = gain * ka if gain is not None else None

    def interpolant(sq: Array) -> Array:
        Y = sol.sol(sq)
        cols = [Y[0], Y[1], Y[3], Y[4]]
        if gain is not None:
            cols.append(gain * Y[1])
        return np.column_stack(cols)

    status = "converged" if sol.status == 0 else f"solve_bvp status {sol.status}"
    return Posture(
        sigma=sg, theta=th, kappa=ka, x=x, y=y, moment=moment, kind=kind, params=params,
        success=bool(sol.success), message=str(sol.message), status=status,
        iterations=int(sol.niter), residual=float(np.max(sol.rms_residuals)),
        method=f"solve_bvp(tol={tol:g})", _interpolant=interpolant,
    )


def passive(drag: float, buoyancy: float = 0.0, *, n: int | None = None,
            tol: float = DEFAULT_TOL, guess: object = None, method: Method = "spectral",
            raise_on_failure: bool = False) -> Posture:
    """Passive filament (M = 0, docs/model.md §2.1): θ''' = Λ_B cos θ − Λ_D sin²θ,
    θ(0) = π/2, θ'(1) = 0, θ''(1) = 0.

    Parameters
    ----------
    drag : float
        Λ_D ≥ 0.
    buoyancy : float
        Λ_B (negative = heavier than water).
    n, tol, guess, method, raise_on_failure
        See :func:`equilibrium`.

    Returns
    -------
    Posture
        ``kind="passive"``; check ``success``.

    Examples
    --------
    >>> p = passive(100.0)
    >>> p.success, round(p.effective_length, 4)  # doctest: +SKIP
    """
    load = Load(drag=drag, buoyancy=buoyancy)
    return equilibrium(load, tip="free", n=n, tol=tol, guess=guess, method=method,
                       kind="passive", raise_on_failure=raise_on_failure,
                       params={"drag": load.drag, "buoyancy": load.buoyancy})


def proprioceptive(drag: float, buoyancy: float = 0.0, *, gain: float | None = None,
                   tip_angle: float = math.pi, n: int | None = None,
                   tol: float = DEFAULT_TOL, guess: object = None,
                   method: Method = "spectral", raise_on_failure: bool = False) -> Posture:
    """Proprioceptive feedback M = B_a κ (docs/model.md §2.2) with forward-facing BCs.

    The law only rescales the load, so this solves (E) for the *rescaled*
    parameters Λ̄ = Λ B_p/(B_p + B_a) — ``drag`` and ``buoyancy`` are Λ̄_D and
    Λ̄_B — with θ(0) = π/2, θ''(1) = 0, θ(1) = ``tip_angle`` (π: head upstream).

    Parameters
    ----------
    drag, buoyancy : float
        Λ̄_D ≥ 0 and Λ̄_B.
    gain : float, optional
        B_a/B_p. When given, ``moment`` = gain·κ (in units of B_p/l) is filled in.
        It does not change the shape, which depends on Λ̄ only.
    tip_angle : float
        θ(1), π by default.

    Returns
    -------
    Posture
        ``kind="proprioceptive"``. At larger drag there are several solutions
        and folds; follow them with :func:`eelenv.posture.continuation`.
    """
    load = Load(drag=drag, buoyancy=buoyancy)
    tip_angle = check_finite(tip_angle, "tip_angle")
    if gain is not None:
        gain = check_finite(gain, "gain", nonnegative=True)
    params: dict[str, Any] = {"drag": load.drag, "buoyancy": load.buoyancy,
                              "tip_angle": tip_angle}
    if gain is not None:
        params["gain"] = gain
    return equilibrium(load, tip="angle", tip_angle=tip_angle, n=n, tol=tol, guess=guess,
                       method=method, kind="proprioceptive", gain=gain, params=params,
                       raise_on_failure=raise_on_failure)


def _problem_for(posture: Posture) -> _Problem:
    """The discrete problem a spectral posture was solved on (for continuation)."""
    sol = posture.spectral
    if sol is None:
        raise ValueError("the posture does not come from the spectral solver (method='spectral')")
    return _Problem(int(sol.n), sol.tip, float(posture.params.get("tip_angle", math.pi)))

