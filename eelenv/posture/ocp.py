"""The optimal-control NLP (docs/model.md §2.3–2.4): its data, its compiled solver, one solve.

With state X = (x, y, θ, κ, κ', M, M') and control u = M'' the shape equation (E)
is the first-order system

    X' = (cos θ, sin θ, κ, κ', F(θ; Λ) − u, M', u),   F = Λ_B cos θ − Λ_D sin²θ,

collocated on a :class:`~eelenv.posture.collocation.Mesh`: Σ_r C[r, j] X_{k,r} =
h f(X_{k,j}, u_{k,j}) at each Gauss point, continuity X_{k+1,0} = Σ_r D[r] X_{k,r},
the free tip κ(1) + M(1) = κ'(1) + M'(1) = 0, and the cost
∫ j_R dσ + α (θ(1) − θ*)² [+ w_x (x(1) − x*)² + w_y (y(1) − y*)²] by Gauss quadrature.

The NLP is built once per *structure* — (intervals, degree, running cost, load
function, Ipopt options) — and cached; everything else is data: Λ_D, Λ_B, θ*, α,
ε and the soft head targets are NLP parameters, and the path bounds, boundary
values and hard terminal values are variable bounds (an infinite bound is no
bound to Ipopt). A re-solve therefore changes only p, the bounds and x0. A warm
start (same structure) reuses the primal and dual solution with a small initial
barrier parameter (docs/model.md §7: a large restart barrier makes warm continuation jump
branches early near a fold).

:class:`ControlProblem` is the validated data of one problem; :func:`solve` runs
Ipopt once from a given start (:mod:`.guesses` makes starts). casadi is imported
inside the functions that build or run the NLP only.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .collocation import (
    IDK,
    IDM,
    IK,
    IM,
    ITH,
    IX,
    IY,
    NX,
    STATES,
    Mesh,
    collocation_tables,
)
from .model import BASE_ANGLE, Load
from .result import CollocationSolution, Posture, SolveStats

__all__ = ["ControlProblem", "Start", "clear_cache", "compiled", "solve"]

Array = NDArray[np.float64]

#: NLP parameter vector p, in order.
_P_NAMES = ("drag", "buoyancy", "target_angle", "alpha", "eps",
            "weight_x", "head_x", "weight_y", "head_y")
_CACHE_SIZE = 32

_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: Ipopt options shared by every solve (silent, strict).
_IPOPT_BASE: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-10,
    "acceptable_tol": 1e-7,
    "max_iter": 1000,
    # Approximate minimum degree ordering: ~3× faster factorisations of this banded
    # KKT system than MUMPS' automatic choice (measured on 400 × 3).
    "mumps_pivot_order": 0,
}
#: Extra options of the warm solver (docs/model.md §7: start with a small barrier).
_IPOPT_WARM: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-5,
    "warm_start_bound_push": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    # From a warm point MUMPS' automatic (MC64) scaling made the step computation
    # fail on meshes ≥ 200 intervals (Restoration_Failed after ~50 s in iteration 1);
    # unscaled it takes 3–4 iterations on every mesh tried (25 … 800, degree 3 and 5).
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 0,
}

# F is linear in Λ, so F(θ; Λ) = Λ_D F(θ; (1, 0)) + Λ_B F(θ; (0, 1)): the one
# definition in model.py with Λ as NLP parameters.
_UNIT_DRAG = Load(drag=1.0)
_UNIT_BUOYANCY = Load(buoyancy=1.0)


# ----------------------------------------------------------------------------------
# The data of one problem
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlProblem:
    """The validated arguments of :func:`eelenv.posture.control.optimal`.

    ``alpha = inf`` is the hard θ(1) = θ*; ``head_x`` / ``head_y`` are hard unless
    ``terminal_weights`` (pairs (coordinate, weight), in the order given) weights
    them; ``load`` None is Λ_B cos θ − Λ_D sin²θ with Λ as NLP parameters.
    """

    drag: float
    buoyancy: float
    target_angle: float
    alpha: float
    eps: float
    curvature_bound: float
    moment_bound: float
    control_bound: float
    intervals: int
    degree: int
    running_cost: str
    head_x: float | None = None
    head_y: float | None = None
    terminal_weights: tuple[tuple[str, float], ...] = ()
    load: Any = None
    ipopt_options: Mapping[str, Any] | None = None

    def replace(self, **changes: Any) -> ControlProblem:
        return replace(self, **changes)

    @property
    def mesh(self) -> Mesh:
        return Mesh(self.intervals, self.degree)

    @property
    def hard_angle(self) -> bool:
        return math.isinf(self.alpha)

    @property
    def weights(self) -> dict[str, float]:
        return dict(self.terminal_weights)

    def force(self) -> Callable[[Array], Array]:
        """F(θ) in NumPy (for the initial guesses)."""
        if self.load is None:
            return Load(drag=self.drag, buoyancy=self.buoyancy).force
        load = self.load
        return lambda th: load.force(th, np)

    def parameters(self) -> Array:
        """The NLP parameter vector p (order ``_P_NAMES``)."""
        tw = self.weights
        hx, hy = self.head_x, self.head_y
        return np.array([self.drag, self.buoyancy, self.target_angle,
                         0.0 if self.hard_angle else self.alpha, self.eps,
                         tw.get("x", 0.0), hx if hx is not None else 0.0,
                         tw.get("y", 0.0), hy if hy is not None else 0.0])

    def bounds(self) -> tuple[Array, Array]:
        """Variable bounds (lbx, ubx): path bounds, base values, hard head values."""
        m = self.mesh.size
        tw = self.weights
        K, Mb, Ub = self.curvature_bound, self.moment_bound, self.control_bound
        lbX = np.full((m, NX), -np.inf)
        ubX = np.full((m, NX), np.inf)
        lbX[:, IK], ubX[:, IK] = -K, K
        lbX[:, IM], ubX[:, IM] = -Mb, Mb
        lbX[0, [IX, IY, ITH]] = ubX[0, [IX, IY, ITH]] = (0.0, 0.0, BASE_ANGLE)
        if self.hard_angle:
            lbX[-1, ITH] = ubX[-1, ITH] = self.target_angle
        if self.head_x is not None and "x" not in tw:
            lbX[-1, IX] = ubX[-1, IX] = self.head_x
        if self.head_y is not None and "y" not in tw:
            lbX[-1, IY] = ubX[-1, IY] = self.head_y
        nu = self.intervals * self.degree
        lbx = np.concatenate([lbX.ravel(), np.full(nu, -Ub)])
        ubx = np.concatenate([ubX.ravel(), np.full(nu, Ub)])
        return lbx, ubx

    def params(self) -> dict[str, Any]:
        """``Posture.params`` of a solution."""
        params: dict[str, Any] = {
            "drag": self.drag, "buoyancy": self.buoyancy, "target_angle": self.target_angle,
            "alpha": self.alpha, "eps": self.eps, "curvature_bound": self.curvature_bound,
            "moment_bound": self.moment_bound, "control_bound": self.control_bound,
            "intervals": self.intervals, "degree": self.degree,
            "running_cost": self.running_cost,
        }
        if self.head_x is not None:
            params["head_x"] = self.head_x
        if self.head_y is not None:
            params["head_y"] = self.head_y
        for name, wgt in self.terminal_weights:
            params[f"weight_{name}"] = wgt
        if self.load is not None:
            params["load"] = repr(self.load)
        return params

    def infeasible_by_bounds(self) -> str | None:
        """A reason why the constraints cannot hold, from necessary conditions, or None.

        θ(1) − θ(0) = ∫κ dσ, so |θ* − π/2| ≤ 𝒦 is needed for a hard θ(1) = θ*; the
        body is inextensible, so a prescribed head must lie within unit distance.
        """
        tw = self.weights
        hx = self.head_x if "x" not in tw else None
        hy = self.head_y if "y" not in tw else None
        K, target = self.curvature_bound, self.target_angle
        if self.hard_angle and abs(target - BASE_ANGLE) > K:
            return (f"infeasible (Ipopt not run): θ(1) − θ(0) = ∫κ dσ needs "
                    f"|θ* − π/2| = {abs(target - BASE_ANGLE):.4g} ≤ curvature_bound = {K:.4g}")
        r2 = (hx or 0.0) ** 2 + (hy or 0.0) ** 2
        if r2 > 1.0:
            return (f"infeasible (Ipopt not run): the head target is {math.sqrt(r2):.4g} "
                    "from the base, beyond the body length 1")
        return None


@dataclass(frozen=True, eq=False)
class Start:
    """Where a solve starts: primal ``w0`` (and duals for a warm start), described."""

    w0: Array
    lam_x0: Array | None
    lam_g0: Array | None
    how: str


# ----------------------------------------------------------------------------------
# The NLP, built once per structure
# ----------------------------------------------------------------------------------
@dataclass
class _NLP:
    """A compiled collocation NLP and its (lazily built) warm solver."""

    mesh: Mesh
    running_cost: str
    key: tuple
    nlp: dict
    cold: Any
    options: dict
    build_time: float
    warm: Any = None
    n_w: int = 0
    n_g: int = 0
    parts: Any = None  # casadi Function w, p -> (J_run, J_term)
    load_ref: Any = None  # keeps a custom load alive while its id is in the key

    def warm_solver(self) -> Any:
        if self.warm is None:
            import casadi as ca

            t0 = time.perf_counter()
            opts = dict(self.options)
            opts["ipopt"] = {**_IPOPT_WARM, **opts["ipopt"]}
            self.warm = ca.nlpsol("eel_ocp_warm", "ipopt", self.nlp, opts)
            self.build_time += time.perf_counter() - t0
        return self.warm


_CACHE: OrderedDict[tuple, _NLP] = OrderedDict()


def clear_cache() -> None:
    """Forget every compiled NLP (they are rebuilt on demand)."""
    _CACHE.clear()


def _build(mesh: Mesh, running_cost: str, load: Any, ipopt: dict[str, Any],
           key: tuple) -> _NLP:
    import casadi as ca

    t0 = time.perf_counter()
    N, d = mesh.intervals, mesh.degree
    h = 1.0 / N
    _, C, D, gw = collocation_tables(d)
    m = mesh.size
    ic = mesh.collocation_index
    ist = mesh.start_index

    # --- variables --------------------------------------------------------------
    # X[:, i] is the state at node i (interval starts, Gauss points, head), U[i]
    # the control at the i-th Gauss point; w = (vec X, U), banded by node.
    X = ca.SX.sym("X", NX, m)
    U = ca.SX.sym("U", 1, N * d)
    p = ca.SX.sym("p", len(_P_NAMES))
    drag, buoyancy, target, alpha, eps, wx, hx, wy, hy = ca.vertsplit(p)

    # --- dynamics ---------------------------------------------------------------
    # Collocation: Σ_r C[r, j] X_{k,r} = h f(X_{k,j}, u_{k,j}) at each Gauss point,
    # continuity: X_{k+1,0} = Σ_r D[r] X_{k,r}. Both are sparse linear maps of X.
    rows, cols, vals, erows, ecols, evals = [], [], [], [], [], []
    for k in range(N):
        for r in range(d + 1):
            i = k * (d + 1) + r
            for j in range(1, d + 1):
                rows.append(i)
                cols.append(k * d + j - 1)
                vals.append(C[r, j])
            erows.append(i)
            ecols.append(k)
            evals.append(D[r])
    Dmat = ca.DM.triplet(rows, cols, ca.DM(vals), m, N * d)
    Emat = ca.DM.triplet(erows, ecols, ca.DM(evals), m, N)
    Xc = X[:, ic.tolist()]
    th = Xc[ITH, :]
    if load is None:
        force = drag * _UNIT_DRAG.force(th, ca) + buoyancy * _UNIT_BUOYANCY.force(th, ca)
    else:
        force = load.force(th, ca)
    rhs = ca.vertcat(ca.cos(th), ca.sin(th), Xc[IK, :], Xc[IDK, :], force - U,
                     Xc[IDM, :], U)
    g_dyn = ca.mtimes(X, Dmat) - h * rhs
    g_cont = X[:, ist[1:].tolist()] - ca.mtimes(X, Emat)

    # --- boundary conditions ----------------------------------------------------
    # x(0) = y(0) = 0, θ(0) = π/2 and hard terminal values are variable bounds;
    # the free tip is κ(1) + M(1) = 0, κ'(1) + M'(1) = 0.
    g_tip = ca.vertcat(X[IK, -1] + X[IM, -1], X[IDK, -1] + X[IDM, -1])

    # --- cost -------------------------------------------------------------------
    Mc = Xc[IM, :]
    if running_cost == "effort":
        jr = Mc ** 2 + eps * U ** 2
    elif running_cost == "moment":
        jr = Mc ** 2
    else:  # "work"
        jr = Mc * Xc[IK, :]
    weights = ca.DM(np.tile(gw, N) * h).T
    J_run = ca.mtimes(jr, weights.T)
    J_term = (alpha * (X[ITH, -1] - target) ** 2 + wx * (X[IX, -1] - hx) ** 2
              + wy * (X[IY, -1] - hy) ** 2)

    # --- solve (compiled once) --------------------------------------------------
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    g = ca.vertcat(ca.vec(g_dyn), ca.vec(g_cont), g_tip)
    nlp = {"x": w, "p": p, "f": J_run + J_term, "g": g}
    opts = {"print_time": False, "error_on_fail": False,
            "ipopt": {**_IPOPT_BASE, **ipopt}}
    cold = ca.nlpsol("eel_ocp", "ipopt", nlp, opts)
    parts = ca.Function("eel_ocp_cost", [w, p], [J_run, J_term])
    return _NLP(mesh=mesh, running_cost=running_cost, key=key, nlp=nlp, cold=cold,
                options=opts, build_time=time.perf_counter() - t0, n_w=int(w.numel()),
                n_g=int(g.numel()), parts=parts, load_ref=load)


def _load_key(load: Any) -> Any:
    if load is None:
        return None
    try:
        hash(load)
        return ("load", load)
    except TypeError:
        return ("load-id", id(load))


def _freeze(options: Mapping[str, Any] | None) -> tuple:
    if not options:
        return ()
    return tuple(sorted((str(k), repr(v)) for k, v in options.items()))


def _get_nlp(mesh: Mesh, running_cost: str, load: Any,
             ipopt_options: Mapping[str, Any] | None) -> tuple[_NLP, bool]:
    key = (mesh.intervals, mesh.degree, running_cost, _load_key(load),
           _freeze(ipopt_options))
    hit = key in _CACHE
    if hit:
        _CACHE.move_to_end(key)
    else:
        _CACHE[key] = _build(mesh, running_cost, load, dict(ipopt_options or {}), key)
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return _CACHE[key], hit


def compiled(problem: ControlProblem) -> tuple[_NLP, bool]:
    """The compiled NLP of ``problem``'s structure and whether it was cached."""
    return _get_nlp(problem.mesh, problem.running_cost, problem.load, problem.ipopt_options)


# ----------------------------------------------------------------------------------
# One solve
# ----------------------------------------------------------------------------------
def solve(problem: ControlProblem, start: Start, nlp: _NLP, cache_hit: bool) -> Posture:
    """Run Ipopt once on ``problem`` from ``start`` (the NLP from :func:`compiled`).

    A start with duals warm-starts Ipopt (the warm solver, compiled on first use).
    Bounds that make the problem infeasible by a necessary condition are reported
    at once (status ``Infeasible_Bounds``, Ipopt not run). ``success`` is True only
    when Ipopt returned Solve_Succeeded or Solved_To_Acceptable_Level with finite
    values; ``solve_time`` is this call's wall time.
    """
    t_start = time.perf_counter()
    mesh = nlp.mesh
    m = mesh.size
    pval = problem.parameters()
    lbx, ubx = problem.bounds()
    w0 = np.clip(start.w0, lbx, ubx)

    reason = problem.infeasible_by_bounds()
    warm = start.lam_x0 is not None
    sol, status, message, ipopt_time, stats, built = _run_ipopt(
        nlp, start, warm, cache_hit, reason, w0, pval, lbx, ubx)
    success = status in _SUCCESS

    wv = np.asarray(sol["x"]).ravel()
    Xs = wv[: m * NX].reshape(m, NX)
    uc = wv[m * NX:]
    J_run, J_term = (float(v) for v in nlp.parts(wv, pval))
    if reason is not None:
        J_run = J_term = math.nan  # nothing was solved
    g = np.asarray(sol["g"]).ravel()
    viol = max(float(np.max(np.abs(g))) if g.size and np.all(np.isfinite(g)) else math.inf,
               float(np.max(np.maximum(lbx - wv, 0.0))),
               float(np.max(np.maximum(wv - ubx, 0.0))))
    if not np.all(np.isfinite(wv)):
        success = False
    sigma = mesh.sigma
    control = _node_control(mesh, uc)
    cols5 = Xs[:, [ITH, IK, IX, IY, IM]].copy()

    def interpolant(s: Array, _mesh: Mesh = mesh, _t: Array = cols5) -> Array:
        return _mesh.interpolate(_t, s)

    active = _active_nodes(problem, Xs, uc)
    solution = CollocationSolution(
        structure=nlp.key, mesh=mesh, states=Xs, controls=uc, w=wv,
        lam_x=np.asarray(sol["lam_x"]).ravel(), lam_g=np.asarray(sol["lam_g"]).ravel(),
        state_names=STATES)
    info = SolveStats(
        guess=start.how, warm_start=warm, cache_hit=cache_hit, build_time=built,
        ipopt_time=ipopt_time, presolve_time=0.0, presolve_build_time=0.0,
        constraint_violation=viol, active_nodes=active, n_variables=nlp.n_w,
        n_constraints=nlp.n_g,
        ipopt={k: stats[k] for k in ("return_status", "iter_count", "success",
                                    "t_wall_total", "t_proc_total") if k in stats})
    intervals, degree = mesh.intervals, mesh.degree
    return Posture(
        sigma=sigma, theta=Xs[:, ITH], kappa=Xs[:, IK], x=Xs[:, IX], y=Xs[:, IY],
        moment=Xs[:, IM], control=control, kind="optimal", params=problem.params(),
        success=success, status=status, message=message, cost=J_run + J_term,
        running_cost=J_run, terminal_cost=J_term, residual=viol,
        solve_time=time.perf_counter() - t_start, iterations=int(stats.get("iter_count", 0)),
        method=(f"direct collocation: {intervals} intervals × Legendre degree {degree}, "
                "one control value per collocation point; Ipopt"
                + (" (warm start)" if warm else "")),
        quadrature=mesh.quadrature, collocation=solution, stats=info,
        _interpolant=interpolant,
    )


def _run_ipopt(nlp: _NLP, start: Start, warm: bool, cache_hit: bool, reason: str | None,
               w0: Array, pval: Array, lbx: Array, ubx: Array
               ) -> tuple[Any, str, str, float, Mapping[str, Any], float]:
    """Run Ipopt from ``w0``, or not at all given a ``reason``; return its outputs and times."""
    built = 0.0 if cache_hit else nlp.build_time
    if reason is not None:
        # Ipopt would wander for its whole iteration budget: say why at once.
        status, message, ipopt_time, stats = "Infeasible_Bounds", reason, 0.0, {}
        sol = {"x": w0, "g": np.full(nlp.n_g, np.nan), "lam_x": np.zeros(nlp.n_w),
               "lam_g": np.zeros(nlp.n_g)}
    else:
        args: dict[str, Any] = {"x0": w0, "p": pval, "lbx": lbx, "ubx": ubx,
                                "lbg": 0.0, "ubg": 0.0}
        if warm:
            args["lam_x0"], args["lam_g0"] = start.lam_x0, start.lam_g0
            b0 = nlp.build_time
            solver = nlp.warm_solver()
            built += nlp.build_time - b0  # the warm solver is compiled on first use
        else:
            solver = nlp.cold
        t0 = time.perf_counter()
        sol = solver(**args)
        ipopt_time = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        message = f"Ipopt: {status}"
    return sol, status, message, ipopt_time, stats, built


def _node_control(mesh: Mesh, uc: Array) -> Array:
    """The control on every node: ``uc`` at the Gauss points, interpolated at interval starts."""
    sigma = mesh.sigma
    control = np.empty(mesh.size)
    control[mesh.collocation_index] = uc
    ist = mesh.start_index
    control[ist] = mesh.interpolate_control(uc, np.minimum(sigma[ist], 1.0))
    return control


def _active_nodes(problem: ControlProblem, Xs: Array, uc: Array) -> dict[str, int]:
    """How many nodes hold each path bound (|κ| = 𝒦, |M| = ℳ, |u| = 𝒰) to 1e-6 relative."""
    K, Mb, Ub = problem.curvature_bound, problem.moment_bound, problem.control_bound
    tol_act = 1e-6
    return {
        "curvature": int(np.sum(np.abs(Xs[:, IK]) >= K - tol_act * max(K, 1))),
        "moment": int(np.sum(np.abs(Xs[:, IM]) >= Mb - tol_act * max(Mb, 1))),
        "control": int(np.sum(np.abs(uc) >= Ub - tol_act * max(Ub, 1))),
    } if np.isfinite([K, Mb, Ub]).any() else {"curvature": 0, "moment": 0, "control": 0}
