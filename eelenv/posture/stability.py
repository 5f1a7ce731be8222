"""Linear stability of a posture (docs/model.md §3).

The linearised relaxation about (θ₀, M₀) with M held fixed is

    ∂_t δθ = L δθ = −δθ''' − q(σ) δθ,   q = Λ_B sin θ₀ + Λ_D sin 2θ₀,
    δθ(0) = 0,  δθ'(1) = 0,  δθ''(1) = 0,

(operator from :func:`eelenv.posture.model.linearised_system`). The posture is
linearly stable when every eigenvalue has negative real part. The unloaded
operator is dissipative: ∫δθ(−δθ''')dσ = −δθ'(0)²/2 ≤ 0.

Eigenvalues are computed from the compact problem (A⁻¹K) v = μ v, λ = 1/μ, on
Chebyshev grids of two resolutions; an eigenvalue is kept only when both grids
agree on it to ``rtol`` (spurious, unresolved modes move with the grid and are
rejected). The resolution doubles until ``count`` eigenvalues are confirmed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..validation import check_finite, check_int
from . import spectral
from .model import Load, linearised_system
from .result import Posture

__all__ = ["Spectrum", "raw_spectrum", "stability", "spectrum_of"]

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class Spectrum:
    """Converged eigenvalues of the linearised operator, most unstable first.

    Attributes
    ----------
    eigenvalues : ndarray of complex, shape (k,)
        Sorted by real part, descending (``eigenvalues[0]`` leads).
    modes : ndarray of complex, shape (n + 1, k)
        δθ of each mode on ``sigma`` (normalised to unit max modulus).
    sigma : ndarray, shape (n + 1,)
        Chebyshev nodes of the finer grid.
    errors : ndarray, shape (k,)
        |λ_n − λ_2n| / |λ| between the two grids for each kept eigenvalue.
    n : int
        Resolution of the finer grid.
    rejected : int
        Eigenvalues of the coarse grid not confirmed by the fine one.
    """

    eigenvalues: CArray
    modes: CArray
    sigma: Array
    errors: Array
    n: int
    rejected: int
    solve_time: float = 0.0
    success: bool = True
    message: str = ""
    raw_leading: complex = complex("nan")
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def abscissa(self) -> float:
        """Largest real part of the *confirmed* eigenvalues: < 0 means stable.

        When ``success`` is False the leading eigenvalue was not confirmed and may
        be missing here; ``raw_leading`` is the finest grid's leading eigenvalue,
        confirmed or not. Check ``success`` before trusting a verdict.
        """
        return float(self.eigenvalues[0].real) if self.eigenvalues.size else float("nan")

    @property
    def stable(self) -> bool:
        """abscissa < 0; also requires the unconfirmed raw leading eigenvalue < 0."""
        raw = self.raw_leading.real
        return bool(self.abscissa < 0 and not (raw == raw and raw >= 0))

    @property
    def leading(self) -> complex:
        return complex(self.eigenvalues[0])


def raw_spectrum(theta0: Array, load: Load, n: int,
                 want_modes: bool) -> tuple[CArray, CArray | None]:
    """The eigenvalues λ (largest real part first) about ``theta0`` on the ``n``-point
    Chebyshev grid and, with ``want_modes``, their modes δθ, at that one resolution:
    unconfirmed (:func:`spectrum_of` confirms them by doubling ``n``). The infinite
    eigenvalue of the singular mass matrix and round-off-sized ones are dropped."""
    sysm = linearised_system(theta0, load, n)
    G = np.linalg.solve(sysm.A, sysm.K)
    if want_modes:
        mu, V = np.linalg.eig(G)
    else:
        mu, V = np.linalg.eigvals(G), None
    # μ = 0 is the infinite eigenvalue of the singular K; drop it and the round-off
    # sized μ (|λ| beyond what the grid can represent, ~ n^6 here).
    keep = np.abs(mu) > 1e-14 * max(1.0, float(np.abs(mu).max()))
    lam = 1.0 / mu[keep]
    if V is not None:
        V = sysm.K @ V[:, keep]  # δθ = K v
    order = np.argsort(-lam.real, kind="stable")
    return lam[order], (V[:, order] if V is not None else None)


def spectrum_of(theta0_fn, load: Load, *, count: int = 8, rtol: float = 1e-9,
                n: int = 32, max_n: int = 512, modes: bool = True) -> Spectrum:
    """Spectrum about a base shape given as a callable σ ↦ θ₀(σ).

    The callable is sampled on each Chebyshev grid, so the base shape's own
    accuracy bounds what can be confirmed.
    """
    count = check_int(count, "count", lo=1, exact=True)
    rtol = check_finite(rtol, "rtol")
    if not rtol > 0:
        raise ValueError(f"rtol must be positive, got {rtol!r}")
    n = spectral.check_resolution(n, "n")
    t0 = time.perf_counter()
    lam_c, _ = raw_spectrum(theta0_fn(spectral.nodes(n)), load, n, False)
    while True:
        n2 = 2 * n
        lam_f, V = raw_spectrum(theta0_fn(spectral.nodes(n2)), load, n2, modes)
        # Match each coarse eigenvalue to its nearest fine one.
        if lam_c.size and lam_f.size:
            d = np.abs(lam_c[:, None] - lam_f[None, :])
            j = d.argmin(axis=1)
            err = d[np.arange(lam_c.size), j] / np.maximum(np.abs(lam_c), 1.0)
            ok = err <= rtol
        else:
            ok = np.zeros(0, bool)
            j = np.zeros(0, int)
            err = np.zeros(0)
        confirmed = int(ok.sum())
        # The leading eigenvalues are the ones that must be confirmed.
        lead_ok = ok[: min(count, ok.size)].all() if ok.size >= count else False
        if lead_ok or n2 >= max_n:
            idx = np.nonzero(ok)[0]
            sel = j[idx]
            lam = lam_f[sel]
            order = np.argsort(-lam.real, kind="stable")
            sel, idx = sel[order], idx[order]
            mod = None
            if V is not None:
                mod = V[:, sel]
                scale = np.abs(mod).max(axis=0)
                mod = mod / np.where(scale > 0, scale, 1.0)
            success = bool(lead_ok)
            msg = (f"{confirmed} eigenvalues confirmed between n={n} and n={n2}"
                   if success else
                   f"only {confirmed} eigenvalues confirmed to rtol={rtol:g} at n={n2}; "
                   "the leading ones did not converge")
            return Spectrum(
                eigenvalues=lam_f[sel], modes=(mod if mod is not None
                                            else np.zeros((n2 + 1, 0), dtype=complex)),
                sigma=spectral.nodes(n2), errors=err[idx], n=n2,
                rejected=int(lam_c.size - confirmed), solve_time=time.perf_counter() - t0,
                success=success, message=msg,
                raw_leading=complex(lam_f[0]) if lam_f.size else complex("nan"))
        n, lam_c = n2, lam_f


def stability(posture: Posture, *, count: int = 8, rtol: float = 1e-9, n: int = 32,
              max_n: int = 512, modes: bool = True) -> Spectrum:
    """Eigenvalues and modes of the linearised operator about ``posture``.

    Parameters
    ----------
    posture : Posture
        Base posture; its ``drag`` and ``buoyancy`` parameters define q(σ). The
        moment is held fixed (docs/model.md §3), so only θ₀ enters.
    count : int
        Number of leading eigenvalues that must agree between two grids.
    rtol : float
        Relative agreement required between the grids (n and 2n).
    n, max_n : int
        First and largest resolution tried.
    modes : bool
        Also return eigenvectors (δθ shapes).

    Returns
    -------
    Spectrum
        ``success`` is False when the leading ``count`` eigenvalues did not
        converge by ``max_n``; what was confirmed is still returned.
    """
    if not isinstance(posture, Posture):
        raise ValueError(f"posture must be a Posture, got {type(posture).__name__}")
    if not posture.success:
        raise ValueError(f"posture did not converge ({posture.message}); "
                         "its stability is meaningless")
    load = Load(drag=posture.drag, buoyancy=posture.buoyancy)
    return spectrum_of(lambda s: posture.at(s).theta, load, count=count, rtol=rtol,
                       n=n, max_n=max_n, modes=modes)
