"""Passive and proprioceptive equilibria: analytic limits, two solvers, refinement."""

import math

import numpy as np
import pytest

from eelenv.posture import Posture, SolverError, passive, proprioceptive


def test_unloaded_filament_is_upright():
    p = passive(0.0)
    assert p.success
    assert np.allclose(p.theta, math.pi / 2, atol=1e-15)
    assert p.effective_length == pytest.approx(1.0, abs=1e-14)
    assert p.head_height == pytest.approx(1.0, abs=1e-14)
    assert p.drag_force == 0.0


@pytest.mark.parametrize("buoyancy", [-45.0, -3.0, 10.0, 45.0])
def test_upright_is_exact_without_drag(buoyancy):
    # F(π/2) = Λ_B cos(π/2) = 0: upright is a solution for any buoyancy.
    p = passive(0.0, buoyancy)
    assert p.success and np.abs(p.theta - math.pi / 2).max() < 1e-13


def test_small_drag_matches_linear_theory_with_cubic_error():
    # θ = π/2 + Λ_D((1 − σ)³ − 1)/6 + O(Λ_D³): sin²θ = 1 − O(Λ_D²).
    errs = []
    for drag in (0.02, 0.04):
        p = passive(drag)
        lin = math.pi / 2 + drag * ((1 - p.sigma) ** 3 - 1) / 6
        errs.append(np.abs(p.theta - lin).max())
    assert errs[0] < 1e-6
    assert errs[1] / errs[0] == pytest.approx(8.0, rel=0.02)


def test_proprioceptive_zero_load_is_a_quarter_circle_arc():
    p = proprioceptive(0.0)
    assert p.success
    assert np.allclose(p.theta, math.pi / 2 * (1 + p.sigma), atol=1e-14)
    assert p.head_x == pytest.approx(-2 / math.pi, abs=1e-14)
    assert p.head_angle == pytest.approx(math.pi, abs=1e-14)
    assert p.branch == "forward"


SPREAD = [(1.0, 0.0), (10.0, -10.0), (10.0, 45.0), (30.0, -45.0), (100.0, 0.0),
          (100.0, 45.0), (1000.0, 0.0), (1000.0, 45.0), (1e4, 0.0), (1e4, 10.0),
          (1e4, 45.0), (3.0, -5.0)]


@pytest.mark.parametrize("drag,buoyancy", SPREAD)
def test_spectral_and_solve_bvp_agree(drag, buoyancy):
    a = passive(drag, buoyancy)
    b = passive(drag, buoyancy, method="solve_bvp", tol=1e-10)
    assert a.success, a.message
    assert b.success, b.message
    e = b.at(a.sigma)
    for name in ("theta", "x", "y"):
        assert np.abs(getattr(e, name) - getattr(a, name)).max() < 1e-8, name
    kscale = max(1.0, np.abs(a.kappa).max())
    assert np.abs(e.kappa - a.kappa).max() / kscale < 1e-8
    assert a.effective_length == pytest.approx(b.effective_length, abs=1e-8)


@pytest.mark.parametrize("drag", [5.0, 20.0, 40.0])
def test_proprioceptive_solvers_agree(drag):
    a = proprioceptive(drag)
    b = proprioceptive(drag, method="solve_bvp", tol=1e-10)
    assert a.success and b.success
    assert np.abs(b.at(a.sigma).theta - a.theta).max() < 1e-8
    assert a.head_angle == pytest.approx(math.pi, abs=1e-12)


def test_spectral_convergence_under_refinement():
    ref = passive(300.0, n=256)
    errs = [np.abs(passive(300.0, n=n).at(ref.sigma).theta - ref.theta).max()
            for n in (12, 16, 24, 32)]
    assert errs[0] > 1e-6  # the coarse grid is visibly under-resolved
    assert errs[-1] < 1e-12
    assert all(e1 < e0 for e0, e1 in zip(errs, errs[1:]))
    # Spectral, not algebraic: each +8 nodes gains more than two decades.
    assert errs[0] / errs[2] > 1e4 and errs[1] / errs[3] > 1e5


def test_auto_resolution_meets_tolerance_at_large_drag():
    p = passive(1e4)
    assert p.success and p.spectral.tail < 1e-11
    assert p.spectral.n >= 48
    # Large-drag limit: nearly flat, effective length small.
    assert p.effective_length < 0.06 and 0 < p.head_angle < 0.01


def test_evaluation_between_nodes_is_spectrally_accurate():
    p = passive(100.0)
    fine = passive(100.0, n=128)
    s = np.linspace(0, 1, 101)
    a, b = p.at(s), fine.at(s)
    assert np.abs(a.theta - b.theta).max() < 1e-10
    assert np.abs(a.y - b.y).max() < 1e-10
    with pytest.raises(ValueError):
        p.at(1.5)


def test_derived_quantities_consistent():
    p = passive(50.0, 5.0)
    assert p.drag_force == pytest.approx(50.0 * p.effective_length)
    # y(1) = ∫ sin θ dσ and θ(1) from the interpolant at σ = 1 (not the arrays' ends).
    s = np.linspace(0.0, 1.0, 4001)
    assert p.head_height == pytest.approx(np.trapezoid(np.sin(p.at(s).theta), s), abs=1e-10)
    assert p.head_angle == pytest.approx(p.at(np.array([1.0])).theta[0], abs=1e-12)
    # x' = cos θ, y' = sin θ: the head is at distance ≤ 1 from the base.
    assert math.hypot(p.head_x, p.head_height) <= 1.0 + 1e-14
    assert p.solve_time > 0 and p.iterations > 0 and p.message


def test_inadmissible_solutions_are_flagged_not_hidden():
    # Heavy filament in a current: the connected solution loops below the seabed.
    p = passive(10.0, -45.0)
    assert p.success
    assert not p.admissible
    assert "seabed" in p.admissibility or "looped" in p.admissibility
    assert "NOT ADMISSIBLE" in p.summary()
    assert passive(10.0, 45.0).admissible


def test_non_convergence_is_reported_and_raisable():
    # Heavy filament at large drag: the load path from zero meets a fold.
    p = passive(300.0, -20.0)
    assert not p.success and p.status == "failed"
    assert "fold" in p.message
    with pytest.raises(SolverError) as info:
        passive(300.0, -20.0, raise_on_failure=True)
    assert isinstance(info.value.result, Posture)


def test_warm_start_from_a_posture_and_from_samples():
    p = passive(200.0)
    q = passive(210.0, guess=p)
    assert q.success and q.iterations <= 6
    r = passive(210.0, guess=np.asarray(q.at(np.linspace(0, 1, 50)).theta), n=q.spectral.n)
    assert r.success and np.abs(r.theta - q.theta).max() < 1e-10


@pytest.mark.parametrize("kwargs,name", [
    (dict(drag=-1.0), "drag"), (dict(drag=math.nan), "drag"), (dict(drag=math.inf), "drag"),
    (dict(drag=1.0, buoyancy=math.nan), "buoyancy"), (dict(drag="x"), "drag"),
    (dict(drag=1.0, n=4), "n"), (dict(drag=1.0, n=-32), "n"),
    (dict(drag=1.0, method="shooting"), "method"), (dict(drag=1.0, tol=0.0), "tol"),
])
def test_bad_input_names_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        passive(**kwargs)


def test_unknown_option_is_an_error():
    with pytest.raises(TypeError):
        passive(1.0, resolution=32)  # type: ignore[call-arg]


def test_proprioceptive_gain_fills_moment_without_changing_shape():
    a = proprioceptive(20.0)
    b = proprioceptive(20.0, gain=2.0)
    assert a.moment is None
    assert np.array_equal(a.theta, b.theta)
    assert np.allclose(b.moment, 2.0 * b.kappa)
    with pytest.raises(ValueError, match="gain"):
        proprioceptive(20.0, gain=-1.0)
