"""The env's own linear model and cost, read off its :class:`TaskDynamics`.

Nothing here re-derives the physics: the matrices are the env's (the exact ZOH
propagator of :mod:`eelenv.dynamics.linear`, the actuator shapes, the sensor
read-out and the actuation cost), arranged for linear-quadratic design.

State z = (δθ on σ_1 … σ_n, ξ) with ξ = v/v₀ − 1 the flow deviation
(Ornstein–Uhlenbeck, observed). One env step, with d = δΛ_D/Λ_D ≈ 2ξ::

    δθ₊ = E δθ + B a + g_f d,        ξ₊ = ρ ξ + noise,
    cost(after the step) = c₀ + 2 g·a + aᵀH a + w (h₀ + δθ₊(1))²,

which in z is z₊ = A z + B_z a and the stage cost
zᵀQz + aᵀRa + 2zᵀN a + 2qᵀz + 2rᵀa + const (the cost is charged on the posture
*after* the step, so it is folded back through the dynamics).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.task import TaskDynamics

from .linalg import LQRGain, dlqr, steady_target

Array = NDArray[np.float64]

__all__ = ["NO_BOUND", "VIABILITY_PENALTY", "LinearModel", "cost_terms", "linear_model",
           "viability_rows"]


@dataclass(frozen=True, eq=False)
class LinearModel:
    """Linear model and quadratic cost of one scene (shapes: n states + 1 flow, k inputs).

    Attributes
    ----------
    E, B, g_flow : (n, n), (n, k), (n,)
        δθ₊ = E δθ + B a + g_flow d.
    A, Bz : (n + 1, n + 1), (n + 1, k)
        The same in z = (δθ, ξ) with d linearised as 2ξ.
    C : (p, n)
        Sensor read-out: obs[:p] = C δθ (obs[p] is the flow).
    Q, R, N, q, r : cost terms in (z, a).
    S0 : (n, n)
        Covariance of the start perturbation δθ (the reset distribution).
    flow_decay, flow_scale : float
        ρ and obs[p] = ξ·flow_scale.
    """

    task: TaskDynamics
    E: Array
    B: Array
    g_flow: Array
    A: Array
    Bz: Array
    C: Array
    Q: Array
    R: Array
    N: Array
    q: Array
    r: Array
    S0: Array
    flow_decay: float
    flow_scale: float
    dt: float

    @property
    def n(self) -> int:
        return self.E.shape[0]

    @property
    def k(self) -> int:
        return self.B.shape[1]

    @cached_property
    def lqr(self) -> LQRGain:
        """The unconstrained LQ optimum on this model (raises ValueError if none)."""
        return dlqr(self.A, self.Bz, self.Q, self.R, self.N)

    @cached_property
    def target(self) -> tuple[Array, Array]:
        """(z*, a*): the best steady state that can be held; u = a* − K(z − z*).

        Bounded to |δθ*| ≤ TARGET_DEVIATION·max_deviation (inside the held range,
        with room for the current's fluctuations) and |a*| ≤ TARGET_ACTION (room
        for feedback inside |a| ≤ 1). Unbounded, the LQ target on a passive base
        drives the head toward θ* far outside the held range: every episode was
        lost at the first step (drag 200, passive base).
        """
        md = self.task.scene.max_deviation
        return steady_target(self.A, self.Bz, self.Q, self.R, self.N, self.q, self.r,
                             x_bound=TARGET_DEVIATION * md, x_rows=self.n,
                             u_bound=TARGET_ACTION)

    def steady_for(self, targets: Array) -> tuple[Array, Array]:
        """The reach rung's LQ servo targets (z*, a*) per head target, shapes (N, n + 1)
        and (N, k): the best steady state of the linearised model for the cost with
        the linearised distance term w_r |r₀(1) + J δθ₊ − r*|², whose affine part
        w_r (r₀(1) − r*)ᵀJ δθ₊ is added to q and r; bounded as :attr:`target`."""
        task = self.task
        if task.reach_center is None:
            raise ValueError("steady_for needs a reach task (reach_radius > 0)")
        n = self.n
        Fx, Bx = self.A[:n, :], self.Bz[:n, :]
        md = task.scene.max_deviation
        T = np.atleast_2d(np.asarray(targets, dtype=float))
        Z, U = np.zeros((T.shape[0], n + 1)), np.zeros((T.shape[0], self.k))
        for i, t in enumerate(T):
            v = task.scene.reach_weight * task.head_jacobian.T @ (task.head_base - t)
            Z[i], U[i] = steady_target(self.A, self.Bz, self.Q, self.R, self.N,
                                       self.q + Fx.T @ v, self.r + Bx.T @ v,
                                       x_bound=TARGET_DEVIATION * md, x_rows=n,
                                       u_bound=TARGET_ACTION)
        return Z, U

    def growth_rate(self, closed_loop: Array) -> float:
        """Continuous-time growth rate log(ρ)/Δt of a discrete closed-loop matrix."""
        rho = float(np.abs(np.linalg.eigvals(closed_loop)).max())
        return float(np.log(max(rho, 1e-300)) / self.dt)


#: Bounds of the steady target (fractions of max_deviation and of the action range).
TARGET_DEVIATION = 0.5
TARGET_ACTION = 0.5

#: Tiny state penalty (per unit δθ², quadrature-weighted) that keeps the Riccati
#: equation well posed when a mode is invisible to the head-angle cost.
STATE_REGULARISATION = 1e-6


def linear_model(task: TaskDynamics, shape_weight: float = 0.0) -> LinearModel:
    """Extract the linear model and cost of ``task`` (linear or nonlinear mode).

    ``shape_weight`` β adds β ∫ δθ₊² dσ to the stage cost: a design weight (not in
    the env's reward) that keeps the shape inside the range where the posture is
    held, which the reward enforces only through termination.
    """
    n, k = task.n, task.k
    sc = task.scene
    # The step's linear model and read-out, named by the task (the linearisation the
    # linear mode steps, in nonlinear mode too).
    ls = task.linear_step()
    E, B, g_flow, C, H, g = ls.E, ls.B, ls.f, ls.C, ls.H, ls.g
    w = sc.angle_weight
    h0 = task.head0
    # z = (δθ, ξ); d ≈ 2ξ.
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = E
    A[:n, n] = 2.0 * g_flow
    A[n, n] = task.ou_decay
    Bz = np.zeros((n + 1, k))
    Bz[:n] = B
    # Cost on the posture after the step: e·δθ₊ = e·(F z + B a), e = tip row.
    eF = A[n - 1, :]  # row of δθ₊(1) in terms of z
    eB = Bz[n - 1, :]
    Q = w * np.outer(eF, eF)
    Rm = H + w * np.outer(eB, eB)
    N = w * np.outer(eF, eB)
    q = w * h0 * eF
    r = g + w * h0 * eB
    # Design weight on the shape after the step (δθ₊ = Fx z + Bx a).
    Wq = np.diag(task.weights[1:])
    Fx, Bx = A[:n, :], Bz[:n, :]
    Q = Q + shape_weight * Fx.T @ Wq @ Fx
    Rm = Rm + shape_weight * Bx.T @ Wq @ Bx
    N = N + shape_weight * Fx.T @ Wq @ Bx
    if task.reach_center is not None:
        # The reach rung: w_r |r(1) − r*|² with the head linearised about the base,
        # r(1) ≈ r₀(1) + J δθ₊; its quadratic part here, its affine part (which
        # depends on the episode's target) in LinearModel.steady_for.
        JJ = sc.reach_weight * task.head_jacobian.T @ task.head_jacobian
        Q = Q + Fx.T @ JJ @ Fx
        Rm = Rm + Bx.T @ JJ @ Bx
        N = N + Fx.T @ JJ @ Bx
    Q[:n, :n] += STATE_REGULARISATION * Wq
    S0 = task.init_shapes.T @ task.init_shapes
    return LinearModel(task=task, E=E, B=B, g_flow=np.asarray(g_flow), A=A, Bz=Bz, C=C,
                       Q=Q, R=0.5 * (Rm + Rm.T), N=N, q=q, r=r, S0=S0,
                       flow_decay=task.ou_decay, flow_scale=task.flow_scale, dt=sc.dt)


def cost_terms(task: TaskDynamics) -> tuple[Array, Array, Array]:
    """(H, g, e) of the env's cost after a step, read off its read-out matrix:
    actuation c₀ + 2g·a + aᵀHa, head angle h₀ + e·δθ₊ (exact in both modes)."""
    n = task.n
    ls = task.linear_step()
    H, g = ls.H, ls.g
    e = np.zeros(n)
    e[n - 1] = 1.0  # δθ₊(1): the last node (the env's head row)
    return 0.5 * (H + H.T), g, e


#: Penalty on the viability slack, relative to the largest diagonal entry of the QP's
#: Hessian (large: the rows act as constraints unless they cannot be met).
VIABILITY_PENALTY = 1e4
#: "No bound" for qpOASES (an IEEE inf in a constraint row made it report infeasible).
NO_BOUND = 1e20


def viability_rows(model: LinearModel, viability: float | None) -> tuple[Array, Array]:
    """The soft state rows |ℓ_r·δθ_j| ≤ c_r (+ one slack) of the expert's QP: left
    eigenvectors ℓ (rows, largest entry 1) of the growing modes of the linear step
    (|μ| > 1, real), c = viability·Σ|ℓ·B_i|/(|μ| − 1), the largest amplitude from which
    saturated actuators can still bring the mode back in still water. None: no rows.
    (The same rows on the shape itself, the held range at every third node, made qrqp
    take seconds a QP at H = 20: not kept.)"""
    E, B = model.E, model.B
    n = E.shape[0]
    rows: list[Array] = []
    limits: list[float] = []
    if viability is not None:
        mu, V = np.linalg.eig(E.T)
        for i in np.nonzero((np.abs(mu) > 1.0) & (np.abs(mu.imag) < 1e-12))[0]:
            ell = np.real(V[:, i])
            ell /= np.abs(ell).max()
            rows.append(ell)
            limits.append(viability * np.abs(ell @ B).sum() / (abs(mu[i].real) - 1.0))
    return np.array(rows).reshape(len(rows), n), np.array(limits)
