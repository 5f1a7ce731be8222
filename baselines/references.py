"""The references of every score: the passive body (0), the task's expert (1) and the
hindsight ceiling.

One definition, used by the comparison (``eelenv compare``), by
:func:`eelenv.baselines.scoring.evaluate` and by the training runs' held-out scores
(``eelenv.training``), so that a learned policy is scored the ladder's way:

* :func:`tuned_parameters` — the proprioceptive gain and the LQR shape weight of a
  scene, picked on the training seeds (``TRAIN_SEEDS``) from ``GAINS`` and
  ``SHAPE_WEIGHTS`` (the expert and MPC use the LQR's weight);
* :func:`expert_controller` — the expert of a task: the Switch rung's transition plan
  (termination ``"admissible"``) or the receding-horizon
  :class:`~eelenv.baselines.expert.Expert`;
* :func:`reference_scores` — the passive and expert :class:`Score` on given seeds;

**Shipped references.** A benchmark's numbers must not move with the machine that
recomputes them: an expert episode on a knife edge is held on one machine and lost on
another, and every score normalised by it would move. So the passive body's and the
expert's episodes of every rung on the 32 held-out seeds ship as data
(``eelenv/data/references/references_<preset>.json``, D4RL's reference returns), with
the per-episode metrics, the tuned parameters, the versions and commit that produced
them, a key (:func:`shipped_key`: the task's fields, :data:`REFERENCE_FORMAT`,
:data:`EXPERT_VERSIONS`) and a SHA-256 of the content. :func:`reference_scores` reads
them first: a policy's score then depends on its own episodes only.
``python -m eelenv.baselines.references --tasks ladder`` writes them again;
``eelenv compare`` recomputes the passive row (and, with ``--rerun-expert``, the
expert's; otherwise the expert's row is its shipped episodes, :func:`shipped_episodes`)
and reports their drift from the shipped ones (:func:`drift`, per seed, flipped episodes
named) without changing the scores.

Seeds or scenes that ship no references are computed and kept on disk
(``references-<key>.json`` in :func:`eelenv.cache.cache_dir`, through
:mod:`eelenv.cache`), keyed by the scene's fields, the seeds, the format, the expert's
version and the source code (the code of every ``.py`` file of ``eelenv`` and of the
baselines, docstrings and comments left out: :func:`eelenv.cache.code_fingerprint`).
A file that fails its SHA-256, or whose stored key differs, is reported with a
:class:`RuntimeWarning` and computed again.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

import eelenv
from eelenv.cache import key_of
from eelenv.scene import Scene
from eelenv.tasks import named_expert, preset_name
from eelenv.validation import check_choice

from .rollout import TRAIN_SEEDS, Score, score_of, tune

__all__ = ["EXPERT_VERSIONS", "GAINS", "REFERENCE_FORMAT", "SHIPPED_DIR", "build_controller",
           "cache_key", "clear_memo",
           "clone_path", "drift", "expert_controller", "expert_kind", "normalised",
           "reference_scores", "shipped_key", "shipped_label", "shipped_path",
           "shipped_references", "tuned_parameters", "write_references"]

#: Candidate proprioceptive gains tuned on TRAIN_SEEDS.
GAINS = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 4.0)
#: Bump when what a references file means changes (invalidates cached and shipped files).
REFERENCE_FORMAT = 2
#: Names the expert of each kind (:func:`expert_kind`) the references were run with:
#: change an entry with its expert (the shipped files of its rungs are then refused until
#: ``python -m eelenv.baselines.references --tasks ...`` writes them again).
EXPERT_VERSIONS = {
    "hedge": "hedge-1: quantile forecast of the current, soft held range (Hedge)",
    "switch": "expert-1: receding-horizon Gauss-Newton, Switch plan, Reach static target",
    "nmpc": "expert-1: receding-horizon Gauss-Newton, Switch plan, Reach static target",
}
#: The shipped references: every rung's, on the held-out seeds.
SHIPPED_DIR = Path(eelenv.__file__).resolve().parent / "data" / "references"


def tuned_parameters(scene: Scene, *, quick: bool = False
                     ) -> tuple[dict[str, Any], dict[str, Score]]:
    """The tuned parameters of a scene's controllers (on training seeds; the first 8
    with ``quick``) and the rows of those that do not apply or fail to build (a row
    saying why, not an abort)."""
    from eelenv.dynamics.task import build_task

    from .controllers import LQR, SHAPE_WEIGHTS, NotApplicable, Proprioceptive

    task = build_task(scene)
    seeds = TRAIN_SEEDS[:8] if quick else TRAIN_SEEDS
    rows: dict[str, Score] = {}
    tuned: dict[str, Any] = {}
    try:
        Proprioceptive(task)
    except NotApplicable as exc:
        rows["proprioceptive"] = Score.unavailable("proprioceptive", "n/a", str(exc))
    except Exception as exc:  # noqa: BLE001 - a row with the message, not an abort
        rows["proprioceptive"] = Score.unavailable("proprioceptive", "failed",
                                                   f"{type(exc).__name__}: {exc}")
    else:
        g, g_table = tune(lambda v: Proprioceptive(task, gain=v), GAINS, scene, seeds=seeds)
        tuned.update(proprioceptive_gain=g, gain_table=g_table)
    w, w_table = tune(lambda v: LQR(task, shape_weight=v), SHAPE_WEIGHTS, scene, seeds=seeds)
    tuned.update(lqr_shape_weight=w, shape_weight_table=w_table)
    return tuned, rows


def expert_kind(scene: Scene) -> str:
    """Which expert a task has (:data:`eelenv.tasks.EXPERT_KINDS`): the one its rung
    names (:attr:`eelenv.tasks.Rung.expert`; :func:`eelenv.tasks.named_expert`). A
    scene that is no published task's preset (a rung's scene with fields overridden)
    gets the expert of its kind of task: ``"switch"``, the transition plan, where only
    an inadmissible shape ends an episode (termination "admissible"); ``"hedge"``,
    :class:`~eelenv.baselines.hedge.Hedge`, for a hold of the base in linear dynamics
    with no head target; ``"nmpc"``, the receding-horizon Gauss–Newton
    :class:`~eelenv.baselines.expert.Expert`, otherwise."""
    named = named_expert(scene)
    if named is not None:
        return named
    if scene.termination == "admissible":
        return "switch"
    if scene.dynamics == "linear" and scene.reach_radius == 0:
        return "hedge"
    return "nmpc"


def expert_controller(task: Any, shape_weight: float) -> Any:
    """The expert of a task (:func:`expert_kind`): the Switch rung's follows its
    transition plan (:mod:`eelenv.baselines.switch`); a linear hold's is the hedging
    :class:`~eelenv.baselines.hedge.Hedge` (with its rung's tuned settings, its β the
    rung's tuned one where it has one, else ``shape_weight``); every other task's is the
    receding-horizon :class:`~eelenv.baselines.expert.Expert`."""
    kind = expert_kind(task.scene)
    if kind == "switch":
        from .switch import rung_expert

        return rung_expert(task, shape_weight)
    if kind == "hedge":
        from .hedge import Hedge, tuned_settings

        beta = tuned_settings(task)[1]["shape_weight"]
        return Hedge(task, shape_weight=shape_weight if beta is None else beta)
    from .expert import Expert

    return Expert(task, shape_weight=shape_weight)


def build_controller(scene: Scene, label: str, tuned: dict[str, Any],
                     name: str | None = None) -> Any:
    """The controller ``label`` of ``scene`` with its tuned parameters (the same object in
    any process: a worker rebuilds it from these arguments). ``"<algo> (shipped)"`` is the
    learned policy shipped for the scene named ``name``; another label is a policy file path
    (:func:`~eelenv.baselines.scoring.as_policy`). Raises ``NotApplicable`` or the
    build's own error."""
    from eelenv.dynamics.task import build_task
    from eelenv.policies import shipped_policy

    from .controllers import LQR, MPC, Passive, Proprioceptive, QuasiStaticExpert
    from .report import CLONE, LEARNED, SHIPPED_SUFFIX
    from .rollout import as_policy

    task = build_task(scene)
    w = tuned.get("lqr_shape_weight", 0.0)
    makers = {"passive": lambda: Passive(task),
              "proprioceptive": lambda: Proprioceptive(task, gain=tuned["proprioceptive_gain"]),
              "lqr": lambda: LQR(task, shape_weight=w),
              "mpc": lambda: MPC(task, shape_weight=w),
              "expert": lambda: expert_controller(task, w),
              "expert-static": lambda: QuasiStaticExpert(task)}
    if label in makers:
        return makers[label]()
    if label == CLONE:
        from eelenv.policies import BCPolicy

        return BCPolicy.load(clone_path(name), name=CLONE)
    if label.endswith(SHIPPED_SUFFIX):
        if name is not None and label not in (LEARNED, shipped_label(name)):
            raise ValueError(f"{label!r}: the policy shipped for {name!r} is "
                             f"{shipped_label(name)!r}")
        pol = shipped_policy(name, name=label) if name is not None else None
        if pol is None:
            raise RuntimeError(f"no shipped policy for scene {name!r}")
        return pol
    return as_policy(label)


def clone_path(scene: str | None) -> Path:
    """``eelenv/data/bc_<scene>.npz``: the expert's behaviour clone shipped for a scene."""
    from eelenv.policies import shipped_clone_path

    if scene is None:
        raise RuntimeError("the behaviour clone needs the scene's name")
    return shipped_clone_path(scene)


def shipped_label(scene: str) -> str:
    """The row label of the policy shipped for ``scene``: ``"<algo> (shipped)"``."""
    from eelenv.policies import SHIPPED_SUFFIX, shipped_algo, shipped_policy_path

    return shipped_algo(shipped_policy_path(scene)) + SHIPPED_SUFFIX


def normalised(cost: float, refs: dict[str, Any]) -> float:
    """:func:`~eelenv.baselines.rollout.score_of` from a record of cost rates
    (``refs["passive"]["cost_rate"]``, ``refs["expert"]["cost_rate"]``, as a training
    run's ``references.json``): passive 0, the task's expert 1. ``ValueError`` when the
    record has no expert (runs scored on MPC before the ladder's score)."""
    if "expert" not in refs:
        raise ValueError("references without the expert's cost (written before the "
                         "score was the expert's): train again or rescore the run")
    return score_of(cost, refs["passive"]["cost_rate"], refs["expert"]["cost_rate"])


@cache
def _code_fingerprint() -> str:
    """The code of the ``eelenv`` package and of the baselines, without docstrings and
    comments (:func:`eelenv.cache.code_fingerprint`): the key of the *cached*
    references (a run-time cache follows the code; the shipped references are
    constants, keyed by the task and :data:`EXPERT_VERSIONS` only)."""
    import eelenv
    from eelenv.cache import code_fingerprint

    return code_fingerprint([Path(eelenv.__file__).resolve().parent,
                             Path(__file__).resolve().parent])


def _scene_fields(scene: Scene) -> dict[str, str]:
    return {name: repr(v) for name, v in scene.key_fields().items()}


def shipped_key(scene: Scene) -> str:
    """The key of a scene's shipped references: its fields, :data:`REFERENCE_FORMAT` and
    its expert's entry of :data:`EXPERT_VERSIONS` (not the seeds, which the file lists,
    nor the code)."""
    payload = {"format": REFERENCE_FORMAT, "scene": _scene_fields(scene),
               "expert": EXPERT_VERSIONS[expert_kind(scene)]}
    return key_of(payload)


def cache_key(scene: Scene, seeds: tuple[int, ...]) -> str:
    """The key of a cached (computed) references file: the scene, the seeds, the format,
    the expert's version and the code."""
    payload = {"format": REFERENCE_FORMAT, "scene": _scene_fields(scene), "seeds": list(seeds),
               "expert": EXPERT_VERSIONS[expert_kind(scene)], "code": _code_fingerprint()}
    return key_of(payload)


def shipped_path(name: str) -> Path:
    """``eelenv/data/references/references_<name>.json``: the shipped references of the
    preset ``name``."""
    return SHIPPED_DIR / f"references_{name}.json"


#: The per-episode entries of a reference run (:func:`~eelenv.baselines.scoring.episode_metrics`
#: without the kick test), each a list with one value per seed in the file.
EPISODE_KEYS = ("return", "steps", "failed", "cost_actuation", "cost_angle", "head_err",
                "drag_force")


def _episodes_record(r: dict[str, Any]) -> dict[str, Any]:
    """The JSON record of a run's per-episode metrics (floats exact: JSON keeps repr)."""
    rec = {k: np.asarray(r[k]).tolist() for k in EPISODE_KEYS}
    rec["report"] = json.loads(json.dumps(r.get("report", {}), default=str))
    rec["seconds"] = float(r.get("seconds", 0.0))
    return rec


def _episodes_of(rec: dict[str, Any], where: str, index: Sequence[int]) -> dict[str, Any]:
    """Per-episode metrics (arrays) of the episodes ``index`` of a record, checked:
    every entry present, one finite value per seed."""
    n = None
    out: dict[str, Any] = {}
    for k in EPISODE_KEYS:
        if k not in rec:
            raise ValueError(f"{where}: no {k!r}")
        v = np.asarray(rec[k], dtype=bool if k == "failed" else float)
        if v.ndim != 1 or (n is not None and v.size != n):
            raise ValueError(f"{where}: {k!r} has the wrong shape {v.shape}")
        if v.dtype != bool and not np.isfinite(v).all():
            raise ValueError(f"{where}: {k!r} is not finite")
        n = v.size
        out[k] = v[list(index)]
    out["steps"] = out["steps"].astype(int)
    out["recovery"] = np.zeros(0)
    out["report"] = dict(rec.get("report", {}))
    total = float(rec.get("seconds", 0.0))
    out["seconds"] = total * len(index) / n if n else 0.0
    return out


def _provenance() -> dict[str, Any]:
    """What produced a references file: versions, the commit, the machine."""
    import platform
    import subprocess

    import scipy

    import eelenv

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent, timeout=10,
                                check=True).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10,
                                    cwd=Path(__file__).resolve().parent).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    try:
        import casadi

        casadi_version = casadi.__version__
    except ImportError:
        casadi_version = None
    return {"eelenv": eelenv.__version__, "commit": commit, "dirty": dirty,
            "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "casadi": casadi_version,
            "machine": platform.machine()}


def _body(scene: Scene, key: str, seeds: Sequence[int], r_passive: dict[str, Any],
          r_expert: dict[str, Any], tuned: dict[str, Any], notes: dict[str, str]
          ) -> dict[str, Any]:
    from eelenv.tasks import rung_of

    name = preset_name(scene)
    try:
        rung = rung_of(name).id if name else None
    except ValueError:
        rung = None
    return {"format": REFERENCE_FORMAT, "key": key,
            "expert_version": EXPERT_VERSIONS[expert_kind(scene)],
            "scene_name": name, "rung": rung, "scene": _scene_fields(scene),
            "seeds": [int(s) for s in seeds], "tuned": tuned, "notes": notes,
            "passive": _episodes_record(r_passive), "expert": _episodes_record(r_expert),
            "provenance": _provenance()}


def _read_body(path: Path, key: str) -> dict[str, Any]:
    """A references file's checked body (:func:`eelenv.cache.read_cached`); ``ValueError``
    naming the file when it is unreadable, fails its SHA-256, or is for another scene,
    expert or format."""
    from eelenv.cache import read_cached

    return read_cached(path, key, _check_body)


def _check_body(body: dict[str, Any]) -> dict[str, Any]:
    seeds = body.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise ValueError("'seeds' must be a non-empty list of integers")
    for who in ("passive", "expert"):
        if not isinstance(body.get(who), dict):
            raise ValueError(f"no {who!r} record")
        _episodes_of(body[who], who, range(len(seeds)))
    if not isinstance(body.get("tuned"), dict) or not isinstance(body.get("notes"), dict):
        raise ValueError("'tuned' and 'notes' must be objects")
    return body


def _write_body(path: Path, body: dict[str, Any]) -> None:
    from eelenv.cache import write_cached

    write_cached(path, body["key"], body)


def _from_body(scene: Scene, body: dict[str, Any], seeds: Sequence[int], where: str,
               source: str) -> dict[str, Any]:
    """The references of ``seeds`` (all in ``body["seeds"]``) as :class:`Score` rows."""
    from .rollout import summarise

    index = _index_of(body, seeds)
    out = {who: summarise(who, scene, _episodes_of(body[who], f"{where}: {who}", index))
           for who in ("passive", "expert")}
    return {**out, "tuned": dict(body["tuned"]), "notes": dict(body["notes"]),
            "source": source, "provenance": dict(body.get("provenance", {}))}


def _shipped_body(scene: Scene, seeds: Sequence[int]) -> tuple[dict[str, Any], Path] | None:
    """The checked body of ``scene``'s shipped references file and its path, or None
    when none ships for ``seeds`` (not a preset, no file, or a seed the file lacks).
    Raises ``ValueError`` as :func:`shipped_references`."""
    name = preset_name(scene)
    if name is None:
        return None
    path = shipped_path(name)
    if not path.exists():
        return None
    body = _read_body(path, shipped_key(scene))
    if not set(seeds) <= set(body["seeds"]):
        return None
    return body, path


def shipped_references(scene: Scene, seeds: Sequence[int]) -> dict[str, Any] | None:
    """The shipped references of ``seeds`` on ``scene``, or None when none ship for it
    (not a preset, no file, or a seed the file lacks).

    Returns the :func:`reference_scores` record with ``"source"`` naming the file.
    Raises ``ValueError`` naming the file when the preset's file is corrupt or keyed
    for another definition of the task (a file is never used for another scene).
    """
    got = _shipped_body(scene, seeds)
    if got is None:
        return None
    body, path = got
    return _from_body(scene, body, seeds, str(path), f"shipped ({path.name})")


def shipped_episodes(scene: Scene, seeds: Sequence[int], who: str) -> dict[str, Any] | None:
    """The shipped episodes of ``who`` ("passive" or "expert") on ``seeds``, in their
    order, from one read of the file: ``{"episodes": …, "tuned": …, "file": …}``, the
    episodes as :func:`~eelenv.baselines.rollout.episode_metrics` gives them without
    the kick test (``recovery`` empty; ``report`` and ``seconds`` those of the shipped
    run, the seconds pro rata), the tuned parameters the shipped controllers were built
    with and the file's name; None where none ship for them. Raises ``ValueError`` as
    :func:`shipped_references`."""
    check_choice(who, "who", ("passive", "expert"))
    got = _shipped_body(scene, seeds)
    if got is None:
        return None
    body, path = got
    return {"episodes": _episodes_of(body[who], f"{path}: {who}", _index_of(body, seeds)),
            "tuned": dict(body["tuned"]), "file": path.name}


def _index_of(body: dict[str, Any], seeds: Sequence[int]) -> list[int]:
    """The positions of ``seeds`` (all in the file) in a body's episode lists."""
    pos = {int(s): i for i, s in enumerate(body["seeds"])}
    return [pos[int(s)] for s in seeds]


def _compute(scene: Scene, seeds: tuple[int, ...]) -> tuple[dict[str, Any], dict[str, Any],
                                                           dict[str, Any], dict[str, str]]:
    """Tune the scene's controllers, run the passive body and the expert on ``seeds``:
    (passive metrics, expert metrics, tuned, notes). The expert's failure raises."""
    from eelenv.dynamics.task import build_task

    from .controllers import Passive
    from .rollout import episode_metrics

    task = build_task(scene)
    tuned, rows = tuned_parameters(scene)
    r_passive = episode_metrics(Passive(task), scene, seeds)
    r_expert = episode_metrics(expert_controller(task, tuned["lqr_shape_weight"]), scene, seeds)
    notes = {k: f"{r.status}: {r.note}" for k, r in rows.items()}
    return r_passive, r_expert, tuned, notes


#: In-process memo: (scene, seeds) -> the references (failures are not kept).
_MEMO: dict[tuple[Scene, tuple[int, ...], bool], dict[str, Any] | str] = {}


def clear_memo() -> None:
    """Forget the references :func:`reference_scores` returned in this process (it then
    reads its disk cache, or the shipped files, again)."""
    _MEMO.clear()


def reference_scores(scene: Scene, seeds: Sequence[int], *, use_cache: bool = True,
                     use_shipped: bool = True) -> dict[str, Any] | str:
    """The passive body's and the expert's scores on ``seeds`` (``kicks=0``).

    The shipped references (:func:`shipped_references`: every rung's, for the held-out
    seeds) come first, so that a score depends only on the scored controller's own
    episodes, the same on every machine; then the run-time cache; then a computation
    (kept in the cache). A shipped file that cannot be used is a ``RuntimeWarning``
    naming it, then the references are computed.

    Returns
    -------
    dict or str
        ``{"passive": Score, "expert": Score, "tuned": dict, "notes": dict, "source":
        str}`` (``tuned``: as :func:`tuned_parameters`, the expert's shape weight among
        them; ``notes``: why a tuned controller does not apply; ``source``: "shipped
        (file)", "cache" or "computed"), or, when the expert cannot be built or run,
        a sentence saying why (never a made-up cost). The expert's failures are kept
        neither on disk nor in the process's memo; ``use_cache=False`` reads and
        writes neither the cache nor the memo.
    """
    from eelenv.cache import cache_file

    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    memo = (scene, seeds, use_shipped)
    if use_cache and memo in _MEMO:
        return _MEMO[memo]
    got: dict[str, Any] | None = None
    if use_shipped:
        try:
            got = shipped_references(scene, seeds)
        except ValueError as exc:
            warnings.warn(f"shipped references not used, computing them: {exc}",
                          RuntimeWarning, stacklevel=2)
    key = cache_key(scene, seeds)
    path = cache_file("references", key, ".json")
    if got is None and use_cache and path.exists():
        try:
            got = _from_body(scene, _read_body(path, key), seeds, str(path), "cache")
        except ValueError as exc:
            warnings.warn(f"reference file not used, computing again: {exc}",
                          RuntimeWarning, stacklevel=2)
    if got is None:
        try:
            r_passive, r_expert, tuned, notes = _compute(scene, seeds)
        except Exception as exc:  # noqa: BLE001 - the reason is the result
            return (f"score unavailable: the expert failed on this scene "
                    f"({type(exc).__name__}: {exc})")  # not memoised: may be transient
        body = _body(scene, key, seeds, r_passive, r_expert, tuned, notes)
        got = _from_body(scene, body, seeds, "computed", "computed")
        expert = got["expert"]
        if expert.status != "ok" or not math.isfinite(expert.cost_rate):
            return f"score unavailable: the expert's cost is {expert.cost_rate} ({expert.note})"
        if use_cache:
            try:
                _write_body(path, body)
            except OSError:
                pass  # a read-only cache is not an error; the references are not reused
    if use_cache:
        _MEMO[memo] = got
    return got


def drift(computed: Any, shipped: Any, seeds: Sequence[int], *, rtol: float = 1e-9
          ) -> dict[str, Any]:
    """How a reference row computed in this run differs from the shipped one, episode by
    episode: the seeds whose cost rate differs by more than ``rtol`` (relative), the
    largest difference, and the flipped episodes (held in one, lost in the other)."""
    a, b = np.asarray(computed.episode_costs), np.asarray(shipped.episode_costs)
    if a.shape != b.shape:
        raise ValueError(f"drift: {a.size} episodes computed, {b.size} shipped")
    diff = np.abs(a - b)
    moved = np.nonzero(diff > rtol * np.maximum(np.abs(b), 1.0))[0]
    ha, hb = np.asarray(computed.episode_held), np.asarray(shipped.episode_held)
    flipped = [{"seed": int(seeds[i]), "shipped": "held" if hb[i] else "lost",
                "now": "held" if ha[i] else "lost"} for i in np.nonzero(ha != hb)[0]]
    return {"episodes_moved": [int(seeds[i]) for i in moved],
            "max_cost_rate_difference": float(diff.max()) if diff.size else 0.0,
            "flipped": flipped,
            "cost_rate": {"computed": float(a.mean()), "shipped": float(b.mean())}}


def write_references(names: Sequence[str], out: str | Path = SHIPPED_DIR, *,
                     seeds: Sequence[int] | None = None, show: bool = True) -> list[Path]:
    """Compute and write ``references_<name>.json`` for each preset (or ladder id) in
    ``names`` on ``seeds`` (default: the held-out seeds), atomically: the per-episode
    metrics of the passive body and the expert, the tuned parameters, the key
    (:func:`shipped_key`) and the provenance (versions, commit, machine)."""
    from eelenv.progress import progress
    from eelenv.tasks import rung_of, scene_of

    from .rollout import DEFAULT_SEEDS

    seeds = tuple(int(s) for s in (DEFAULT_SEEDS if seeds is None else seeds))
    if not seeds:
        raise ValueError("seeds must not be empty")
    resolved = []
    for n in names:
        try:
            resolved.append(rung_of(n).scene)
        except ValueError:
            scene_of(n)  # ValueError naming it when it is no preset either
            resolved.append(n)
    out = Path(out)
    paths = []
    with progress(total=len(resolved), desc="references", unit="task", enabled=show) as bar:
        for name in resolved:
            scene = scene_of(name)
            r_passive, r_expert, tuned, notes = _compute(scene, seeds)
            body = _body(scene, shipped_key(scene), seeds, r_passive, r_expert, tuned, notes)
            out.mkdir(parents=True, exist_ok=True)
            path = out / f"references_{name}.json"
            _write_body(path, body)
            paths.append(path)
            bar.update(1)
            bar.set_postfix_str(name)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eelenv.baselines.references --tasks ladder [--out DIR]``: compute and
    write the shipped references (default: into ``eelenv/data/references``)."""
    import argparse

    from eelenv.tasks import LADDER

    ap = argparse.ArgumentParser(prog="python -m eelenv.baselines.references",
                                 description=main.__doc__)
    ap.add_argument("--tasks", nargs="+", required=True,
                    help="presets or ladder ids ('ladder': every rung)")
    ap.add_argument("--out", default=str(SHIPPED_DIR), help="folder of the files")
    args = ap.parse_args(argv)
    names = [r.scene for r in LADDER] if args.tasks == ["ladder"] else args.tasks
    try:
        paths = write_references(names, args.out)
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
