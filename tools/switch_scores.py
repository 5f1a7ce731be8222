"""Discrimination on the Switch rung (issue 13, rung 6): scores on the held-out seeds.

    .venv/bin/python tools/switch_scores.py [--episodes 32] [--kicks 0] [--no-hold]
    .venv/bin/python tools/switch_scores.py --actuators   # the actuator study
    .venv/bin/python tools/switch_scores.py --flow 0.1    # the expert at another current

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


def main(episodes: int = 32, kicks: int = 0, hold: bool = True) -> dict:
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
             ("expert", expert)]
    if hold:  # slow: a dense QP per copy and iteration while it tries to hold the base
        ctrls.insert(4, ("expert (hold)", Expert(task, shape_weight=w)))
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


def actuator_study() -> list[tuple[int, float, float, float]]:
    """The cheapest equilibrium the actuators can hold (the choice of the preset's
    actuators): min c/c_ref over (x, a) with x = f(x, a, 0) and |a| ≤ 1 (Ipopt on the
    env's step, started at the forward optimum), per (count, scale, width)."""
    import casadi as ca

    from eelenv.baselines.controllers import quiet_stdout
    from eelenv.baselines.model import cost_terms
    from eelenv.dynamics.step_model import casadi_step
    from eelenv.dynamics.task import build_task
    from eelenv.scene import base_posture
    from eelenv.tasks import scene_of

    rows = []
    for k, scale, width in [(4, 30, 0.25), (6, 30, 0.25), (8, 30, 0.15), (8, 30, 0.25),
                            (8, 60, 0.25), (12, 30, 0.2), (16, 30, 0.15)]:
        sc = scene_of("switch", actuators=k, actuator_scale=float(scale),
                      actuator_width=width, substeps=2, substep_tol=None)
        t = build_task(sc)
        n = t.n
        thf = base_posture(sc.replace(branch="forward")).resample(n)[0]
        Ha, g, _ = cost_terms(t)
        F = casadi_step(t)
        opti = ca.Opti()
        x, a = opti.variable(n), opti.variable(k)
        opti.subject_to(x == F(x, a, 0))
        opti.subject_to(opti.bounded(-1, a, 1))
        c = (t.cost_moment0 + 2 * ca.dot(ca.DM(g), a) + ca.bilin(ca.DM(Ha), a, a)
             + sc.angle_weight * (t.head0 + x[n - 1]) ** 2) / t.cost_ref
        opti.minimize(c)
        opti.set_initial(x, (thf - t.theta0)[1:])
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
        with quiet_stdout():
            try:
                opti.solve()
            except RuntimeError:
                pass
        rows.append((k, float(scale), width, float(opti.debug.value(c))))
        print(f"  actuators {k:2d}  scale {scale:4.0f}  width {width:.2f}:  cheapest held "
              f"equilibrium c/c_ref = {rows[-1][3]:.3f} "
              f"({'converged' if opti.stats()['success'] else opti.stats()['return_status']})")
    return rows


def expert_at_flow(flow: float, episodes: int = 32) -> None:
    """The rung's expert and passive on the preset with another flow amplitude (its
    own plan: a solve of a few minutes unless cached)."""
    from eelenv.baselines.controllers import Passive
    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate
    from eelenv.baselines.switch import SwitchExpert
    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    scene = scene_of("switch", flow_amplitude=flow)
    task = build_task(scene)
    for label, c in (("passive", Passive(task)), ("expert", SwitchExpert(task))):
        s = evaluate(c, scene, seeds=DEFAULT_SEEDS[:episodes], kicks=0, normalise_score=False)
        print(f"  flow amplitude {flow:g}: {label:<8} cost rate {s.cost_rate:.3f}  "
              f"survival {s.survival:.2f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--kicks", type=int, default=0)
    ap.add_argument("--actuators", action="store_true", help="the actuator study only")
    ap.add_argument("--no-hold", action="store_true",
                    help="leave out the receding-horizon Expert holding the base (slow)")
    ap.add_argument("--flow", type=float, default=None, help="expert at this flow amplitude")
    a = ap.parse_args()
    if a.actuators:
        actuator_study()
    elif a.flow is not None:
        expert_at_flow(a.flow, a.episodes)
    else:
        main(a.episodes, a.kicks, hold=not a.no_hold)
