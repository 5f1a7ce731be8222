"""The Switch rung's transition plan: where its uncached solve spends its time, and
whether the shipped plan is the optimum of its NLP (not the stopping point of one path).

    .venv/bin/python tools/switch_plan.py [--out docs/results/switch_plan.json]

Four measurements (``eelenv.baselines.switch``; Ipopt with one BLAS thread):

* ``solve``: the uncached solve as ``transition_plan`` makes it
  (``solve_transition``: a first solve from ``plan_start`` to ``FIRST_TOL``, then
  ``polish_plan`` to ``POLISH_TOL``): per stage its iterations, wall time and Ipopt's
  split of it (the Hessian of the Lagrangian, the constraint Jacobian, the rest:
  MUMPS and Ipopt itself); the plan's distance to the shipped one.
* ``polish``: ``polish_plan`` from the shipped plan: how far a converged plan moves.
* ``second_path``: another path from the same start (``bound_push`` =
  ``bound_frac`` = 1e-4), then the same polish: its distance to the shipped plan
  (states, actions, mean cost relative).
* ``stopping_point``: Ipopt's defaults to tol 1e-6 alone (the route that ends in the
  objective's flat valley): its distance to the shipped plan.

Writes the JSON (``--out``) and prints a line per measurement.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy: a BLAS thread fights Ipopt

import numpy as np  # noqa: E402

_SPLIT = ("t_wall_nlp_hess_l", "t_wall_nlp_jac_g", "t_wall_nlp_g", "t_wall_nlp_f",
          "t_wall_nlp_grad_f")


def _apart(p, q) -> dict:
    """Distances of plan ``p`` from plan ``q``: states, actions, mean cost (relative)."""
    return {"states": float(np.abs(p.X - q.X).max()), "actions": float(np.abs(p.A - q.A).max()),
            "mean_cost_relative": float(p.cost.mean() / q.cost.mean() - 1.0)}


def _stage(st: dict) -> dict:
    """One Ipopt solve's status, iterations, wall time and its split."""
    split = {k.removeprefix("t_wall_"): float(st.get(k, 0.0)) for k in _SPLIT}
    total = float(st["seconds"])
    split["rest"] = total - sum(split.values())
    return {"status": str(st.get("return_status")), "iterations": int(st.get("iter_count", 0)),
            "seconds": total, "split": split}


def _say(name: str, rec: dict) -> None:
    stages = "; ".join(f"{s['status']}, {s['iterations']} iterations, {s['seconds']:.1f} s ("
                       + ", ".join(f"{k} {v:.1f} s" for k, v in s["split"].items()) + ")"
                       for s in rec["stages"])
    print(f"{name}: {stages}; from the shipped plan {rec['from_shipped']}")


def main(out: str | None = None) -> dict:
    from eelenv.baselines.switch import (
        plan_nlp,
        plan_start,
        polish_plan,
        solve_plan,
        solve_transition,
        transition_plan,
    )
    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    task = build_task(scene_of("switch"))
    shipped = transition_plan(task)  # the shipped file (keyed, hash-checked)
    doc: dict = {"shipped": {"status": shipped.status, "iterations": shipped.iterations,
                             "mean_cost": float(shipped.cost.mean())}}
    plan, stats = solve_transition(task)
    doc["solve"] = {"stages": [_stage(st) for st in stats], "seconds": plan.seconds,
                    "from_shipped": _apart(plan, shipped)}
    _say("solve", doc["solve"])
    again, st = polish_plan(task, shipped)
    doc["polish"] = {"stages": [_stage(st)], "from_shipped": _apart(again, shipped)}
    _say("polish", doc["polish"])
    other, stats = solve_transition(task, first_options={"bound_push": 1e-4,
                                                         "bound_frac": 1e-4})
    doc["second_path"] = {"stages": [_stage(st) for st in stats],
                          "from_shipped": _apart(other, shipped)}
    _say("second path", doc["second_path"])
    stop, st = solve_plan(task, plan_nlp(task), plan_start(task))
    doc["stopping_point"] = {"stages": [_stage(st)], "from_shipped": _apart(stop, shipped)}
    _say("stopping point", doc["stopping_point"])
    if out:
        Path(out).write_text(json.dumps(doc, indent=1) + "\n")
    return doc


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help="the JSON to write (default: none)")
    main(ap.parse_args().out)
