"""Continuation of equilibrium postures in a load parameter.

Two methods, both warm-started and adaptive:

* ``"natural"`` — step the parameter, Newton from the previous posture. Stops,
  and says so, at a fold (where the branch turns back) or a failure.
* ``"arclength"`` — pseudo-arclength: parametrise the branch by its arc length in
  (θ, Λ/Λ_ref) and follow it through folds, which are located and reported.

Steps grow after easy corrections and shrink after hard ones or when θ moves by
more than ``max_angle_step`` radians, so a step never hops silently to another
branch (the step rule of :mod:`eelenv.posture.stepper`; natural continuation is
its :func:`~eelenv.posture.stepper.adaptive` loop). Every point carries its
branch label (x(1) sign, docs/model.md §2.3) and its admissibility flag (docs/model.md §2.5); the
:class:`Branch` says where either changes.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..validation import check_choice, check_finite, check_int
from . import spectral
from .equilibrium import (
    DEFAULT_TOL,
    _newton,
    _Problem,
    _problem_for,
    check_tol,
    passive,
    proprioceptive,
)
from .model import Load, integral_operators
from .result import Posture
from .stepper import Additive, Branch, adaptive, check_step

__all__ = ["Branch", "MAX_LOAD", "continuation"]

Array = NDArray[np.float64]
Parameter = Literal["drag", "buoyancy", "tip_angle"]
_PARAMETERS = ("drag", "buoyancy", "tip_angle")
#: Largest |stop| of a load parameter (Λ_D, Λ_B): the passive solver is checked to
#: 1e6 (n = 192), and a span beyond it makes the default steps (span/50) useless.
MAX_LOAD = 1e6
_KINDS = ("passive", "proprioceptive")


def _start_posture(start: Posture | str, parameter: str, params: dict[str, Any],
                   tol: float, n: int | None) -> Posture:
    if isinstance(start, Posture):
        if start.kind not in _KINDS:
            raise ValueError(f"start must be a passive or proprioceptive Posture, got "
                             f"kind={start.kind!r} (optimal postures continue in "
                             "eelenv.posture.control)")
        if not start.success:
            raise ValueError(f"start posture did not converge: {start.message}")
        if start.spectral is None:
            raise ValueError("start must come from the spectral solver (method='spectral')")
        return start
    if start not in _KINDS:
        raise ValueError(f"start must be a Posture or one of {_KINDS}, got {start!r}")
    kw = dict(params)
    kw.setdefault("drag", 0.0)
    if start == "passive":
        kw.pop("tip_angle", None)
        p = passive(**kw, tol=tol, n=n)
    else:
        p = proprioceptive(**kw, tol=tol, n=n)
    if not p.success:
        raise ValueError(f"could not solve the start posture: {p.message}")
    return p


def continuation(start: Posture | str, parameter: Parameter, stop: float, *,
                 method: Literal["natural", "arclength"] = "natural",
                 step: float | None = None, min_step: float | None = None,
                 max_step: float | None = None, max_points: int = 2000,
                 max_angle_step: float = 0.2, scale: float | None = None,
                 tol: float = DEFAULT_TOL, n: int | None = None, label: str | None = None,
                 progress: bool = False, **params: float) -> Branch:
    """Follow an equilibrium branch in ``parameter`` up (or down) to ``stop``.

    Parameters
    ----------
    start : Posture or {"passive", "proprioceptive"}
        First point, or the kind of posture to start from; then ``params``
        (``drag=…, buoyancy=…, tip_angle=…``) give the starting values.
    parameter : {"drag", "buoyancy", "tip_angle"}
        The parameter to vary (for proprioceptive postures: the rescaled Λ̄, or the
        held head angle θ(1)).
    stop : float
        Final value of the parameter (|stop| ≤ ``MAX_LOAD`` = 1e6 for Λ_D, Λ_B).
    method : {"natural", "arclength"}
        Natural continuation stops at folds; pseudo-arclength follows them.
    step, min_step, max_step : float, optional
        Initial, smallest and largest step, each > 0 (parameter units for natural,
        arclength units for arclength). Defaults scale with |stop − start|.
    max_points : int
        Safety cap on the number of points.
    max_angle_step : float
        Largest change of θ (rad, max over σ) accepted in one step.
    scale : float, optional
        Λ_ref > 0 of the arclength metric (parameter units equal to one radian of θ).
    tol, n
        Newton tolerance in [1e-14, 1) and Chebyshev resolution (default: that of
        the start).
    label : str, optional
        Name of the branch; defaults to ``"<kind> <parameter> up|down"``.
    progress : bool
        Show a tqdm progress bar over the parameter range.

    Returns
    -------
    Branch
        ``success`` tells whether ``stop`` was reached; failures and folds are in
        ``message`` and ``folds``, never skipped silently.
    """
    stop, step, min_step, max_step, scale, tol, max_angle_step, n = _checked(
        start, parameter, stop, method, step=step, min_step=min_step, max_step=max_step,
        scale=scale, tol=tol, max_points=max_points, max_angle_step=max_angle_step, n=n,
        params=params)
    t0 = time.perf_counter()
    p0 = _start_posture(start, parameter, params, tol, n)
    a = float(p0.params[parameter])
    span = abs(stop - a)
    kind = p0.kind
    direction = "up" if stop >= a else "down"
    branch = Branch(parameter=parameter, label=label or f"{kind} {parameter} {direction}",
                    method=method)
    branch.add(a, p0)
    if span == 0.0:
        branch.success, branch.message = True, "start equals stop"
        return branch
    _follow(branch, p0, parameter, stop, method, span=span, progress=progress, step=step,
            min_step=min_step, max_step=max_step, max_points=max_points,
            max_angle=max_angle_step, scale=scale, tol=tol)
    branch.solve_time = time.perf_counter() - t0
    return branch


def _follow(branch: Branch, p0: Posture, parameter: str, stop: float, method: str, *,
            span: float, progress: bool, step: float | None, min_step: float | None,
            max_step: float | None, max_points: int, max_angle: float, scale: float | None,
            tol: float) -> None:
    """Run the natural or arclength loop from ``p0`` into ``branch``, with its progress bar."""
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=span, desc=branch.label, unit=parameter, leave=False)
    try:
        if method == "natural":
            _natural(branch, p0, parameter, stop, step=step, min_step=min_step,
                     max_step=max_step, max_points=max_points, max_angle=max_angle,
                     tol=tol, bar=bar)
        else:
            _arclength(branch, p0, parameter, stop, step=step, min_step=min_step,
                       max_step=max_step, max_points=max_points, max_angle=max_angle,
                       scale=scale, tol=tol, bar=bar)
    finally:
        if bar is not None:
            bar.close()


def _checked(start: Posture | str, parameter: str, stop: float, method: str, *,
             step: float | None, min_step: float | None, max_step: float | None,
             scale: float | None, tol: float, max_points: int, max_angle_step: float,
             n: int | None, params: dict[str, float]
             ) -> tuple[float, float | None, float | None, float | None, float | None, float,
                        float, int | None]:
    """Check the arguments of :func:`continuation` and return the checked values, in order."""
    check_choice(parameter, "parameter", _PARAMETERS)
    check_choice(method, "method", ("natural", "arclength"))
    stop = check_finite(stop, "stop", nonnegative=(parameter == "drag"))
    if parameter != "tip_angle" and abs(stop) > MAX_LOAD:
        raise ValueError(f"stop must be at most MAX_LOAD = {MAX_LOAD:g} in magnitude for "
                         f"{parameter}, got {stop!r}")
    step, min_step, max_step = (check_step(step, "step"), check_step(min_step, "min_step"),
                                check_step(max_step, "max_step"))
    if min_step is not None and max_step is not None and min_step > max_step:
        raise ValueError(f"min_step must not exceed max_step, got min_step={min_step!r} > "
                         f"max_step={max_step!r}")
    scale = check_step(scale, "scale")
    tol = check_tol(tol)
    if parameter == "tip_angle" and not (start == "proprioceptive" or (
            isinstance(start, Posture) and start.kind == "proprioceptive")):
        raise ValueError("parameter 'tip_angle' needs a proprioceptive start (head held at "
                         "an angle)")
    max_points = check_int(max_points, "max_points", lo=2, exact=True)
    max_angle_step = check_finite(max_angle_step, "max_angle_step", nonnegative=True)
    if n is not None:
        n = spectral.check_resolution(n, "n")
    known = {"drag", "buoyancy", "tip_angle"}
    bad = set(params) - known
    if bad:
        raise ValueError(f"unknown parameter(s) {sorted(bad)}; expected {sorted(known)}")
    return stop, step, min_step, max_step, scale, tol, max_angle_step, n


def _load_of(p: Posture, parameter: str, value: float) -> Load:
    if parameter == "tip_angle":
        return Load(drag=p.drag, buoyancy=p.buoyancy)
    d = {"drag": p.drag, "buoyancy": p.buoyancy, parameter: value}
    return Load(drag=d["drag"], buoyancy=d["buoyancy"])


def _at(problem: _Problem, p: Posture, parameter: str, value: float) -> tuple[_Problem, Load]:
    """The discrete problem and load with ``parameter`` set to ``value``."""
    if parameter == "tip_angle":
        return replace(problem, tip_angle=float(value)), _load_of(p, parameter, value)
    return problem, _load_of(p, parameter, value)


def _make_posture(problem: _Problem, u: Array, p_prev: Posture, parameter: str,
                  value: float, iterations: int, residual: float, message: str) -> Posture:
    params = dict(p_prev.params)
    params[parameter] = float(value)
    load = Load(drag=params["drag"], buoyancy=params["buoyancy"])
    gain = params.get("gain")
    return problem.posture(u, load, kind=p_prev.kind, params=params, success=True,
                           message=message, status="converged", solve_time=0.0,
                           iterations=iterations, residual=residual, gain=gain)


def _refine_if_needed(problem: _Problem, u: Array, load: Load, tol: float
                      ) -> tuple[_Problem, Array, bool]:
    """Double the resolution while the Chebyshev tail of θ exceeds tol."""
    while spectral.coefficient_tail(problem.theta(u)) > tol and problem.n < 512:
        fine = _Problem(2 * problem.n, problem.tip, problem.tip_angle)
        res = _newton(fine, problem.resample(u, fine.n), load, tol=tol)
        if not res.converged:
            return problem, u, False
        problem, u = fine, res.u
    return problem, u, True


def _natural(branch: Branch, p0: Posture, parameter: str, stop: float, *,
             step: float | None, min_step: float | None, max_step: float | None,
             max_points: int, max_angle: float, tol: float, bar: Any) -> None:
    a = float(p0.params[parameter])
    span = abs(stop - a)
    rule = Additive(a, stop, step=step if step is not None else span / 50,
                    min_step=min_step if min_step is not None else span * 1e-7,
                    max_step=max_step if max_step is not None else span / 10, grow=1.6)
    assert p0.spectral is not None
    st: dict[str, Any] = {"problem": _problem_for(p0), "last": p0, "res": None,
                          "u": np.asarray(p0.spectral.unknown, dtype=float), "jump": math.nan}

    def attempt(lam: float, lam_new: float) -> tuple[bool, bool]:
        problem, load = _at(st["problem"], st["last"], parameter, lam_new)
        res = _newton(problem, st["u"], load, tol=tol)
        jump = float(np.max(np.abs(problem.theta(res.u) - problem.theta(st["u"]))))
        st["problem"], st["res"], st["jump"] = problem, res, jump
        if res.converged and jump <= max_angle:
            problem, u_ok, refined = _refine_if_needed(problem, res.u, load, tol)
            st["problem"] = problem
            if refined:
                st["u"] = u_ok
                st["last"] = _make_posture(problem, u_ok, st["last"], parameter, lam_new,
                                           res.iterations, res.residual, res.message)
                branch.add(lam_new, st["last"])
                if bar is not None:
                    bar.update(abs(lam_new - lam))
                return True, res.iterations <= 3 and jump < 0.5 * max_angle
        return False, False

    out = adaptive(attempt, a, stop, rule, max_accepted=max_points - len(branch.postures))
    lam, res = out.value, st["res"]
    if out.status == "reached":
        branch.success = True
        branch.message = f"reached {parameter}={stop:g} in {len(branch) - 1} steps"
    elif out.status == "stalled":
        why = res.message if not res.converged else f"θ jumped by {st['jump']:.3g} rad"
        branch.message = (f"stopped at {parameter}={lam:.8g}: the branch does not "
                          f"continue with natural steps (a fold? use "
                          f"method='arclength'); last attempt: {why}")
        if not res.converged:
            branch.folds.append(lam)
    else:
        branch.message = f"max_points={max_points} reached at {parameter}={lam:.8g}"


def _arclength(branch: Branch, p0: Posture, parameter: str, stop: float, *,
               step: float | None, min_step: float | None, max_step: float | None,
               max_points: int, max_angle: float, scale: float | None, tol: float,
               bar: Any) -> None:
    a = float(p0.params[parameter])
    span = abs(stop - a)
    sgn = 1.0 if stop > a else -1.0
    lam_ref = scale if scale is not None else max(1.0, span / 10)
    problem = _problem_for(p0)
    assert p0.spectral is not None
    u = np.asarray(p0.spectral.unknown, dtype=float)
    lam, last = a, p0
    lo, hi = min(a, stop), max(a, stop)

    W = _metric(problem, lam_ref)
    # Initial tangent: the natural direction.
    problem, load0 = _at(problem, last, parameter, lam)
    du = np.linalg.solve(problem.jacobian(u, load0), -problem.dparam(u, parameter) * sgn)
    t = np.append(du, sgn)
    t /= math.sqrt(t @ W @ t)
    # Arclength steps: grown by 1.5 (to max_step) after easy corrections, halved
    # after failed ones, stalled below min_step (the shared step rule).
    rule = Additive(a, stop, step=step if step is not None else 0.5,
                    min_step=min_step if min_step is not None else 1e-6,
                    max_step=max_step if max_step is not None else 5.0, grow=1.5)
    while len(branch.postures) < max_points:
        h = rule.h
        z, ok, its = _correct(problem, last, parameter, np.append(u, lam) + h * t, t, W, tol)
        jump = float(np.max(np.abs(problem.theta(z[:-1]) - problem.theta(u)))) if ok else math.inf
        if not ok or jump > max_angle:
            if rule.rejected(lam):
                branch.message = (f"arclength continuation stalled at {parameter}={lam:.8g} "
                                  f"(step below {rule.min_step:g})")
                return
            continue
        u_new, lam_new = z[:-1], float(z[-1])
        t_new = _tangent(problem, last, parameter, u_new, lam_new, t, W)
        if t_new[-1] * t[-1] < 0:  # λ-component changed sign: a fold in between
            branch.folds.append(0.5 * (lam + lam_new))
        crossed = (lam_new - stop) * sgn >= 0
        left = lam_new < lo - 1e-12 * (1 + abs(lo)) or lam_new > hi + 1e-12 * (1 + abs(hi))
        if crossed:
            landed = _land(problem, last, parameter, stop, (lam, u), (lam_new, u_new), tol)
            if landed is not None:
                branch.add(stop, landed)
                if bar is not None:
                    bar.update(max(0.0, abs(stop - lam)))
                branch.success = True
                branch.message = (f"reached {parameter}={stop:g} in {len(branch) - 1} steps"
                                  f" through {len(branch.folds)} fold(s)")
                return
            rule.rejected(lam)  # halve the step and try again (no stall check here)
            continue
        problem, load = _at(problem, last, parameter, lam_new)
        problem2, u_ref, refined = _refine_if_needed(problem, u_new, load, tol)
        if problem2.n != problem.n:
            # Resolution changed: restart the tangent on the new grid.
            problem, u_new = problem2, u_ref
            W = _metric(problem, lam_ref)
            du = np.linalg.solve(problem.jacobian(u_new, load),
                                 -problem.dparam(u_new, parameter) * np.sign(t[-1] or sgn))
            t_new = np.append(du, np.sign(t[-1] or sgn))
            t_new /= math.sqrt(t_new @ W @ t_new)
        last = _make_posture(problem, u_new, last, parameter, lam_new, its, 0.0,
                             f"pseudo-arclength corrector: {its} iterations")
        branch.add(lam_new, last)
        if bar is not None:
            bar.update(max(0.0, (lam_new - lam) * sgn))
        u, lam, t = u_new, lam_new, t_new
        if left:
            branch.message = (f"the branch left the range [{lo:g}, {hi:g}] at "
                              f"{parameter}={lam:.8g} after {len(branch.folds)} fold(s)")
            return
        rule.accepted(lam, its <= 3 and jump < 0.5 * max_angle)
    branch.message = f"max_points={max_points} reached at {parameter}={lam:.8g}"

def _metric(pr: _Problem, lam_ref: float) -> Array:
    """The arclength metric on (unknowns, λ): the L² norm of the shape the unknowns
    give, and λ in units of ``lam_ref``."""
    A = integral_operators(pr.n, pr.tip)[0]
    w = spectral.quadrature_weights(pr.n)
    m = pr.size
    W = np.zeros((m + 1, m + 1))
    W[:m, :m] = A.T @ (w[:, None] * A)
    W[m, m] = 1.0 / lam_ref**2
    return W


def _bordered(pr: _Problem, last: Posture, parameter: str, uu: Array, ll: float, t: Array,
              W: Array) -> Array:
    """The bordered Jacobian [∂R/∂u, ∂R/∂λ; (W t)ᵀ] at (uu, λ = ll)."""
    pr, load = _at(pr, last, parameter, ll)
    J = pr.jacobian(uu, load)
    g_l = pr.dparam(uu, parameter)
    top = np.column_stack([J, g_l])
    return np.vstack([top, (W @ t)[None, :]])


def _correct(problem: _Problem, last: Posture, parameter: str, zp: Array, t: Array,
             W: Array, tol: float) -> tuple[Array, bool, int]:
    """The pseudo-arclength corrector from the predictor ``zp``: Newton on the residual
    bordered by ⟨t, z − zp⟩_W = 0 (at most 15 iterations); returns (z, converged,
    iterations)."""
    z = zp.copy()
    its = 0
    for its in range(1, 16):  # noqa: B007 - its is returned
        uu, ll = z[:-1], z[-1]
        pr_l, load = _at(problem, last, parameter, ll)
        G = np.append(pr_l.residual(uu, load), t @ W @ (z - zp))
        if not np.all(np.isfinite(G)):
            return z, False, its
        try:
            dz = np.linalg.solve(_bordered(problem, last, parameter, uu, ll, t, W), -G)
        except np.linalg.LinAlgError:
            return z, False, its
        z = z + dz
        if np.linalg.norm(dz, np.inf) <= tol * (1 + np.linalg.norm(z, np.inf)):
            return z, True, its
    return z, False, its


def _tangent(problem: _Problem, last: Posture, parameter: str, u: Array, lam: float,
             t: Array, W: Array) -> Array:
    """The branch's unit tangent at (u, λ) in the metric W, oriented along ``t``."""
    B = _bordered(problem, last, parameter, u, lam, t, W)
    rhs = np.zeros(B.shape[0])
    rhs[-1] = 1.0
    t_new = np.linalg.solve(B, rhs)
    t_new /= math.sqrt(t_new @ W @ t_new)
    if t_new @ W @ t < 0:
        t_new = -t_new
    return t_new


def _land(problem: _Problem, last: Posture, parameter: str, stop: float,
          before: tuple[float, Array], after: tuple[float, Array], tol: float
          ) -> Posture | None:
    """The posture exactly at λ = ``stop``, between two points of the branch (λ, u): a
    natural solve from the state interpolated between them (None if it fails)."""
    (lam, u), (lam_new, u_new) = before, after
    f = (stop - lam) / (lam_new - lam)
    pr_s, load = _at(problem, last, parameter, stop)
    res = _newton(pr_s, u + f * (u_new - u), load, tol=tol)
    if not res.converged:
        return None
    return _make_posture(problem, res.u, last, parameter, stop, res.iterations,
                         res.residual, res.message)
