"""Exponential integrator of the full (nonlinear) relaxation (SPEC §3).

The full relaxation ∂_t θ = −[(κ + M)'' − F(θ; Λ)] with θ = θ₀ + δθ,
M = M₀ + δM and Λ_D(t) = Λ_D (1 + d(t)), written about the base equilibrium
(−(κ₀ + M₀)'' + F(θ₀; Λ) = 0) and in φ = δθ + ∫₀^σ δM as in
:mod:`eelenv.dynamics.linear`, is exactly::

    ∂_t φ[1:] = L φ[1:] + B h(φ),
    h = q ∘ (Q δM) + F(θ₀ + δθ; Λ(t)) − F(θ₀; Λ) + q δθ,      δθ = φ − Q δM,

where L, B, q are those of the linearised operator (:mod:`eelenv.posture.model`)
and h − q∘QδM is the nonlinear remainder (second order in δθ, plus the flow
forcing). The stiff linear part is integrated exactly, the remainder by the
second-order exponential Runge–Kutta scheme ETD2RK (Cox & Matthews 2002)::

    a    = e^{Lh} φ + h φ₁(Lh) B h(φ),
    φ₊   = a + h φ₂(Lh) B (h(a) − h(φ)),

with φ₁(z) = (e^z − 1)/z, φ₂(z) = (e^z − 1 − z)/z², on ``substeps`` equal
sub-steps per step. The third-order operator never limits the step; only the
remainder's Jacobian |F'(θ) − F'(θ₀)| ≤ 2|Λ_B| + 4Λ_D(1 + d) does, which sets
the automatic number of sub-steps. With δM and d held over the step (as in the
linear mode), nonlinear and linear steps agree to second order in δθ, δM, d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral
from ..posture.model import Load, linearised_system
from .linear import augmented_exponential, flush_tiny

__all__ = ["NonlinearPropagator", "auto_substeps", "nonlinear_propagator"]

Array = NDArray[np.float64]

#: Largest h·max|F'(θ) − F'(θ₀)| per sub-step. ETD2RK treats the remainder
#: explicitly; with this bound a 2-rad kick at Λ_D = 300 is stable and within
#: 2e-4 of a 64-sub-step reference (tests/test_dynamics.py).
_STIFFNESS_PER_SUBSTEP = 6.0


def auto_substeps(load: Load, dt: float, flow_amplitude: float = 0.0) -> int:
    """Sub-steps per step so that h·(2|Λ_B| + 4Λ_D(1 + 3a)²) ≤ 6 (2 by default)."""
    lip = 2 * abs(load.buoyancy) + 4 * load.drag * (1 + 3 * flow_amplitude) ** 2
    return max(1, math.ceil(dt * lip / _STIFFNESS_PER_SUBSTEP))


@dataclass(frozen=True)
class NonlinearPropagator:
    """ETD2RK step of the full relaxation about a base posture.

    Attributes
    ----------
    n, dt, substeps : int, float, int
        Resolution, step and sub-steps per step.
    load : Load
        Λ_D and Λ_B of the base posture.
    theta0, q, force0 : ndarray, shape (n + 1,)
        θ₀, the linear coefficient q and F(θ₀; Λ).
    E : ndarray, shape (n, n)
        e^{Lh} for one sub-step h = dt/substeps.
    P1, P2 : ndarray, shape (n, n + 1)
        h φ₁(Lh) B and h φ₂(Lh) B.
    Q : ndarray, shape (n + 1, n + 1)
        Integration matrix (∫₀^σ).
    """

    n: int
    dt: float
    substeps: int
    load: Load
    theta0: Array
    q: Array
    force0: Array
    E: Array
    P1: Array
    P2: Array
    Q: Array

    def step(self, dtheta: Array, dmoment: Array, d: Array) -> Array:
        """Advance δθ on σ_1 … σ_n, shape (batch, n), by one step.

        ``dmoment`` has shape (batch, n + 1), ``d`` = δΛ_D/Λ_D shape (batch,).
        Internally φ is kept on all n + 1 nodes (φ(0) = 0: the matrices have a
        zero row and column 0), so δθ = φ − QδM needs no slicing.
        """
        dtheta = np.atleast_2d(dtheta)
        dmoment = np.atleast_2d(dmoment)
        d = np.atleast_1d(np.asarray(d, dtype=float))
        load, theta0, q, force0 = self.load, self.theta0, self.q, self.force0
        QdM = dmoment @ self.Q.T  # QdM[:, 0] = 0
        base = q * QdM - force0  # the parts of h that stay fixed over the step
        flow = (load.drag * d)[:, None]
        phi = np.zeros((dtheta.shape[0], self.n + 1))
        phi[:, 1:] = dtheta
        phi += QdM
        ET, P1T, P2T = self._ET, self._P1T, self._P2T

        def h(phi: Array) -> Array:
            dth = phi - QdM
            theta = theta0 + dth
            return (load.force(theta) + flow * Load.dforce_dparam(theta, "drag")
                    + q * dth + base)

        for _ in range(self.substeps):
            h0 = h(phi)
            a = phi @ ET + h0 @ P1T
            phi = a + (h(a) - h0) @ P2T
        return phi[:, 1:] - QdM[:, 1:]

    def _embedded(self, M: Array, square: bool) -> Array:
        out = np.zeros((self.n + 1, self.n + 1))
        if square:
            out[1:, 1:] = M
        else:
            out[1:, :] = M
        return np.ascontiguousarray(out.T)

    @cached_property
    def _ET(self) -> Array:
        return self._embedded(self.E, True)

    @cached_property
    def _P1T(self) -> Array:
        return self._embedded(self.P1, False)

    @cached_property
    def _P2T(self) -> Array:
        return self._embedded(self.P2, False)


def nonlinear_propagator(theta0: Array, load: Load, dt: float,
                         substeps: int) -> NonlinearPropagator:
    """Build the ETD2RK matrices about θ₀ (given on ``spectral.nodes(n)``)."""
    theta0 = np.asarray(theta0, dtype=float)
    n = theta0.shape[0] - 1
    system = linearised_system(theta0, load, n)
    L, B = system.nodal_generator()
    h = dt / substeps
    E, P1, P2 = augmented_exponential(L, [B, B], h)
    Q = np.array(spectral.integration_matrix(n))
    return NonlinearPropagator(
        n=n, dt=float(dt), substeps=int(substeps), load=load, theta0=theta0,
        q=np.asarray(system.q, dtype=float), force0=np.asarray(load.force(theta0), dtype=float),
        E=flush_tiny(E), P1=flush_tiny(P1), P2=flush_tiny(P2), Q=Q)
