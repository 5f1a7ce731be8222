"""The load F(θ; Λ) and its derivatives, each against the equation of docs/model.md §2
(F = Λ_B cos θ − Λ_D sin²θ written here) and central differences of it."""

import math

import numpy as np
import pytest

from eelenv.posture.model import Load

THETA = np.linspace(-0.5, 3.5, 41)
LOADS = [Load(drag=300.0), Load(drag=40.0, buoyancy=7.5), Load(drag=0.0, buoyancy=-3.0)]


def F(theta, drag, buoyancy):
    return buoyancy * np.cos(theta) - drag * np.sin(theta) ** 2


@pytest.mark.parametrize("load", LOADS, ids=str)
def test_force_and_its_theta_derivatives(load):
    Ld, Lb = load.drag, load.buoyancy
    np.testing.assert_allclose(load.force(THETA), F(THETA, Ld, Lb), rtol=1e-14, atol=1e-12)
    h = 1e-5
    d1 = (F(THETA + h, Ld, Lb) - F(THETA - h, Ld, Lb)) / (2 * h)
    d2 = (F(THETA + h, Ld, Lb) - 2 * F(THETA, Ld, Lb) + F(THETA - h, Ld, Lb)) / h ** 2
    scale = max(Ld, abs(Lb), 1.0)
    np.testing.assert_allclose(load.dforce(THETA), d1, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(load.d2force(THETA), d2, rtol=0, atol=1e-3 * scale)
    # q = −∂F/∂θ = Λ_B sin θ + Λ_D sin 2θ (docs/model.md §3).
    np.testing.assert_allclose(load.linear_coefficient(THETA),
                               Lb * np.sin(THETA) + Ld * np.sin(2 * THETA),
                               rtol=1e-14, atol=1e-12)
    # F = c₀ + c₁ cos θ + c₂ cos²θ.
    c0, c1, c2 = load.cos_coefficients()
    c = np.cos(THETA)
    np.testing.assert_allclose(c0 + c1 * c + c2 * c * c, F(THETA, Ld, Lb), rtol=0,
                               atol=1e-12 * scale)


def test_parameter_derivatives_are_the_coefficients_of_the_linear_load():
    # F is linear in Λ_D and Λ_B: ∂F/∂Λ_D = −sin²θ, ∂F/∂Λ_B = cos θ.
    np.testing.assert_allclose(Load.dforce_dparam(THETA, "drag"), -np.sin(THETA) ** 2,
                               rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(Load.dforce_dparam(THETA, "buoyancy"), np.cos(THETA),
                               rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="^name "):
        Load.dforce_dparam(THETA, "gravity")
    a, b = Load(drag=10.0, buoyancy=2.0), Load(drag=13.0, buoyancy=-1.0)
    want = a.force(THETA) + 3.0 * Load.dforce_dparam(THETA, "drag") \
        - 3.0 * Load.dforce_dparam(THETA, "buoyancy")
    np.testing.assert_allclose(b.force(THETA), want, rtol=0, atol=1e-12)


def test_scaled_and_replaced_loads():
    load = Load(drag=300.0, buoyancy=6.0)
    s = load.scaled(0.25)
    assert (s.drag, s.buoyancy) == (75.0, 1.5)
    r = load.replace(buoyancy=-2.0)
    assert (r.drag, r.buoyancy) == (300.0, -2.0)
    assert math.isclose(load.replace().drag, 300.0)
