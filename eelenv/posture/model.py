"""The model: the one definition of the physics (docs/model.md §2–3).

Every solver, the environment, the baselines and the benchmarks take the load, its
derivatives and the linearised operator from here; nothing else writes them down.

Shape equation (dimensionless, σ from base to head)::

    θ''' + M'' = F(θ; Λ),     F(θ; Λ) = Λ_B cos θ − Λ_D sin²θ            (E)

Overdamped relaxation::

    ∂_t θ = −[(κ + M)'' − F(θ; Λ)],   θ(0) = π/2, (κ + M)(1) = 0, (κ + M)'(1) = 0

Linearised about (θ₀, M₀) with M held fixed::

    ∂_t δθ = −δθ''' − q(σ) δθ,   q = −∂F/∂θ(θ₀) = Λ_B sin θ₀ + Λ_D sin 2θ₀

The functions accept a module ``xp`` with ``sin`` and ``cos`` so that the same
expression serves NumPy arrays and CasADi symbols (``xp=casadi``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..validation import check_finite
from . import spectral

Array = NDArray[np.float64]

__all__ = [
    "BASE_ANGLE",
    "Load",
    "LinearisedSystem",
    "holding_moment",
    "integral_operators",
    "linearised_system",
]

#: θ(0): the base is anchored upright in the burrow.
BASE_ANGLE = math.pi / 2


@dataclass(frozen=True, kw_only=True)
class Load:
    """Drag and buoyancy relative to bending stiffness.

    Parameters
    ----------
    drag : float
        Λ_D = l³ ρ C_D R v² / B_p ≥ 0 (about 0 … 411 for real eels).
    buoyancy : float
        Λ_B = l³ Δρ g π R² / B_p (negative: heavier than water).
    """

    drag: float = 0.0
    buoyancy: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "drag", check_finite(self.drag, "drag", nonnegative=True))
        object.__setattr__(self, "buoyancy", check_finite(self.buoyancy, "buoyancy"))

    # -- the load and its derivatives -------------------------------------------------
    def force(self, theta: Any, xp: ModuleType = np) -> Any:
        """F(θ) = Λ_B cos θ − Λ_D sin²θ."""
        s = xp.sin(theta)
        return self.buoyancy * xp.cos(theta) - self.drag * s * s

    def cos_coefficients(self) -> tuple[float, float, float]:
        """(c₀, c₁, c₂) with F(θ) = c₀ + c₁ cos θ + c₂ cos²θ (sin²θ = 1 − cos²θ).

        The same F with one transcendental instead of two, for the time steppers
        that evaluate it many times; a test holds it to :meth:`force`.
        """
        return (-self.drag, self.buoyancy, self.drag)

    def dforce(self, theta: Any, xp: ModuleType = np) -> Any:
        """∂F/∂θ = −Λ_B sin θ − Λ_D sin 2θ."""
        return -self.buoyancy * xp.sin(theta) - self.drag * xp.sin(2 * theta)

    def d2force(self, theta: Any, xp: ModuleType = np) -> Any:
        """∂²F/∂θ² = −Λ_B cos θ − 2 Λ_D cos 2θ."""
        return -self.buoyancy * xp.cos(theta) - 2 * self.drag * xp.cos(2 * theta)

    @staticmethod
    def dforce_dparam(theta: Any, name: str, xp: ModuleType = np) -> Any:
        """∂F/∂Λ for ``name`` in {"drag", "buoyancy"} (F is linear in both)."""
        if name == "drag":
            s = xp.sin(theta)
            return -s * s
        if name == "buoyancy":
            return xp.cos(theta)
        raise ValueError(f"name must be 'drag' or 'buoyancy', got {name!r}")

    def linear_coefficient(self, theta0: Any, xp: ModuleType = np) -> Any:
        """q(σ) = −∂F/∂θ(θ₀) = Λ_B sin θ₀ + Λ_D sin 2θ₀ of the linearised operator."""
        return -self.dforce(theta0, xp)

    def replace(self, **changes: float) -> Load:
        """A copy with some parameters changed (validated again)."""
        return Load(drag=changes.get("drag", self.drag),
                    buoyancy=changes.get("buoyancy", self.buoyancy))

    def scaled(self, factor: float) -> Load:
        """Both parameters times ``factor`` (e.g. B_p/(B_p + B_a) for proprioception)."""
        return Load(drag=self.drag * factor, buoyancy=self.buoyancy * factor)


def holding_moment(force: Array, kappa: Array) -> Array:
    """The moment M that holds a shape at rest, on the n + 1 Chebyshev nodes.

    At rest (κ + M)'' = F(θ) with a free tip, (κ + M)(1) = (κ + M)'(1) = 0, so
    κ + M = R R F and M = R R F(θ) − κ (R = ∫_σ¹, :func:`spectral.tail_integration_matrix`):
    0 for a passive filament, −κ(1) for the forward-facing proprioceptive shape. ``force``
    is F(θ) and ``kappa`` κ = θ' at ``spectral.nodes(n)``.
    """
    force = np.asarray(force, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    if force.ndim != 1 or force.shape != kappa.shape:
        raise ValueError(f"force and kappa must be 1-d of one length (the n + 1 nodes), got "
                         f"shapes {force.shape} and {kappa.shape}")
    R = spectral.tail_integration_matrix(force.shape[0] - 1)
    return R @ (R @ force) - kappa


# ----------------------------------------------------------------------------------
# Discretised operators (integral formulation, see spectral.py)
# ----------------------------------------------------------------------------------
@lru_cache(maxsize=64)
def integral_operators(n: int, tip: Literal["free", "angle"]) -> tuple[Array, Array]:
    """(A, A_κ) with θ − π/2 = A u and κ = A_κ u, for the unknown u = (w[, c]).

    w = θ''' on the n + 1 Chebyshev nodes; θ''(1) = 0 and θ(0) = π/2 are built in::

        θ'' = −R w,   θ' = c + R R w,   θ = π/2 + c σ + Q R R w.

    ``tip="free"``: c = θ'(1) = 0 and u = w, so A = Q R R is the inverse of −∂³
    with δθ(0) = δθ'(1) = δθ''(1) = 0 (the linearised operator's conditions).
    ``tip="angle"``: c is an extra unknown, fixed by a condition on θ(1).
    """
    Q = spectral.integration_matrix(n)
    R = spectral.tail_integration_matrix(n)
    RR = R @ R
    K = Q @ RR
    s = spectral.nodes(n)
    if tip == "free":
        A, Ak = K, RR
    elif tip == "angle":
        A = np.column_stack([K, s])
        Ak = np.column_stack([RR, np.ones(n + 1)])
    else:
        raise ValueError(f"tip must be 'free' or 'angle', got {tip!r}")
    A.setflags(write=False)
    Ak.setflags(write=False)
    return A, Ak


@dataclass(frozen=True)
class LinearisedSystem:
    """The linearised operator of docs/model.md §3 discretised at resolution n.

    With δθ = K v (v = δθ''' on the nodes; K = Q R R carries δθ(0) = 0,
    δθ'(1) = 0, δθ''(1) = 0), the relaxation ∂_t δθ = −δθ''' − q δθ reads::

        K ∂_t v = A v,        A = −I − diag(q) K.

    K is singular (rank n: δθ(0) = 0 in every column), which gives one infinite
    eigenvalue; all finite eigenvalues λ follow from the compact problem
    (A⁻¹ K) v = μ v with λ = 1/μ, whose large-|μ| end is the slow, resolved end.
    """

    n: int
    sigma: Array
    q: Array
    K: Array
    A: Array

    def nodal_generator(self) -> tuple[Array, Array]:
        """(L, B) with ∂_t δθ[1:] = L δθ[1:] + B f for a nodal forcing f.

        The forced problem is K ∂_t v = A v + f. Row 0 is algebraic (δθ(0) = 0
        in every column of K): v_0 = f_0. For a forcing held constant over a
        step (zero-order hold), eliminating v_0 leaves an ODE on the interior
        nodal values δθ[1:] = K[1:, 0] v_0 + K[1:, 1:] v[1:]::

            L = A₁₁ K₁₁⁻¹,   B = [A₁₀ − L K₁₀ | I]  (columns for f_0 and f[1:]).

        L has exactly the finite eigenvalues of :func:`stability`. Shapes:
        L (n, n), B (n, n + 1).
        """
        K11 = self.K[1:, 1:]
        A11 = self.A[1:, 1:]
        L = np.linalg.solve(K11.T, A11.T).T
        B = np.empty((self.n, self.n + 1))
        B[:, 0] = self.A[1:, 0] - L @ self.K[1:, 0]
        B[:, 1:] = np.eye(self.n)
        return np.asarray(L, dtype=np.float64), B


def linearised_system(theta0: Array, load: Load, n: int | None = None) -> LinearisedSystem:
    """Discretise the linearised operator about θ₀ given on the Chebyshev nodes.

    Parameters
    ----------
    theta0 : ndarray, shape (n + 1,)
        Base shape θ₀ at ``spectral.nodes(n)``.
    load : Load
        Λ_D and Λ_B of the base posture.
    """
    theta0 = np.asarray(theta0, dtype=float)
    if n is None:
        n = theta0.shape[0] - 1
    if theta0.shape != (n + 1,):
        raise ValueError(f"theta0 must have shape ({n + 1},), got {theta0.shape}")
    q = np.asarray(load.linear_coefficient(theta0), dtype=float)
    K = integral_operators(n, "free")[0]
    A = -np.eye(n + 1) - q[:, None] * K
    return LinearisedSystem(n=n, sigma=spectral.nodes(n), q=q, K=K, A=A)
