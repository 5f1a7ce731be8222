"""Fast stress suite for the posture core: extreme and random inputs.

Every call either succeeds with finite, resolved arrays or fails with a status
and a message; nothing raises except bad input, nothing returns NaN.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eelenv.posture import continuation, passive, proprioceptive, stability
from eelenv.posture.continuation import MAX_LOAD
from eelenv.posture.model import Load

S = np.linspace(0.0, 1.0, 4001)


def _tail(f):
    """∫_σ^1 f on the uniform grid S (trapezoid rule): independent of the solvers'
    spectral operators."""
    return np.r_[np.cumsum(((f[1:] + f[:-1]) / 2 * np.diff(S))[::-1])[::-1], 0.0]


def _check(p, drag, buoyancy):
    """A success solves (E): θ‴ = F(θ) = Λ_B cos θ − Λ_D sin²θ with θ″(1) = 0
    integrates twice to κ(σ) − κ(1) = ∫_σ^1 ∫_t^1 F, written here from the equation
    (trapezoid rule on 4001 points; 3.8e-6 of max|κ| measured at Λ_D = 1e4), and
    y(1) = ∫ sin θ, l*/l = ∫ sin²θ. A failure says so and why."""
    if p.success:
        assert all(np.all(np.isfinite(a)) for a in (p.theta, p.kappa, p.x, p.y))
        assert p.spectral.tail <= 1e-10
        smp = p.at(S)
        assert smp.theta[0] == pytest.approx(math.pi / 2, abs=1e-12)
        F = buoyancy * np.cos(smp.theta) - drag * np.sin(smp.theta) ** 2
        k = smp.kappa
        assert np.abs(k - k[-1] - _tail(_tail(F))).max() <= 1e-5 * max(np.abs(k).max(), 1.0)
        assert p.head_height == pytest.approx(_tail(np.sin(smp.theta))[0],
                                              abs=1e-7 * max(abs(k[-1]), 1.0))
        assert p.effective_length == pytest.approx(_tail(np.sin(smp.theta) ** 2)[0], abs=1e-6)
    else:
        assert p.status == "failed" and p.message
        assert not p.message.startswith("converged")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(drag=st.floats(0, 1e4), buoyancy=st.floats(-100, 100))
def test_passive_random_loads(drag, buoyancy):
    p = passive(drag, buoyancy)
    _check(p, drag, buoyancy)
    # A light or neutral filament always solves; a heavy one (Λ_B < 0) may stall in
    # the homotopy at a fold (9 of 21 sampled loads with Λ_B < 0) and must say so.
    assert p.success or buoyancy < 0, p.message
    if p.success:
        assert abs(p.at(1.0).kappa) < 1e-8  # free head: no moment


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(drag=st.floats(0, 400), buoyancy=st.floats(-20, 20))
def test_proprioceptive_random_loads(drag, buoyancy):
    p = proprioceptive(drag, buoyancy)
    _check(p, drag, buoyancy)
    if p.success:
        assert p.head_angle == pytest.approx(math.pi, abs=1e-12)  # the held tip angle


@pytest.mark.parametrize("drag,buoyancy", [(1e4, 100.0), (1e4, -100.0), (0.0, -100.0),
                                           (1e-12, 0.0), (5e3, 0.0)])
def test_extreme_corners(drag, buoyancy):
    p = passive(drag, buoyancy)
    _check(p, drag, buoyancy)
    assert p.success or buoyancy < 0, p.message
    if p.success:
        sp = stability(p, count=4)
        assert np.all(np.isfinite(sp.eigenvalues))


@settings(max_examples=30, deadline=None)
@given(bad=st.sampled_from([-1e-9, math.nan, math.inf, -math.inf, None, "3", 1j]))
def test_bad_drag_is_a_value_error(bad):
    with pytest.raises(ValueError, match="drag"):
        passive(bad)


# ----------------------------------------------------------------------------------
# Bad input is named, and an unresolved solution is never a success (issue 15)
# ----------------------------------------------------------------------------------
def test_unresolved_solution_is_not_reported_as_a_success():
    # θ(1) = 1000 rad winds the body ~160 times: Newton converged at the nodes
    # (n = 384) while the equation residual between them was ~45.
    p = proprioceptive(40.0, tip_angle=1000.0)
    _check(p, 40.0, 0.0)
    assert not p.success and "between" in p.message


def test_a_wound_but_resolved_solution_still_succeeds():
    # θ(1) = 10 rad is resolved: the spectral solution agrees with solve_bvp.
    p = proprioceptive(40.0, tip_angle=10.0)
    q = proprioceptive(40.0, tip_angle=10.0, method="solve_bvp", tol=1e-8)
    assert p.success and q.success
    s = np.linspace(0.0, 1.0, 101)
    assert np.abs(p.at(s).theta - q.at(s).theta).max() < 1e-10  # 3.6e-12 measured


@pytest.mark.parametrize(("kw", "name"), [
    ({"max_step": -5.0}, "max_step"),
    ({"step": 0.0}, "step"),
    ({"step": -10.0}, "step"),
    ({"step": "5"}, "step"),
    ({"min_step": 2.0, "max_step": 1.0}, "min_step"),
    ({"scale": 0.0, "method": "arclength"}, "scale"),
    ({"stop": 1e12}, "stop"),
    ({"tol": 1e-300}, "tol"),
])
def test_bad_continuation_arguments_are_named(kw, name):
    kw = {"stop": 100.0, **kw}
    stop = kw.pop("stop")
    with pytest.raises(ValueError, match=rf"^{name} "):
        continuation("passive", "drag", stop, **kw)


def test_continuation_reaches_its_documented_load_bound_without_folds():
    b = continuation("passive", "drag", MAX_LOAD)
    assert b.success and b.folds == [] and b.values[-1] == MAX_LOAD, b.message
    ref = passive(MAX_LOAD)
    assert np.abs(b[-1].at(ref.sigma).theta - ref.theta).max() < 1e-8


@pytest.mark.parametrize(("call", "name"), [
    (lambda: proprioceptive(40.0, tip_angle="pi"), "tip_angle"),
    (lambda: passive(10.0, guess="abc"), "guess"),
    (lambda: passive(10.0, guess=[1.0, math.nan]), "guess"),
    (lambda: stability(passive(50.0), count=2.5), "count"),
    (lambda: stability(passive(50.0), rtol="1e-9"), "rtol"),
])
def test_bad_arguments_name_themselves(call, name):
    with pytest.raises(ValueError, match=rf"^{name} "):
        call()


@pytest.mark.parametrize("args, kwargs, name", [
    ((None,), {}, "load"), ((100.0,), {}, "load"),
    ((Load(drag=1.0),), {"method": "solve_bvp", "bvp_nodes": 0}, "bvp_nodes"),
    ((Load(drag=1.0),), {"method": "solve_bvp", "bvp_nodes": 1}, "bvp_nodes"),
    ((Load(drag=1.0),), {"method": "solve_bvp", "bvp_nodes": 10**7}, "bvp_nodes"),
    ((Load(drag=1.0),), {"bvp_nodes": 2.5}, "bvp_nodes"),
    ((Load(drag=1.0),), {"gain": -1.0}, "gain"),
])
def test_equilibrium_names_a_bad_argument(args, kwargs, name):
    """equilibrium() (exported) checked nothing of these: None or a float load were
    AttributeErrors, bvp_nodes 0/1 an IndexError, 10**7 hung, a negative gain (which
    proprioceptive() refuses) was accepted."""
    from eelenv.posture.equilibrium import equilibrium

    with pytest.raises(ValueError, match=name):
        equilibrium(*args, **kwargs)


def test_the_smallest_bvp_mesh_still_solves():
    from eelenv.posture.equilibrium import MIN_BVP_NODES, equilibrium

    p = equilibrium(Load(drag=10.0), method="solve_bvp", bvp_nodes=MIN_BVP_NODES)
    q = equilibrium(Load(drag=10.0))
    assert p.success and abs(p.head_angle - q.head_angle) < 1e-6
