"""Linearised operator: analytic spectrum, refinement, dissipation, exact shifts."""


import numpy as np
import pytest

from eelenv.posture import passive, proprioceptive, spectral, stability
from eelenv.posture.model import Load
from eelenv.posture.stability import raw_spectrum, spectrum_of


def _char_det(lam: complex) -> complex:
    """det of the BCs φ(0)=0, φ'(1)=0, φ''(1)=0 on φ = Σ c_k e^{r_k σ}, r³ = −λ."""
    r0 = complex(-lam) ** (1 / 3)
    rs = [r0 * np.exp(2j * np.pi * k / 3) for k in range(3)]
    M = np.array([[1, 1, 1], [r * np.exp(r) for r in rs], [r * r * np.exp(r) for r in rs]])
    return complex(np.linalg.det(M))


def _refine_root(lam: complex) -> complex:
    """Secant iteration on the characteristic determinant (independent of the grid)."""
    z0, z1 = lam, lam * (1 + 1e-7) + 1e-7
    f0, f1 = _char_det(z0), _char_det(z1)
    for _ in range(60):
        if f1 == f0:
            break
        z2 = z1 - f1 * (z1 - z0) / (f1 - f0)
        z0, f0, z1, f1 = z1, f1, z2, _char_det(z2)
        if abs(z1 - z0) <= 1e-15 * abs(z1):
            break
    return z1


def test_unloaded_spectrum_matches_characteristic_determinant():
    sp = stability(passive(0.0))
    assert sp.success and sp.eigenvalues.size >= 5
    for lam in sp.eigenvalues[:5]:
        exact = _refine_root(complex(lam))
        assert abs(_char_det(exact)) < 1e-6 * abs(_char_det(1.3 * exact))  # a true root
        assert abs(lam - exact) / abs(exact) < 1e-8
    # Known leading value (from the determinant, 15 digits).
    assert sp.eigenvalues[0].real == pytest.approx(_refine_root(-6.33).real, rel=1e-10)


def test_eigenvalues_converge_under_refinement():
    p = passive(300.0)
    load = Load(drag=300.0)
    lam = {n: raw_spectrum(p.at(spectral.nodes(n)).theta, load, n, False)[0][:5]
           for n in (12, 16, 32, 64)}
    err = {n: (np.abs(lam[n] - lam[64]) / np.abs(lam[64])).max() for n in (12, 16, 32)}
    assert err[12] > 1e-6  # coarse grids are visibly off ...
    assert err[32] < 1e-8  # ... and converge fast
    assert err[32] < err[16] < err[12]
    # The confirmed spectrum agrees with the fine grid.
    sp = spectrum_of(lambda s: p.at(s).theta, load, count=5)
    assert np.allclose(sp.eigenvalues[:5], lam[64], rtol=1e-9)


def test_unloaded_filament_is_dissipative():
    sp = stability(passive(0.0), count=10)
    assert np.all(sp.eigenvalues.real < 0)
    assert sp.stable


@pytest.mark.parametrize("buoyancy", [-10.0, -3.0, 4.0, 30.0])
def test_constant_coefficient_shifts_spectrum_exactly(buoyancy):
    # Upright with Λ_D = 0: q = Λ_B sin(π/2) = Λ_B is constant, so λ = λ₀ − Λ_B.
    base = stability(passive(0.0)).eigenvalues[:6]
    sp = stability(passive(0.0, buoyancy)).eigenvalues[:6]
    assert np.allclose(sp, base - buoyancy, rtol=1e-9, atol=1e-9)
    # Heavy enough, the upright filament is unstable (self-weight buckling).
    assert (sp[0].real > 0) == (buoyancy < base[0].real)


def test_energy_identity_holds_for_each_mode():
    # Re λ ∫|φ|² = −|φ'(0)|²/2 − ∫ q |φ|²  (integrate by parts with the BCs).
    p = passive(300.0)
    sp = stability(p)
    n = sp.n
    s = spectral.nodes(n)
    w = spectral.quadrature_weights(n)
    D = spectral.differentiation_matrix(n)
    # q written from the equation (docs/model.md §3), not Load.linear_coefficient.
    q = 300.0 * np.sin(2 * p.at(s).theta)
    for k in range(4):
        phi = sp.modes[:, k]
        lhs = sp.eigenvalues[k].real * (w @ np.abs(phi) ** 2)
        rhs = -abs((D @ phi)[0]) ** 2 / 2 - w @ (q * np.abs(phi) ** 2)
        assert lhs == pytest.approx(rhs, rel=1e-7)


def test_modes_satisfy_boundary_conditions():
    sp = stability(passive(100.0))
    D = spectral.differentiation_matrix(sp.n)
    for k in range(3):
        phi = sp.modes[:, k]
        assert abs(phi[0]) < 1e-12
        assert abs((D @ phi)[-1]) < 1e-8 * np.abs(D @ phi).max()


def test_proprioceptive_posture_spectrum_is_reported_as_computed():
    # With M held fixed the forward-facing posture at Λ̄_D = 30 has a growing mode.
    sp = stability(proprioceptive(30.0))
    assert sp.success and not sp.stable and sp.abscissa > 0


def test_failed_posture_is_rejected():
    with pytest.raises(ValueError, match="did not converge"):
        stability(passive(300.0, -20.0))
    with pytest.raises(ValueError, match="posture"):
        stability("upright")  # type: ignore[arg-type]
