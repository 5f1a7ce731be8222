"""The hindsight ceiling of an episode: the best return any controller could get on it.

The env's episode of seed s is a deterministic function of s: its start δθ₀, ξ₀
and the flow normals z_t come from the counter-based streams of
:mod:`eelenv.dynamics.noise` through :meth:`TaskDynamics.initial
<eelenv.dynamics.task.TaskDynamics.initial>`, and the flow follows
ξ_{t+1} = ou_decay·ξ_t + ou_kick·z_t with the task's constants (the env's step
does exactly this). A controller that knew that realised flow in advance and saw
the true state could do no better than the **ceiling** computed here: the
maximum of the return over every action sequence, under the env's own step,
action bounds, cost and termination (:func:`ceiling`). It knows the future: it is
a bound on what feedback can achieve, not a controller.

Linear rungs (``dynamics="linear"``: GardenEel-v1 ``"default"``, ``"forward"``,
``"weak"``, ``"sparse"``)
------------------------------------------------------------------------------

The step is the env's exact linear step (:meth:`TaskDynamics.linear_step
<eelenv.dynamics.task.TaskDynamics.linear_step>`, the matrices the env multiplies)::

    x_{t+1} = E x_t + B a_t + f d_t,   d_t = ξ_t (2 + ξ_t),   |a_t| ≤ 1 (the env clips),
    c_t = c_M0 + 2 g·a_t + a_t·H a_t + w_θ (h₀ + x_{t+1}(1))²,
    held at step t  ⇔  max_j |x_{t+1}(σ_j)| ≤ max_deviation,
    r_t = 1 − min(c_t/c_ref, C)/C while held, 0 on the step that loses it (and the
    episode ends there),

so the return of an action sequence lost at step τ (τ = H: held to the horizon)
is R = Σ_{t<τ} r_t. What is proven, and how:

1. **The clip never binds on a held step, for any action in the box** (a priori,
   per scene): c_t ≤ max over the 2^k vertices of the box of the actuation cost
   (a convex function's maximum over a box is at a vertex, so this is exact) plus
   w_θ (|h₀| + max_deviation)² (a held step has |x_{t+1}(1)| ≤ max_deviation).
   :func:`clip_bound` is that maximum over C·c_ref: 0.855 on default and sparse,
   0.250 on weak, 0.386 on forward, all < 1. So on every held step of every
   trajectory r_t = 1 − c_t/(C c_ref) exactly, a concave quadratic: the clip's
   non-concavity plays no part (no trajectory with a clipped held step exists).
   A scene where the bound reaches 1 is refused (ValueError naming ``scene``).
2. **The choice of the loss time.** Let W(T) be the best Σ_{t<T} r_t over action
   sequences that hold steps 0 … T − 1 (what happens after is free). A sequence
   lost at τ has R ≤ W(τ); the maximiser of W(T), continued with any actions, has
   R ≥ W(T) (rewards are ≥ 0). So the optimum is max_{T ≤ T_max} W(T), T_max the
   longest holdable prefix. Holding T steps is a convex feasibility problem and is
   monotone in T (a prefix of a held sequence is held), so T_max is found by
   bisection; if T = H is feasible, T_max = H. Each W(T) is a convex QP. Every
   T < T_max has two certified bounds without a solve: W(T) ≤ T·r_max, r_max =
   1 − min_box(actuation)/(C c_ref) (the head term is ≥ 0), and the prefix bound
   (:meth:`LinearCeiling.prefix_bounds`: the Lagrangian dual function of W(T) at the
   first T blocks of W(T_max)'s multipliers, in closed form). W(T) is solved, largest
   bound first, only while some untried T's bound exceeds the best return found
   (each solve's multipliers tighten the bounds of the shorter prefixes), so no
   untried T can do better; the upper bound reported is the largest of the solved
   W(T)'s bounds and the untried T's. On the 96 held-out episodes of the three
   linear rungs the prefix bounds left nothing to solve: one QP per held episode,
   the bisection's for a lost one.
3. **Certified values, independent of the solver's tolerances.** Each QP is solved
   by Clarabel (interior point, sparse, in the states and actions) with the held
   range tightened by :data:`MARGIN` so that its actions, replayed through the
   env's step, hold exactly the steps planned; the return reported
   (:attr:`Ceiling.episode_return`) is that replay's, computed with the env's own
   :class:`~eelenv.dynamics.outcome.StepOutcome`. The upper bound
   (:attr:`Ceiling.upper_bound`) is the Lagrangian dual function of the *exact*
   problem (held range not tightened) at the solver's multipliers of the dynamics,
   minimised over the box of actions and states in closed form (a k-dimensional
   box QP per step by enumerating its 3^k active sets; the states' terms are
   separable): weak duality makes it a bound for any multipliers, so it does not
   depend on the solver having converged. That T_max + 1 steps cannot be held is
   proven the same way (a Farkas certificate from the solver's infeasibility
   certificate, checked in closed form over the exact box). The gap upper bound −
   return is reported per episode; the label is ``"optimal"`` when it is at most
   :data:`GAP_TOL` (and every step above is certified), else ``"best known"``.

Nonlinear rungs (``dynamics="nonlinear"``: Gusts-v0, Gusts-v1, Switch, Reach): "best known"
-------------------------------------------------------------------------------------------------
The step is not affine, so W(T) is not convex and no certificate is claimed: the
ceiling is the best return found, labelled ``"best known"``, a lower bound on the
optimum that every controller and policy it starts from is below by construction
(:func:`nonlinear_ceilings`):

1. **Starts**: the episode played by the passive body, by the rung's expert
   (:func:`~eelenv.baselines.references.expert_controller`, its shipped tuned β), by
   the comparison's proprioceptive law, LQR and MPC (their shipped tuned gain and β),
   and by the learned policy and the expert clone shipped for the rung (when they
   ship), each recording the true states and the applied actions. A file computed
   before a start joined them is raised to that start's episodes
   (:func:`raise_to_starts`, ``--raise-to-starts``).
2. **Refinement**: from the start that holds longest (then the best return), the
   multiple-shooting NLP of :mod:`eelenv.baselines.shooting` (Ipopt on the env's
   ETD2RK step, exact Hessian) for W(T_b) at its held length T_b.
3. **Loss time**: with rewards ≥ 0 a later loss can only be better at equal cost, so
   longer holds are tried: T = H first, then bisection between the longest hold
   found and the shortest that failed, at most :data:`EXTEND_TRIES` solves, each
   warm-started from the best plan so far. A failed solve proves nothing (it is
   said so in ``status``); W(T) for T below the longest hold are not searched
   (their optimum could in principle exceed W(T_max): on the linear rungs the prefix
   bounds excluded every such T on all 96 episodes).
4. **Return**: every plan is replayed through the env itself (tracking its states
   with the base's LQR gain, as on the linear rungs; a plan that this replay loses
   before its planned length is also replayed open loop, which can hold where the
   base's gain does not track, far from the base as in Switch's transition), and the
   ceiling is the largest
   replayed return among the starts and the plans; :attr:`Ceiling.kkt_residual` is
   Ipopt's final residual of the chosen plan (NaN when a start won unrefined), and
   the upper bound and duality gap are NaN. On Gusts the clip is slack on held steps
   (:func:`clip_bound` 0.873), so the NLP's objective is the return. On Reach the
   NLP's cost has the distance to the episode's head target (drawn as the env draws
   it, :attr:`EpisodeFlow.target`) and the clip can bind (far from the target a step
   can cost more than C c_ref, so :func:`clip_bound` is ``inf`` there): the NLP leaves
   it out, so a plan's return in the env is at least its planned one, and the
   replay is what counts. On Switch (admissible termination) the NLP keeps every node
   above the seabed instead of the held range (a self-crossing is left to the
   replay).

Command line: ``python -m eelenv.baselines.ceiling --tasks default weak forward
--seeds 1000000-1000031 --out DIR`` writes ``ceiling_<scene>.json`` per task
(:func:`write_ceilings`); the files for the 32 held-out seeds ship in
``eelenv/data/ceiling`` and :func:`load_ceilings` reads them (keyed by the scene's
fields and :data:`FORMAT`; another scene's file is refused) and computes any seed
they lack, with a progress bar.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import eelenv
from eelenv.cache import body_digest
from eelenv.scene import Scene

from .episode import (
    GAP_TOL,
    MARGIN,
    Ceiling,
    EpisodeFlow,
    actuation_extremes,
    check_seed,
    clip_bound,
    episode_flow,
    scene_and_name,
    task_of,
)
from .linear import LinearCeiling, linear_ceilings, replay
from .nonlinear import (
    EXTEND_TRIES,
    NL_MARGIN,
    NL_RETRY_MARGIN,
    nonlinear_ceilings,
    replay_nonlinear,
)

__all__ = ["DATA_DIR", "EXTEND_TRIES", "FORMAT", "GAP_TOL", "MARGIN", "NL_MARGIN",
           "NL_RETRY_MARGIN", "Ceiling", "EpisodeFlow", "LinearCeiling", "ceiling",
           "ceiling_check", "ceiling_costs", "ceiling_key", "clip_bound", "compute_ceilings",
           "episode_flow", "load_ceilings", "main", "parse_seeds", "replay", "replay_nonlinear",
           "why_unsupported", "write_ceilings"]

#: Version of the ceiling files (bump when what a file means changes).
FORMAT = 1
#: The shipped ceiling files (one per rung).
DATA_DIR = Path(eelenv.__file__).resolve().parent / "data" / "ceiling"


# -- the ceiling of an episode --------------------------------------------------------------
def why_unsupported(scene: Scene) -> str | None:
    """Why the ceiling is not defined for ``scene`` (None: it is): the "cost" reward, or
    on a linear scene admissible termination, a reach target or a clip that could bind
    on a held step (:func:`clip_bound` ≥ 1: the QP would not be the exact problem). The
    nonlinear rungs' "best known" ceiling needs none of these: every plan is scored by
    its replay in the env, whose reward the clip only raises."""
    sc = scene
    if sc.dynamics not in _METHODS:
        return f"dynamics={sc.dynamics!r} is not supported by the ceiling"
    if sc.reward != "bounded":
        return f"reward={sc.reward!r} is not supported by the ceiling (only 'bounded')"
    if sc.dynamics != "linear":
        return None
    if sc.termination != "deviation":
        return (f"termination={sc.termination!r} is not supported by the certified linear "
                "ceiling (only 'deviation')")
    if sc.reach_radius > 0:
        return (f"a reach target (reach_radius={sc.reach_radius!r}) is not supported by "
                "the certified linear ceiling")
    bound = clip_bound(task_of(sc))
    if not bound < 1.0:
        return (f"the reward's clip can bind on a held step (clip bound {bound:.4g} ≥ 1), "
                "which the ceiling's QP does not model")
    return None


def _check_supported(sc: Scene) -> None:
    why = why_unsupported(sc)
    if why is not None:
        raise ValueError(f"scene: {why}")

def ceiling(scene: Scene | str, seed: int) -> Ceiling:
    """The hindsight ceiling of the episode ``reset(seed=seed)`` of ``scene`` (a Scene,
    a scene name or a ladder id); see the module docstring for the formulation and
    what is proven.

    Raises ``ValueError`` naming ``scene`` for a scene the ceiling does not support
    (:func:`why_unsupported`: the cost reward, or a linear scene with admissible
    termination, a reach target or a clip that could bind) and naming ``seed`` for a bad
    seed.
    """
    sc, _ = scene_and_name(scene)
    _check_supported(sc)
    seed = check_seed(seed)
    return _METHODS[sc.dynamics](sc, [seed], False)[0]

#: How each kind of dynamics is solved, for a list of seeds (:func:`_check_supported`
#: refuses the others): the linear rungs certified, the nonlinear ones best known. Each
#: calls ``done`` with every episode's ceiling as soon as it has it (the journal).
_METHODS = {"linear": linear_ceilings, "nonlinear": nonlinear_ceilings}

# -- files ----------------------------------------------------------------------------------
def ceiling_key(scene: Scene) -> str:
    """The key of a scene's ceiling file: a hash of its fields
    (:meth:`~eelenv.scene.Scene.key_fields`) and :data:`FORMAT`."""
    from eelenv.cache import key_of

    return key_of({"scene": scene.key_fields(), "format": FORMAT})


def _summary(records: Sequence[dict[str, Any]], horizon: int) -> dict[str, Any]:
    ret = np.array([r["return"] for r in records])
    return {"episodes": len(records), "mean_return": float(ret.mean()),
            "survival": float(np.mean([r["held_steps"] == horizon for r in records])),
            "mean_cost_rate": float(np.mean([r["cost_rate"] for r in records])),
            "max_duality_gap": _nanmax([r["duality_gap"] for r in records]),
            "optimal": int(sum(r["label"] == "optimal" for r in records)),
            "max_clip_ratio": float(max(r["max_clip_ratio"] for r in records)),
            "seconds_per_episode": float(np.mean([r["seconds"] for r in records]))}


def _nanmax(values: Sequence[float]) -> float:
    """The largest finite entry (NaN when none: the nonlinear rungs have no gap)."""
    v = np.asarray(values, dtype=float)
    return float(v[np.isfinite(v)].max()) if np.isfinite(v).any() else math.nan


def _file_name(name: str) -> str:
    return f"ceiling_{name}.json"


def compute_ceilings(scene: Scene | str, seeds: Sequence[int], *, show: bool = True,
                     done: Callable[[Ceiling], None] | None = None) -> list[Ceiling]:
    """:func:`ceiling` of every seed, with the project's progress bar (the nonlinear
    rungs' start episodes batched over the seeds); ``done`` is called with each
    episode's ceiling as soon as it is computed."""
    sc, _ = scene_and_name(scene)
    _check_supported(sc)
    seeds = [check_seed(s) for s in seeds]
    return _METHODS[sc.dynamics](sc, seeds, show, done)


def write_ceilings(scene: Scene | str, seeds: Sequence[int], out: str | Path, *,
                   show: bool = True) -> Path:
    """Compute the ceilings of ``seeds`` on ``scene`` and write ``ceiling_<scene>.json`` in
    ``out`` (atomically): the scene's fields, its key (:func:`ceiling_key`), the
    per-seed records (:meth:`Ceiling.record`, no actions), a summary and a digest of
    the whole body.

    Each episode's record is journalled as soon as it is computed
    (``ceiling_<scene>.journal.jsonl`` in ``out``: a sweep journal,
    :class:`eelenv.sweeps.Journal`, locked against a second writer, each record
    sealed by its hash, with the scene's key as its fingerprint), so a run killed
    part-way resumes with the seeds it lacks (a nonlinear rung's episode takes
    minutes); the journal is removed once the file is written. A journal of another
    scene or format is a ``ValueError`` naming it; a torn or damaged line is skipped
    with a ``RuntimeWarning`` and its episode computed again."""
    from eelenv.sweeps import Journal

    sc, name = scene_and_name(scene)
    _check_supported(sc)
    seeds = [check_seed(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    key = ceiling_key(sc)
    journal = Path(out) / (_file_name(name).removesuffix(".json") + ".journal.jsonl")
    have = _read_journal(journal, key)
    todo = [s for s in seeds if s not in have]
    if todo:
        Path(out).mkdir(parents=True, exist_ok=True)
        writer = Journal(journal)

        def done(c: Ceiling) -> None:
            rec = c.record()
            writer.append({"key": f"seed:{c.seed}", "fingerprint": key, "record": rec})
            have[c.seed] = json.loads(json.dumps(rec, default=float))

        try:
            compute_ceilings(sc, todo, show=show, done=done)
        finally:
            writer.close()
    path = _write_file(sc, name, seeds, [have[s] for s in seeds], out)
    journal.unlink(missing_ok=True)
    return path


def _write_file(sc: Scene, name: str, seeds: list[int], records: list[dict[str, Any]],
                out: str | Path) -> Path:
    """``ceiling_<name>.json`` in ``out``, atomically: the body and its digest."""
    from eelenv.io import atomic_write_json
    from eelenv.tasks import rung_of

    key = ceiling_key(sc)
    task = task_of(sc)
    try:
        rung = rung_of(name).id
    except ValueError:
        rung = None
    lo, _ = actuation_extremes(task)
    o = task.outcome
    if sc.dynamics == "linear":
        import clarabel

        solver, margin = f"clarabel {clarabel.__version__}", MARGIN
    else:
        import casadi

        solver, margin = f"ipopt (casadi {casadi.__version__})", NL_MARGIN
    body = {"format": FORMAT, "key": key, "scene_name": name, "rung": rung,
            "scene": dataclasses.asdict(sc), "seeds": seeds,
            "r_max": 1.0 - lo / (o.reward_clip * o.cost_ref),
            "clip_bound": clip_bound(task), "margin": margin, "gap_tol": GAP_TOL,
            "solver": solver, "summary": _summary(records, sc.horizon), "ceilings": records}
    path = Path(out) / _file_name(name)
    atomic_write_json(path, {**body, "digest": body_digest(body)})
    return path


def raise_to_starts(scene: Scene | str, out: str | Path = DATA_DIR, *,
                    skip: Sequence[str] = ("expert",), extra: Sequence[str | Path] = ()
                    ) -> dict[int, str]:
    """Raise the nonlinear ceiling file of ``scene`` in ``out`` to the episodes of every
    start policy (:func:`~eelenv.baselines.ceiling.nonlinear.start_policies`) but
    ``skip`` (the file's own expert episodes are in it already), without its NLP
    solves again: for a file computed before a start joined the search (LQR and MPC
    joined after Gusts-v0's and Gusts-v1's were computed, and beat Gusts-v1's on two
    episodes). ``extra``: policy files that raise it too (labelled by file name).
    Rewrites the file with the raised records (leaves it as it was when none is);
    returns seed → the start that raised it."""
    from .nonlinear import raised_to_starts

    sc, name = scene_and_name(scene)
    if sc.dynamics != "nonlinear":
        raise ValueError(f"scene: raise_to_starts is for the nonlinear rungs' best-known "
                         f"ceilings; {name!r} is linear (its ceiling is certified)")
    path = Path(out) / _file_name(name)
    if not path.exists():
        raise ValueError(f"out: no ceiling file {path}")
    doc = json.loads(path.read_text())
    seeds = [int(s) for s in doc["seeds"]]
    recs = load_ceilings(sc, seeds, path=path, compute_missing=False)
    raised_recs, raised = raised_to_starts(sc, recs, skip, extra)
    if raised:
        _write_file(sc, name, seeds, [raised_recs[s] for s in seeds], out)
    return raised


def _read_journal(path: Path, key: str) -> dict[int, dict[str, Any]]:
    """The records of a ceiling journal by seed (empty without one); see
    :func:`write_ceilings`."""
    from eelenv.sweeps import check_journal, load_records

    check_journal(path)
    out: dict[int, dict[str, Any]] = {}
    for entry in load_records(path).values():
        if entry.get("fingerprint") != key or not isinstance(entry.get("record"), dict):
            raise ValueError(f"{path}: a journal of another scene or format (key "
                             f"{entry.get('fingerprint')!r}, this scene's is {key!r})")
        out[int(entry["record"]["seed"])] = entry["record"]
    return out


def load_ceilings(scene: Scene | str, seeds: Sequence[int] | None = None, *,
                  path: str | Path | None = None, compute_missing: bool = True,
                  show: bool = True) -> dict[int, dict[str, Any]]:
    """The ceiling records of ``seeds`` (default: the file's) of ``scene``, by seed.

    Read from ``path`` (default: the shipped ``eelenv/data/ceiling/ceiling_<scene>.json``);
    a file that fails its digest, or whose key is another scene's or format's, is a
    ``ValueError`` naming the file. Seeds the file lacks (or all, without a file) are
    computed with a progress bar (``compute_missing=False``: ``ValueError`` naming
    them), never skipped.
    """
    sc, name = scene_and_name(scene)
    p = Path(path) if path is not None else DATA_DIR / _file_name(name)
    have: dict[int, dict[str, Any]] = {}
    if p.exists():
        try:
            doc = json.loads(p.read_text())
            body = {k: v for k, v in doc.items() if k != "digest"}
            ok = doc.get("digest") == body_digest(body)
        except (OSError, ValueError, AttributeError) as e:
            raise ValueError(f"{p}: not a readable ceiling file ({e})") from None
        if not ok:
            raise ValueError(f"{p}: corrupt (its digest does not match its content)")
        if doc.get("key") != ceiling_key(sc):
            raise ValueError(f"{p}: the ceilings of another scene or format (key "
                             f"{doc.get('key')!r}, this scene's is {ceiling_key(sc)!r})")
        have = {int(r["seed"]): r for r in doc["ceilings"]}
    elif path is not None:
        raise ValueError(f"{p}: no such ceiling file")
    if seeds is None and not have:
        raise ValueError(f"seeds: no ceiling file {p} to take them from; name the seeds")
    want = list(have) if seeds is None else [check_seed(s) for s in seeds]
    missing = [s for s in want if s not in have]
    if missing:
        if not compute_missing:
            raise ValueError(f"seeds {missing[:8]}{'…' if len(missing) > 8 else ''}: no "
                             f"ceiling in {p}")
        for c in compute_ceilings(sc, missing, show=show):
            have[c.seed] = c.record()
    return {s: have[s] for s in want}


def ceiling_costs(scene: Scene, seeds: Sequence[int], *, show: bool = True
                  ) -> tuple[np.ndarray | None, str]:
    """The hindsight ceiling's cost rate per episode of ``seeds`` and a note, for scoring.

    The shipped ceilings (:func:`load_ceilings`); on a linear scene any seed they lack is
    computed with a progress bar (seconds an episode). ``(None, why)`` where no ceiling
    is defined (the ceiling's own refusal, :func:`why_unsupported`) and, for a
    nonlinear scene, where no ceiling file ships for it or the file lacks a seed: its
    "best known" ceiling takes minutes an episode (the start episodes, then Ipopt),
    which scoring does not start on its own; ``python -m eelenv.baselines.ceiling
    --tasks NAME`` or :func:`load_ceilings` does. Never a guess."""
    why = why_unsupported(scene)
    if why is not None:
        return None, f"no hindsight ceiling: {why}"
    sc, name = scene_and_name(scene)
    if sc.dynamics != "linear" and not _shipped_matches(sc, name):
        return None, (f"no hindsight ceiling shipped for this nonlinear scene ({name}); "
                      "its best-known ceiling is computed by python -m "
                      "eelenv.baselines.ceiling --tasks NAME")
    if sc.dynamics != "linear":
        have = load_ceilings(scene, None, show=False)
        missing = [int(s) for s in seeds if int(s) not in have]
        if missing:
            return None, (f"the hindsight ceiling shipped for {name} lacks seeds "
                          f"{missing[:8]}{'…' if len(missing) > 8 else ''}; python -m "
                          "eelenv.baselines.ceiling --tasks NAME --seeds ... computes them")
        recs = have
    else:
        recs = load_ceilings(scene, seeds, show=show)
    costs = np.array([recs[int(s)]["cost_rate"] for s in seeds], dtype=float)
    labels = {recs[int(s)]["label"] for s in seeds}
    return costs, ("certified optimal" if labels == {"optimal"}
                   else f"ceiling labels: {sorted(labels)}")


def ceiling_check(report: dict[str, Any]) -> str:
    """Per scene of a comparison report, episode by episode: the largest return any row
    gets above the shipped hindsight ceiling (≤ 0: no controller beats it), and which
    row, from the rows' recorded per-episode cost rates (return = H (1 − c/C), the
    ceiling's bounded reward). A scene without a shipped ceiling is left out."""
    from eelenv.tasks import LADDER, scene_of

    ids = {r.scene: r.id for r in LADDER}
    seeds = [int(s) for s in report["seeds"]]
    lines = ["| task | ceiling | largest return above it | row | episode |",
             "|---|---|---|---|---|"]
    for name, block in report["scenes"].items():
        sc = scene_of(name)
        ceil, _ = ceiling_costs(sc, seeds, show=False)
        if ceil is None:
            continue
        recs = load_ceilings(sc, seeds, compute_missing=False, show=False)
        kind = ", ".join(sorted({r["label"] for r in recs.values()}))
        best = (-math.inf, "", 0)
        for label, s in block["scores"].items():
            costs = s.get("episode_costs")
            if s.get("status", "ok") != "ok" or not costs:
                continue
            gain = sc.horizon / sc.reward_clip * (ceil - np.asarray(costs, dtype=float))
            i = int(np.argmax(gain))
            best = max(best, (float(gain[i]), label, seeds[i]))
        lines.append(f"| `{ids.get(name, name)}` | {kind} | {best[0]:.3g} | {best[1]} | "
                     f"{best[2]} |")
    return "\n".join(lines)


def _shipped_matches(sc: Scene, name: str) -> bool:
    """Whether a ceiling file ships for ``sc`` itself (its key, not only its name)."""
    p = DATA_DIR / _file_name(name)
    if not p.exists():
        return False
    try:
        return json.loads(p.read_text()).get("key") == ceiling_key(sc)
    except (OSError, ValueError, AttributeError):
        return True  # load_ceilings names the damaged file

# -- command line ---------------------------------------------------------------------------
def parse_seeds(items: Sequence[str]) -> list[int]:
    """Seeds from command-line text: ``1000000-1000031`` ranges and single seeds,
    separated by commas or given apart (``["3-5", "7,9"]`` is 3, 4, 5, 7, 9)."""
    out: list[int] = []
    for item in items:
        for part in item.split(","):
            part = part.strip()
            if not part:
                continue
            try:
                if "-" in part:
                    a, b = (int(x) for x in part.split("-", 1))
                    if b < a:
                        raise ValueError
                    out.extend(range(a, b + 1))
                else:
                    out.append(int(part))
            except ValueError:
                raise ValueError(f"--seeds: {part!r} is not a seed or a range a-b") from None
    if not out:
        raise ValueError("--seeds: no seeds")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eelenv.baselines.ceiling --tasks default weak forward --seeds
    1000000-1000031 --out DIR``: one ``ceiling_<scene>.json`` per task."""
    from eelenv.progress import terminal_text

    from ..rollout import DEFAULT_SEEDS

    ap = argparse.ArgumentParser(prog="python -m eelenv.baselines.ceiling",
                                 description=terminal_text(__doc__).split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["default", "weak", "forward", "sparse"],
                    help="scene names or ladder ids (the linear rungs by default; "
                         "gusts and gusts-v1 take minutes an episode)")
    ap.add_argument("--seeds", nargs="+", default=None,
                    help="seeds or ranges a-b (default: the 32 held-out seeds)")
    ap.add_argument("--out", default=str(DATA_DIR), help="output folder")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    ap.add_argument("--raise-to-starts", action="store_true",
                    help="raise each nonlinear task's file in --out to the episodes of its "
                         "start policies (those added since it was computed), without its "
                         "NLP solves")
    ap.add_argument("--skip", nargs="+", default=["expert"], metavar="LABEL",
                    help="with --raise-to-starts: start policies not rerun (default: "
                         "expert, whose episodes the file has; 'none' reruns every one, "
                         "for a file computed while the expert was another)")
    ap.add_argument("--start", nargs="+", default=[], metavar="POLICY",
                    help="with --raise-to-starts: policy files (SB3 .zip, clone .npz) whose "
                         "episodes raise the file too, e.g. the policy shipped for another "
                         "version of the task")
    args = ap.parse_args(argv)
    if args.start and not args.raise_to_starts:
        ap.error("--start: only with --raise-to-starts")
    skip = () if args.skip == ["none"] else tuple(args.skip)
    seeds = parse_seeds(args.seeds) if args.seeds else list(DEFAULT_SEEDS)
    if args.raise_to_starts:
        for task in args.tasks:
            raised = raise_to_starts(task, args.out, skip=skip, extra=args.start)
            print(f"{task}: {len(raised)} episode(s) raised"
                  + "".join(f"; {s} by {who}" for s, who in sorted(raised.items())))
        return 0
    for task in args.tasks:
        path = write_ceilings(task, seeds, args.out, show=args.progress)
        s = json.loads(path.read_text())["summary"]
        print(f"{task}: mean return {s['mean_return']:.3f}, survival {s['survival']:.3f}, "
              f"cost rate {s['mean_cost_rate']:.4f}, max gap {s['max_duality_gap']:.2e}, "
              f"optimal {s['optimal']}/{s['episodes']}, "
              f"{s['seconds_per_episode']:.2f} s/episode -> {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
