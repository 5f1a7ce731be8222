"""The hindsight ceiling (eelenv.baselines.ceiling): the env's own episode, an independent
LQ optimum, an independent NLP solver, every controller at or below it, its files."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("clarabel")
pytest.importorskip("gymnasium")

from eelenv.baselines import ceiling as cm  # noqa: E402
from eelenv.baselines.ceiling import linear as cl  # noqa: E402
from eelenv.baselines.ceiling.nonlinear import start_policies  # noqa: E402
from eelenv.baselines.scoring import DEFAULT_SEEDS, episode_metrics  # noqa: E402
from eelenv.dynamics.outcome import drag_factor  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.envs.garden_eel import GardenEelEnv  # noqa: E402
from eelenv.sweeps import Journal  # noqa: E402
from eelenv.tasks import scene_of  # noqa: E402

#: Held-out seeds of Weak with losses: 1000003 (lost at 9), 1000017 (146), and a held one.
WEAK_SEEDS = (1_000_000, 1_000_003, 1_000_017)
DEFAULT_FEW = DEFAULT_SEEDS[:3]


class OpenLoop:
    """Plays a fixed action sequence per copy (the step count travels in ``state``)."""

    def __init__(self, actions):
        self.actions = np.asarray(actions)  # (copies, H, k)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        t = 0 if state is None else state
        return self.actions[:, t], t + 1


class Tracking(OpenLoop):
    """Tracks the ceiling's plan on the env's true state (privileged: ``bind_env``)."""

    def __init__(self, ceilings, gain):
        super().__init__([c.actions for c in ceilings])
        self.states = [c.states for c in ceilings]
        self.gain = gain

    def bind_env(self, env):
        self.env = env

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        t = 0 if state is None else state
        x = np.atleast_2d(self.env.dtheta)
        a = self.actions[:, t].copy()
        for i, S in enumerate(self.states):
            if t < S.shape[0]:
                a[i] -= self.gain @ (x[i] - S[t])
        return np.clip(a, -1.0, 1.0), t + 1


# -- the episode is the env's ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["default", "weak"])
def test_episode_flow_is_the_envs_episode(name):
    scene = scene_of(name, horizon=40)
    task = build_task(scene)
    env = GardenEelEnv(scene=scene)
    for seed in (1_000_000, 1_000_005):
        ep = cm.episode_flow(task, seed)
        env.reset(seed=seed)
        assert np.array_equal(env.dtheta, ep.x0)
        for t in range(40):  # the flow during each step, bit for bit
            _, _, term, _, info = env.step(np.zeros(task.k))
            assert info["flow_speed"] == 1.0 + ep.xi[t]
            if term:
                break


def test_sparse_has_the_default_episodes_dynamics_and_ceiling():
    d, s = build_task(scene_of("default")), build_task(scene_of("sparse"))
    a, b = d.linear_step(), s.linear_step()
    for name in ("E", "B", "f", "H", "g"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert d.outcome == s.outcome
    for seed in DEFAULT_SEEDS[:4]:
        e1, e2 = cm.episode_flow(d, seed), cm.episode_flow(s, seed)
        assert np.array_equal(e1.x0, e2.x0) and np.array_equal(e1.xi, e2.xi)
    c1 = cm.ceiling(scene_of("default", horizon=30), DEFAULT_SEEDS[0])
    c2 = cm.ceiling(scene_of("sparse", horizon=30), DEFAULT_SEEDS[0])
    assert c1.episode_return == c2.episode_return


def test_ceiling_actions_replayed_in_the_env_get_its_return():
    # short horizons: open loop, the unstable mode grows rounding only 1.06^60-fold
    for name, seeds in (("weak", WEAK_SEEDS[:2]), ("default", DEFAULT_FEW[:1])):
        scene = scene_of(name, horizon=60)
        cs = [cm.ceiling(scene, s) for s in seeds]
        r = episode_metrics(OpenLoop([c.actions for c in cs]), scene, seeds)
        np.testing.assert_allclose(r["return"], [c.episode_return for c in cs], rtol=0,
                                   atol=1e-9)
        assert list(r["steps"] - r["failed"]) == [c.held_steps for c in cs]
        for c in cs:
            assert c.label == "optimal" and 0 <= c.duality_gap <= cm.GAP_TOL


# -- an independent optimum -----------------------------------------------------------------
def _riccati_optimum(task, ep, T):
    """The finite-horizon LQ optimum with the known disturbance f d_t (no bounds):
    backward Riccati recursion with feed-forward, then the forward pass; Σ c_t."""
    ls = task.linear_step()
    E, B, f, H, g = ls.E, ls.B, ls.f, ls.H, ls.g
    o = task.outcome
    w, h0, n = o.angle_weight, o.head0, task.n
    e = np.zeros(n)
    e[-1] = 1.0
    P, p = np.zeros((n, n)), np.zeros(n)
    gains = []
    for t in reversed(range(T)):
        c = f * ep.d[t]
        Pt, pt = P + w * np.outer(e, e), p + w * h0 * e
        S = H + B.T @ Pt @ B
        K = np.linalg.solve(S, B.T @ Pt @ E)
        u = np.linalg.solve(S, g + B.T @ Pt @ c + B.T @ pt)
        Acl, r = E - B @ K, c - B @ u
        P = Acl.T @ Pt @ Acl + K.T @ H @ K
        p = K.T @ H @ u - K.T @ g + Acl.T @ (Pt @ r + pt)
        gains.append((K, u))
    gains.reverse()
    x, total, xs, acts = ep.x0.copy(), 0.0, [], []
    for t, (K, u) in enumerate(gains):
        a = -K @ x - u
        x = E @ x + B @ a + f * ep.d[t]
        total += o.cost_moment0 + 2 * g @ a + a @ H @ a + w * (h0 + x[-1]) ** 2
        xs.append(x)
        acts.append(a)
    return total, np.array(xs), np.array(acts)


@pytest.mark.parametrize("name,held_range", [("default", 10.0), ("forward", 2.0)])
def test_qp_optimum_equals_the_riccati_lq_optimum_where_no_bound_binds(name, held_range):
    # The head angle is the only shape cost, so the unbounded optimum bends the body
    # beyond the held range within a few steps (1.2 rad in 5 on default): a wider held
    # range (and a clip of 100, which keeps the clip bound below 1) leaves no bound active.
    T = 20
    scene = scene_of(name, horizon=T, max_deviation=held_range, reward_clip=100.0)
    task = build_task(scene)
    o = task.outcome
    for seed in DEFAULT_SEEDS[:2]:
        ep = cm.episode_flow(task, seed)
        total, xs, acts = _riccati_optimum(task, ep, T)
        # no bound binds at the unbounded optimum, so it is the bounded one too
        assert np.abs(xs).max() < 0.95 * scene.max_deviation and np.abs(acts).max() < 0.95
        c = cm.ceiling(scene, seed)
        lq_return = T - total / (o.reward_clip * o.cost_ref)
        assert c.held_steps == T
        assert c.episode_return == pytest.approx(lq_return, rel=1e-8)
        assert c.upper_bound == pytest.approx(lq_return, rel=1e-8)
        assert c.upper_bound >= lq_return - 1e-9


def test_ipopt_on_the_same_problem_where_bounds_bind():
    ca = pytest.importorskip("casadi")
    T = 30
    scene = scene_of("weak", horizon=T)
    task = build_task(scene)
    ls, o = task.linear_step(), task.outcome
    seed = 1_000_000
    ep = cm.episode_flow(task, seed)
    U = ca.MX.sym("U", task.k, T)
    x, J, G = ca.DM(ep.x0), 0, []
    for t in range(T):
        a = U[:, t]
        x = ca.mtimes(ca.DM(ls.E), x) + ca.mtimes(ca.DM(ls.B), a) + ca.DM(ls.f) * ep.d[t]
        J += (o.cost_moment0 + 2 * ca.dot(ca.DM(ls.g), a) + ca.dot(a, ca.mtimes(ca.DM(ls.H), a))
              + o.angle_weight * (o.head0 + x[-1]) ** 2)
        G.append(x)
    s = o.reward_clip * o.cost_ref
    solver = ca.nlpsol("s", "ipopt", {"x": ca.vec(U), "f": J / s, "g": ca.vertcat(*G)},
                       {"ipopt.tol": 1e-12, "ipopt.print_level": 0, "print_time": False})
    m = scene.max_deviation
    sol = solver(x0=0, lbx=-1, ubx=1, lbg=-m, ubg=m)
    assert solver.stats()["success"]
    ipopt_return = T - float(sol["f"])
    c = cm.ceiling(scene, seed)
    assert np.isclose(np.abs(c.states).max(), m, atol=1e-6)  # the held range binds
    assert c.episode_return == pytest.approx(ipopt_return, abs=1e-6)
    assert ipopt_return <= c.upper_bound + 1e-8  # no feasible point beats the bound


def test_prefix_bounds_bound_every_shorter_prefix():
    scene = scene_of("weak", horizon=40)
    prob = cm.LinearCeiling(build_task(scene))
    ep = cm.episode_flow(prob.task, 1_000_017)
    full = prob.solve(40, ep)
    bounds = prob.prefix_bounds(40, ep, full.y)
    assert bounds[-1] == pytest.approx(full.achieved, abs=1e-6)
    for T in (5, 17, 39):
        s = prob.solve(T, ep)  # W(T) = Σ_{t<T} r_t of its optimum: s.primal
        assert s.primal <= bounds[T - 1] + 1e-9
        assert s.primal <= s.upper + 1e-9 and s.upper - s.primal < 1e-6


def test_shooting_nlp_on_a_linear_scene_equals_the_certified_qp():
    """Two methods on one problem: the multiple-shooting NLP of the nonlinear rungs
    (baselines/shooting.py: Ipopt on ``casadi_step``, the ZOH matrix in linear mode)
    and the certified QP agree on W(T) where the held range binds."""
    pytest.importorskip("casadi")
    from eelenv.baselines.shooting import EpisodeNLP

    T, seed = 30, 1_000_000
    scene = scene_of("weak", horizon=T)
    task = build_task(scene)
    c = cm.ceiling(scene, seed)
    assert c.held_steps == T and np.isclose(np.abs(c.states).max(), scene.max_deviation,
                                            atol=1e-6)
    ep = cm.episode_flow(task, seed)
    nlp = EpisodeNLP(task, tol=1e-10)
    r = nlp.solve(T, ep.x0, ep.d, np.zeros((T, task.k)), np.repeat(ep.x0[None], T + 1, 0),
                  margin=cm.MARGIN)
    assert r.success and r.kkt_residual < 1e-8
    assert nlp.planned_return(r) == pytest.approx(c.episode_return, abs=1e-6)
    assert nlp.planned_return(r) <= c.upper_bound + 1e-8
    with pytest.raises(ValueError, match="T"):
        nlp.solve(0, ep.x0, ep.d, r.actions, r.states)
    with pytest.raises(ValueError, match="margin"):
        nlp.solve(T, ep.x0, ep.d, r.actions, r.states, margin=scene.max_deviation)


def test_nonlinear_ceiling_is_best_known_and_no_controller_beats_it():
    """Gusts (nonlinear, short horizon): the "best known" ceiling starts from the passive
    and expert episodes and refines them; its applied actions replayed in the env get its
    return, and neither those starts nor LQR and MPC (not among them) beat it."""
    pytest.importorskip("casadi")
    from eelenv.baselines import LQR, MPC

    scene = scene_of("gusts", horizon=40)
    seeds = (1_000_000, 1_000_009)
    cs = cm.compute_ceilings(scene, seeds, show=False)
    task = build_task(scene)
    for c in cs:
        assert c.label == "best known" and math.isnan(c.upper_bound) and c.loss_times
        assert "best of passive, expert" in c.status
        ret, held, _, _ = cm.replay_nonlinear(scene, c.seed, c.actions)
        assert held == c.held_steps and ret == pytest.approx(c.episode_return, abs=1e-6)
        assert c.cost_rate == pytest.approx(10.0 * (1 - c.episode_return / 40), rel=1e-12)
    ceil = np.array([c.episode_return for c in cs])
    for ctrl in (LQR(task, shape_weight=3000.0), MPC(task, shape_weight=3000.0),
                 *start_policies(scene).values()):
        r = episode_metrics(ctrl, scene, seeds)
        assert (r["return"] <= ceil + 1e-9).all(), (ctrl.name, r["return"] - ceil)


def test_reach_episode_target_is_the_envs_and_its_ceiling_is_best_known():
    """Reach (nonlinear, a head target per episode, a clip that can bind): the episode's
    target is the one the env draws for the seed, bit for bit; the "best known" ceiling
    refines the starts toward it (the NLP's distance term), its plans' returns in the
    env are at least their planned ones (the clip, left out of the NLP, only raises the
    reward), and neither the starts nor the LQ servo beat it."""
    pytest.importorskip("casadi")
    from eelenv.baselines import LQR

    scene = scene_of("reach", horizon=30)
    seeds = (1_000_000, 1_000_001)
    task = build_task(scene)
    env = GardenEelEnv(scene=scene)
    for s in seeds:
        ep = cm.episode_flow(task, s)
        env.reset(seed=s)
        assert np.array_equal(ep.target, env.target) and np.array_equal(ep.x0, env.dtheta)
    assert cm.episode_flow(build_task(scene_of("gusts", horizon=5)), 1).target is None
    cs = cm.compute_ceilings(scene, seeds, show=False)
    for c in cs:
        assert c.label == "best known" and "NLP T=" in c.status, c.status
        ret, held, _, _ = cm.replay_nonlinear(scene, c.seed, c.actions)
        assert held == c.held_steps and ret == pytest.approx(c.episode_return, abs=1e-6)
        if math.isfinite(c.primal_objective):  # a plan won: the env pays at least the plan
            assert c.episode_return >= c.primal_objective - 1e-6
    ceil = np.array([c.episode_return for c in cs])
    for ctrl in (LQR(task), *start_policies(scene).values()):
        r = episode_metrics(ctrl, scene, seeds)
        assert (r["return"] <= ceil + 1e-9).all(), (ctrl.name, r["return"] - ceil)


@pytest.mark.slow  # the Switch expert's transition plan: minutes of Ipopt unless cached
def test_switch_ceiling_keeps_the_body_above_the_seabed_and_is_best_known():
    """Switch (admissible termination, a clip that can bind): the NLP keeps every node
    above the seabed instead of a held range; the ceiling is at least the passive and
    expert episodes and LQR, and its actions replayed in the env get its return."""
    pytest.importorskip("casadi")
    from eelenv.baselines import LQR

    scene = scene_of("switch", horizon=60)
    seeds = (1_000_000,)
    (c,) = cm.compute_ceilings(scene, seeds, show=False)
    assert c.label == "best known" and "best of passive, expert" in c.status
    assert "T=60: Solve_Succeeded" in c.status, c.status
    ret, held, _, _ = cm.replay_nonlinear(scene, c.seed, c.actions)
    assert held == c.held_steps and ret == pytest.approx(c.episode_return, abs=1e-6)
    task = build_task(scene)
    for ctrl in (LQR(task), *start_policies(scene).values()):
        r = episode_metrics(ctrl, scene, seeds)
        assert r["return"][0] <= c.episode_return + 1e-9, ctrl.name


# -- the nonlinear rungs' shipped "best known" ceilings --------------------------------------
#: The nonlinear rungs, each with a shipped best-known ceiling.
NONLINEAR = ("gusts", "gusts-v1", "switch", "reach")
#: How far (relative) a nonlinear controller's episode may lie above a best-known ceiling
#: that is that controller's own episode as computed on another CPU: 400 nonlinear steps
#: carry a different rounding of the same arithmetic into the return (measured on a
#: second CPU against the files as first computed: MPC 2.5e-8 above on Gusts-v1's seed
#: 1000012, the expert 0.027 above a return of 353 (8e-5) on its seed 1000019, each that
#: seed's own winner; the files were then raised to those episodes). On a CPU that
#: computed or raised a file every start is at most its ceiling, to the bit.
CROSS_CPU = 1e-4


def _shipped_nonlinear():
    return [n for n in NONLINEAR if (cm.DATA_DIR / f"ceiling_{n}.json").exists()]


def test_shipped_nonlinear_ceilings_are_best_known_and_above_their_starts():
    """Every nonlinear rung's file ships, and every held-out seed of each is labelled
    "best known" with no bound, its KKT residual small where a plan won, and at least
    the shipped references' expert and passive returns on every episode (they are among
    its starts)."""
    from eelenv.baselines.references import shipped_references

    names = _shipped_nonlinear()
    assert names == list(NONLINEAR)
    for name in names:
        recs = cm.load_ceilings(name, DEFAULT_SEEDS, compute_missing=False)
        assert {r["label"] for r in recs.values()} == {"best known"}
        assert all(math.isnan(r["upper_bound"]) for r in recs.values())
        refs = shipped_references(scene_of(name), list(DEFAULT_SEEDS))
        for who in ("passive", "expert"):
            for s, c in zip(DEFAULT_SEEDS, refs[who].episode_costs):
                assert recs[s]["cost_rate"] <= c + 1e-9, (name, who, s)
        for r in recs.values():
            # "held: best of <starts> and N NLP solve(s): <the winner>; <each solve>"
            if r["status"].split(": ", 2)[2].startswith("NLP"):
                assert r["kkt_residual"] < 1e-6, r


def test_raise_to_starts_lifts_only_a_record_that_a_start_beats(tmp_path):
    """A file computed before a start joined the search is raised to that start's
    episode where it returns more, and nowhere else: the first record of a two-seed
    Gusts file lowered below its episode's LQR, the second left as shipped (skipping
    the policies whose batched arithmetic depends on the batch size, so that the
    two-seed batch replays the 32-seed one to the bit)."""
    from eelenv.cache import body_digest

    doc = json.loads((cm.DATA_DIR / "ceiling_gusts.json").read_text())
    seeds = [int(s) for s in doc["seeds"][:2]]
    recs = [dict(r) for r in doc["ceilings"][:2]]
    recs[0]["return"] = -1.0
    body = {k: v for k, v in doc.items() if k != "digest"}
    body.update(seeds=seeds, ceilings=recs)
    (tmp_path / "ceiling_gusts.json").write_text(
        json.dumps({**body, "digest": body_digest(body)}, default=float))
    from eelenv.baselines.report import CLONE

    skip = ("expert", "sac (shipped)", CLONE)
    raised = cm.raise_to_starts("gusts", tmp_path, skip=skip)
    assert set(raised) == {seeds[0]} and raised[seeds[0]] in start_policies(
        scene_of("gusts"), skip)
    got = cm.load_ceilings("gusts", seeds, path=tmp_path / "ceiling_gusts.json",
                           compute_missing=False)
    best = max(episode_metrics(p, scene_of("gusts"), seeds[:1])["return"][0]
               for p in start_policies(scene_of("gusts"), skip).values())
    assert got[seeds[0]]["return"] == pytest.approx(best, abs=1e-9)
    assert f": {raised[seeds[0]]}" in got[seeds[0]]["status"]
    assert got[seeds[1]] == recs[1]
    # the shipped file itself, which no start beats: left as it is, to the byte
    shipped = (cm.DATA_DIR / "ceiling_gusts.json").read_bytes()
    (tmp_path / "ceiling_gusts.json").write_bytes(shipped)
    assert cm.raise_to_starts("gusts", tmp_path, skip=skip) == {}
    assert (tmp_path / "ceiling_gusts.json").read_bytes() == shipped
    with pytest.raises(ValueError, match="linear"):
        cm.raise_to_starts("weak", tmp_path)


@pytest.mark.slow
def test_shipped_nonlinear_ceilings_recomputed_and_no_controller_beats_them():
    """A Gusts seed whose every solve converged, recomputed, equals the shipped file
    (a solve stopped by Ipopt's CPU-time limit depends on the machine's speed, so only
    such a seed reproduces everywhere); the proprioceptive law, LQR, MPC and the shipped
    expert clone (not among the starts) are below the ceiling on all 32 held-out
    episodes of every shipped nonlinear file."""
    from eelenv.baselines.compare import CLONE, build_controller, comparison_controllers

    shipped = cm.load_ceilings("gusts", DEFAULT_SEEDS, compute_missing=False)
    exact = [s for s, r in shipped.items()
             if "CpuTime" not in r["status"] and "NLP T=" in r["status"]]
    assert exact
    (c,) = cm.compute_ceilings(scene_of("gusts"), exact[:1], show=False)
    assert c.episode_return == pytest.approx(shipped[c.seed]["return"], abs=1e-6)
    assert c.held_steps == shipped[c.seed]["held_steps"]
    for name in _shipped_nonlinear():
        scene = scene_of(name)
        recs = cm.load_ceilings(name, DEFAULT_SEEDS, compute_missing=False)
        ctrls = {k: v for k, v in comparison_controllers(scene, quick=True).items()
                 if k in ("proprioceptive", "lqr", "mpc")}
        try:
            ctrls[CLONE] = build_controller(scene, CLONE, {}, name=name)
        except (RuntimeError, ValueError, ImportError):
            pass
        ceil = np.array([recs[s]["return"] for s in DEFAULT_SEEDS])
        for label, pol in ctrls.items():
            ret = episode_metrics(pol, scene, DEFAULT_SEEDS)["return"]
            assert (ret <= ceil + CROSS_CPU * np.abs(ceil)).all(), \
                (name, label, float(np.max(ret - ceil)))


def test_scoring_never_computes_a_nonlinear_ceiling_and_the_clip_bound_is_honest():
    """A seed the shipped Gusts file lacks gives (None, why) at once instead of minutes
    of Ipopt; the seeds it has give the file's costs. The a priori clip bound does not
    claim a bound where its formula bounds nothing (a reach target, admissible
    termination)."""
    shipped = cm.load_ceilings("gusts", DEFAULT_SEEDS[:3], compute_missing=False)
    costs, why = cm.ceiling_costs(scene_of("gusts"), DEFAULT_SEEDS[:3])
    assert list(costs) == [shipped[s]["cost_rate"] for s in DEFAULT_SEEDS[:3]]
    costs, why = cm.ceiling_costs(scene_of("gusts"), [5, DEFAULT_SEEDS[0]])
    assert costs is None and "lacks seeds [5]" in why
    for name in ("reach", "switch"):
        assert cm.clip_bound(build_task(scene_of(name))) == math.inf


# -- nobody beats it -------------------------------------------------------------------------
def _controllers(task):
    from eelenv.baselines import LQR, MPC, Expert, Passive

    return {"passive": Passive(task), "lqr": LQR(task), "mpc": MPC(task),
            "expert": Expert(task, shape_weight=0.0),
            "expert (privileged)": Expert(task, shape_weight=0.0, estimator="privileged")}


@pytest.mark.parametrize("name,seeds", [("weak", WEAK_SEEDS), ("default", DEFAULT_FEW)])
def test_no_controller_beats_the_shipped_ceiling(name, seeds):
    pytest.importorskip("casadi")
    scene = scene_of(name)
    ceil = cm.load_ceilings(name, seeds, compute_missing=False)
    bound = np.array([ceil[s]["upper_bound"] for s in seeds])
    best = np.full(len(seeds), -np.inf)
    for label, ctrl in _controllers(build_task(scene)).items():
        r = episode_metrics(ctrl, scene, seeds)
        assert (r["return"] <= bound + 1e-7).all(), (label, r["return"] - bound)
        best = np.maximum(best, r["return"])
    assert (best <= np.array([ceil[s]["return"] for s in seeds]) + 1e-7).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["weak", "default", "forward", "sparse"])
def test_shipped_ceilings_recomputed_and_no_shipped_controller_beats_them(name):
    """A few seeds recomputed equal the shipped file, and their plan tracked on the env's
    true state gets the ceiling's return in the env (open loop over 400 steps the
    unstable mode would grow the rounding 7e9-fold). Then every controller of the
    comparison (tuned as ``compare --quick`` tunes them), the shipped expert clone and
    the shipped learned policy, on all 32 held-out seeds: none above its episode's
    ceiling."""
    from eelenv.baselines.compare import CLONE, LEARNED, build_controller, comparison_controllers

    seeds = WEAK_SEEDS if name == "weak" else DEFAULT_SEEDS[:2]
    scene = scene_of(name)
    shipped = cm.load_ceilings(name, DEFAULT_SEEDS, compute_missing=False)
    cs = [cm.ceiling(scene, s) for s in seeds]
    for c in cs:
        rec = shipped[c.seed]
        assert c.episode_return == pytest.approx(rec["return"], abs=1e-6)
        assert c.held_steps == rec["held_steps"] and c.label == "optimal"
    prob = cm.LinearCeiling(build_task(scene))
    r = episode_metrics(Tracking(cs, prob.gain), scene, seeds)
    np.testing.assert_allclose(r["return"], [c.episode_return for c in cs], atol=1e-7)
    ctrls = comparison_controllers(scene, quick=True)
    for label in (CLONE, LEARNED):
        try:
            ctrls[label] = build_controller(scene, label, {}, name=name)
        except (RuntimeError, ValueError, ImportError):  # none shipped, or no torch
            pass
    assert {"passive", "lqr", "mpc", "expert"} <= set(ctrls)
    bound = np.array([shipped[s]["upper_bound"] for s in DEFAULT_SEEDS])
    for label, pol in ctrls.items():
        ret = episode_metrics(pol, scene, DEFAULT_SEEDS)["return"]
        assert (ret <= bound + 1e-7).all(), (label, float(np.max(ret - bound)))


# -- mutations: a ceiling of a wrong flow is caught ------------------------------------------
def test_a_ceiling_of_a_wrong_flow_is_beaten_or_caught_by_the_replay():
    scene = scene_of("weak", horizon=60)
    prob = cm.LinearCeiling(build_task(scene))
    seed = 1_000_000
    ep = cm.episode_flow(prob.task, seed)
    right = prob.solve(60, ep)
    # the classic off-by-one: the drag factor of the flow after the step
    shifted = cm.EpisodeFlow(seed=seed, x0=ep.x0, xi=ep.xi, d=drag_factor(ep.xi[1:]))
    wrong = prob.solve(60, shifted)
    assert abs(wrong.upper - right.upper) > 1e-3
    # its plan, played in the env's real episode, does not get what it claims
    r = episode_metrics(OpenLoop([wrong.actions]), scene, [seed])
    assert abs(r["return"][0] - wrong.achieved) > 1e-3
    # a bound computed with a wrong flow is not a bound: the right plan beats it, or the
    # wrong one is above the truth (here: whichever it is, they differ)
    r = episode_metrics(OpenLoop([right.actions]), scene, [seed])
    assert r["return"][0] == pytest.approx(right.achieved, abs=1e-9)


def test_a_wrong_infeasibility_certificate_is_refused():
    scene = scene_of("weak", horizon=12)
    prob = cm.LinearCeiling(build_task(scene))
    ep = cm.episode_flow(prob.task, 1_000_003)  # lost at step 9 whatever is done
    s = prob.solve(10, ep)
    assert s.feasible is False and s.certified
    rng = np.random.default_rng(0)
    assert not prob.certifies_infeasible(10, ep, rng.standard_normal(prob.n * 10))
    c = cm.ceiling(scene, 1_000_003)
    assert c.held_steps == 9 and c.label == "optimal" and c.loss_times[-1] == 9


def test_the_loss_time_is_the_best_of_every_prefix():
    # brute force over every loss time T of a lost episode: max_T W(T) is the ceiling
    scene = scene_of("weak", horizon=12)
    prob = cm.LinearCeiling(build_task(scene))
    ep = cm.episode_flow(prob.task, 1_000_003)
    W = [prob.solve(T, ep) for T in range(1, 10)]
    assert all(s.feasible for s in W) and prob.solve(10, ep).feasible is False
    c = cm.ceiling(scene, 1_000_003)
    assert c.episode_return == pytest.approx(max(s.primal for s in W), abs=1e-7)
    assert c.upper_bound >= max(s.upper for s in W) - 1e-12


def test_clip_bound_is_below_one_on_the_linear_rungs_and_above_on_a_strong_one():
    for name, want in (("default", 0.855), ("weak", 0.250), ("forward", 0.386)):
        assert cm.clip_bound(build_task(scene_of(name))) == pytest.approx(want, abs=1e-3)
    strong = scene_of("default", actuator_scale=40.0)
    assert cm.clip_bound(build_task(strong)) > 1
    with pytest.raises(ValueError, match="scene"):
        cm.ceiling(strong.replace(horizon=5), 1)


# -- bad input and files ---------------------------------------------------------------------
@pytest.mark.parametrize("scene,seed,word", [
    ("default-v0", 1, "scene"), ("gusts", -1, "seed"), ("reach", 2**64, "seed"),
    ("switch", -1, "seed"), ("switch-linear", 1, "scene"),
    ("reach-linear", 1, "scene"),
    ("no-such-scene", 1, "scene"), (3, 1, "scene"), ("default", -1, "seed"),
    ("default", 1.5, "seed"), ("default", True, "seed"), ("default", 2**64, "seed")])
def test_bad_input_names_the_argument(scene, seed, word):
    if scene == "reach-linear":  # the certified ceiling does not model the target
        scene = scene_of("reach", dynamics="linear", substep_tol=None)
    if scene == "switch-linear":  # nor admissible termination
        scene = scene_of("default", termination="admissible")
    with pytest.raises(ValueError, match=word):
        cm.ceiling(scene, seed)


def test_files_are_keyed_and_checked(tmp_path):
    scene = scene_of("weak", horizon=20)
    path = cm.write_ceilings(scene, [5, 6], tmp_path, show=False)
    got = cm.load_ceilings(scene, path=path, compute_missing=False)
    assert sorted(got) == [5, 6] and got[5]["return"] == cm.ceiling(scene, 5).episode_return
    doc = json.loads(path.read_text())
    assert doc["summary"]["episodes"] == 2 and doc["key"] == cm.ceiling_key(scene)
    with pytest.raises(ValueError, match="another scene"):
        cm.load_ceilings(scene.replace(horizon=21), path=path)
    with pytest.raises(ValueError, match="seeds"):
        cm.load_ceilings(scene, [5, 7], path=path, compute_missing=False)
    with pytest.raises(ValueError, match="seeds"):  # no shipped file for a custom scene
        cm.load_ceilings(scene)
    assert sorted(cm.load_ceilings(scene, [5, 7], path=path, show=False)) == [5, 7]
    doc["ceilings"][0]["return"] += 1.0
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="corrupt"):
        cm.load_ceilings(scene, path=path)


def test_shipped_files_cover_the_held_out_seeds():
    for name in ("default", "weak", "forward", "sparse"):
        recs = cm.load_ceilings(name, DEFAULT_SEEDS, compute_missing=False)
        assert all(r["label"] == "optimal" for r in recs.values())
        assert max(r["duality_gap"] for r in recs.values()) <= cm.GAP_TOL
        assert all(math.isfinite(r["upper_bound"]) for r in recs.values())


def test_command_line_writes_one_file_per_task(tmp_path, capsys):
    assert cm.parse_seeds(["3-5", "7,9"]) == [3, 4, 5, 7, 9]
    assert cm.main(["--tasks", "GardenEelWeak-v0", "--seeds", "1000000", "--out",
                    str(tmp_path), "--no-progress"]) == 0
    doc = json.loads((tmp_path / "ceiling_weak.json").read_text())
    assert doc["seeds"] == [1_000_000] and doc["rung"] == "GardenEelWeak-v0"
    assert doc["ceilings"][0]["held_steps"] == 400
    assert "GardenEelWeak-v0: mean return" in capsys.readouterr().out
    with pytest.raises(ValueError, match="--seeds"):
        cm.main(["--tasks", "weak", "--seeds", "9-3", "--out", str(tmp_path)])


def test_a_killed_run_resumes_from_its_journal(tmp_path, monkeypatch):
    """write_ceilings journals each episode as it is computed (a sweep journal): a run
    killed after the first seed computes only the second when run again, a torn last
    line is skipped with a warning, a journal of another scene is refused, and the
    journal goes once the file is written."""
    scene = scene_of("weak", horizon=20)
    journal = tmp_path / "ceiling_custom.journal.jsonl"
    real = cl.linear_ceiling
    calls = []

    def dies_after_one(sc, seed):
        if calls:
            raise KeyboardInterrupt  # the kill
        calls.append(seed)
        return real(sc, seed)

    monkeypatch.setattr(cl, "linear_ceiling", dies_after_one)
    with pytest.raises(KeyboardInterrupt):
        cm.write_ceilings(scene, [5, 6], tmp_path, show=False)
    assert len(journal.read_text().splitlines()) == 1
    with open(journal, "a") as f:
        f.write('{"key": "torn')  # a kill while writing the next line
    computed = []
    monkeypatch.setattr(cl, "linear_ceiling", lambda sc, seed: computed.append(seed)
                        or real(sc, seed))
    with pytest.warns(RuntimeWarning, match="skipped 1 corrupt record"):
        path = cm.write_ceilings(scene, [5, 6], tmp_path, show=False)
    assert computed == [6] and not journal.exists()
    fresh = cm.write_ceilings(scene, [5, 6], tmp_path / "fresh", show=False)
    def timeless(doc):  # the same file but for the timings
        return [{k: v for k, v in r.items() if k != "seconds"} for r in doc["ceilings"]]

    assert timeless(json.loads(path.read_text())) == timeless(json.loads(fresh.read_text()))
    other = tmp_path / "other"
    other.mkdir()
    j = Journal(other / journal.name)  # a valid journal, sealed, of another key
    j.append({"key": "seed:5", "fingerprint": "x", "record": {"seed": 5}})
    j.close()
    with pytest.raises(ValueError, match="another scene"):
        cm.write_ceilings(scene, [5], other, show=False)
    # a whole JSON line that is no journal record (the earlier ceiling journal's format)
    (other / journal.name).write_text(json.dumps({"key": "x", "record": {"seed": 5}}) + "\n")
    with pytest.raises(ValueError, match="not a sweep journal"):
        cm.write_ceilings(scene, [5], other, show=False)


def test_scoring_uses_a_nonlinear_ceiling_only_where_its_file_ships(tmp_path, monkeypatch):
    """A nonlinear scene's best-known ceiling takes minutes an episode: scoring reads it
    from its shipped file (keyed), and without one says so instead of computing it."""
    pytest.importorskip("casadi")
    scene, seeds = scene_of("gusts", horizon=20), [1_000_000, 1_000_001]
    monkeypatch.setattr(cm, "DATA_DIR", tmp_path)
    costs, why = cm.ceiling_costs(scene, seeds)
    assert costs is None and "no hindsight ceiling shipped" in why
    cm.write_ceilings(scene, seeds, tmp_path, show=False)  # "custom": the file it reads
    costs, why = cm.ceiling_costs(scene, seeds)
    recs = cm.load_ceilings(scene, seeds, compute_missing=False)
    assert list(costs) == [recs[s]["cost_rate"] for s in seeds]
    assert why == "ceiling labels: ['best known']"
    costs, why = cm.ceiling_costs(scene.replace(horizon=21), seeds)  # another scene's file
    assert costs is None and "shipped" in why


def test_a_misspelt_start_to_skip_is_an_error_naming_skip():
    """``skip`` names start policies; a label that is none of them (a typo) would
    silently skip nothing, so it is refused with the starts listed."""
    from eelenv.baselines.ceiling.nonlinear import start_policies

    with pytest.raises(ValueError, match=r"skip: no start policy named \['exprt'\].*'expert'"):
        start_policies(scene_of("gusts"), skip=("exprt",))  # refused before any is built


def test_an_extra_start_that_is_no_policy_file_is_an_error_naming_extra(tmp_path, capsys):
    """An extra start names a policy file; a missing one, or one whose name is already a
    start's, is refused before any episode is run; ``--start`` without
    ``--raise-to-starts`` is a usage error."""
    from eelenv.baselines.ceiling.nonlinear import start_policies

    with pytest.raises(ValueError, match="extra: no policy file"):
        start_policies(scene_of("gusts"), extra=[tmp_path / "nope.zip"])
    with pytest.raises(SystemExit):
        cm.main(["--tasks", "gusts-v1", "--start", str(tmp_path / "nope.zip")])
    assert "--start: only with --raise-to-starts" in capsys.readouterr().err


def test_gusts_v1s_ceiling_is_at_least_gusts_v0s_shipped_policy_on_v1():
    """Gusts-v1 is Gusts-v0 with error control and has no shipped policy of its own, so
    v0's shipped SAC applies to it; its ceiling was raised to that policy's episodes
    (``--raise-to-starts --start eelenv/data/sac_gusts.zip``), which beat the file as
    first computed on 15 of the 32 episodes, by up to 258 in return. Every episode of
    that policy on v1 is at most the shipped ceiling (the cross-CPU allowance of the
    nonlinear rungs)."""
    pytest.importorskip("stable_baselines3")
    from eelenv.baselines.rollout import as_policy
    from eelenv.policies import shipped_policy_path

    scene = scene_of("gusts-v1")
    recs = cm.load_ceilings(scene, DEFAULT_SEEDS, compute_missing=False)
    ceil = np.array([recs[s]["return"] for s in DEFAULT_SEEDS])
    ret = episode_metrics(as_policy(shipped_policy_path("gusts")), scene,
                          DEFAULT_SEEDS)["return"]
    assert (ret <= ceil + CROSS_CPU * np.abs(ceil)).all(), float(np.max(ret - ceil))
