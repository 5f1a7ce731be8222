"""The two references of every score: the passive body (0) and the task's expert (1).

One definition, used by the comparison (``eelenv compare``), by
:func:`eelenv.baselines.scoring.evaluate` and by the training runs' held-out scores
(``eelenv.training``), so that a learned policy is scored the ladder's way:

* :func:`tuned_parameters` — the proprioceptive gain and the LQR shape weight of a
  scene, picked on the training seeds (``TRAIN_SEEDS``) from ``GAINS`` and
  ``SHAPE_WEIGHTS`` (the expert and MPC use the LQR's weight);
* :func:`expert_controller` — the expert of a task: the Switch rung's transition plan
  (termination ``"admissible"``) or the receding-horizon
  :class:`~eelenv.baselines.expert.Expert`;
* :func:`reference_scores` — the passive and expert :class:`Score` on given seeds.

The expert is the slowest controller of a hard rung (minutes for 32 Gusts
episodes), so :func:`reference_scores` keeps its result on disk
(``references-<key>.json`` in :func:`eelenv.scene.cache_dir`). The key hashes the
scene's fields, the seeds, :data:`REFERENCE_FORMAT` and the source code of the
physics and the controllers (every ``.py`` file of ``eelenv`` and of the baselines):
any edit of either computes the references again. The file holds the SHA-256 of its
content; one that fails it, or whose key differs, is reported with a
:class:`RuntimeWarning` and recomputed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import warnings
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

from eelenv.scene import Scene

from .scoring import TRAIN_SEEDS, Score, evaluate, tune

__all__ = ["GAINS", "REFERENCE_FORMAT", "expert_controller", "normalised",
           "reference_scores", "tuned_parameters"]

#: Candidate proprioceptive gains tuned on TRAIN_SEEDS.
GAINS = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 4.0)
#: Bump when what a reference means changes (invalidates the cached files).
REFERENCE_FORMAT = 1


def tuned_parameters(scene: Scene, *, quick: bool = False
                     ) -> tuple[dict[str, Any], dict[str, Score]]:
    """The tuned parameters of a scene's controllers (on training seeds; the first 8
    with ``quick``) and the rows of those that do not apply or fail to build (a row
    saying why, not an abort)."""
    from eelenv.dynamics.task import build_task

    from .controllers import LQR, NotApplicable, Proprioceptive
    from .expert import SHAPE_WEIGHTS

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


def expert_controller(task: Any, shape_weight: float) -> Any:
    """The expert of a task: the Switch rung's (termination "admissible") follows its
    transition plan (:mod:`eelenv.baselines.switch`); every other task's is the
    receding-horizon :class:`~eelenv.baselines.expert.Expert`."""
    if task.scene.termination == "admissible":
        from .switch import rung_expert

        return rung_expert(task, shape_weight)
    from .expert import Expert

    return Expert(task, shape_weight=shape_weight)


def normalised(cost: float, refs: dict[str, Any]) -> float:
    """(c_passive − c)/(c_passive − c_expert) from a record of cost rates
    (``refs["passive"]["cost_rate"]``, ``refs["expert"]["cost_rate"]``, as a training
    run's ``references.json``): passive 0, the task's expert 1. ``ValueError`` when the
    record has no expert (runs scored on MPC before the ladder's score)."""
    if "expert" not in refs:
        raise ValueError("references without the expert's cost (written before the "
                         "score was the expert's): train again or rescore the run")
    cp, ce = refs["passive"]["cost_rate"], refs["expert"]["cost_rate"]
    return (cp - cost) / (cp - ce) if cp != ce else math.nan


@cache
def _code_fingerprint() -> str:
    """SHA-256 of every ``.py`` file of the ``eelenv`` package and of the baselines."""
    import eelenv

    roots = (Path(eelenv.__file__).resolve().parent, Path(__file__).resolve().parent)
    h = hashlib.sha256()
    for root in roots:
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _key(scene: Scene, seeds: tuple[int, ...]) -> str:
    fields = {f.name: repr(getattr(scene, f.name)) for f in dataclasses.fields(scene)}
    payload = {"format": REFERENCE_FORMAT, "scene": fields, "seeds": list(seeds),
               "code": _code_fingerprint()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]


def _score_of(d: dict[str, Any]) -> Score:
    names = {f.name for f in dataclasses.fields(Score)}
    if set(d) != names:
        raise ValueError(f"a Score has the fields {sorted(names)}, got {sorted(d)}")
    d = dict(d)
    for k in ("score_ci", "cost_rate_ci"):
        d[k] = tuple(d[k])
    return Score(**d)


def _digest(body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=float).encode()).hexdigest()


def _read(path: Path, key: str) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
        body = doc["body"]
        if doc.get("sha256") != _digest(body):
            raise ValueError("its SHA-256 does not match its content")
        if body.get("key") != key:
            raise ValueError("it is for another scene, seeds or code")
        return {"passive": _score_of(body["passive"]), "expert": _score_of(body["expert"]),
                "tuned": dict(body["tuned"]), "notes": dict(body["notes"])}
    except (OSError, ValueError, KeyError, TypeError) as e:
        warnings.warn(f"reference file {path} not used, computing again: {e}",
                      RuntimeWarning, stacklevel=3)
        return None


#: In-process memo: (scene, seeds) -> the references (failures are not kept).
_MEMO: dict[tuple[Scene, tuple[int, ...]], dict[str, Any] | str] = {}


def reference_scores(scene: Scene, seeds: Sequence[int], *, use_cache: bool = True
                     ) -> dict[str, Any] | str:
    """The passive body's and the expert's scores on ``seeds`` (``kicks=0``).

    Returns
    -------
    dict or str
        ``{"passive": Score, "expert": Score, "tuned": dict, "notes": dict}``
        (``tuned``: as :func:`tuned_parameters`, the expert's shape weight among
        them; ``notes``: why a tuned controller does not apply), or, when the
        expert cannot be built or run, a sentence saying why (never a made-up cost).
        The expert's failures are kept neither on disk nor in the process's memo;
        ``use_cache=False`` reads and writes neither.
    """
    from eelenv.io import atomic_write_json
    from eelenv.scene import cache_dir

    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    memo = (scene, seeds)
    if use_cache and memo in _MEMO:
        return _MEMO[memo]
    key = _key(scene, seeds)
    path = cache_dir() / f"references-{key}.json"
    got = _read(path, key) if use_cache else None
    if got is None:
        from eelenv.dynamics.task import build_task

        from .controllers import Passive

        task = build_task(scene)
        tuned, rows = tuned_parameters(scene)
        passive = evaluate(Passive(task), scene, seeds=seeds, kicks=0, growth_rate=False,
                           normalise_score=False, name="passive")
        try:
            expert = evaluate(expert_controller(task, tuned["lqr_shape_weight"]), scene,
                              seeds=seeds, kicks=0, growth_rate=False,
                              normalise_score=False, name="expert")
        except Exception as exc:  # noqa: BLE001 - the reason is the result
            return (f"score unavailable: the expert failed on this scene "
                    f"({type(exc).__name__}: {exc})")  # not memoised: may be transient
        if expert.status != "ok" or not math.isfinite(expert.cost_rate):
            return f"score unavailable: the expert's cost is {expert.cost_rate} ({expert.note})"
        notes = {k: f"{r.status}: {r.note}" for k, r in rows.items()}
        got = {"passive": passive, "expert": expert, "tuned": tuned, "notes": notes}
        if use_cache:
            body = {"key": key, "passive": passive.as_dict(), "expert": expert.as_dict(),
                    "tuned": tuned, "notes": notes}
            try:
                atomic_write_json(path, {"body": body, "sha256": _digest(body)})
            except OSError:
                pass  # a read-only cache is not an error; the references are not reused
    if use_cache:
        _MEMO[memo] = got
    return got
