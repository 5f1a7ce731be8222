"""Fast stress suite for optimal control: extreme α, loads and bounds.

Every solve either succeeds with finite arrays and a consistent cost split, or
fails with Ipopt's status and a message — never a NaN posture marked success.
"""

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from eelenv.posture.control import optimal  # noqa: E402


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


@pytest.mark.parametrize("drag,buoyancy", [(1e4, 0.0), (300.0, 100.0), (300.0, -100.0),
                                           (0.0, 0.0)])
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
