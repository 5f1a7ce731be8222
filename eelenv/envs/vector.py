"""Native batched ``GardenEel-v0``: all copies step in one array operation.

``gym.make_vec("GardenEel-v0", num_envs=1024)`` builds :class:`GardenEelVectorEnv`
through the registered ``vector_entry_point``. A step is one matrix product
``W @ step_matrix_T`` over the (num_envs, m) batch in linear mode (see
:mod:`eelenv.dynamics.task`), the same matrices the single env uses.

Seeding is per copy: ``reset(seed=s)`` seeds copy i with s + i (or pass a list),
and copy i then reproduces ``gym.make("GardenEel-v0").reset(seed=s + i)`` —
counter-based noise (:mod:`eelenv.dynamics.noise`) makes every copy's stream
independent of the batch. Autoreset: ``NEXT_STEP`` (Gymnasium's default: the
step after a copy ends resets it, returning its first observation with reward 0)
or ``SAME_STEP`` (reset at once; the last observation is in
``info["final_obs"]``, used by the SB3 adapter).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..dynamics import noise
from ..dynamics.task import CHUNK, OBS_BOUND, TaskDynamics, build_task
from ..scene import Scene
from .garden_eel import _clip, make_scene

__all__ = ["GardenEelVectorEnv"]

_INFO_KEYS = ("cost", "cost_actuation", "cost_angle", "head_angle", "drag_force",
              "deviation", "flow_speed")


class GardenEelVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` copies of ``GardenEel-v0`` stepped as one batch.

    Parameters
    ----------
    num_envs : int
        Number of copies.
    render_mode : {None, "rgb_array"}
        Renders copy 0.
    autoreset_mode : AutoresetMode or str
        ``NEXT_STEP`` (default) or ``SAME_STEP``.
    scene : Scene, optional
    **kwargs
        Scene fields, as for ``gym.make``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 scene: Scene | None = None, max_episode_steps: int | None = None,
                 **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps is not None:
            kwargs.setdefault("horizon", max_episode_steps)
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP, got DISABLED")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.scene = make_scene(scene, **kwargs)
        self.task: TaskDynamics = build_task(self.scene)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        t = self.task
        self.single_action_space = spaces.Box(-1.0, 1.0, (t.k,), np.float32)
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (t.obs_dim,),
                                                   np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        N = self.num_envs
        # Copies are columns: W (m, N), Y (rows, N) (see TaskDynamics.advance_columns).
        self._W = np.zeros((t.w_size, N))
        self._Y = np.zeros((t.readout_T.shape[1], N))
        self._key = np.zeros(N, np.uint64)
        self._episode = np.zeros(N, np.uint64)
        self._t = np.zeros(N, np.int64)
        self._xi = np.zeros(N)
        self._noise = np.zeros((N, CHUNK))
        self._rows = np.arange(N)
        self._done = np.zeros(N, bool)
        self._seeded = False
        self._ones = np.ones(N, bool)
        self._renderer: Any = None
        self._obs_rows = np.ascontiguousarray(t.readout_T[:t.n, t.obs_slice].T)

    # -- helpers ----------------------------------------------------------------------
    def _start(self, idx: np.ndarray, z: np.ndarray | None = None) -> None:
        """Start a new episode for copies ``idx`` (their episode counters already set);
        ``z``: their first stream entries if already drawn."""
        t = self.task
        if z is None:
            x0, xi0, self._noise[idx] = t.initial(self._key[idx], self._episode[idx])
        else:
            x0, xi0, self._noise[idx] = t.initial_from_normals(z)
        self._t[idx] = 0
        self._xi[idx] = xi0
        self._W[:, idx] = 0.0
        self._W[:t.n, idx] = x0.T
        self._Y[:, idx] = 0.0
        self._Y[:t.n, idx] = x0.T

    def _renew(self, reset: np.ndarray, refill: np.ndarray) -> None:
        """New episodes for copies ``reset`` and the next noise chunk for ``refill``,
        drawn in one call (the per-call cost dominates at these sizes)."""
        t = self.task
        j = t.init_shapes.shape[0] + 1
        if reset.size:
            self._episode[reset] += np.uint64(1)
        rows = np.concatenate([reset, refill])
        starts = np.zeros(rows.size, np.int64)
        starts[reset.size:] = j + self._t[refill]
        z = noise.normals(self._key[rows], self._episode[rows], 0, starts, j + CHUNK)
        if refill.size:
            self._noise[refill] = z[reset.size:, :CHUNK]
        if reset.size:
            self._start(reset, z[:reset.size])

    def _observe(self, idx: np.ndarray | slice) -> np.ndarray:
        t = self.task
        obs = (self._obs_rows @ self._W[:t.n, idx]).T
        obs[:, -1] = self._xi[idx] * t.flow_scale
        return np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)

    # -- VectorEnv API ------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        N = self.num_envs
        if seed is not None:
            seeds = ([seed + i for i in range(N)] if isinstance(seed, (int, np.integer))
                     else list(seed))
            if len(seeds) != N:
                raise ValueError(f"seed must be an int or a list of {N} seeds, got {seed!r}")
            super().reset(seed=seeds[0] if seeds[0] is not None else None)
            rng_seeds = self.np_random.integers(2**62, size=N)
            fill = np.array([s if s is not None else int(r) for s, r in zip(seeds, rng_seeds)])
            self._key = noise.key_from_seed(fill)
            self._episode[:] = 0
            self._seeded = True
        elif not self._seeded:
            super().reset(seed=None)
            self._key = noise.key_from_seed(self.np_random.integers(2**62, size=N))
            self._episode[:] = 0
            self._seeded = True
        else:
            self._episode += np.uint64(1)
        self._start(self._rows)
        self._done[:] = False
        if options:
            self._override_start(options)
        return self._observe(slice(None)), {}

    def _override_start(self, options: dict[str, Any]) -> None:
        """``options``: ``"dtheta"`` (δθ on σ_1 … σ_n, shape (n,) or (num_envs, n)) and
        ``"flow"`` (v/v₀ − 1, scalar or (num_envs,)) replace the random start, as
        ``reset(options=...)`` of the single env does. Later autoresets are random."""
        t, N = self.task, self.num_envs
        unknown = set(options) - {"dtheta", "flow"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; "
                             "expected 'dtheta' and/or 'flow'")
        if "dtheta" in options:
            x = np.asarray(options["dtheta"], dtype=float)
            try:
                x = np.broadcast_to(x, (N, t.n))
            except ValueError:
                raise ValueError(f"options['dtheta'] must have shape ({t.n},) or "
                                 f"({N}, {t.n}), got {x.shape}") from None
            if not np.isfinite(x).all():
                raise ValueError("options['dtheta'] must be finite")
            self._W[:t.n, :] = x.T
            self._Y[:t.n, :] = x.T
        if "flow" in options:
            xi = np.asarray(options["flow"], dtype=float)
            try:
                xi = np.broadcast_to(xi, (N,))
            except ValueError:
                raise ValueError(f"options['flow'] must be a scalar or have shape ({N},), "
                                 f"got {xi.shape}") from None
            if not np.isfinite(xi).all():
                raise ValueError("options['flow'] must be finite")
            self._xi[:] = xi

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        t, sc = self.task, self.scene
        n, k = t.n, t.k
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, k):
            raise ValueError(f"actions must have shape {(self.num_envs, k)}, got {a.shape}")
        if not np.isfinite(a.sum()) and not np.isfinite(a).all():
            bad = np.nonzero(~np.isfinite(a).all(axis=1))[0]
            raise ValueError(f"actions must be finite; copies {bad[:10].tolist()} are not")
        W = self._W
        _clip(a.T, -1.0, 1.0, out=W[n:n + k])
        xi = self._xi
        d = xi * (2.0 + xi)
        steps = self._t
        xi_new = t.ou_decay * xi + t.ou_kick * self._noise[self._rows, steps % CHUNK]
        W[n + k] = d
        W[n + k + 1] = xi_new * t.flow_scale
        Y = t.advance_columns(W)
        cost_act = (t.cost_moment0 + 2.0 * Y[t.ga_index]
                    + np.einsum("ij,ij->j", W[n:n + k], Y[t.ha_slice]))
        head = t.head0 + Y[n - 1]
        cost_angle = sc.angle_weight * head * head
        cost = cost_act + cost_angle
        dev = Y[:2 * n].max(axis=0)
        steps += 1
        # A non-finite state makes dev NaN or inf (every δθ row enters the max), and
        # the cost depends on the action (checked finite) and the state only.
        terminated = ~(dev <= sc.max_deviation)
        truncated = (steps >= sc.horizon) & ~terminated
        reward = -np.minimum(cost / t.cost_ref, sc.reward_clip)
        if terminated.any():
            reward = np.where(terminated, -sc.reward_clip * (sc.horizon - steps + 1), reward)
            if not (np.isfinite(dev).all() and np.isfinite(cost).all()):
                Y = np.nan_to_num(Y, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
                cost = np.nan_to_num(cost, nan=0.0, posinf=0.0, neginf=0.0)
        obs = _clip(Y[t.obs_slice].T, -OBS_BOUND, OBS_BOUND).astype(np.float32)
        W[:n] = Y[:n]
        self._Y = Y
        flow = 1.0 + xi
        self._xi = xi_new
        info = {"cost": cost, "cost_actuation": cost_act, "cost_angle": cost_angle,
                "head_angle": head + sc.target_angle, "drag_force": t.drag_force(Y.T, d),
                "deviation": dev, "flow_speed": flow}

        # Noise chunks run out after CHUNK steps of an episode.
        at_end = steps % CHUNK == 0
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            prev = np.nonzero(self._done)[0]
            if prev.size:
                refill = np.nonzero(at_end & ~self._done)[0]
                self._renew(prev, refill)
                obs[prev] = self._observe(prev)
                reward[prev] = 0.0
                terminated[prev] = False
                truncated[prev] = False
                mask = ~self._done
            else:
                refill = np.nonzero(at_end)[0]
                if refill.size:
                    self._renew(prev, refill)
                mask = self._ones
            self._done = terminated | truncated
            for key in _INFO_KEYS:
                info["_" + key] = mask
        else:  # SAME_STEP
            ended = terminated | truncated
            done = np.nonzero(ended)[0]
            refill = np.nonzero(at_end & ~ended)[0]
            for key in _INFO_KEYS:
                info["_" + key] = self._ones
            if done.size:
                final = np.zeros(self.num_envs, dtype=object)
                final[:] = None
                for i in done:
                    final[i] = obs[i].copy()
                info["final_obs"] = final
                info["_final_obs"] = ended
            if done.size or refill.size:
                self._renew(done, refill)
            if done.size:
                obs[done] = self._observe(done)
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.task, "rgb_array")
        return self._renderer.draw(self._W[:self.task.n, 0], 1.0 + float(self._xi[0]))

    def close_extras(self, **kwargs: Any) -> None:
        self._renderer = None
