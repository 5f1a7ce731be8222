"""Measurements of the reach rung (docs/ladder-reach.md).

``python tools/reach_rung.py scores`` — passive, LQR, linear MPC and the expert on
the "reach" preset over the 32 held-out seeds (``baselines.scoring.DEFAULT_SEEDS``),
``evaluate(..., normalise_score=False)`` then ``normalise``; the shape weight β is
the LQR's tuned on the training seeds (the comparison's rule) unless ``--beta``.

``python tools/reach_rung.py accuracy`` — the nonlinear mode's shape error during
the expert's transient toward the farthest held-out target, against the
converged collocation/Radau reference (``CollocationReference.replay``), for the
preset's sub-stepping and a few alternatives, with the step time ratio to linear.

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


def _expert_episode(sc: Any, seed: int, steps: int) -> tuple[Any, Any, Any, Any]:
    """The expert's first ``steps`` steps on the single env: (env, δθ₀, actions, d)."""
    from eelenv.baselines.expert import Expert
    from eelenv.envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(scene=sc)
    ctrl = Expert(env.task, shape_weight=3000.0)
    obs, _ = env.reset(seed=seed)
    x0 = env.dtheta
    acts, ds, got = [], [], []
    state = None
    for j in range(steps):
        a, state = ctrl.predict(obs, state, episode_start=np.array([j == 0]))
        obs, _, term, _, info = env.step(a)
        xi = info["flow_speed"] - 1.0
        acts.append(np.clip(np.asarray(a, dtype=float), -1, 1))
        ds.append(xi * (2.0 + xi))
        got.append(env.dtheta)
        if term:
            break
    return env, x0, (np.array(acts), np.array(ds)), np.array(got)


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
    from eelenv.dynamics.reference import CollocationReference

    out: dict[str, Any] = {}
    base = _scene()
    seed = farthest_seed(base)
    out["seed"] = seed
    for label, kw in (("preset", {}), ("auto sub-steps, no error control", {"substep_tol": None}),
                      ("tol 5e-3", {"substep_tol": 5e-3}), ("tol 1e-3", {"substep_tol": 1e-3}),
                      ("64 fixed", {"substeps": 64, "substep_tol": None})):
        sc = base.replace(**kw)
        env, x0, (acts, ds), got = _expert_episode(sc, seed, steps)
        ref = CollocationReference.for_task(env.task, m=m)
        want = ref.replay(x0, acts, ds, env.task.n)
        err = np.abs(got - want).max(axis=1)
        out[label] = {"max_error": float(err.max()), "step_of_max": int(err.argmax()),
                      "max_motion": float(np.abs(want).max()),
                      "error_first_10": float(err[:10].max())}
    out["time_ratio_to_linear (random small actions)"] = step_time_ratio(base, 2000)
    _, _, (acts, _), _ = _expert_episode(base, seed, 400)
    out["time_ratio_to_linear (the expert's actions)"] = step_time_ratio(
        base, actions=acts, seed=seed, repeats=5)
    return out


def step_time_ratio(sc: Any, steps: int = 400, actions: Any = None, seed: int = 1,
                    repeats: int = 1) -> float:
    """Env step time of the preset over the same scene in linear mode (one run, same
    seed): random small actions (which lose the posture every ~30 steps: large
    motions, refined steps) or the given ``actions`` (e.g. an expert episode's),
    replayed ``repeats`` times. Noisy: a ratio within one run."""
    from eelenv.envs.garden_eel import GardenEelEnv

    rng = np.random.default_rng(0)
    times = {}
    for mode in ("nonlinear", "linear"):
        env = GardenEelEnv(scene=sc.replace(dynamics=mode))
        A = (np.asarray(actions, dtype=np.float32) if actions is not None else
             (0.05 * rng.standard_normal((steps, env.task.k))).astype(np.float32))
        t0 = time.perf_counter()
        for _ in range(repeats):
            env.reset(seed=seed)
            for a in A:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()
        times[mode] = time.perf_counter() - t0
    return times["nonlinear"] / times["linear"]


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
