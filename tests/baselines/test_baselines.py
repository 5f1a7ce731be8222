"""Baselines and scoring: known orderings, optimality, consistency with the spectrum."""

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("casadi")

from eelenv.baselines import LQR, MPC, Passive, Proprioceptive, evaluate, normalise  # noqa: E402
from eelenv.baselines.compare import base_stability  # noqa: E402
from eelenv.baselines.model import linear_model  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.envs.garden_eel import GardenEelEnv  # noqa: E402
from eelenv.scene import Scene  # noqa: E402

SEEDS = tuple(range(2_000_000, 2_000_012))
CALM = dict(flow_amplitude=0.03)  # gentle current: the posture can be held by all


@pytest.fixture(scope="module")
def stable_scene():
    return Scene(branch="forward", **CALM)


@pytest.fixture(scope="module")
def unstable_scene():
    return Scene(**CALM)


def test_which_base_is_stable_comes_from_the_spectrum(stable_scene, unstable_scene):
    st, un = base_stability(stable_scene), base_stability(unstable_scene)
    assert st["branch"] == "forward" and un["branch"] == "reclining"
    assert st["stable"] and not un["stable"]
    # The env's own passive step matrix grows at exactly the spectrum's rate.
    for scene, stab in ((stable_scene, st), (unstable_scene, un)):
        m = linear_model(build_task(scene))
        assert m.growth_rate(m.E) == pytest.approx(stab["abscissa"], rel=1e-4)


def test_stable_scene_ordering(stable_scene):
    task = build_task(stable_scene)
    s = {c.name: evaluate(c, stable_scene, seeds=SEEDS, kicks=2)
         for c in (Passive(task), Proprioceptive(task, gain=0.5),
                   LQR(task, shape_weight=100.0), MPC(task, shape_weight=100.0))}
    assert all(v.survival == 1.0 for v in s.values()), {k: v.survival for k, v in s.items()}
    assert s["lqr"].cost_rate < s["proprioceptive"].cost_rate < s["passive"].cost_rate
    assert s["mpc"].cost_rate <= s["lqr"].cost_rate * (1 + 1e-9)
    normalise(s, expert="mpc")
    assert s["passive"].score == 0.0 and s["mpc"].score == 1.0
    assert s["proprioceptive"].score < 1.0 + 1e-6 and s["lqr"].score <= 1.0 + 1e-6
    assert s["lqr"].growth_rate < s["passive"].growth_rate < 0


@pytest.mark.slow  # 65 s on this machine, warm cache
def test_unstable_scene_passive_fails_lqr_and_expert_hold(unstable_scene):
    task = build_task(unstable_scene)
    p = evaluate(Passive(task), unstable_scene, seeds=SEEDS, kicks=0)
    lqr = evaluate(LQR(task, shape_weight=1e3), unstable_scene, seeds=SEEDS, kicks=0)
    mpc = evaluate(MPC(task, shape_weight=1e3), unstable_scene, seeds=SEEDS, kicks=0)
    assert p.survival == 0.0 and p.growth_rate > 0
    assert lqr.survival == 1.0 and mpc.survival == 1.0
    assert lqr.growth_rate < 0
    assert p.time_to_failure < 0.5


def _model_cost(m, K, a_star, z_star, steps=400, seeds=6):
    """Exact state feedback on the noise-free model: mean stage cost."""
    rng = np.random.default_rng(0)
    total = 0.0
    for _ in range(seeds):
        z = np.zeros(m.A.shape[0])
        z[:m.n] = m.task.init_shapes.T @ rng.standard_normal(m.task.init_shapes.shape[0])
        for _ in range(steps):
            a = a_star - K @ (z - z_star)
            total += z @ m.Q @ z + a @ m.R @ a + 2 * z @ m.N @ a + 2 * m.q @ z + 2 * m.r @ a
            z = m.A @ z + m.Bz @ a
    return total / (seeds * steps)


def test_lqr_gain_is_optimal_on_its_model(stable_scene):
    m = linear_model(build_task(stable_scene), shape_weight=100.0)
    K = m.lqr.K
    zs, as_ = m.target
    best = _model_cost(m, K, as_, zs)
    rng = np.random.default_rng(1)
    for _ in range(4):
        dK = 0.05 * np.abs(K).max() * rng.standard_normal(K.shape)
        assert _model_cost(m, K + dK, as_, zs) > best
    # The steady target beats a shifted one.
    assert _model_cost(m, K, as_ * 1.5 + 0.01, zs) > best


@pytest.mark.slow  # 74 s on this machine, warm cache
def test_mpc_equals_lqr_when_bounds_are_inactive_and_helps_when_they_bind():
    scene = Scene(branch="forward", **CALM)
    task = build_task(scene)
    env = GardenEelEnv(scene=scene)
    obs, _ = env.reset(seed=5)
    lqr, mpc = LQR(task, shape_weight=100.0), MPC(task, shape_weight=100.0)
    a1, _ = lqr.predict(obs)
    a2, _ = mpc.predict(obs)
    assert np.allclose(a1, a2, atol=1e-6)
    # Weak actuators: the bounds bind and the QP does better than clipped LQR.
    weak = Scene(actuator_scale=0.05, **CALM)
    tw = build_task(weak)
    lw = evaluate(LQR(tw, shape_weight=1e3), weak, seeds=SEEDS[:6], kicks=0)
    mw_ctrl = MPC(tw, shape_weight=1e3)
    mw = evaluate(mw_ctrl, weak, seeds=SEEDS[:6], kicks=0)
    assert mw_ctrl.qp_solves > 0
    assert mw.cost_rate <= lw.cost_rate * 1.02


def test_mpc_plans_within_both_bounds_on_the_weak_rung():
    """On GardenEelWeak-v0 the unconstrained plan breaks one bound or the other: MPC
    solves the QP for every copy whose plan leaves [lo, hi] on either side and so does
    clearly better than LQR (5.81 against 7.20 on these 8 held-out seeds). An MPC that
    took a plan inside one bound as feasible solved no QP and scored LQR's cost exactly."""
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.tasks import scene_of

    weak = scene_of("weak")
    task = build_task(weak)
    seeds = DEFAULT_SEEDS[:8]
    lqr = evaluate(LQR(task, shape_weight=1e3), weak, seeds=seeds, kicks=0,
                   normalise_score=False)
    ctrl = MPC(task, shape_weight=1e3)
    mpc = evaluate(ctrl, weak, seeds=seeds, kicks=0, normalise_score=False)
    assert ctrl.qp_solves > 0 and ctrl.unconstrained > 0
    assert mpc.cost_rate < 0.9 * lqr.cost_rate


def test_kalman_estimate_converges_to_the_true_shape(unstable_scene):
    task = build_task(unstable_scene)
    env = GardenEelEnv(scene=unstable_scene)
    ctrl = LQR(task, shape_weight=1e3)
    obs, _ = env.reset(seed=3)
    state, start = None, True
    errs = []
    for _ in range(60):
        a, state = ctrl.predict(obs, state, episode_start=start)
        start = False
        errs.append(np.abs(state[0, :task.n] - env.dtheta).max())
        obs, *_ = env.step(a)
    assert errs[-1] < 1e-3 * max(errs[0], 1e-6) or errs[-1] < 1e-7


def test_predict_batched_equals_single_and_validates():
    task = build_task(Scene(branch="forward", **CALM))
    ctrl = LQR(task, shape_weight=100.0)
    env = GardenEelEnv(scene=task.scene)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    a_b, st = ctrl.predict(np.stack([o1, o2]))
    a_1, _ = ctrl.predict(o1)
    assert a_b.shape == (2, task.k) and st.shape[0] == 2
    assert np.allclose(a_b[0], a_1)
    with pytest.raises(ValueError, match="finite"):
        ctrl.predict(np.full_like(o1, math.nan))
    with pytest.raises(ValueError, match="entries"):
        ctrl.predict(o1[:-1])
    with pytest.raises(ValueError, match="gain"):
        Proprioceptive(task, gain=math.inf)


def test_any_callable_can_be_scored(stable_scene):
    s = evaluate(lambda obs: np.zeros((np.atleast_2d(obs).shape[0], 4)), stable_scene,
                 seeds=SEEDS[:4], kicks=0, name="zeros")
    p = evaluate(Passive(build_task(stable_scene)), stable_scene, seeds=SEEDS[:4], kicks=0)
    assert s.cost_rate == pytest.approx(p.cost_rate, rel=1e-12)


def test_named_guess_lands_on_its_branch_across_drag():
    """Regression: a cold forward guess once landed reclining at Λ_D = 250."""
    from eelenv.posture.control import optimal

    for drag in (60.0, 250.0, 400.0):
        for branch in ("forward", "reclining"):
            p = optimal(drag, guess=branch)
            assert p.success and p.branch == branch, (drag, branch, p.message)


def test_kick_recovery_time_of_the_passive_body_is_the_propagator_s(stable_scene):
    """Passive in still water: the kicked shape is E^t kick and the unkicked one
    stays 0, so recovery is the first t with max|E^t kick| ≤ 0.2 max|kick|."""
    from eelenv.baselines.rollout import RECOVERY_FRACTION, episode_metrics, kick_shape

    task = build_task(stable_scene)
    E = linear_model(task).E
    kick = kick_shape(stable_scene, task.n)
    x, want = kick.copy(), math.nan
    for step in range(1, stable_scene.horizon + 1):
        x = E @ x
        if np.abs(x).max() <= RECOVERY_FRACTION * np.abs(kick).max():
            want = step * stable_scene.dt
            break
    assert math.isfinite(want) and want > 2 * stable_scene.dt
    got = episode_metrics(Passive(task), stable_scene, SEEDS[:1], kick_seeds=SEEDS[:3])["recovery"]
    assert got.shape == (3,)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_the_quasi_static_table_covers_four_standard_deviations_of_the_flow():
    """Its grid in d = ξ(2 + ξ) runs from ξ = −4A to ξ = +4A (A the flow's standard
    deviation), and every action interpolates the table at the flow's d."""
    from eelenv.baselines.controllers import QuasiStaticExpert
    from eelenv.dynamics.outcome import drag_factor
    from eelenv.tasks import scene_of

    scene = scene_of("default")
    task = build_task(scene)
    qs = QuasiStaticExpert(task, points=5)
    A = scene.flow_amplitude
    assert qs.d_grid[0] == drag_factor(-4 * A) and qs.d_grid[-1] == drag_factor(4 * A)
    assert np.all(np.diff(qs.d_grid) > 0) and np.isfinite(qs.table).all()
    xi = np.array([-3.9 * A, 0.0, 2.5 * A])
    obs = np.zeros((3, task.obs_dim))
    obs[:, task.readout_dim - 1] = xi * task.flow_scale  # the flow entry, after the sensors
    a, _ = qs.predict(obs)
    want = np.column_stack([np.interp(drag_factor(xi), qs.d_grid, qs.table[:, j])
                            for j in range(task.k)])
    np.testing.assert_allclose(a, np.clip(want, -1, 1).astype(np.float32), rtol=1e-6)
