"""Scoring: every controller on the same held-out seeded episodes (docs/model.md §5).

An episode is one run of ``GardenEel-v1`` from ``reset(seed=s)`` to termination
(posture lost) or the horizon. All episodes of a controller run as one batch on
the native batched env, whose copy i reproduces the single env seeded with
``seeds[i]``, so every controller sees exactly the same starts and the same flow.

Metrics (means over episodes unless said):

* ``cost_rate`` — C·(1 − return/horizon) (:func:`eelenv.dynamics.outcome.cost_rate_of_return`,
  C the reward clip): the env's normalised cost per step, a lost
  posture charged at the clip rate for the rest of the episode (so it compares
  with and without failures); ``cost_actuation``, ``cost_angle`` — the two parts
  of the raw cost rate over the steps survived (units of the paper's J rate).
* ``head_angle_error`` — mean |θ(1) − θ*|; ``drag_force`` — mean Λ_D(t)∫sin²θ.
* ``survival`` — fraction of episodes reaching the horizon; ``time_to_failure`` —
  mean time (env time units) to loss among the lost ones.
* ``recovery_time`` — after a kick (reset with a smooth δθ of 0.3·max_deviation,
  in still water: the same scene without flow fluctuation), time until the
  shape is within 20 % of the kick of the same controller's unkicked run;
  ``recovered`` — the fraction of kicks recovered (lost or not: NaN).
* ``growth_rate`` — for linear controllers, log(spectral radius)/Δt of the closed
  loop on δθ (< 0: stable), from the env's own matrices.
* ``ceiling_fraction`` — the same against the hindsight ceiling (passive 0, the best
  return any controller could get knowing the episode's current in advance: 1), with
  ``ceiling_fraction_ci``; ``episode_held`` — per episode, held to the horizon.
* ``score`` — expert-normalised: 0 for passive, 1 for the expert, by
  (c_passive − c) / (c_passive − c_expert) on ``cost_rate``; ``score_ci`` and
  ``cost_rate_ci`` are 95 % percentile-bootstrap intervals over episodes (for the
  score the episodes are resampled jointly with the passive and expert runs on the
  same seeds: the three share starts and flow).
* ``status`` — "ok", "n/a" (the controller does not apply to the scene) or
  "failed" (it could not be built or run), with the reason in ``note``; a row that
  is not "ok" has NaN metrics and never aborts a comparison.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from eelenv.scene import Scene

from .rollout import (
    DEFAULT_SEEDS,
    TRAIN_SEEDS,
    Score,
    as_policy,
    bootstrap_ci,
    ceiling_fraction,
    episode_metrics,
    growth_rate_of,
    measure,
    merge_metrics,
    normalise,
    summarise,
    tune,
)

__all__ = ["DEFAULT_SEEDS", "TRAIN_SEEDS", "Score", "as_policy", "bootstrap_ci",
           "ceiling_fraction", "episode_metrics", "evaluate", "growth_rate_of", "measure",
           "merge_metrics", "normalise", "summarise", "tune"]


def evaluate(policy: Any, scene: Scene | None = None, *, seeds: Sequence[int] = DEFAULT_SEEDS,
             kicks: int = 8, name: str | None = None, growth_rate: bool = True,
             normalise_score: bool = True, ceiling: bool = True) -> Score:
    """Score ``policy`` on ``scene`` over the episodes seeded by ``seeds``.

    Parameters
    ----------
    policy : controller, SB3 model, model path or callable obs -> action
    scene : Scene, optional (default: the default scene)
    seeds : sequence of int
        One episode per seed (held-out by default).
    kicks : int
        Episodes of the recovery test (first ``kicks`` seeds); 0 skips it.
    normalise_score : bool
        Fill ``score`` (passive 0, expert 1) with the passive body's and the task's
        expert's costs on the same seeds
        (:func:`eelenv.baselines.references.reference_scores`: the comparison's
        expert and tuning, kept on disk). When False, or when the expert cannot be
        built or run, ``score`` is NaN and ``note`` says why.
    ceiling : bool
        With ``normalise_score``, also fill ``ceiling_fraction`` (passive 0, the
        hindsight ceiling 1: :func:`eelenv.baselines.ceiling.ceiling_costs`; shipped
        for the held-out seeds of the linear rungs, computed with a progress bar for
        other seeds; NaN with the reason in ``extra["ceiling"]`` where none is defined).
    """
    scene = scene or Scene()
    out = measure(policy, scene, seeds, kicks=kicks, name=name, growth_rate=growth_rate)
    if normalise_score:
        from .ceiling import ceiling_costs
        from .references import reference_scores

        refs = reference_scores(scene, seeds)
        if isinstance(refs, str):
            out.note = (out.note + "; " if out.note else "") + refs
        else:
            costs, why = ceiling_costs(scene, seeds) if ceiling else (None, "")
            normalise({out.name: out}, refs=refs, ceiling=costs, ceiling_note=why)
    else:
        out.note = out.note or "score not normalised (normalise_score=False): see compare()"
    return out
