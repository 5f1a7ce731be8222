"""The hindsight ceiling of a linear rung: convex QPs solved to certified optimality
(the module docstring of :mod:`eelenv.baselines.ceiling`, linear rungs)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from eelenv.dynamics.outcome import SCALAR, cost_rate_of_return
from eelenv.dynamics.task import TaskDynamics
from eelenv.scene import Scene

from .episode import (
    GAP_TOL,
    MARGIN,
    Array,
    Ceiling,
    EpisodeFlow,
    actuation_extremes,
    box_qp_min,
    clip_bound,
    episode_flow,
    scene_and_name,
    task_of,
)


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
        lo, _ = actuation_extremes(task)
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
        from ..model import linear_model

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
        va = box_qp_min(self.Pb[:k, :k], c[:, :k])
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

    def certifies_infeasible(self, T: int, ep: EpisodeFlow, y: Array) -> bool:
        """Whether ``y`` is a Farkas certificate that no v in the exact box satisfies
        the dynamics of ``T`` steps of ``ep``: min over the box of y·(A_eq v − b) > 0
        (for y or −y). Clarabel's infeasibility claim of the tightened problem
        counts only when this holds on the exact one."""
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
            return _Solve(T=T, status=status, feasible=False,
                          certified=self.certifies_infeasible(T, ep, y), residual=residual)
        return _Solve(T=T, status=status, feasible=None, certified=False, residual=residual)


_PROBLEMS: dict[Scene, LinearCeiling] = {}


def problem(sc: Scene) -> LinearCeiling:
    """The scene's problem data, built once per process and scene."""
    p = _PROBLEMS.get(sc)
    if p is None:
        p = _PROBLEMS[sc] = LinearCeiling(task_of(sc))
    return p

def linear_ceiling(sc: Scene, seed: int) -> Ceiling:
    """:func:`ceiling` of a linear scene (checked): bisection for T_max, the loss time's
    bounds, the certificates (module docstring, linear rungs)."""
    t0 = time.perf_counter()
    prob = problem(sc)  # (supported: checked by the caller, clip bound included)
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


def linear_ceilings(sc: Scene, seeds: Sequence[int], show: bool,
                     done: Callable[[Ceiling], None] | None = None) -> list[Ceiling]:
    from eelenv.progress import progress

    out = []
    with progress(total=len(seeds), desc=f"ceiling {scene_and_name(sc)[1]}", unit="episode",
                  enabled=show) as bar:
        for s in seeds:
            out.append(linear_ceiling(sc, s))
            if done is not None:
                done(out[-1])
            bar.update(1)
    return out

