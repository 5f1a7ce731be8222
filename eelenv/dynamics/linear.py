"""Exact zero-order-hold propagator of the linearised relaxation (docs/model.md §3, §4).

About a base posture (θ₀, M₀) with an active moment perturbation δM and a drag
perturbation δΛ_D, the linearised relaxation reads::

    ∂_t δθ = −(δθ' + δM)'' − q δθ + f,      q = Λ_B sin θ₀ + Λ_D sin 2θ₀,
    δθ(0) = 0,   (δθ' + δM)(1) = 0,   (δθ' + δM)'(1) = 0,
    f = ∂F/∂Λ_D(θ₀) δΛ_D = −sin²θ₀ δΛ_D.

The substitution φ = δθ + ∫₀^σ δM (so φ' is the total moment perturbation) gives
the homogeneous conditions of the operator of :mod:`eelenv.posture.model`::

    ∂_t φ = −φ''' − q φ + q ∫₀^σ δM + f,

so with the nodal generator (L, B) of ``LinearisedSystem.nodal_generator`` and
``Q = spectral.integration_matrix(n)``::

    ∂_t φ[1:] = L φ[1:] + B (q ∘ (Q δM) + f).

δM and δΛ_D are held over a step (zero-order hold), so the exact step is one
matrix exponential of an augmented matrix, computed once per scene. The state
is the observable δθ on the nodes σ_1 … σ_n (δθ(0) = 0). δθ is continuous at a
step boundary where δM jumps, so φ jumps by Q(δM_new − δM_old); the propagator
below works in δθ and accounts for this exactly::

    δθ₊ = E δθ + [E Q₁ + Γ B (q ∘ Q) − Q₁] δM + Γ B c_f d,

with E = e^{L Δt}, Γ = ∫₀^{Δt} e^{L s} ds, Q₁ = Q[1:, :], c_f = −Λ_D sin²θ₀ and
d = δΛ_D / Λ_D. L is stiff (eigenvalues ~ −mode³, spectral radius ~1e9 at n = 32);
the exponential is exact for any step, an explicit scheme would need Δt ~ 1e-9.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral
from ..posture.model import Load, linearised_system

__all__ = ["LinearPropagator", "augmented_exponential", "expm_stiff", "flush_tiny",
           "linear_propagator"]

Array = NDArray[np.float64]

#: Entries of a propagator below this (relative to its largest entry) are set to 0:
#: they are round-off of modes decayed by e^{-10⁶} and, in float32, subnormals
#: that slow a matrix product by an order of magnitude.
FLUSH_RELATIVE = 1e-30


def flush_tiny(a: Array, relative: float = FLUSH_RELATIVE) -> Array:
    """Copy of ``a`` with entries below ``relative·max|a|`` set to exactly zero."""
    a = np.array(a, dtype=float)
    scale = float(np.abs(a).max()) if a.size else 0.0
    a[np.abs(a) < relative * scale] = 0.0
    return a


#: Eigenvalues with Re(λΔt) below this are "stiff": e^{λΔt} < 3e-16 (zero in float64).
STIFF_CUT = -36.0


def expm_stiff(Z: Array, cut: float = STIFF_CUT) -> Array:
    """e^Z for a matrix whose spectrum splits into slow and very stiff parts.

    Plain scaling and squaring loses about 1e-10 here: ‖LΔt‖ ~ 1e6 needs ~22
    squarings of a non-normal matrix. Instead an ordered real Schur form
    Z = U T Uᵀ puts the slow eigenvalues (Re > ``cut``) first::

        T = [[T₁₁, T₁₂], [0, T₂₂]],   e^T = [[e^{T₁₁}, X], [0, e^{T₂₂}]],

    where e^{T₁₁} has a small norm, e^{T₂₂} is ~0 and X solves the well
    separated Sylvester equation T₁₁ X − X T₂₂ = e^{T₁₁} T₁₂ − T₁₂ e^{T₂₂}
    (from T e^T = e^T T). Agrees with a 45-digit ``mpmath.expm`` to ~2e-12.
    """
    from scipy.linalg import expm, schur, solve_sylvester

    T, U, k = schur(Z, output="real", sort=lambda re, im: re > cut)
    if k in (0, Z.shape[0]):
        return expm(Z)
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    F11, F22 = expm(T11), expm(T22)
    X = solve_sylvester(T11, -T22, F11 @ T12 - T12 @ F22)
    F = np.zeros_like(T)
    F[:k, :k], F[:k, k:], F[k:, k:] = F11, X, F22
    return U @ F @ U.T


def augmented_exponential(L: Array, blocks: list[Array], dt: float) -> list[Array]:
    """E = e^{LΔt} and Δt·φ_j(LΔt)·G for the j-th of ``blocks`` (j = 1, 2, …).

    For ``blocks = [G]`` this returns ``[E, ∫₀^Δt e^{Ls} ds G]`` (zero-order hold).
    For ``blocks = [G, G]`` the second is ``Δt φ₂(LΔt) G`` with
    φ₂(z) = (e^z − 1 − z)/z² (used by the exponential Runge–Kutta scheme).
    The block-triangular exponential is computed by :func:`expm_stiff`.
    """
    n = L.shape[0]
    m = blocks[0].shape[1]
    k = len(blocks)
    size = n + k * m
    Z = np.zeros((size, size))
    Z[:n, :n] = L * dt
    Z[:n, n:n + m] = blocks[0] * dt
    for j in range(1, k):
        # Chain of identities: the j-th block picks up φ_{j+1}.
        Z[n + (j - 1) * m:n + j * m, n + j * m:n + (j + 1) * m] = np.eye(m)
        if not np.array_equal(blocks[j], blocks[0]):
            raise ValueError("higher φ blocks must use the same input matrix")
    X = expm_stiff(Z)
    out = [X[:n, :n]]
    for j in range(k):
        out.append(X[:n, n + j * m:n + (j + 1) * m])
    return out


@dataclass(frozen=True)
class LinearPropagator:
    """One exact step δθ₊ = E δθ + G_M δM + g_f d (shapes in the attribute list).

    Attributes
    ----------
    n : int
        Resolution; the state is δθ on the n interior-and-tip nodes σ_1 … σ_n.
    dt : float
        Step Δt.
    E : ndarray, shape (n, n)
        e^{LΔt}.
    G_moment : ndarray, shape (n, n + 1)
        Response to a nodal moment perturbation δM (on all n + 1 nodes) held
        over the step.
    g_flow : ndarray, shape (n,)
        Response to d = δΛ_D/Λ_D held over the step.
    L : ndarray, shape (n, n)
        The generator (kept for analysis: its eigenvalues are the spectrum).
    """

    n: int
    dt: float
    E: Array
    G_moment: Array
    g_flow: Array
    L: Array

    def step(self, dtheta: Array, dmoment: Array, d: float | Array) -> Array:
        """Advance δθ (shape (n,) or (batch, n)) by one step."""
        return (dtheta @ self.E.T + np.asarray(dmoment) @ self.G_moment.T
                + np.multiply.outer(np.asarray(d), self.g_flow))


def linear_propagator(theta0: Array, load: Load, dt: float) -> LinearPropagator:
    """Build the exact ZOH propagator about θ₀ (given on ``spectral.nodes(n)``)."""
    theta0 = np.asarray(theta0, dtype=float)
    n = theta0.shape[0] - 1
    system = linearised_system(theta0, load, n)
    L, B = system.nodal_generator()
    Q = spectral.integration_matrix(n)
    c_flow = load.drag * np.asarray(Load.dforce_dparam(theta0, "drag"), dtype=float)
    # Inputs: columns for δM on the n + 1 nodes, then d.
    H = np.column_stack([system.q[:, None] * Q, c_flow])
    E, Gamma_BH = augmented_exponential(L, [B @ H], dt)
    Q1 = Q[1:, :]
    G_moment = E @ Q1 + Gamma_BH[:, :-1] - Q1
    return LinearPropagator(n=n, dt=float(dt), E=flush_tiny(E), G_moment=flush_tiny(G_moment),
                            g_flow=flush_tiny(Gamma_BH[:, -1]), L=L)
