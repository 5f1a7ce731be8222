"""Optimal posture control by direct collocation (SPEC §2.3–2.4).

The eel chooses its active moment M(σ) to hold a posture at least cost. With
state X = (x, y, θ, κ, κ', M, M') and control u = M'' the shape equation (E)
becomes the first-order system

    X' = (cos θ, sin θ, κ, κ', F(θ; Λ) − u, M', u),   F = Λ_B cos θ − Λ_D sin²θ,

and the problem is

    minimise  J[u] = ∫₀¹ j_R dσ + α (θ(1) − θ*)² [+ w_x (x(1) − x*)² + w_y (y(1) − y*)²]

    subject to  x(0) = y(0) = 0,  θ(0) = π/2,
                κ(1) = −M(1),  κ'(1) = −M'(1)         (moment- and force-free tip),
                |κ| ≤ 𝒦,  |M| ≤ ℳ,  |u| ≤ 𝒰              (any may be ∞),

with j_R = M² + εu² (``"effort"``, the paper's), M² (``"moment"``) or the
work-like Mκ (``"work"``). α = ∞ is the hard constraint θ(1) = θ*; ``head_x`` /
``head_y`` prescribe x(1), y(1) exactly (SPEC §2.4) or, with ``terminal_weights``,
through the soft terms in brackets.

Discretisation
--------------
``intervals`` equal intervals of width h, each carrying a degree-``degree``
polynomial of the state through its start point τ₀ = 0 and the Legendre
(Gauss) points τ₁ … τ_d; the dynamics hold exactly at the Gauss points, where
the control has ONE VALUE PER COLLOCATION POINT (so u is a degree d − 1
polynomial per interval; SPEC §7: this converges much faster under mesh
refinement than a piecewise-constant control). The running cost uses the Gauss
weights. Path bounds hold at every node.

The NLP is built once per *structure* — (intervals, degree, running cost, load
function, Ipopt options) — and cached; everything else is data: Λ_D, Λ_B, θ*, α,
ε and the soft head targets are NLP parameters, and the path bounds, boundary
values and hard terminal values are variable bounds (an infinite bound is no
bound to Ipopt). A re-solve therefore changes only p, the bounds and x0. Warm
starts from a previous :class:`Posture` of the same structure reuse its primal
and dual solution with a small initial barrier parameter (SPEC §7: a large
restart barrier makes warm continuation jump branches early near a fold).

Several local optima exist at large Λ_D, and where Ipopt lands from a rough
shape depends on the mesh and even on the sparse pivoting order. Named guesses
therefore land on the paper's 100 × 3 mesh along a fixed path (forward: warm
steps up in Λ_D from 25, the branch an upward sweep follows, SPEC §2.3;
reclining: a cold solve from a question mark) and other meshes are interpolated
from that landing.

casadi is imported here (and in :mod:`.pontryagin`) only, so ``import eelenv``
stays light.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..validation import check_finite
from . import spectral
from .model import BASE_ANGLE, Load
from .result import Posture, SolverError

__all__ = ["optimal", "optimal_sweep", "RUNNING_COSTS", "GUESSES", "SWEEP_PARAMETERS",
           "clear_cache"]

Array = NDArray[np.float64]
RunningCost = Literal["moment", "effort", "work"]

RUNNING_COSTS = ("moment", "effort", "work")
GUESSES = ("forward", "reclining")
SWEEP_PARAMETERS = ("drag", "buoyancy", "alpha", "target_angle", "moment_bound",
                    "curvature_bound", "control_bound", "eps")

#: State components, in order.
STATES = ("x", "y", "theta", "kappa", "dkappa", "moment", "dmoment")
_NX = len(STATES)
_IX, _IY, _ITH, _IK, _IDK, _IM, _IDM = range(_NX)
#: NLP parameter vector p, in order.
_P_NAMES = ("drag", "buoyancy", "target_angle", "alpha", "eps",
            "weight_x", "head_x", "weight_y", "head_y")
_MAX_DEGREE = 9
#: Cold solves on other meshes first land on this one (the paper's), see optimal.
_PRESOLVE_MESH = (100, 3)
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
#: Extra options of the warm solver (SPEC §7: start with a small barrier).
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
# Collocation tables (pure NumPy)
# ----------------------------------------------------------------------------------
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
    X = ca.SX.sym("X", _NX, m)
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
    th = Xc[_ITH, :]
    if load is None:
        force = drag * _UNIT_DRAG.force(th, ca) + buoyancy * _UNIT_BUOYANCY.force(th, ca)
    else:
        force = load.force(th, ca)
    rhs = ca.vertcat(ca.cos(th), ca.sin(th), Xc[_IK, :], Xc[_IDK, :], force - U,
                     Xc[_IDM, :], U)
    g_dyn = ca.mtimes(X, Dmat) - h * rhs
    g_cont = X[:, ist[1:].tolist()] - ca.mtimes(X, Emat)

    # --- boundary conditions ----------------------------------------------------
    # x(0) = y(0) = 0, θ(0) = π/2 and hard terminal values are variable bounds;
    # the free tip is κ(1) + M(1) = 0, κ'(1) + M'(1) = 0.
    g_tip = ca.vertcat(X[_IK, -1] + X[_IM, -1], X[_IDK, -1] + X[_IDM, -1])

    # --- cost -------------------------------------------------------------------
    Mc = Xc[_IM, :]
    if running_cost == "effort":
        jr = Mc ** 2 + eps * U ** 2
    elif running_cost == "moment":
        jr = Mc ** 2
    else:  # "work"
        jr = Mc * Xc[_IK, :]
    weights = ca.DM(np.tile(gw, N) * h).T
    J_run = ca.mtimes(jr, weights.T)
    J_term = (alpha * (X[_ITH, -1] - target) ** 2 + wx * (X[_IX, -1] - hx) ** 2
              + wy * (X[_IY, -1] - hy) ** 2)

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


# ----------------------------------------------------------------------------------
# Initial guesses
# ----------------------------------------------------------------------------------
_GUESS_N = 64


def states_from_shape(theta: Callable[[Array], Array], force: Callable[[Array], Array],
                      sigma: Array) -> tuple[Array, Array]:
    """States (size, 7) and control at ``sigma`` that hold a given shape θ(σ).

    Any smooth θ satisfies the dynamics and the tip conditions exactly with

        M'(σ) = −κ'(σ) − ∫_σ¹ F(θ) ds,   M(σ) = −κ(1) − ∫_σ¹ M' ds,   u = M'',

    so a shape alone makes a consistent initial guess. Computed on a Chebyshev
    grid (n = 64) and interpolated to ``sigma``.
    """
    n = _GUESS_N
    s = spectral.nodes(n)
    Dm = spectral.differentiation_matrix(n)
    Q = spectral.integration_matrix(n)
    R = spectral.tail_integration_matrix(n)
    th = np.asarray(theta(s), dtype=float)
    ka = Dm @ th
    dka = Dm @ ka
    dm = -dka - R @ np.asarray(force(th), dtype=float)
    mo = -ka[-1] - R @ dm
    u = Dm @ dm
    table = np.column_stack([Q @ np.cos(th), Q @ np.sin(th), th, ka, dka, mo, dm, u])
    vals = spectral.interpolation_matrix(n, sigma) @ table
    return vals[:, :_NX], vals[:, _NX]


def _arc(angle: float) -> Callable[[Array], Array]:
    return lambda s: BASE_ANGLE + (angle - BASE_ANGLE) * s


def reclining_shape(s: Array, lean: float = 1.2, curl: float = 6.0,
                    angle: float = math.pi) -> Array:
    """A question-mark θ(σ): leans downstream, then curls back to θ(1) = ``angle``.

    θ = π/2 − lean·σ + (angle − π/2 + lean)·σ^curl; with the defaults the body
    bends towards +x (θ ≈ 0.3 near σ ≈ 0.7) and the head ends upstream at
    x(1) > 0.
    """
    s = np.asarray(s, dtype=float)
    return BASE_ANGLE - lean * s + (angle - BASE_ANGLE + lean) * s ** curl


def _initial_guess(guess: Any, mesh: Mesh, *, drag: float, buoyancy: float,
                   target: float, force: Callable[[Array], Array], structure: tuple,
                   head: tuple[float | None, float | None] | None = None,
                   ) -> tuple[Array, Array | None, Array | None, str]:
    """(w0, lam_x0, lam_g0, description). Duals only for a same-structure Posture."""
    sigma = mesh.sigma
    ic = mesh.collocation_index
    if isinstance(guess, Posture):
        ex = guess.extra
        if ex.get("structure") == structure and "w" in ex:
            return (np.array(ex["w"]), np.array(ex["lam_x"]), np.array(ex["lam_g"]),
                    "warm start from a posture on the same mesh (primal and dual)")
        if "states" in ex and "mesh" in ex:
            old: Mesh = ex["mesh"]
            X = old.interpolate(np.asarray(ex["states"]), sigma)
            u = old.interpolate_control(np.asarray(ex["controls"]), sigma[ic])
            how = f"interpolated from a {old.intervals}×{old.degree} optimal posture"
        else:
            X, uall = states_from_shape(lambda s: guess.at(s).theta, force, sigma)
            u = uall[ic]
            how = f"shape of a {guess.kind} posture"
    else:
        if guess == "forward":
            shape = _forward_shape(min(drag, 25.0), buoyancy, target)
            how = "forward: proprioceptive shape at Λ̄_D = min(Λ_D, 25)"
        else:
            shape = lambda s: reclining_shape(s, angle=target)  # noqa: E731
            how = "reclining: question-mark shape"
        if head is not None:
            shape, fit = _head_shape(shape, target, head)
            how += f", bent by a sin(πσ) + b sin(2πσ) to reach the head (miss {fit:.1e})"
        X, uall = states_from_shape(shape, force, sigma)
        u = uall[ic]
    # vec of the (7, m) casadi matrix is node by node: the row-major ravel of X.
    w0 = np.concatenate([X.ravel(), u])
    return w0, None, None, how


def _head_shape(shape: Callable[[Array], Array], target: float,
                head: tuple[float | None, float | None]) -> tuple[Callable[[Array], Array], float]:
    """Add a sin(πσ) + b sin(2πσ) to θ (ends unchanged) so the head reaches (x*, y*).

    (a, b) minimise the head miss by least squares from a few starts; the best fit
    is returned with its miss distance.
    """
    from scipy.optimize import least_squares

    n = _GUESS_N
    s = spectral.nodes(n)
    wq = spectral.quadrature_weights(n)
    base = np.asarray(shape(s), dtype=float)
    hx, hy = head

    def bent(c: Array, ss: Array, b0: Array) -> Array:
        return b0 + c[0] * np.sin(np.pi * ss) + c[1] * np.sin(2 * np.pi * ss)

    def miss(c: Array) -> Array:
        th = bent(c, s, base)
        r = []
        if hx is not None:
            r.append(wq @ np.cos(th) - hx)
        if hy is not None:
            r.append(wq @ np.sin(th) - hy)
        return np.array(r + [1e-3 * c[0], 1e-3 * c[1]])

    best = None
    for c0 in ((0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.5), (0.0, -1.5)):
        r = least_squares(miss, np.array(c0))
        if best is None or r.cost < best.cost:
            best = r
    c = best.x
    fit = float(np.linalg.norm(best.fun[:-2]))
    return (lambda ss: bent(c, np.asarray(ss), np.asarray(shape(ss), dtype=float))), fit


#: Λ_D where the forward landing path starts, and its largest warm step.
_FORWARD_START = 25.0
_RECLINING_START = 300.0
_LANDING_STEP = 25.0
_ALPHA_START = 1e4


def _walk(start: Posture, drag: float, kw: dict[str, Any]) -> Posture | None:
    """Warm steps of ≤ _LANDING_STEP in Λ_D from ``start`` to ``drag`` (None on failure)."""
    d0 = start.drag
    n = max(1, math.ceil(abs(drag - d0) / _LANDING_STEP))
    p = start
    for v in np.linspace(d0, drag, n + 1)[1:]:
        p = optimal(float(v), guess=p, **kw)
        if not p.success:
            return None
    return p


def _walk_alpha(start: Posture, drag: float, alpha: float,
                kw: dict[str, Any]) -> Posture | None:
    """Warm steps from a hard-angle posture down in α (factor ≤ 10) to ``alpha``."""
    n = max(1, math.ceil(math.log10(max(_ALPHA_START / max(alpha, 1e-12), 1.0))))
    p = start
    for a in np.geomspace(_ALPHA_START, max(alpha, 1e-12), n + 1):
        p = optimal(drag, guess=p, **{**kw, "alpha": float(a if a > 1e-12 else alpha)})
        if not p.success:
            return None
    return p


def _landing(guess: str, drag: float, kw: dict[str, Any]) -> tuple[Posture, str]:
    """Solve a named guess on the paper's mesh along a fixed path. Returns (posture, path).

    Cold solves from a rough shape at large Λ_D land on one of several local
    optima depending on details (mesh, pivoting order); continuation is what
    defines the branches (SPEC §2.3), so it is used where it matters.
    """
    if guess == "forward" and drag > _FORWARD_START and kw.get("load") is None:
        start = optimal(_FORWARD_START, guess="forward", _land=False, **kw)
        if start.success:
            p = _walk(start, drag, kw)
            if p is not None:
                return p, (f"forward: proprioceptive shape at Λ_D = {_FORWARD_START:g}, "
                           f"then warm steps of ≤ {_LANDING_STEP:g} in Λ_D up to {drag:g}")
    direct = optimal(drag, guess=guess, _land=False, **kw)
    how = str(direct.extra.get("guess", guess))
    alpha = float(kw.get("alpha", math.inf))
    if (guess == "reclining" and not math.isinf(alpha)
            and not (direct.success and direct.branch == "reclining")):
        # A soft head angle lets the cold solve slide to the forward branch: land
        # with θ(1) = θ* held, then release it (α from 1e4 down in warm steps).
        hard, _ = _landing("reclining", drag, {**kw, "alpha": math.inf})
        if hard.success and hard.branch == "reclining":
            p = _walk_alpha(hard, drag, alpha, kw)
            if p is not None:
                return p, (f"reclining: landed with θ(1) = θ* held, then warm steps "
                           f"down in α from {_ALPHA_START:g} to {alpha:g}")
    if (guess == "reclining" and drag < _RECLINING_START and kw.get("load") is None
            and not (direct.success and direct.branch == "reclining")):
        start = optimal(_RECLINING_START, guess="reclining", _land=False, **kw)
        if start.success and start.branch == "reclining":
            p = _walk(start, drag, kw)
            if p is not None:
                return p, (f"reclining: question mark at Λ_D = {_RECLINING_START:g}, then "
                           f"warm steps of ≤ {_LANDING_STEP:g} in Λ_D down to {drag:g}")
    return direct, how


def _forward_shape(drag: float, buoyancy: float, target: float) -> Callable[[Array], Array]:
    from .equilibrium import proprioceptive

    try:
        p = proprioceptive(drag, max(min(buoyancy, 40.0), -40.0), tip_angle=target)
    except ValueError:
        p = None
    if p is not None and p.success and p.head_x < 0:
        return lambda s: p.at(s).theta
    return _arc(target)


# ----------------------------------------------------------------------------------
# The public solver
# ----------------------------------------------------------------------------------
def _infeasible_by_bounds(hard_angle: bool, target: float, K: float, hx: float | None,
                          hy: float | None) -> str | None:
    """A reason why the constraints cannot hold, from necessary conditions, or None.

    θ(1) − θ(0) = ∫κ dσ, so |θ* − π/2| ≤ 𝒦 is needed for a hard θ(1) = θ*; the
    body is inextensible, so a prescribed head must lie within unit distance.
    """
    if hard_angle and abs(target - BASE_ANGLE) > K:
        return (f"infeasible (Ipopt not run): θ(1) − θ(0) = ∫κ dσ needs "
                f"|θ* − π/2| = {abs(target - BASE_ANGLE):.4g} ≤ curvature_bound = {K:.4g}")
    r2 = (hx or 0.0) ** 2 + (hy or 0.0) ** 2
    if r2 > 1.0:
        return (f"infeasible (Ipopt not run): the head target is {math.sqrt(r2):.4g} from "
                "the base, beyond the body length 1")
    return None


def _check_bound(value: object, name: str) -> float:
    v = check_finite(value, name, nonnegative=True, allow_inf=True)
    return v


def _check_int(value: object, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name} must be between {lo} and {hi}, got {value!r}")
    return int(value)


def optimal(drag: float, buoyancy: float = 0.0, *, target_angle: float = math.pi,
            alpha: float = math.inf, eps: float = 0.01, curvature_bound: float = 28.0,
            moment_bound: float = math.inf, control_bound: float = 600.0,
            intervals: int = 100, degree: int = 3,
            guess: Literal["forward", "reclining"] | Posture = "forward",
            running_cost: RunningCost = "effort", head_x: float | None = None,
            head_y: float | None = None,
            terminal_weights: Mapping[str, float] | None = None, load: Any = None,
            ipopt_options: Mapping[str, Any] | None = None,
            raise_on_failure: bool = False, _land: bool = True) -> Posture:
    """Least-cost posture: minimise J[u] = ∫ j_R dσ + α (θ(1) − θ*)² (SPEC §2.3).

    Parameters
    ----------
    drag, buoyancy : float
        Λ_D ≥ 0 and Λ_B of F(θ) = Λ_B cos θ − Λ_D sin²θ.
    target_angle : float
        θ*, the head angle aimed at (π: pointing upstream).
    alpha : float
        Weight α ≥ 0 of (θ(1) − θ*)²; ``math.inf`` imposes θ(1) = θ* exactly.
    eps : float
        ε ≥ 0 in j_R = M² + ε u².
    curvature_bound, moment_bound, control_bound : float
        𝒦, ℳ, 𝒰 ≥ 0 in |κ| ≤ 𝒦, |M| ≤ ℳ, |u| ≤ 𝒰 at every node (``inf``: no bound).
        Defaults are the paper's 𝒦 = 28, ℳ = ∞, 𝒰 = 600.
    intervals, degree : int
        Mesh: ``intervals`` ≥ 2 equal intervals of Legendre collocation of
        ``degree`` 1 … 9 (paper: 100 × 3).
    guess : {"forward", "reclining"} or Posture
        Starting point: a forward-leaning shape (x(1) < 0), a question-mark
        reclining shape (x(1) > 0), or a previous posture. A posture solved on the
        same structure warm-starts Ipopt from its primal and dual solution; one
        from another mesh is interpolated (primal only). A named guess first lands
        on the paper's 100 × 3 mesh along a fixed path and is interpolated from
        there, so which solution it finds depends neither on the mesh nor on the
        linear algebra: "forward" follows Λ_D up from 25 in warm steps of ≤ 25
        (the forward branch of SPEC §2.3, reached by sweeping Λ_D upward);
        "reclining" is solved cold from the question mark and, if that lands
        elsewhere, reached with θ(1) = θ* held and α released in warm steps (finite
        α) or followed down from Λ_D = 300 (smaller Λ_D). The path taken is in
        ``extra["guess"]``; check ``posture.branch`` (at the paper settings the
        downward sweep in steps of 10 jumps to the forward branch between
        Λ_D = 50 and 40, so small-Λ_D reclining guesses end forward).
    running_cost : {"effort", "moment", "work"}
        j_R = M² + εu², M², or M κ (SPEC §2.4).
    head_x, head_y : float, optional
        Prescribed x(1), y(1): hard constraints, or soft targets when
        ``terminal_weights`` gives them a weight.
    terminal_weights : mapping, optional
        ``{"x": w_x, "y": w_y}``: adds w_x (x(1) − head_x)² + w_y (y(1) − head_y)²
        to J instead of the hard constraint for that coordinate.
    load : object, optional
        A general load with ``force(theta, xp)`` (e.g. a :class:`Load` or any
        object built on casadi-compatible ``xp.sin``/``xp.cos``); replaces
        Λ_B cos θ − Λ_D sin²θ. ``drag``/``buoyancy`` are still recorded in
        ``params`` (the stability analysis reads them).
    ipopt_options : mapping, optional
        Extra Ipopt options (each distinct set compiles its own solver).
    raise_on_failure : bool
        Raise :class:`~eelenv.posture.result.SolverError` instead of returning
        ``success=False``.

    Returns
    -------
    Posture
        ``kind="optimal"`` on the collocation nodes (base → head, both ends), with
        ``moment``, ``control``, ``cost`` = ``running_cost`` + ``terminal_cost``;
        ``at(s)`` evaluates the collocation polynomials. ``extra`` holds the
        Ipopt statistics, ``"quadrature"`` weights (``weights @ f ≈ ∫ f``), the
        timings ``"build_time"`` / ``"ipopt_time"`` and the solution and
        multipliers used for warm starts. ``success`` is True only when Ipopt
        returned Solve_Succeeded or Solved_To_Acceptable_Level; the branch label
        is ``posture.branch`` (x(1) sign).

    Examples
    --------
    >>> p = optimal(300.0, guess="reclining")          # doctest: +SKIP
    >>> p.success, p.branch, round(p.cost, 2)          # doctest: +SKIP
    """
    t_start = time.perf_counter()
    # --- validate -------------------------------------------------------------
    drag = check_finite(drag, "drag", nonnegative=True)
    buoyancy = check_finite(buoyancy, "buoyancy")
    target_angle = check_finite(target_angle, "target_angle")
    alpha = check_finite(alpha, "alpha", nonnegative=True, allow_inf=True)
    eps = check_finite(eps, "eps", nonnegative=True)
    K = _check_bound(curvature_bound, "curvature_bound")
    Mb = _check_bound(moment_bound, "moment_bound")
    Ub = _check_bound(control_bound, "control_bound")
    intervals = _check_int(intervals, "intervals", 2, 100_000)
    degree = _check_int(degree, "degree", 1, _MAX_DEGREE)
    if running_cost not in RUNNING_COSTS:
        raise ValueError(f"running_cost must be one of {RUNNING_COSTS}, got {running_cost!r}")
    if not isinstance(guess, Posture) and guess not in GUESSES:
        raise ValueError(f"guess must be a Posture or one of {GUESSES}, got {guess!r}")
    hx = None if head_x is None else check_finite(head_x, "head_x")
    hy = None if head_y is None else check_finite(head_y, "head_y")
    tw = dict(terminal_weights or {})
    for name in tw:
        if name not in ("x", "y"):
            raise ValueError(f"terminal_weights keys must be 'x' or 'y', got {name!r}")
        tw[name] = check_finite(tw[name], f"terminal_weights[{name!r}]", nonnegative=True)
    if "x" in tw and hx is None:
        raise ValueError("terminal_weights['x'] needs head_x (the target)")
    if "y" in tw and hy is None:
        raise ValueError("terminal_weights['y'] needs head_y (the target)")
    if load is not None and not callable(getattr(load, "force", None)):
        raise ValueError("load must have a force(theta, xp) method")
    if isinstance(load, Load):
        drag, buoyancy, load = load.drag, load.buoyancy, None  # parametrised, cached
    if load is None:
        force_np: Callable[[Array], Array] = Load(drag=drag, buoyancy=buoyancy).force
    else:
        force_np = lambda th: load.force(th, np)  # noqa: E731

    mesh = Mesh(intervals, degree)
    nlp, cache_hit = _get_nlp(mesh, running_cost, load, ipopt_options)
    m = mesh.size
    hard_angle = math.isinf(alpha)

    # --- parameters -------------------------------------------------------------
    pval = np.array([drag, buoyancy, target_angle, 0.0 if hard_angle else alpha, eps,
                     tw.get("x", 0.0), hx if hx is not None else 0.0,
                     tw.get("y", 0.0), hy if hy is not None else 0.0])

    # --- bounds -----------------------------------------------------------------
    lbX = np.full((m, _NX), -np.inf)
    ubX = np.full((m, _NX), np.inf)
    lbX[:, _IK], ubX[:, _IK] = -K, K
    lbX[:, _IM], ubX[:, _IM] = -Mb, Mb
    lbX[0, [_IX, _IY, _ITH]] = ubX[0, [_IX, _IY, _ITH]] = (0.0, 0.0, BASE_ANGLE)
    if hard_angle:
        lbX[-1, _ITH] = ubX[-1, _ITH] = target_angle
    if hx is not None and "x" not in tw:
        lbX[-1, _IX] = ubX[-1, _IX] = hx
    if hy is not None and "y" not in tw:
        lbX[-1, _IY] = ubX[-1, _IY] = hy
    nu = intervals * degree
    lbx = np.concatenate([lbX.ravel(), np.full(nu, -Ub)])
    ubx = np.concatenate([ubX.ravel(), np.full(nu, Ub)])

    # --- initial guess ------------------------------------------------------------
    presolve = None
    if not isinstance(guess, Posture) and _land:
        # Where Ipopt lands from a rough shape depends on the mesh and even on the
        # linear algebra, so a named guess first lands on the paper's mesh along a
        # fixed path (see _landing) and is interpolated from there.
        same = dict(buoyancy=buoyancy, target_angle=target_angle, alpha=alpha, eps=eps,
                    curvature_bound=K, moment_bound=Mb, control_bound=Ub,
                    intervals=_PRESOLVE_MESH[0], degree=_PRESOLVE_MESH[1],
                    running_cost=running_cost, head_x=hx, head_y=hy,
                    terminal_weights=tw or None, load=load, ipopt_options=ipopt_options)
        presolve, path = _landing(str(guess), drag, same)
        if (intervals, degree) == _PRESOLVE_MESH:
            result = presolve.replace(
                solve_time=time.perf_counter() - t_start,
                extra={**presolve.extra, "guess": path, "presolve_time": 0.0,
                       "presolve_build_time": 0.0})
            if raise_on_failure and not result.success:
                raise SolverError(f"optimal control solve failed: {result.status}", result)
            return result
        if presolve.success:
            guess = presolve
            presolve = presolve.replace(extra={**presolve.extra, "guess": path})
    w0, lam_x0, lam_g0, how = _initial_guess(
        guess, mesh, drag=drag, buoyancy=buoyancy, target=target_angle, force=force_np,
        structure=nlp.key, head=None if hx is None and hy is None else (hx, hy))
    w0 = np.clip(w0, lbx, ubx)

    # --- solve --------------------------------------------------------------------
    reason = _infeasible_by_bounds(hard_angle, target_angle, K,
                                   hx if "x" not in tw else None,
                                   hy if "y" not in tw else None)
    warm = lam_x0 is not None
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
            args["lam_x0"], args["lam_g0"] = lam_x0, lam_g0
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
    success = status in _SUCCESS

    # --- result -------------------------------------------------------------------
    wv = np.asarray(sol["x"]).ravel()
    Xs = wv[: m * _NX].reshape(m, _NX)
    uc = wv[m * _NX:]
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
    control = np.empty(m)
    control[mesh.collocation_index] = uc
    ist = mesh.start_index
    control[ist] = mesh.interpolate_control(uc, np.minimum(sigma[ist], 1.0))
    cols5 = Xs[:, [_ITH, _IK, _IX, _IY, _IM]].copy()

    def interpolant(s: Array, _mesh: Mesh = mesh, _t: Array = cols5) -> Array:
        return _mesh.interpolate(_t, s)

    params: dict[str, Any] = {
        "drag": drag, "buoyancy": buoyancy, "target_angle": target_angle, "alpha": alpha,
        "eps": eps, "curvature_bound": K, "moment_bound": Mb, "control_bound": Ub,
        "intervals": intervals, "degree": degree, "running_cost": running_cost,
    }
    if hx is not None:
        params["head_x"] = hx
    if hy is not None:
        params["head_y"] = hy
    for name, wgt in tw.items():
        params[f"weight_{name}"] = wgt
    if load is not None:
        params["load"] = repr(load)
    tol_act = 1e-6
    active = {
        "curvature": int(np.sum(np.abs(Xs[:, _IK]) >= K - tol_act * max(K, 1))),
        "moment": int(np.sum(np.abs(Xs[:, _IM]) >= Mb - tol_act * max(Mb, 1))),
        "control": int(np.sum(np.abs(uc) >= Ub - tol_act * max(Ub, 1))),
    } if np.isfinite([K, Mb, Ub]).any() else {"curvature": 0, "moment": 0, "control": 0}
    extra = {
        "quadrature": mesh.quadrature,
        "ipopt": {k: stats[k] for k in ("return_status", "iter_count", "success",
                                       "t_wall_total", "t_proc_total") if k in stats},
        "build_time": built,
        "presolve_time": presolve.solve_time if presolve is not None else 0.0,
        "presolve_build_time": presolve.extra["build_time"] if presolve is not None else 0.0,
        "ipopt_time": ipopt_time,
        "cache_hit": cache_hit,
        "warm_start": warm,
        "guess": how if presolve is None or not presolve.success else
                 f"{how} (presolved on {_PRESOLVE_MESH[0]}×{_PRESOLVE_MESH[1]} in "
                 f"{presolve.solve_time:.3g} s: {presolve.extra['guess']})",
        "constraint_violation": viol,
        "active_nodes": active,
        "structure": nlp.key,
        "mesh": mesh,
        "states": Xs,
        "controls": uc,
        "w": wv,
        "lam_x": np.asarray(sol["lam_x"]).ravel(),
        "lam_g": np.asarray(sol["lam_g"]).ravel(),
        "state_names": STATES,
        "n_variables": nlp.n_w,
        "n_constraints": nlp.n_g,
    }
    result = Posture(
        sigma=sigma, theta=Xs[:, _ITH], kappa=Xs[:, _IK], x=Xs[:, _IX], y=Xs[:, _IY],
        moment=Xs[:, _IM], control=control, kind="optimal", params=params,
        success=success, status=status, message=message, cost=J_run + J_term,
        running_cost=J_run, terminal_cost=J_term, residual=viol,
        solve_time=time.perf_counter() - t_start, iterations=int(stats.get("iter_count", 0)),
        method=(f"direct collocation: {intervals} intervals × Legendre degree {degree}, "
                "one control value per collocation point; Ipopt"
                + (" (warm start)" if warm else "")),
        extra=extra, _interpolant=interpolant,
    )
    if raise_on_failure and not success:
        raise SolverError(f"optimal control solve failed: {status}", result)
    return result


# ----------------------------------------------------------------------------------
# Warm-started sweeps
# ----------------------------------------------------------------------------------
def optimal_sweep(parameter: str, values: Sequence[float], *,
                  guess: Literal["forward", "reclining"] | Posture = "forward",
                  stop_on_failure: bool = True, progress: bool = False,
                  **fixed: Any) -> list[Posture]:
    """Solve :func:`optimal` along ``values`` of one parameter, warm-starting each step.

    Each solve starts from the previous successful posture (same structure:
    primal and dual warm start with a small barrier, SPEC §7), so the sweep
    follows one branch; every point carries its label ``posture.branch`` and
    ``extra["branch_changed"]`` says whether it differs from the previous point
    (a jump to the other branch, e.g. past a fold).

    Parameters
    ----------
    parameter : str
        One of ``SWEEP_PARAMETERS`` (drag, buoyancy, alpha, target_angle,
        moment_bound, curvature_bound, control_bound, eps).
    values : sequence of float
        Parameter values in sweep order (e.g. increasing Λ_D from small values
        for the forward branch, decreasing from 300 for the reclining one).
    guess : {"forward", "reclining"} or Posture
        Start of the first solve.
    stop_on_failure : bool
        Stop at the first failed solve (it is included, ``success=False``);
        otherwise keep going from the last successful posture.
    **fixed
        The other arguments of :func:`optimal` (``drag`` is required unless it
        is the swept parameter).

    Returns
    -------
    list of Posture
        One per attempted value, in order.
    """
    if parameter not in SWEEP_PARAMETERS:
        raise ValueError(f"parameter must be one of {SWEEP_PARAMETERS}, got {parameter!r}")
    if parameter in fixed:
        raise ValueError(f"{parameter!r} is swept; do not also pass it as fixed")
    if "guess" in fixed:
        raise ValueError("pass guess as the keyword argument of optimal_sweep")
    if parameter != "drag" and "drag" not in fixed:
        raise ValueError("drag must be given when it is not the swept parameter")
    vals = [float(v) for v in values]
    out: list[Posture] = []
    current: Any = guess
    prev_branch: str | None = None
    it = vals
    if progress:
        from tqdm import tqdm

        it = tqdm(vals, desc=f"optimal sweep in {parameter}")
    for v in it:
        kw = dict(fixed)
        kw[parameter] = v
        drag = kw.pop("drag")
        p = optimal(drag, guess=current, **kw)
        changed = prev_branch is not None and p.success and p.branch != prev_branch
        p = p.replace(extra={**p.extra, "branch_changed": changed,
                             "sweep_parameter": parameter, "sweep_value": v})
        out.append(p)
        if p.success:
            current, prev_branch = p, p.branch
        elif stop_on_failure:
            break
    return out
