"""The one rollout and what it measures: the one episode loop (:func:`play`, a
policy on a single or batched env, step by step), every controller on the same seeded
episodes, as one batch on the native batched env (:func:`episode_metrics`), summed up
as a :class:`Score` (:func:`summarise`), normalised against references
(:func:`normalise`), and tuned on the training seeds (:func:`tune`).

The metrics are listed in :mod:`eelenv.baselines.scoring`, whose
:func:`~eelenv.baselines.scoring.evaluate` adds the shipped references and the ceiling
to :func:`measure`. This module needs
neither, so the references, the ceiling and the experts' tuning use it without a
circle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.outcome import cost_rate_of_return
from eelenv.scene import Scene

Array = NDArray[np.float64]

__all__ = ["DEFAULT_SEEDS", "RECOVERY_FRACTION", "TRAIN_SEEDS", "Score", "Transition",
           "as_policy", "bootstrap_ci", "ceiling_fraction", "episode_metrics",
           "growth_rate_of", "kick_metrics", "measure",
           "merge_metrics", "normalise", "play", "score_of", "summarise", "tune"]

#: Held-out evaluation seeds (training and tuning never use them).
DEFAULT_SEEDS = tuple(range(1_000_000, 1_000_032))
#: Seeds for tuning gains (disjoint from DEFAULT_SEEDS).
TRAIN_SEEDS = tuple(range(0, 16))


@dataclass
class Score:
    """Scores of one controller on one scene (see the module docstring)."""

    name: str
    episodes: int
    cost_rate: float
    cost_rate_std: float
    cost_actuation: float
    cost_angle: float
    head_angle_error: float
    drag_force: float
    survival: float
    time_to_failure: float
    recovery_time: float
    recovered: float
    growth_rate: float | None
    seconds: float
    score: float = math.nan
    score_ci: tuple[float, float] = (math.nan, math.nan)
    cost_rate_ci: tuple[float, float] = (math.nan, math.nan)
    status: str = "ok"
    note: str = ""
    episode_costs: list[float] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    episode_held: list[bool] = field(default_factory=list)
    ceiling_fraction: float = math.nan
    ceiling_fraction_ci: tuple[float, float] = (math.nan, math.nan)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def unavailable(cls, name: str, status: str, note: str, episodes: int = 0) -> Score:
        """A row for a controller that does not apply ("n/a") or failed ("failed")."""
        if status not in ("n/a", "failed"):
            raise ValueError(f"status must be 'n/a' or 'failed', got {status!r}")
        nan = math.nan
        return cls(name=name, episodes=episodes, cost_rate=nan, cost_rate_std=nan,
                   cost_actuation=nan, cost_angle=nan, head_angle_error=nan, drag_force=nan,
                   survival=nan, time_to_failure=nan, recovery_time=nan, recovered=nan,
                   growth_rate=None, seconds=0.0, status=status, note=note)


#: Bootstrap resamples and the fixed seed of their generator (intervals are reproducible).
BOOTSTRAP_RESAMPLES = 2000
_BOOTSTRAP_SEED = 20_261_215


def _bootstrap_indices(n: int, resamples: int = BOOTSTRAP_RESAMPLES) -> NDArray[np.int64]:
    """(resamples, n) episode indices drawn with replacement, the same for every call
    with the same n (so paired statistics resample the same episodes)."""
    return np.random.default_rng(_BOOTSTRAP_SEED).integers(0, n, size=(resamples, n))


def bootstrap_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of ``values`` over episodes.

    (q_{(1−level)/2}, q_{(1+level)/2}) of the means of ``BOOTSTRAP_RESAMPLES``
    resamples with replacement; (nan, nan) for fewer than two finite values.
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2 or not np.isfinite(v).all():
        return (math.nan, math.nan)
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    means = v[_bootstrap_indices(v.size)].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def _score_ci(c: Array, cp: Array, ce: Array, level: float = 0.95) -> tuple[float, float]:
    """Bootstrap interval of (mean cp − mean c)/(mean cp − mean ce), the three per-episode
    cost arrays resampled with the same indices (same seeds)."""
    if not (c.size == cp.size == ce.size) or c.size < 2:
        return (math.nan, math.nan)
    idx = _bootstrap_indices(c.size)
    mp, me, mc = cp[idx].mean(axis=1), ce[idx].mean(axis=1), c[idx].mean(axis=1)
    span = mp - me
    ok = span != 0
    if not ok.any():
        return (math.nan, math.nan)
    r = (mp[ok] - mc[ok]) / span[ok]
    lo, hi = np.quantile(r, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


class _CallablePolicy:
    def __init__(self, fn: Callable[[Array], Array], name: str) -> None:
        self.fn, self.name = fn, name

    def predict(self, obs: Array, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Array, Any]:
        return np.asarray(self.fn(obs), dtype=np.float32), None


def as_policy(policy: Any, name: str | None = None) -> Any:
    """A baselines controller, an SB3 model (object or ``.zip`` path), a behaviour clone
    (``.npz`` path, :class:`eelenv.policies.BCPolicy`) or a callable."""
    if isinstance(policy, (str, Path)):
        path = Path(policy)
        if not path.exists():
            raise ValueError(f"policy file {path} does not exist")
        if path.suffix == ".npz":  # a behaviour clone (NumPy only)
            from eelenv.policies import BCPolicy

            return BCPolicy.load(path, name=name)
        from eelenv.policies import load_policy  # torch and SB3 only here

        return load_policy(path)
    if hasattr(policy, "predict"):
        return policy
    if callable(policy):
        return _CallablePolicy(policy, name or getattr(policy, "__name__", "callable"))
    raise ValueError(f"policy must have predict(), be callable or a model path, got "
                     f"{type(policy).__name__}")


@dataclass(frozen=True)
class Transition:
    """One step of :func:`play`: the policy chose ``action`` on ``obs`` and the env
    answered ``next_obs, reward, terminated, truncated, info``.

    On a batched env every field has one entry per copy and ``live`` says which
    copies were still in their first episode before this step (a copy that ended it
    has been reset by the env and is stepped on, but is not part of the play); on a
    single env ``live`` is True. ``t`` counts steps from 1; ``predict_seconds`` and
    ``step_seconds`` are the wall times of this step's ``predict`` and ``env.step``.
    """

    t: int
    obs: Any
    action: Array
    next_obs: Any
    reward: Any
    terminated: Any
    truncated: Any
    info: dict[str, Any]
    live: Any
    predict_seconds: float
    step_seconds: float


def play(policy: Any, env: Any, obs: Any, *, steps: int | None = None,
         deterministic: bool = True, stop_at_end: bool = True) -> Iterator[Transition]:
    """The one episode loop: ``policy`` acts on ``env`` from ``obs``, the observation
    of the reset the caller made, one :class:`Transition` per step.

    A single env plays one episode: the loop stops after the step that terminates
    or truncates it. A batched env (a ``gymnasium.vector.VectorEnv``) plays every
    copy's first episode: the loop stops once each has ended (the env truncates
    every episode at its horizon, so it ends). ``steps`` stops it earlier; with
    ``stop_at_end`` False a single env is stepped on past its episode's end for
    exactly ``steps`` steps (a fixed-length trajectory, as an accuracy protocol
    compares; ``steps`` is then required). The
    policy's recurrent state and ``episode_start`` are carried as SB3 does
    (``episode_start`` True on the first step only); a policy with ``bind_env``
    (the privileged expert) is bound to ``env`` first. Actions are passed to the
    env as float64, one row per copy on a batched env (on a single env a batch of
    one, ``(1, k)``, is its one action).
    """
    from gymnasium.vector import VectorEnv

    from eelenv.validation import check_int

    limit = None if steps is None else check_int(steps, "steps", lo=1)
    batched = isinstance(env, VectorEnv)
    if not stop_at_end and (limit is None or batched):
        raise ValueError("stop_at_end=False steps a single env for a given number of "
                         "steps: pass steps, and a single env")
    if hasattr(policy, "bind_env"):
        policy.bind_env(env)
    return _play(policy, env, obs, limit, deterministic, batched, stop_at_end)


def _play(policy: Any, env: Any, obs: Any, steps: int | None, deterministic: bool,
          batched: bool, stop_at_end: bool) -> Iterator[Transition]:
    """:func:`play`'s loop (its arguments checked, so that a bad one raises at the
    call, not at the first step)."""
    N = env.num_envs if batched else 1
    shape = (N, -1) if batched else env.action_space.shape  # a batch of one: the action
    start: Any = np.ones(N, dtype=bool) if batched else True
    not_start: Any = np.zeros(N, dtype=bool) if batched else False
    live: Any = np.ones(N, dtype=bool) if batched else True
    state, t = None, 0
    clock = time.perf_counter
    while steps is None or t < steps:
        t0 = clock()
        a, state = policy.predict(obs, state, episode_start=start,
                                  deterministic=deterministic)
        a = np.asarray(a, dtype=np.float64).reshape(shape)
        t1 = clock()
        next_obs, r, term, trunc, info = env.step(a)
        t2 = clock()
        t += 1
        yield Transition(t, obs, a, next_obs, r, term, trunc, info, live, t1 - t0, t2 - t1)
        start, obs = not_start, next_obs
        if batched:
            live = live & ~(term | trunc)
            if not live.any():
                return
        elif stop_at_end and (term or trunc):
            return


def _rollout(policy: Any, scene: Scene, seeds: Sequence[int],
             start_offset: Array | None = None) -> dict[str, Array]:
    """Run the first episode of every copy; per-episode arrays of the metrics.
    ``start_offset`` (N, n) is added to each episode's start δθ (its flow unchanged)."""
    from eelenv.envs.vector import GardenEelVectorEnv

    N = len(seeds)
    env = GardenEelVectorEnv(num_envs=N, scene=scene)
    try:
        obs, _ = env.reset(seed=list(seeds))
        if start_offset is not None:  # the same episodes, seeded again, from moved starts
            start = env.dtheta + np.asarray(start_offset, dtype=float)
            obs, _ = env.reset(seed=list(seeds), options={"dtheta": start})
        ret = np.zeros(N)
        steps = np.zeros(N, dtype=int)
        sums = {k: np.zeros(N) for k in ("cost_actuation", "cost_angle", "head_err",
                                         "drag_force")}
        failed = np.zeros(N, dtype=bool)
        peak = np.zeros(N)  # the largest cost c of a held step
        for s in play(policy, env, obs):
            live, r, term, info = s.live, s.reward, s.terminated, s.info
            ret[live] += r[live]
            steps[live] += 1
            ok = live & ~term
            sums["cost_actuation"][ok] += info["cost_actuation"][ok]
            sums["cost_angle"][ok] += info["cost_angle"][ok]
            sums["head_err"][ok] += np.abs(info["head_angle"][ok] - scene.target_angle)
            sums["drag_force"][ok] += info["drag_force"][ok]
            np.maximum(peak, np.where(ok, info["cost"], 0.0), out=peak)  # no index arrays
            failed |= live & term
    finally:
        env.close()
    alive = np.maximum(steps - failed, 1)
    return {"return": ret, "steps": steps, "failed": failed,
            "cost_actuation": sums["cost_actuation"] / alive,
            "cost_angle": sums["cost_angle"] / alive,
            "head_err": sums["head_err"] / alive, "drag_force": sums["drag_force"] / alive,
            "max_cost": peak}


def _kick_rollout(policy: Any, scene: Scene, seeds: Sequence[int]) -> Array:
    """Recovery times after a kick, in still water (batched env, reset options).

    For every seed a kicked copy and an unkicked one (δθ₀ = 0) of the same
    controller are stepped side by side in one batch; recovery is the first time
    their shapes differ by at most ``RECOVERY_FRACTION`` of the kick, so a controller that
    holds a steady offset from the base is not penalised for it. NaN: lost or not
    recovered.
    """
    from eelenv.envs.vector import GardenEelVectorEnv

    S = len(seeds)
    still = scene.replace(flow_amplitude=0.0)
    env = GardenEelVectorEnv(num_envs=2 * S, scene=still)
    kick = kick_shape(scene, env.task.n)
    dev0 = float(np.abs(kick).max())
    out = np.full(S, np.nan)
    try:
        start = np.vstack([np.tile(kick, (S, 1)), np.zeros((S, kick.size))])
        obs, _ = env.reset(seed=[int(s) for s in seeds] * 2,
                           options={"dtheta": start, "flow": 0.0})
        live = np.ones(S, dtype=bool)
        for s in play(policy, env, obs):
            term, trunc = s.terminated, s.truncated
            lost = term[:S] | term[S:]
            x = env.dtheta
            done = live & ~lost & (np.abs(x[:S] - x[S:]).max(axis=1) <= RECOVERY_FRACTION * dev0)
            out[done] = s.t * scene.dt
            live &= ~(lost | done | trunc[:S])
            if not live.any():
                break
    finally:
        env.close()
    return out


#: Recovery threshold: the kick has decayed to this fraction (the recovery time of
#: :func:`episode_metrics`'s ``kick_seeds``).
RECOVERY_FRACTION = 0.2


def kick_shape(scene: Scene, n: int) -> Array:
    """A smooth kick δθ = 0.3·max_deviation·sin(πσ/2) on σ_1 … σ_n."""
    from eelenv.posture import spectral

    s = spectral.nodes(n)[1:]
    return 0.3 * scene.max_deviation * np.sin(0.5 * np.pi * s)


def episode_metrics(policy: Any, scene: Scene, seeds: Sequence[int], *,
                    kick_seeds: Sequence[int] = (), start_offset: Array | None = None
                    ) -> dict[str, Any]:
    """The per-episode measurements of ``policy`` on ``scene``: what :func:`summarise`
    turns into a :class:`Score`.

    Every array has one entry per seed (``recovery``: one per kick, on
    ``kick_seeds``; ``max_cost``: the largest step cost c of a held step, which the
    reward's clip C·c_ref bounds), so the measurements of disjoint seed chunks run in separate
    processes concatenate (:func:`merge_metrics`) into those of one run. Also holds
    the controller's ``report()`` (failure counts, summed by :func:`merge_metrics`)
    and the closed loop's growth rate for linear controllers.
    """
    if len(seeds) == 0:
        raise ValueError("seeds must not be empty")
    t0 = time.perf_counter()
    if start_offset is not None and np.shape(start_offset)[0] != len(seeds):
        raise ValueError(f"start_offset must have one row per seed ({len(seeds)}), got "
                         f"shape {np.shape(start_offset)}")
    r = _rollout(policy, scene, seeds, start_offset)
    r.update(kick_metrics(policy, scene, kick_seeds))
    r["seconds"] = time.perf_counter() - t0
    return r


def kick_metrics(policy: Any, scene: Scene, kick_seeds: Sequence[int]) -> dict[str, Any]:
    """The kick test of :func:`episode_metrics` alone: ``recovery`` (one entry per kick
    on ``kick_seeds``; empty without them), the controller's ``report()`` and the
    ``seconds`` it took."""
    t0 = time.perf_counter()
    rec = _kick_rollout(policy, scene, kick_seeds) if len(kick_seeds) else np.zeros(0)
    return {"recovery": rec,
            "report": dict(policy.report()) if hasattr(policy, "report") else {},
            "seconds": time.perf_counter() - t0}


def merge_metrics(parts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """:func:`episode_metrics` of consecutive seed chunks as one: arrays concatenated
    in order, seconds summed, and in the controllers' reports the keys a report lists
    under ``"counters"`` summed (the others are taken from the first chunk)."""
    if not parts:
        raise ValueError("parts must not be empty")
    out: dict[str, Any] = {}
    for key in parts[0]:
        if key == "report":
            rep = dict(parts[0]["report"])
            for k in rep:
                if not rep[k]:  # e.g. a fallback reason that only a later chunk met
                    rep[k] = next((p["report"][k] for p in parts if p["report"].get(k)),
                                  rep[k])
            for k in rep.get("counters", ()):
                vals = [p["report"].get(k, 0) for p in parts]
                if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                    rep[k] = sum(vals)  # a count; anything else (a status) stays the first
            out[key] = rep
        elif key == "seconds":
            out[key] = sum(p[key] for p in parts)
        else:
            out[key] = np.concatenate([np.asarray(p[key]) for p in parts])
    return out


def growth_rate_of(policy: Any, dt: float) -> float | None:
    """log(spectral radius)/Δt of a linear controller's closed loop (None otherwise)."""
    if not hasattr(policy, "closed_loop"):
        return None
    M = policy.closed_loop()
    if M is None:
        return None
    return float(np.log(max(np.abs(np.linalg.eigvals(M)).max(), 1e-300)) / dt)


def summarise(label: str, scene: Scene, r: dict[str, Any], *,
              growth_rate: float | None = None) -> Score:
    """The :class:`Score` of per-episode measurements ``r`` (:func:`episode_metrics`),
    not normalised (``score`` NaN: see :func:`normalise`)."""
    rec_t = r["recovery"] if len(r["recovery"]) else np.array([math.nan])
    cost = cost_rate_of_return(r["return"], scene.horizon, scene.reward_clip, scene.reward)
    failed = np.asarray(r["failed"], dtype=bool)
    n = len(cost)
    ttf = (float(np.mean(r["steps"][failed] * scene.dt)) if failed.any() else math.nan)
    extra = dict(r["report"])
    out = Score(
        name=label, episodes=n, cost_rate=float(cost.mean()),
        cost_rate_std=float(cost.std(ddof=1)) if n > 1 else 0.0,
        cost_actuation=float(np.mean(r["cost_actuation"])),
        cost_angle=float(np.mean(r["cost_angle"])),
        head_angle_error=float(np.mean(r["head_err"])),
        drag_force=float(np.mean(r["drag_force"])),
        survival=float(1.0 - failed.mean()), time_to_failure=ttf,
        recovery_time=float(np.nanmean(rec_t)) if np.isfinite(rec_t).any() else math.nan,
        recovered=float(np.isfinite(rec_t).mean()), growth_rate=growth_rate,
        seconds=float(r["seconds"]), cost_rate_ci=bootstrap_ci(cost),
        episode_costs=[float(c) for c in cost], extra=extra,
        episode_held=[not bool(f) for f in failed])
    if extra.get("fallbacks"):
        out.note = f"{extra['fallbacks']} solver fallbacks ({extra.get('fallback_reason', '')})"
    if extra.get("table_note"):
        out.note = (out.note + "; " if out.note else "") + extra["table_note"]
    return out


def measure(policy: Any, scene: Scene, seeds: Sequence[int], *, kicks: int = 8,
            name: str | None = None, growth_rate: bool = True) -> Score:
    """The :class:`Score` of ``policy`` on the episodes seeded by ``seeds``, not
    normalised (``score`` NaN): the rollout of :func:`eelenv.baselines.scoring.evaluate`
    without the references. ``kicks``: episodes of the recovery test (the first
    ``kicks`` seeds; 0 skips it)."""
    if len(seeds) == 0:
        raise ValueError("seeds must not be empty")
    pol = as_policy(policy, name)
    label = name or getattr(pol, "name", type(pol).__name__)
    r = episode_metrics(pol, scene, seeds, kick_seeds=seeds[:kicks])
    return summarise(label, scene, r,
                     growth_rate=growth_rate_of(pol, scene.dt) if growth_rate else None)


def score_of(cost_rate: float, passive_cost_rate: float, top_cost_rate: float) -> float:
    """The one normalisation of a cost rate: (c_passive − c)/(c_passive − c_top), passive
    0 and the reference ``top`` 1 (the expert: the score; the ceiling:
    :func:`ceiling_fraction`); NaN where the reference costs what passive costs."""
    top = passive_cost_rate - top_cost_rate
    return (passive_cost_rate - cost_rate) / top if top != 0 else math.nan


def ceiling_fraction(cost_rate: float, passive_cost_rate: float,
                     ceiling_costs: Sequence[float]) -> float:
    """The fraction of the hindsight ceiling, (c_passive − c)/(c_passive − mean c_ceiling):
    passive 0, the ceiling 1, the cost rates over the same episodes (NaN where the ceiling
    costs what passive costs)."""
    return score_of(cost_rate, passive_cost_rate, float(np.mean(ceiling_costs)))


def normalise(scores: dict[str, Score], passive: str = "passive", expert: str = "expert",
              *, refs: dict[str, Any] | None = None, ceiling: Sequence[float] | None = None,
              ceiling_note: str = "") -> dict[str, Score]:
    """Fill every "ok" row's ``score`` = (c_passive − c)/(c_passive − c_expert) (passive 0,
    expert 1) and ``score_ci`` (paired bootstrap over episodes), and, given the
    hindsight ceiling's per-episode cost rates ``ceiling``, ``ceiling_fraction`` =
    (c_passive − c)/(c_passive − c_ceiling) with its interval (passive 0, the ceiling 1).

    The references are the rows named ``passive`` and ``expert`` of ``scores`` (which
    then score exactly 0 and 1), or, with ``refs`` (a :func:`reference_scores` record,
    e.g. the shipped references), ``refs["passive"]`` and ``refs["expert"]``: every
    row of ``scores`` is then scored against those, its own passive and expert rows
    included (a drift from the shipped episodes shows in their scores). Rows that are
    not "ok" keep NaN; without a usable reference every score is NaN with a note."""
    if refs is None:
        if passive not in scores or expert not in scores:
            raise ValueError(f"normalise needs {passive!r} and {expert!r} among {list(scores)}")
        P, X = scores[passive], scores[expert]
    else:
        P, X = refs["passive"], refs["expert"]
    if P.status != "ok" or X.status != "ok":
        why = f"cannot normalise: {passive} is {P.status}, {expert} is {X.status}"
        for s in scores.values():
            s.score, s.score_ci = math.nan, (math.nan, math.nan)
            s.note = s.note or why
        return scores
    cp, ce = P.cost_rate, X.cost_rate
    span = cp - ce
    cpe, cee = np.asarray(P.episode_costs), np.asarray(X.episode_costs)
    cc = None if ceiling is None else np.asarray(ceiling, dtype=float)
    if cc is not None and cc.shape != cpe.shape:
        raise ValueError(f"ceiling has {cc.size} episodes, the references {cpe.size}")
    for s in scores.values():
        if s.status != "ok":
            continue
        c = np.asarray(s.episode_costs)
        s.score = score_of(s.cost_rate, cp, ce)
        s.score_ci = _score_ci(c, cpe, cee)
        if span == 0:
            s.note = s.note or "score undefined: the expert costs what passive costs"
        if cc is not None:
            s.ceiling_fraction = ceiling_fraction(s.cost_rate, cp, cc)
            s.ceiling_fraction_ci = _score_ci(c, cpe, cc)
        elif ceiling_note:
            s.extra = {**s.extra, "ceiling": ceiling_note}
    if refs is None:
        P.score, X.score = 0.0, 1.0
    return scores


def tune(make: Callable[[float], Any], values: Sequence[float], scene: Scene, *,
         seeds: Sequence[int] = TRAIN_SEEDS) -> tuple[float, list[tuple[float, float]]]:
    """Pick the parameter value with the lowest ``cost_rate`` on training seeds."""
    if set(seeds) & set(DEFAULT_SEEDS):
        raise ValueError("tuning seeds must not overlap the held-out evaluation seeds")
    results = []
    for v in values:
        s = measure(make(v), scene, seeds, kicks=0, growth_rate=False)
        results.append((float(v), s.cost_rate))
    best = min(results, key=lambda t: t[1])[0]
    return best, results
