"""The hindsight ceiling's common pieces: an episode's realised flow, the result of one
episode, the a priori bounds, and the scene and task of a name (the ceiling's
problems, :mod:`eelenv.baselines.ceiling`)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics import noise
from eelenv.dynamics.outcome import drag_factor
from eelenv.dynamics.task import TaskDynamics, build_task
from eelenv.scene import Scene

Array = NDArray[np.float64]

#: The held range is tightened by this (rad) in the solves, so that the actions
#: replayed through the env hold the steps planned (the solver's ~1e-10 violation
#: of an active bound would lose them); the upper bound is on the exact range.
MARGIN = 1e-8
#: Largest gap (upper bound − return, in return units) labelled "optimal".
GAP_TOL = 1e-5

# -- the realised episode -------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EpisodeFlow:
    """The env's episode of one seed: start shape, flow and drag factor per step.

    Attributes
    ----------
    seed : int
    x0 : ndarray (n,)
        δθ at the start (σ_1 … σ_n).
    xi : ndarray (H + 1,)
        ξ_t = v/v₀ − 1 during step t (ξ_H: after the last step).
    d : ndarray (H,)
        d_t = ξ_t (2 + ξ_t), the drag factor held over step t.
    target : ndarray (2,) or None
        The head target r* of the episode (reach rung; None without one).
    """

    seed: int
    x0: Array
    xi: Array
    d: Array
    target: Array | None = None


def check_seed(seed: object) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not 0 <= int(seed) < 2**64:
        raise ValueError(f"seed must be in [0, 2**64), got {seed!r}")
    return int(seed)


def episode_flow(task: TaskDynamics, seed: int) -> EpisodeFlow:
    """The first episode of ``reset(seed=seed)``: the task's own start
    (:meth:`TaskDynamics.initial`) and flow normals, the flow stepped as the env
    steps it (``ou_decay·ξ + ou_kick·z``, the same floating-point operations), and on
    the reach rung the head target it draws (:meth:`TaskDynamics.targets`)."""
    seed = check_seed(seed)
    H = task.scene.horizon
    key, episode = noise.key_from_seed(seed), np.zeros(1, dtype=np.uint64)
    x0, xi0, z = task.initial(key, episode, flow_steps=H)
    target = (None if task.reach_center is None
              else np.array(task.targets(np.atleast_1d(key), episode)[0]))
    xi = np.empty(H + 1)
    xi[0] = float(xi0[0])
    decay, kick = task.ou_decay, task.ou_kick
    zs = z[0].tolist()
    for t in range(H):
        xi[t + 1] = decay * xi[t] + kick * zs[t]
    return EpisodeFlow(seed=seed, x0=np.array(x0[0]), xi=xi, d=drag_factor(xi[:H]),
                       target=target)


# -- the result -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Ceiling:
    """The hindsight ceiling of one episode (see the module docstring).

    Attributes
    ----------
    seed : int
    episode_return : float
        The return of :attr:`actions` replayed through the env's step (a lower bound
        on the optimum, achieved). ``"return"`` in the files.
    upper_bound : float
        A certified upper bound on the return of any action sequence (exact dual
        bound; for nonlinear rungs, which have none, NaN).
    cost_rate : float
        ``cost_rate_of_return(episode_return)``: the benchmark's cost rate.
    held_steps : int
        Steps held by the replay (the horizon: never lost).
    actions : ndarray (H, k)
        The optimal action sequence as applied by the replay (in the box; after the
        loss, zeros). Open loop it reproduces the return in exact arithmetic; on an
        unstable base, replayed open loop in floating point over a long horizon it
        drifts (rounding grows by |μ|^t): track :attr:`states` instead.
    states : ndarray (T + 1, n)
        The plan's states x*_0 … x*_T (T the steps planned held).
    status : str
        What was solved and proven, e.g. ``"held: Solved"`` or ``"lost at 212:
        Solved; 213 infeasible (certified); 9 loss times solved"``.
    primal_objective, dual_objective : float
        The solver's own primal and dual objectives of the chosen W(T), as returns
        (Σ r_t): the solver's gap, beside the certified one.
    duality_gap : float
        upper_bound − episode_return (≥ 0 up to rounding).
    label : str
        ``"optimal"`` (certified within :data:`GAP_TOL`) or ``"best known"``.
    max_clip_ratio : float
        max_t c_t/(C c_ref) over the replay's held steps (< 1: the clip is slack).
    clip_bound : float
        The a priori bound of the same over every held step of every action sequence
        (:func:`clip_bound`).
    loss_times : tuple of int
        The T whose W(T) was solved (one, the horizon, when the episode is held).
    kkt_residual : float
        The solver's largest primal/dual residual of the chosen solve.
    seconds : float
    """

    seed: int
    episode_return: float
    upper_bound: float
    cost_rate: float
    held_steps: int
    actions: Array = field(repr=False)
    states: Array = field(repr=False)
    status: str
    primal_objective: float
    dual_objective: float
    duality_gap: float
    label: str
    max_clip_ratio: float
    clip_bound: float
    loss_times: tuple[int, ...]
    kkt_residual: float
    seconds: float

    def record(self) -> dict[str, Any]:
        """The file entry: every field but the actions (recomputed by :func:`ceiling`)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
             if f.name not in ("actions", "states", "episode_return")}
        d["return"] = self.episode_return
        d["loss_times"] = list(self.loss_times)
        return d


# -- the a priori bounds --------------------------------------------------------------------
def actuation_extremes(task: TaskDynamics) -> tuple[float, float]:
    """(min, max) of c_M0 + 2g·a + a·(H a) over the box |a| ≤ 1: the max at a vertex
    (convex), the min by the box QP's active sets."""
    ls = task.linear_step()
    H, g, c0 = ls.H, ls.g, task.outcome.cost_moment0
    V = np.array(list(itertools.product((-1.0, 1.0), repeat=task.k)))
    hi = float((c0 + 2.0 * V @ g + np.einsum("ij,jk,ik->i", V, H, V)).max())
    lo = float(box_qp_min(2.0 * H, 2.0 * g[None, :])[0]) + c0
    return lo, hi


def clip_bound(task: TaskDynamics) -> float:
    """max c_t/(C c_ref) over every held step of every action sequence: the box's
    largest actuation cost (at a vertex) plus w_θ(|h₀| + max_deviation)², over C c_ref.
    Below 1, the reward's clip never binds on a held step (module docstring, 1).

    ``inf`` where that sum bounds nothing: a reach target (its distance term is not in
    it) or admissible termination (max_deviation is not the held range there)."""
    if task.reach_center is not None or task.scene.termination != "deviation":
        return math.inf
    o = task.outcome
    _, hi = actuation_extremes(task)
    head = o.angle_weight * (abs(o.head0) + task.scene.max_deviation) ** 2
    return (hi + head) / (o.reward_clip * o.cost_ref)


def box_qp_min(P: Array, C: Array) -> Array:
    """min over a ∈ [−1, 1]^k of ½ a·(P a) + c·a for each row c of ``C`` (P ≻ 0):
    every active set (each coordinate at −1, +1 or free) gives a candidate, and the
    least feasible candidate is the minimum (the minimiser's own active set is among
    them; a convex QP's KKT point is its minimum)."""
    k = P.shape[0]
    best = np.full(C.shape[0], np.inf)
    for pat in itertools.product((-1.0, 0.0, 1.0), repeat=k):
        p = np.array(pat)
        F, X = p == 0.0, p != 0.0
        a = np.zeros_like(C)
        a[:, X] = p[X]
        ok = np.ones(C.shape[0], dtype=bool)
        if F.any():
            rhs = -C[:, F] - a[:, X] @ P[np.ix_(X, F)]
            a[:, F] = np.linalg.solve(P[np.ix_(F, F)], rhs.T).T
            ok = (np.abs(a[:, F]) <= 1.0 + 1e-12).all(axis=1)
            np.clip(a, -1.0, 1.0, out=a)
        val = 0.5 * np.einsum("ij,jk,ik->i", a, P, a) + np.einsum("ij,ij->i", C, a)
        best = np.where(ok & (val < best), val, best)
    return best


def scene_and_name(scene: Scene | str) -> tuple[Scene, str]:
    """A Scene and its name from a Scene, a scene name or a rung id."""
    from eelenv.tasks import preset_name, rung_of, scene_of

    if isinstance(scene, Scene):
        return scene, preset_name(scene) or "custom"
    if isinstance(scene, str):
        try:
            name = rung_of(scene).scene
        except ValueError:
            name = scene
        try:
            return scene_of(name), name
        except ValueError:
            raise ValueError(f"scene must be a Scene, a scene name or a ladder id, got "
                             f"{scene!r}") from None
    raise ValueError(f"scene must be a Scene, a scene name or a ladder id, got "
                     f"{type(scene).__name__}")


_TASKS: dict[Scene, TaskDynamics] = {}


def task_of(sc: Scene) -> TaskDynamics:
    """The scene's task, built once per process and scene."""
    t = _TASKS.get(sc)
    if t is None:
        t = _TASKS[sc] = build_task(sc)
    return t
