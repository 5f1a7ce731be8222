"""The "best known" hindsight ceiling of a nonlinear rung: the best of the passive,
expert and shipped learned episodes, refined by the episode NLP
(:mod:`eelenv.baselines.shooting`), longer holds tried, every plan replayed in the env
(the module docstring of :mod:`eelenv.baselines.ceiling`, nonlinear rungs)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.dynamics.outcome import cost_rate_of_return
from eelenv.scene import Scene

from .episode import Array, Ceiling, clip_bound, episode_flow, scene_and_name, task_of

#: The held range is tightened by this (rad) in the nonlinear plans (the replay
#: through the env is what counts; a plan lost earlier in the replay is re-solved
#: with :data:`NL_RETRY_MARGIN`).
NL_MARGIN = 1e-6
NL_RETRY_MARGIN = 2e-2
#: Solves a nonlinear episode may spend trying to hold longer than its best start.
EXTEND_TRIES = 3


class _Recorder:
    """A policy wrapper that records, per step and copy, the true state before the
    action and the action the env applies (clipped to the box); the state after the
    last step is left to the caller (row H of ``states``)."""

    def __init__(self, policy: Any, N: int, H: int, n: int, k: int) -> None:
        self.policy = policy
        self.states = np.zeros((N, H + 1, n))
        self.actions = np.zeros((N, H, k))
        self._t = 0
        self._env: Any = None

    def bind_env(self, env: Any) -> None:
        self._env = env
        if hasattr(self.policy, "bind_env"):
            self.policy.bind_env(env)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Array, Any]:
        a, state = self.policy.predict(obs, state, episode_start=episode_start,
                                       deterministic=deterministic)
        t = self._t
        a = np.clip(np.asarray(a, dtype=float).reshape(self.actions.shape[0], -1), -1.0, 1.0)
        self.states[:, t] = self._env.dtheta
        self.actions[:, t] = a
        self._t += 1
        return a, state


def start_policies(sc: Scene, skip: Sequence[str] = (), extra: Sequence[str | Path] = ()
                   ) -> dict[str, Any]:
    """The policies whose episodes start the nonlinear search: passive, the rung's
    expert (its shipped tuned β), the comparison's proprioceptive law, LQR and MPC
    (their shipped tuned gain and β), and the learned policy and expert clone shipped
    for the rung, so that the ceiling is at least every one of them by construction.
    ``skip``: labels not to build. ``extra``: policy files (an SB3 ``.zip`` with its
    sidecar, or a clone's ``.npz``) that start it too, each labelled by its file name:
    e.g. the policy shipped for another version of the same task (Gusts-v0's SAC on
    Gusts-v1, which has none of its own)."""
    from eelenv.policies import shipped_clone_path, shipped_policy_path
    from eelenv.tasks import preset_name

    from ..controllers import NotApplicable
    from ..references import build_controller, shipped_label, shipped_references, tuned_parameters
    from ..report import CLONE
    from ..rollout import DEFAULT_SEEDS

    refs = shipped_references(sc, list(DEFAULT_SEEDS)[:1])
    tuned = refs["tuned"] if refs is not None else tuned_parameters(sc)[0]
    labels = ["passive", "expert", "proprioceptive", "lqr", "mpc"]
    if tuned.get("proprioceptive_gain") is None:
        labels.remove("proprioceptive")
    name = preset_name(sc)
    if name is not None:
        if shipped_policy_path(name).exists():
            labels.append(shipped_label(name))
        if shipped_clone_path(name).exists():
            labels.append(CLONE)
    unknown = sorted(set(skip) - {*labels, "proprioceptive", CLONE})
    if unknown:
        raise ValueError(f"skip: no start policy named {unknown} (the starts: {labels})")
    out: dict[str, Any] = {}
    for path in map(Path, extra):
        if not path.is_file():
            raise ValueError(f"extra: no policy file {path}")
        if path.name in labels or path.name in out:
            raise ValueError(f"extra: {path.name!r} names a start twice")
        try:
            out[path.name] = build_controller(sc, str(path), tuned, name)
        except ImportError as e:
            raise RuntimeError(f"extra: {path} cannot be built here ({e}; SB3 policies "
                               "need the [rl] extra)") from e
    for label in labels:
        if label in skip:
            continue
        try:
            out[label] = build_controller(sc, label, tuned, name)
        except NotApplicable:
            continue
        except ImportError as e:
            raise RuntimeError(f"the ceiling of {name or 'this scene'!r} starts from "
                               f"{label!r}, which cannot be built here ({e}; the shipped "
                               "policies need the [rl] extra, MPC and the expert casadi)"
                               ) from e
    return out


def start_episodes(sc: Scene, seeds: Sequence[int], skip: Sequence[str] = (),
                   extra: Sequence[str | Path] = ()) -> dict[str, dict[str, Array]]:
    """Per start policy (:func:`start_policies` with ``skip`` and ``extra``): the return,
    held steps, largest c/(C c_ref) of a held step, states and actions of each seed
    (one batched rollout of the env per policy,
    :func:`~eelenv.baselines.scoring.episode_metrics`)."""
    from ..rollout import episode_metrics

    task = task_of(sc)
    N, H = len(seeds), sc.horizon
    scale = task.outcome.reward_clip * task.outcome.cost_ref
    out = {}
    for label, pol in start_policies(sc, skip, extra).items():
        rec = _Recorder(pol, N, H, task.n, task.k)
        r = episode_metrics(rec, sc, seeds)
        held = (r["steps"] - r["failed"]).astype(int)
        out[label] = {"return": np.asarray(r["return"], dtype=float), "held": held,
                      "worst": np.asarray(r["max_cost"]) / scale,
                      "states": rec.states, "actions": rec.actions}
    return out


class _PlanTracker:
    """A policy that plays a plan on one copy: ``actions`` (T rows, clipped to the box,
    zeros after), each corrected by −K(x_t − x*_t) toward the planned ``states`` when
    a ``gain`` K is given; it records the actions it applies."""

    name = "plan"

    def __init__(self, actions: Array, states: Array | None, gain: Array | None,
                 H: int, k: int) -> None:
        self.plan = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)
        self.states, self.gain = states, gain
        self.applied = np.zeros((H, k))
        self._t = 0
        self._env: Any = None

    def bind_env(self, env: Any) -> None:
        self._env = env

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Array, Any]:
        t = self._t
        a = self.plan[t] if t < self.plan.shape[0] else np.zeros(self.applied.shape[1])
        if self.states is not None and self.gain is not None and t < self.states.shape[0]:
            a = np.clip(a - self.gain @ (self._env.dtheta[0] - self.states[t]), -1.0, 1.0)
        self.applied[t] = a
        self._t += 1
        return a[None, :], state


def replay_nonlinear(sc: Scene, seed: int, actions: Array, states: Array | None = None,
                     gain: Array | None = None) -> tuple[float, int, float, Array]:
    """The plan ``actions`` (T ≤ H rows, zeros after) played in the env itself (one
    episode of :func:`~eelenv.baselines.scoring.episode_metrics`, ``reset(seed=seed)``),
    tracking the planned ``states`` with ``gain`` when given. Returns (return, held
    steps, max c/(C c_ref) over the held steps, actions applied; zeros after a loss)."""
    from ..rollout import episode_metrics

    task = task_of(sc)
    o = task.outcome
    tracker = _PlanTracker(actions, states, gain, sc.horizon, task.k)
    r = episode_metrics(tracker, sc, [int(seed)])
    held = int(r["steps"][0] - r["failed"][0])
    return (float(r["return"][0]), held, float(r["max_cost"][0]) / (o.reward_clip * o.cost_ref),
            tracker.applied)


def nonlinear_episode(sc: Scene, seed: int, starts: dict[str, dict[str, Any]], nlp: Any,
                       gain: Array, cb: float) -> Ceiling:
    """The "best known" ceiling of one episode from its start episodes ``starts`` (label →
    return, held steps, worst clip ratio, states, actions): refine the longest hold, then try longer
    holds (module docstring, nonlinear rungs)."""
    t0 = time.perf_counter()
    task = task_of(sc)
    H, k = sc.horizon, task.k
    ep = episode_flow(task, seed)
    # candidates: (return, held, worst clip ratio, applied actions, states, what, kkt,
    # planned return)
    cands = []
    for label, st in starts.items():
        held = int(st["held"])
        X = st["states"][:held + 1].copy()
        if held >= H:  # the state after the last step (the recorder sees those before)
            p = task.propagator
            X[H] = p.step(X[H - 1:H], st["actions"][H - 1:H] @ task.actuators.T,
                          ep.d[H - 1:H])[0]
        # the recorder keeps what the batched rollout asked of a copy after its loss (its
        # next episode): the applied actions end at the loss, zeros after
        A = st["actions"].copy()
        A[held + 1:] = 0.0
        cands.append((float(st["return"]), held, float(st["worst"]), A, X, label,
                      math.nan, math.nan))
    notes: list[str] = []
    solved: list[int] = []

    def attempt(T: int, A: Array, X: Array) -> bool:
        A = np.vstack([A[:T], np.zeros((max(0, T - A.shape[0]), k))])
        X = np.vstack([X[:T + 1], np.repeat(X[-1:], max(0, T + 1 - X.shape[0]), 0)])
        for margin in (NL_MARGIN, NL_RETRY_MARGIN):
            r = nlp.solve(T, ep.x0, ep.d, A, X, margin=margin, target=ep.target)
            solved.append(T)
            if not r.success:
                notes.append(f"T={T}: {r.status}")
                return False
            ret, held, worst, applied = replay_nonlinear(sc, seed, r.actions, r.states, gain)
            how = ""
            if held < T:  # the base's gain may not track it far from the base: open loop
                got = replay_nonlinear(sc, seed, r.actions)
                if (got[1], got[0]) > (held, ret):
                    (ret, held, worst, applied), how = got, " (open loop)"
            cands.append((ret, held, worst, applied, r.states, f"NLP T={T}{how}",
                          r.kkt_residual, nlp.planned_return(r)))
            if held >= T:
                notes.append(f"T={T}: {r.status}, held in the replay")
                return True
        notes.append(f"T={T}: {r.status}, lost at {held} in the replay")
        return False

    first = max(cands, key=lambda c: (c[1], c[0]))
    lo = first[1]  # the longest hold found
    if lo > 0:
        attempt(lo, first[3], first[4])
    hi, tries = H + 1, 0  # hi: the shortest hold that failed
    while tries < EXTEND_TRIES and lo < H and hi - lo > 1:
        T = H if hi > H else (lo + hi) // 2
        base = max(cands, key=lambda c: (min(c[1], T), c[0]))
        tries += 1
        if attempt(T, base[3], base[4]):
            lo = T
        else:
            hi = T
    ret, held, worst, acts, states, what, kkt, planned = max(cands, key=lambda c: c[0])
    status = (("held" if held >= H else f"lost at {held}")
              + f": best of {', '.join(starts)} and {len(solved)} NLP solve(s): {what}"
              + "".join(f"; {n}" for n in notes))
    return Ceiling(seed=int(seed), episode_return=float(ret), upper_bound=math.nan,
                   cost_rate=float(cost_rate_of_return(ret, H, sc.reward_clip)),
                   held_steps=int(held), actions=acts, states=states, status=status,
                   primal_objective=float(planned), dual_objective=math.nan,
                   duality_gap=math.nan, label="best known", max_clip_ratio=float(worst),
                   clip_bound=float(cb), loss_times=tuple(sorted(set(solved))),
                   kkt_residual=float(kkt), seconds=time.perf_counter() - t0)


def nonlinear_ceilings(sc: Scene, seeds: Sequence[int], show: bool,
                        done: Callable[[Ceiling], None] | None = None) -> list[Ceiling]:
    """The "best known" ceilings of a nonlinear scene (module docstring, nonlinear
    rungs): the start episodes batched over the seeds, then each episode."""
    from eelenv.progress import progress

    from ..model import linear_model
    from ..shooting import EpisodeNLP

    task = task_of(sc)
    t0 = time.perf_counter()
    starts = start_episodes(sc, seeds)
    per_start = (time.perf_counter() - t0) / len(seeds)
    nlp = EpisodeNLP(task)
    gain = np.array(linear_model(task).lqr.K[:, :task.n])
    cb = clip_bound(task)
    out = []
    with progress(total=len(seeds), desc=f"ceiling {scene_and_name(sc)[1]} (best known)",
                  unit="episode", enabled=show) as bar:
        for i, seed in enumerate(seeds):
            mine = {label: {key: v[i] for key, v in st.items()} for label, st in starts.items()}
            c = nonlinear_episode(sc, seed, mine, nlp, gain, cb)
            out.append(dataclasses.replace(c, seconds=c.seconds + per_start))
            if done is not None:
                done(out[-1])
            bar.update(1)
    return out


def raised_to_starts(sc: Scene, records: dict[int, dict[str, Any]], skip: Sequence[str],
                     extra: Sequence[str | Path] = ()
                     ) -> tuple[dict[int, dict[str, Any]], dict[int, str]]:
    """``records`` (seed → a file's record) raised to the episodes of the start policies
    not in ``skip`` (those a file was computed with) and of the policy files ``extra``
    (:func:`start_policies`): where such an episode returns
    more than its record, it becomes the record ("best known" still, its NLP solves
    kept in the status). Returns (records, seed → the start that raised it). For a file
    computed before a start joined :func:`start_policies`."""
    seeds = sorted(records)
    H = sc.horizon
    starts = start_episodes(sc, seeds, skip, extra)
    out, raised = dict(records), {}
    for i, seed in enumerate(seeds):
        rec = records[seed]
        best = max(starts, key=lambda k: starts[k]["return"][i])
        ret = float(starts[best]["return"][i])
        if ret <= rec["return"]:
            continue
        held = int(starts[best]["held"][i])
        solves = rec["status"].split(": ", 1)[1].split(" NLP solve(s)", 1)[0]
        notes = "".join(f"; {n}" for n in rec["status"].split("; ")[1:])
        out[seed] = {**rec, "return": ret, "held_steps": held,
                     "cost_rate": float(cost_rate_of_return(ret, H, sc.reward_clip)),
                     "max_clip_ratio": float(starts[best]["worst"][i]),
                     "primal_objective": math.nan, "kkt_residual": math.nan,
                     "status": (("held" if held >= H else f"lost at {held}")
                                + f": {solves} NLP solve(s), then "
                                f"{', '.join(starts)}: {best}" + notes)}
        raised[seed] = best
    return out, raised
