"""Baseline controllers for ``GardenEel-v1`` with a stable-baselines3-like ``predict``.

Every controller has ``predict(obs, state=None, episode_start=None,
deterministic=True) -> (action, state)`` and accepts one observation (shape
(obs_dim,)) or a batch (shape (N, obs_dim)), so it runs on the single env and on
the native batched env alike. Estimator state travels in ``state`` (one row per
copy) and is reset where ``episode_start`` is True, as for SB3 recurrent policies.

* :class:`Passive` — δM = 0.
* :class:`Proprioceptive` — δM = g·δκ at the sensors, fitted onto the actuators.
* :class:`LQR` — the unconstrained linear-quadratic optimum on the env's own
  model (u = a* − K(z − z*)), with a Kalman filter from the sensors
  (:mod:`eelenv.baselines.observers`).
* :class:`MPC` — receding horizon on the env's discrete model with the actuator
  bounds, a CasADi (qpOASES) QP warm-started each step; same filter and cost,
  terminal cost from the Riccati solution (so it equals LQR when no bound is hit).
* :class:`QuasiStaticExpert` — the CasADi optimal posture for the current flow
  speed (tabulated over Λ_D once per scene), applied through the actuators. It
  is feed-forward only: it cannot hold a linearly unstable posture.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.cache import cached, key_of
from eelenv.dynamics.outcome import drag_factor
from eelenv.dynamics.task import TaskDynamics, actuator_shapes
from eelenv.validation import check_int

from .errors import NotApplicable
from .model import linear_model
from .observers import observer_for, unpack_estimator_state

Array = NDArray[np.float64]

__all__ = ["SHAPE_WEIGHTS", "Controller", "LQR", "MPC", "NotApplicable", "Passive",
           "Proprioceptive", "QuasiStaticExpert", "tuned_shape_weight"]


def _task_of(env_or_task: Any) -> TaskDynamics:
    if isinstance(env_or_task, TaskDynamics):
        return env_or_task
    for obj in (env_or_task, getattr(env_or_task, "unwrapped", None)):
        task = getattr(obj, "task", None)
        if isinstance(task, TaskDynamics):
            return task
    raise ValueError("expected a GardenEel env (single or batched) or its TaskDynamics, "
                     f"got {type(env_or_task).__name__}")


class Controller:
    """Base class: batching, clipping and the SB3 ``predict`` signature."""

    name = "controller"

    def __init__(self, env_or_task: Any) -> None:
        self.task = _task_of(env_or_task)
        self.k = self.task.k
        # sensor entries, then the flow (then the reach rung's two target entries)
        self.p = self.task.readout_dim - 1

    def predict(self, obs: Array, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Array, Any]:
        o = np.asarray(obs, dtype=np.float64)
        single = o.ndim == 1
        O2 = o[None, :] if single else o
        if O2.shape[1] != self.task.obs_dim:
            raise ValueError(f"obs must have {self.task.obs_dim} entries, got {O2.shape[1]}")
        if not np.all(np.isfinite(O2)):
            raise ValueError("obs must be finite")
        N = O2.shape[0]
        if episode_start is None:
            starts = np.full(N, state is None)
        else:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (N,)).copy()
            if state is None:
                starts[:] = True
        a, new_state = self._act(O2, state, starts)
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return (a[0], new_state) if single else (a, new_state)

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        raise NotImplementedError

    def flow(self, obs: Array) -> Array:
        """ξ = v/v₀ − 1 from the observation's flow entry (after the sensors)."""
        scale = self.task.flow_scale
        return obs[:, self.p] / scale if scale > 0 else np.zeros(obs.shape[0])

    def closed_loop(self) -> Array | None:
        """Discrete closed-loop matrix on δθ for linear controllers (None otherwise)."""
        return None


class Passive(Controller):
    """Zero action: the base moment M₀ held, δM = 0."""

    name = "passive"

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        return np.zeros((obs.shape[0], self.k)), None

    def closed_loop(self) -> Array:
        return linear_model(self.task).E


class Proprioceptive(Controller):
    """δM = g·δκ: the curvature sensed at σ_j, fitted onto the actuators by least squares.

    Parameters
    ----------
    gain : float
        g (δM per unit δκ, moments in units of B_p/l). Tune it with
        :func:`baselines.scoring.tune_gain` on training seeds.
    """

    name = "proprioceptive"

    def __init__(self, env_or_task: Any, gain: float = 1.0) -> None:
        super().__init__(env_or_task)
        if self.task.reach_center is not None:
            raise NotApplicable("the proprioceptive law has no head target in it (reach rung)")
        sc = self.task.scene
        if sc.sense not in ("curvature", "both"):
            raise NotApplicable(f"the proprioceptive law needs curvature sensors; scene.sense is "
                             f"{sc.sense!r}")
        if not math.isfinite(gain):
            raise ValueError(f"gain must be finite, got {gain!r}")
        self.gain = float(gain)
        sens = np.arange(1, sc.sensors + 1) / sc.sensors
        As = sc.actuator_scale * actuator_shapes(sens, self.k, sc.actuator_width)[0]
        start = sc.sensors if sc.sense == "both" else 0
        self._curv = slice(start, start + sc.sensors)
        # obs_curv = δκ / (2 max_dev)  →  a = pinv(As) g δκ.
        self.G = self.gain * np.linalg.pinv(As) * (2.0 * sc.max_deviation)

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        return obs[:, self._curv] @ self.G.T, None

    def closed_loop(self) -> Array:
        m = linear_model(self.task)
        Cc = m.C[self._curv]
        return m.E + m.B @ self.G @ Cc


class _Estimating(Controller):
    """A controller on the Kalman estimate; state rows = [x̂ (n), a (k), ξ, t]."""

    def __init__(self, env_or_task: Any, shape_weight: float = 0.0, **observer: float) -> None:
        super().__init__(env_or_task)
        if not (math.isfinite(shape_weight) and shape_weight >= 0):
            raise ValueError(f"shape_weight must be finite and ≥ 0, got {shape_weight!r}")
        self.shape_weight = float(shape_weight)
        self.model = linear_model(self.task, shape_weight=self.shape_weight)
        self.observer = observer_for(self.model, **observer)

    def _estimate(self, obs: Array, state: Any, starts: NDArray[np.bool_]
                  ) -> tuple[Array, Array, Array]:
        n, k = self.model.n, self.k
        N = obs.shape[0]
        st, t, starts = unpack_estimator_state(state, starts, N, n, k)
        xhat, xi = self.observer.filter(st[:, :n], st[:, n:n + k], st[:, n + k], obs, t,
                                        starts)
        return xhat, xi, np.column_stack([xhat, np.zeros((N, k)), xi, t])

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        xhat, xi, new_state = self._estimate(obs, state, starts)
        a = np.clip(self._control(np.column_stack([xhat, xi])), -1.0, 1.0)
        n = self.model.n
        new_state[:, n:n + self.k] = a
        return a, new_state

    def _control(self, z: Array) -> Array:
        raise NotImplementedError


class LQR(_Estimating):
    """u = a* − K(ẑ − z*): the unconstrained LQ optimum on the env's linear model."""

    name = "lqr"

    def __init__(self, env_or_task: Any, shape_weight: float = 0.0, **observer: float) -> None:
        super().__init__(env_or_task, shape_weight=shape_weight, **observer)
        self.K = self.model.lqr.K
        self.z_star, self.a_star = self.model.target
        # The reach rung: the LQ servo toward each copy's target (set at its episode
        # start from the observed head target, LinearModel.steady_for).
        self.reach = self.task.reach_center is not None
        self._zs: Array | None = None
        self._as: Array | None = None

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        if self.reach:
            N = obs.shape[0]
            if self._zs is None or self._zs.shape[0] != N:
                self._zs = np.tile(self.z_star, (N, 1))
                self._as = np.tile(self.a_star, (N, 1))
                starts = np.ones(N, dtype=bool)
            idx = np.nonzero(starts)[0]
            if idx.size:
                from .reach import observed_targets

                assert self._as is not None
                self._zs[idx], self._as[idx] = self.model.steady_for(
                    observed_targets(self.task, obs[idx]))
        return super()._act(obs, state, starts)

    def _servo_target(self) -> tuple[Array, Array]:
        """(z*, a*): the scene's steady target, or per copy on the reach rung."""
        if self.reach:
            assert self._zs is not None and self._as is not None
            return self._zs, self._as
        return self.z_star, self.a_star

    def _control(self, z: Array) -> Array:
        z_star, a_star = self._servo_target()
        return a_star - (z - z_star) @ self.K.T

    def closed_loop(self) -> Array:
        m = self.model
        return (m.A - m.Bz @ self.K)[: m.n, : m.n]


def _c_fflush() -> None:
    """fflush(NULL): every C stdio stream (the banner sits in stdout's buffer)."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def quiet_stdout():  # noqa: ANN202 - qpOASES prints its licence banner from C
    """Silence C-level stdout (file descriptor 1) inside the block."""
    import sys

    try:
        sys.stdout.flush()
        fd = os.dup(1)
    except OSError:
        yield
        return
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            try:
                sys.stdout.flush()
                _c_fflush()  # C stdio buffers the banner: flush it while fd 1 is null
            except (OSError, ValueError):
                pass
            os.dup2(fd, 1)
            os.close(fd)


class MPC(LQR):
    """Receding-horizon QP on the env's discrete model with |a| ≤ 1 (CasADi, qpOASES).

    Minimises Σ_{j<H} stage(z̃_j, ã_j) + z̃_Hᵀ P z̃_H over ã (shifted by the steady
    target, where the affine cost terms telescope away), condensed to a dense QP
    in the H·k inputs with a constant Hessian; each step only the gradient (the
    current estimate) changes and the previous solution, shifted, warm-starts it.

    Parameters
    ----------
    horizon : int
        H, in env steps. Default 5: with weak actuators (actuators=2,
        actuator_scale=5) H = 20 lost the posture sooner than clipped LQR (cost
        9.19 vs 8.67 on 16 held-out seeds) and H = 2 … 5 matched it (8.70): the
        longer certainty-equivalent plan expects the current to relax to its mean
        and schedules saturated effort later instead of now (docs/expert.md).
    """

    name = "mpc"

    def __init__(self, env_or_task: Any, horizon: int = 5, shape_weight: float = 0.0,
                 **observer: float) -> None:
        super().__init__(env_or_task, shape_weight=shape_weight, **observer)
        horizon = check_int(horizon, "horizon", lo=1, exact=True)
        import casadi as ca

        m = self.model
        A, B, Q, R, N, P = m.A, m.Bz, m.Q, m.R, m.N, m.lqr.P
        nz, k, H = A.shape[0], self.k, horizon
        # z̃_j = Φ_j z̃_0 + Σ_{i<j} Γ_{j,i} ã_i
        Phi = [np.eye(nz)]
        for _ in range(H):
            Phi.append(A @ Phi[-1])
        Gam = np.zeros((H + 1, nz, H * k))
        for j in range(1, H + 1):
            for i in range(j):
                Gam[j, :, i * k:(i + 1) * k] = Phi[j - 1 - i] @ B
        Hs = np.zeros((H * k, H * k))
        F = np.zeros((H * k, nz))
        for j in range(H):
            Sj = np.zeros((k, H * k))
            Sj[:, j * k:(j + 1) * k] = np.eye(k)
            G = Gam[j]
            Hs += G.T @ Q @ G + Sj.T @ R @ Sj + G.T @ N @ Sj + Sj.T @ N.T @ G
            F += G.T @ Q @ Phi[j] + Sj.T @ N.T @ Phi[j]
        Hs += Gam[H].T @ P @ Gam[H]
        F += Gam[H].T @ P @ Phi[H]
        self._H = 0.5 * (Hs + Hs.T) * 2.0  # ½UᵀHU convention of the QP
        self._F = 2.0 * F
        self.horizon = H
        lo = -1.0 - np.tile(self.a_star, H)
        hi = 1.0 - np.tile(self.a_star, H)
        self._lo, self._hi = lo, hi
        opts = {"printLevel": "none", "print_time": False, "error_on_fail": False}
        with quiet_stdout():  # the banner is printed when the QP is built
            self._qp = ca.conic("mpc", "qpoases", {"h": ca.DM(self._H).sparsity(),
                                                    "a": ca.Sparsity(0, H * k)}, opts)
        self._Hinv = np.linalg.inv(self._H)  # symmetric
        self._warm: dict[int, Array] = {}
        self.failures = 0
        self.qp_solves = 0
        self.unconstrained = 0

    def _control(self, z: Array) -> Array:
        z_star, a_star = self._servo_target()
        zt = z - z_star
        a_star = np.broadcast_to(a_star, (z.shape[0], self.k))
        out = np.empty((z.shape[0], self.k))
        k = self.k
        G = zt @ self._F.T
        U = -G @ self._Hinv  # unconstrained optima (the QP's answer when feasible)
        for i in range(z.shape[0]):
            g = G[i]
            if self.reach:  # the bounds about this copy's own target
                lo, hi = -1.0 - np.tile(a_star[i], self.horizon), 1.0 - np.tile(a_star[i],
                                                                                self.horizon)
            else:
                lo, hi = self._lo, self._hi
            if np.all(U[i] >= lo) and np.all(U[i] <= hi):
                self._warm[i] = np.concatenate([U[i, k:], U[i, -k:]])
                out[i] = a_star[i] + U[i, :k]
                self.unconstrained += 1
                continue
            x0 = self._warm.get(i)
            if x0 is None:
                x0 = np.clip(U[i], lo, hi)
            self.qp_solves += 1
            with quiet_stdout():
                sol = self._qp(h=self._H, g=g, lbx=lo, ubx=hi, x0=x0)
            u = np.asarray(sol["x"]).ravel()
            if not np.all(np.isfinite(u)):
                self.failures += 1
                u = np.clip(U[i], lo, hi)
            self._warm[i] = np.concatenate([u[k:], u[-k:]])  # shift by one step
            out[i] = a_star[i] + u[:k]
        return out

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        for i in np.nonzero(starts)[0]:
            self._warm.pop(int(i), None)
        return super()._act(obs, state, starts)


class QuasiStaticExpert(Controller):
    """The optimal posture for the current flow speed, through the actuators.

    Tabulates the CasADi optimum (same α, θ*, bounds and branch as the scene's
    base) at Λ_D(1 + d) for d on a grid covering ±4 standard deviations of the
    flow, projects M_opt − M₀ onto the actuators in the actuation-cost metric
    (H a = ∫ b δM + ε b'' δu) and interpolates in d. The table is cached on disk
    (atomically) by scene.
    """

    name = "expert-static"

    def __init__(self, env_or_task: Any, points: int = 9) -> None:
        super().__init__(env_or_task)
        if self.task.reach_center is not None:
            raise NotApplicable("the quasi-static table holds the base posture, blind to the "
                                "head target (reach rung)")
        self.d_grid, self.table = self._table(points)

    def _table(self, points: int) -> tuple[Array, Array]:
        sc = self.task.scene
        if sc.base != "optimal":
            raise NotApplicable(f"the quasi-static expert needs an optimal base (scene.base="
                                f"{sc.base!r})")
        amp = max(sc.flow_amplitude, 1e-3)
        # d = ξ(2 + ξ) over ξ ∈ ±4 standard deviations: d ≥ −1 (v = 0), increasing
        lo_xi, hi_xi = -4 * amp, 4 * amp
        d_lo = -1.0 if lo_xi <= -1.0 else drag_factor(lo_xi)
        d_grid = np.linspace(d_lo, drag_factor(hi_xi), points)
        key = key_of({"base": sc.base_key(), "d": d_grid.tolist(), "k": self.k,
                      "w": sc.actuator_width, "s": sc.actuator_scale, "format": 2})

        def decode(z: dict[str, Array]) -> tuple[Array, Array, str]:
            table, valid = np.array(z["table"], dtype=float), np.array(z["valid"], dtype=bool)
            if table.shape != (points, self.k) or valid.shape != (points,) or not (
                    np.isfinite(table).all()):
                raise ValueError(f"shapes {table.shape}, {valid.shape} or non-finite values")
            return table, valid, str(z["note"])

        table, self.valid, self.note = cached(
            "expert-static", key, lambda: self._solve_table(d_grid), decode=decode,
            encode=lambda v: {"table": v[0], "valid": v[1], "note": np.array(v[2])},
            what="quasi-static expert table")
        return d_grid, table

    def report(self) -> dict[str, Any]:
        """Where the table is clamped (the branch ends inside the flow range)."""
        return {"table_note": self.note} if self.note else {}

    def _solve_table(self, d_grid: Sequence[float]) -> tuple[Array, NDArray[np.bool_], str]:
        """Rows of the table; where the branch ends inside the grid (a solve fails or
        leaves the base's branch) the last row on the branch is held, and the returned
        note says where and with the solver's message."""
        from eelenv.posture import spectral
        from eelenv.posture.control import optimal

        t, sc = self.task, self.task.scene
        base = t.base
        m = base.sigma.shape[0] - 1
        wf = spectral.quadrature_weights(m)
        bf, bf2 = actuator_shapes(base.sigma, self.k, sc.actuator_width)
        bf, bf2 = sc.actuator_scale * bf, sc.actuator_scale * bf2
        Hm = bf.T @ (wf[:, None] * bf) + sc.eps * bf2.T @ (wf[:, None] * bf2)
        kw = dict(target_angle=sc.target_angle, alpha=sc.alpha, eps=sc.eps,
                  curvature_bound=sc.curvature_bound, moment_bound=sc.moment_bound,
                  control_bound=sc.control_bound)
        ref = optimal(sc.drag, sc.buoyancy, guess=sc.branch, **kw)
        if not ref.success or ref.branch != sc.branch:
            raise RuntimeError(f"optimal base solve failed on the {sc.branch} branch: "
                               f"{ref.message}")
        # Two warm-started sweeps out from d = 0 keep the table on the base's branch.
        d_arr = np.asarray(d_grid, dtype=float)
        rows: dict[int, Array] = {}
        notes: list[str] = []
        held: set[int] = set()
        up = [int(i) for i in np.argsort(d_arr) if d_arr[i] >= 0]
        down = [int(i) for i in np.argsort(-d_arr) if d_arr[i] < 0]
        zero = np.zeros(self.k)
        for sweep in (up, down):
            prev, last = ref, zero
            for pos, i in enumerate(sweep):
                p = optimal(sc.drag * (1 + d_arr[i]), sc.buoyancy, guess=prev, **kw)
                if not p.success or p.branch != sc.branch:
                    notes.append(f"the {sc.branch} branch ends before d = {d_arr[i]:.3g} "
                                 f"(solve: {p.message}; branch {p.branch}): table held at "
                                 f"the last point on it")
                    for j in sweep[pos:]:
                        rows[j] = last
                        held.add(j)
                    break
                prev = p
                smp = p.at(base.sigma)
                dM = smp.moment - base.moment
                du = np.interp(base.sigma, p.sigma, p.control) - base.control
                last = np.linalg.solve(Hm, bf.T @ (wf * dM) + sc.eps * bf2.T @ (wf * du))
                rows[i] = last
        valid = np.array([i not in held for i in range(d_arr.size)])
        return np.array([rows[i] for i in range(d_arr.size)]), valid, "; ".join(notes)

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        xi = self.flow(obs)
        d = drag_factor(xi)
        return np.column_stack([np.interp(d, self.d_grid, self.table[:, j])
                                for j in range(self.k)]), None


#: Shape weights the comparison tunes on training seeds (the expert and MPC take the LQR's).
SHAPE_WEIGHTS = (1e2, 3e2, 1e3, 3e3, 1e4)


def tuned_shape_weight(task: TaskDynamics, seeds: Sequence[int] | None = None) -> float:
    """The LQR shape weight with the lowest cost on training seeds (the comparison's rule)."""
    from .controllers import LQR
    from .rollout import TRAIN_SEEDS, tune

    w, _ = tune(lambda v: LQR(task, shape_weight=v), SHAPE_WEIGHTS, task.scene,
                seeds=TRAIN_SEEDS if seeds is None else seeds)
    return w
