"""The expert's run time against its error (``eelenv bench expert``).

Score and cost of :class:`eelenv.baselines.expert.Expert` against the horizon
length, the Gauss–Newton iterations per step (nonlinear mode) and the model
resolution n, with the time per decision. Scores are normalised within this run
(passive 0, the longest horizon 1) on the same held-out seeds. The time per step
is the median over one episode of one ``predict`` call on the single env (one
copy: what a real-time controller pays); the batched comparison amortises more.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .common import check_report_path, write_report

#: Seeds of the benchmark (held out: the DEFAULT_SEEDS range).
SEEDS = tuple(range(1_000_000, 1_000_016))


def _step_times(ctrl: Any, scene: Any, seed: int) -> list[float]:
    """Wall time of every ``predict`` over one single-env episode."""
    from ..baselines.rollout import play
    from ..envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(scene=scene)
    obs, _ = env.reset(seed=seed)
    ts = [s.predict_seconds for s in play(ctrl, env, obs)]
    env.close()
    return ts


def _row(scene: Any, seeds: tuple[int, ...], weight: float, **kw: Any) -> dict[str, Any]:
    from eelenv.baselines.expert import Expert
    from eelenv.baselines.scoring import evaluate

    from ..dynamics.task import build_task

    task = build_task(scene)
    ctrl = Expert(task, shape_weight=weight, **kw)
    s = evaluate(ctrl, scene, seeds=seeds, kicks=0, growth_rate=False, normalise_score=False)
    rep = ctrl.report()
    ts = _step_times(Expert(task, shape_weight=weight, **kw), scene, seeds[0])
    return {**kw, "n": scene.n, "cost_rate": s.cost_rate, "cost_ci": list(s.cost_rate_ci),
            "survival": s.survival, "episode_costs": s.episode_costs,
            "qp_per_decision": rep["qp_solves"] / max(rep["decisions"], 1),
            "fallbacks": rep["fallbacks"], "step_median_ms": 1e3 * float(np.median(ts)),
            "step_p90_ms": 1e3 * float(np.percentile(ts, 90)), "steps_timed": len(ts)}


def _normalise(rows: list[dict[str, Any]], passive: float, ref: float) -> None:
    for r in rows:
        r["score"] = (passive - r["cost_rate"]) / (passive - ref) if passive != ref else np.nan


def run(quick: bool = False) -> dict[str, Any]:
    from eelenv.baselines.controllers import Passive
    from eelenv.baselines.scoring import evaluate

    from ..dynamics.task import build_task
    from ..tasks import scene_of

    seeds = SEEDS[:8] if quick else SEEDS
    out: dict[str, Any] = {"seeds": list(seeds)}
    horizons = (5, 10, 20, 40) if quick else (5, 10, 20, 40, 80)
    # (scene label, scene, shape weight): the comparison's tuned weights (β = 3000
    # default, 100 forward); the weak-actuator scene is where the bounds bind.
    cases = [("default", scene_of("default"), 3000.0),
             ("weak actuators", scene_of("default", actuator_scale=0.5, flow_amplitude=0.03),
              1000.0)]
    for label, sc, w in cases:
        cp = evaluate(Passive(build_task(sc)), sc, seeds=seeds, kicks=0, growth_rate=False,
                      normalise_score=False).cost_rate
        rows = [_row(sc, seeds, w, horizon=h) for h in horizons]
        _normalise(rows, cp, rows[-1]["cost_rate"])
        out[f"horizon: {label}"] = {"passive": cp, "shape_weight": w, "rows": rows}
    sc = scene_of("default", dynamics="nonlinear")
    cp = evaluate(Passive(build_task(sc)), sc, seeds=seeds[:8], kicks=0, growth_rate=False,
                  normalise_score=False).cost_rate
    rows = [_row(sc, seeds[:8], 3000.0, horizon=20, iterations=i) for i in (1, 2, 3, 4)]
    rows += [_row(sc, seeds[:8], 3000.0, horizon=h, iterations=2) for h in (10, 40)]
    _normalise(rows, cp, rows[3]["cost_rate"])
    out["iterations: default, nonlinear"] = {"passive": cp, "shape_weight": 3000.0,
                                             "rows": rows}
    rows = []
    for n in ((16, 24) if quick else (16, 24, 32)):
        sc = scene_of("default", n=n)
        cpn = evaluate(Passive(build_task(sc)), sc, seeds=seeds, kicks=0, growth_rate=False,
                       normalise_score=False).cost_rate
        r = _row(sc, seeds, 3000.0, horizon=20)
        r["passive"] = cpn
        rows.append(r)
    for r in rows:
        r["score"] = (r["passive"] - r["cost_rate"]) / (r["passive"] - rows[-1]["cost_rate"])
    out["resolution: default, H = 20"] = {"rows": rows}
    out["goal"] = _goal(out["horizon: default"]["rows"])
    return out


def _goal(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The shortest horizon whose score is within 1 % of twice its length, and its step."""
    by_h = {r["horizon"]: r for r in rows}
    for h in sorted(by_h):
        if 2 * h in by_h and abs(by_h[h]["score"] - by_h[2 * h]["score"]) <= 0.01:
            r = by_h[h]
            return {"horizon": h, "score": r["score"], "score_2h": by_h[2 * h]["score"],
                    "step_median_ms": r["step_median_ms"],
                    "met": bool(r["step_median_ms"] <= 10.0)}
    return {"horizon": None, "met": False}


def main(quick: bool = False, out: str | None = None) -> dict[str, Any]:
    """Run the benchmark and print one table per sweep."""
    check_report_path(out)  # before the work, not after it
    t0 = time.perf_counter()
    rep = run(quick=quick)
    for name, block in rep.items():
        if not isinstance(block, dict) or "rows" not in block:
            continue
        print(f"\n== expert, {name}" + (f" (passive cost {block['passive']:.4g}, β = "
                                         f"{block['shape_weight']:g})" if "passive" in block
                                         else ""))
        print(f"{'H':>4}{'iter':>5}{'n':>4}{'score':>9}{'cost':>9}{'95% CI':>18}{'surv':>6}"
              f"{'QP/dec':>8}{'fallb':>6}{'step ms':>9}{'p90 ms':>8}")
        for r in block["rows"]:
            lo, hi = r["cost_ci"]
            print(f"{r['horizon']:>4}{r.get('iterations', 1):>5}{r['n']:>4}{r['score']:9.4f}"
                  f"{r['cost_rate']:9.4f}{f'[{lo:.4g}, {hi:.4g}]':>18}{r['survival']:6.2f}"
                  f"{r['qp_per_decision']:8.3f}{r['fallbacks']:>6}{r['step_median_ms']:9.2f}"
                  f"{r['step_p90_ms']:8.2f}")
    g = rep["goal"]
    print(f"\ngoal (median step ≤ 10 ms at a horizon within 1 % of twice its length, default "
          f"scene, n = 24): H = {g.get('horizon')}, "
          + (f"score {g['score']:.4f} vs {g['score_2h']:.4f} at 2H, median step "
             f"{g['step_median_ms']:.2f} ms → {'met' if g['met'] else 'NOT met'}"
             if g.get("horizon") else "no horizon within 1 % → NOT met"))
    print(f"({time.perf_counter() - t0:.0f} s)")
    write_report(out, rep)
    return rep
