"""The Switch rung's expert: the transition plan (feasibility) and its tracking."""

from __future__ import annotations

import numpy as np
import pytest

from eelenv.baselines.switch import SwitchExpert, plan_task, transition_plan


@pytest.fixture(scope="module")
def switch(named_scene):
    return named_scene("switch")


@pytest.fixture(scope="module")
def task(switch, task_of):
    return task_of(switch)


@pytest.fixture(scope="module")
def plan(task):
    """The shipped plan (solving it again takes about 25 s)."""
    return transition_plan(task)


def test_bad_arguments_raise_value_errors_naming_them(task, task_of, named_scene):
    with pytest.raises(ValueError, match="steps"):
        transition_plan(task, steps=1)
    with pytest.raises(ValueError, match="action_weight"):
        SwitchExpert(task, action_weight=-1.0)
    with pytest.raises(ValueError, match="dynamics"):
        SwitchExpert(task_of(named_scene("switch", dynamics="linear")))


@pytest.mark.slow
def test_the_transition_is_feasible_within_the_actuator_bounds(task, plan):
    """The optimal-control solution in time: Ipopt converged, |a| ≤ 1, every state
    admissible (above the seabed, no crossing), each step the env's ETD2RK step (the
    plan's sub-steps), the end at rest, and the switch pays: the plan's end costs
    about a fifth of the reclining base (c/c_ref = 1) and its mean over the plan is
    below holding the base."""
    assert plan.success, plan.status
    assert np.abs(plan.A).max() <= 1.0
    assert (task.inadmissibility(plan.X[1:]) < 0).all()
    fine = plan_task(task)
    dM = plan.A @ fine.actuators.T
    nxt = fine.propagator.step(plan.X[:-1], dM, np.full(plan.steps, plan.d))
    assert np.abs(nxt - plan.X[1:]).max() < 1e-6
    rest = fine.propagator.step(plan.X[-1:], dM[-1:], np.array([plan.d]))[0]
    assert np.abs(rest - plan.X[-1]).max() < 1e-6
    # it reaches the other branch: the head ends upstream of the root (x(1) < 0)
    Qs, _ = task.admissibility.position_rows
    th = task.theta0[1:] + plan.X[-1]
    assert (Qs @ np.cos(th))[-1] < 0 < (Qs @ np.cos(task.theta0[1:]))[-1]
    assert 0.15 < plan.cost[-1] < 0.3
    assert plan.cost.mean() < 0.5


#: How closely two paths of Ipopt agree on the plan's optimum (tools/switch_plan.py,
#: measured 3e-4 rad in the states, 3e-3 in the actions, 3e-8 in the mean cost): the
#: valley is flat, the cost sharp. The stopping point at tol 1e-6 lies 5.1e-2, 0.12 and
#: 4.8e-4 away.
OPTIMUM_STATES, OPTIMUM_ACTIONS, OPTIMUM_COST = 1e-3, 1e-2, 1e-7


def _same_optimum(got, plan):
    assert got.success, got.status
    np.testing.assert_allclose(got.X, plan.X, rtol=0, atol=OPTIMUM_STATES)
    np.testing.assert_allclose(got.A, plan.A, rtol=0, atol=OPTIMUM_ACTIONS)
    assert got.cost.mean() == pytest.approx(plan.cost.mean(), rel=OPTIMUM_COST)


@pytest.mark.slow
def test_an_uncached_solve_is_the_shipped_plan(task, plan):
    """The plan solved again (no cache, no shipped file: the first solve to tol 1e-4,
    then the polish; about 25 s here) is the shipped one, to the precision of the
    optimum (on this machine the same path: 1e-9)."""
    _same_optimum(transition_plan(task, use_cache=False), plan)


@pytest.mark.slow
def test_a_second_path_reaches_the_shipped_optimum(task, plan):
    """Ipopt on another path from the same start (bound_push = bound_frac = 1e-4: off
    the central path the shipped route follows), then the same polish: the shipped
    plan again, to the optimum's precision, so the plan is the NLP's optimum and not a
    stopping point of one path."""
    from eelenv.baselines.switch import solve_transition

    got, stats = solve_transition(task, first_options={"bound_push": 1e-4, "bound_frac": 1e-4})
    assert len(stats) == 2
    _same_optimum(got, plan)


@pytest.mark.slow
def test_expert_switches_where_passive_and_lqr_are_lost(switch, task, plan):
    """On 8 held-out seeds: the expert reaches the forward branch (head upstream of
    the root) in most episodes and costs far less than passive and LQR, which lose
    the body on the seabed in every episode."""
    from eelenv.baselines.controllers import LQR, Passive
    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate

    seeds = DEFAULT_SEEDS[:8]
    expert = SwitchExpert(task, plan=plan)
    e = evaluate(expert, switch, seeds=seeds, kicks=0, normalise_score=False)
    p = evaluate(Passive(task), switch, seeds=seeds, kicks=0, normalise_score=False)
    q = evaluate(LQR(task, shape_weight=1e3), switch, seeds=seeds, kicks=0,
                 normalise_score=False)
    assert p.survival == 0.0 and q.survival == 0.0
    assert e.survival >= 0.75
    assert e.cost_rate < 0.5 * min(p.cost_rate, q.cost_rate)
    rep = expert.report()
    assert rep["plan_success"] and rep["plan_status"] == "Solve_Succeeded"
    assert rep["decisions"] >= 8 * 10 and rep["saturated"] < rep["decisions"]


@pytest.mark.slow
def test_nonlinear_error_during_the_switch_is_within_1e_2(plan):
    """Ladder item 6: at the preset's settings (error control tol 5e-3) the env's shape
    stays within 1e-2 rad of the independent collocation/Radau reference DURING the
    3.4-rad switch (the first 20 steps, closed loop on both); the stability rule's 2
    fixed sub-steps alone are off by ~0.36 rad (measured 3.3e-3 and 0.36)."""
    from eelenv.bench.stepping_switch import switching_errors

    rep = switching_errors(steps=20, settings=((None, 5e-3), (2, None)))
    assert rep["max_dtheta"] > 3.0  # the body really switches branch in these steps
    tol_row, fixed_row = rep["rows"]
    assert not tol_row["terminated"] and tol_row["refinements"] > 0
    assert tol_row["error_transient"] < 6e-3
    assert fixed_row["error_transient"] > 0.1


def test_the_published_switching_accuracy_is_within_1e_2_at_the_preset():
    """The JSON behind docs/ladder-switch.md's accuracy table (``python -m
    eelenv.bench.stepping_switch``): the preset's tolerance keeps the switching
    episode within 1e-2 rad of the reference over the whole run, the stability rule's
    2 fixed sub-steps do not, and the table marks the preset's row."""
    import json
    from pathlib import Path

    from eelenv.bench.stepping_switch import short_e, table
    from eelenv.tasks import scene_of

    path = Path(__file__).resolve().parents[2] / "docs" / "results" / "stepping_switch.json"
    rep = json.loads(path.read_text(encoding="utf-8"))
    rows = {(r["substeps"] if r["fixed"] else r["tol"]): r for r in rep["rows"]}
    preset = scene_of("switch").substep_tol
    assert rep["max_dtheta"] > 3.0 and rep["steps"] == 60
    assert rows[preset]["error"] < 1e-2 and not rows[preset]["terminated"]
    assert rows[2]["error_transient"] > 0.1
    text = table(rep)
    assert f"| **tol {short_e(preset)} (preset)** |" in text and short_e(5e-3) == "5e-3"
    assert len(text.splitlines()) == 2 + len(rep["rows"])
