"""Everything fixed for a scene, built once: the step as array operations.

The input of a step is ``W = [δθ (n), a (k), d (1), f (1)]``: the shape deviation
on σ_1 … σ_n, the action, d = δΛ_D/Λ_D held over the step and the flow
observation after the step. The canonical output ``Y = W @ step_matrix_T`` stacks::

    [δθ₊ (n) | −δθ₊ (n) | observation (n_obs) | H a (k) | g·a (1) | s·δθ₊ (1)]

so the deviation max|δθ₊| is one ``max``, the observation one slice, and the
actuation cost ∫(M² + εu²) = c_M0 + 2 g·a + a·(H a) one dot. In linear mode the
whole map W ↦ Y is one matrix (the exact ZOH propagator composed with the
read-out): a step is one matrix product. In nonlinear mode the ETD2RK step gives
δθ₊ and the read-out matrix gives the rest. The envs use these rows rearranged
(:class:`StepLayout`: ``single_layout`` for one copy, ``batch_layout`` by
columns for a batch) so that every read of a step is a contiguous view; the
baselines read the canonical matrices.

Never imports gymnasium.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral
from ..scene import MAX_SUBSTEPS, BasePosture, Scene
from . import noise
from .admissibility import Admissibility
from .layout import LinearStep, StepLayout, readout
from .linear_cache import cached_linear_propagator
from .nonlinear import (
    NonlinearPropagator,
    auto_substeps,
    compiled_kernels,
    nonlinear_propagator,
)
from .outcome import StepOutcome
from .step_model import NUMPY

__all__ = ["CHUNK", "OBS_BOUND", "REACH_DOMAIN", "SENSING_DOMAIN", "LinearStep", "StepLayout",
           "TaskDynamics",
           "actuator_shapes", "build_task"]

Array = NDArray[np.float64]

#: The single env draws an episode's first CHUNK flow normals with its start, then
#: chunks that double up to 1024 steps (the batched env draws one a step).
CHUNK = 32
#: Observations are clipped to [−OBS_BOUND, OBS_BOUND].
OBS_BOUND = 10.0
#: Noise domain of the reach rung's head targets (domain 0: start and flow).
REACH_DOMAIN = 1
#: Noise domain of the sensor and flow measurement noise (``sensor_noise``,
#: ``flow_noise``): entries t·p … t·p + p − 1 of the stream (key, episode, 2) are
#: the noise of the observation after t steps (t = 0: the reset's), p = readout_dim.
SENSING_DOMAIN = 2
#: Least height of the reach rung's target disc above the seabed, c_y − R.
REACH_SEABED_MARGIN = 0.05

def actuator_shapes(sigma: Array, count: int, width: float) -> tuple[Array, Array]:
    """Gaussian bumps b_i(σ) centred at (i + ½)/count and their second derivatives.

    Returns (b, b''), each of shape (len(σ), count).
    """
    c = (np.arange(count) + 0.5) / count
    z = (np.asarray(sigma)[:, None] - c[None, :]) / width
    b = np.exp(-0.5 * z * z)
    return b, b * (z * z - 1.0) / width**2


@dataclass(frozen=True, eq=False)
class TaskDynamics:
    """The fixed matrices and constants of a scene (see the module docstring).

    Attributes
    ----------
    scene : Scene
    n, k, obs_dim : int
        Resolution, number of actuators, observation size (with the reach rung's
        two target entries, when it has them).
    sigma : ndarray, shape (n + 1,)
        Chebyshev nodes.
    theta0, moment0, control0 : ndarray, shape (n + 1,)
        Base posture on the nodes.
    actuators : ndarray, shape (n + 1, k)
        δM on the nodes per unit action (scale included).
    step_matrix_T : ndarray, shape (n + k + 2, rows) or None
        Linear mode: Y = W @ step_matrix_T.
    readout_T : ndarray, shape (n + k + 2, rows)
        Y = [δθ₊, a, d, f] @ readout_T (nonlinear mode).
    propagator : NonlinearPropagator or None
    cost_moment0 : float
        ∫(M₀² + εu₀²) of the base.
    cost_ref : float
        Normalisation of the reward: the base posture's cost rate (at least 1).
    head0 : float
        θ₀(1) − θ*.
    init_shapes : ndarray, shape (init_modes, n)
        Start perturbation shapes on σ_1 … σ_n (already weighted and scaled).
    weights : ndarray, shape (n + 1,)
        Clenshaw–Curtis weights.
    ou_decay, ou_kick, flow_scale : float
        ξ₊ = ou_decay·ξ + ou_kick·z, and the flow observation ξ·flow_scale.
    outcome : StepOutcome
        Cost parts, reward and termination of a step from its read-out (the one
        definition both envs call).
    readout_dim : int
        Observation entries the read-out rows make (sensors and flow; obs_dim
        without the target entries).
    head_base : ndarray, shape (2,)
        r₀(1) = (∫cos θ₀, ∫sin θ₀), the base posture's head position.
    head_jacobian : ndarray, shape (2, n)
        ∂r(1)/∂δθ at the base: (−w ∘ sin θ₀, w ∘ cos θ₀) on σ_1 … σ_n.
    reach_center : ndarray, shape (2,) or None
        Centre c of the reach rung's target disc (None without a target).
    sensing_sigma : ndarray, shape (readout_dim,) or None
        σ of the measurement noise of each read-out entry (``sensor_noise`` on the
        sensors, ``flow_noise`` on the flow), None when both are 0.
    flow_lagged : bool
        ``flow_sensing == "last"``: the flow entry reports the step just taken.
    """

    scene: Scene
    base: BasePosture
    n: int
    k: int
    obs_dim: int
    sigma: Array
    theta0: Array
    moment0: Array
    control0: Array
    actuators: Array
    step_matrix_T: Array | None
    readout_T: Array
    propagator: NonlinearPropagator | None
    cost_moment0: float
    cost_ref: float
    head0: float
    drag0: float
    init_shapes: Array
    weights: Array
    ou_decay: float
    ou_kick: float
    flow_scale: float
    outcome: StepOutcome
    readout_dim: int = -1
    head_base: Array | None = None
    head_jacobian: Array | None = None
    reach_center: Array | None = None
    sensing_sigma: Array | None = None
    flow_lagged: bool = False

    # -- layout of W and Y ----------------------------------------------------------
    @property
    def w_size(self) -> int:
        return self.n + self.k + 2

    @property
    def obs_slice(self) -> slice:
        return slice(2 * self.n, 2 * self.n + self.readout_dim)

    @property
    def ha_slice(self) -> slice:
        s = 2 * self.n + self.readout_dim
        return slice(s, s + self.k)

    @property
    def ga_index(self) -> int:
        return 2 * self.n + self.readout_dim + self.k

    @property
    def drag_index(self) -> int:
        return self.ga_index + 1

    # -- stepping (the envs step the layouts below; see the module docstring) -------
    @cached_property
    def moment_integral(self) -> Array:
        """∫₀^σ δM per unit action on the nodes, shape (n + 1, k) (nonlinear mode)."""
        assert self.propagator is not None
        return np.ascontiguousarray(self.propagator.Q @ self.actuators)

    def drag_force(self, Y: Array, d: Array | float) -> Array | float:
        """Λ_D(t) ∫₀¹ sin²θ dσ of the posture after the step: ``Y`` by rows in the
        canonical layout (``W @ step_matrix_T``); in nonlinear mode only its first n
        entries are read, so δθ₊ itself will do.

        Linear mode: linearised in δθ (consistent with the linear dynamics);
        nonlinear mode: exact.
        """
        if self.step_matrix_T is not None:
            return self.linear_drag(d, Y[..., self.drag_index])
        drag = self.scene.drag * (1.0 + d)
        # Σ wᵢ sin²θᵢ as |√w ∘ sin θ|² (the weights are positive); θ(0) = π/2.
        s = np.add(Y[..., :self.n], self._theta0_inner)
        np.sin(s, out=s)
        s *= self._sqrt_weights
        sums = np.dot(s, s) if s.ndim == 1 else np.einsum("...i,...i->...", s, s)
        return drag * (sums + self.weights[0])

    def shape_measures(self, x: Array, d: float) -> tuple[float, tuple[float, float], float]:
        """What a nonlinear step reads off one shape δθ₊ ``x`` (n,): the drag force
        (:meth:`drag_force`), the head position (:meth:`head_position`, as two floats)
        and, with ``termination="admissible"``, the inadmissibility
        (:meth:`inadmissibility`; else 0.0). One compiled call with the numba backend,
        these three methods otherwise (the definitions; tests/dynamics/test_kernels.py)."""
        if self._use_kernels:
            out = self._measures_out
            compiled_kernels().measures(x, *self._measures_args, out)
            drag_sum, hx, hy, m = out.tolist()
            return self.scene.drag * (1.0 + d) * drag_sum, (hx, hy), m
        admissible = self.scene.termination == "admissible"
        m = float(self.inadmissibility(x[None, :])[0]) if admissible else 0.0
        hx, hy = self.head_position(x).tolist()
        return float(self.drag_force(x, d)), (hx, hy), m

    def column_step(self) -> Callable[[Array, Array, Array, Array, float],
                                      tuple[float, tuple[float, float], float]] | None:
        """One column's nonlinear step (the propagator's
        :meth:`~eelenv.dynamics.nonlinear.NonlinearPropagator.column_step`) and
        :meth:`shape_measures` of its δθ₊ in one compiled call: ``f(x, QdM, dv, out, d)``
        writes δθ₊ into ``out`` and returns shape_measures' triple for flow factor ``d``
        (``dv``: the same as a 1-entry array), bit for bit the two calls' results. None
        where the step is not one compiled call (no error control, or NumPy)."""
        P = self.propagator
        fused = P.column_step(self._measures_args) if P is not None else None
        if fused is None:
            return None
        drag = self.scene.drag

        def step(x: Array, QdM: Array, dv: Array, out: Array,
                 d: float) -> tuple[float, tuple[float, float], float]:
            drag_sum, hx, hy, m = fused(x, QdM, dv, out)
            return drag * (1.0 + d) * drag_sum, (hx, hy), m

        return step

    @cached_property
    def _measures_args(self) -> tuple[Any, ...]:
        """The fixed arguments of the compiled :meth:`shape_measures`."""
        adm = self.admissibility
        Qs, q0 = adm.position_rows
        return (self._theta0_inner, self._inner_weights, float(self.weights[0]), Qs, q0,
                self.scene.termination == "admissible", adm.base_is_wide)

    @cached_property
    def _measures_out(self) -> Array:
        return np.empty(4)

    def linear_drag(self, d: Array | float, lin: Array | float) -> Array | float:
        """Λ_D(1 + d)(∫sin²θ₀ + s·δθ₊): the drag force linearised in δθ (linear mode),
        from the read-out row ``lin`` = s·δθ₊ (s = w ∘ sin 2θ₀)."""
        return self.scene.drag * (1.0 + d) * (self.drag0 + lin)

    @cached_property
    def _theta0_inner(self) -> Array:
        return np.ascontiguousarray(self.theta0[1:])

    @cached_property
    def _sqrt_weights(self) -> Array:
        return np.sqrt(self.weights[1:])

    @cached_property
    def single_layout(self) -> StepLayout:
        """One copy's step: −δθ and δθ rows (one argmax gives max|δθ|), obs and −obs
        rows (one argmax says whether to clip); see :class:`StepLayout`."""
        return self._layout(neg_state=True, obs_blocks=2, head_row=True)

    @cached_property
    def batch_layout(self) -> StepLayout:
        """The batched step by columns: δθ and obs rows once each (a batch can afford
        an ``abs`` and a clip; every row costs product time)."""
        return self._layout(neg_state=False, obs_blocks=1)

    def _layout(self, neg_state: bool, obs_blocks: int, head_row: bool = False) -> StepLayout:
        n, k, p = self.n, self.k, self.readout_dim
        M = (self.step_matrix_T if self.step_matrix_T is not None else self.readout_T).T
        obs = M[2 * n:2 * n + p]
        parts = [M[n:2 * n]] if neg_state else []
        parts += [M[:n], np.zeros((k + 2, M.shape[1]))]
        parts += [obs, -obs][:obs_blocks]
        parts.append(M[2 * n + p:])
        if head_row:
            parts.append(M[n - 1:n])
        return StepLayout(matrix=np.ascontiguousarray(np.vstack(parts)), n=n, k=k,
                          obs_dim=p, neg_state=neg_state, obs_blocks=obs_blocks,
                          linear=self.step_matrix_T is not None, head_row=head_row)

    def observation(self, x: Array, xi: Array, targets: Array | None = None,
                    noise_rows: Array | None = None) -> NDArray[np.float32]:
        """Observations (rows, clipped, float32) of shapes ``x`` (rows of δθ on
        σ_1 … σ_n) and flow deviations ``xi``: the read-out the step matrices apply,
        for episode starts, which no step produces. On the reach rung ``targets``
        (rows of r*) give the last two entries (:meth:`target_observation`);
        ``noise_rows`` (rows of ``readout_dim``, :meth:`sensing_noise` of step 0) is
        added to the read-out entries before the clip. With ``flow_sensing="last"``
        the flow entry is 0 (plus its noise): no step has been measured yet."""
        p = self.readout_dim
        if self.reach_center is None:
            obs = np.dot(x, self._obs_of_state)
        else:
            if targets is None:
                raise ValueError("targets are required on the reach rung (reach_radius > 0)")
            obs = np.empty((x.shape[0], self.obs_dim))
            obs[:, :p] = np.dot(x, self._obs_of_state)
            obs[:, p:] = self.target_observation(targets)
        if self.flow_lagged:  # no step taken yet: nothing measured
            obs[:, p - 1] = 0.0
        else:
            np.multiply(xi, self.flow_scale, out=obs[:, p - 1])
        if noise_rows is not None:
            obs[:, :p] += noise_rows
        np.clip(obs, -OBS_BOUND, OBS_BOUND, out=obs)
        return obs.astype(np.float32)

    def sensing_seed(self, key: Array, episode: Array) -> NDArray[np.uint64]:
        """The stream seeds of the measurement noise of episodes (key, episode)."""
        return noise.stream_seed(np.atleast_1d(key), np.atleast_1d(episode), SENSING_DOMAIN)

    def sensing_noise(self, seed: NDArray[np.uint64], step: Array | int,
                      steps: int = 1) -> Array:
        """The measurement noise of the observations after ``step`` … ``step + steps
        − 1`` steps of the copies with noise seeds ``seed`` (:meth:`sensing_seed`):
        shape (N, steps, readout_dim), σ (:attr:`sensing_sigma`) times the entries
        of :data:`SENSING_DOMAIN`'s stream. ``step`` may differ per copy
        (``steps`` = 1 then). ``ValueError`` when the task has no noise."""
        if self.sensing_sigma is None:
            raise ValueError("this task has no measurement noise (sensor_noise = "
                             "flow_noise = 0)")
        p = self.readout_dim
        start = np.asarray(step, dtype=np.int64) * p
        z = noise.normals_from_seed(seed, start if start.ndim else int(start), steps * p)
        z = z.reshape(seed.shape[0], steps, p)
        z *= self.sensing_sigma
        return z

    # -- the reach rung's head target -----------------------------------------------
    def head_position(self, x: Array) -> Array:
        """r(1) = (∫cos θ, ∫sin θ) after a step, from δθ₊ (rows ``x`` on σ_1 … σ_n):
        shape (..., 2). Linear mode: linearised in δθ, r₀(1) + J δθ (consistent with
        the linear dynamics, as :meth:`drag_force`); nonlinear mode: exact
        (Clenshaw–Curtis, θ(0) = π/2)."""
        assert self.head_base is not None and self.head_jacobian is not None
        if self.step_matrix_T is not None:
            return self.head_base + np.dot(x, self.head_jacobian.T)
        th = np.add(x, self._theta0_inner)
        w = self._inner_weights
        # (the burrow node σ = 0 adds (0, w₀): cos(π/2) = 0, sin(π/2) = 1)
        if th.ndim == 1:  # one copy (every single-env step): no np.stack
            return np.array((np.dot(np.cos(th), w), np.dot(np.sin(th), w) + self.weights[0]))
        return np.stack([np.dot(np.cos(th), w), np.dot(np.sin(th), w) + self.weights[0]],
                        axis=-1)

    @cached_property
    def _inner_weights(self) -> Array:
        return np.ascontiguousarray(self.weights[1:])

    def targets(self, key: Array, episode: Array) -> Array:
        """The head targets r* of episodes (key, episode), shape (N, 2): uniform on the
        disc of radius R = ``reach_radius`` about :attr:`reach_center`, from the two
        first normals (z₁, z₂) of the stream (key, episode, :data:`REACH_DOMAIN`):
        exp(−|z|²/2) is uniform on (0, 1) and z/|z| uniform on the circle, so
        r* = c + R √(exp(−|z|²/2)) z/|z|. A copy of the batched env seeded s draws
        what the single env seeded s draws."""
        if self.reach_center is None:
            raise ValueError("this task has no head target (reach_radius = 0)")
        z = noise.normals(np.atleast_1d(key), np.atleast_1d(episode), REACH_DOMAIN, 0, 2)
        r2 = np.einsum("ij,ij->i", z, z)
        scale = self.scene.reach_radius * np.exp(-0.25 * r2) / np.sqrt(np.maximum(r2, 1e-300))
        return self.reach_center + z * scale[:, None]

    def target_observation(self, targets: Array) -> Array:
        """The observation's target entries (r* − c)/R (in the unit disc)."""
        assert self.reach_center is not None
        return (np.asarray(targets) - self.reach_center) / self.scene.reach_radius

    def linear_step(self) -> LinearStep:
        """The step's linear model and read-out as named matrices (for LQ design and
        estimators): the only place that knows the rows of ``step_matrix_T``."""
        n, k = self.n, self.k
        if self.step_matrix_T is not None:
            T = self.step_matrix_T  # Y = W @ T, W = [δθ, a, d, f]
            E, B, f = T[:n, :n].T, T[n:n + k, :n].T, T[n + k, :n]
        else:  # the linearisation the linear mode would step
            E, G_moment, f = cached_linear_propagator(self.scene.replace(dynamics="linear"),
                                                      self.theta0)
            B = G_moment @ self.actuators
        R = self.readout_T  # Y = [δθ₊, a, d, f] @ readout_T
        return LinearStep(E=np.array(E), B=np.array(B), f=np.array(f),
                          C=np.array(R[:n, self.obs_slice][:, :-1].T),
                          H=np.array(R[n:n + k, self.ha_slice].T),
                          g=np.array(R[n:n + k, self.ga_index]))

    @cached_property
    def _obs_of_state(self) -> Array:
        """Observation per unit δθ, (n, obs_dim); its flow column is zero."""
        return np.ascontiguousarray(self.readout_T[:self.n, self.obs_slice])

    # -- admissibility (termination="admissible", the Switch rung) --------------------
    @cached_property
    def admissibility(self) -> Admissibility:
        """The seabed and self-crossing tests on this scene's base
        (:class:`~eelenv.dynamics.admissibility.Admissibility`)."""
        return Admissibility(self.theta0, self.sigma, use_kernels=self._use_kernels)

    def seabed_clearance(self, x: Any, margin: float = 0.0, xp: Any = NUMPY) -> Any:
        """y(σᵢ) − margin·σᵢ of the shapes δθ
        (:meth:`~eelenv.dynamics.admissibility.Admissibility.seabed_clearance`)."""
        return self.admissibility.seabed_clearance(x, margin, xp)

    def inadmissibility(self, x: Array) -> Array:
        """> 0 iff a shape δθ is below the seabed or crosses itself
        (:meth:`~eelenv.dynamics.admissibility.Admissibility.inadmissibility`)."""
        return self.admissibility.inadmissibility(x)

    @cached_property
    def _use_kernels(self) -> bool:
        """Whether a few rows go to the compiled kernels: the propagator's backend."""
        return self.propagator is not None and self.propagator.backend == "numba"

    # -- randomness -----------------------------------------------------------------
    def initial(self, key: Array, episode: Array,
                flow_steps: int = CHUNK) -> tuple[Array, Array, Array]:
        """Start of an episode for copies (key, episode).

        Returns the start shapes δθ (N, n), the flow deviations ξ (N,) and the
        flow normals of steps 0 … flow_steps − 1 (N, flow_steps): one stream per
        copy and episode, whose first ``init_modes + 1`` entries make the start
        state and whose entry :attr:`flow_offset` + t drives the flow at step t.
        """
        z = noise.normals(key, episode, 0, 0, self.flow_offset + flow_steps)
        return self.initial_from_normals(z)

    def initial_from_normals(self, z: Array) -> tuple[Array, Array, Array]:
        """:meth:`initial` from the first stream entries (at least ``flow_offset``)."""
        j = self.flow_offset
        zs = z[:, 1:j]
        x = zs @ self.init_shapes
        limit = 0.9 * self.scene.max_deviation
        # max|x| ≤ Σ|z_i| max|shape_i|: the (slow, row-wise) peak only where that
        # bound exceeds the limit, which for the default start is never.
        maybe = np.abs(zs) @ self._init_shape_peaks > limit
        if maybe.any():
            rows = np.nonzero(maybe)[0]
            peak = np.abs(x[rows]).max(axis=1)
            big = peak > limit
            x[rows[big]] *= (limit / peak[big])[:, None]
        return x, self.scene.flow_amplitude * z[:, 0], z[:, j:]

    @cached_property
    def _init_shape_peaks(self) -> Array:
        return np.abs(self.init_shapes).max(axis=1)

    @property
    def flow_offset(self) -> int:
        """Stream entry of the flow normal of step 0 (the start state uses those before)."""
        return self.init_shapes.shape[0] + 1

    def flow_noise(self, key: Array, episode: Array, start: Array | int,
                   count: int = CHUNK) -> Array:
        """Flow normals of steps start … start + count − 1, shape (N, count)."""
        return noise.normals(key, episode, 0, np.asarray(start) + self.flow_offset, count)


def build_task(scene: Scene, base: BasePosture | None = None) -> TaskDynamics:
    """Build everything fixed for ``scene`` (the base posture from the cache if not given)."""
    from ..scene import base_posture

    if base is None:
        base = base_posture(scene)
    n, k = scene.n, scene.actuators
    s = spectral.nodes(n)
    theta0, _, moment0, control0 = base.resample(n)

    # Actuators and the actuation cost, integrated on the fine storage grid.
    m = base.sigma.shape[0] - 1
    wf = spectral.quadrature_weights(m)
    bf, bf2 = actuator_shapes(base.sigma, k, scene.actuator_width)
    bf, bf2 = scene.actuator_scale * bf, scene.actuator_scale * bf2
    eps = scene.eps
    cost_moment0 = float(wf @ (base.moment**2 + eps * base.control**2))
    g = (wf * base.moment) @ bf + eps * (wf * base.control) @ bf2
    H = bf.T @ (wf[:, None] * bf) + eps * bf2.T @ (wf[:, None] * bf2)
    act = scene.actuator_scale * actuator_shapes(s, k, scene.actuator_width)[0]

    head0 = float(theta0[-1] - scene.target_angle)
    cost_base = cost_moment0 + scene.angle_weight * head0**2
    cost_ref = max(cost_base, 1.0)

    w = spectral.quadrature_weights(n)
    drag0 = float(w @ np.sin(theta0) ** 2)
    R, obs_dim = readout(scene, theta0, w, H, g)
    step_T, prop = _step(scene, theta0, R, act)

    # Start shapes: sin((j − ½)πσ)/j, normalised so the expected size is init_amplitude.
    j = np.arange(1, scene.init_modes + 1)
    shapes = np.sin((j[:, None] - 0.5) * np.pi * s[None, 1:]) / j[:, None]
    shapes *= scene.init_amplitude / math.sqrt(float(np.sum(1.0 / j**2)))

    # The head position r(1) = ∫(cos θ, sin θ) of the base, its derivative in δθ and
    # the reach rung's target disc (docs/model.md §2.4: x(1), y(1)).
    head_base = np.array([w @ np.cos(theta0), w @ np.sin(theta0)])
    head_jac = np.vstack([-w[1:] * np.sin(theta0[1:]), w[1:] * np.cos(theta0[1:])])
    readout_dim = obs_dim
    R_reach = scene.reach_radius
    center = _reach_center(R_reach, head_base) if R_reach > 0 else None
    if center is not None:
        obs_dim += 2

    # Measurement noise σ per read-out entry: the sensors', then the flow's.
    sigma = None
    if scene.sensor_noise > 0 or scene.flow_noise > 0:
        sigma = np.full(readout_dim, scene.sensor_noise)
        sigma[-1] = scene.flow_noise

    a = math.exp(-scene.dt / scene.flow_time)
    return TaskDynamics(
        scene=scene, base=base, n=n, k=k, obs_dim=obs_dim, sigma=np.array(s), theta0=theta0,
        moment0=moment0, control0=control0, actuators=act, step_matrix_T=step_T,
        readout_T=np.ascontiguousarray(R.T), propagator=prop, cost_moment0=cost_moment0,
        cost_ref=cost_ref, head0=head0, drag0=drag0, init_shapes=shapes,
        weights=np.array(w), ou_decay=a,
        outcome=StepOutcome(cost_moment0=cost_moment0, head0=head0,
                            angle_weight=scene.angle_weight, cost_ref=cost_ref,
                            reward_clip=scene.reward_clip,
                            # admissible: the envs pass inadmissibility() as the
                            # loss measure, lost when > 0
                            max_deviation=(scene.max_deviation
                                           if scene.termination == "deviation" else 0.0),
                            reach_weight=scene.reach_weight if R_reach > 0 else 0.0,
                            cost_reward=scene.reward == "cost"),
        readout_dim=readout_dim, head_base=head_base, head_jacobian=head_jac,
        reach_center=center, sensing_sigma=sigma, flow_lagged=scene.flow_sensing == "last",
        ou_kick=scene.flow_amplitude * math.sqrt(max(0.0, 1.0 - a * a)),
        flow_scale=(1.0 / scene.flow_amplitude if scene.flow_amplitude > 0 else 0.0))


def _step(scene: Scene, theta0: Array, R: Array, act: Array
          ) -> tuple[Array | None, NonlinearPropagator | None]:
    """The step: linear mode, the ZOH matrix folded with the read-out (``step_T``);
    nonlinear mode, the propagator (its sub-step count at most MAX_SUBSTEPS)."""
    n, k = scene.n, scene.actuators
    if scene.dynamics == "linear":
        size = n + k + 2
        E, G_moment, g_flow = cached_linear_propagator(scene, theta0)
        T = np.zeros((size, size))
        T[:n, :n] = E
        T[:n, n:n + k] = G_moment @ act
        T[:n, n + k] = g_flow
        T[n:, n:] = np.eye(k + 2)
        step_T = np.ascontiguousarray((R @ T).T)
        step_T[np.abs(step_T) < 1e-300] = 0.0  # no subnormals in the product
        return step_T, None
    load = scene.load
    sub = scene.substeps or auto_substeps(load, scene.dt, scene.flow_amplitude)
    if sub > MAX_SUBSTEPS:
        raise ValueError(
            f"the automatic sub-step count {sub} (from dt={scene.dt!r}, "
            f"drag={scene.drag!r}, buoyancy={scene.buoyancy!r}, flow_amplitude="
            f"{scene.flow_amplitude!r}) exceeds {MAX_SUBSTEPS}: lower dt or the load, "
            f"or give substeps (at most {MAX_SUBSTEPS}) explicitly")
    return None, nonlinear_propagator(theta0, load, scene.dt, sub, tol=scene.substep_tol)


def _reach_center(radius: float, head_base: Array) -> Array:
    """The centre of the reach rung's target disc of ``radius``: on the line from the
    burrow to the base's head, the disc touching the head, and above the seabed margin."""
    rho = float(np.hypot(*head_base))
    if not radius < rho:
        raise ValueError(f"reach_radius must be below the base head's distance from the "
                         f"burrow ({rho:.4g}), got {radius!r}")
    center = head_base * (1.0 - radius / rho)
    if center[1] - radius < REACH_SEABED_MARGIN:
        largest = (head_base[1] - REACH_SEABED_MARGIN) / (1 + head_base[1] / rho)
        raise ValueError(f"reach_radius {radius!r} puts targets below y = "
                         f"{REACH_SEABED_MARGIN} (the disc's centre is at height "
                         f"{center[1]:.4g}): choose reach_radius ≤ {largest:.4g}")
    return center
