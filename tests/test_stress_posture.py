"""Fast stress suite for the posture core: extreme and random inputs.

Every call either succeeds with finite, resolved arrays or fails with a status
and a message; nothing raises except bad input, nothing returns NaN.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eelenv.posture import passive, proprioceptive, stability


def _check(p):
    arrays = [p.theta, p.kappa, p.x, p.y]
    if p.success:
        assert all(np.all(np.isfinite(a)) for a in arrays)
        assert p.spectral.tail <= 1e-10
        assert math.isfinite(p.effective_length) and 0 <= p.effective_length <= 1 + 1e-12
        assert p.head_angle == p.theta[-1]
    else:
        assert p.status == "failed" and p.message
        assert not p.message.startswith("converged")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(drag=st.floats(0, 1e4), buoyancy=st.floats(-100, 100))
def test_passive_random_loads(drag, buoyancy):
    _check(passive(drag, buoyancy))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(drag=st.floats(0, 400), buoyancy=st.floats(-20, 20))
def test_proprioceptive_random_loads(drag, buoyancy):
    _check(proprioceptive(drag, buoyancy))


@pytest.mark.parametrize("drag,buoyancy", [(1e4, 100.0), (1e4, -100.0), (0.0, -100.0),
                                           (1e-12, 0.0), (5e3, 0.0)])
def test_extreme_corners(drag, buoyancy):
    p = passive(drag, buoyancy)
    _check(p)
    if p.success:
        sp = stability(p, count=4)
        assert np.all(np.isfinite(sp.eigenvalues))


@settings(max_examples=30, deadline=None)
@given(bad=st.sampled_from([-1e-9, math.nan, math.inf, -math.inf, None, "3", 1j]))
def test_bad_drag_is_a_value_error(bad):
    with pytest.raises(ValueError, match="drag"):
        passive(bad)
