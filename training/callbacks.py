"""Training callbacks: held-out evaluation with the baselines harness, checkpoints, progress.

Evaluations and checkpoints run at rollout boundaries (``_on_rollout_start``),
after the previous update and before the next rollout, so a checkpoint holds the
learner exactly between two iterations and a resumed run repeats nothing.
Each callback's state is a plain dict (``state_dict``/``load_state_dict``) saved
in the checkpoint; ``check_state`` checks such a dict read from a file (any file can
be edited and its hash recomputed) before it is loaded.
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from eelenv.baselines.references import normalised
from eelenv.policies import NormalizedPolicy

__all__ = ["VALIDATION_SEEDS", "Checkpointer", "Clock", "ProgressBar", "ScoreEval",
           "run_references"]

#: Seeds for picking the best model during training: disjoint from the held-out
#: DEFAULT_SEEDS (which only report) and from the training copies' seeds (small ints).
VALIDATION_SEEDS = tuple(range(2_000_000, 2_000_032))


class Clock:
    """Wall time of a run, summed over its resumed pieces."""

    def __init__(self, offset: float = 0.0) -> None:
        self.offset, self.t0 = float(offset), time.perf_counter()

    def elapsed(self) -> float:
        return self.offset + time.perf_counter() - self.t0


def _number(value: Any, name: str, *, inf: bool = False) -> float:
    """A real number (not a bool; ``inf`` allows +inf, e.g. "never"), else
    ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) \
            or (math.isinf(value) and not (inf and value > 0)):
        raise ValueError(f"{name} must be a {'number or inf' if inf else 'finite number'}, "
                         f"got {value!r}")
    return float(value)


def _keys(d: Any, name: str, keys: Sequence[str]) -> dict[str, Any]:
    if not isinstance(d, dict) or sorted(d) != sorted(keys):
        got = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise ValueError(f"{name} must be a mapping of {sorted(keys)}, got {got}")
    return d


def run_references(scene: Any, seeds: Sequence[int]) -> dict[str, Any]:
    """Cost rates of the baselines on ``seeds``, tuned and scored as ``eelenv compare``
    does (:mod:`eelenv.baselines.references`): passive, proprioceptive, LQR, MPC and the
    task's expert, whose cost is the score's 1 (the passive body's is its 0).

    Where the proprioceptive law does not apply (angle sensors only) its entry has a
    NaN cost and a ``note`` saying why. Raises ``RuntimeError`` when the expert cannot
    be run on the scene (a score without its reference would be made up).
    """
    from eelenv.baselines.controllers import LQR, MPC, Proprioceptive
    from eelenv.baselines.references import reference_scores
    from eelenv.baselines.scoring import evaluate
    from eelenv.dynamics.task import build_task

    refs = reference_scores(scene, seeds)
    if isinstance(refs, str):
        raise RuntimeError(refs)
    tuned = refs["tuned"]
    task = build_task(scene)
    g, w = tuned.get("proprioceptive_gain"), tuned["lqr_shape_weight"]
    out: dict[str, Any] = {"proprioceptive_gain": g, "lqr_shape_weight": w,
                           "seeds": [int(s) for s in seeds]}
    for name in ("passive", "expert"):
        out[name] = {"cost_rate": refs[name].cost_rate, "survival": refs[name].survival}
    ctrls = {"proprioceptive": None if g is None else Proprioceptive(task, gain=g),
             "lqr": LQR(task, shape_weight=w), "mpc": MPC(task, shape_weight=w)}
    for name, c in ctrls.items():
        if c is None:  # a row saying why, its cost NaN (never a made-up number)
            out[name] = {"cost_rate": math.nan, "survival": math.nan,
                         "note": refs["notes"].get(name, "n/a")}
            continue
        s = evaluate(c, scene, seeds=seeds, kicks=0, growth_rate=False, name=name,
                     normalise_score=False)
        out[name] = {"cost_rate": s.cost_rate, "survival": s.survival}
    return out


def live_policy(model: Any) -> NormalizedPolicy:
    """The model being trained, with the current VecNormalize statistics frozen."""
    vn = model.get_vec_normalize_env()
    if vn is None or not vn.norm_obs:
        return NormalizedPolicy(model, name="live")
    rms = vn.obs_rms
    return NormalizedPolicy(model, rms.mean.copy(), rms.var.copy(), epsilon=vn.epsilon,
                            clip_obs=vn.clip_obs, name="live")


class ScoreEval(BaseCallback):
    """Every ``freq`` env steps, score the policy on held-out seeds (deterministic).

    Logs ``eval/cost_rate``, ``eval/survival`` and ``eval/score`` (expert-normalised),
    rewrites ``csv_path`` with the whole history, and records the first step and
    wall time at which the score reaches ``target``. The held-out seeds only
    report; the model is *chosen* on ``val_seeds``: whenever its validation cost
    is the lowest so far, ``save_best()`` is called (the RL Zoo's best model).
    """

    def __init__(self, scene: Any, refs: dict[str, Any], *, freq: int,
                 seeds: Sequence[int], target: float, csv_path: Path, clock: Clock,
                 bar: ProgressBar | None = None, val_seeds: Sequence[int] = (),
                 save_best: Callable[[], None] | None = None) -> None:
        super().__init__()
        self.scene, self.refs, self.freq = scene, refs, freq
        self.seeds, self.target, self.csv_path = tuple(seeds), target, csv_path
        self.clock, self.bar = clock, bar
        self.val_seeds, self.save_best = tuple(val_seeds), save_best
        self.history: list[dict[str, float]] = []
        self.next_eval = freq if freq > 0 else math.inf
        self.reached: dict[str, float] | None = None
        self.best_val = math.inf

    def state_dict(self) -> dict[str, Any]:
        return {"history": list(self.history), "next_eval": self.next_eval,
                "reached": self.reached, "best_val": self.best_val}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.check_state(d)
        self.history, self.next_eval, self.reached = list(d["history"]), d["next_eval"], \
            d["reached"]
        self.best_val = d["best_val"]

    @staticmethod
    def check_state(d: Any, name: str = "eval") -> None:
        """A :meth:`state_dict` as read from a file: ``history`` a list of rows of
        finite numbers (each with ``step``), ``next_eval`` and ``best_val`` numbers
        (inf: none yet), ``reached`` None or ``{step, seconds}``; ``ValueError``
        naming ``name`` and the entry."""
        _keys(d, name, ("history", "next_eval", "reached", "best_val"))
        if not isinstance(d["history"], list):
            raise ValueError(f"{name}.history must be a list of evaluation rows, got "
                             f"{type(d['history']).__name__}")
        for i, row in enumerate(d["history"]):
            if not isinstance(row, dict) or "step" not in row:
                raise ValueError(f"{name}.history[{i}] must be a row with a step, got "
                                 f"{str(row)[:80]}")
            for k, v in row.items():
                _number(v, f"{name}.history[{i}].{k}", inf=k.endswith("cost_rate"))
        _number(d["next_eval"], f"{name}.next_eval", inf=True)
        _number(d["best_val"], f"{name}.best_val", inf=True)
        if d["reached"] is not None:
            r = _keys(d["reached"], f"{name}.reached", ("step", "seconds"))
            for k, v in r.items():
                _number(v, f"{name}.reached.{k}")

    def evaluate(self) -> dict[str, float]:
        from eelenv.baselines.scoring import evaluate

        t0 = time.perf_counter()
        # normalise_score=False: the score is normalised() on the run's references
        s = evaluate(live_policy(self.model), self.scene, seeds=self.seeds, kicks=0,
                     growth_rate=False, name="live", normalise_score=False)
        row = {"step": float(self.model.num_timesteps), "seconds": self.clock.elapsed(),
               "cost_rate": s.cost_rate, "survival": s.survival,
               "score": normalised(s.cost_rate, self.refs),
               "eval_seconds": time.perf_counter() - t0}
        if self.val_seeds:
            v = evaluate(live_policy(self.model), self.scene, seeds=self.val_seeds, kicks=0,
                         growth_rate=False, name="live", normalise_score=False)
            row["val_cost_rate"] = v.cost_rate
            if v.cost_rate < self.best_val:
                self.best_val = v.cost_rate
                if self.save_best is not None:
                    self.save_best()
            row["best_val_cost_rate"] = self.best_val
        self.history.append(row)
        if self.reached is None and row["score"] >= self.target:
            self.reached = {"step": row["step"], "seconds": row["seconds"]}
        for k in ("cost_rate", "survival", "score"):
            self.logger.record(f"eval/{k}", row[k])
        self._write_csv()
        if self.bar is not None:
            self.bar.postfix = {"score": f"{row['score']:.3f}",
                                "surv": f"{row['survival']:.2f}"}
        return row

    def _write_csv(self) -> None:
        from eelenv.io import atomic_write_bytes

        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(self.history[0]))
        w.writeheader()
        w.writerows(self.history)
        atomic_write_bytes(self.csv_path, buf.getvalue().encode())

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps >= self.next_eval:
            self.evaluate()
            while self.next_eval <= self.model.num_timesteps:
                self.next_eval += self.freq

    def _on_step(self) -> bool:
        return True


class Checkpointer(BaseCallback):
    """Every ``freq`` env steps (at the next rollout boundary), ``save()``."""

    def __init__(self, save: Callable[[], None], freq: int) -> None:
        super().__init__()
        self.save, self.freq = save, freq
        self.next_save = freq if freq > 0 else math.inf

    def state_dict(self) -> dict[str, Any]:
        return {"next_save": self.next_save}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.check_state(d)
        self.next_save = d["next_save"]

    @staticmethod
    def check_state(d: Any, name: str = "checkpoint") -> None:
        """A :meth:`state_dict` as read from a file: ``next_save`` a number (inf:
        never); ``ValueError`` naming ``name`` and the entry."""
        _keys(d, name, ("next_save",))
        _number(d["next_save"], f"{name}.next_save", inf=True)

    def _on_rollout_start(self) -> None:
        n = self.model.num_timesteps
        if n >= self.next_save:
            while self.next_save <= n:
                self.next_save += self.freq
            self.save()

    def _on_step(self) -> bool:
        return True


class ProgressBar(BaseCallback):
    """A progress bar over env steps (resumed runs start where they left off).

    Drawn only on a terminal and once training has run for a second
    (:func:`eelenv.progress.progress`).
    """

    def __init__(self, enabled: bool = True) -> None:
        super().__init__()
        self.enabled = enabled
        self.postfix: dict[str, str] = {}
        self._bar: Any = None

    def _on_training_start(self) -> None:
        from eelenv.progress import progress  # terminal only, after 1 s

        total = int(self.locals["total_timesteps"])
        self._bar = progress(total=total, initial=self.model.num_timesteps, unit="step",
                             unit_scale=True, enabled=self.enabled)

    def _on_step(self) -> bool:
        self._bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        if self.postfix:
            self._bar.set_postfix(self.postfix, refresh=False)

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
