"""Fast stress suite for optimal control: extreme α, loads and bounds.

Every solve either succeeds with finite arrays and a consistent cost split, or
fails with Ipopt's status and a message — never a NaN posture marked success.
"""

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from eelenv.posture.control import MAX_DRAG, optimal, optimal_sweep  # noqa: E402


def _check(p):
    if p.success:
        for a in (p.theta, p.kappa, p.x, p.y, p.moment, p.control):
            assert np.all(np.isfinite(a))
        assert math.isfinite(p.cost)
        assert p.cost == pytest.approx(p.running_cost + p.terminal_cost, rel=1e-9, abs=1e-12)
    else:
        assert p.status and p.message


@pytest.mark.parametrize("alpha", [1e-2, 1.0, 1e3, 1e6])
def test_alpha_range(alpha):
    p = optimal(300.0, alpha=alpha, guess="reclining")
    _check(p)
    assert p.success, p.message
    if alpha >= 1e3:  # a stiff penalty all but imposes θ(1) = θ*
        assert abs(p.head_angle - math.pi) < 1e-1


@pytest.mark.parametrize("kw", [dict(curvature_bound=0.5), dict(moment_bound=1e-3)])
def test_tight_bounds_fail_with_a_status(kw):
    # Bent at most 0.5 rad per length, or (nearly) passive: θ(1) = π is out of reach.
    p = optimal(300.0, guess="reclining", **kw)
    _check(p)
    assert not p.success


@pytest.mark.parametrize("drag,buoyancy", [
    pytest.param(1e4, 0.0, marks=pytest.mark.slow),  # 400 warm landing steps, ~30 s
    (300.0, 100.0), (300.0, -100.0), (0.0, 0.0)])
def test_extreme_loads_report_their_outcome(drag, buoyancy):
    _check(optimal(drag, buoyancy, guess="forward"))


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
