"""``GardenEel-v0``: a sessile eel holds its posture while the current fluctuates."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..dynamics import noise
from ..dynamics.task import CHUNK, OBS_BOUND, TaskDynamics, build_task
from ..scene import Scene

__all__ = ["GardenEelEnv", "make_scene"]

# The clip ufunc itself: np.clip's Python wrapper costs more than the whole product.
_clip = getattr(getattr(np, "_core", None), "umath", np).clip
_SCENE_FIELDS = frozenset(f.name for f in fields(Scene))


def make_scene(scene: Scene | None = None, **kwargs: Any) -> Scene:
    """A :class:`Scene` from keyword arguments; an unknown name is a ``ValueError``."""
    unknown = sorted(set(kwargs) - _SCENE_FIELDS)
    if unknown:
        raise ValueError(f"unknown GardenEel-v0 argument(s) {unknown}; "
                         f"valid fields: {sorted(_SCENE_FIELDS)}")
    if scene is None:
        return Scene(**kwargs)
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a Scene, got {type(scene).__name__}")
    return scene.replace(**kwargs) if kwargs else scene


class GardenEelEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""
    ## Description

    A garden eel anchored upright in its burrow (σ = 0) holds a posture in a current
    whose speed fluctuates (SPEC §4). Its shape is the tangent angle θ(σ) along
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
    leading eigenvalue from :func:`eelenv.posture.stability` is ≈ +11.4): without
    control the posture is lost in a few hundred steps.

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
    | flow | (v/v₀ − 1)/flow_amplitude for the next step (0 if no noise) | always |

    obs_dim = sensors·(2 if sense == "both" else 1) + 1 (17 by default).

    ## Rewards

    Minus the paper's cost rate of the instantaneous posture (SPEC §2.3),
    normalised by that of the base posture itself::

        c = ∫₀¹ (M² + ε u²) dσ + angle_weight·(θ(1) − θ*)²,   M = M₀ + δM, u = M'',
        r = −min(c / c_ref, reward_clip),   c_ref = max(c_base, 1),

    so r ≈ −1 while holding the base posture without effort and scores compare
    across scenes. On termination the step's reward is instead
    −reward_clip·(horizon − t + 1) (the rest of the episode charged at the
    largest rate, so losing the posture never pays). Bounds:
    −reward_clip·horizon ≤ r ≤ 0. Never NaN.

    ## Starting State

    δθ = Σⱼ zⱼ sin((j − ½)πσ)/j, j = 1 … init_modes, scaled so that its expected
    size is ``init_amplitude`` (and at most 0.9·max_deviation); the flow speed
    deviation from its stationary law N(0, flow_amplitude²).

    ## Episode End

    * Termination: the posture is lost, max_σ |δθ| > max_deviation (or the state
      is not finite).
    * Truncation: ``horizon`` steps (the env truncates itself; no TimeLimit).

    ## Arguments

    Every field of :class:`eelenv.scene.Scene` is a keyword argument::

        gym.make("GardenEel-v0", drag=200.0, base="passive", dynamics="nonlinear")

    plus ``render_mode`` ("human" or "rgb_array") and ``scene`` (a Scene). Invalid
    values raise ``ValueError`` naming the field. ``info`` holds ``cost``,
    ``cost_actuation``, ``cost_angle``, ``head_angle`` (θ(1)), ``drag_force``
    (Λ_D(t)∫sin²θ, linearised in linear mode), ``deviation`` (max|δθ|) and
    ``flow_speed`` (v/v₀ during the step).

    Randomness is counter-based per seed (:mod:`eelenv.dynamics.noise`): a copy of
    the batched env (``gym.make_vec``) seeded with s reproduces this env seeded with s.

    ## Version History

    * v0: initial version.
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
        t = self.task
        n, k = t.n, t.k
        self.action_space = spaces.Box(-1.0, 1.0, (k,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (t.obs_dim,), np.float32)
        self._W = np.zeros(t.w_size)
        self._Wx, self._Wa = self._W[:n], self._W[n:n + k]
        self._Y = np.zeros(t.readout_T.shape[1])
        # Linear mode: Y = T W with T row-major (a matrix-vector product).
        self._T = (np.ascontiguousarray(t.step_matrix_T.T)
                   if t.step_matrix_T is not None else None)
        self._shape = (k,)
        self._dev = slice(0, 2 * n)
        self._ga, self._ha, self._obs = t.ga_index, t.ha_slice, t.obs_slice
        self._drag = t.drag_index
        self._key: np.ndarray | None = None
        self._episode = 0
        self._t = 0
        self._xi = 0.0
        self._noise: list[float] = []
        self._renderer: Any = None
        self._last_flow = 1.0

    # -- Gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. ``options``: ``"dtheta"`` (δθ on σ_1 … σ_n) and
        ``"flow"`` (v/v₀ − 1) override the random start."""
        super().reset(seed=seed)
        if seed is not None:
            self._key, self._episode = noise.key_from_seed(seed), 0
        elif self._key is None:
            self._key = noise.key_from_seed(int(self.np_random.integers(2**62)))
            self._episode = 0
        else:
            self._episode += 1
        t = self.task
        n = t.n
        x0, xi0, z = t.initial(self._key, np.array([self._episode], dtype=np.uint64))
        if options and "dtheta" in options:
            x0 = np.asarray(options["dtheta"], dtype=float).reshape(1, n)
        if options and "flow" in options:
            xi0 = np.array([float(options["flow"])])
        self._noise = z[0].tolist()
        self._t = 0
        self._xi = float(xi0[0])
        self._W[:] = 0.0
        self._Wx[:] = x0[0]
        self._Y = np.zeros_like(self._Y)
        self._Y[:n] = x0[0]
        self._Y[n:2 * n] = -x0[0]
        obs = (x0 @ t.readout_T[:n, t.obs_slice])[0]
        obs[-1] = self._xi * t.flow_scale
        obs = np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)
        self._last_flow = 1.0 + self._xi
        if self.render_mode == "human":
            self.render()
        return obs, {"deviation": float(np.abs(x0).max())}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        t, sc = self.task, self.scene
        n = t.n
        a = action if isinstance(action, np.ndarray) else np.asarray(action, dtype=np.float64)
        if a.shape != self._shape:
            raise ValueError(f"action must have shape {self._shape}, got {a.shape}")
        al = a.tolist()
        if not math.isfinite(sum(al)):
            raise ValueError(f"action must be finite (no NaN or inf), got {a!r}")
        W, Wa = self._W, self._Wa
        if -1.0 <= min(al) and max(al) <= 1.0:
            Wa[:] = a
        else:
            Wa[:] = [min(max(v, -1.0), 1.0) for v in al]
        xi = self._xi
        d = xi * (2.0 + xi)
        step = self._t
        if step and step % CHUNK == 0:
            ep = np.array([self._episode], dtype=np.uint64)
            self._noise = t.flow_noise(self._key, ep, step)[0].tolist()  # type: ignore[arg-type]
        xi_new = t.ou_decay * xi + t.ou_kick * self._noise[step % CHUNK]
        W[-2] = d
        W[-1] = xi_new * t.flow_scale
        Y = np.dot(self._T, W) if self._T is not None else t.advance(W)
        cost_act = (t.cost_moment0 + 2.0 * Y.item(self._ga)
                    + float(np.dot(Wa, Y[self._ha])))
        head = t.head0 + Y.item(n - 1)
        cost_angle = sc.angle_weight * head * head
        cost = cost_act + cost_angle
        dev = float(np.maximum.reduce(Y[self._dev]))
        self._t = step = step + 1
        if dev <= sc.max_deviation and math.isfinite(cost):
            terminated = False
            reward = -min(cost / t.cost_ref, sc.reward_clip)
        else:
            terminated = True
            reward = -sc.reward_clip * (sc.horizon - step + 1)
            if not (math.isfinite(dev) and math.isfinite(cost)):
                Y = np.nan_to_num(Y, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
        truncated = step >= sc.horizon and not terminated
        obs = _clip(Y[self._obs], -OBS_BOUND, OBS_BOUND).astype(np.float32)
        self._Wx[:] = Y[:n]
        self._Y = Y
        self._xi = xi_new
        self._last_flow = 1.0 + xi
        if self._T is not None:
            drag = sc.drag * (1.0 + d) * (t.drag0 + Y.item(self._drag))
        else:
            drag = float(t.drag_force(Y, d))
        info = {"cost": cost, "cost_actuation": cost_act, "cost_angle": cost_angle,
                "head_angle": head + sc.target_angle, "drag_force": drag,
                "deviation": dev, "flow_speed": 1.0 + xi}
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # -- rendering (nothing is computed unless a render mode is set) -----------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; "
                            "use gym.make('GardenEel-v0', render_mode='rgb_array')")
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.task, self.render_mode)
        return self._renderer.draw(self._Y[:self.task.n], self._last_flow)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def dtheta(self) -> np.ndarray:
        """Current δθ on σ_1 … σ_n (a copy)."""
        return self._W[:self.task.n].copy()
