"""The expert: receding-horizon optimal control on the env's own model.

Every env step the expert solves, from its estimate x̂ of δθ and the observed flow, ::

    min_U  Σ_{j<H} [ c₀ + 2g·a_j + a_jᵀH a_j + w (h₀ + δθ_{j+1}(1))² + β ∫δθ_{j+1}² ]
           + V(z_H)
    s.t.   δθ_{j+1} = f(δθ_j, a_j, d_j),   |a_j| ≤ 1,

and applies a_0. The stage cost is the env's own cost of the posture after the
step (actuation ∫(M² + εu²) = c₀ + 2g·a + aᵀHa and the head-angle term, read off
the env's read-out matrix), plus the design weight β∫δθ² of the LQR (the held
range, which the reward enforces only by termination). ``f`` is the env's step:
in linear mode its exact ZOH matrix (the problem is a QP), in nonlinear mode its
ETD2RK step (:mod:`eelenv.dynamics.step_model`; the Jacobians of a planned horizon
in one pass, :func:`~eelenv.dynamics.step_model.step_jacobians`). The flow forecast
is the Ornstein–Uhlenbeck conditional mean E[d_j | ξ_0] = 2ρ^j ξ_0 + ρ^{2j} ξ_0² +
a²(1 − ρ^{2j}) (d = ξ(2 + ξ), ρ = e^{−Δt/τ_f}, a the flow amplitude): exact for
the linear mode, whose step is affine in d. V is the LQ relative value function
about the held steady target (z*, a*): V = z̃ᵀP z̃ − 2λᵀz̃ with P the Riccati solution
and λ the target's multiplier, so the horizon cost plus V is the infinite-horizon cost
when no bound binds.

Solution (condensed single shooting, Gauss–Newton SQP, real-time iteration as in
acados): the previous plan shifted by one step warm-starts; the rollout X̄(Ū)
and its sensitivities G = ∂X/∂U (constant in linear mode) give a QP in the H·k
inputs with box bounds only. All copies of a batch are solved at once
unconstrained (one batched linear solve); the QP (CasADi qpOASES, built once per
scene) is solved only for copies whose unconstrained plan breaks a bound. A QP
that fails falls back to the clipped unconstrained plan, counted in
:meth:`Expert.report` and in the comparison row, never silently.

Information: by default what a policy sees, through an estimator (the Kalman
:class:`~eelenv.baselines.observers.Observer` in linear mode, or, where the
sensing does not give the flow exactly (GardenEelSparse-v1), the
:class:`~eelenv.baselines.observers.FlowObserver` that estimates it too; an EKF on
the env's nonlinear step in nonlinear mode); ``estimator="privileged"`` reads the
true state from the env it is bound to (:meth:`Expert.bind_env`, done by
:func:`~eelenv.baselines.scoring.evaluate`) and is labelled "(privileged)".
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.outcome import drag_factor
from eelenv.dynamics.step_model import step_jacobians, step_sensitivities
from eelenv.validation import FieldError, check_finite, check_int

from .controllers import SHAPE_WEIGHTS, Controller, quiet_stdout
from .errors import NotApplicable
from .model import (
    NO_BOUND,
    VIABILITY_PENALTY,
    LinearModel,
    cost_terms,
    linear_model,
    viability_rows,
)
from .observers import FlowObserver, observer_for, unpack_estimator_state

Array = NDArray[np.float64]

__all__ = ["ESTIMATORS", "SHAPE_WEIGHTS", "Expert"]

ESTIMATORS = ("auto", "kalman", "ekf", "privileged")


# -- the expert -------------------------------------------------------------------------
class Expert(Controller):
    """Receding-horizon optimal control on the env's own model (see the module docstring).

    Parameters
    ----------
    horizon : int or None
        H, in env steps (≥ 1). None: 5 in linear mode (with the Riccati terminal
        cost H = 3 … 20 score alike where no bound binds, and where bounds bind or
        the current overwhelms the actuators the shorter certainty-equivalent plan
        did as well or better: it relies less on saturating later), 20 in
        nonlinear mode (H = 5 lost half the default episodes that H = 20 holds);
        ``./eel bench expert``.
    shape_weight : float
        β of the design term β∫δθ² (≥ 0), keyword only and required: the expert
        does not tune itself. The comparison's β is the LQR's weight tuned on the
        training seeds, ``shape_weight=tuned_shape_weight(task)``
        (:func:`~eelenv.baselines.controllers.tuned_shape_weight`).
    estimator : {"auto", "kalman", "ekf", "privileged"}
        "auto": Kalman in linear mode, EKF in nonlinear mode.
    iterations : int or None
        Gauss–Newton (SQP) iterations per env step, each with a line search
        (1: real-time iteration). Linear mode: one is exact. None: 1 in linear
        mode, 4 in nonlinear mode (``./eel bench expert``: fewer lost episodes
        of the nonlinear default scene), 6 on the reach rung.
    viability : float or None
        Off by default (measured: it did not help, docs/expert.md). Growing
        modes of the base (|μ| > 1 in the linear step) are kept within this fraction
        of the largest amplitude saturated actuators can still bring back,
        |ℓ·δθ_j| ≤ viability·Σ|ℓ·B_i|/(|μ| − 1), as a soft constraint (one slack,
        penalised), lest the quadratic cost, whose terminal term assumes unbounded
        actuators, let the mode drift to the edge under weak actuators.
    """

    name = "expert"

    def __init__(self, env_or_task: Any, horizon: int | None = None, *,
                 shape_weight: float, estimator: str = "auto",
                 iterations: int | None = None, viability: float | None = None) -> None:
        super().__init__(env_or_task)
        if horizon is None:
            horizon = 5 if self.task.scene.dynamics == "linear" else 20
        horizon = check_int(horizon, "horizon", lo=1)
        if iterations is None:  # nonlinear default scene, 8 held-out seeds (bench expert):
            # survival 0 / 0.88 / 0.88 / 1.0 at 1 / 2 / 3 / 4 iterations; the reach rung
            # (a saturated plan toward far targets) lost held-out seed 1000012 at 4 and
            # held it at 5, 6 and 8 (docs/ladder-reach.md)
            iterations = (1 if self.task.scene.dynamics == "linear"
                          else 6 if self.task.reach_center is not None else 4)
        iterations = check_int(iterations, "iterations", lo=1)
        if viability is not None:
            viability = check_finite(viability, "viability")
            if not 0 < viability <= 1:
                raise FieldError("viability", f"viability must be None or in (0, 1], got "
                                 f"{viability!r}")
        self.viability = viability
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
        if isinstance(shape_weight, str):  # "tuned" was accepted: name the replacement
            raise FieldError("shape_weight", "shape_weight must be a number ≥ 0 (the expert "
                             "does not tune itself: shape_weight=tuned_shape_weight(task), "
                             f"from eelenv.baselines.controllers), got {shape_weight!r}")
        beta = check_finite(shape_weight, "shape_weight", nonnegative=True)
        t = self.task
        self.linear = t.step_matrix_T is not None
        if estimator == "auto":
            estimator = "kalman" if self.linear else "ekf"
        if estimator == "ekf" and self.linear:
            estimator = "kalman"  # the EKF of a linear model is the Kalman filter
        self.estimator = estimator
        self.horizon, self.iterations, self.shape_weight = int(horizon), int(iterations), beta
        if estimator == "privileged":
            self.name = "expert (privileged)"
        self.model: LinearModel = linear_model(t, shape_weight=beta)
        self.observer = observer_for(self.model)
        if isinstance(self.observer, FlowObserver) and estimator != "kalman":
            raise NotApplicable(f"the {estimator!r} estimator reads the flow off the "
                                f"observation, which this scene's sensing does not give "
                                f"exactly (flow_sensing={t.scene.flow_sensing!r}, "
                                f"flow_noise={t.scene.flow_noise!r}): use 'kalman' "
                                f"(linear dynamics)")
        self._setup_cost()
        self._setup_qp()
        self._env: Any = None
        self._U: Array | None = None  # warm start (N, H·k)
        self._P: Array | None = None  # EKF covariances (N, n, n)
        # reach rung: per-copy static optima toward the targets (x_s (N, n), a_s (N, k))
        self._reach_xs: Array | None = None
        self._reach_as: Array | None = None
        self.stats = {"steps": 0, "decisions": 0, "qp_solves": 0, "unconstrained": 0,
                      "fallbacks": 0, "qp_iterations": 0, "seconds": 0.0}
        if self.reach:
            self.stats.update(static_solves=0, static_failures=0)
        self.static_status = ""
        self.fallback_reason = ""

    # -- set-up ---------------------------------------------------------------------------
    def _setup_cost(self) -> None:
        t, m = self.task, self.model
        n, k, Hh = t.n, self.k, self.horizon
        Ha, g, e = cost_terms(t)
        w = t.scene.angle_weight
        Wq = np.diag(t.weights[1:])
        from .model import STATE_REGULARISATION

        self._Wshape = (self.shape_weight + STATE_REGULARISATION) * Wq
        self._Qx = w * np.outer(e, e) + self._Wshape
        self._qx = w * t.head0 * e
        self._Ha, self._g = Ha, g
        z_star, a_star = m.target
        self._x_star, self._a_star = z_star[:n], a_star
        P = m.lqr.P
        from .model import TARGET_ACTION, TARGET_DEVIATION

        md = t.scene.max_deviation
        self.tracking = bool(np.abs(z_star[:n]).max() >= TARGET_DEVIATION * md * (1 - 1e-6)
                             or np.abs(a_star).max() >= TARGET_ACTION * (1 - 1e-6))
        if self.tracking:
            # The cost's own optimum lies outside the held range (e.g. a passive base):
            # track the held target instead, the stage cost shifted so that (x*, a*) is
            # its stationary point (as LQR and MPC do), and no telescoping term.
            self._qx = -self._Qx @ self._x_star
            self._g = -Ha @ a_star
            lam = np.zeros(n + 1)
        else:
            # λ of the target: its stationarity condition (the telescoping term of V).
            lam = np.linalg.lstsq((np.eye(n + 1) - m.A).T,
                                  -(m.Q @ z_star + m.N @ a_star + m.q), rcond=None)[0]
        self.reach = t.reach_center is not None
        self._w_r = t.scene.reach_weight if self.reach else 0.0
        if self.reach:
            # The reach rung: per-copy terminal targets (the static optimum toward the
            # episode's head target, baselines/reach.py), no telescoping term.
            lam = np.zeros(n + 1)
        self._Pxx, self._Pxxi = P[:n, :n], P[:n, n]
        self._lam_x = lam[:n]
        # forecast of d: E[d_j | ξ₀] = 2ρ^j ξ₀ + ρ^{2j} ξ₀² + a²(1 − ρ^{2j})
        rho = t.ou_decay
        j = np.arange(Hh)
        self._dlin, self._dsq = 2.0 * rho**j, rho ** (2 * j)
        self._dconst = t.scene.flow_amplitude**2 * (1.0 - rho ** (2 * j))
        self._dlin[0], self._dsq[0], self._dconst[0] = 2.0, 1.0, 0.0  # d₀ is known
        self._rhoH = rho**Hh
        # block-diagonal weights of the condensed problem
        Qb = np.zeros((Hh, n, n))
        Qb[:] = 2.0 * self._Qx
        Qb[-1] += 2.0 * self._Pxx
        self._Qb = Qb
        if self.reach:  # the linear head residual's (constant) curvature, about the base
            # (the condensed linear problem; the nonlinear iterations add it at the rollout)
            Jh = t.head_jacobian
            Qb = Qb + 2.0 * self._w_r * (Jh.T @ Jh)[None]
        self._Rb = np.kron(np.eye(Hh), 2.0 * Ha)
        # the condensed linear model (exact in linear mode; the start of the nonlinear
        # mode's iterations, about the base)
        E, B, gf = m.E, m.B, m.g_flow
        G = np.zeros((Hh, n, Hh * k))
        Phi = np.zeros((Hh, n, n))
        Psi = np.zeros((Hh, n, Hh))
        Gp, Fp, Pp = np.zeros((n, Hh * k)), np.eye(n), np.zeros((n, Hh))
        for jj in range(Hh):
            Gp = E @ Gp
            Gp[:, jj * k:(jj + 1) * k] += B
            Fp = E @ Fp
            Pp = E @ Pp
            Pp[:, jj] += gf
            G[jj], Phi[jj], Psi[jj] = Gp, Fp, Pp
        self._G, self._Phi, self._Psi = G, Phi, Psi
        Gr = G.reshape(-1, G.shape[-1])
        Hc = Gr.T @ np.matmul(Qb, G).reshape(-1, G.shape[-1]) + self._Rb
        self._Hc = 0.5 * (Hc + Hc.T)
        self._Hc_inv = np.linalg.inv(self._Hc)

    def _setup_qp(self) -> None:
        import casadi as ca

        self._ell, self._row_limit = viability_rows(self.model, self.viability)
        nv = self.horizon * self.k
        opts = {"printLevel": "none", "print_time": False, "error_on_fail": False,
                "sparse": False}
        nc = 2 * self.horizon * self._ell.shape[0]
        with quiet_stdout():  # qpOASES prints its licence banner when built
            self._qp = ca.conic("expert", "qpoases", {"h": ca.Sparsity.dense(nv, nv),
                                                      "a": ca.Sparsity(0, nv)}, opts)
        if nc:  # with the soft viability rows, one slack s ≥ 0 more. qrqp, not qpOASES:
            # CasADi's qpOASES hot-starts from the previous call, and with these rows that
            # homotopy stopped as "infeasible" at iteration 0 on nearly every call.
            self._qp_v = ca.conic("expert_v", "qrqp",
                                  {"h": ca.Sparsity.dense(nv + 1, nv + 1),
                                   "a": ca.Sparsity.dense(nc, nv + 1)},
                                  {"print_iter": False, "print_header": False,
                                   "print_info": False, "error_on_fail": False,
                                   "print_time": False, "max_iter": 200})

    # -- information ----------------------------------------------------------------------
    def bind_env(self, env: Any) -> None:
        """Give the privileged variant the env whose true state it reads (``env.dtheta``)."""
        self._env = env

    def _estimate(self, obs: Array, state: Any, starts: NDArray[np.bool_]
                  ) -> tuple[Array, Array, Array]:
        n, k = self.task.n, self.k
        N = obs.shape[0]
        st, t, starts = unpack_estimator_state(state, starts, N, n, k)
        xi = self.flow(obs)
        y = obs[:, :self.p]
        if self.estimator == "privileged":
            if self._env is None:
                raise ValueError("the privileged expert reads the true state: call "
                                 "bind_env(env) first (evaluate() does)")
            xhat = np.atleast_2d(np.asarray(self._env.dtheta, dtype=float))
            if xhat.shape != (N, n):
                raise ValueError(f"bound env has state shape {xhat.shape}, expected {(N, n)}")
        elif self.estimator == "kalman":
            xhat, xi = self.observer.filter(st[:, :n], st[:, n:n + k], st[:, n + k], obs, t,
                                            starts)
        else:
            xhat = self._ekf(st[:, :n], st[:, n:n + k], st[:, n + k], y, starts)
        return xhat, xi, np.column_stack([xhat, np.zeros((N, k)), xi, t])

    def _ekf(self, xhat: Array, a_prev: Array, xi_prev: Array, y: Array,
             starts: NDArray[np.bool_]) -> Array:
        """Extended Kalman filter on the env's nonlinear step (noise as the Kalman one's)."""
        m = self.model
        n = m.n
        N = xhat.shape[0]
        if self._P is None or self._P.shape[0] != N:
            self._P = np.broadcast_to(m.S0 + 1e-12 * np.eye(n), (N, n, n)).copy()
        P = self._P
        go = ~starts
        prior = np.zeros((N, n))
        if go.any():
            d = drag_factor(xi_prev[go])
            xn, A, _ = step_sensitivities(self.task, xhat[go], a_prev[go], d)
            prior[go] = xn
            P[go] = np.matmul(np.matmul(A, P[go]), np.swapaxes(A, 1, 2)) + 1e-8 * np.eye(n)
        P[starts] = m.S0 + 1e-12 * np.eye(n)
        C = m.C
        S = np.matmul(np.matmul(C, P), C.T) + 1e-12 * np.eye(C.shape[0])
        PCt = np.matmul(P, C.T)
        L = np.swapaxes(np.linalg.solve(S, np.swapaxes(PCt, 1, 2)), 1, 2)
        innov = y - prior @ C.T
        post = prior + np.einsum("bij,bj->bi", L, innov)
        P[:] = P - np.matmul(L, np.matmul(C, P))
        P[:] = 0.5 * (P + np.swapaxes(P, 1, 2))
        return post

    # -- the optimal-control step -------------------------------------------------------
    def _forecast(self, xi: Array) -> Array:
        """E[d_j | ξ₀] for j < H, shape (N, H)."""
        return (np.outer(xi, self._dlin) + np.outer(xi * xi, self._dsq)
                + self._dconst[None, :])

    def _gradient(self, X: Array, U: Array, G: Array, xi_H: Array,
                  ctx: tuple[Array, ...] | None = None) -> Array:
        """∇J at (X̄, Ū): Gᵀ ∂J/∂X + ∂J/∂U; X (N, H, n), U (N, H·k), G (N|·, H, n, H·k).
        ``ctx``: the reach rung's (targets r*, x_s, a_s) of these copies."""
        dX = 2.0 * (X @ self._Qx + self._qx)
        xs = self._x_star if ctx is None else ctx[1]
        dX[:, -1] += 2.0 * ((X[:, -1] - xs) @ self._Pxx
                            + np.outer(xi_H, self._Pxxi) - self._lam_x)
        if ctx is not None:  # 2 w_r Jᵀρ of the head residual ρ = r(x_j) − r*
            from .reach import head_residual

            rho, J = head_residual(self.task, X, ctx[0])
            dX += 2.0 * self._w_r * np.einsum("bjcn,bjc->bjn", J, rho)
            # the design term β∫(δθ − x_s)² about the copy's static optimum, not the base
            dX -= 2.0 * (ctx[1] @ self._Wshape)[:, None, :]
        if G.ndim == 3:
            gx = np.einsum("bjn,jni->bi", dX, G)
        else:
            gx = np.matmul(dX.reshape(dX.shape[0], 1, -1),
                           G.reshape(G.shape[0], -1, G.shape[-1]))[:, 0]
        Nb = U.shape[0]
        gu = 2.0 * (U.reshape(Nb, self.horizon, self.k) @ self._Ha + self._g).reshape(Nb, -1)
        return gx + gu

    def _rollout(self, x0: Array, U: Array, D: Array, X: Array | None = None
                 ) -> tuple[Array, Array]:
        """Nonlinear rollout and its sensitivities G (N, H, n, H·k): the states by the
        env's step (or ``X``, those of this plan already rolled out), then the Jacobians
        of several steps per pass (stacked (h, N, ·), at most 64 rows: larger stacks
        leave the cache and were slower than step by step)."""
        N, n, k, Hh = x0.shape[0], self.task.n, self.k, self.horizon
        if X is None:
            X = self._plain_rollout(x0, U, D)
        starts = np.empty((Hh, N, n))
        starts[0] = x0
        starts[1:] = X[:, :-1].transpose(1, 0, 2)
        Us = np.ascontiguousarray(U.reshape(N, Hh, k).transpose(1, 0, 2))
        Ds = np.ascontiguousarray(D[:, :Hh].T)
        G = np.zeros((N, Hh, n, Hh * k))
        Gp = np.zeros((N, n, Hh * k))
        per = max(1, 64 // N)
        for j0 in range(0, Hh, per):
            A, B = step_jacobians(self.task, starts[j0:j0 + per], Us[j0:j0 + per],
                                  Ds[j0:j0 + per])
            for j in range(j0, j0 + A.shape[0]):
                Gp = np.matmul(A[j - j0], Gp)
                Gp[:, :, j * k:(j + 1) * k] += B[j - j0]
                G[:, j] = Gp
        return X, G

    def _control(self, x0: Array, xi: Array, starts: NDArray[np.bool_],
                 ctx: tuple[Array, ...] | None = None) -> Array:
        N, k, Hh = x0.shape[0], self.k, self.horizon
        D = self._forecast(xi)
        xi_H = self._rhoH * xi
        if self._U is None or self._U.shape[0] != N:
            self._U = np.zeros((N, Hh * k))
            starts = np.ones(N, dtype=bool)
        U = self._U
        U[starts] = np.tile(self._a_star if ctx is None else ctx[2][starts], Hh)
        if not self.linear and starts.any():
            # a new episode: start the iterations from the plan of the linear model about
            # the base (single shooting from zero action diverges on the unstable base)
            sub = None if ctx is None else tuple(c[starts] for c in ctx)
            U[starts] = self._solve(x0[starts], U[starts], D[starts], xi_H[starts], True, sub)
        U = self._solve(x0, U, D, xi_H, self.linear, ctx)
        self._U = np.concatenate([U[:, k:], U[:, -k:]], axis=1)  # shift: next warm start
        return U[:, :k]

    def _solve(self, x0: Array, U: Array, D: Array, xi_H: Array, linear: bool,
               ctx: tuple[Array, ...] | None = None) -> Array:
        """The plan: one QP on the condensed linear model (``linear``), else
        ``iterations`` Gauss–Newton steps on the env's nonlinear step, each with a
        backtracking line search on the nonlinear cost (RTI without it oscillated)."""
        X = None
        for _ in range(1 if linear else self.iterations):
            if linear:
                X = (np.einsum("jnm,bm->bjn", self._Phi, x0)
                     + np.einsum("jnh,bh->bjn", self._Psi, D)
                     + np.einsum("jni,bi->bjn", self._G, U))
                G = self._G
                grad = self._gradient(X, U, G, xi_H, ctx)
                dU = -grad @ self._Hc_inv  # symmetric
                Hc = None
            else:
                X, G = self._rollout(x0, U, D, X)
                grad = self._gradient(X, U, G, xi_H, ctx)
                Nb = G.shape[0]
                QG = np.matmul(self._Qb[None], G).reshape(Nb, -1, G.shape[-1])
                Hc = np.matmul(np.swapaxes(G.reshape(Nb, -1, G.shape[-1]), 1, 2), QG) + self._Rb
                if ctx is not None:  # Gauss–Newton: 2 w_r (J G)ᵀ(J G), J at the rollout
                    from .reach import head_residual

                    JG = np.einsum("bjcn,bjni->bjci", head_residual(self.task, X, ctx[0])[1], G)
                    Hc += 2.0 * self._w_r * np.einsum("bjci,bjcl->bil", JG, JG)
                dU = -np.linalg.solve(Hc, grad[:, :, None])[:, :, 0]
            Unew = self._bounded(U + dU, U, dU, X, G, grad, Hc)
            if not linear:
                Unew, X = self._line_search(x0, U, Unew, X, D, xi_H, ctx)
            U = Unew
        return U

    def _cost(self, X: Array, U: Array, xi_H: Array,
              ctx: tuple[Array, ...] | None = None) -> Array:
        """The plan's objective per copy (constant c₀ terms left out)."""
        Nb = U.shape[0]
        A = U.reshape(Nb, self.horizon, self.k)
        J = (np.einsum("bjn,nm,bjm->b", X, self._Qx, X) + 2 * (X @ self._qx).sum(axis=1)
             + np.einsum("bjk,kl,bjl->b", A, self._Ha, A) + 2 * (A @ self._g).sum(axis=1))
        if ctx is not None:  # w_r Σ_j |r(x_j) − r*|²
            from .reach import head_residual

            rho = head_residual(self.task, X, ctx[0], jacobian=False)[0]
            J = (J + self._w_r * np.einsum("bjc,bjc->b", rho, rho)
                 - 2.0 * np.einsum("bjn,bn->b", X, ctx[1] @ self._Wshape))
        xt = X[:, -1] - (self._x_star if ctx is None else ctx[1])
        return J + (np.einsum("bn,nm,bm->b", xt, self._Pxx, xt)
                    + 2 * (xt @ self._Pxxi) * xi_H - 2 * X[:, -1] @ self._lam_x)

    def _plain_rollout(self, x0: Array, U: Array, D: Array) -> Array:
        p = self.task.propagator
        assert p is not None
        X = np.zeros((x0.shape[0], self.horizon, self.task.n))
        x, k = x0, self.k
        for j in range(self.horizon):
            x = p.step(x, U[:, j * k:(j + 1) * k] @ self.task.actuators.T, D[:, j])
            X[:, j] = x
        return X

    def _line_search(self, x0: Array, U: Array, Unew: Array, X: Array, D: Array,
                     xi_H: Array, ctx: tuple[Array, ...] | None = None
                     ) -> tuple[Array, Array | None]:
        """The plan after a backtracking search from U toward Unew (each copy's first
        step length that lowers its cost; U itself where none does) and its rollout
        where the next iteration's would give it bit for bit (every copy accepted at the
        full step, rolled out with the whole batch, or kept at U), else None."""
        J0 = self._cost(X, U, xi_H, ctx)
        out, Xout = U.copy(), X.copy()
        todo = np.ones(U.shape[0], dtype=bool)
        for alpha in (1.0, 0.5, 0.25, 0.125):
            Ua = U[todo] + alpha * (Unew[todo] - U[todo])
            sub = None if ctx is None else tuple(c[todo] for c in ctx)
            Xa = self._plain_rollout(x0[todo], Ua, D[todo])
            ok = self._cost(Xa, Ua, xi_H[todo], sub) < J0[todo]
            idx = np.nonzero(todo)[0]
            if alpha < 1.0 and ok.any():
                # rolled out as a part of the batch: a product's rows may round
                # otherwise than in the whole batch's, so the next rollout is redone
                Xout = None
            out[idx[ok]] = Ua[ok]
            if Xout is not None:
                Xout[idx[ok]] = Xa[ok]
            todo[idx[ok]] = False
            if not todo.any():
                break
        self.stats["line_search_rejects"] = self.stats.get("line_search_rejects", 0) + int(
            todo.sum())
        return out, Xout

    def _bounded(self, Unew: Array, U: Array, dU: Array, X: Array, G: Array, grad: Array,
                 Hc: Array | None) -> Array:
        """Where the Newton plan breaks |a| ≤ 1 (or a soft row), the QP instead."""
        bad = np.abs(Unew).max(axis=1) > 1.0
        if self._ell.shape[0]:  # the soft rows along the plan: (N, H, rows)
            if G.ndim == 3:
                Gm = np.einsum("ln,jni->jli", self._ell, G)
                mnew_d = np.einsum("jli,bi->bjl", Gm, dU)
            else:
                Gm = np.einsum("ln,bjni->bjli", self._ell, G)
                mnew_d = np.einsum("bjli,bi->bjl", Gm, dU)
            mbar = np.einsum("ln,bjn->bjl", self._ell, X)
            bad |= (np.abs(mbar + mnew_d) > self._row_limit).any(axis=(1, 2))
        self.stats["unconstrained"] += int((~bad).sum())
        for i in np.nonzero(bad)[0]:
            Hi = self._Hc if Hc is None else 0.5 * (Hc[i] + Hc[i].T)
            if self._ell.shape[0]:
                Mi = (Gm if G.ndim == 3 else Gm[i]).reshape(-1, U.shape[1])
                Unew[i] = U[i] + self._solve_qp(Hi, grad[i], U[i], dU[i], Mi,
                                                mbar[i].reshape(-1))
            else:
                Unew[i] = U[i] + self._solve_qp(Hi, grad[i], U[i], dU[i])
        return Unew

    def _solve_qp(self, Hc: Array, grad: Array, U: Array, dU: Array,
                  M: Array | None = None, mbar: Array | None = None) -> Array:
        """min ½ΔᵀHcΔ + gradᵀΔ, −1 ≤ U + Δ ≤ 1 (qpOASES); falls back visibly.

        With the viability rows (M, m̄: the growing modes' amplitudes along the
        plan, m = m̄ + MΔ): |m| ≤ c + s, s ≥ 0, the slack s charged
        VIABILITY_PENALTY·(s + s²) relative to the Hessian's scale."""
        lo, hi = -1.0 - U, 1.0 - U
        x0 = np.clip(dU, lo, hi)
        self.stats["qp_solves"] += 1
        if M is None:
            with quiet_stdout():
                sol = self._qp(h=Hc, g=grad, lbx=lo, ubx=hi, x0=x0)
            st = self._qp.stats()
        else:
            nv = Hc.shape[0]
            c = np.tile(self._row_limit, self.horizon)
            rho = VIABILITY_PENALTY * float(np.abs(np.diag(Hc)).max())
            Hs = np.zeros((nv + 1, nv + 1))
            Hs[:nv, :nv] = Hc
            Hs[nv, nv] = rho
            gs = np.concatenate([grad, [rho]])
            A = np.block([[M, -np.ones((M.shape[0], 1))], [M, np.ones((M.shape[0], 1))]])
            lba = np.concatenate([np.full(M.shape[0], -NO_BOUND), -c - mbar])
            uba = np.concatenate([c - mbar, np.full(M.shape[0], NO_BOUND)])
            s0 = max(0.0, float(np.abs(mbar + M @ x0).max() - c.min()))
            with quiet_stdout():
                sol = self._qp_v(h=Hs, g=gs, a=A, lba=lba, uba=uba,
                                 lbx=np.concatenate([lo, [0.0]]),
                                 ubx=np.concatenate([hi, [NO_BOUND]]),
                                 x0=np.concatenate([x0, [s0]]))
            st = self._qp_v.stats()
        self.stats["qp_iterations"] += int(st.get("iter_count", 0) or 0)
        out = np.asarray(sol["x"]).ravel()[:U.size]
        if not st.get("success", False) or not np.all(np.isfinite(out)):
            self.stats["fallbacks"] += 1
            self.fallback_reason = f"qpOASES: {st.get('return_status', 'unknown')}"
            return x0
        return np.clip(out, lo, hi)

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        t0 = time.perf_counter()
        xhat, xi, new_state = self._estimate(obs, state, starts)
        ctx = self._reach_context(obs, starts) if self.reach else None
        a = np.clip(self._control(xhat, xi, starts, ctx), -1.0, 1.0)
        n = self.task.n
        new_state[:, n:n + self.k] = a
        self.stats["steps"] += 1
        self.stats["decisions"] += obs.shape[0]
        self.stats["seconds"] += time.perf_counter() - t0
        return a, new_state

    def _reach_context(self, obs: Array, starts: NDArray[np.bool_]) -> tuple[Array, ...]:
        """The reach rung: every copy's target r* (from its observation) and the static
        optimum toward it (x_s, a_s), solved at its episode start. A static solve
        that fails is counted (``static_failures``) and its copy aims at the base."""
        from .reach import observed_targets, static_optimum

        N, n, k = obs.shape[0], self.task.n, self.k
        targets = observed_targets(self.task, obs)
        if self._reach_xs is None or self._reach_xs.shape[0] != N:
            self._reach_xs, self._reach_as = np.zeros((N, n)), np.zeros((N, k))
            starts = np.ones(N, dtype=bool)
        assert self._reach_as is not None
        idx = np.nonzero(starts)[0]
        if idx.size:
            xs, a_s, ok, status = static_optimum(self.task, targets[idx])
            self.stats["static_solves"] += int(idx.size)
            if not ok.all():
                self.stats["static_failures"] += int((~ok).sum())
                self.static_status = status[int(np.nonzero(~ok)[0][0])]
            self._reach_xs[idx] = np.where(ok[:, None], xs, 0.0)
            self._reach_as[idx] = np.where(ok[:, None], a_s, 0.0)
        return targets, self._reach_xs, self._reach_as

    def report(self) -> dict[str, Any]:
        """Counts of the run so far: decisions, QP solves, fallbacks (with the reason)."""
        s = dict(self.stats)
        s["counters"] = sorted(self.stats)  # summed when chunks of episodes are merged
        if self.reach:
            s["static_status"] = self.static_status
        s["fallback_reason"] = self.fallback_reason
        s["horizon"], s["iterations"] = self.horizon, self.iterations
        s["shape_weight"], s["estimator"] = self.shape_weight, self.estimator
        return s
