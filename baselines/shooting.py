"""An episode's plan with its flow known in advance: a multiple-shooting NLP on the env's step.

The hindsight ceiling of a nonlinear rung (:mod:`eelenv.baselines.ceiling`) needs the
best action sequence that holds the posture for T steps of a known episode. Its
problem, written once here::

    min   Σ_{t<T} [2 g·a_t + a_t·H a_t + w_θ (h₀ + x_{t+1}(1))² + w_r |r(x_{t+1}) − r*|²]
          / (C c_ref)
    s.t.  x_{t+1} = F(x_t, a_t, d_t)      (the env's step)
          x_0 = the episode's start,  |a_t| ≤ 1,  |x_{t+1}(σ_i)| ≤ max_deviation − margin,

with F the env's own step (:func:`~eelenv.dynamics.step_model.step_sensitivities`:
the env's x₊ and the forward tangents of the one ETD2RK formula), the states and
actions of every step as variables (multiple shooting: the unstable base makes
single shooting over hundreds of steps ill-conditioned) and the cost read off the
env's read-out (:func:`~eelenv.baselines.expert.cost_terms`), with the reach rung's
distance to the episode's head target r* (r(x) the head position, exact in
nonlinear mode: :func:`~eelenv.baselines.reach.head_expr`). With
``termination="admissible"`` (Switch) the held range is replaced by what ends such an
episode: every node above the seabed, y(σ_i) ≥ margin·σ_i
(:meth:`~eelenv.dynamics.task.TaskDynamics.seabed_clearance`; a self-crossing, the
other half of admissibility, is left to the replay). The reward's clip is left
out: where it binds (a step costing more than C c_ref) the env's reward is larger
than the NLP's, so a plan's return in the env is at least its planned one.

**Solver: Ipopt** through CasADi: the step as CasADi's own expression of the one ETD2RK
formula (:func:`~eelenv.dynamics.step_model.casadi_step`, mapped over the T steps),
the exact Hessian from CasADi's derivatives of that map (the step's MX form: its
matrix products stay matrix operations, an iteration about 4× cheaper than on SX's
scalar expansion, 0.085 against 0.38 s on Gusts-v1 at T = 60), a warm start from a played
episode, and limits on the iterations and the seconds of a solve. (Expanding the
whole problem to one SX graph, 111 s to build at T = 60, and a Gauss–Newton SQP on
the NumPy sensitivities, which did not converge from a cold start, were slower or
less robust.) The problem is not convex: a solution is a local optimum (Ipopt's
final primal and dual infeasibility are reported), and a failure to find a feasible
point proves nothing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.step_model import casadi_step
from eelenv.dynamics.task import TaskDynamics

from .controllers import quiet_stdout
from .model import cost_terms

Array = NDArray[np.float64]

__all__ = ["EpisodeNLP", "NLPResult"]


@dataclass(frozen=True, eq=False)
class NLPResult:
    """One solve of the episode NLP.

    ``success``: Ipopt converged to a (local) optimum; ``status`` its return status;
    ``actions`` (T, k) and ``states`` (T + 1, n) the plan; ``objective`` Σ c_t/(C c_ref)
    without the constant c_M0 + w_θ h₀² terms; ``kkt_residual`` the larger of Ipopt's
    final primal and dual infeasibility; ``iterations``; ``seconds``.
    """

    T: int
    success: bool
    status: str
    actions: Array
    states: Array
    objective: float
    kkt_residual: float
    iterations: int
    seconds: float


class EpisodeNLP:
    """The NLP of :mod:`this module <eelenv.baselines.shooting>` for one task (its step
    function and cost built once; a solver per horizon length T, built on first use)."""

    def __init__(self, task: TaskDynamics, *, max_iter: int = 200,
                 max_seconds: float = 90.0, tol: float = 1e-8) -> None:
        if task.propagator is None and task.step_matrix_T is None:
            raise ValueError("task: neither a ZOH matrix nor a propagator")
        for name, v in (("max_iter", max_iter), ("max_seconds", max_seconds), ("tol", tol)):
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0
                                           and math.isfinite(v)):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.task = task
        self.n, self.k = task.n, task.k
        o = task.outcome
        self.scale = o.reward_clip * o.cost_ref
        self.w, self.h0 = o.angle_weight, o.head0
        self.const = (o.cost_moment0 + self.w * self.h0 ** 2) / self.scale
        self.Ha, self.g, _ = cost_terms(task)
        self.m = task.scene.max_deviation
        # the distance term wherever the task has a target (w_r = 0: a zero term)
        self.reach = task.reach_center is not None
        self.reach_weight = float(task.scene.reach_weight) if self.reach else 0.0
        self.admissible = task.scene.termination == "admissible"
        self._step = casadi_step(task, mx=True)  # MX: ~4x cheaper derivatives than SX
        self._opts = {"print_time": False,
                      "ipopt": {"print_level": 0, "max_iter": int(max_iter),
                                "max_cpu_time": float(max_seconds), "tol": float(tol),
                                "mu_strategy": "adaptive", "sb": "yes"}}
        self._solvers: dict[int, Any] = {}

    def _solver(self, T: int) -> Any:
        """Ipopt on the NLP of horizon T, parameters (x₀, d₀ … d_{T−1}, r* on the reach
        rung)."""
        S = self._solvers.get(T)
        if S is not None:
            return S
        import casadi as ca

        n, k = self.n, self.k
        X = ca.MX.sym("X", n, T + 1)
        U = ca.MX.sym("U", k, T)
        reach = self.reach
        P = ca.MX.sym("P", n + T + (2 if reach else 0))
        dyn = X[:, 1:] - self._step.map(T)(X[:, :-1], U, P[n:n + T].T)
        act = 2.0 * ca.mtimes(ca.DM(self.g).T, U) + ca.sum1(U * ca.mtimes(ca.DM(self.Ha), U))
        head = self.w * (2.0 * self.h0 * X[n - 1, 1:] + X[n - 1, 1:] ** 2)
        stage = act + head
        if reach:
            from .reach import head_expr

            x, r = ca.SX.sym("x", n), ca.SX.sym("r", 2)
            res = head_expr(self.task, x) - r
            dist = ca.Function("reach_cost", [x, r], [ca.dot(res, res)]).map(T)
            stage = stage + self.reach_weight * dist(X[:, 1:], ca.repmat(P[n + T:], 1, T))
        J = ca.sum2(stage) / self.scale
        g = ca.vertcat(X[:, 0] - P[:n], ca.vec(dyn))
        if self.admissible:  # rows after the dynamics: y(σ_i) of x_1 … x_T
            from eelenv.dynamics.step_model import casadi_namespace

            g = ca.vertcat(g, ca.vec(self.task.seabed_clearance(X[:, 1:], 0.0,
                                                                casadi_namespace())))
        prob = {"x": ca.veccat(X, U), "f": J, "g": g, "p": P}
        with quiet_stdout():
            S = ca.nlpsol(f"episode_{T}", "ipopt", prob, self._opts)
        self._solvers[T] = S
        return S

    def planned_return(self, r: NLPResult) -> float:
        """Σ_{t<T} r_t of the plan as the NLP sees it (the clip slack on held steps)."""
        return r.T * (1.0 - self.const) - r.objective

    def solve(self, T: int, x0: Array, d: Array, actions: Array, states: Array, *,
              margin: float = 1e-6, target: Array | None = None) -> NLPResult:
        """The plan holding T steps from ``x0`` under the drag factors ``d`` (≥ T entries),
        warm-started from ``actions`` (≥ T rows, clipped to the box) and ``states``
        (≥ T + 1 rows, clipped to the tightened range); ``target`` is the head target r*
        (required on the reach rung, refused elsewhere)."""
        if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
            raise ValueError(f"T must be a positive integer, got {T!r}")
        T = int(T)
        d = np.asarray(d, dtype=float)
        actions = np.asarray(actions, dtype=float)
        states = np.asarray(states, dtype=float)
        if d.shape[0] < T or actions.shape[0] < T or states.shape[0] < T + 1:
            raise ValueError(f"d, actions and states must cover T = {T} steps (got "
                             f"{d.shape[0]}, {actions.shape[0]}, {states.shape[0]} rows)")
        if not (0.0 <= margin < (1.0 if self.admissible else self.m)):
            raise ValueError(f"margin must be in [0, {'1' if self.admissible else 'max_deviation'})"
                             f", got {margin!r}")
        if (target is None) == self.reach:
            raise ValueError("target: the reach rung's head target r* (shape (2,)) is "
                             + ("required" if target is None else "only for the reach rung"))
        extra = np.zeros(0) if target is None else np.asarray(target, dtype=float).reshape(2)
        n, k = self.n, self.k
        lim = math.inf if self.admissible else self.m - margin
        S = self._solver(T)
        X0 = np.clip(states[:T + 1], -lim, lim)
        X0[0] = x0
        U0 = np.clip(actions[:T], -1.0, 1.0)
        w0 = np.concatenate([X0.ravel(), U0.ravel()])  # column-major (n, T + 1) = rows of X0
        lbx = np.concatenate([np.full((T + 1) * n, -lim), np.full(T * k, -1.0)])
        ubx = -lbx
        lbx[:n], ubx[:n] = -np.inf, np.inf  # x₀ is fixed by its equality row
        lbg, ubg = np.zeros(n * (T + 1)), np.zeros(n * (T + 1))
        if self.admissible:  # y(σ_i) ≥ margin·σ_i
            lbg = np.r_[lbg, np.tile(margin * self.task.sigma[1:], T)]
            ubg = np.r_[ubg, np.full(n * T, np.inf)]
        t0 = time.perf_counter()
        with quiet_stdout():
            sol = S(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=np.r_[x0, d[:T], extra])
        st = S.stats()
        v = np.asarray(sol["x"]).ravel()
        it = st.get("iterations", {})
        res = (max(float(it["inf_pr"][-1]), float(it["inf_du"][-1])) if it.get("inf_pr")
               else math.nan)
        return NLPResult(T=T, success=bool(st.get("success", False)),
                         status=str(st.get("return_status", "unknown")),
                         actions=v[(T + 1) * n:].reshape(T, k),
                         states=v[:(T + 1) * n].reshape(T + 1, n),
                         objective=float(sol["f"]), kkt_residual=res,
                         iterations=int(st.get("iter_count", -1)),
                         seconds=time.perf_counter() - t0)
