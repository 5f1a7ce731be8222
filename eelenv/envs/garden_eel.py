"""``GardenEel-v1``: a sessile eel holds its posture while the current fluctuates."""

from __future__ import annotations

import math
import operator
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..dynamics import noise
from ..dynamics.outcome import SCALAR, drag_factor, finite_or_zero
from ..dynamics.task import CHUNK, OBS_BOUND, TaskDynamics, build_task
from ..scene import Scene, make_scene
from .arguments import (
    check_action_dtype,
    check_finite_action,
    check_reset_options,
    check_seed,
    horizon_kwargs,
)

__all__ = ["GardenEelEnv", "check_action_dtype", "check_reset_options", "check_seed",
           "horizon_kwargs"]

_copyto = np.copyto
_F32 = np.float32
_dot = np.dot
_mul = operator.mul
#: Largest number of episode starts drawn at once (see GardenEelEnv._draw_block).
_MAX_BLOCK = 256


class _StartBlock(NamedTuple):
    """Start states of episodes first … first + len(starts) − 1 of one seed, each
    (δθ₀, ξ₀, flow normals of its first CHUNK steps, observation, deviation), and
    the reach rung's head targets (rows; None without a target)."""

    first: int
    starts: list[tuple[np.ndarray, float, list[float], np.ndarray, float]]
    targets: np.ndarray | None = None
    #: noisy sensing: each episode's noise seed (N,) and the noise of its observations
    #: after 0 … CHUNK steps (N, CHUNK + 1, readout_dim)
    sense_seeds: np.ndarray | None = None
    sense: np.ndarray | None = None


class GardenEelEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""
    ## Description

    A garden eel anchored upright in its burrow (σ = 0) holds a posture in a current
    whose speed fluctuates (docs/model.md §4). Its shape is the tangent angle θ(σ) along
    the exposed body; it relaxes overdamped under bending, drag Λ_D sin²θ and
    buoyancy Λ_B cos θ, and the eel acts through an active moment M(σ):

        ∂_t θ = −[(κ + M)'' − Λ_B cos θ + Λ_D(t) sin²θ],   θ(0) = π/2,
        (κ + M)(1) = 0,  (κ + M)'(1) = 0,   Λ_D(t) = Λ_D (v(t)/v₀)².

    The task: keep the base posture (θ₀, M₀) — by default the least-cost reclining
    posture at Λ_D = 300 with the head upstream, θ(1) = π — at least cost, by
    setting the moment perturbation δM(σ) = Σ aᵢ bᵢ(σ) of a few smooth actuators.
    In the default (linear) mode the shape deviation δθ = θ − θ₀ evolves by the
    linearisation about the base, stepped exactly (zero-order hold on δM and the
    flow), with δM entering as −δM'' and through the tip conditions. In
    ``dynamics="nonlinear"`` the full relaxation is integrated (exponential
    Runge–Kutta), so large kicks and jumps between branches happen.

    The default base posture is linearly **unstable** with M held fixed (its
    leading eigenvalue from :func:`eelenv.posture.stability` is ≈ +11.4), and the
    flow fluctuation is a strong forcing: without control the posture is lost in
    about 8 steps (mean over seeds; about 50 steps without flow fluctuation).

    ## Action Space

    ``Box(-1, 1, (actuators,), float32)``: aᵢ, scaled inside by ``actuator_scale``.
    bᵢ are Gaussians of width ``actuator_width`` centred at (i + ½)/actuators.
    Actions outside [−1, 1] are clipped; NaN or infinite actions raise ``ValueError``.

    ## Observation Space

    ``Box(-10, 10, (obs_dim,), float32)``, clipped, with σⱼ = j/sensors:

    | part | value | when |
    |---|---|---|
    | angles | δθ(σⱼ)/max_deviation | sense = "angle" or "both" |
    | curvatures | δκ(σⱼ)/(2 max_deviation) | sense = "curvature" or "both" |
    | flow | (v/v₀ − 1)/flow_amplitude for the next step (0 if no noise)¹ | always |
    | target | (r* − c)/reach_radius: the episode's head target (2 entries) | reach_radius > 0 |

    obs_dim = sensors·(2 if sense == "both" else 1) + 1 (17 by default), + 2 with a
    head target (the reach rung: ``Scene.reach_radius``, docs/ladder-reach.md).
    ¹ With ``flow_sensing="last"``: for the step just taken (0 on reset).
    ``sensor_noise`` and ``flow_noise`` (σ, in these units) add independent Gaussian
    noise to the angle/curvature entries and to the flow entry, from a stream of
    their own: it changes no start, flow or reward (``GardenEelSparse-v1``).

    ## Rewards

    From the paper's cost rate of the instantaneous posture (docs/model.md §2.3), normalised
    by that of the base posture itself (:class:`eelenv.dynamics.outcome.StepOutcome`)::

        c = ∫₀¹ (M² + ε u²) dσ + angle_weight·(θ(1) − θ*)²,   M = M₀ + δM, u = M'',
        r = 1 − min(c / c_ref, C) / C   while the posture is held,   c_ref = max(c_base, 1),
        r = 0                           on the step that loses it,

    with C = ``reward_clip``. So 0 ≤ r ≤ 1 (never NaN: a non-finite cost earns 0),
    holding the base posture without effort earns 1 − 1/C per step, and a lost
    posture forfeits the rest of the episode instead of paying a penalty that
    dwarfs everything else. The return R of an episode gives the benchmark's cost
    rate exactly, ĉ = C·(1 − R/horizon): the mean of min(c/c_ref, C) over the
    horizon with a lost posture charged C for the rest of the episode (what
    :mod:`eelenv.baselines.scoring` reports), so maximising the return is
    minimising the scored cost.

    ## Starting State

    δθ = Σⱼ zⱼ sin((j − ½)πσ)/j, j = 1 … init_modes, scaled so that its expected
    size is ``init_amplitude`` (and at most 0.9·max_deviation); the flow speed
    deviation from its stationary law N(0, flow_amplitude²).

    ## Episode End

    * Termination: the posture is lost, max_σ |δθ| > max_deviation (or the state
      is not finite). With ``termination="admissible"`` (the Switch task) only an
      inadmissible shape ends an episode: part of the body below the seabed or the
      body crossing itself (:meth:`eelenv.dynamics.task.TaskDynamics.inadmissibility`).
    * Truncation: ``horizon`` steps (the env truncates itself; no TimeLimit wrapper).
      ``gym.make("GardenEel-v1", max_episode_steps=N)`` (and ``gym.make_vec``) sets
      ``horizon = N``; an explicit ``horizon`` that differs from N raises ValueError.

    ## Arguments

    Every field of :class:`eelenv.scene.Scene` is a keyword argument::

        gym.make("GardenEel-v1", drag=200.0, base="passive", dynamics="nonlinear")

    plus ``render_mode`` ("human" or "rgb_array") and ``scene`` (a Scene). Invalid
    values raise ``ValueError`` naming the field. ``info`` holds ``cost``,
    ``cost_actuation``, ``cost_angle``, ``head_angle`` (θ(1)), ``drag_force``
    (Λ_D(t)∫sin²θ: linearised in δθ in linear mode, exact in nonlinear mode),
    ``deviation`` (max|δθ|) and
    ``flow_speed`` (v/v₀ during the step); with a head target also ``cost_reach``
    (w_r|r(1) − r*|², part of ``cost``) and ``distance`` (|r(1) − r*|), and
    ``env.target`` is r*.

    Randomness is counter-based per seed (:mod:`eelenv.dynamics.noise`): a copy of
    the batched env (``gym.make_vec``) seeded with s reproduces this env seeded with s.

    ## Tasks (the ladder)

    Registered ids, easy to hard, each a scene preset of :data:`eelenv.tasks.LADDER`
    (``gym.make(id)``; keywords override the preset's fields). The scores below are
    of ``eelenv compare --tasks ladder`` (passive 0, expert 1; docs/ladder.md has
    the leaderboard with intervals).

    * ``GardenEelForward-v0`` — **stable hold**: the least-cost forward-leaning
      posture (stable with M held fixed, leading eigenvalue −5.6), actuator scale 1.
      Easy: a passive body already holds 12 % of episodes, linear feedback all.
    * ``GardenEel-v1`` — **unstable hold**: the least-cost reclining posture (head
      upstream, growing mode +11.4). Lost in 8 steps without control; LQR, MPC
      and the expert hold every episode.
    * ``GardenEelGusts-v0`` — **gusts**: nonlinear dynamics, a current fluctuating by
      20 % (twice GardenEel-v1's) and a held range of 1 rad. Gusts push the body
      beyond the linear range, where linear feedback acts on a wrong model; the
      expert (Gauss–Newton nonlinear MPC on the env's own step) holds longest,
      but the actuators' authority is exceeded in most episodes by every
      controller (a longer horizon and the privileged expert do no better).
      The automatic sub-steps (3) keep a step within 3e-3 rad of the converged
      reference along controlled episodes, but not in the large swings to the
      held range (2.6e-2 rad over a 5-step swing from 0.6 to 1.05 rad).
      ``GardenEelGusts-v1`` is the same task with error control (``substep_tol``
      5e-3), within 1e-2 rad along those too (docs/ladder.md); use it for new work.
    * ``GardenEelWeak-v0`` — **weak actuators**: GardenEel-v1 with actuator scale 4
      (2.5× weaker): the bounds |a| ≤ 1 bind at every gust, so planning under the
      bounds (the expert, MPC) beats clipped linear feedback (LQR).
    * ``GardenEelSparse-v0`` — **sparse sensing**: GardenEel-v1 seen through two
      angle sensors (σ = ½, 1) and the flow, no curvature. The proprioceptive law
      does not apply; a policy without memory cannot recover the shape from two
      angles, a Kalman filter can (exactly: the sensors are noise-free), so LQR on
      its estimate matches the expert (the separation principle).
    * ``GardenEelSparse-v1`` — **sparse, noisy sensing**: Sparse-v0's two angle
      sensors as a body has them: Gaussian noise of σ = 0.02 of the held range on
      each, and the current measured as the speed of the step just taken (noise σ =
      0.1 of its spread), not the next step's exact speed. No filter recovers the
      state exactly; the expert, LQR and MPC act on a Kalman filter that estimates
      the current too (:class:`eelenv.baselines.observers.FlowObserver`, its OU
      law known); a policy must filter, which needs memory.
    * ``GardenEelSwitch-v0`` — **switch**: the eel starts on the reclining optimum
      (c_ref = 415.6, its own cost rate) and must reach the forward-leaning branch,
      whose cheapest posture the preset's 8 wide actuators (scale 30) can hold costs
      0.22 of the start's. Nonlinear dynamics; only an inadmissible shape ends an
      episode (``termination="admissible"``: part of the body below the seabed, or
      the body crossing itself); C = 3; flow 5 %. Hard: the start is unstable and
      close to the seabed, passive and LQR ground it within a few steps, linear MPC
      holds the start but never switches. The expert is an Ipopt optimal-control
      solution in time on the env's own step, which proves the switch feasible within
      |a| ≤ 1 (about ten steps of large, partly saturated moments within 0.18σ of
      the seabed), tracked by time-varying LQR on the EKF estimate.
    * ``GardenEelReach-v0`` — **reach**: each episode draws a head target r*
      uniformly from a disc of radius 0.11 touching the forward posture's head from
      inside, given as the observation's last two entries; the cost is the
      actuation plus 3·10⁴ |r(1) − r*|² (r(1) = (∫cos θ, ∫sin θ) the head position,
      no head-angle term), clip 100, nonlinear dynamics with error control, flow
      15 %, held range 2 rad. Hard: far targets need shape changes up to 0.9 rad
      and, on the lower edge, an actuator at its bound; the forward posture's basin
      is small in the nonlinear dynamics (the passive body loses every episode),
      and the LQ servo designed on the linearisation misjudges both the head
      position and the dynamics. The expert solves the static optimum toward the
      observed target at each episode start (Ipopt on the env's step) and drives the
      body there by receding-horizon Gauss–Newton with the exact head residual.

    Superseded, kept as published (:data:`eelenv.tasks.SUPERSEDED`): ``GardenEel-v0``,
    the unstable hold with v0's reward and action scale (the version table below);
    ``gym.make`` warns once that ``GardenEel-v1`` is recommended, and it works.

    ## Reference policies

    On the 32 held-out seeds (``python -m eelenv.training.defaults_check``): the zero
    action loses the default posture in 7 steps on average (return 5.2, cost rate 9.87,
    survival 0) and holds the forward task in 12 % of episodes (return 158.3, cost
    6.04); uniform random actions lose both at once (return 0.0 and 34.1). SB3's
    PPO with library defaults, 1e5 steps, beats the zero action on both.

    ## Version History

    Every id eelenv has published stays makeable (:func:`eelenv.tasks.published_ids`);
    a change to a task's model, reward, actions or observations is a new version, and
    the old one is kept as it was (Gymnasium's convention). Releases: CHANGELOG.md.

    | id | changed from the version before | since |
    |---|---|---|
    | `GardenEel-v0` | initial (superseded by v1; kept, warns once) | 0.1.0 |
    | `GardenEel-v1` | reward in [0, 1]; actuator scale 20 → 10 | 0.1.0 |
    | `GardenEelForward-v0` | initial | 0.1.0 |
    | `GardenEelGusts-v0` | initial | 0.1.0 |
    | `GardenEelGusts-v1` | error control (`substep_tol` 5e-3): steps within 1e-2 rad | unreleased |
    | `GardenEelWeak-v0` | initial | 0.1.0 |
    | `GardenEelSparse-v0` | initial | 0.1.0 |
    | `GardenEelSparse-v1` | noisy sensors; the current measured after its step | unreleased |
    | `GardenEelSwitch-v0` | initial | 0.1.0 |
    | `GardenEelReach-v0` | initial (error tolerance 0.05 → 0.02: same task) | 0.1.0 |

    v0: r = −min(c/c_ref, C) while held and −C·(horizon − t + 1) (up to −4000) on the
    step t that loses the posture; actuator scale 20. v1 keeps the physics, the
    observations, ``info`` and the scored cost rate, and conditions the task for
    learning: r = 1 − min(c/c_ref, C)/C in [0, 1] while held and 0 on the losing step
    (v0's penalty dwarfed every other reward and swamped value learning), and an
    action means half v0's moment, so an action noise of SB3's default size (σ = 1)
    costs the stable task nothing at once; PPO with library defaults beats the zero
    action on both hold tasks after 1e5 steps (``python -m
    eelenv.training.defaults_check``). Both rewards give the same cost rate from an
    episode's return (:func:`eelenv.dynamics.outcome.cost_rate_of_return`). Reach's
    error tolerance went from 0.05 to 0.02 (the step's error on random-action states
    from 1.5e-2 to 6.9e-3 rad against the collocation reference, about 6 % more
    time), not a new version: the model, reward, actions and observations are the same.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, scene: Scene | None = None,
                 **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} "
                             f"or None, got {render_mode!r}")
        self.scene = make_scene(scene, **kwargs)
        self.render_mode = render_mode
        self.task: TaskDynamics = build_task(self.scene)
        t, sc = self.task, self.scene
        k = t.k
        self.action_space = spaces.Box(-1.0, 1.0, (k,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (t.obs_dim,), np.float32)
        # Two buffers in the single-copy layout (TaskDynamics.single_layout): each
        # step reads W from one and writes Y into the other, so nothing is copied.
        lay = t.single_layout
        self._M = lay.matrix
        self._Ybuf = [np.zeros(lay.rows), np.zeros(lay.rows)]
        self._cur = 0
        self._linear = t.step_matrix_T is not None
        self._build_views()
        self._shape = (k,)
        # Constants of the step, unpacked at once there.
        self._const = (t.outcome, lay.tail_ga, lay.tail_drag, lay.tail_head, sc.horizon,
                       t.ou_decay, t.ou_kick, t.flow_scale, t.linear_drag, sc.target_angle,
                       t.inadmissibility if sc.termination == "admissible" else None)
        self._key: np.ndarray | None = None
        self._episode = 0
        self._block: _StartBlock | None = None
        self._block_size = 1
        self._t = 0
        self._xi = 0.0
        self._flow: list[float] = []
        self._flow_start = 0
        self._flow_end = 0
        self._renderer: Any = None
        self._last_flow = 1.0
        # The reach rung: the episode's head target r* and its observation entries.
        self._reach = t.reach_center is not None
        self._target = np.zeros(2)
        self._target_xy = (0.0, 0.0)
        self._target_obs = np.zeros(2, np.float32)
        # Noisy sensing (sensor_noise, flow_noise): the episode's noise stream seed and
        # a chunk of its noise rows, steps [_sense_start, _sense_start + len).
        self._noisy = t.sensing_sigma is not None
        self._lag_flow = t.flow_lagged
        self._sense_seed = np.zeros(1, np.uint64)
        self._sense = np.zeros((0, t.readout_dim))
        self._sense_start = 0

    def _build_views(self) -> None:
        """The views of the two buffers that a step reads and writes."""
        t = self.task
        n, lay = t.n, t.single_layout
        self._bufs = [self._views(Y, lay) for Y in self._Ybuf]
        # Per parity: (W, a, [d, f]) of the buffer read, (Y, ±δθ, obs, ±obs, tail) of
        # the one written.
        self._io = [self._bufs[c][1:2] + self._bufs[c][3:5] + (self._bufs[1 - c][0],)
                    + self._bufs[1 - c][5:] for c in (0, 1)]
        if not self._linear:
            scratch = np.zeros(t.w_size)
            QdM = np.zeros((n + 1, 1))
            self._nl_scratch = (scratch, scratch[:n, None], QdM, QdM[:, 0])
            # per parity: the views of the buffer read that a nonlinear step passes on
            k = t.k
            self._nl_io = [(W[n:], W[n:n + k], W[:n, None]) for W in
                           (self._bufs[c][1] for c in (0, 1))]
            # one compiled call for the step and its shape measures where the task has
            # it (error control in the kernel); else the propagator's step, then them
            fused = t.column_step()
            advance = t.propagator.column_advance() if fused is None else None  # type: ignore[union-attr]
            self._nl_fixed = (t.moment_integral, advance, scratch[n:], scratch[n + k:n + k + 1],
                              fused)

    def __getstate__(self) -> dict[str, Any]:
        # Views would come back from a copy as arrays of their own: rebuild them.
        state = self.__dict__.copy()
        for key in ("_bufs", "_io", "_nl_scratch", "_nl_io", "_nl_fixed"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._build_views()

    @staticmethod
    def _views(Y: np.ndarray, lay: Any) -> tuple[np.ndarray, ...]:
        """(Y, W, x, a, d-and-f, ±δθ, obs, ±obs, tail) views of one buffer."""
        n, k = lay.n, lay.k
        W = Y[lay.w_slice]
        return (Y, W, W[:n], W[n:n + k], W[n + k:], Y[:2 * n], Y[lay.obs_slice],
                Y[lay.obs_pm_slice], Y[lay.tail_slice])

    # -- episode starts, drawn for several episodes at once -------------------------
    def _draw_block(self) -> None:
        """Start states of the next ``_block_size`` episodes in one vectorised draw
        (the per-call cost of the counter-based normals dominates a single start:
        70 µs, against 5 µs a start drawn in a block of 256).
        The numbers depend only on (seed, episode), so blocks change nothing."""
        t = self.task
        size = self._block_size
        assert self._key is not None
        eps = np.arange(self._episode, self._episode + size, dtype=np.uint64)
        keys = np.repeat(self._key, size)
        x0, xi0, z = t.initial(keys, eps)
        targets = t.targets(keys, eps) if self._reach else None
        seeds = sense = None
        if self._noisy:  # the noise of every episode's first CHUNK + 1 observations
            seeds = t.sensing_seed(keys, eps)
            sense = t.sensing_noise(seeds, 0, CHUNK + 1)
        self._block = _StartBlock(self._episode, list(zip(
            x0, xi0.tolist(), z.tolist(),
            self.task.observation(x0, xi0, targets, None if sense is None else sense[:, 0]),
            np.abs(x0).max(axis=1).tolist())), targets, seeds, sense)
        self._block_size = min(2 * size, _MAX_BLOCK)

    def _next_flow(self, step: int) -> None:
        """Flow normals from ``step`` on, in chunks that double up to 1024 steps."""
        t = self.task
        count = min(max(CHUNK, 2 * (self._flow_end - self._flow_start)), 1024)
        ep = np.array([self._episode], dtype=np.uint64)
        self._flow = t.flow_noise(self._key, ep, step, count)[0].tolist()  # type: ignore[arg-type]
        self._flow_start, self._flow_end = step, step + count

    def _sensing(self, step: int) -> np.ndarray:
        """The measurement noise of the observation after ``step`` steps, (readout_dim,)."""
        i = step - self._sense_start
        if not 0 <= i < len(self._sense):
            self._sense_start, i = step, 0
            self._sense = self.task.sensing_noise(self._sense_seed, step, CHUNK)[0]
        return self._sense[i]

    # -- Gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. ``options``: ``"dtheta"`` (δθ on σ_1 … σ_n) and
        ``"flow"`` (v/v₀ − 1) override the random start; other keys are an error."""
        seed = check_seed(seed)
        x_opt, xi_opt = check_reset_options(options, self.task.n, 1)
        if seed is not None:  # (gym.Env.reset does nothing else)
            super().reset(seed=seed)
            self._key, self._episode = noise.key_from_seed(seed), 0
            self._block, self._block_size = None, 1
        elif self._key is None:
            self._key = noise.key_from_seed(int(self.np_random.integers(2**62)))
            self._episode = 0
        else:
            self._episode += 1
        blk = self._block
        i = self._episode - blk.first if blk is not None else -1
        if blk is None or not 0 <= i < len(blk.starts):
            self._draw_block()
            blk, i = self._block, 0
        assert blk is not None
        x0, xi, self._flow, obs, dev = blk.starts[i]  # each start is handed out once
        self._t = 0
        self._flow_start, self._flow_end = 0, CHUNK
        if self._reach:
            assert blk.targets is not None
            self._target = blk.targets[i].copy()
            self._target_xy = tuple(self._target.tolist())
            self._target_obs = obs[-2:].copy()
        if self._noisy:
            assert blk.sense_seeds is not None and blk.sense is not None
            self._sense_seed = blk.sense_seeds[i:i + 1]
            self._sense, self._sense_start = blk.sense[i], 0
        if options:
            x0 = x0 if x_opt is None else x_opt[0]
            xi = xi if xi_opt is None else float(xi_opt[0])
            obs = self.task.observation(x0[None, :], np.array([xi]),
                                        self._target[None, :] if self._reach else None,
                                        self._sensing(0)[None, :] if self._noisy else None)[0]
            dev = float(np.abs(x0).max())
        self._bufs[self._cur][2][:] = x0
        self._xi = xi
        self._last_flow = 1.0 + self._xi
        if self.render_mode == "human":
            self.render()
        return obs, {"deviation": dev}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Gymnasium's step. One body on purpose, like a kernel: it is the hot path
        ``./eel bench env`` measures against CartPole, where a Python call costs about
        1 % (its parts are the task's: the step matrices,
        :class:`~eelenv.dynamics.outcome.StepOutcome`, the shape measures)."""
        a = action if type(action) is np.ndarray else np.asarray(action)
        if a.dtype.kind != "f":
            check_action_dtype(a)
            a = a.astype(np.float64)
        if self._key is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if a.shape != self._shape:
            raise ValueError(f"action must have shape {self._shape}, got {a.shape}")
        al = a.tolist()
        total = sum(al)
        if total - total != 0.0:  # NaN or ±inf somewhere (or an overflowing sum)
            check_finite_action(al, a)
        (outcome, i_ga, i_drag, i_head, horizon, decay, kick, fscale, linear_drag,
         target, inadmissibility) = self._const
        cur = self._cur
        W, Wa, Wdf, Y, dev_rows, obs_rows, obs_pm, tail_rows = self._io[cur]
        if -1.0 <= min(al) and max(al) <= 1.0:
            _copyto(Wa, a)
        else:
            al = [min(max(v, -1.0), 1.0) for v in al]
            Wa[:] = al
        xi = self._xi
        d = drag_factor(xi)
        step = self._t
        if step >= self._flow_end:
            self._next_flow(step)
        xi_new = decay * xi + kick * self._flow[step - self._flow_start]
        Wdf[0] = d
        Wdf[1] = (xi if self._lag_flow else xi_new) * fscale
        if self._linear:
            _dot(self._M, W, Y)
            x_new = self._bufs[1 - cur][2]
            tail = tail_rows.tolist()
            drag_force = linear_drag(d, tail[i_drag])
            head_now = self.task.head_position(x_new).tolist() if self._reach else None
            inadm = inadmissibility(x_new[None, :]).item() if inadmissibility else 0.0
        else:
            # exact: Λ_D(t)∫sin²θ, r(1) and admissibility of the nonlinear shape
            drag_force, head_now, inadm = self._nonlinear(cur, Y, d)
            tail = tail_rows.tolist()
        dev = dev_rows.item(dev_rows.argmax())  # NaN is the argmax if present
        reach = 0.0
        if self._reach:  # |r(1) − r*|² of the posture after the step
            tx, ty = self._target_xy
            hx, hy = head_now
            reach = (hx - tx) ** 2 + (hy - ty) ** 2
        # the loss measure: max|δθ₊| or, with termination="admissible", how
        # inadmissible the shape is (StepOutcome's threshold is then 0)
        loss = dev if inadmissibility is None else inadm
        # a·(H a) from the tail's first k entries (zip stops at the action's end)
        cost, cost_act, cost_angle, cost_reach, head, held, reward = outcome(
            tail[i_ga], sum(map(_mul, al, tail)), tail[i_head], loss, SCALAR, reach,
            horizon - step - 1)
        terminated = not held
        if terminated and not (math.isfinite(dev) and math.isfinite(cost)):
            np.nan_to_num(Y, copy=False, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
            cost, cost_act, cost_angle, cost_reach, head, reach = finite_or_zero(
                cost, cost_act, cost_angle, cost_reach, head, reach)
        self._t = step = step + 1
        truncated = step >= horizon and not terminated
        if self._noisy:
            x = obs_rows + self._sensing(step)
            xl = x.tolist()
            if -OBS_BOUND <= min(xl) and max(xl) <= OBS_BOUND:
                obs = x.astype(_F32)
            else:
                obs = np.clip(x, -OBS_BOUND, OBS_BOUND).astype(_F32)
        elif obs_pm.item(obs_pm.argmax()) <= OBS_BOUND:
            obs = obs_rows.astype(_F32)
        else:
            obs = np.clip(obs_rows, -OBS_BOUND, OBS_BOUND).astype(np.float32)  # rare: no hot path
        if self._reach:
            obs = np.concatenate([obs, self._target_obs])
        self._cur = 1 - cur
        self._xi = xi_new
        self._last_flow = flow = 1.0 + xi
        info = {"cost": cost, "cost_actuation": cost_act, "cost_angle": cost_angle,
                "head_angle": head + target, "drag_force": drag_force,
                "deviation": dev, "flow_speed": flow}
        if self._reach:
            info["cost_reach"] = cost_reach
            info["distance"] = math.sqrt(reach)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _nonlinear(self, cur: int, Y: np.ndarray,
                   d: float) -> tuple[float, tuple[float, float], float]:
        """Nonlinear mode: δθ₊ by the ETD2RK step of buffer ``cur``'s W into a scratch
        [δθ₊, a, d, f], then its read-out into ``Y`` (every view built once); returns
        the task's shape measures of δθ₊ (drag force, head, inadmissibility), from the
        step's own compiled call where the task has one (TaskDynamics.column_step)."""
        scratch, x_new, QdM, QdM_flat = self._nl_scratch
        moment_integral, advance, scratch_tail, d_view, fused = self._nl_fixed
        W_tail, W_a, W_x = self._nl_io[cur]
        _copyto(scratch_tail, W_tail)
        _dot(moment_integral, W_a, QdM_flat)
        if fused is not None:
            measured = fused(W_x, QdM, d_view, x_new, d)
            _dot(self._M, scratch, Y)
            return measured
        advance(W_x, QdM, d_view, x_new)
        _dot(self._M, scratch, Y)
        return self.task.shape_measures(self._bufs[1 - cur][2], d)

    # -- rendering (nothing is computed unless a render mode is set) -----------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; "
                            "use gym.make('GardenEel-v1', render_mode='rgb_array')")
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.task, self.render_mode)
        return self._renderer.draw(self._bufs[self._cur][2].copy(), self._last_flow,
                                   self._target if self._reach else None)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def dtheta(self) -> np.ndarray:
        """Current δθ on σ_1 … σ_n (a copy)."""
        return self._bufs[self._cur][2].copy()

    @property
    def flow_deviation(self) -> float:
        """Current flow deviation ξ (the flow speed is 1 + ξ): the state the next step's
        drag factor is computed from (:func:`~eelenv.dynamics.outcome.drag_factor`)."""
        return self._xi

    @property
    def target(self) -> np.ndarray | None:
        """The episode's head target r* = (x*, y*) (reach rung; None otherwise)."""
        return self._target.copy() if self._reach else None
