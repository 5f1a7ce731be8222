"""Exposed-length trade-off (docs/model.md §2.2) and the unit conversion."""

import math

import numpy as np
import pytest

from eelenv.posture import proprioceptive
from eelenv.posture.exposure import exposure_tradeoff, local_slopes
from eelenv.units import PHYSICAL, Physical


def test_units_round_trip_and_spec_ranges():
    d = PHYSICAL.drag(0.5, 0.2)
    assert PHYSICAL.length_for_drag(d, 0.2) == pytest.approx(0.5)
    assert PHYSICAL.speed_for_drag(d, 0.5) == pytest.approx(0.2)
    # docs/model.md §1: Λ_B ≈ 2 … 45 for l = 0.24 … 0.68 m.
    assert PHYSICAL.buoyancy(0.24) == pytest.approx(2.0, abs=0.1)
    assert PHYSICAL.buoyancy(0.68) == pytest.approx(45.0, abs=0.5)
    with pytest.raises(ValueError, match="speed"):
        PHYSICAL.drag(0.5, -1.0)
    with pytest.raises(ValueError, match="radius"):
        Physical(radius=0.0)


def test_tradeoff_power_law_is_minus_two_thirds_once_the_ceiling_binds():
    v = np.geomspace(0.03, 0.3, 9)
    r = exposure_tradeoff(v, total_length=1.0)
    assert r.success, r.message
    assert not r.ceiling_binds[0] and r.ceiling_binds[-1]
    assert np.all(r.longest[~r.ceiling_binds] == 1.0)
    slope, window = r.power_law("longest")
    # Drag-only: the ceiling fixes Λ̄_D*, and Λ̄_D ∝ v² l³ gives l ∝ v^(−2/3).
    assert slope == pytest.approx(-2 / 3, abs=1e-6)
    assert r.power_law("highest")[0] == pytest.approx(-2 / 3, abs=1e-5)
    s = local_slopes(v, r.longest)
    assert s[-1] == pytest.approx(-2 / 3, abs=1e-6)


def test_tradeoff_optimum_satisfies_the_ceiling_exactly():
    r = exposure_tradeoff([0.2], total_length=1.0, gain=1.0)
    lmax = r.longest[0]
    drag = PHYSICAL.drag(lmax, 0.2) / 2.0
    p = proprioceptive(drag)
    assert p.drag * p.effective_length == pytest.approx(25.0, rel=1e-8)
    # Head-height optimum lies within the admissible lengths and beats the neighbours.
    lh = r.highest[0]
    assert 0 < lh <= lmax + 1e-12

    def height(length):
        return length * proprioceptive(PHYSICAL.drag(length, 0.2) / 2.0).head_height

    assert height(lh) >= max(height(0.98 * lh), height(min(lmax, 1.02 * lh))) - 1e-9
    assert r.head_height[0] == pytest.approx(height(lh), rel=1e-9)


def test_buoyancy_changes_the_tradeoff():
    v = [0.1, 0.2]
    a = exposure_tradeoff(v, total_length=0.6)
    b = exposure_tradeoff(v, total_length=0.6, buoyancy=True)
    assert b.success and not np.allclose(a.longest, b.longest)


@pytest.mark.parametrize("kw,name", [
    (dict(speeds=[-0.1]), "speeds"), (dict(speeds=[0.0]), "speeds"),
    (dict(speeds=[0.1], total_length=0.0), "total_length"),
    (dict(speeds=[0.1], drag_ceiling=math.nan), "drag_ceiling"),
    (dict(speeds=[0.1], gain=-1), "gain"), (dict(speeds=[0.1], samples=2), "samples"),
])
def test_bad_input(kw, name):
    with pytest.raises(ValueError, match=name):
        exposure_tradeoff(**kw)
