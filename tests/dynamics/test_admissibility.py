"""The crossing test's two box filters (a few rows, a batch) find the same crossings."""

from __future__ import annotations

import math

import numpy as np

from eelenv.dynamics.admissibility import BOX_SPLIT
from eelenv.dynamics.task import build_task
from eelenv.posture import spectral
from eelenv.tasks import scene_of


def test_single_rows_and_a_batch_give_the_same_crossings():
    """Wiggly shapes (as in tests/envs/test_switch_env.py, which checks the batch against
    a brute-force segment check): each row alone takes the few-rows filter, the whole
    set the batch filter; both must name the same crossing rows, both kinds present."""
    t = build_task(scene_of("switch"))
    adm = t.admissibility
    Qs, q0 = adm.position_rows
    rng = np.random.default_rng(7)
    s = t.sigma[1:]
    th = np.array([math.pi / 2 + sum(rng.normal() * rng.uniform(0.2, 2.5)
                                     * np.sin((m + 0.5) * math.pi * s) for m in range(6))
                   for _ in range(200)])
    ys = np.sin(th) @ Qs.T + q0
    assert len(th) >= BOX_SPLIT
    batch = adm.crosses(th, ys)
    alone = np.array([adm.crosses(th[i:i + 1], ys[i:i + 1])[0] for i in range(len(th))])
    assert 20 < batch.sum() < 180  # 161 of 200 cross
    np.testing.assert_array_equal(alone, batch)


def test_the_seabed_clearance_is_the_one_seabed_test_with_a_margin_as_a_parameter():
    """TaskDynamics.seabed_clearance: y(σᵢ) (margin 0) is what inadmissibility's seabed
    part reads (−min y where nothing crosses), a margin m subtracts m σᵢ (the Switch
    planner's constraint), and its CasADi instance gives the NumPy numbers."""
    import pytest

    ca = pytest.importorskip("casadi")
    from eelenv.dynamics.step_model import casadi_namespace

    t = build_task(scene_of("switch"))
    rng = np.random.default_rng(3)
    x = 0.05 * rng.standard_normal((5, t.n))  # near the base: no crossing
    y = t.seabed_clearance(x)
    Q = spectral.integration_matrix(t.n)  # y(σ) = ∫₀^σ sin θ, θ(0) = π/2
    th = np.concatenate([np.full((5, 1), math.pi / 2), x + t.theta0[1:]], axis=1)
    np.testing.assert_allclose(y, (np.sin(th) @ Q.T)[:, 1:], rtol=0, atol=1e-13)
    np.testing.assert_allclose(t.inadmissibility(x), -y.min(axis=1), rtol=1e-12, atol=1e-14)
    ym = t.seabed_clearance(x, 0.18)
    np.testing.assert_allclose(ym, y - 0.18 * t.sigma[1:], rtol=0, atol=1e-15)
    X = ca.SX.sym("X", t.n, 5)
    f = ca.Function("c", [X], [t.seabed_clearance(X, 0.18, casadi_namespace())])
    np.testing.assert_allclose(np.asarray(f(x.T)).T, ym, rtol=0, atol=1e-13)
