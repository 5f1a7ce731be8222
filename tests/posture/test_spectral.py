"""Chebyshev operators against exact calculus."""

import numpy as np
import pytest

from eelenv.posture import spectral


@pytest.mark.parametrize("n", [8, 17, 64])
def test_integration_exact_for_polynomials(n):
    s = spectral.nodes(n)
    rng = np.random.default_rng(n)
    c = rng.standard_normal(n + 1)  # degree n polynomial
    f = np.polynomial.polynomial.polyval(s, c)
    F = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyint(c))
    Q = spectral.integration_matrix(n)
    R = spectral.tail_integration_matrix(n)
    assert np.allclose(Q @ f, F - F[0], atol=1e-12, rtol=0)
    assert np.allclose(R @ f, F[-1] - F, atol=1e-12, rtol=0)
    assert spectral.quadrature_weights(n) @ f == pytest.approx(F[-1] - F[0], abs=1e-12)


def test_spectral_convergence_of_integration_and_interpolation():
    errs = []
    for n in (4, 8, 16):
        if n < spectral.MIN_RESOLUTION:
            continue
        s = spectral.nodes(n)
        f = np.exp(2 * s)
        err_q = np.abs(spectral.integration_matrix(n) @ f - (np.exp(2 * s) - 1) / 2).max()
        t = np.linspace(0, 1, 37)
        err_i = np.abs(spectral.interpolate(f, t) - np.exp(2 * t)).max()
        errs.append(max(err_q, err_i))
    assert errs[0] > 1e-9  # coarse grid really is coarse
    assert errs[-1] < 1e-13  # spectral: error collapses under refinement


def test_nodes_ordered_base_to_head_with_ends():
    s = spectral.nodes(12)
    assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.diff(s) > 0)
    assert np.allclose(s + s[::-1], 1.0, atol=0)


def test_differentiation_and_tail():
    n = 32
    s = spectral.nodes(n)
    D = spectral.differentiation_matrix(n)
    assert np.allclose(D @ np.sin(3 * s), 3 * np.cos(3 * s), atol=1e-11)
    assert spectral.coefficient_tail(np.sin(3 * s)) < 1e-14
    assert spectral.coefficient_tail(np.abs(s - 0.5)) > 1e-4  # kink: unresolved


@pytest.mark.parametrize("bad", [-4, 0, 7, 3.5, "16", True, 10**6])
def test_bad_resolution_named(bad):
    with pytest.raises(ValueError, match="^n "):
        spectral.check_resolution(bad, "n")
