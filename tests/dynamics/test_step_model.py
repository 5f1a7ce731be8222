"""The physics written once: the holding moment, the drag factor and the nonlinear step
model (eelenv.dynamics.step_model) against what each user computed before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eelenv.posture import spectral
from eelenv.posture.model import Load, holding_moment


def test_the_holding_moment_holds_the_shape_and_is_the_guesses_form():
    """M = R R F(θ) − κ satisfies (κ + M)'' = F with (κ + M)(1) = (κ + M)'(1) = 0, and
    equals the form the optimal-control guesses wrote, −κ(1) − ∫_σ¹ M' with
    M' = −κ' − ∫_σ¹ F, to rounding."""
    n = 40
    s = spectral.nodes(n)
    D = spectral.differentiation_matrix(n)
    R = spectral.tail_integration_matrix(n)
    th = math.pi / 2 - 1.1 * s + 0.7 * s**3
    ka = D @ th
    F = Load(drag=120.0, buoyancy=-3.0).force(th)
    M = holding_moment(F, ka)
    total = ka + M
    np.testing.assert_allclose(D @ (D @ total), F, rtol=0, atol=1e-7 * np.abs(F).max())
    assert abs(total[-1]) < 1e-12 and abs((D @ total)[-1]) < 1e-9 * np.abs(F).max()
    dm = -(D @ ka) - R @ F
    np.testing.assert_allclose(M, -ka[-1] - R @ dm, rtol=0, atol=1e-10 * np.abs(M).max())
    with pytest.raises(ValueError, match="force and kappa"):
        holding_moment(F, ka[:-1])
