"""The Kalman filters of the estimating controllers (LQR, MPC, the experts).

* :func:`kalman_gains` — the time-varying gains and covariances of a linear
  Gaussian model, shared by every copy of a batch (they do not depend on the data).
* :class:`Observer` — δθ from the sensors, the flow read exactly off its entry.
* :class:`FlowObserver` — δθ and the current from noisy sensors and a late flow
  reading, the current's Ornstein–Uhlenbeck law in the filter (Sparse-v1).
* :func:`observer_for` — which of the two a task's sensing needs.
* :func:`unpack_estimator_state` — the state rows every estimating controller keeps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.outcome import drag_factor

from .model import LinearModel

Array = NDArray[np.float64]

__all__ = ["FlowObserver", "Observer", "kalman_gains", "observer_for",
           "unpack_estimator_state"]


def kalman_gains(F: Array, H: Array, W: Array, V: Array, P0: Array, steps: int,
                 H0: Array | None = None) -> tuple[Array, Array]:
    """The time-varying Kalman gains L_t and posterior covariances P_t of x₊ = F x + w
    (cov W), y = H x + v (cov V) from the prior covariance P0, step 0 measured by
    ``H0`` (default ``H``), until the gains converge (at most ``steps``). They do not
    depend on the data, so every copy of a batch shares them. Shapes (T, n, p) and
    (T, n, n). One recursion for :class:`Observer` and :class:`FlowObserver`."""
    n = F.shape[0]
    P = P0
    gains, covs = [], []
    for t in range(steps):
        if t > 0:
            P = F @ P @ F.T + W
        Ht = H if t > 0 or H0 is None else H0
        S = Ht @ P @ Ht.T + V
        L = np.linalg.solve(S, Ht @ P).T  # P Hᵀ S⁻¹
        P = (np.eye(n) - L @ Ht) @ P
        P = 0.5 * (P + P.T)
        gains.append(L)
        covs.append(P)
        if t > 10 and np.abs(gains[-1] - gains[-2]).max() < 1e-12 * (1 + np.abs(L).max()):
            break
    return np.array(gains), np.array(covs)


def _shape_prior(m: LinearModel, xhat: Array, a_prev: Array, d: Array) -> Array:
    """The one-step prediction of δθ from the last estimate, action and d (the
    env's linear step)."""
    return xhat @ m.E.T + a_prev @ m.B.T + np.outer(d, m.g_flow)


class Observer:
    """Time-varying Kalman filter on δθ from the sensors (exact model in linear mode).

    Prior δθ₀ ~ N(0, S0) (the env's reset law); model noise W = w²I covers the
    linearisation of the flow forcing and, in nonlinear mode, the dynamics; the
    float32 sensors get V = v²I. The gains do not depend on the data, so all
    copies of a batch share them.
    """

    def __init__(self, model: LinearModel, *, process: float = 1e-4,
                 measurement: float = 1e-6, steps: int = 400) -> None:
        E, C = model.E, model.C
        n, p = E.shape[0], C.shape[0]
        self.gains, _ = kalman_gains(E, C, process**2 * np.eye(n), measurement**2 * np.eye(p),
                                     model.S0 + 1e-12 * np.eye(n), steps)
        self.model = model

    def update(self, xhat: Array, a_prev: Array, xi_prev: Array, y: Array, t: Array,
               starts: NDArray[np.bool_]) -> Array:
        m = self.model
        prior = _shape_prior(m, xhat, a_prev, drag_factor(xi_prev))  # the last step's d
        prior[starts] = 0.0
        idx = np.minimum(t, len(self.gains) - 1)
        innov = y - prior @ m.C.T
        return prior + np.einsum("bij,bj->bi", self.gains[idx], innov)

    def filter(self, xhat: Array, a_prev: Array, xi_prev: Array, obs: Array, t: Array,
               starts: NDArray[np.bool_]) -> tuple[Array, Array]:
        """(x̂, ξ) of this step from the last (x̂, a, ξ) and the observation rows
        ``obs`` (sensors, then the flow): the flow is read off its entry, exact."""
        p = self.model.C.shape[0]
        xhat = self.update(xhat, a_prev, xi_prev, obs[:, :p], t, starts)
        scale = self.model.flow_scale
        return xhat, (obs[:, p] / scale if scale > 0 else np.zeros(obs.shape[0]))


class FlowObserver:
    """Time-varying Kalman filter on z = (δθ, ξ, ξ₋) for sensing that does not give
    the flow exactly (``flow_sensing="last"`` or ``flow_noise > 0``; docs/ladder.md,
    Sparse-v1).

    ξ is the flow deviation of the coming step and ξ₋ the last step's, with the
    current's law (Ornstein–Uhlenbeck, ξ₊ = ρξ + k z, stationary std A =
    flow_amplitude) in the filter: δθ₊ = E δθ + B a + 2 g_f ξ (d = ξ(2 + ξ)
    linearised for the gains; the prior mean uses E[d] = ξ̂(2 + ξ̂) + P_ξξ). The
    sensors read C δθ, the flow entry ξ·flow_scale (``"next"``) or ξ₋·flow_scale
    (``"last"``; on reset, before any step, nothing), each with the scene's noise σ
    (``sensor_noise``, ``flow_noise``; at least ``measurement``, the float32
    rounding). Prior δθ₀ ~ N(0, S0), ξ₀ ~ N(0, A²). Gains and covariances from
    :func:`kalman_gains`.

    Attributes
    ----------
    gains : ndarray, shape (T, n + 2, p + 1)
        L_t, until they converge (then the last one).
    covariances : ndarray, shape (T, n + 2, n + 2)
        The posterior covariance of z after the update of step t.
    """

    def __init__(self, model: LinearModel, *, process: float = 1e-4,
                 measurement: float = 1e-6, steps: int = 400) -> None:
        task = model.task
        sc = task.scene
        n, p = model.n, model.C.shape[0]
        F = np.zeros((n + 2, n + 2))
        F[:n, :n] = model.E
        F[:n, n] = 2.0 * model.g_flow
        F[n, n] = task.ou_decay
        F[n + 1, n] = 1.0
        lag = sc.flow_sensing == "last"
        H = np.zeros((p + 1, n + 2))
        H[:p, :n] = model.C
        H[p, n + 1 if lag else n] = task.flow_scale
        H0 = None
        if lag:  # the reset's flow entry measures nothing
            H0 = H.copy()
            H0[p] = 0.0
        V = np.diag([max(sc.sensor_noise, measurement)**2] * p
                    + [max(sc.flow_noise, measurement)**2])
        P0 = np.zeros((n + 2, n + 2))
        P0[:n, :n] = model.S0
        P0[n:, n:] = sc.flow_amplitude**2 * np.array([[1.0, task.ou_decay],
                                                      [task.ou_decay, 1.0]])
        P0 += 1e-12 * np.eye(n + 2)
        Wn = np.diag([process**2] * n + [task.ou_kick**2, 0.0])
        self.gains, self.covariances = kalman_gains(F, H, Wn, V, P0, steps, H0)
        self.model, self._H, self._n, self._p = model, H, n, p

    def filter(self, xhat: Array, a_prev: Array, xi_prev: Array, obs: Array, t: Array,
               starts: NDArray[np.bool_]) -> tuple[Array, Array]:
        """(x̂, ξ̂) of this step from the last posterior means (x̂, ξ̂), the last action
        and the observation rows ``obs`` (sensors, then the flow). On reset the flow
        entry's gain is 0 (``H0``), so it measures nothing there."""
        m, n, p = self.model, self._n, self._p
        last = np.minimum(np.maximum(t - 1, 0), len(self.covariances) - 1)
        z = np.empty((obs.shape[0], n + 2))
        # E[d] of the last step: d = ξ(2 + ξ) at the estimate, plus its variance
        z[:, :n] = _shape_prior(m, xhat, a_prev,
                                drag_factor(xi_prev) + self.covariances[last, n, n])
        z[:, n] = m.task.ou_decay * xi_prev
        z[:, n + 1] = xi_prev
        z[starts] = 0.0
        idx = np.minimum(t, len(self.gains) - 1)
        innov = obs[:, :p + 1] - z @ self._H.T
        z += np.einsum("bij,bj->bi", self.gains[idx], innov)
        return z[:, :n], z[:, n]


def observer_for(model: LinearModel, **observer: float) -> Observer | FlowObserver:
    """The Kalman filter for the task's sensing: :class:`Observer` when the flow
    entry is the next step's exact speed (``flow_sensing="next"``, ``flow_noise`` 0),
    its sensors' noise (``sensor_noise``) as the measurement noise, else
    :class:`FlowObserver`, which estimates the flow too."""
    sc = model.task.scene
    if sc.flow_sensing == "next" and sc.flow_noise == 0.0:
        if sc.sensor_noise > 0:
            observer = {**observer, "measurement": max(observer.get("measurement", 1e-6),
                                                        sc.sensor_noise)}
        return Observer(model, **observer)
    return FlowObserver(model, **observer)


def unpack_estimator_state(state: Any, starts: NDArray[np.bool_], N: int, n: int, k: int
                           ) -> tuple[Array, Array, NDArray[np.bool_]]:
    """The estimator state rows [x̂ (n), a (k), ξ, t] of N copies (a fresh start where
    there is none or its shape is off), the step count t of this call and the
    episode starts. One definition for every estimating controller."""
    if state is None or np.shape(state) != (N, n + k + 2):
        state = np.zeros((N, n + k + 2))
        starts = np.ones(N, dtype=bool)
    st = np.array(state, dtype=np.float64)
    t = np.where(starts, 0, st[:, -1] + 1).astype(int)
    return st, t, starts
