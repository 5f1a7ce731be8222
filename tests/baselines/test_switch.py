"""The Switch rung's expert: the transition plan (feasibility) and its tracking."""

from __future__ import annotations

import numpy as np
import pytest

from eelenv.baselines.switch import SwitchExpert, plan_task, polish_plan, transition_plan


@pytest.fixture(scope="module")
def switch(named_scene):
    return named_scene("switch")


@pytest.fixture(scope="module")
def task(switch, task_of):
    return task_of(switch)


@pytest.fixture(scope="module")
def plan(task):
    """The shipped plan (solving it again takes about a minute)."""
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


@pytest.mark.slow
def test_an_uncached_solve_is_the_shipped_plan(task, plan):
    """The plan solved again (no cache, no shipped file) is the shipped one: Ipopt from
    the same start follows the same path to the same stopping point (measured 1.5e-9
    in the states, 1.3e-8 in the actions; the NLP on the MX step, about a minute
    here). That point is not the converged optimum: see the next test."""
    again = transition_plan(task, use_cache=False)
    assert again.success, again.status
    np.testing.assert_allclose(again.X, plan.X, rtol=0, atol=1e-7)
    np.testing.assert_allclose(again.A, plan.A, rtol=0, atol=1e-6)
    assert again.cost.mean() == pytest.approx(plan.cost.mean(), rel=1e-9)


@pytest.mark.slow
def test_the_shipped_plan_costs_within_a_thousandth_of_the_converged_optimum(task, plan):
    """Ipopt from the shipped plan, warm-started, to tol 1e-9 (polish_plan): the
    converged optimum next to it costs less, by less than 1e-3 of the plan's mean
    cost (measured 4.9e-4), though it lies 5e-2 rad away in the states: the shipped
    plan is Ipopt's stopping point at tol 1e-6 in a flat valley of its objective.
    Both plans satisfy every constraint of the NLP."""
    best, _ = polish_plan(task, plan)
    assert best.success, best.status
    gap = float(plan.cost.mean() - best.cost.mean())
    assert 0.0 < gap < 1e-3 * float(plan.cost.mean())
    assert (task.inadmissibility(best.X[1:]) < 0).all() and np.abs(best.A).max() <= 1.0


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
