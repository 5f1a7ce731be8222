"""The reach rung's expert: the CasADi optimum toward the episode's head target.

The reach rung (``reach_radius`` > 0, docs/ladder-reach.md) adds w_r |r(1) − r*|²
to the env's cost, r(1) = (∫cos θ, ∫sin θ) the head position and r* the
episode's target, given in the observation. Its expert is two CasADi optima:

1. the **static optimum** toward r* (:func:`static_optimum`): the steady posture of
   the env's own step held by constant actions, least cost among them,

       min_{x, a}  2g·a + aᵀHa + w_θ(h₀ + x_n)² + w_r |r(x) − r*|²
       s.t.        x = f(x, a, d̄),   |a| ≤ 1,

   with f the env's step (:func:`~eelenv.dynamics.step_model.casadi_step`), d̄ = E[d] =
   a_f² the mean flow, r(x) exact in nonlinear mode (Ipopt); with ``hard=True`` the
   head is put on the target exactly, r(x) = r* (the reachability check:
   feasible within |a| ≤ 1 or not);
2. the receding-horizon :class:`~eelenv.baselines.expert.Expert` on the env's step
   with the head residual in its stage cost (Gauss–Newton, the residual's
   Jacobian at the rollout) and its terminal cost about the static optimum.

The baselines on this rung (:func:`reach_servo`): LQR and linear MPC are the LQ
servo a control engineer would build, toward the steady state of the
*linearised* model (about the base) whose *linearised* head position is on the
target (:meth:`~eelenv.baselines.model.LinearModel.steady_for`), with the
linearised head residual in the LQ cost, so not blind to the target.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.step_model import casadi_step
from eelenv.dynamics.task import TaskDynamics

from .errors import NotApplicable
from .model import cost_terms

Array = NDArray[np.float64]

__all__ = ["head_expr", "head_residual", "observed_targets", "static_optimum"]


def _check_reach(task: TaskDynamics) -> None:
    if task.reach_center is None:
        raise NotApplicable("the scene has no head target (reach_radius = 0)")


def head_expr(task: TaskDynamics, x: Any) -> Any:
    """r(1) of δθ ``x`` as a CasADi expression: exact in nonlinear mode, linearised
    about the base in linear mode (the env's :meth:`TaskDynamics.head_position`)."""
    import casadi as ca

    assert task.head_base is not None and task.head_jacobian is not None
    if task.step_matrix_T is not None:
        return ca.DM(task.head_base) + ca.mtimes(ca.DM(task.head_jacobian), x)
    th = ca.DM(task.theta0[1:]) + x
    w = ca.DM(task.weights[1:])
    return ca.vertcat(ca.dot(w, ca.cos(th)), ca.dot(w, ca.sin(th)) + float(task.weights[0]))


class _StaticSolver:
    """The NLP of :func:`static_optimum`, built once per (task, hard)."""

    def __init__(self, task: TaskDynamics, hard: bool) -> None:
        import casadi as ca

        n, k = task.n, task.k
        sc = task.scene
        f = casadi_step(task)
        x = ca.SX.sym("x", n)
        a = ca.SX.sym("a", k)
        rt = ca.SX.sym("r", 2)
        d = sc.flow_amplitude**2  # E[d] = E[ξ(2 + ξ)] = a_f² for the stationary flow
        H, g, e = cost_terms(task)
        head_angle = task.head0 + x[n - 1]
        res = head_expr(task, x) - rt
        J = (2 * ca.dot(ca.DM(g), a) + ca.mtimes([a.T, ca.DM(H), a])
             + sc.angle_weight * head_angle**2)
        cons = [x - f(x, a, d)]
        if hard:
            cons.append(res)
        else:
            J = J + sc.reach_weight * ca.dot(res, res)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": 1e-10, "ipopt.max_iter": 300}
        self.solver = ca.nlpsol("reach_static", "ipopt",
                                {"x": ca.vertcat(x, a), "p": rt, "f": J,
                                 "g": ca.vertcat(*cons)}, opts)
        self.n, self.k, self.ng = n, k, n + (2 if hard else 0)

    def __call__(self, target: Array, guess: Array) -> tuple[Array, bool, str]:
        lbx = np.concatenate([np.full(self.n, -np.inf), -np.ones(self.k)])
        ubx = np.concatenate([np.full(self.n, np.inf), np.ones(self.k)])
        sol = self.solver(x0=guess, p=target, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        st = self.solver.stats()
        return np.asarray(sol["x"]).ravel(), bool(st["success"]), str(st["return_status"])


_SOLVERS: dict[tuple[int, bool], tuple[TaskDynamics, _StaticSolver]] = {}


def static_optimum(task: TaskDynamics, targets: Array, *, hard: bool = False,
                   guess: Array | None = None) -> tuple[Array, Array, NDArray[np.bool_], list[str]]:
    """The steady posture toward each head target (see the module docstring).

    Parameters
    ----------
    task : TaskDynamics
        A reach task (``reach_radius`` > 0).
    targets : ndarray (N, 2)
        Head targets r*.
    hard : bool
        Put the head on the target exactly (r(x) = r*) instead of the soft
        w_r |r(x) − r*|²: feasible within |a| ≤ 1 exactly where the target can be held.
    guess : ndarray (N, n + k), optional
        Starting points [x, a] (default: the base, zero action).

    Returns
    -------
    x, a, ok, status
        δθ (N, n) and actions (N, k) of the optima, Ipopt's success per target and
        its return status (an unsuccessful solve is reported, never hidden).
    """
    _check_reach(task)
    T = np.atleast_2d(np.asarray(targets, dtype=float))
    if T.shape[1:] != (2,) or not np.isfinite(T).all():
        raise ValueError(f"targets must be finite with shape (N, 2), got {T.shape}")
    key = (id(task), bool(hard))
    cached = _SOLVERS.get(key)
    if cached is None or cached[0] is not task:
        cached = _SOLVERS[key] = (task, _StaticSolver(task, hard))
    solver = cached[1]
    n, k = task.n, task.k
    X, A = np.zeros((T.shape[0], n)), np.zeros((T.shape[0], k))
    ok = np.zeros(T.shape[0], dtype=bool)
    status = []
    for i, t in enumerate(T):
        g0 = np.zeros(n + k) if guess is None else np.asarray(guess[i], dtype=float)
        v, ok[i], s = solver(t, g0)
        X[i], A[i] = v[:n], v[n:]
        status.append(s)
    return X, A, ok, status


def observed_targets(task: TaskDynamics, obs: Array) -> Array:
    """The head targets r* = c + R·(target entries) of observations (N, obs_dim)."""
    _check_reach(task)
    assert task.reach_center is not None
    return task.reach_center + task.scene.reach_radius * np.asarray(obs, dtype=float)[:, -2:]


def head_residual(task: TaskDynamics, X: Array, targets: Array, *, jacobian: bool = True
                  ) -> tuple[Array, Array | None]:
    """ρ = r(x) − r* along plans and its Jacobian ∂ρ/∂x.

    ``X`` (N, H, n) shapes δθ, ``targets`` (N, 2). Returns ρ (N, H, 2) and J (N, H, 2, n)
    (None when ``jacobian`` is False): in nonlinear mode the exact head position
    (:meth:`TaskDynamics.head_position`), J = (−w ∘ sin θ, w ∘ cos θ); in linear mode
    r₀(1) + J₀δθ with the constant J₀ = ``task.head_jacobian``.
    """
    rho = task.head_position(X) - np.asarray(targets)[:, None, :]
    if not jacobian:
        return rho, None
    assert task.head_jacobian is not None
    if task.step_matrix_T is not None:
        return rho, np.broadcast_to(task.head_jacobian, X.shape[:2] + (2, task.n))
    th = X + task.theta0[1:]
    w = task.weights[1:]
    return rho, np.stack([-w * np.sin(th), w * np.cos(th)], axis=-2)
