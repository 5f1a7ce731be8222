"""How far the Switch rung's shipped transition plan is from the optimum of its NLP,
and where its uncached solve spends its time.

    .venv/bin/python tools/switch_plan.py [--out docs/results/switch_plan.json] [--no-solve]

Three measurements (``eelenv.baselines.switch``: ``plan_nlp``, ``plan_start``,
``solve_plan``, ``polish_plan``; Ipopt with one BLAS thread):

* ``solve``: the uncached solve, as ``transition_plan`` makes it (from
  ``plan_start``, ``tol`` 1e-6): its iterations, wall time and Ipopt's split of it
  (the Hessian of the Lagrangian, the constraint Jacobian, the rest: MUMPS and Ipopt
  itself), and its distance to the shipped plan. ``--no-solve`` skips it (a minute).
* ``polish`` (``polish_plan``): Ipopt again from the shipped plan, warm-started, to
  ``tol`` 1e-9: the converged optimum next to the stopping point that ships. Its
  distance in the states and actions, and its mean cost against the shipped plan's
  (the shipped plan's suboptimality in the plan's own objective).
* ``paths``: a second path to that optimum (a first solve from ``plan_start`` with
  ``bound_push`` = ``bound_frac`` = 1e-4, then the same polish): whether the
  optimum is one point (two paths agree) and what a faster start costs in time.

Writes the JSON (``--out``) and prints a line per measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy: a BLAS thread fights Ipopt

import numpy as np  # noqa: E402

FAST_START = {"bound_push": 1e-4, "bound_frac": 1e-4}
_SPLIT = ("t_wall_nlp_hess_l", "t_wall_nlp_jac_g", "t_wall_nlp_g", "t_wall_nlp_f",
          "t_wall_nlp_grad_f")


def _apart(p, q) -> dict:
    """Distances of plan ``p`` from plan ``q``: states, actions, mean cost (relative)."""
    return {"states": float(np.abs(p.X - q.X).max()), "actions": float(np.abs(p.A - q.A).max()),
            "mean_cost_relative": float(p.cost.mean() / q.cost.mean() - 1.0)}


def _record(plan, st) -> dict:
    split = {k.removeprefix("t_wall_"): float(st.get(k, 0.0)) for k in _SPLIT}
    total = float(st.get("t_wall_total", plan.seconds))
    split["rest"] = total - sum(split.values())
    return {"status": plan.status, "iterations": plan.iterations, "seconds": plan.seconds,
            "split": split}


def main(out: str | None = None, solve: bool = True) -> dict:
    from eelenv.baselines.switch import (
        plan_nlp,
        plan_start,
        polish_plan,
        solve_plan,
        transition_plan,
    )
    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    task = build_task(scene_of("switch"))
    shipped = transition_plan(task)  # the shipped file (keyed, hash-checked)
    doc: dict = {"shipped": {"status": shipped.status, "iterations": shipped.iterations,
                             "mean_cost": float(shipped.cost.mean())}}
    if solve:
        plan, st = solve_plan(task, plan_nlp(task), plan_start(task))
        rec = _record(plan, st)
        doc["solve"] = {**rec, "from_shipped": _apart(plan, shipped)}
        print(f"solve: {rec['status']}, {rec['iterations']} iterations, {rec['seconds']:.1f} s"
              f" ({', '.join(f'{k} {v:.1f} s' for k, v in rec['split'].items())}); "
              f"from the shipped plan {doc['solve']['from_shipped']}")
    best, st = polish_plan(task, shipped)
    rec = _record(best, st)
    doc["polish"] = {**rec, "shipped_from_optimum": _apart(shipped, best)}
    print(f"polish: {rec['status']}, {rec['iterations']} iterations, {rec['seconds']:.1f} s; "
          f"the shipped plan from the optimum {doc['polish']['shipped_from_optimum']}")
    t0 = time.perf_counter()
    first, st1 = solve_plan(task, plan_nlp(task), plan_start(task), options=FAST_START)
    second, st2 = polish_plan(task, first)
    rec1, rec2 = _record(first, st1), _record(second, st2)
    doc["paths"] = {"first": rec1, "polish": rec2, "seconds": time.perf_counter() - t0,
                    "from_optimum": _apart(second, best)}
    print(f"paths: {rec1['iterations']} + {rec2['iterations']} iterations "
          f"({rec1['status']}, {rec2['status']}), {doc['paths']['seconds']:.1f} s; "
          f"from the polished optimum {doc['paths']['from_optimum']}")
    if out:
        Path(out).write_text(json.dumps(doc, indent=1) + "\n")
    return doc


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help="the JSON to write (default: none)")
    ap.add_argument("--no-solve", action="store_true", help="skip the uncached solve")
    a = ap.parse_args()
    main(a.out, solve=not a.no_solve)
