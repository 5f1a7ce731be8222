"""The hedging expert (baselines/hedge.py): known answers, its QP, and the scores it claims."""

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("casadi")

from eelenv.baselines import LQR  # noqa: E402
from eelenv.baselines.controllers import NotApplicable, tuned_shape_weight  # noqa: E402
from eelenv.baselines.expert import Expert  # noqa: E402
from eelenv.baselines.hedge import TUNED, Hedge  # noqa: E402
from eelenv.baselines.scoring import DEFAULT_SEEDS, TRAIN_SEEDS, episode_metrics, evaluate  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.envs.vector import GardenEelVectorEnv  # noqa: E402
from eelenv.scene import Scene  # noqa: E402
from eelenv.tasks import scene_of  # noqa: E402
from eelenv.validation import FieldError  # noqa: E402

#: β of the LQR tuned on TRAIN_SEEDS (tuned_shape_weight) on weak and default: 3000.
BETA = 3000.0


def _drive(ctrl, ref, scene, seeds, steps, options=None):
    """Step the batched env with ``ref``'s actions; ``ctrl``'s and ``ref``'s actions on the
    same observations, per step."""
    env = GardenEelVectorEnv(num_envs=len(seeds), scene=scene)
    obs, _ = env.reset(seed=list(seeds), options=options)
    sa = sb = None
    start = np.ones(len(seeds), dtype=bool)
    got, want = [], []
    for _ in range(steps):
        a, sa = ctrl.predict(obs, sa, episode_start=start)
        b, sb = ref.predict(obs, sb, episode_start=start)
        start[:] = False
        got.append(np.asarray(a, dtype=float))
        want.append(np.asarray(b, dtype=float))
        obs, _, term, _, _ = env.step(np.asarray(b, dtype=float))
        assert not term.any()
    env.close()
    return np.array(got), np.array(want)


def test_without_flow_noise_and_bounds_it_is_the_lq_optimum():
    """flow_amplitude 0 (the quantile forecast and the tube vanish) and a start small
    enough that no bound binds: the receding-horizon plan with the Riccati terminal cost
    is the infinite-horizon LQ optimum, u = a* − K(ẑ − z*) from scipy's DARE (LQR)."""
    scene = Scene(flow_amplitude=0.0)
    task = build_task(scene)
    h = Hedge(task, shape_weight=BETA, horizon=10, forecast="quantile", quantile=1.0,
              tube=2.0)
    lqr = LQR(task, shape_weight=BETA)
    got, want = _drive(h, lqr, scene, (5, 6, 7), 60,
                       options={"dtheta": 0.02 * np.ones((3, task.n)), "flow": 0.0})
    assert h.stats["qp_solves"] == 0 and h.stats["unconstrained"] == 3 * 60
    assert np.abs(want).max() > 1e-3  # the feedback is not trivially zero
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)


def test_soft_qp_is_the_full_l1_penalty_qp():
    """The plan where rows and bounds bind (constraint generation over qpOASES) equals the
    full soft-constrained QP (every row, its exact L1 slack) solved by Clarabel; with a
    large penalty and a tube the plan can meet, it is the hard-constrained QP's answer."""
    import clarabel
    import scipy.sparse as sp

    scene = scene_of("weak")
    task = build_task(scene)
    h = Hedge(task, shape_weight=BETA, horizon=6, margin=0.5, penalty=50.0)
    n, k, H = task.n, task.k, h.horizon
    nv = H * k
    rng = np.random.default_rng(1)
    checked = soft = 0
    for _ in range(40):
        x0 = rng.normal(size=n) * 0.15 * rng.uniform()
        xi = rng.normal() * 0.15
        D, xi_H = h._forecast_d(np.array([xi]))
        X0 = (np.einsum("jnm,m->jn", h._Phi, x0) + np.einsum("jnh,h->jn", h._Psi, D[0]))
        grad = h._gradient(X0[None], np.zeros((1, nv)), h._G, xi_H)[0]
        v = h._solve_soft(grad, X0.reshape(-1), np.zeros(nv + H), -grad @ h._Hc_inv)
        # the full problem, every row, by Clarabel, written out here
        G = h._G.reshape(H * n, nv)
        lim = np.tile(0.5 * scene.max_deviation * np.ones(n), H)
        S = np.kron(np.eye(H), np.ones((n, 1)))
        A = np.vstack([np.hstack([G, -S]), np.hstack([-G, -S]),
                       np.hstack([np.eye(nv), np.zeros((nv, H))]),
                       np.hstack([-np.eye(nv), np.zeros((nv, H))]),
                       np.hstack([np.zeros((H, nv)), -np.eye(H)])])
        b = np.concatenate([lim - X0.reshape(-1), lim + X0.reshape(-1), np.ones(2 * nv),
                            np.zeros(H)])
        P = np.zeros((nv + H, nv + H))
        P[:nv, :nv] = h._Hc
        q = np.concatenate([grad, np.full(H, 50.0)])
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-10
        sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), b,
                                     [clarabel.NonnegativeConeT(A.shape[0])], st).solve()
        ref = np.asarray(sol.x)

        def f(z, q=q):
            return 0.5 * z[:nv] @ h._Hc @ z[:nv] + q @ z

        assert "Solved" in str(sol.status)
        # v feasible for every row (with its slack) and as good as the reference
        assert (A @ v <= b + 1e-7).all()
        assert f(v) <= f(ref) + 1e-6 * (1 + abs(f(ref)))
        np.testing.assert_allclose(v[:nv], ref[:nv], atol=2e-4)
        checked += 1
        soft += int(v[nv:].max() > 1e-6)
    assert h.stats["row_rounds"] > 0 and soft > 0 and checked == 40
    assert h.stats["fallbacks"] == 0


def test_bad_settings_name_themselves():
    task = build_task(Scene())
    for kw, name in ((dict(horizon=0), "horizon"), (dict(forecast="gust"), "forecast"),
                     (dict(quantile=-1.0), "quantile"), (dict(quantile=math.nan), "quantile"),
                     (dict(tube=math.inf), "tube"), (dict(tube="1"), "tube"),
                     (dict(margin=0.0), "margin"), (dict(margin=1.5), "margin"),
                     (dict(penalty=0.0), "penalty"), (dict(penalty=True), "penalty"),
                     (dict(shape_weight=-1.0), "shape_weight"),
                     (dict(estimator="ekf"), "estimator"),
                     (dict(tube=9.0, margin=0.05), "tube")):
        with pytest.raises(ValueError, match=name):
            Hedge(task, shape_weight=kw.pop("shape_weight", BETA), **kw)
    with pytest.raises(NotApplicable, match="linear"):
        Hedge(build_task(Scene(dynamics="nonlinear")), shape_weight=BETA)


def test_qp_failures_are_counted_and_a_fallback_is_loud(monkeypatch):
    """A qpOASES failure is re-solved by Clarabel (counted); when both fail the clipped
    plan is applied, counted as a fallback, warned about and named in the score's note."""
    scene = scene_of("weak").replace(horizon=120)
    task = build_task(scene)
    seeds = TRAIN_SEEDS[:2]
    ok = Hedge(task, shape_weight=BETA)
    r_ok = episode_metrics(ok, scene, seeds)
    # the solver's work is counted (report()): active-set iterations beyond the warm start
    assert ok.stats["qp_failures"] == 0 and ok.stats["qp_iterations"] > 0
    h = Hedge(task, shape_weight=BETA)

    class Failing:
        def __init__(self, f):
            self.f = f

        def __call__(self, **kw):
            return self.f(**kw)

        def stats(self):
            return {"success": False, "return_status": "forced"}

    h._qp, h._qp_h = Failing(h._qp), Failing(h._qp_h)
    r = episode_metrics(h, scene, seeds)
    assert h.stats["qp_failures"] == h.stats["qp_solves"] > 0
    assert h.stats["clarabel_solves"] == h.stats["qp_failures"] and h.stats["fallbacks"] == 0
    np.testing.assert_allclose(r["return"], r_ok["return"], rtol=1e-4)
    monkeypatch.setattr(Hedge, "_clarabel_solve", lambda self, *a: None)
    monkeypatch.setattr(Hedge, "_clarabel_status", "forced", raising=False)
    bad = Hedge(task, shape_weight=BETA)
    bad._qp = Failing(bad._qp)
    with pytest.warns(RuntimeWarning, match="QP failed"):
        s = evaluate(bad, scene, seeds=seeds, kicks=0, normalise_score=False)
    assert bad.stats["fallbacks"] > 0 and "solver fallbacks" in s.note
    assert "qpOASES: forced" in s.note


def test_beats_the_expert_on_weak_training_seeds():
    """Issue 23: on Weak the hedged plan loses fewer episodes than the expert's
    OU-mean plan; cost rate on training seeds (the seeds it was tuned on)."""
    scene = scene_of("weak")
    task = build_task(scene)
    seeds = TRAIN_SEEDS[:6]
    kw = dict(seeds=seeds, kicks=0, growth_rate=False, normalise_score=False)
    e = evaluate(Expert(task, shape_weight=BETA), scene, **kw)
    h = evaluate(Hedge(task), scene, **kw)  # the rung's tuned settings
    assert h.cost_rate < e.cost_rate - 0.5, (h.cost_rate, e.cost_rate)
    assert h.survival > e.survival


@pytest.mark.parametrize("name,seeds", [("weak", DEFAULT_SEEDS[:4])])
def test_no_episode_beats_its_ceiling(name, seeds):
    from eelenv.baselines.ceiling import load_ceilings

    scene = scene_of(name)
    ceil = load_ceilings(name, seeds, compute_missing=False)
    r = episode_metrics(Hedge(build_task(scene)), scene, seeds)
    bound = np.array([ceil[s]["upper_bound"] for s in seeds])
    assert (r["return"] <= bound + 1e-7).all(), r["return"] - bound


@pytest.mark.slow
@pytest.mark.parametrize("name", ["weak", "default", "forward", "sparse"])
def test_no_held_out_episode_beats_its_ceiling(name):
    from eelenv.baselines.ceiling import load_ceilings

    scene = scene_of(name)
    ceil = load_ceilings(name, DEFAULT_SEEDS, compute_missing=False)
    task = build_task(scene)
    # forward ships no tuned β: the comparison's, the LQR's tuned weight (the caller's)
    beta = tuned_shape_weight(task) if TUNED[name]["shape_weight"] is None else None
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        h = Hedge(task, shape_weight=beta)
        r = episode_metrics(h, scene, DEFAULT_SEEDS)
    bound = np.array([ceil[s]["upper_bound"] for s in DEFAULT_SEEDS])
    assert (r["return"] <= bound + 1e-7).all(), r["return"] - bound
    assert h.stats["fallbacks"] == 0



def test_tuning_refuses_held_out_seeds_and_an_empty_grid():
    from eelenv.baselines.hedge import tune_hedge

    with pytest.raises(ValueError, match="seeds"):
        tune_hedge(scene_of("weak"), [{}], seeds=DEFAULT_SEEDS[:1], shape_weight=BETA)
    with pytest.raises(ValueError, match="grid"):
        tune_hedge(scene_of("weak"), [], shape_weight=BETA)


def test_rungs_take_their_tuned_settings_and_other_scenes_the_generic_ones():
    from eelenv.baselines.hedge import HEDGE_SETTINGS

    h = Hedge(build_task(scene_of("weak")))
    assert (h.rung, h.forecast, h.quantile, h.horizon, h.shape_weight) == (
        "weak", TUNED["weak"]["forecast"], TUNED["weak"]["quantile"], TUNED["weak"]["horizon"],
        TUNED["weak"]["shape_weight"])
    g = Hedge(build_task(scene_of("weak", flow_amplitude=0.05)), shape_weight=BETA)
    assert g.rung is None and g.forecast == HEDGE_SETTINGS["forecast"]
    assert Hedge(build_task(scene_of("weak")), quantile=0.3).quantile == 0.3
    # no tuned β ships (another scene, or forward's): given, never tuned here
    for task in (build_task(scene_of("weak", flow_amplitude=0.05)),
                 build_task(scene_of("forward"))):
        with pytest.raises(FieldError, match="shape_weight must be given") as e:
            Hedge(task)
        assert e.value.field == "shape_weight"
    with pytest.raises(FieldError, match="tuned_shape_weight"):
        Hedge(build_task(scene_of("weak")), shape_weight="tuned")
