"""Discrimination on the Switch rung (issue 13, rung 6): scores on the held-out seeds.

    .venv/bin/python tools/switch_scores.py [--episodes 32] [--kicks 0]

Scores passive, proprioceptive, LQR, linear MPC (LQR's shape weight tuned on the
training seeds, as the comparison does), the receding-horizon nonlinear
:class:`~eelenv.baselines.expert.Expert` that holds the base ("expert (hold)") and
the rung's expert (:func:`eelenv.baselines.switch.rung_expert`) with
``baselines.scoring.evaluate(..., normalise_score=False)`` + ``normalise``
(passive 0, expert 1). Prints the table, the plan's solve and the expert's time
per step, and says whether the best of passive, proprioceptive and LQR is ≤ 0.8.
"""

from __future__ import annotations

import argparse
import math
import time


def main(episodes: int = 32, kicks: int = 0) -> dict:
    from eelenv.baselines.compare import SHAPE_WEIGHTS
    from eelenv.baselines.controllers import LQR, MPC, Passive, Proprioceptive
    from eelenv.baselines.expert import Expert
    from eelenv.baselines.scoring import DEFAULT_SEEDS, TRAIN_SEEDS, evaluate, normalise, tune
    from eelenv.baselines.switch import rung_expert

    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    scene = scene_of("switch")
    task = build_task(scene)
    seeds = DEFAULT_SEEDS[:episodes]
    t0 = time.perf_counter()
    w, _ = tune(lambda v: LQR(task, shape_weight=v), SHAPE_WEIGHTS, scene, seeds=TRAIN_SEEDS)
    g = 0.0
    try:
        from eelenv.baselines.compare import GAINS

        g, _ = tune(lambda v: Proprioceptive(task, gain=v), GAINS, scene, seeds=TRAIN_SEEDS)
    except ValueError:
        pass
    expert = rung_expert(task, w)
    ctrls = [("passive", Passive(task)), ("proprioceptive", Proprioceptive(task, gain=g)),
             ("lqr", LQR(task, shape_weight=w)), ("mpc", MPC(task, shape_weight=w)),
             ("expert (hold)", Expert(task, shape_weight=w)), ("expert", expert)]
    scores = {}
    for label, c in ctrls:
        scores[label] = evaluate(c, scene, seeds=seeds, name=label, kicks=kicks,
                                 normalise_score=False)
    normalise(scores)
    rep = expert.report()
    print(f"Switch rung, {episodes} held-out seeds (LQR shape weight {w:g}, "
          f"proprioceptive gain {g:g}); c_ref = {task.cost_ref:.1f}")
    print(f"  {'controller':<16}{'score':>8}{'  95% CI':>18}{'cost rate':>11}{'survival':>10}"
          f"{'seconds':>9}")
    for label, s in scores.items():
        ci = f"[{s.score_ci[0]:.2f}, {s.score_ci[1]:.2f}]"
        print(f"  {label:<16}{s.score:8.3f}{ci:>18}{s.cost_rate:11.3f}{s.survival:10.2f}"
              f"{s.seconds:9.1f}")
    best = max(scores[k].score for k in ("passive", "proprioceptive", "lqr")
               if not math.isnan(scores[k].score))
    per_step = rep["seconds"] / max(rep["steps"], 1)
    print(f"  plan: {rep['plan_status']} ({rep['plan_steps']} steps, mean c/c_ref "
          f"{rep['plan_cost']:.3f}); expert {1e3 * per_step:.2f} ms per batched step "
          f"({rep['decisions']} decisions), saturated decisions {rep['saturated']}")
    print(f"  best of passive, proprioceptive, LQR: {best:.3f} "
          f"({'≤' if best <= 0.8 else '>'} 0.8); total {time.perf_counter() - t0:.0f} s")
    return {"scores": {k: v.as_dict() for k, v in scores.items()}, "expert": rep, "best": best}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--kicks", type=int, default=0)
    a = ap.parse_args()
    main(a.episodes, a.kicks)
