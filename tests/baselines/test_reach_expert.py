"""The reach rung's controllers: the static optimum, the servo, the expert.

Known answers: a target at the region's edge is held by actuators within |a| ≤ 1
with the head exactly on it (the static optimum on the env's own step), and the
continuous optimal control problem with the same head target (``optimal``,
head_x/head_y) costs no more (its moments include the actuators'); in linear mode
the LQ servo's steady target (KKT) equals the Ipopt static optimum of the same
quadratic problem; the expert's gradient with the head residual equals finite
differences of its cost; and on held-out seeds the expert beats the servo LQR.
"""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def reach_task(named_scene, task_of):
    return task_of(named_scene("reach"))


def _edge(task, points):
    R = task.scene.reach_radius
    ang = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    return task.reach_center + R * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def test_every_edge_target_is_held_within_the_actuator_bounds(reach_task):
    from eelenv.baselines.reach import static_optimum
    from eelenv.dynamics.step_model import casadi_step

    t = reach_task
    T = _edge(t, 16)
    X, A, ok, status = static_optimum(t, T, hard=True)
    assert ok.all(), status
    assert np.abs(A).max() <= 1.0 + 1e-7
    # the head is on the target, and the posture is a rest state of the env's own step
    np.testing.assert_allclose(t.head_position(X), T, atol=1e-8)
    f = casadi_step(t)
    d = t.scene.flow_amplitude ** 2
    for x, a in zip(X, A):
        np.testing.assert_allclose(np.asarray(f(x, a, d)).ravel(), x, atol=1e-8)
    # the farthest targets need large motions: this is not a small-signal task
    assert np.abs(X).max() > 0.8


@pytest.mark.slow
def test_the_continuous_optimum_toward_the_target_costs_no_more(reach_task):
    """``optimal`` with the hard head target (α = 0: no angle term, as the rung's
    cost) at the mean drag: a lower bound of the actuators' cost (its moment is any
    smooth M, theirs M₀ + Σ aᵢbᵢ), within the n = 24 discretisation's error."""
    from eelenv.baselines.model import cost_terms
    from eelenv.baselines.reach import static_optimum
    from eelenv.posture.control import optimal

    t = reach_task
    sc = t.scene
    H, g, _ = cost_terms(t)
    T = _edge(t, 4)
    _, A, ok, _ = static_optimum(t, T, hard=True)
    assert ok.all()
    for target, a in zip(T, A):
        p = optimal(sc.drag * (1 + sc.flow_amplitude**2), alpha=0.0, head_x=float(target[0]),
                    head_y=float(target[1]), guess="forward")
        assert p.success and p.branch == "forward"
        J_act = t.cost_moment0 + 2 * a @ g + a @ H @ a
        assert p.cost <= 1.001 * J_act
        np.testing.assert_allclose([p.at(np.array([1.0])).x[0], p.at(np.array([1.0])).y[0]],
                                   target, atol=1e-6)


def test_soft_static_optimum_trades_distance_for_effort(reach_task):
    """The soft problem lands short of the target (w_r finite), closer for larger w_r,
    and never costs more than the hard one."""
    from eelenv.baselines.model import cost_terms
    from eelenv.baselines.reach import static_optimum

    t = reach_task
    H, g, _ = cost_terms(t)
    T = _edge(t, 4)
    Xh, Ah, okh, _ = static_optimum(t, T, hard=True)
    Xs, As, oks, _ = static_optimum(t, T)
    assert okh.all() and oks.all()
    w = t.scene.reach_weight
    act = lambda A: 2 * A @ g + np.einsum("ij,jk,ik->i", A, H, A)  # noqa: E731
    miss = np.hypot(*(t.head_position(Xs) - T).T)
    assert (act(As) + w * miss**2 <= act(Ah) + 1e-6).all()
    assert 0 < miss.max() < 0.06


def test_linear_servo_target_equals_the_static_optimum(named_scene, task_of):
    """Linear mode, no flow, β = 0: LinearModel.steady_for (KKT of the linearised
    problem) and static_optimum (Ipopt on the same model and cost) agree."""
    from eelenv.baselines.model import linear_model
    from eelenv.baselines.reach import static_optimum

    t = task_of(named_scene("reach", dynamics="linear", flow_amplitude=0.0,
                            reach_weight=3000.0))
    T = _edge(t, 6)[[0, 2, 4]]
    T = t.reach_center + 0.5 * (T - t.reach_center)  # bounds of the servo target inactive
    Z, U = linear_model(t).steady_for(T)
    X, A, ok, _ = static_optimum(t, T)
    assert ok.all()
    np.testing.assert_allclose(U, A, atol=2e-4)
    np.testing.assert_allclose(Z[:, :t.n], X, atol=2e-4)
    assert np.abs(U).max() > 0.05  # not trivially zero


def test_head_residual_jacobian_matches_finite_differences(reach_task):
    from eelenv.baselines.reach import head_residual

    t = reach_task
    rng = np.random.default_rng(0)
    X = 0.3 * rng.standard_normal((2, 3, t.n))
    T = _edge(t, 2)
    rho, J = head_residual(t, X, T)
    h = 1e-6
    for i in (0, 5, t.n - 1):
        Xp = X.copy()
        Xp[..., i] += h
        fd = (head_residual(t, Xp, T, jacobian=False)[0] - rho) / h
        np.testing.assert_allclose(J[..., i], fd, atol=1e-5)


def test_expert_gradient_with_the_head_residual_matches_finite_differences(named_scene,
                                                                          task_of):
    """∇J of the expert's plan (stage cost with w_r|r(x_j) − r*|², terminal about the
    static optimum) against central differences of its own cost along rollouts.
    Without error control: the sensitivities are those of the fixed sub-steps, which
    a refined step leaves (measured 4 % off at the preset's substep_tol)."""
    from eelenv.baselines.expert import Expert

    t = task_of(named_scene("reach", substep_tol=None))
    ex = Expert(t, shape_weight=3000.0)
    rng = np.random.default_rng(1)
    N, Hh, k = 2, ex.horizon, ex.k
    x0 = 0.05 * rng.standard_normal((N, t.n))
    U = 0.1 * rng.standard_normal((N, Hh * k))
    xi = np.array([0.05, -0.1])
    D = ex._forecast(xi)
    xi_H = ex._rhoH * xi
    T = _edge(t, 2)
    ctx = (T, 0.1 * rng.standard_normal((N, t.n)), np.zeros((N, k)))
    X, G = ex._rollout(x0, U, D)
    grad = ex._gradient(X, U, G, xi_H, ctx)
    h = 1e-6
    for j in (0, 7, Hh * k - 1):
        dU = np.zeros_like(U)
        dU[:, j] = h
        Jp = ex._cost(ex._plain_rollout(x0, U + dU, D), U + dU, xi_H, ctx)
        Jm = ex._cost(ex._plain_rollout(x0, U - dU, D), U - dU, xi_H, ctx)
        np.testing.assert_allclose(grad[:, j], (Jp - Jm) / (2 * h), rtol=1e-5)


def test_proprioceptive_and_quasi_static_do_not_apply(reach_task):
    from eelenv.baselines.controllers import NotApplicable, Proprioceptive, QuasiStaticExpert

    with pytest.raises(NotApplicable, match="target"):
        Proprioceptive(reach_task)
    with pytest.raises(NotApplicable, match="target"):
        QuasiStaticExpert(reach_task)


def test_the_static_optimum_needs_a_target(named_scene, task_of):
    from eelenv.baselines.controllers import NotApplicable
    from eelenv.baselines.reach import static_optimum

    t = task_of(named_scene("forward"))
    with pytest.raises(NotApplicable):
        static_optimum(t, np.zeros((1, 2)))


def test_bad_targets_raise(reach_task):
    from eelenv.baselines.reach import static_optimum

    with pytest.raises(ValueError, match="targets"):
        static_optimum(reach_task, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="targets"):
        static_optimum(reach_task, np.array([[np.nan, 0.2]]))


@pytest.mark.slow
def test_expert_reaches_the_targets_and_beats_the_servo_lqr(named_scene):
    """On 4 held-out seeds (horizon 120): the expert holds every episode and ends
    within 0.015 of its static optimum's head position (measured 0.011 at most with
    a 10 % current: the static optimum is for the mean flow, the current fluctuates),
    which is
    within 0.06 of the target (w_r is finite); the LQ servo toward the linearised
    steady state earns less reward. Scores on 32 seeds: docs/ladder-reach.md."""
    from eelenv.baselines.controllers import LQR
    from eelenv.baselines.expert import Expert
    from eelenv.baselines.reach import static_optimum
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.envs.vector import GardenEelVectorEnv

    sc = named_scene("reach", horizon=120)
    seeds = list(DEFAULT_SEEDS[24:28])
    returns, final = {}, {}
    for name in ("expert", "lqr"):
        env = GardenEelVectorEnv(num_envs=len(seeds), scene=sc)
        ctrl = (Expert(env.task, shape_weight=3000.0) if name == "expert"
                else LQR(env.task, shape_weight=3000.0))
        obs, _ = env.reset(seed=seeds)
        targets = env.target
        state, start, ret = None, np.ones(len(seeds), bool), np.zeros(len(seeds))
        alive = np.ones(len(seeds), bool)
        for _ in range(sc.horizon):
            a, state = ctrl.predict(obs, state, episode_start=start)
            start[:] = False
            obs, r, term, trunc, info = env.step(a)
            ret += r * alive
            alive &= ~term
            if name == "expert":
                dist_end = info["distance"].copy()
                head_end = env.task.head_position(env.dtheta)
        returns[name] = ret
        final[name] = alive
    assert final["expert"].all()
    assert returns["lqr"].sum() < returns["expert"].sum()  # the servo costs more
    X, _, ok, _ = static_optimum(env.task, targets)
    assert ok.all()
    assert np.hypot(*(head_end - env.task.head_position(X)).T).max() < 0.015
    assert dist_end.max() < 0.06
