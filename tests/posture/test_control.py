"""Tests of the direct-collocation optimal-control solver (docs/model.md §2.3–2.4)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("casadi")

from eelenv.posture import stability  # noqa: E402
from eelenv.posture.control import Mesh, collocation_tables, optimal, optimal_sweep  # noqa: E402
from eelenv.posture.model import Load  # noqa: E402
from eelenv.posture.result import Posture, SolverError  # noqa: E402

INF = math.inf
UNBOUNDED = dict(curvature_bound=INF, moment_bound=INF, control_bound=INF)


@pytest.fixture(scope="module")
def branches() -> dict[str, Posture]:
    """Both branches at Λ_D = 300 with the paper settings (𝒦 = 28, 𝒰 = 600, 100 × 3)."""
    return {g: optimal(300.0, guess=g) for g in ("forward", "reclining")}


# ----------------------------------------------------------------------------------
# Both branches at the paper's scene
# ----------------------------------------------------------------------------------
def test_both_branches_at_paper_settings(branches: dict[str, Posture]) -> None:
    fwd, rec = branches["forward"], branches["reclining"]
    for p in (fwd, rec):
        assert p.success, p.message
        assert p.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        assert p.kind == "optimal"
        assert np.isfinite(p.cost) and p.cost > 0
        assert p.head_angle == pytest.approx(math.pi, abs=1e-9)  # α = ∞: hard θ(1) = θ*
        assert p.residual < 1e-8
        assert "one control value per collocation point" in p.method
        assert p.params["drag"] == 300.0 and p.params["intervals"] == 100
    assert fwd.head_x < 0 and fwd.branch == "forward"
    assert rec.head_x > 0 and rec.branch == "reclining"
    assert abs(fwd.cost - rec.cost) > 1.0  # two distinct local optima
    cheaper = "forward" if fwd.cost < rec.cost else "reclining"
    print(f"\nΛ_D = 300: forward J = {fwd.cost:.6f} x(1) = {fwd.head_x:.6f}; "
          f"reclining J = {rec.cost:.6f} x(1) = {rec.head_x:.6f}; cheaper: {cheaper}")


def test_forward_guess_is_the_upward_continuation_branch(
        branches: dict[str, Posture]) -> None:
    """docs/model.md §2.3: the forward branch is what an upward sweep in Λ_D from small
    values follows; an independent sweep (steps of 20 from Λ_D = 0) ends on it."""
    ps = optimal_sweep("drag", np.arange(0.0, 301.0, 20.0), guess="forward")
    assert all(p.success and p.branch == "forward" for p in ps)
    assert ps[-1].cost == pytest.approx(branches["forward"].cost, rel=1e-8)


def test_reclining_guess_below_the_paper_drag() -> None:
    p = optimal(150.0, guess="reclining")
    assert p.success and p.branch == "reclining", p.stats.guess


def test_reclining_guess_with_a_soft_head_angle() -> None:
    """At α = 10 the reclining guess is the hard-angle optimum continued in α (Fig. 3d's
    α sweep), not where a cold solve lands (the forward branch with casadi 3.8.1, a
    reclining-signed optimum of cost 70 with 3.8.2): the same posture as a separate
    α sweep from the hard-angle optimum, cheaper than it, its head angle released."""
    p = optimal(300.0, alpha=10.0, guess="reclining")
    assert p.success and p.branch == "reclining", p.stats.guess
    assert "θ(1) = θ* held, then warm steps down in α" in p.stats.guess
    hard = optimal(300.0, guess="reclining")
    assert p.cost < hard.cost and p.terminal_cost > 0
    swept = optimal_sweep("alpha", [3e3, 300.0, 30.0, 10.0], drag=300.0, guess=hard)
    assert swept.success and swept[-1].branch == "reclining"
    assert p.cost == pytest.approx(swept[-1].cost, rel=1e-6)


def test_paper_bounds_hold(branches: dict[str, Posture]) -> None:
    for p in branches.values():
        assert np.max(np.abs(p.kappa)) <= 28.0 + 1e-8
        assert np.max(np.abs(p.control)) <= 600.0 + 1e-6
        # Free tip: κ(1) = −M(1).
        assert p.kappa[-1] == pytest.approx(-p.moment[-1], abs=1e-8)
        assert p.x[0] == 0.0 and p.y[0] == 0.0 and p.theta[0] == pytest.approx(math.pi / 2)


def test_result_layout_quadrature_and_interpolant(branches: dict[str, Posture]) -> None:
    p = branches["reclining"]
    m = 100 * 4 + 1
    assert p.sigma.shape == p.theta.shape == p.moment.shape == p.control.shape == (m,)
    assert p.sigma[0] == 0.0 and p.sigma[-1] == 1.0 and np.all(np.diff(p.sigma) > 0)
    w = p.quadrature
    assert w.shape == (m,) and w.sum() == pytest.approx(1.0, abs=1e-13)
    # weights @ f ≈ ∫ f: the running cost from the reported arrays.
    assert w @ (p.moment ** 2 + 0.01 * p.control ** 2) == pytest.approx(p.running_cost,
                                                                        rel=1e-12)
    # α = ∞ (θ(1) = θ* is a constraint): no terminal cost, and θ(1) is θ* itself.
    assert p.terminal_cost == 0.0 and p.cost == pytest.approx(p.running_cost, rel=1e-14)
    assert p.theta[-1] == pytest.approx(math.pi, abs=1e-9)
    # at() reproduces the nodes and is a polynomial (not linear) interpolant:
    smp = p.at(p.sigma)
    np.testing.assert_allclose(smp.theta, p.theta, atol=1e-9)
    np.testing.assert_allclose(smp.moment, p.moment, atol=1e-8)
    fine = optimal(300.0, guess=p, intervals=200)
    s = np.linspace(0.0, 1.0, 777)
    assert np.max(np.abs(p.at(s).theta - fine.at(s).theta)) < 1e-6
    assert np.max(np.abs(p.at(s).x - fine.at(s).x)) < 1e-6


def test_stability_accepts_optimal_postures(branches: dict[str, Posture]) -> None:
    for name, p in branches.items():
        sp = stability(p, count=4)
        assert sp.success, sp.message
        print(f"\n{name}: leading eigenvalue {sp.leading:.6g} "
              f"({'stable' if sp.stable else 'unstable'})")


def test_warm_start_reuses_structure_and_duals(branches: dict[str, Posture]) -> None:
    p = branches["reclining"]
    q = optimal(301.0, guess=optimal(300.5, guess=p))
    assert q.success and q.stats.warm_start and q.stats.cache_hit
    assert q.stats.build_time == 0.0  # nothing compiled: same structure, new p
    assert q.iterations <= 6  # 3 measured; the cold landing at Λ_D = 301 takes 13
    assert q.branch == "reclining"
    assert q.cost > p.cost  # more drag, more effort (same branch)


def test_warm_steps_on_a_finer_mesh() -> None:
    """Regression: warm steps on ≥ 200 intervals once failed inside MUMPS."""
    p = optimal(300.0, guess="reclining", intervals=200)
    assert p.success and p.branch == "reclining"
    assert "presolved" in p.stats.guess  # landed on the paper mesh first
    q = optimal(302.0, guess=p, intervals=200)
    assert q.success and q.stats.warm_start and q.iterations <= 6, q.message  # 4 measured
    assert q.branch == "reclining"


# ----------------------------------------------------------------------------------
# Mesh convergence
# ----------------------------------------------------------------------------------
def test_cost_converges_under_refinement() -> None:
    """J and θ converge at the collocation orders (J superconvergent, θ ~ h^(d+1))."""
    ref = optimal(300.0, guess="reclining", intervals=320)
    assert ref.success and ref.branch == "reclining"
    s = np.linspace(0.0, 1.0, 1001)
    Ns = np.array([10, 20, 40])
    eJ, eth = [], []
    for N in Ns:
        p = optimal(300.0, guess=ref, intervals=int(N))
        assert p.success and p.branch == "reclining"
        eJ.append(abs(p.cost - ref.cost) / ref.cost)
        eth.append(np.max(np.abs(p.at(s).theta - ref.at(s).theta)))
    order_J = -np.polyfit(np.log(Ns), np.log(eJ), 1)[0]
    order_th = -np.polyfit(np.log(Ns), np.log(eth), 1)[0]
    print(f"\nobserved orders (degree 3): J {order_J:.2f}, θ {order_th:.2f}; "
          f"errors J {eJ}, θ {eth}")
    assert order_J > 5.0  # 2d = 6 expected
    assert order_th > 3.5  # d + 1 = 4 expected
    assert eJ[-1] < 1e-6


# ----------------------------------------------------------------------------------
# Known answer: zero load
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("alpha", [INF, 3.0])
def test_zero_load_has_the_analytic_optimum(alpha: float) -> None:
    """Λ = 0: the dynamics are linear, the tip conditions force M = −κ, and J is
    ∫M² + ε(M'')² with ∫M = −(θ(1) − π/2): a constant moment is optimal.

    θ(1) − π/2 = Δ gives J = Δ² + α(Δ − π/2)², so Δ = (π/2)·α/(1 + α)
    (Δ = π/2 when α = ∞) and J = (π/2)² α/(1 + α); M ≡ −Δ, θ = π/2 + Δσ,
    x(1) = −(1 − cos Δ)/Δ, y(1) = sin Δ/Δ."""
    p = optimal(0.0, alpha=alpha, **UNBOUNDED)
    assert p.success
    frac = 1.0 if math.isinf(alpha) else alpha / (1 + alpha)
    delta = math.pi / 2 * frac
    assert p.cost == pytest.approx((math.pi / 2) ** 2 * frac, rel=1e-10)
    np.testing.assert_allclose(p.moment, -delta, atol=1e-8)
    np.testing.assert_allclose(p.theta, math.pi / 2 + delta * p.sigma, atol=1e-8)
    assert p.head_x == pytest.approx(-(1 - math.cos(delta)) / delta, abs=1e-9)
    assert p.head_height == pytest.approx(math.sin(delta) / delta, abs=1e-9)


# ----------------------------------------------------------------------------------
# Other problem variants
# ----------------------------------------------------------------------------------
def test_finite_alpha_terminal_cost() -> None:
    p = optimal(20.0, alpha=5.0, **UNBOUNDED)
    assert p.success
    assert p.terminal_cost == pytest.approx(5.0 * (p.head_angle - math.pi) ** 2, rel=1e-12)
    hard = optimal(20.0, **UNBOUNDED)
    assert p.cost < hard.cost  # relaxing the hard constraint can only lower J
    assert p.head_angle < math.pi


def test_hard_and_soft_head_position() -> None:
    hard = optimal(10.0, head_x=0.0, head_y=0.5, target_angle=math.pi)
    assert hard.success, hard.message
    assert hard.head_x == pytest.approx(0.0, abs=1e-9)
    assert hard.head_height == pytest.approx(0.5, abs=1e-9)
    soft = optimal(10.0, head_x=0.0, head_y=0.5, terminal_weights={"x": 1e4, "y": 1e4})
    assert soft.success
    assert abs(soft.head_x) < 0.05 and abs(soft.head_height - 0.5) < 0.05
    assert soft.terminal_cost > 0


@pytest.mark.parametrize("running_cost", ["moment", "work"])
def test_other_running_costs(running_cost: str) -> None:
    p = optimal(20.0, running_cost=running_cost)
    assert p.success, p.message
    w = p.quadrature
    jr = p.moment ** 2 if running_cost == "moment" else p.moment * p.kappa
    assert w @ jr == pytest.approx(p.running_cost, rel=1e-10, abs=1e-12)


def test_general_load_matches_builtin() -> None:
    class Tilted:
        """Same load as Load(drag=20, buoyancy=3), as a foreign object."""

        def force(self, theta, xp):  # noqa: ANN001
            return 3.0 * xp.cos(theta) - 20.0 * xp.sin(theta) ** 2

    a = optimal(20.0, 3.0, load=Tilted())
    b = optimal(20.0, 3.0)
    c = optimal(0.0, load=Load(drag=20.0, buoyancy=3.0))
    assert a.success and b.success and c.success
    assert a.cost == pytest.approx(b.cost, rel=1e-9)
    assert c.cost == pytest.approx(b.cost, rel=1e-12)


def test_degree_five_and_collocation_tables() -> None:
    tau, C, D, w = collocation_tables(5)
    assert w.sum() == pytest.approx(1.0)
    # The derivative of a constant is 0 and of σ is 1 at each collocation point.
    np.testing.assert_allclose(C.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(tau @ C, 1.0, atol=1e-12)
    assert D.sum() == pytest.approx(1.0)
    p = optimal(20.0, degree=5, intervals=20, **UNBOUNDED)
    q = optimal(20.0, degree=3, intervals=100, **UNBOUNDED)
    assert p.success and p.cost == pytest.approx(q.cost, rel=1e-9)
    mesh = Mesh(20, 5)
    assert p.sigma.shape == (mesh.size,)


# ----------------------------------------------------------------------------------
# Sweeps
# ----------------------------------------------------------------------------------
def test_sweep_in_drag_is_warm_and_labelled() -> None:
    ps = optimal_sweep("drag", [280.0, 290.0, 300.0], guess="forward")
    assert [p.success for p in ps] == [True] * 3
    assert [p.branch for p in ps] == ["forward"] * 3
    assert [p.stats.warm_start for p in ps[1:]] == [True, True]
    assert "warm steps" in ps[0].stats.guess  # the forward landing path
    assert ps.success and not ps.jumps  # no label change along the sweep
    assert [p.drag for p in ps] == [280.0, 290.0, 300.0]
    costs = [p.cost for p in ps]
    assert costs == sorted(costs)


def test_sweep_that_must_stay_on_a_branch(branches: dict[str, Posture]) -> None:
    """The quasi-static expert's table: warm steps that must keep the base's label."""
    b = optimal_sweep("drag", [290.0, 280.0], guess=branches["reclining"], branch="reclining")
    assert b.success and b.labels == ["reclining"] * 2 and list(b.values) == [290.0, 280.0]
    assert all(p.stats.warm_start for p in b)
    # From the forward posture every solve stays forward: the first is rejected and the
    # walk stops there, saying where.
    b = optimal_sweep("drag", [295.0, 290.0], guess=branches["forward"], branch="reclining")
    assert not b.success and len(b) == 1 and b.labels == ["forward"]
    assert b.notes[0]["accepted"] is False and "295" in b.message
    with pytest.raises(ValueError, match="^branch "):
        optimal_sweep("drag", [1.0], branch="sideways")


def test_typed_results_are_frozen_and_carry_the_warm_start(
        branches: dict[str, Posture]) -> None:
    p = branches["reclining"]
    assert p.stats.guess == "reclining: question-mark shape" and not p.stats.warm_start
    assert p.stats.ipopt["return_status"] == p.status
    assert p.collocation.state_names[2] == "theta"
    np.testing.assert_array_equal(p.collocation.states[:, 2], p.theta)
    with pytest.raises(AttributeError):
        p.stats.guess = "edited"  # type: ignore[misc]
    assert p.extra == {}  # nothing left untyped


def test_sweep_other_parameter_and_validation() -> None:
    ps = optimal_sweep("alpha", [1e3, 1e2], drag=20.0, guess="forward", **UNBOUNDED)
    assert all(p.success for p in ps) and ps[1].cost < ps[0].cost
    with pytest.raises(ValueError, match="parameter"):
        optimal_sweep("speed", [1.0], drag=1.0)
    with pytest.raises(ValueError, match="drag"):
        optimal_sweep("alpha", [1.0])


# ----------------------------------------------------------------------------------
# Failures and bad input
# ----------------------------------------------------------------------------------
def test_infeasible_bounds_fail_cleanly() -> None:
    p = optimal(300.0, curvature_bound=0.5)
    assert not p.success
    assert "infeasible" in p.message.lower()
    with pytest.raises(SolverError):
        optimal(300.0, curvature_bound=0.5, raise_on_failure=True)


def test_ipopt_failure_is_never_success() -> None:
    p = optimal(300.0, guess="reclining", ipopt_options={"max_iter": 2})
    assert not p.success
    assert p.status == "Maximum_Iterations_Exceeded"
    assert "Maximum_Iterations_Exceeded" in p.message
    with pytest.raises(SolverError) as err:
        optimal(300.0, guess="reclining", ipopt_options={"max_iter": 2},
                raise_on_failure=True)
    r = err.value.result
    assert not r.success and r.status == "Maximum_Iterations_Exceeded"


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"curvature_bound": -1.0}, "curvature_bound"),
    ({"moment_bound": -1.0}, "moment_bound"),
    ({"control_bound": -0.1}, "control_bound"),
    ({"degree": 0}, "degree"),
    ({"degree": 10}, "degree"),
    ({"intervals": 1}, "intervals"),
    ({"intervals": 10.5}, "intervals"),
    ({"drag": math.nan}, "drag"),
    ({"drag": math.inf}, "drag"),
    ({"drag": -1.0}, "drag"),
    ({"running_cost": "fuel"}, "running_cost"),
    ({"guess": "sideways"}, "guess"),
    ({"alpha": -1.0}, "alpha"),
    ({"eps": math.nan}, "eps"),
    ({"terminal_weights": {"z": 1.0}, "head_x": 0.0}, "terminal_weights"),
    ({"terminal_weights": {"x": 1.0}}, "head_x"),
])
def test_bad_arguments_raise_value_error(kwargs: dict, name: str) -> None:
    kw = {"drag": 10.0, **kwargs}
    drag = kw.pop("drag")
    with pytest.raises(ValueError, match=name):
        optimal(drag, **kw)


def test_import_eelenv_does_not_import_casadi() -> None:
    code = ("import sys, eelenv, eelenv.posture.control, eelenv.posture.pontryagin; "
            "assert 'casadi' not in sys.modules, 'casadi imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
