"""The expert (receding-horizon optimal control on the env's model) and the comparison rows."""

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("casadi")

from eelenv.baselines import LQR, Passive, evaluate  # noqa: E402
from eelenv.baselines.compare import tuned_controllers  # noqa: E402
from eelenv.baselines.expert import Expert  # noqa: E402
from eelenv.baselines.scoring import Score, bootstrap_ci, normalise  # noqa: E402
from eelenv.dynamics.outcome import drag_factor  # noqa: E402
from eelenv.dynamics.step_model import casadi_step, step_sensitivities  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.envs.garden_eel import GardenEelEnv  # noqa: E402
from eelenv.scene import Scene  # noqa: E402
from eelenv.validation import FieldError  # noqa: E402

SEEDS = tuple(range(2_000_000, 2_000_008))


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
def test_one_casadi_step_is_the_env_step(dynamics):
    """The CasADi model of one step (SX and MX) and the batched sensitivities' step equal
    the env's step to round-off; their Jacobians equal central differences."""
    env = GardenEelEnv(scene=Scene(dynamics=dynamics, flow_amplitude=0.25))
    t = env.task
    f, fm = casadi_step(t), casadi_step(t, mx=True)
    rng = np.random.default_rng(0)
    env.reset(seed=3)
    for _ in range(3):
        x, xi = env.dtheta, env.flow_deviation
        a = rng.uniform(-1, 1, t.k).astype(np.float32)
        d = drag_factor(xi)
        env.step(a)
        want = env.dtheta
        got = np.array(f(x, a.astype(float), d)).ravel()
        got_mx = np.array(fm(x, a.astype(float), d)).ravel()  # the plan's MX form
        xs, A, B = step_sensitivities(t, x[None], a[None].astype(float), np.array([d]))
        assert np.abs(got - want).max() <= 1e-14 * max(1.0, np.abs(want).max())
        assert np.abs(got_mx - want).max() <= 1e-14 * max(1.0, np.abs(want).max())
        assert np.abs(xs[0] - want).max() <= 1e-14 * max(1.0, np.abs(want).max())
    h = 1e-6
    J = np.zeros((t.n, t.n + t.k))
    a = a.astype(float)
    for i in range(t.n + t.k):
        e = np.zeros(t.n + t.k)
        e[i] = h
        up = step_sensitivities(t, (x + e[:t.n])[None], (a + e[t.n:])[None], np.array([d]))[0]
        dn = step_sensitivities(t, (x - e[:t.n])[None], (a - e[t.n:])[None], np.array([d]))[0]
        J[:, i] = (up[0] - dn[0]) / (2 * h)
    _, A, B = step_sensitivities(t, x[None], a[None], np.array([d]))
    assert np.abs(J[:, :t.n] - A[0]).max() <= 1e-6 * np.abs(A[0]).max()
    assert np.abs(J[:, t.n:] - B[0]).max() <= 1e-6 * np.abs(B[0]).max()


def test_bad_configuration_raises_naming_the_argument():
    task = build_task(Scene(branch="forward", flow_amplitude=0.03))
    for kw, name in ((dict(horizon=0), "horizon"), (dict(horizon=2.5), "horizon"),
                     (dict(shape_weight=math.nan), "shape_weight"),
                     (dict(shape_weight=-1.0), "shape_weight"),
                     (dict(shape_weight="big"), "shape_weight"),
                     (dict(estimator="particle"), "estimator"),
                     (dict(iterations=0), "iterations"), (dict(viability=0.0), "viability"),
                     (dict(viability=1.5), "viability"), (dict(viability=True), "viability"),
                     (dict(viability=math.nan), "viability")):
        with pytest.raises(ValueError, match=name):
            Expert(task, **{"shape_weight": 100.0, **kw})


def test_the_expert_takes_its_beta_and_never_tunes_itself(monkeypatch):
    """β is the caller's: required, and the "tuned" of old is refused naming its
    replacement (no LQR is evaluated in the constructor)."""
    import eelenv.baselines.rollout as rollout

    def no_tuning(*a, **k):
        raise AssertionError("the constructor ran an evaluation")

    monkeypatch.setattr(rollout, "tune", no_tuning)
    monkeypatch.setattr(rollout, "measure", no_tuning)
    task = build_task(Scene(branch="forward", flow_amplitude=0.03))
    with pytest.raises(TypeError, match="shape_weight"):
        Expert(task)
    with pytest.raises(FieldError, match="tuned_shape_weight") as e:
        Expert(task, shape_weight="tuned")
    assert e.value.field == "shape_weight"
    assert Expert(task, shape_weight=3000.0).shape_weight == 3000.0


def test_expert_at_least_lqr_on_a_stable_linear_scene():
    scene = Scene(branch="forward", flow_amplitude=0.1)
    task = build_task(scene)
    lqr = evaluate(LQR(task, shape_weight=100.0), scene, seeds=SEEDS, kicks=0,
                   normalise_score=False)
    ex = evaluate(Expert(task, shape_weight=100.0), scene, seeds=SEEDS, kicks=0,
                  normalise_score=False)
    assert ex.survival == lqr.survival == 1.0
    # measured: 1.0254 vs 1.0250 (the same design, exact flow forecast); within 0.2 %
    assert ex.cost_rate <= lqr.cost_rate * 1.002


#: Weak actuators on the unstable default branch: the bounds bind on most steps.
WEAK = dict(actuator_scale=0.5, flow_amplitude=0.03)


def test_expert_beats_clipped_lqr_where_the_bounds_bind():
    """Measured on these 8 seeds: cost 7.73 (expert, 1194 QPs) vs 8.37 (clipped LQR)."""
    scene = Scene(**WEAK)
    task = build_task(scene)
    lqr = evaluate(LQR(task, shape_weight=1000.0), scene, seeds=SEEDS, kicks=0,
                   normalise_score=False)
    ctrl = Expert(task, shape_weight=1000.0)
    ex = evaluate(ctrl, scene, seeds=SEEDS, kicks=0, normalise_score=False)
    assert ctrl.stats["qp_solves"] > 100 and ctrl.stats["fallbacks"] == 0
    assert ex.cost_rate < 0.97 * lqr.cost_rate


def test_privileged_expert_is_labelled_and_needs_the_env():
    task = build_task(Scene(branch="forward", flow_amplitude=0.03))
    ctrl = Expert(task, shape_weight=100.0, estimator="privileged")
    assert "privileged" in ctrl.name
    obs = np.zeros(task.obs_dim, dtype=np.float32)
    with pytest.raises(ValueError, match="bind_env"):
        ctrl.predict(obs)


def test_qp_failure_falls_back_visibly(monkeypatch):
    """A QP that fails is counted, its reason reported, and the row says so."""
    scene = Scene(**WEAK)
    task = build_task(scene)
    ctrl = Expert(task, shape_weight=1000.0)
    real = ctrl._qp

    class Broken:
        """qpOASES answering NaN, as a failed solve would."""

        def __call__(self, **kw):
            out = real(**kw)
            out["x"] = out["x"] * math.nan
            return out

        def stats(self):
            return real.stats()

    monkeypatch.setattr(ctrl, "_qp", Broken())
    s = evaluate(ctrl, scene, seeds=SEEDS[:4], kicks=0, normalise_score=False)
    assert ctrl.stats["fallbacks"] == ctrl.stats["qp_solves"] > 0
    assert s.extra["fallbacks"] == ctrl.stats["fallbacks"]
    assert "fallbacks" in s.note


def test_rows_that_do_not_apply_say_why_and_the_others_run():
    scene = Scene(sense="angle", sensors=2, base="passive", drag=200.0, flow_amplitude=0.03)
    ctrls, tuned, rows = tuned_controllers(scene, quick=True, extra=())
    labels = [lab for lab, _ in ctrls]
    assert rows["proprioceptive"].status == "n/a" and "curvature" in rows["proprioceptive"].note
    assert rows["expert-static"].status == "n/a" and "optimal base" in rows["expert-static"].note
    assert {"passive", "lqr", "mpc", "expert"} <= set(labels)


def test_lqr_and_expert_hold_a_passive_base_they_used_to_lose():
    """Regression (issue 12): the unbounded LQ target drove the head toward θ* outside the
    held range and every episode ended at the first step."""
    scene = Scene(base="passive", drag=200.0)
    task = build_task(scene)
    p = evaluate(Passive(task), scene, seeds=SEEDS[:4], kicks=0, normalise_score=False)
    for ctrl in (LQR(task, shape_weight=0.0), LQR(task, shape_weight=3000.0),
                 Expert(task, shape_weight=100.0)):
        s = evaluate(ctrl, scene, seeds=SEEDS[:4], kicks=0, normalise_score=False)
        assert s.survival == 1.0 and s.cost_rate <= p.cost_rate


def test_bootstrap_interval_and_paired_score():
    rng = np.random.default_rng(1)
    v = rng.normal(2.0, 1.0, 400)
    lo, hi = bootstrap_ci(v)
    se = v.std(ddof=1) / math.sqrt(v.size)
    assert lo < v.mean() < hi
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.15)
    mk = lambda name, c: Score(name, c.size, float(c.mean()), 0, 0, 0, 0, 0, 1, math.nan,  # noqa: E731
                               math.nan, 1, None, 0, episode_costs=list(c))
    cp = 9 + rng.normal(0, 0.1, 16)
    ce = 1 + rng.normal(0, 0.1, 16)
    s = normalise({"passive": mk("passive", cp), "expert": mk("expert", ce),
                   "x": mk("x", 0.5 * (cp + ce)), "gone": Score.unavailable("gone", "n/a", "why")})
    assert s["x"].score == pytest.approx(0.5)
    assert s["x"].score_ci[0] <= 0.5 <= s["x"].score_ci[1]
    assert s["x"].score_ci[1] - s["x"].score_ci[0] < 0.02  # paired: the noise cancels
    assert math.isnan(s["gone"].score)


def test_evaluate_alone_fills_the_score_or_says_why():
    scene = Scene(branch="forward", flow_amplitude=0.03)
    task = build_task(scene)
    s = evaluate(LQR(task, shape_weight=100.0), scene, seeds=SEEDS[:4], kicks=0)
    assert math.isfinite(s.score) and abs(s.score - 1.0) < 0.05
    s2 = evaluate(LQR(task, shape_weight=100.0), scene, seeds=SEEDS[:4], kicks=0,
                  normalise_score=False)
    assert math.isnan(s2.score) and "not normalised" in s2.note


@pytest.mark.slow
def test_nonlinear_expert_holds_the_default_scene():
    """Nonlinear mode, default current: the Gauss–Newton expert (4 iterations with a
    line search) holds every episode, as LQR does, at no higher cost; one iteration
    from the shifted plan loses episodes (bench expert: survival 0 on 8 seeds)."""
    scene = Scene(dynamics="nonlinear")
    task = build_task(scene)
    lqr = evaluate(LQR(task, shape_weight=3000.0), scene, seeds=SEEDS[:4], kicks=0,
                   normalise_score=False)
    ctrl = Expert(task, shape_weight=3000.0)
    assert ctrl.iterations == 4 and ctrl.estimator == "ekf"
    ex = evaluate(ctrl, scene, seeds=SEEDS[:4], kicks=0, normalise_score=False)
    assert ex.survival == lqr.survival == 1.0
    assert ex.cost_rate <= lqr.cost_rate * 1.01


def test_the_line_searchs_rollout_is_reused_only_where_it_is_bit_for_bit_the_same():
    """The next Gauss–Newton iteration reuses the line search's states where they are
    what its own rollout would give; a batch of 8 Gusts copies for 30 steps plans the
    same actions, bit for bit, as the expert that always rolls out again."""
    import gymnasium as gym

    def actions(force_rollout: bool) -> list[np.ndarray]:
        env = gym.make_vec("GardenEelGusts-v0", num_envs=8,
                           vectorization_mode="vector_entry_point")
        ex = Expert(env.unwrapped.task, shape_weight=100.0)
        if force_rollout:
            search = ex._line_search
            ex._line_search = lambda *a, **k: (search(*a, **k)[0], None)
        obs, _ = env.reset(seed=3)
        out, state = [], None
        for i in range(30):
            a, state = ex.predict(obs, state=state, episode_start=np.full(8, i == 0))
            out.append(a)
            obs, *_ = env.step(a)
        return out

    reused, again = actions(False), actions(True)
    assert all(np.array_equal(a, b) for a, b in zip(reused, again, strict=True))
