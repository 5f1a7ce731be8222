"""The :class:`Posture` result object returned by every posture solver."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["CollocationSolution", "Posture", "PostureSample", "SolveStats", "SolverError",
           "SpectralSolution", "branch_label", "is_admissible"]

Array = NDArray[np.float64]


class SolverError(RuntimeError):
    """Raised by a solver called with ``raise_on_failure=True`` when it fails."""

    def __init__(self, message: str, result: Posture | None = None) -> None:
        super().__init__(message)
        self.result = result


class PostureSample(NamedTuple):
    """Fields of a posture evaluated at given σ (each an array like σ)."""

    sigma: Array
    theta: Array
    kappa: Array
    x: Array
    y: Array
    moment: Array | None


def branch_label(head_x: float) -> str:
    """docs/model.md §2.3: forward-leaning when x(1) < 0, reclining when x(1) > 0."""
    return "forward" if head_x < 0 else "reclining"


def is_admissible(theta: Array, y: Array, tol: float = 1e-9) -> tuple[bool, str]:
    """docs/model.md §2.5: no part below the seabed and no loop. Returns (flag, reason)."""
    reasons = []
    if np.min(y) < -tol:
        reasons.append(f"part of the body below the seabed (min y = {np.min(y):.3g})")
    lo, hi = float(np.min(theta)), float(np.max(theta))
    if lo < -math.pi / 2 - tol or hi > 3 * math.pi / 2 + tol:
        reasons.append(f"looped (θ spans [{lo:.3g}, {hi:.3g}], beyond [−π/2, 3π/2])")
    return (not reasons), "; ".join(reasons)


@dataclass(frozen=True, eq=False)
class SpectralSolution:
    """The discrete state of a spectral equilibrium solve, for warm starts.

    ``unknown`` is w = θ‴ on the n + 1 Chebyshev nodes (then c = θ'(1) for an
    angled tip, :mod:`eelenv.posture.equilibrium`); ``tail`` is the Chebyshev tail
    of θ the resolution was chosen by.
    """

    n: int
    unknown: Array
    tip: str
    tail: float


@dataclass(frozen=True, eq=False)
class CollocationSolution:
    """Primal and dual solution of an optimal-control NLP (:mod:`eelenv.posture.ocp`).

    A later solve of the same ``structure`` (mesh, running cost, load, Ipopt
    options) warm-starts from ``w``, ``lam_x``, ``lam_g``; one on another mesh
    interpolates ``states`` (node table, columns ``state_names``) and ``controls``
    (one value per collocation point) with ``mesh``.
    """

    structure: tuple
    mesh: Any
    states: Array
    controls: Array
    w: Array
    lam_x: Array
    lam_g: Array
    state_names: tuple[str, ...]


@dataclass(frozen=True)
class SolveStats:
    """How an optimal-control solve went.

    ``guess`` says where it started (the landing path of a named guess),
    ``warm_start`` whether Ipopt restarted from a primal-dual solution,
    ``cache_hit`` whether the NLP was already compiled; times in seconds
    (``build_time``: compiling, ``ipopt_time``: the solve, ``presolve_*``: the
    landing on the paper mesh when another mesh was asked for);
    ``constraint_violation`` is the largest violation of the discrete constraints
    and bounds, ``active_nodes`` the number of nodes at each path bound, ``ipopt``
    Ipopt's own statistics (``return_status``, ``iter_count``, …).
    """

    guess: str
    warm_start: bool
    cache_hit: bool
    build_time: float
    ipopt_time: float
    presolve_time: float
    presolve_build_time: float
    constraint_violation: float
    active_nodes: Mapping[str, int]
    n_variables: int
    n_constraints: int
    ipopt: Mapping[str, Any]


@dataclass(frozen=True, eq=False)
class Posture:
    """An equilibrium or optimal posture, ordered from base (σ = 0) to head (σ = 1).

    Attributes
    ----------
    sigma, theta, kappa, x, y : ndarray, shape (m,)
        Arc length (both ends included), tangent angle, curvature θ', centreline.
    moment, control : ndarray, shape (m,) or None
        Active moment M (scaled by B_p/l) and control u = M'' where they apply.
        For an optimal posture the control is one value per collocation point
        (``collocation.controls``); at the interval ends, which are not collocation
        points, ``control`` holds the interval's control polynomial evaluated
        there, which can exceed the control bound (enforced at the collocation
        points only) by up to about 2× where the bound is active.
    kind : str
        ``"passive"``, ``"proprioceptive"`` or ``"optimal"``.
    params : dict
        The parameters it was solved for (drag, buoyancy, …).
    success, status, message :
        Whether the solver converged, a short status code and a readable message.
        A posture with ``success=False`` is the solver's last iterate, not a solution.
    solve_time : float
        Wall time of the solve in seconds.
    iterations : int
        Newton or Ipopt iterations.
    cost, running_cost, terminal_cost : float or None
        J, ∫ j_R dσ and the terminal part, for optimal postures.
    residual : float
        Final residual norm of the discrete equations.
    method : str
        Which discretisation/solver produced it.
    quadrature : ndarray, shape (m,) or None
        Weights on the nodes, ``quadrature @ f ≈ ∫₀¹ f dσ`` (the solver's own rule).
    spectral : SpectralSolution or None
        The discrete state of an equilibrium solved by Chebyshev collocation.
    collocation, stats : CollocationSolution, SolveStats or None
        The NLP solution (for warm starts) and the statistics of an optimal solve.
    extra : dict
        Free-form outputs of one solver (the costates of
        :func:`~eelenv.posture.pontryagin`).
    """

    sigma: Array
    theta: Array
    kappa: Array
    x: Array
    y: Array
    kind: str
    params: Mapping[str, Any]
    success: bool
    message: str
    status: str = "converged"
    solve_time: float = 0.0
    iterations: int = 0
    moment: Array | None = None
    control: Array | None = None
    cost: float | None = None
    running_cost: float | None = None
    terminal_cost: float | None = None
    residual: float = math.nan
    method: str = ""
    quadrature: Array | None = field(default=None, repr=False)
    spectral: SpectralSolution | None = field(default=None, repr=False)
    collocation: CollocationSolution | None = field(default=None, repr=False)
    stats: SolveStats | None = field(default=None, repr=False)
    extra: Mapping[str, Any] = field(default_factory=dict, repr=False)
    _interpolant: Callable[[Array], Array] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in ("sigma", "theta", "kappa", "x", "y", "moment", "control"):
            v = getattr(self, name)
            if v is not None:
                a = np.asarray(v, dtype=float)
                a.setflags(write=False)
                object.__setattr__(self, name, a)

    # -- derived quantities (docs/model.md §2.1) ----------------------------------------------
    @property
    def drag(self) -> float:
        return float(self.params.get("drag", 0.0))

    @property
    def buoyancy(self) -> float:
        return float(self.params.get("buoyancy", 0.0))

    @property
    def effective_length(self) -> float:
        """l*/l = ∫₀¹ sin²θ dσ."""
        return self.integrate(lambda smp: np.sin(smp.theta) ** 2)

    @property
    def drag_force(self) -> float:
        """Λ_D ∫₀¹ sin²θ dσ."""
        return self.drag * self.effective_length

    @property
    def head_height(self) -> float:
        """h/l = y(1)."""
        return float(self.y[-1])

    @property
    def head_x(self) -> float:
        """x(1): negative for forward-leaning postures, positive for reclining."""
        return float(self.x[-1])

    @property
    def head_angle(self) -> float:
        """θ(1)."""
        return float(self.theta[-1])

    @property
    def branch(self) -> str:
        """``"forward"`` (x(1) < 0) or ``"reclining"`` (x(1) > 0), docs/model.md §2.3."""
        return branch_label(self.head_x)

    @property
    def admissible(self) -> bool:
        """False when part of the body is below the seabed or looped (docs/model.md §2.5)."""
        return is_admissible(self.theta, self.y)[0]

    @property
    def admissibility(self) -> str:
        """Why the posture is not admissible ('' when it is)."""
        return is_admissible(self.theta, self.y)[1]

    # -- evaluation ------------------------------------------------------------------
    def at(self, s: float | Array) -> PostureSample:
        """Evaluate θ, κ, x, y (and M) at arbitrary σ ∈ [0, 1]."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        if np.any(~np.isfinite(s_arr)) or np.any(s_arr < 0) or np.any(s_arr > 1):
            raise ValueError("s must lie in [0, 1]")
        if self._interpolant is not None:
            vals = self._interpolant(s_arr)
        else:
            cols = [self.theta, self.kappa, self.x, self.y]
            if self.moment is not None:
                cols.append(self.moment)
            vals = np.column_stack([np.interp(s_arr, self.sigma, c) for c in cols])
        moment = vals[:, 4] if vals.shape[1] > 4 else None
        return PostureSample(s_arr, vals[:, 0], vals[:, 1], vals[:, 2], vals[:, 3], moment)

    def integrate(self, f: Callable[[PostureSample], Array]) -> float:
        """∫₀¹ f dσ for f a function of the fields (e.g. ``lambda p: p.theta**2``).

        Uses the solver's own quadrature when it has one (Clenshaw–Curtis on a
        Chebyshev grid), else 3-point Gauss–Legendre on every mesh interval of the
        solver's interpolant, else the trapezoidal rule.
        """
        q = self.quadrature
        if q is not None:
            return float(np.dot(q, f(self._nodal_sample())))
        if self._interpolant is not None:
            g, w = np.polynomial.legendre.leggauss(3)
            a, b = self.sigma[:-1], self.sigma[1:]
            pts = (0.5 * (b - a)[:, None] * (g[None, :] + 1) + a[:, None]).ravel()
            wts = (0.5 * (b - a)[:, None] * w[None, :]).ravel()
            return float(np.dot(wts, f(self.at(np.clip(pts, 0.0, 1.0)))))
        return float(np.trapezoid(f(self._nodal_sample()), self.sigma))

    def _nodal_sample(self) -> PostureSample:
        return PostureSample(self.sigma, self.theta, self.kappa, self.x, self.y, self.moment)

    def replace(self, **changes: Any) -> Posture:
        return replace(self, **changes)

    def summary(self) -> str:
        """One line: kind, parameters, derived quantities and status."""
        p = ", ".join(f"{k}={v:g}" for k, v in self.params.items() if isinstance(v, (int, float)))
        flag = "" if self.admissible else " NOT ADMISSIBLE"
        s = (f"{self.kind}({p}): θ(1)={self.head_angle:.6f} x(1)={self.head_x:.6f} "
             f"h/l={self.head_height:.6f} l*/l={self.effective_length:.6f} "
             f"[{self.branch}{flag}]")
        if self.cost is not None:
            s += f" J={self.cost:.6g}"
        s += f" {'ok' if self.success else 'FAILED'}: {self.message}"
        return s
