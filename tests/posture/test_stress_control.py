"""Fast stress suite for optimal control: extreme α, loads and bounds.

Each case has a known outcome: a success whose cost, recomputed from its fields,
matches (and, where the answer is known in closed form, equals it), or a failure
with Ipopt's status and a message — never a NaN posture marked success.
"""

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from eelenv.posture.control import MAX_DRAG, optimal, optimal_sweep  # noqa: E402


def _check(p, eps=0.01, alpha=math.inf, target=math.pi):
    """A success has finite fields and a cost recomputed here from them: the running
    cost ∫(M² + ε u²) dσ by the trapezoid rule on the output grid (1.8e-5 relative
    measured), the terminal cost α (θ(1) − θ*)², and y(1) = ∫ sin θ dσ. A failure
    carries Ipopt's status and a message."""
    if p.success:
        for a in (p.theta, p.kappa, p.x, p.y, p.moment, p.control):
            assert np.all(np.isfinite(a))
        running = np.trapezoid(p.moment ** 2 + eps * p.control ** 2, p.sigma)
        assert p.running_cost == pytest.approx(running, rel=5e-5, abs=1e-9)
        terminal = 0.0 if math.isinf(alpha) else alpha * (p.head_angle - target) ** 2
        assert p.terminal_cost == pytest.approx(terminal, rel=1e-9, abs=1e-12)
        assert p.head_height == pytest.approx(np.trapezoid(np.sin(p.theta), p.sigma),
                                              abs=5e-5)  # 1.8e-5 measured
    else:
        assert p.status and p.message


@pytest.mark.parametrize("alpha", [1e-2, 1.0])
def test_alpha_range(alpha):
    p = optimal(300.0, alpha=alpha, guess="reclining")
    _check(p, alpha=alpha)
    assert p.success, p.message


def test_soft_angle_converges_to_the_hard_constraint_as_one_over_alpha():
    """Penalty asymptotics: with λ = dJ/dθ* of the hard problem, the soft optimum
    misses by Δ = θ(1) − θ* ≈ λ/(2α), and J_∞ − J_α ≈ α Δ² (= λ²/(4α)). Measured at
    α = 1e3 / 1e6: Δ = 3.49e-2 / 3.49e-5, αΔ = 34.907 / 34.856, and
    (J_∞ − J_α)/(αΔ²) − 1 = 6e-4 / 8e-6."""
    hard = optimal(300.0, guess="reclining")
    _check(hard)
    assert hard.success and hard.head_angle == pytest.approx(math.pi, abs=1e-9)
    miss = {}
    for alpha in (1e3, 1e6):
        p = optimal(300.0, alpha=alpha, guess="reclining")
        _check(p, alpha=alpha)
        assert p.success, p.message
        d = p.head_angle - math.pi
        miss[alpha] = alpha * d
        assert hard.cost - p.cost == pytest.approx(alpha * d * d, rel=2e-3 if alpha < 1e6
                                                   else 1e-4)
    assert 0 < miss[1e6] * 1e-6 < 4e-5
    assert miss[1e3] == pytest.approx(miss[1e6], rel=3e-3)


@pytest.mark.parametrize("kw", [dict(curvature_bound=0.5), dict(moment_bound=1e-3)])
def test_tight_bounds_fail_with_a_status(kw):
    # Bent at most 0.5 rad per length, or (nearly) passive: θ(1) = π is out of reach.
    p = optimal(300.0, guess="reclining", **kw)
    _check(p)
    assert not p.success and p.status


@pytest.mark.parametrize("drag,buoyancy", [(300.0, 100.0), (300.0, -100.0)])
def test_extreme_loads_report_their_outcome(drag, buoyancy):
    p = optimal(drag, buoyancy, guess="forward")
    _check(p)
    assert p.success, p.message
    assert p.head_angle == pytest.approx(math.pi, abs=1e-9)


@pytest.mark.slow
def test_the_largest_named_guess_drag_reports_its_outcome():
    """Λ_D = MAX_DRAG = 1e4 (400 warm landing steps): on this mesh Ipopt stops at its
    iteration limit there (measured), and must say so; a success must hold θ(1) = π."""
    p = optimal(1e4, 0.0, guess="forward")
    _check(p)
    if p.success:
        assert p.head_angle == pytest.approx(math.pi, abs=1e-9)
    else:
        assert p.status and "Ipopt" in p.message


def test_buoyancy_lifts_the_head():
    # Same drag and held head angle: the buoyant body (Λ_B = 100) stands higher than
    # the neutral one, the heavy one (Λ_B = −100) lower (0.370 / 0.225 / −0.196).
    y = [optimal(300.0, b, guess="forward").head_height for b in (-100.0, 0.0, 100.0)]
    assert y[0] < 0 < y[1] < y[2]


def test_unloaded_optimum_is_the_constant_moment():
    """Λ = 0: no load means κ + M = 0, so θ(1) − π/2 = −∫M; the least ∫(M² + εM''²)
    holding θ(1) = π is M = −π/2 (u = 0): cost π²/4, θ = π/2 + πσ/2, y(1) = 2/π."""
    p = optimal(0.0, 0.0, guess="forward")
    _check(p)
    assert p.success, p.message
    assert p.cost == pytest.approx(math.pi ** 2 / 4, rel=1e-9)
    assert np.abs(p.moment + math.pi / 2).max() < 1e-10  # 3.3e-12 measured
    assert np.abs(p.theta - (math.pi / 2 + math.pi * p.sigma / 2)).max() < 1e-10
    assert p.head_height == pytest.approx(2 / math.pi, rel=1e-9)


def test_nearly_zero_control_bound_is_still_feasible():
    # |M''| ≤ 1e-3 leaves M linear, whose two coefficients can still meet θ(1) = π:
    # feasible, and dearer than the paper's 𝒰 = 600.
    # Only local optima are found: compare with the cheaper of the paper's branches.
    p = optimal(300.0, guess="reclining", control_bound=1e-3)
    best = min(optimal(300.0, guess=g).cost for g in ("forward", "reclining"))
    _check(p)
    assert p.success and p.cost >= best - 1e-9
    # The bound holds at the collocation points (the decision variables); the
    # values at interval ends in p.control are extrapolated and may exceed it.
    assert np.abs(np.asarray(p.collocation.controls)).max() <= 1e-3 + 1e-7


# ----------------------------------------------------------------------------------
# Bad input is named (issue 15)
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("kw", "name"), [
    ({"drag": 1e12}, "drag"),  # once a MemoryError: the landing path's linspace
    ({"guess": np.zeros(10)}, "guess"),
    ({"terminal_weights": [1, 2], "head_x": 0.0}, "terminal_weights"),
    ({"ipopt_options": 5}, "ipopt_options"),
])
def test_bad_optimal_arguments_name_themselves(kw, name):
    kw = {"drag": 10.0, **kw}
    drag = kw.pop("drag")
    with pytest.raises(ValueError, match=rf"^{name} "):
        optimal(drag, **kw)


def test_named_guess_drag_bound_is_documented_and_inclusive():
    assert MAX_DRAG == 1e4 and "MAX_DRAG" in optimal.__doc__
    with pytest.raises(ValueError, match="MAX_DRAG"):
        optimal(MAX_DRAG * (1 + 1e-12), guess="reclining")


def test_sweep_values_must_be_numbers_not_a_string():
    # "300" was iterated as the values 3, 0, 0.
    with pytest.raises(ValueError, match=r"^values "):
        optimal_sweep("drag", "300")
    with pytest.raises(ValueError, match=r"^values\[1\] "):
        optimal_sweep("drag", [10.0, "x"])


def test_a_head_target_beyond_the_body_is_refused_before_ipopt():
    # |(x*, y*)| = √(0.8² + 0.7²) = 1.063 > 1: no body of length 1 reaches it; each
    # coordinate alone (0.8, 0.7) would be within reach.
    p = optimal(10.0, head_x=0.8, head_y=0.7)
    assert not p.success and p.status == "Infeasible_Bounds"
    assert "Ipopt not run" in p.message and "1.063" in p.message
