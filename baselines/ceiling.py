"""The hindsight ceiling of an episode: the best return any controller could get on it.

The env's episode of seed s is a deterministic function of s: its start δθ₀, ξ₀
and the flow normals z_t come from the counter-based streams of
:mod:`eelenv.dynamics.noise` through :meth:`TaskDynamics.initial
<eelenv.dynamics.task.TaskDynamics.initial>`, and the flow follows
ξ_{t+1} = ou_decay·ξ_t + ou_kick·z_t with the task's constants (the env's step
does exactly this). A controller that knew that realised flow in advance and saw
the true state could do no better than the **ceiling** computed here: the
maximum of the return over every action sequence, under the env's own step,
action bounds, cost and termination (:func:`ceiling`). It knows the future: it is
a bound on what feedback can achieve, not a controller (issue 23).

Linear rungs (``dynamics="linear"``: GardenEel-v1 ``"default"``, ``"forward"``,
``"weak"``, ``"sparse"``)
------------------------------------------------------------------------------

The step is the env's exact linear step (:meth:`TaskDynamics.linear_step
<eelenv.dynamics.task.TaskDynamics.linear_step>`, the matrices the env multiplies)::

    x_{t+1} = E x_t + B a_t + f d_t,   d_t = ξ_t (2 + ξ_t),   |a_t| ≤ 1 (the env clips),
    c_t = c_M0 + 2 g·a_t + a_t·H a_t + w_θ (h₀ + x_{t+1}(1))²,
    held at step t  ⇔  max_j |x_{t+1}(σ_j)| ≤ max_deviation,
    r_t = 1 − min(c_t/c_ref, C)/C while held, 0 on the step that loses it (and the
    episode ends there),

so the return of an action sequence lost at step τ (τ = H: held to the horizon)
is R = Σ_{t<τ} r_t. What is proven, and how:

1. **The clip never binds on a held step, for any action in the box** (a priori,
   per scene): c_t ≤ max over the 2^k vertices of the box of the actuation cost
   (a convex function's maximum over a box is at a vertex, so this is exact) plus
   w_θ (|h₀| + max_deviation)² (a held step has |x_{t+1}(1)| ≤ max_deviation).
   :func:`clip_bound` is that maximum over C·c_ref: 0.855 on default and sparse,
   0.250 on weak, 0.386 on forward, all < 1. So on every held step of every
   trajectory r_t = 1 − c_t/(C c_ref) exactly, a concave quadratic: the clip's
   non-concavity plays no part (no trajectory with a clipped held step exists).
   A scene where the bound reaches 1 is refused (ValueError naming ``scene``).
2. **The choice of the loss time.** Let W(T) be the best Σ_{t<T} r_t over action
   sequences that hold steps 0 … T − 1 (what happens after is free). A sequence
   lost at τ has R ≤ W(τ); the maximiser of W(T), continued with any actions, has
   R ≥ W(T) (rewards are ≥ 0). So the optimum is max_{T ≤ T_max} W(T), T_max the
   longest holdable prefix. Holding T steps is a convex feasibility problem and is
   monotone in T (a prefix of a held sequence is held), so T_max is found by
   bisection; if T = H is feasible, T_max = H. Each W(T) is a convex QP. Every
   T < T_max has two certified bounds without a solve: W(T) ≤ T·r_max, r_max =
   1 − min_box(actuation)/(C c_ref) (the head term is ≥ 0), and the prefix bound
   (:meth:`LinearCeiling.prefix_bounds`: the Lagrangian dual function of W(T) at the
   first T blocks of W(T_max)'s multipliers, in closed form). W(T) is solved, largest
   bound first, only while some untried T's bound exceeds the best return found
   (each solve's multipliers tighten the bounds of the shorter prefixes), so no
   untried T can do better; the upper bound reported is the largest of the solved
   W(T)'s bounds and the untried T's. On the 96 held-out episodes of the three
   linear rungs the prefix bounds left nothing to solve: one QP per held episode,
   the bisection's for a lost one.
3. **Certified values, independent of the solver's tolerances.** Each QP is solved
   by Clarabel (interior point, sparse, in the states and actions) with the held
   range tightened by :data:`MARGIN` so that its actions, replayed through the
   env's step, hold exactly the steps planned; the return reported
   (:attr:`Ceiling.episode_return`) is that replay's, computed with the env's own
   :class:`~eelenv.dynamics.outcome.StepOutcome`. The upper bound
   (:attr:`Ceiling.upper_bound`) is the Lagrangian dual function of the *exact*
   problem (held range not tightened) at the solver's multipliers of the dynamics,
   minimised over the box of actions and states in closed form (a k-dimensional
   box QP per step by enumerating its 3^k active sets; the states' terms are
   separable): weak duality makes it a bound for any multipliers, so it does not
   depend on the solver having converged. That T_max + 1 steps cannot be held is
   proven the same way (a Farkas certificate from the solver's infeasibility
   certificate, checked in closed form over the exact box). The gap upper bound −
   return is reported per episode; the label is ``"optimal"`` when it is at most
   :data:`GAP_TOL` (and every step above is certified), else ``"best known"``.

Nonlinear rungs (``dynamics="nonlinear"``: Gusts-v0, Gusts-v1): "best known"
----------------------------------------------------------------------------------
The step is not affine, so W(T) is not convex and no certificate is claimed: the
ceiling is the best return found, labelled ``"best known"``, a lower bound on the
optimum that every controller and policy it starts from is below by construction
(:func:`_nonlinear_ceilings`):

1. **Starts**: the episode played by the passive body, by the rung's expert
   (:func:`~eelenv.baselines.references.expert_controller`, its shipped tuned β) and
   by the learned policy shipped for the rung (when one ships), each recording the
   true states and the applied actions.
2. **Refinement**: from the start that holds longest (then the best return), the
   multiple-shooting NLP of :mod:`eelenv.baselines.shooting` (Ipopt on the env's
   ETD2RK step, exact Hessian) for W(T_b) at its held length T_b.
3. **Loss time**: with rewards ≥ 0 a later loss can only be better at equal cost, so
   longer holds are tried: T = H first, then bisection between the longest hold
   found and the shortest that failed, at most :data:`EXTEND_TRIES` solves, each
   warm-started from the best plan so far. A failed solve proves nothing (it is
   said so in ``status``); W(T) for T below the longest hold are not searched
   (their optimum could in principle exceed W(T_max): on the linear rungs the prefix
   bounds excluded every such T on all 96 episodes).
4. **Return**: every plan is replayed through the env itself (tracking its states
   with the LQR gain, as on the linear rungs), and the ceiling is the largest
   replayed return among the starts and the plans; :attr:`Ceiling.kkt_residual` is
   Ipopt's final residual of the chosen plan (NaN when a start won unrefined), and
   the upper bound and duality gap are NaN. The clip is slack on held steps
   (:func:`clip_bound` 0.873 on Gusts), so the NLP's objective is the return.

Command line: ``python -m eelenv.baselines.ceiling --tasks default weak forward
--seeds 1000000-1000031 --out DIR`` writes ``ceiling_<scene>.json`` per task
(:func:`write_ceilings`); the files for the 32 held-out seeds ship in
``eelenv/data/ceiling`` and :func:`load_ceilings` reads them (keyed by the scene's
fields and :data:`FORMAT`; another scene's file is refused) and computes any seed
they lack, with a progress bar.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import eelenv
from eelenv.dynamics import noise
from eelenv.dynamics.outcome import SCALAR, cost_rate_of_return, drag_factor
from eelenv.dynamics.task import TaskDynamics, build_task
from eelenv.scene import Scene

Array = NDArray[np.float64]

__all__ = ["DATA_DIR", "EXTEND_TRIES", "FORMAT", "GAP_TOL", "MARGIN", "NL_MARGIN",
           "NL_RETRY_MARGIN", "Ceiling", "EpisodeFlow", "LinearCeiling", "ceiling",
           "ceiling_costs", "ceiling_key", "clip_bound", "compute_ceilings", "episode_flow",
           "load_ceilings", "main", "replay", "replay_nonlinear", "why_unsupported",
           "write_ceilings"]

#: Version of the ceiling files (bump when what a file means changes).
FORMAT = 1
#: The shipped ceiling files (one per rung).
DATA_DIR = Path(eelenv.__file__).resolve().parent / "data" / "ceiling"
#: The held range is tightened by this (rad) in the solves, so that the actions
#: replayed through the env hold the steps planned (the solver's ~1e-10 violation
#: of an active bound would lose them); the upper bound is on the exact range.
MARGIN = 1e-8
#: Largest gap (upper bound − return, in return units) labelled "optimal".
GAP_TOL = 1e-5


# -- the realised episode -------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EpisodeFlow:
    """The env's episode of one seed: start shape, flow and drag factor per step.

    Attributes
    ----------
    seed : int
    x0 : ndarray (n,)
        δθ at the start (σ_1 … σ_n).
    xi : ndarray (H + 1,)
        ξ_t = v/v₀ − 1 during step t (ξ_H: after the last step).
    d : ndarray (H,)
        d_t = ξ_t (2 + ξ_t), the drag factor held over step t.
    """

    seed: int
    x0: Array
    xi: Array
    d: Array


def _check_seed(seed: object) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not 0 <= int(seed) < 2**64:
        raise ValueError(f"seed must be in [0, 2**64), got {seed!r}")
    return int(seed)


def episode_flow(task: TaskDynamics, seed: int) -> EpisodeFlow:
    """The first episode of ``reset(seed=seed)``: the task's own start
    (:meth:`TaskDynamics.initial`) and flow normals, the flow stepped as the env
    steps it (``ou_decay·ξ + ou_kick·z``, the same floating-point operations)."""
    seed = _check_seed(seed)
    H = task.scene.horizon
    x0, xi0, z = task.initial(noise.key_from_seed(seed), np.zeros(1, dtype=np.uint64),
                              flow_steps=H)
    xi = np.empty(H + 1)
    xi[0] = float(xi0[0])
    decay, kick = task.ou_decay, task.ou_kick
    zs = z[0].tolist()
    for t in range(H):
        xi[t + 1] = decay * xi[t] + kick * zs[t]
    return EpisodeFlow(seed=seed, x0=np.array(x0[0]), xi=xi, d=drag_factor(xi[:H]))


# -- the result -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Ceiling:
    """The hindsight ceiling of one episode (see the module docstring).

    Attributes
    ----------
    seed : int
    episode_return : float
        The return of :attr:`actions` replayed through the env's step (a lower bound
        on the optimum, achieved). ``"return"`` in the files.
    upper_bound : float
        A certified upper bound on the return of any action sequence (exact dual
        bound; for nonlinear rungs, which have none, NaN).
    cost_rate : float
        ``cost_rate_of_return(episode_return)``: the benchmark's cost rate.
    held_steps : int
        Steps held by the replay (the horizon: never lost).
    actions : ndarray (H, k)
        The optimal action sequence as applied by the replay (in the box; after the
        loss, zeros). Open loop it reproduces the return in exact arithmetic; on an
        unstable base, replayed open loop in floating point over a long horizon it
        drifts (rounding grows by |μ|^t): track :attr:`states` instead.
    states : ndarray (T + 1, n)
        The plan's states x*_0 … x*_T (T the steps planned held).
    status : str
        What was solved and proven, e.g. ``"held: Solved"`` or ``"lost at 212:
        Solved; 213 infeasible (certified); 9 loss times solved"``.
    primal_objective, dual_objective : float
        The solver's own primal and dual objectives of the chosen W(T), as returns
        (Σ r_t): the solver's gap, beside the certified one.
    duality_gap : float
        upper_bound − episode_return (≥ 0 up to rounding).
    label : str
        ``"optimal"`` (certified within :data:`GAP_TOL`) or ``"best known"``.
    max_clip_ratio : float
        max_t c_t/(C c_ref) over the replay's held steps (< 1: the clip is slack).
    clip_bound : float
        The a priori bound of the same over every held step of every action sequence
        (:func:`clip_bound`).
    loss_times : tuple of int
        The T whose W(T) was solved (one, the horizon, when the episode is held).
    kkt_residual : float
        The solver's largest primal/dual residual of the chosen solve.
    seconds : float
    """

    seed: int
    episode_return: float
    upper_bound: float
    cost_rate: float
    held_steps: int
    actions: Array = field(repr=False)
    states: Array = field(repr=False)
    status: str
    primal_objective: float
    dual_objective: float
    duality_gap: float
    label: str
    max_clip_ratio: float
    clip_bound: float
    loss_times: tuple[int, ...]
    kkt_residual: float
    seconds: float

    def record(self) -> dict[str, Any]:
        """The file entry: every field but the actions (recomputed by :func:`ceiling`)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
             if f.name not in ("actions", "states", "episode_return")}
        d["return"] = self.episode_return
        d["loss_times"] = list(self.loss_times)
        return d


# -- the a priori bounds --------------------------------------------------------------------
def _actuation_extremes(task: TaskDynamics) -> tuple[float, float]:
    """(min, max) of c_M0 + 2g·a + a·(H a) over the box |a| ≤ 1: the max at a vertex
    (convex), the min by the box QP's active sets."""
    ls = task.linear_step()
    H, g, c0 = ls.H, ls.g, task.outcome.cost_moment0
    V = np.array(list(itertools.product((-1.0, 1.0), repeat=task.k)))
    hi = float((c0 + 2.0 * V @ g + np.einsum("ij,jk,ik->i", V, H, V)).max())
    lo = float(_box_qp_min(2.0 * H, 2.0 * g[None, :])[0]) + c0
    return lo, hi


def clip_bound(task: TaskDynamics) -> float:
    """max c_t/(C c_ref) over every held step of every action sequence: the box's
    largest actuation cost (at a vertex) plus w_θ(|h₀| + max_deviation)², over C c_ref.
    Below 1, the reward's clip never binds on a held step (module docstring, 1)."""
    o = task.outcome
    _, hi = _actuation_extremes(task)
    head = o.angle_weight * (abs(o.head0) + task.scene.max_deviation) ** 2
    return (hi + head) / (o.reward_clip * o.cost_ref)


def _box_qp_min(P: Array, C: Array) -> Array:
    """min over a ∈ [−1, 1]^k of ½ a·(P a) + c·a for each row c of ``C`` (P ≻ 0):
    every active set (each coordinate at −1, +1 or free) gives a candidate, and the
    least feasible candidate is the minimum (the minimiser's own active set is among
    them; a convex QP's KKT point is its minimum)."""
    k = P.shape[0]
    best = np.full(C.shape[0], np.inf)
    for pat in itertools.product((-1.0, 0.0, 1.0), repeat=k):
        p = np.array(pat)
        F, X = p == 0.0, p != 0.0
        a = np.zeros_like(C)
        a[:, X] = p[X]
        ok = np.ones(C.shape[0], dtype=bool)
        if F.any():
            rhs = -C[:, F] - a[:, X] @ P[np.ix_(X, F)]
            a[:, F] = np.linalg.solve(P[np.ix_(F, F)], rhs.T).T
            ok = (np.abs(a[:, F]) <= 1.0 + 1e-12).all(axis=1)
            np.clip(a, -1.0, 1.0, out=a)
        val = 0.5 * np.einsum("ij,jk,ik->i", a, P, a) + np.einsum("ij,ij->i", C, a)
        best = np.where(ok & (val < best), val, best)
    return best


# -- replay through the env's step ----------------------------------------------------------
def replay(task: TaskDynamics, ep: EpisodeFlow, actions: Array, states: Array | None = None,
           gain: Array | None = None) -> tuple[float, int, float, Array]:
    """(return, held steps, max c/(C c_ref) over the held steps, actions applied) of the
    plan ``actions`` (T ≤ H rows; zeros after) on episode ``ep``, through the env's step
    matrix (``W @ step_matrix_T``, actions clipped to the box) and its
    :class:`~eelenv.dynamics.outcome.StepOutcome`.

    With planned ``states`` x*_0 … x*_T and a stabilising ``gain`` K, the plan is
    tracked, a_t = clip(a*_t − K(x_t − x*_t)): on an unstable base an open-loop
    sequence amplifies the solver's 1e-10 residuals and rounding by |μ|^t (1.058⁴⁰⁰ ≈
    7e9 on default), a tracked one does not; the corrections are of that size.
    """
    T = task.step_matrix_T
    if T is None:
        raise ValueError("replay needs a linear task")
    n, k = task.n, task.k
    o = task.outcome
    H = task.scene.horizon
    plan = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)
    applied = np.zeros((H, k))
    W = np.zeros(task.w_size)
    W[:n] = ep.x0
    ret, worst = 0.0, 0.0
    scale = o.reward_clip * o.cost_ref
    for t in range(H):
        if t < plan.shape[0]:
            a = plan[t]
            if states is not None and gain is not None:
                a = np.clip(a - gain @ (W[:n] - states[t]), -1.0, 1.0)
        else:
            a = np.zeros(k)
        applied[t] = a
        W[n:n + k] = a
        W[n + k] = ep.d[t]
        W[n + k + 1] = ep.xi[t + 1] * task.flow_scale
        Y = W @ T
        x = Y[:n]
        cost, _, _, _, _, held, r = o(float(Y[task.ga_index]), float(a @ Y[task.ha_slice]),
                                      float(x[n - 1]), float(np.abs(x).max()), SCALAR)
        if not held:
            applied[t + 1:] = 0.0
            return ret, t, worst, applied
        ret += r
        worst = max(worst, cost / scale)
        W[:n] = x
    return ret, H, worst, applied


# -- the linear problem ---------------------------------------------------------------------
@dataclass
class _Solve:
    """One solve of W(T) (or of its feasibility)."""

    T: int
    status: str
    feasible: bool | None  # None: not decided (solver failed)
    certified: bool  # feasibility proven (replay) / infeasibility proven (certificate)
    actions: Array | None = None
    states: Array | None = None
    y: Array | None = None
    primal: float = math.nan  # the solver's objective as a return
    dual: float = math.nan  # the solver's dual objective as a return
    upper: float = math.nan  # certified upper bound on W(T)
    residual: float = math.nan
    achieved: float = math.nan  # replayed return (actions continued by zeros)
    held: int = 0
    clip_ratio: float = math.nan


class LinearCeiling:
    """The ceiling's convex problems of one linear scene, built once and reused for
    every seed: variables v = (a_0, x_1, a_1, x_2, …, a_{T−1}, x_T) in blocks of
    k + n; the dynamics as equality rows, the box |a| ≤ 1 and the held range
    |x| ≤ max_deviation as bounds; the objective Σ c_t/(C c_ref) (constant apart).
    The sparse matrices of each prefix length T are cached."""

    def __init__(self, task: TaskDynamics) -> None:
        if task.step_matrix_T is None:
            raise ValueError("scene: the linear ceiling needs dynamics='linear'")
        self.task = task
        sc = task.scene
        ls = task.linear_step()
        self.E, self.B, self.f, self.H, self.g = ls.E, ls.B, ls.f, ls.H, ls.g
        self.n, self.k = task.n, task.k
        o = task.outcome
        self.scale = o.reward_clip * o.cost_ref
        self.m = sc.max_deviation
        self.w, self.h0 = o.angle_weight, o.head0
        self.const = (o.cost_moment0 + self.w * self.h0 ** 2) / self.scale
        lo, _ = _actuation_extremes(task)
        self.r_max = 1.0 - lo / self.scale
        self.clip_bound = clip_bound(task)
        nb = self.k + self.n
        Pb = np.zeros((nb, nb))
        Pb[:self.k, :self.k] = 2.0 * self.H / self.scale
        Pb[nb - 1, nb - 1] = 2.0 * self.w / self.scale
        qb = np.zeros(nb)
        qb[:self.k] = 2.0 * self.g / self.scale
        qb[nb - 1] = 2.0 * self.w * self.h0 / self.scale
        self.Pb, self.qb = Pb, qb
        self._mats: dict[int, dict[str, Any]] = {}

    @cached_property
    def gain(self) -> Array:
        """A stabilising feedback on δθ (the env's LQR gain) for tracking a plan."""
        from .model import linear_model

        return np.array(linear_model(self.task).lqr.K[:, :self.n])

    def matrices(self, T: int) -> dict[str, Any]:
        """The sparse data of W(T) (cached)."""
        if T in self._mats:
            return self._mats[T]
        import scipy.sparse as sp

        n, k = self.n, self.k
        nb = n + k
        N = nb * T
        rows, cols, vals = [], [], []
        Bc = sp.coo_matrix(-self.B)
        Ec = sp.coo_matrix(-self.E)
        for t in range(T):  # row block t: x_{t+1} − E x_t − B a_t = f d_t
            r0, c0 = n * t, nb * t
            rows += [r0 + Bc.row, r0 + np.arange(n)]
            cols += [c0 + Bc.col, c0 + k + np.arange(n)]
            vals += [Bc.data, np.ones(n)]
            if t > 0:
                rows.append(r0 + Ec.row)
                cols.append(nb * (t - 1) + k + Ec.col)
                vals.append(Ec.data)
        Aeq = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                   np.concatenate(cols))), shape=(n * T, N))
        I = sp.identity(N, format="csc")
        A = sp.vstack([Aeq, I, -I], format="csc")
        P = sp.kron(sp.identity(T), sp.csc_matrix(np.triu(self.Pb)), format="csc")
        ub = np.tile(np.r_[np.ones(k), np.full(n, self.m)], T)
        M = {"Aeq": Aeq, "AeqT": Aeq.T.tocsr(), "A": A, "P": P, "q": np.tile(self.qb, T),
             "ub": ub, "T": T}
        self._mats[T] = M
        return M

    def _beq(self, T: int, ep: EpisodeFlow) -> Array:
        b = self.f[None, :] * ep.d[:T, None]
        b[0] += self.E @ ep.x0
        return b.ravel()

    def _block_minima(self, c: Array) -> tuple[Array, Array]:
        """Per block of the Lagrangian's linear coefficients ``c`` (T, k + n): the
        minima over the exact box of its action part (with the ½a·Pa term) and of its
        state part (with the head term)."""
        k = self.k
        va = _box_qp_min(self.Pb[:k, :k], c[:, :k])
        return va, self._state_minima(c[:, k:])

    def _state_minima(self, cx: Array) -> Array:
        n = self.n
        p = self.Pb[-1, -1]
        vx = -self.m * np.abs(cx[:, :n - 1]).sum(axis=1)
        xh = np.clip(-cx[:, n - 1] / p, -self.m, self.m)
        return vx + 0.5 * p * xh * xh + cx[:, n - 1] * xh

    def dual_bound(self, T: int, ep: EpisodeFlow, y: Array) -> float:
        """min over the exact box of the Lagrangian with multipliers ``y`` of the
        dynamics, as a return: T − (that + T·const) ≥ W(T) for any y (weak duality)."""
        return float(self.prefix_bounds(T, ep, y)[-1])

    def prefix_bounds(self, T: int, ep: EpisodeFlow, y: Array) -> Array:
        """Certified upper bounds on W(1) … W(T) from one set of multipliers ``y`` of
        W(T)'s dynamics (entry j − 1 bounds W(j)): the prefix problem of length j has
        the first j row blocks, so its Lagrangian at y's first j blocks differs from
        W(T)'s only in x_j's coefficient (row block j's −Eᵀy_j is absent); each is
        minimised over the exact box in closed form (weak duality again)."""
        M = self.matrices(T)
        n, k = self.n, self.k
        c = (M["q"] + M["AeqT"] @ y).reshape(T, n + k)
        va, vx = self._block_minima(c)
        Y = y.reshape(T, n)
        last = vx.copy()  # the state part of block j − 1 as the last block of W(j)
        if T > 1:
            last[:-1] = self._state_minima(c[:-1, k:] + Y[1:] @ self.E)
        yb = np.einsum("ij,ij->i", Y, self._beq(T, ep).reshape(T, n))
        head = np.concatenate([[0.0], np.cumsum(va + vx - yb)[:-1]])
        low = head + va + last - yb
        j = np.arange(1, T + 1)
        return j - (low + j * self.const)

    def _farkas(self, T: int, ep: EpisodeFlow, y: Array) -> bool:
        """Whether ``y`` proves that no v in the exact box satisfies the dynamics:
        min over the box of y·(A_eq v − b) > 0 (for y or −y)."""
        M = self.matrices(T)
        s = M["AeqT"] @ y
        spread = float(M["ub"] @ np.abs(s))
        yb = float(y @ self._beq(T, ep))
        tol = 1e-9 * (spread + abs(yb)) + 1e-300
        return -spread - yb > tol or -spread + yb > tol

    def solve(self, T: int, ep: EpisodeFlow) -> _Solve:
        """W(T): the best Σ_{t<T} r_t holding steps 0 … T − 1 (see the module docstring)."""
        import clarabel

        M = self.matrices(T)
        n, k = self.n, self.k
        nb, N = n + k, (n + k) * T
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        b_eq = self._beq(T, ep)
        tight = M["ub"].copy()
        tight[np.tile(np.r_[np.zeros(k, bool), np.ones(n, bool)], T)] -= MARGIN
        b = np.concatenate([b_eq, tight, tight])
        cones = [clarabel.ZeroConeT(n * T), clarabel.NonnegativeConeT(2 * N)]
        sol = clarabel.DefaultSolver(M["P"], M["q"], M["A"], b, cones, settings).solve()
        status = str(sol.status).split(".")[-1]
        z = np.asarray(sol.z)
        y = z[:n * T]
        residual = float(max(sol.r_prim, sol.r_dual))
        if status in ("Solved", "AlmostSolved"):
            v = np.asarray(sol.x).reshape(T, nb)
            states = np.vstack([ep.x0[None, :], v[:, k:]])
            achieved, held, worst, acts = replay(self.task, ep, v[:, :k], states, self.gain)
            upper = self.dual_bound(T, ep, y)
            return _Solve(T=T, status=status, feasible=True, certified=held >= T,
                          actions=acts, states=states, y=y,
                          primal=T - (sol.obj_val + T * self.const),
                          dual=T - (sol.obj_val_dual + T * self.const), upper=upper,
                          residual=residual, achieved=achieved, held=held, clip_ratio=worst)
        if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
            # the certificate is of the tightened problem: check it on the exact one
            return _Solve(T=T, status=status, feasible=False, certified=self._farkas(T, ep, y),
                          residual=residual)
        return _Solve(T=T, status=status, feasible=None, certified=False, residual=residual)


# -- the ceiling of an episode --------------------------------------------------------------
def _scene_of(scene: Scene | str) -> tuple[Scene, str]:
    """A Scene and its name from a Scene, a scene name or a rung id."""
    from eelenv.tasks import preset_name, rung_of, scene_of

    if isinstance(scene, Scene):
        return scene, preset_name(scene) or "custom"
    if isinstance(scene, str):
        try:
            name = rung_of(scene).scene
        except ValueError:
            name = scene
        try:
            return scene_of(name), name
        except ValueError:
            raise ValueError(f"scene must be a Scene, a scene name or a ladder id, got "
                             f"{scene!r}") from None
    raise ValueError(f"scene must be a Scene, a scene name or a ladder id, got "
                     f"{type(scene).__name__}")


def why_unsupported(scene: Scene) -> str | None:
    """Why the ceiling is not defined for ``scene`` (None: it is): a reach target,
    admissible termination, the "cost" reward, or a
    clip that could bind on a held step (:func:`clip_bound` ≥ 1: the QP would not be
    the exact problem)."""
    sc = scene
    if sc.dynamics not in _METHODS:
        return f"dynamics={sc.dynamics!r} is not supported by the ceiling"
    if sc.reach_radius > 0:
        return f"a reach target (reach_radius={sc.reach_radius!r}) is not supported"
    if sc.termination != "deviation":
        return (f"termination={sc.termination!r} is not supported by the ceiling "
                "(only 'deviation')")
    if sc.reward != "bounded":
        return f"reward={sc.reward!r} is not supported by the ceiling (only 'bounded')"
    bound = clip_bound(_task_of(sc))
    if not bound < 1.0:
        return (f"the reward's clip can bind on a held step (clip bound {bound:.4g} ≥ 1), "
                "which the ceiling's QP does not model")
    return None


def _check_supported(sc: Scene) -> None:
    why = why_unsupported(sc)
    if why is not None:
        raise ValueError(f"scene: {why}")


_PROBLEMS: dict[Scene, LinearCeiling] = {}
_TASKS: dict[Scene, TaskDynamics] = {}


def _task_of(sc: Scene) -> TaskDynamics:
    """The scene's task, built once per process and scene."""
    t = _TASKS.get(sc)
    if t is None:
        t = _TASKS[sc] = (_PROBLEMS[sc].task if sc in _PROBLEMS else build_task(sc))
    return t


def _problem(sc: Scene) -> LinearCeiling:
    """The scene's problem data, built once per process and scene."""
    p = _PROBLEMS.get(sc)
    if p is None:
        p = _PROBLEMS[sc] = LinearCeiling(_task_of(sc))
    return p


def ceiling(scene: Scene | str, seed: int) -> Ceiling:
    """The hindsight ceiling of the episode ``reset(seed=seed)`` of ``scene`` (a Scene,
    a scene name or a ladder id); see the module docstring for the formulation and
    what is proven.

    Raises ``ValueError`` naming ``scene`` for a scene the ceiling does not support
    (a reach target, admissible termination, the cost reward, or
    one whose clip could bind: :func:`clip_bound` ≥ 1) and naming ``seed`` for a bad
    seed.
    """
    sc, _ = _scene_of(scene)
    _check_supported(sc)
    seed = _check_seed(seed)
    return _METHODS[sc.dynamics](sc, [seed], False)[0]


def _linear_ceiling(sc: Scene, seed: int) -> Ceiling:
    """:func:`ceiling` of a linear scene (checked): bisection for T_max, the loss time's
    bounds, the certificates (module docstring, linear rungs)."""
    t0 = time.perf_counter()
    prob = _problem(sc)  # (supported: checked by the caller, clip bound included)
    ep = episode_flow(prob.task, seed)
    H = sc.horizon
    solves: dict[int, _Solve] = {}

    def run(T: int) -> _Solve:
        if T not in solves:
            solves[T] = prob.solve(T, ep)
        return solves[T]

    notes: list[str] = []
    full = run(H)
    if full.feasible:
        T_max = H
    else:
        lo, hi = 0, H  # held lo steps: feasible (0 trivially); hi: infeasible
        while hi - lo > 1:
            mid = (lo + hi) // 2
            s = run(mid)
            if s.feasible is None:
                raise RuntimeError(f"seed {seed}: the solver failed at T = {mid} ({s.status})")
            if s.feasible:
                lo = mid
            else:
                hi = mid
        T_max = lo
        proof = "certified" if solves[hi].certified else "not certified"
        notes.append(f"{hi} infeasible ({proof})")
    # the loss time: W(T) for T < T_max only where a certified bound (the prefix
    # bounds of the solves' multipliers, and T·r_max) exceeds the best return found
    best = run(T_max) if T_max > 0 else None
    bound = np.arange(T_max) * prob.r_max  # entry T: a bound on W(T), T < T_max
    if best is not None:
        bound = np.minimum(bound, np.r_[0.0, prob.prefix_bounds(T_max, ep, best.y)[:-1]])
        while True:
            open_ = [T for T in range(1, T_max) if T not in solves]
            if not open_:
                break
            T = max(open_, key=lambda j: bound[j])
            if bound[T] <= best.achieved:
                break
            s = run(T)
            if s.feasible and s.y is not None:
                bound[1:T + 1] = np.minimum(bound[1:T + 1], prob.prefix_bounds(T, ep, s.y))
                if s.achieved > best.achieved:
                    best = s
    tried = sorted(T for T, s in solves.items() if s.feasible and T <= T_max)
    if best is None:  # not even the first step can be held
        acts, states = np.zeros((H, prob.k)), ep.x0[None, :]
        ret, held, worst, acts = replay(prob.task, ep, acts)
        upper, primal, dual, residual, status = 0.0, 0.0, 0.0, 0.0, "lost at 0"
        certified = solves[1].certified if 1 in solves else False
    else:
        acts, ret, held, worst = best.actions, best.achieved, best.held, best.clip_ratio
        states = best.states
        # every T ≤ T_max: solved (its own bound) or bounded by the prefix bounds
        upper = max([solves[T].upper for T in tried]
                    + [float(bound[T]) for T in range(1, T_max) if T not in solves])
        primal, dual, residual = best.primal, best.dual, best.residual
        certified = all(solves[T].certified for T in tried) and (
            T_max == H or solves[T_max + 1].certified)
        status = (("held" if T_max == H else f"lost at {T_max}") + f": {best.status}"
                  + "".join(f"; {s}" for s in notes) + f"; {len(tried)} loss time(s) solved")
    gap = upper - ret
    label = "optimal" if certified and gap <= GAP_TOL else "best known"
    return Ceiling(seed=seed, episode_return=float(ret), upper_bound=float(upper),
                   cost_rate=float(cost_rate_of_return(ret, H, sc.reward_clip)),
                   held_steps=int(held), actions=acts, states=states, status=status,
                   primal_objective=float(primal), dual_objective=float(dual),
                   duality_gap=float(gap), label=label, max_clip_ratio=float(worst),
                   clip_bound=float(prob.clip_bound), loss_times=tuple(tried),
                   kkt_residual=float(residual), seconds=time.perf_counter() - t0)


def _linear_ceilings(sc: Scene, seeds: Sequence[int], show: bool,
                     done: Callable[[Ceiling], None] | None = None) -> list[Ceiling]:
    from eelenv.progress import progress

    out = []
    with progress(total=len(seeds), desc=f"ceiling {_scene_of(sc)[1]}", unit="episode",
                  enabled=show) as bar:
        for s in seeds:
            out.append(_linear_ceiling(sc, s))
            if done is not None:
                done(out[-1])
            bar.update(1)
    return out


# -- nonlinear rungs: best known --------------------------------------------------------
#: The held range is tightened by this (rad) in the nonlinear plans (the replay
#: through the env is what counts; a plan lost earlier in the replay is re-solved
#: with :data:`NL_RETRY_MARGIN`).
NL_MARGIN = 1e-6
NL_RETRY_MARGIN = 2e-2
#: Solves a nonlinear episode may spend trying to hold longer than its best start.
EXTEND_TRIES = 3


class _Recorder:
    """A policy wrapper that records, per step and copy, the true state before the
    action and the action the env applies (clipped to the box); the state after the
    last step is left to the caller (row H of ``states``)."""

    def __init__(self, policy: Any, N: int, H: int, n: int, k: int) -> None:
        self.policy = policy
        self.states = np.zeros((N, H + 1, n))
        self.actions = np.zeros((N, H, k))
        self._t = 0
        self._env: Any = None

    def bind_env(self, env: Any) -> None:
        self._env = env
        if hasattr(self.policy, "bind_env"):
            self.policy.bind_env(env)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Array, Any]:
        a, state = self.policy.predict(obs, state, episode_start=episode_start,
                                       deterministic=deterministic)
        t = self._t
        a = np.clip(np.asarray(a, dtype=float).reshape(self.actions.shape[0], -1), -1.0, 1.0)
        self.states[:, t] = self._env.dtheta
        self.actions[:, t] = a
        self._t += 1
        return a, state


def _start_policies(sc: Scene) -> dict[str, Any]:
    """The policies whose episodes start the nonlinear search: passive, the rung's
    expert (its shipped tuned β) and the learned policy shipped for the rung."""
    from eelenv.policies import load_policy, shipped_algo, shipped_policy_path
    from eelenv.tasks import preset_name

    from .controllers import Passive
    from .references import expert_controller, shipped_references, tuned_parameters
    from .scoring import DEFAULT_SEEDS

    task = _task_of(sc)
    refs = shipped_references(sc, list(DEFAULT_SEEDS)[:1])
    tuned = refs["tuned"] if refs is not None else tuned_parameters(sc)[0]
    out: dict[str, Any] = {"passive": Passive(task),
                           "expert": expert_controller(task, tuned["lqr_shape_weight"])}
    name = preset_name(sc)
    if name is not None:
        path = shipped_policy_path(name)
        if path.exists():
            label = f"{shipped_algo(path)} (shipped)"
            try:
                out[label] = load_policy(path, name=label)
            except ImportError as e:
                raise RuntimeError(f"the ceiling of {name!r} starts from its shipped policy "
                                   f"{path.name}, which needs the [rl] extra ({e})") from e
    return out


def _start_episodes(sc: Scene, seeds: Sequence[int]) -> dict[str, dict[str, Array]]:
    """Per start policy: the replayed return, held steps, states and actions of each seed
    (one batched rollout of the env per policy,
    :func:`~eelenv.baselines.scoring.episode_metrics`)."""
    from .scoring import episode_metrics

    task = _task_of(sc)
    N, H = len(seeds), sc.horizon
    out = {}
    for label, pol in _start_policies(sc).items():
        rec = _Recorder(pol, N, H, task.n, task.k)
        r = episode_metrics(rec, sc, seeds)
        held = (r["steps"] - r["failed"]).astype(int)
        out[label] = {"return": np.asarray(r["return"], dtype=float), "held": held,
                      "states": rec.states, "actions": rec.actions}
    return out


def replay_nonlinear(sc: Scene, seed: int, actions: Array, states: Array | None = None,
                     gain: Array | None = None) -> tuple[float, int, float, Array]:
    """:func:`replay` on a nonlinear scene: the env itself (one copy of the vector env,
    ``reset(seed=seed)``) plays ``actions`` (T ≤ H rows, zeros after), tracking the
    planned ``states`` with ``gain`` when given. Returns (return, held steps, max
    c/(C c_ref) over the held steps, actions applied)."""
    from eelenv.envs.vector import GardenEelVectorEnv

    task = _task_of(sc)
    o = task.outcome
    H, k = sc.horizon, task.k
    plan = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)
    applied = np.zeros((H, k))
    scale = o.reward_clip * o.cost_ref
    env = GardenEelVectorEnv(num_envs=1, scene=sc)
    try:
        env.reset(seed=[int(seed)])
        ret, worst = 0.0, 0.0
        for t in range(H):
            a = plan[t] if t < plan.shape[0] else np.zeros(k)
            if states is not None and gain is not None and t < states.shape[0]:
                a = np.clip(a - gain @ (env.dtheta[0] - states[t]), -1.0, 1.0)
            applied[t] = a
            _, r, term, _, info = env.step(a[None, :])
            if term[0]:
                applied[t + 1:] = 0.0
                return ret, t, worst, applied
            ret += float(r[0])
            worst = max(worst, float(info["cost"][0]) / scale)
    finally:
        env.close()
    return ret, H, worst, applied


def _nonlinear_episode(sc: Scene, seed: int, starts: dict[str, dict[str, Any]], nlp: Any,
                       gain: Array, cb: float) -> Ceiling:
    """The "best known" ceiling of one episode from its start episodes ``starts`` (label →
    return, held steps, states, actions): refine the longest hold, then try longer
    holds (module docstring, nonlinear rungs)."""
    t0 = time.perf_counter()
    task = _task_of(sc)
    H, k = sc.horizon, task.k
    ep = episode_flow(task, seed)
    # candidates: (return, held, worst clip ratio, applied actions, states, what, kkt,
    # planned return)
    cands = []
    for label, st in starts.items():
        held = int(st["held"])
        X = st["states"][:held + 1].copy()
        if held >= H:  # the state after the last step (the recorder sees those before)
            p = task.propagator
            X[H] = p.step(X[H - 1:H], st["actions"][H - 1:H] @ task.actuators.T,
                          ep.d[H - 1:H])[0]
        cands.append((float(st["return"]), held, math.nan, st["actions"], X, label,
                      math.nan, math.nan))
    notes: list[str] = []
    solved: list[int] = []

    def attempt(T: int, A: Array, X: Array) -> bool:
        A = np.vstack([A[:T], np.zeros((max(0, T - A.shape[0]), k))])
        X = np.vstack([X[:T + 1], np.repeat(X[-1:], max(0, T + 1 - X.shape[0]), 0)])
        for margin in (NL_MARGIN, NL_RETRY_MARGIN):
            r = nlp.solve(T, ep.x0, ep.d, A, X, margin=margin)
            solved.append(T)
            if not r.success:
                notes.append(f"T={T}: {r.status}")
                return False
            ret, held, worst, applied = replay_nonlinear(sc, seed, r.actions, r.states, gain)
            cands.append((ret, held, worst, applied, r.states, f"NLP T={T}",
                          r.kkt_residual, nlp.planned_return(r)))
            if held >= T:
                notes.append(f"T={T}: {r.status}, held in the replay")
                return True
        notes.append(f"T={T}: {r.status}, lost at {held} in the replay")
        return False

    first = max(cands, key=lambda c: (c[1], c[0]))
    lo = first[1]  # the longest hold found
    if lo > 0:
        attempt(lo, first[3], first[4])
    hi, tries = H + 1, 0  # hi: the shortest hold that failed
    while tries < EXTEND_TRIES and lo < H and hi - lo > 1:
        T = H if hi > H else (lo + hi) // 2
        base = max(cands, key=lambda c: (min(c[1], T), c[0]))
        tries += 1
        if attempt(T, base[3], base[4]):
            lo = T
        else:
            hi = T
    ret, held, worst, acts, states, what, kkt, planned = max(cands, key=lambda c: c[0])
    if math.isnan(worst):  # a start won: its clip ratio from a replay of its actions
        _, _, worst, _ = replay_nonlinear(sc, seed, acts[:max(held, 0) + 1])
    status = (("held" if held >= H else f"lost at {held}")
              + f": best of {', '.join(starts)} and {len(solved)} NLP solve(s): {what}"
              + "".join(f"; {n}" for n in notes))
    return Ceiling(seed=int(seed), episode_return=float(ret), upper_bound=math.nan,
                   cost_rate=float(cost_rate_of_return(ret, H, sc.reward_clip)),
                   held_steps=int(held), actions=acts, states=states, status=status,
                   primal_objective=float(planned), dual_objective=math.nan,
                   duality_gap=math.nan, label="best known", max_clip_ratio=float(worst),
                   clip_bound=float(cb), loss_times=tuple(sorted(set(solved))),
                   kkt_residual=float(kkt), seconds=time.perf_counter() - t0)


def _nonlinear_ceilings(sc: Scene, seeds: Sequence[int], show: bool,
                        done: Callable[[Ceiling], None] | None = None) -> list[Ceiling]:
    """The "best known" ceilings of a nonlinear scene (module docstring, nonlinear
    rungs): the start episodes batched over the seeds, then each episode."""
    from eelenv.progress import progress

    from .model import linear_model
    from .shooting import EpisodeNLP

    task = _task_of(sc)
    t0 = time.perf_counter()
    starts = _start_episodes(sc, seeds)
    per_start = (time.perf_counter() - t0) / len(seeds)
    nlp = EpisodeNLP(task)
    gain = np.array(linear_model(task).lqr.K[:, :task.n])
    cb = clip_bound(task)
    out = []
    with progress(total=len(seeds), desc=f"ceiling {_scene_of(sc)[1]} (best known)",
                  unit="episode", enabled=show) as bar:
        for i, seed in enumerate(seeds):
            mine = {label: {key: v[i] for key, v in st.items()} for label, st in starts.items()}
            c = _nonlinear_episode(sc, seed, mine, nlp, gain, cb)
            out.append(dataclasses.replace(c, seconds=c.seconds + per_start))
            if done is not None:
                done(out[-1])
            bar.update(1)
    return out


#: How each kind of dynamics is solved, for a list of seeds (:func:`_check_supported`
#: refuses the others): the linear rungs certified, the nonlinear ones best known. Each
#: calls ``done`` with every episode's ceiling as soon as it has it (the journal).
_METHODS = {"linear": _linear_ceilings, "nonlinear": _nonlinear_ceilings}


# -- files ----------------------------------------------------------------------------------
def ceiling_key(scene: Scene) -> str:
    """The key of a scene's ceiling file: a hash of every Scene field and :data:`FORMAT`."""
    from eelenv.cache import key_of

    return key_of({"scene": dataclasses.asdict(scene), "format": FORMAT})


def _digest(body: dict[str, Any]) -> str:
    from eelenv.cache import body_digest

    return body_digest(body)


def _summary(records: Sequence[dict[str, Any]], horizon: int) -> dict[str, Any]:
    ret = np.array([r["return"] for r in records])
    return {"episodes": len(records), "mean_return": float(ret.mean()),
            "survival": float(np.mean([r["held_steps"] == horizon for r in records])),
            "mean_cost_rate": float(np.mean([r["cost_rate"] for r in records])),
            "max_duality_gap": _nanmax([r["duality_gap"] for r in records]),
            "optimal": int(sum(r["label"] == "optimal" for r in records)),
            "max_clip_ratio": float(max(r["max_clip_ratio"] for r in records)),
            "seconds_per_episode": float(np.mean([r["seconds"] for r in records]))}


def _nanmax(values: Sequence[float]) -> float:
    """The largest finite entry (NaN when none: the nonlinear rungs have no gap)."""
    v = np.asarray(values, dtype=float)
    return float(v[np.isfinite(v)].max()) if np.isfinite(v).any() else math.nan


def _file_name(name: str) -> str:
    return f"ceiling_{name}.json"


def compute_ceilings(scene: Scene | str, seeds: Sequence[int], *, show: bool = True,
                     done: Callable[[Ceiling], None] | None = None) -> list[Ceiling]:
    """:func:`ceiling` of every seed, with the project's progress bar (the nonlinear
    rungs' start episodes batched over the seeds); ``done`` is called with each
    episode's ceiling as soon as it is computed."""
    sc, _ = _scene_of(scene)
    _check_supported(sc)
    seeds = [_check_seed(s) for s in seeds]
    return _METHODS[sc.dynamics](sc, seeds, show, done)


def write_ceilings(scene: Scene | str, seeds: Sequence[int], out: str | Path, *,
                   show: bool = True) -> Path:
    """Compute the ceilings of ``seeds`` on ``scene`` and write ``ceiling_<scene>.json`` in
    ``out`` (atomically): the scene's fields, its key (:func:`ceiling_key`), the
    per-seed records (:meth:`Ceiling.record`, no actions), a summary and a digest of
    the whole body.

    Each episode's record is journalled as soon as it is computed (``ceiling_<scene>
    .journal.jsonl`` in ``out``, one line a record with the scene's key and its own
    digest), so a run killed part-way resumes with the seeds it lacks (a nonlinear
    rung's episode takes minutes); the journal is removed once the file is written.
    A journal of another scene or format is a ``ValueError`` naming it; a torn last
    line is dropped."""

    from eelenv.io import atomic_write_json
    from eelenv.tasks import rung_of

    sc, name = _scene_of(scene)
    _check_supported(sc)
    seeds = [_check_seed(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    key = ceiling_key(sc)
    journal = Path(out) / (_file_name(name).removesuffix(".json") + ".journal.jsonl")
    have = _read_journal(journal, key)
    todo = [s for s in seeds if s not in have]

    def done(c: Ceiling) -> None:
        rec = c.record()
        line = json.dumps({"key": key, "record": rec, "digest": _digest(rec)},
                          default=float)
        Path(out).mkdir(parents=True, exist_ok=True)
        with open(journal, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        have[c.seed] = json.loads(json.dumps(rec, default=float))

    if todo:
        compute_ceilings(sc, todo, show=show, done=done)
    records = [have[s] for s in seeds]
    task = _task_of(sc)
    try:
        rung = rung_of(name).id
    except ValueError:
        rung = None
    lo, _ = _actuation_extremes(task)
    o = task.outcome
    if sc.dynamics == "linear":
        import clarabel

        solver, margin = f"clarabel {clarabel.__version__}", MARGIN
    else:
        import casadi

        solver, margin = f"ipopt (casadi {casadi.__version__})", NL_MARGIN
    body = {"format": FORMAT, "key": key, "scene_name": name, "rung": rung,
            "scene": dataclasses.asdict(sc), "seeds": seeds,
            "r_max": 1.0 - lo / (o.reward_clip * o.cost_ref),
            "clip_bound": clip_bound(task), "margin": margin, "gap_tol": GAP_TOL,
            "solver": solver, "summary": _summary(records, sc.horizon), "ceilings": records}
    path = Path(out) / _file_name(name)
    atomic_write_json(path, {**body, "digest": _digest(body)})
    journal.unlink(missing_ok=True)
    return path


def _read_journal(path: Path, key: str) -> dict[int, dict[str, Any]]:
    """The records of a ceiling journal by seed (empty without one); see
    :func:`write_ceilings`."""
    if not path.exists():
        return {}
    out: dict[int, dict[str, Any]] = {}
    lines = path.read_text(encoding="utf-8").split("\n")
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
            rec = entry["record"]
            ok = entry["digest"] == _digest(rec)
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            if i >= len(lines) - 2:  # the last line, torn by a kill: computed again
                continue
            raise ValueError(f"{path}: line {i + 1} is damaged (its digest does not match)")
        if entry.get("key") != key:
            raise ValueError(f"{path}: a journal of another scene or format (key "
                             f"{entry.get('key')!r}, this scene's is {key!r})")
        out[int(rec["seed"])] = rec
    return out


def load_ceilings(scene: Scene | str, seeds: Sequence[int] | None = None, *,
                  path: str | Path | None = None, compute_missing: bool = True,
                  show: bool = True) -> dict[int, dict[str, Any]]:
    """The ceiling records of ``seeds`` (default: the file's) of ``scene``, by seed.

    Read from ``path`` (default: the shipped ``eelenv/data/ceiling/ceiling_<scene>.json``);
    a file that fails its digest, or whose key is another scene's or format's, is a
    ``ValueError`` naming the file. Seeds the file lacks (or all, without a file) are
    computed with a progress bar (``compute_missing=False``: ``ValueError`` naming
    them), never skipped.
    """
    sc, name = _scene_of(scene)
    p = Path(path) if path is not None else DATA_DIR / _file_name(name)
    have: dict[int, dict[str, Any]] = {}
    if p.exists():
        try:
            doc = json.loads(p.read_text())
            body = {k: v for k, v in doc.items() if k != "digest"}
            ok = doc.get("digest") == _digest(body)
        except (OSError, ValueError, AttributeError) as e:
            raise ValueError(f"{p}: not a readable ceiling file ({e})") from None
        if not ok:
            raise ValueError(f"{p}: corrupt (its digest does not match its content)")
        if doc.get("key") != ceiling_key(sc):
            raise ValueError(f"{p}: the ceilings of another scene or format (key "
                             f"{doc.get('key')!r}, this scene's is {ceiling_key(sc)!r})")
        have = {int(r["seed"]): r for r in doc["ceilings"]}
    elif path is not None:
        raise ValueError(f"{p}: no such ceiling file")
    if seeds is None and not have:
        raise ValueError(f"seeds: no ceiling file {p} to take them from; name the seeds")
    want = list(have) if seeds is None else [_check_seed(s) for s in seeds]
    missing = [s for s in want if s not in have]
    if missing:
        if not compute_missing:
            raise ValueError(f"seeds {missing[:8]}{'…' if len(missing) > 8 else ''}: no "
                             f"ceiling in {p}")
        for c in compute_ceilings(sc, missing, show=show):
            have[c.seed] = c.record()
    return {s: have[s] for s in want}


def ceiling_costs(scene: Scene, seeds: Sequence[int], *, show: bool = True
                  ) -> tuple[np.ndarray | None, str]:
    """The hindsight ceiling's cost rate per episode of ``seeds`` and a note, for scoring.

    The shipped ceilings (:func:`load_ceilings`), any seed they lack computed with a
    progress bar. ``(None, why)`` where no ceiling is defined (the ceiling's own
    refusal: a reach target, admissible termination, ...) and, for a nonlinear scene,
    where no ceiling file ships for it: its "best known" ceiling takes minutes an
    episode (the start episodes, then Ipopt), which scoring does not start on its own;
    ``python -m eelenv.baselines.ceiling --tasks NAME`` or :func:`load_ceilings` does.
    Never a guess."""
    why = why_unsupported(scene)
    if why is not None:
        return None, f"no hindsight ceiling: {why}"
    sc, name = _scene_of(scene)
    if sc.dynamics != "linear" and not _shipped_matches(sc, name):
        return None, (f"no hindsight ceiling shipped for this nonlinear scene ({name}); "
                      "its best-known ceiling is computed by python -m "
                      "eelenv.baselines.ceiling --tasks NAME")
    recs = load_ceilings(scene, seeds, show=show)
    costs = np.array([recs[int(s)]["cost_rate"] for s in seeds], dtype=float)
    labels = {recs[int(s)]["label"] for s in seeds}
    return costs, ("certified optimal" if labels == {"optimal"}
                   else f"ceiling labels: {sorted(labels)}")


def _shipped_matches(sc: Scene, name: str) -> bool:
    """Whether a ceiling file ships for ``sc`` itself (its key, not only its name)."""
    p = DATA_DIR / _file_name(name)
    if not p.exists():
        return False
    try:
        return json.loads(p.read_text()).get("key") == ceiling_key(sc)
    except (OSError, ValueError, AttributeError):
        return True  # load_ceilings names the damaged file


# -- command line ---------------------------------------------------------------------------
def _parse_seeds(items: Sequence[str]) -> list[int]:
    """``1000000-1000031`` ranges and single seeds."""
    out: list[int] = []
    for item in items:
        for part in item.split(","):
            part = part.strip()
            if not part:
                continue
            try:
                if "-" in part:
                    a, b = (int(x) for x in part.split("-", 1))
                    if b < a:
                        raise ValueError
                    out.extend(range(a, b + 1))
                else:
                    out.append(int(part))
            except ValueError:
                raise ValueError(f"--seeds: {part!r} is not a seed or a range a-b") from None
    if not out:
        raise ValueError("--seeds: no seeds")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eelenv.baselines.ceiling --tasks default weak forward --seeds
    1000000-1000031 --out DIR``: one ``ceiling_<scene>.json`` per task."""
    from eelenv.progress import terminal_text

    from .scoring import DEFAULT_SEEDS

    ap = argparse.ArgumentParser(prog="python -m eelenv.baselines.ceiling",
                                 description=terminal_text(__doc__).split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["default", "weak", "forward", "sparse"],
                    help="scene names or ladder ids (the linear rungs by default; "
                         "gusts and gusts-v1 take minutes an episode)")
    ap.add_argument("--seeds", nargs="+", default=None,
                    help="seeds or ranges a-b (default: the 32 held-out seeds)")
    ap.add_argument("--out", default=str(DATA_DIR), help="output folder")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    args = ap.parse_args(argv)
    seeds = _parse_seeds(args.seeds) if args.seeds else list(DEFAULT_SEEDS)
    for task in args.tasks:
        path = write_ceilings(task, seeds, args.out, show=args.progress)
        s = json.loads(path.read_text())["summary"]
        print(f"{task}: mean return {s['mean_return']:.3f}, survival {s['survival']:.3f}, "
              f"cost rate {s['mean_cost_rate']:.4f}, max gap {s['max_duality_gap']:.2e}, "
              f"optimal {s['optimal']}/{s['episodes']}, "
              f"{s['seconds_per_episode']:.2f} s/episode -> {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
