"""Measurements of the reach rung (docs/ladder-reach.md).

``python tools/reach_rung.py scores`` — passive, LQR, linear MPC and the expert on
the "reach" preset over the 32 held-out seeds (``baselines.scoring.DEFAULT_SEEDS``),
``evaluate(..., normalise_score=False)`` then ``normalise``; the shape weight β is
the LQR's tuned on the training seeds (the comparison's rule) unless ``--beta``.

``python tools/reach_rung.py accuracy`` — the nonlinear mode's shape error during
the expert's transient toward the farthest held-out target, against the
converged collocation/Radau reference, by the project's accuracy protocol
(``eelenv.bench.stepping.episode_accuracy``), for the preset's sub-stepping and a
few alternatives, with the step time ratio to GardenEel-v1 (``bench env``'s).

``python tools/reach_rung.py region`` — the static optimum with the head put on
the target exactly at points of the region's edge: feasible within |a| ≤ 1?
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np


def _scene(**kw: Any) -> Any:
    from eelenv.tasks import scene_of

    return scene_of("reach", **kw)


def scores(beta: float | None = None, seeds: int = 32) -> dict[str, Any]:
    from eelenv.baselines.controllers import LQR, MPC, Passive, Proprioceptive
    from eelenv.baselines.expert import SHAPE_WEIGHTS, Expert
    from eelenv.baselines.scoring import DEFAULT_SEEDS, TRAIN_SEEDS, evaluate, normalise, tune
    from eelenv.dynamics.task import build_task

    sc = _scene()
    task = build_task(sc)
    table = None
    if beta is None:
        beta, table = tune(lambda v: LQR(task, shape_weight=v), SHAPE_WEIGHTS, sc,
                           seeds=TRAIN_SEEDS)
    rows: dict[str, Any] = {}
    try:
        Proprioceptive(task)
    except ValueError as exc:
        rows["proprioceptive"] = f"n/a: {exc}"
    res = {}
    for name, make in (("passive", lambda: Passive(task)),
                       ("lqr", lambda: LQR(task, shape_weight=beta)),
                       ("mpc", lambda: MPC(task, shape_weight=beta)),
                       ("expert", lambda: Expert(task, shape_weight=beta))):
        t0 = time.perf_counter()
        res[name] = evaluate(make(), sc, seeds=DEFAULT_SEEDS[:seeds], kicks=0,
                             normalise_score=False, name=name)
        res[name].extra["wall"] = time.perf_counter() - t0
    normalise(res)
    for name, s in res.items():
        rows[name] = {"score": s.score, "score_ci": s.score_ci, "cost_rate": s.cost_rate,
                      "survival": s.survival, "cost_actuation": s.cost_actuation,
                      "seconds": s.extra["wall"],
                      "static_failures": s.extra.get("static_failures"),
                      "fallbacks": s.extra.get("fallbacks")}
    return {"beta": beta, "tuning": table, "rows": rows}


def farthest_seed(sc: Any) -> int:
    """The held-out seed whose first target is farthest from the base's head."""
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.dynamics.noise import key_from_seed
    from eelenv.dynamics.task import build_task

    task = build_task(sc)
    keys = key_from_seed(np.array(DEFAULT_SEEDS))
    T = task.targets(keys, np.zeros(len(DEFAULT_SEEDS), np.uint64))
    return int(DEFAULT_SEEDS[int(np.argmax(np.hypot(*(T - task.head_base).T)))])


def accuracy(steps: int = 60, m: int = 48) -> dict[str, Any]:
    """The expert's first ``steps`` steps toward the farthest held-out target, measured
    by the project's accuracy protocol (:func:`eelenv.bench.stepping.episode_accuracy`:
    the one-step error against the collocation/Radau reference of resolution ``m`` at
    every step, and the trajectory error of the reference's replay of the episode
    from its start), for the preset and a few other sub-steppings; and the preset's
    step time against GardenEel-v1's as ``bench env`` measures it."""
    from eelenv.baselines.expert import Expert
    from eelenv.bench.stepping import episode_accuracy, speed_ratio
    from eelenv.dynamics.task import build_task

    out: dict[str, Any] = {}
    base = _scene()
    seed = farthest_seed(base)
    out["seed"] = seed
    for label, kw in (("preset", {}), ("auto sub-steps, no error control", {"substep_tol": None}),
                      ("tol 5e-3", {"substep_tol": 5e-3}), ("tol 1e-3", {"substep_tol": 1e-3}),
                      ("64 fixed", {"substeps": 64, "substep_tol": None})):
        sc = base.replace(**kw)
        got = episode_accuracy(sc, Expert(build_task(sc), shape_weight=3000.0), seed=seed,
                               steps=steps, m=m, trajectory=True)
        out[label] = {"one_step_error": got["error"], "trajectory_error": got["trajectory_error"],
                      "trajectory_error_first_10": max(got["trajectory_errors"][:10], default=0.0),
                      "max_dtheta": got["max_dtheta"], "steps": got["steps"]}
    out["step_time_ratio_to_GardenEel-v1"] = speed_ratio(base)
    return out


def region(points: int = 12) -> dict[str, Any]:
    from eelenv.baselines.reach import static_optimum
    from eelenv.dynamics.task import build_task

    task = build_task(_scene())
    R = task.scene.reach_radius
    ang = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    T = task.reach_center + R * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    X, A, ok, status = static_optimum(task, T, hard=True)
    miss = np.hypot(*(task.head_position(X) - T).T)
    return {"targets": T.tolist(), "ok": ok.tolist(), "max_action": np.abs(A).max(1).tolist(),
            "max_shape": np.abs(X).max(1).tolist(), "miss": miss.tolist(), "status": status}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("scores", "accuracy", "region"))
    ap.add_argument("--beta", type=float, default=None)
    ap.add_argument("--seeds", type=int, default=32)
    args = ap.parse_args()
    if args.what == "scores":
        rep = scores(args.beta, args.seeds)
    elif args.what == "accuracy":
        rep = accuracy()
    else:
        rep = region()
    print(json.dumps(rep, indent=1, default=float))


if __name__ == "__main__":
    main()
