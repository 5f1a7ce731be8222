"""Native batched ``GardenEel-v1``: all copies step in one array operation.

``gym.make_vec("GardenEel-v1", num_envs=1024)`` builds :class:`GardenEelVectorEnv`
through the registered ``vector_entry_point``. Copies are columns. In linear mode a
step is two matrix products of W over the (m, num_envs) batch (the δθ₊ rows and the
read-out rows), written into the other of two buffers laid out by
:attr:`eelenv.dynamics.task.TaskDynamics.batch_layout`: the rows of the same
matrices the single env uses. The flow normal of every copy is drawn each step
from its episode's stream (:func:`eelenv.dynamics.noise.normal_at`); episode
starts come from a ring of pre-drawn ones per copy.

Seeding is per copy: ``reset(seed=s)`` seeds copy i with s + i (or pass a list),
and copy i then reproduces ``gym.make("GardenEel-v1").reset(seed=s + i)`` —
counter-based noise (:mod:`eelenv.dynamics.noise`) makes every copy's stream
independent of the batch. Autoreset: ``NEXT_STEP`` (Gymnasium's default: the
step after a copy ends resets it, returning its first observation with reward 0)
or ``SAME_STEP`` (reset at once; the last observation is in
``info["final_obs"]``, used by the SB3 adapter).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..dynamics import noise
from ..dynamics.outcome import drag_factor, finite_or_zero
from ..dynamics.task import OBS_BOUND, TaskDynamics, build_task
from ..scene import Scene, make_scene
from ..validation import check_int
from .arguments import check_action_dtype, check_reset_options, check_seed, horizon_kwargs

__all__ = ["GardenEelVectorEnv"]

#: Pre-drawn episode starts: 8 per copy up to 1024 copies, fewer (at least 2) beyond.
_POOL_ROWS = 8192

_INFO_KEYS = ("cost", "cost_actuation", "cost_angle", "head_angle", "drag_force",
              "deviation", "flow_speed")
#: The reach rung's info entries (w_r|r(1) − r*|² and |r(1) − r*|).
_REACH_INFO_KEYS = ("cost_reach", "distance")


#: The most copies of one batch (2²⁰: about 1 GB of buffers at the default size).
MAX_ENVS = 2**20


class GardenEelVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` copies of ``GardenEel-v1`` stepped as one batch.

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
        num_envs = check_int(num_envs, "num_envs", lo=1, hi=MAX_ENVS, exact=True)
        if max_episode_steps is not None:
            kwargs.update(horizon_kwargs(kwargs, max_episode_steps))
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
        lay = t.batch_layout
        # Copies are columns. Two buffers in the batched layout (TaskDynamics.batch_layout):
        # a step reads W = [δθ, a, d, f] from one and writes Y into the other.
        # Views are taken per step, never stored: a checkpoint (training.train.env_state)
        # copies these arrays one by one, which would cut stored views loose.
        self._Y = np.zeros((2, lay.rows, N))
        self._cur = 0
        self._key = np.zeros(N, np.uint64)
        self._episode = np.zeros(N, np.uint64)
        self._t = np.zeros(N, np.int64)
        self._xi = np.zeros(N)
        self._seed = np.zeros(N, np.uint64)  # stream seed of each copy's episode
        # noisy sensing: each copy's noise stream seed for its episode, set at its start
        # (derived from key and episode: not part of the state, rebuilt by set_state)
        self._sense_seed = np.zeros(N, np.uint64)
        # A ring of pre-drawn episode starts per copy: episode e sits in slot e % Q
        # and is there while e < pool_end (see _start).
        Q = self._pool_depth = int(np.clip(_POOL_ROWS // N, 2, 8))
        self._pool_end = np.zeros(N, np.uint64)
        self._pool_x0 = np.zeros((Q, N, t.n))
        self._pool_xi0 = np.zeros((Q, N))
        self._pool_seed = np.zeros((Q, N), np.uint64)
        self._pool_obs = np.zeros((Q, N, t.obs_dim), np.float32)
        self._done = np.zeros(N, bool)
        self._seeded = False
        self._ones = np.ones(N, bool)
        self._renderer: Any = None
        # The reach rung: each copy's head target r* is a function of (key, episode),
        # drawn where it is needed (TaskDynamics.targets), so no state holds it.
        self._reach = t.reach_center is not None
        # The product skips the zero slot rows: δθ₊ rows, then the read-out rows.
        self._M_state, self._M_read = lay.state_rows, lay.readout_rows

    # -- helpers ----------------------------------------------------------------------
    def _state(self) -> np.ndarray:
        """δθ of every copy, (n, N): a view of the current buffer."""
        return self._Y[self._cur, :self.task.n]

    def _start(self, idx: np.ndarray) -> np.ndarray:
        """Start a new episode for copies ``idx`` (their episode counters already set).
        Returns their observations.

        Starts come from a ring of pre-drawn ones per copy, topped up for every
        copy at once when a copy's ring runs dry: drawing ~100 starts a step one
        step at a time costs ~60 array operations a step, more than the product.
        A start depends on (seed, episode) only, so the ring changes no number."""
        ep = self._episode[idx]
        if not (ep < self._pool_end[idx]).all():
            nxt = self._episode + np.uint64(1)
            nxt[idx] = ep
            self._top_up(nxt)
        Q, N = self._pool_depth, self.num_envs
        flat = (ep % np.uint64(Q)).astype(np.intp) * N + idx  # slot-major rows
        x0 = self._pool_x0.reshape(Q * N, -1).take(flat, axis=0)
        self._seed[idx] = self._pool_seed.reshape(-1).take(flat)
        if self.task.sensing_sigma is not None:
            self._sense_seed[idx] = self.task.sensing_seed(self._key[idx], ep)
        self._t[idx] = 0
        self._xi[idx] = self._pool_xi0.reshape(-1).take(flat)
        self._state()[:, idx] = x0.T
        return self._pool_obs.reshape(Q * N, -1).take(flat, axis=0)

    def _top_up(self, nxt: np.ndarray) -> None:
        """Fill every copy's ring with episodes up to nxt + Q − 1 (nxt: the next
        episode each copy will start)."""
        t = self.task
        Q = np.uint64(self._pool_depth)
        first = np.maximum(self._pool_end, nxt)
        count = (nxt + Q - first).astype(np.intp)
        rows = np.repeat(np.arange(self.num_envs), count)
        within = np.arange(rows.size) - np.repeat(np.cumsum(count) - count, count)
        eps = np.repeat(first, count) + within.astype(np.uint64)
        seed = noise.stream_seed(self._key[rows], eps, 0)
        x0, xi0, _ = t.initial_from_normals(noise.normals_from_seed(seed, 0, t.flow_offset))
        slot = (eps % Q).astype(np.intp)
        self._pool_x0[slot, rows] = x0
        self._pool_xi0[slot, rows] = xi0
        self._pool_seed[slot, rows] = seed
        targets = t.targets(self._key[rows], eps) if self._reach else None
        sensed = (t.sensing_noise(t.sensing_seed(self._key[rows], eps), 0)[:, 0]
                  if t.sensing_sigma is not None else None)
        self._pool_obs[slot, rows] = self.task.observation(x0, xi0, targets, sensed)
        self._pool_end[:] = nxt + Q

    # -- VectorEnv API ------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        N = self.num_envs
        x_opt, xi_opt = check_reset_options(options, self.task.n, N)
        if seed is not None:
            if isinstance(seed, (list, tuple, np.ndarray)):
                seeds = [check_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
                if len(seeds) != N:
                    raise ValueError(f"seed must be an int or a list of {N} seeds, "
                                     f"got {len(seeds)}")
            else:
                first = check_seed(seed)
                check_seed(first + N - 1, "seed + num_envs − 1 (copy i is seeded seed + i)")
                seeds = [first + i for i in range(N)]
            super().reset(seed=seeds[0] if seeds[0] is not None else None)
            rng_seeds = self.np_random.integers(2**62, size=N)
            fill = np.array([s if s is not None else int(r) for s, r in zip(seeds, rng_seeds)])
            self._key = noise.key_from_seed(fill)
            self._episode[:] = 0
            self._pool_end[:] = 0
            self._seeded = True
        elif not self._seeded:
            super().reset(seed=None)
            self._key = noise.key_from_seed(self.np_random.integers(2**62, size=N))
            self._episode[:] = 0
            self._pool_end[:] = 0
            self._seeded = True
        else:
            self._episode += np.uint64(1)
        obs = self._start(np.arange(N))
        self._done[:] = False
        if x_opt is not None:
            self._state()[:] = x_opt.T
        if xi_opt is not None:
            self._xi[:] = xi_opt
        if options:
            t = self.task
            sensed = (t.sensing_noise(self._sense_seed, 0)[:, 0]
                      if t.sensing_sigma is not None else None)
            obs = t.observation(self._state().T, self._xi,
                                self._targets() if self._reach else None, sensed)
        return obs, {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        t, sc = self.task, self.scene
        n, k = t.n, t.k
        a = self._checked_actions(actions)
        cur = self._cur
        m = n + k + 2
        Yc, Yn = self._Y[cur], self._Y[1 - cur]
        W = Yc[:m]
        Wa = W[n:n + k]
        np.clip(a.T, -1.0, 1.0, out=Wa)
        xi = self._xi
        d = W[n + k]
        np.copyto(d, drag_factor(xi))
        steps = self._t
        z = noise.normal_at(self._seed, steps + t.flow_offset)
        xi_new = t.ou_decay * xi + t.ou_kick * z
        # the flow entry: the next step's speed, or (flow_sensing "last") this step's
        np.multiply(xi if t.flow_lagged else xi_new, t.flow_scale, out=W[n + k + 1])
        x_new = Yn[:n]
        if t.step_matrix_T is not None:
            np.dot(self._M_state, W, out=x_new)
            np.dot(self._M_read, W, out=Yn[m:])
        else:
            self._nonlinear(W, Yn)
        lay = t.batch_layout
        obs_rows = Yn[lay.obs_slice]
        tail = Yn[lay.tail_slice]
        dev = np.abs(x_new).max(axis=0)
        reach = 0.0
        if self._reach:  # |r(1) − r*|² of the posture after the step
            targets = self._targets()
            head_xy = t.head_position(x_new.T) - targets
            reach = np.einsum("ij,ij->i", head_xy, head_xy)
        # the loss measure: max|δθ₊|, or how inadmissible the shape is (threshold 0)
        loss = dev if sc.termination == "deviation" else t.inadmissibility(x_new.T)
        # steps after this one: what the "cost" reward (GardenEel-v0) charges on a loss
        left = sc.horizon - 1 - steps if t.outcome.cost_reward else 0
        cost, cost_act, cost_angle, cost_reach, head, held, reward = t.outcome(
            tail[lay.tail_ga], np.einsum("ij,ij->j", Wa, tail[lay.tail_ha]), x_new[n - 1],
            loss, np, reach, left)
        terminated = ~held
        steps += 1
        # A non-finite state makes dev NaN or inf (every δθ row enters the max): not
        # held, so terminated with reward 0; zero it so that nothing non-finite
        # reaches the observation or the next start.
        if not dev.max() < 1e100:
            np.nan_to_num(Yn, copy=False, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
            cost, cost_act, cost_angle, cost_reach, head, reach = finite_or_zero(
                cost, cost_act, cost_angle, cost_reach, head, reach)
        truncated = np.greater(steps >= sc.horizon, terminated)  # and not terminated
        if t.sensing_sigma is not None:  # the measurement noise of this observation
            obs_rows += t.sensing_noise(self._sense_seed, steps)[:, 0].T
        np.clip(obs_rows, -OBS_BOUND, OBS_BOUND, out=obs_rows)
        if self._reach:
            obs = np.empty((self.num_envs, t.obs_dim), np.float32)
            obs[:, :t.readout_dim] = obs_rows.T
            obs[:, t.readout_dim:] = t.target_observation(targets)
        else:
            obs = obs_rows.T.astype(np.float32, order="C")
        self._cur = 1 - cur
        flow = 1.0 + xi
        self._xi = xi_new
        if t.step_matrix_T is not None:
            drag = t.linear_drag(d, tail[lay.tail_drag])
        else:
            drag = t.drag_force(x_new.T, d)  # exact: reads δθ₊ only in nonlinear mode
        info = {"cost": cost, "cost_actuation": cost_act, "cost_angle": cost_angle,
                "head_angle": head + sc.target_angle, "drag_force": drag,
                "deviation": dev, "flow_speed": flow}
        keys = _INFO_KEYS
        if self._reach:
            info["cost_reach"], info["distance"] = cost_reach, np.sqrt(reach)
            keys = _INFO_KEYS + _REACH_INFO_KEYS

        self._autoreset(obs, reward, terminated, truncated, info, keys)
        return obs, reward, terminated, truncated, info

    def _checked_actions(self, actions: Any) -> np.ndarray:
        """The batch's actions as a float array of shape (N, k), finite, after a reset;
        else the error naming them."""
        a = actions if isinstance(actions, np.ndarray) else np.asarray(actions)
        if a.dtype.kind != "f":  # (the clip in step casts floats)
            check_action_dtype(a, "actions")
            a = a.astype(np.float64)
        if not self._seeded:
            raise gym.error.ResetNeeded("call reset() before step()")
        N, k = self.num_envs, self.task.k
        if a.shape != (N, k):
            raise ValueError(f"actions must have shape {(N, k)}, got {a.shape}")
        if not np.isfinite(a.sum()) and not np.isfinite(a).all():
            bad = np.nonzero(~np.isfinite(a).all(axis=1))[0]
            raise ValueError(f"actions must be finite; copies {bad[:10].tolist()} are not")
        return a

    def _autoreset(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
                   truncated: np.ndarray, info: dict[str, Any], keys: tuple[str, ...]
                   ) -> None:
        """Gymnasium's autoreset of the copies whose episode ended, in place: NEXT_STEP,
        the copies that ended on the previous step start anew now (their reward 0, not
        done); SAME_STEP, the copies ending now start anew, their last observation in
        ``info["final_obs"]``. Sets the info keys' masks."""
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            prev = np.nonzero(self._done)[0]
            if prev.size:
                self._episode[prev] += np.uint64(1)
                obs[prev] = self._start(prev)
                reward[prev] = 0.0
                terminated[prev] = False
                truncated[prev] = False
                mask = ~self._done
            else:
                mask = self._ones
            self._done = terminated | truncated
            for key in keys:
                info["_" + key] = mask
        else:  # SAME_STEP
            ended = terminated | truncated
            done = np.nonzero(ended)[0]
            for key in keys:
                info["_" + key] = self._ones
            if done.size:
                final = np.zeros(self.num_envs, dtype=object)
                final[:] = None
                for i in done:
                    final[i] = obs[i].copy()
                info["final_obs"] = final
                info["_final_obs"] = ended
                self._episode[done] += np.uint64(1)
                obs[done] = self._start(done)

    def _nonlinear(self, W: np.ndarray, Y: np.ndarray) -> None:
        """Nonlinear mode: δθ₊ by the ETD2RK step into ``Y``'s state rows, a, d, f
        into its slots, then the read-out of that W into the rows after."""
        t = self.task
        n, k = t.n, t.k
        m = n + k + 2
        assert t.propagator is not None
        Y[n:m] = W[n:]
        t.propagator.advance(W[:n], np.dot(t.moment_integral, W[n:n + k]), W[n + k], Y[:n])
        np.dot(self._M_read, Y[:m], out=Y[m:])

    @property
    def dtheta(self) -> np.ndarray:
        """Current δθ of every copy on σ_1 … σ_n, shape (num_envs, n) (a copy)."""
        return self._state().T.copy()

    @property
    def flow_deviation(self) -> np.ndarray:
        """Current flow deviation ξ of every copy (the flow speed is 1 + ξ), shape
        (num_envs,) (a copy): the hidden state an observer of the current estimates."""
        return self._xi.copy()

    def _targets(self) -> np.ndarray:
        """Every copy's head target r* for its current episode, (N, 2)."""
        return self.task.targets(self._key, self._episode)

    @property
    def target(self) -> np.ndarray | None:
        """Every copy's head target r*, shape (num_envs, 2) (reach rung; None otherwise)."""
        return self._targets() if self._reach else None

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.task, "rgb_array")
        return self._renderer.draw(self._state()[:, 0].copy(), 1.0 + float(self._xi[0]),
                                   self._targets()[0] if self._reach else None)

    def close_extras(self, **kwargs: Any) -> None:
        self._renderer = None

    def get_state(self) -> Any:
        """The env's whole mutable state as a frozen :class:`~eelenv.envs.state.EnvState`
        (copies: stepping on changes nothing in it)."""
        from .state import VECTOR_STATE_FIELDS, EnvState, generator_to_json

        arrays: dict[str, Any] = {}
        for name, attr in VECTOR_STATE_FIELDS.items():
            if name == "np_random":
                arrays[name] = np.array(generator_to_json(self._np_random))
            elif name == "cur":
                arrays[name] = np.array(self._cur, np.int64)
            elif name == "seeded":
                arrays[name] = np.array(self._seeded, bool)
            else:
                arrays[name] = getattr(self, attr)
        return EnvState(arrays=arrays)

    def set_state(self, state: Any) -> None:
        """Restore :meth:`get_state`. The version, names, shapes and dtypes are checked
        against this env (and the buffer index and generator state parsed) before
        anything is changed; ``ValueError`` names what does not fit."""
        from .state import VECTOR_STATE_FIELDS, EnvState, generator_from_json

        if not isinstance(state, EnvState):
            raise ValueError(f"state must be an EnvState, got {type(state).__name__}")
        mine = self.get_state()
        expected = {k: v for k, v in mine.layout().items() if k != "np_random"}
        given = state.layout().get("np_random")  # a JSON string of any length
        expected["np_random"] = ((), given[1]) if given and given[1][1:2] == "U" else ((), "<U")
        state.check_fits(expected)
        cur = int(state.arrays["cur"])
        if cur not in (0, 1):
            raise ValueError(f"env state cur must be 0 or 1, got {cur}")
        gen = generator_from_json(str(state.arrays["np_random"]))
        for name, attr in VECTOR_STATE_FIELDS.items():
            if name not in ("np_random", "cur", "seeded"):
                setattr(self, attr, np.array(state.arrays[name], copy=True))
        self._cur, self._seeded = cur, bool(state.arrays["seeded"])
        if self.task.sensing_sigma is not None:
            self._sense_seed = self.task.sensing_seed(self._key, self._episode)
        self._np_random = gen
