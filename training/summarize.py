"""Aggregate training runs: ``python -m eelenv.training.summarize runs/bench``.

Reads every ``*/summary.json`` below the folder and prints, per scene, one row per
training seed and the mean ± std: PPO's held-out cost, survival and
expert-normalised score (passive 0, the task's expert 1), the step and wall time at which the
evaluation first reached the target score, and the same normalised score of the
LQR and the proprioceptive law on the same held-out seeds.
"""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.baselines.references import normalised

__all__ = ["collect", "main", "table"]


def collect(root: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Runs by scene: seed, final metrics, time to target, reference scores."""
    runs: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for p in sorted(Path(root).glob("**/summary.json")):
        s = json.loads(p.read_text())
        refs, reached = s["references"], s["reached_target"]
        if "expert" not in refs:  # scored on MPC, before the ladder's score: not mixed in
            print(f"skipped {p.parent}: scored against MPC (before the score was the "
                  f"task's expert's)", file=sys.stderr)
            continue
        runs[s["config"]["scene"]].append({
            "run": p.parent.name, "seed": s["config"]["seed"], "steps": s["steps"],
            "seconds": s["train_seconds"], "cost": s["final"]["cost_rate"],
            "survival": s["final"]["survival"], "score": s["final"]["score"],
            "max_eval": s["best_eval"]["score"],
            "chosen": (s["best_on_validation"] or {}).get("score", math.nan),
            "target": s["target_score"],
            "steps_to_target": reached["step"] if reached else math.nan,
            "seconds_to_target": reached["seconds"] if reached else math.nan,
            "lqr": normalised(refs["lqr"]["cost_rate"], refs),
            "proprioceptive": normalised(refs["proprioceptive"]["cost_rate"], refs),
            "lqr_cost": refs["lqr"]["cost_rate"], "expert_cost": refs["expert"]["cost_rate"],
            "passive_cost": refs["passive"]["cost_rate"],
            "proprioceptive_cost": refs["proprioceptive"]["cost_rate"]})
    return dict(runs)


def table(runs: dict[str, list[dict[str, Any]]]) -> str:
    cols = ("seed", "score", "cost", "survival", "chosen", "max_eval", "steps_to_target",
            "seconds_to_target", "steps", "seconds")
    w = 22
    lines = []
    for scene, rows in runs.items():
        r0 = rows[0]
        lines.append(f"\nscene {scene!r}: references on the held-out seeds — cost passive "
                     f"{r0['passive_cost']:.3f}, proprioceptive {r0['proprioceptive_cost']:.3f} "
                     f"(score {r0['proprioceptive']:.3f}), LQR {r0['lqr_cost']:.3f} (score "
                     f"{r0['lqr']:.3f}), expert {r0['expert_cost']:.3f} (score 1)")
        lines.append("  " + "".join(f"{c:>{w}}" for c in cols))
        for r in rows:
            lines.append("  " + "".join(f"{r[c]:>{w}.4g}" if isinstance(r[c], float)
                                        else f"{r[c]:>{w}}" for c in cols))
        mean = ["mean±std"]
        for c in cols[1:]:
            v = np.array([r[c] for r in rows], dtype=float)
            ok = v[np.isfinite(v)]
            mean.append(f"{ok.mean():.4g}±{ok.std():.2g} ({ok.size}/{v.size})" if ok.size
                        else "—")
        lines.append("  " + "".join(f"{m:>{w}}" for m in mean))
    lines.append("\nscore, cost, survival: the final model on the held-out seeds (score: "
                 "expert-normalised, passive 0, expert 1); chosen: held-out score of the model "
                 "picked on validation seeds (best/); max_eval: best held-out evaluation "
                 "during training (reported, never used to choose); *_to_target: first "
                 "evaluation at or above the target score (wall time includes "
                 "evaluations); (k/n): runs with a finite value.")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m eelenv.training.summarize",
                                 description="The table of a folder of training runs "
                                             "(their summary.json files).")
    ap.add_argument("root", nargs="?", default="runs/bench",
                    help="the folder of run folders (default: %(default)s)")
    root = ap.parse_args(argv).root
    runs = collect(root)
    if not runs:
        print(f"no summary.json under {root}")
        return 1
    print(table(runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
