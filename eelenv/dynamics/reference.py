"""An independent reference for the nonlinear mode: the full relaxation by plain
Chebyshev collocation with the boundary conditions as rows, integrated by Radau.

The env steps δθ in the integral variable φ = δθ + ∫δM with an exponential
integrator (:mod:`eelenv.dynamics.nonlinear`). This module shares none of that:
it collocates docs/model.md §3 directly,

    ∂_t θ = −θ‴ − M″ + F(θ; Λ_D(1 + d), Λ_B),
    θ(0) = π/2,   θ′(1) = −M(1),   θ″(1) = −M′(1),

with θ on its own (m + 1)-point Chebyshev–Lobatto grid and the differentiation
matrix D. The three boundary conditions are rows; the equation is imposed at the
m − 2 Chebyshev points of the first kind by resampling (rectangular collocation,
Driscoll & Hale 2016): plain row replacement at the Lobatto points gives this
third-order operator spurious eigenvalues with Re λ ~ +1e6 (m = 48), the
resampled form gives the unloaded spectrum (−6.3297, −161.10, −745.90, …). The
interior values are integrated with ``scipy.integrate.solve_ivp(method="Radau")``
at tight tolerances with the exact Jacobian, each env step with its action (δM)
and flow (d) held, as the env's zero-order hold does.

The base posture is made an exact rest state of *this* discretisation: the base
moment enters only through M₀″ := F(θ₀) − D³θ₀, M₀(1) := −(Dθ₀)(1) and
M₀′(1) := −(D²θ₀)(1), computed here from θ₀ interpolated to the grid (so a base
whose control has kinks, where a bound is active, is still at rest). The
actuators are written from their formula, δM = scale Σ aᵢ exp(−(σ − cᵢ)²/2w²).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral
from ..posture.model import Load

__all__ = ["CollocationReference"]

Array = NDArray[np.float64]


@dataclass
class CollocationReference:
    """Reference integrator for one scene's nonlinear dynamics.

    Parameters
    ----------
    theta0 : callable
        θ₀(σ) of the base posture (vectorised).
    load : Load
        Λ_D, Λ_B of the base.
    actuator_centres : ndarray (k,)
    actuator_width, actuator_scale : float
        δM(σ) = scale Σ aᵢ exp(−(σ − cᵢ)²/2w²).
    dt : float
        The env's step.
    m : int
        Resolution of this grid (independent of the env's n).
    rtol, atol : float
        Radau tolerances.
    """

    theta0: Callable[[Array], Array]
    load: Load
    actuator_centres: Array
    actuator_width: float
    actuator_scale: float
    dt: float
    m: int = 48
    rtol: float = 1e-10
    atol: float = 1e-12

    def __post_init__(self) -> None:
        m = self.m
        s = np.asarray(spectral.nodes(m))
        D = np.asarray(spectral.differentiation_matrix(m))
        D2 = D @ D
        D3 = D2 @ D
        th0 = np.asarray(self.theta0(s), dtype=float)
        self.sigma, self._D3, self._th0 = s, D3, th0
        self._Mpp0 = self.load.force(th0) - D3 @ th0   # M₀″ that makes θ₀ a rest state
        self._M1_0 = -(D @ th0)[-1]                    # M₀(1)
        self._Mp1_0 = -(D2 @ th0)[-1]                  # M₀′(1)
        # θ = c + T u: u the values at σ_1 … σ_{m−2}; θ(0) and the two tip values
        # from the boundary rows [D; D²](σ = 1) θ = tip data (c carries the data).
        tip = np.vstack([D[-1], D2[-1]])
        self._tip_end, self._tip_rest = tip[:, m - 1:], tip[:, :m - 1]
        T = np.zeros((m + 1, m - 2))
        T[1:m - 1] = np.eye(m - 2)
        T[m - 1:] = -np.linalg.solve(self._tip_end, self._tip_rest @ T[:m - 1])
        # The equation at the m − 2 first-kind points: P(θ_t − RHS) = 0, θ_t = T u_t.
        j = np.arange(m - 2)
        x = 0.5 * (1.0 - np.cos((2 * j + 1) * np.pi / (2 * (m - 2))))
        P = spectral.interpolation_matrix(m, x)
        self._T = T
        self._G = np.linalg.solve(P @ T, P)  # u_t = G · RHS(θ)
        self._GD3T = self._G @ D3 @ T
        z = (s[:, None] - np.asarray(self.actuator_centres)[None, :]) / self.actuator_width
        b = np.exp(-0.5 * z * z)
        w = self.actuator_width
        self._b = self.actuator_scale * b
        self._bp = self.actuator_scale * (-z / w) * b
        self._bpp = self.actuator_scale * (z * z - 1.0) / w**2 * b

    @classmethod
    def for_task(cls, task: object, m: int = 48, **kw: float) -> CollocationReference:
        """The reference for a :class:`~eelenv.dynamics.task.TaskDynamics`: its base
        posture (interpolated from the stored grid), load, actuators and Δt."""
        base, sc = task.base, task.scene  # type: ignore[attr-defined]
        mb = base.sigma.size - 1
        theta = np.asarray(base.theta)
        return cls(lambda q: spectral.interpolation_matrix(mb, q) @ theta, sc.load,
                   (np.arange(sc.actuators) + 0.5) / sc.actuators, sc.actuator_width,
                   sc.actuator_scale, sc.dt, m=m, **kw)

    def _offset(self, tip_data: Array) -> Array:
        """c: θ(0) = π/2, zero interior, tip values meeting the boundary rows."""
        c = np.zeros(self.m + 1)
        c[0] = np.pi / 2
        c[self.m - 1:] = np.linalg.solve(self._tip_end,
                                         tip_data - self._tip_rest @ c[:self.m - 1])
        return c

    def advance(self, dtheta: Array, action: Array, d: float) -> Array:
        """δθ on this grid after one env step from ``dtheta`` (shape (m + 1,)) with the
        action (shape (k,), clipped to [−1, 1]) and d = δΛ_D/Λ_D held."""
        from scipy.integrate import solve_ivp

        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        tip_data = np.array([-(self._M1_0 + float(self._b[-1] @ a)),
                             -(self._Mp1_0 + float(self._bp[-1] @ a))])
        c = self._offset(tip_data)
        Mpp = self._Mpp0 + self._bpp @ a
        load = Load(drag=self.load.drag * (1.0 + d), buoyancy=self.load.buoyancy)
        T, G, D3, GD3T = self._T, self._G, self._D3, self._GD3T

        def rhs(_t: float, u: Array) -> Array:
            th = c + T @ u
            return G @ (-(D3 @ th) - Mpp + load.force(th))

        def jac(_t: float, u: Array) -> Array:
            th = c + T @ u
            return -GD3T + (G * load.dforce(th)[None, :]) @ T

        u0 = (self._th0 + np.asarray(dtheta, dtype=float))[1:self.m - 1]
        sol = solve_ivp(rhs, (0.0, self.dt), u0, method="Radau", jac=jac,
                        rtol=self.rtol, atol=self.atol)
        if not sol.success:
            raise RuntimeError(f"reference integration failed: {sol.message}")
        return c + T @ sol.y[:, -1] - self._th0

    def replay(self, dtheta0: Array, actions: Array, ds: Array, n: int) -> Array:
        """δθ at the env's σ_1 … σ_n after each step of a recorded episode: the start
        ``dtheta0`` (env nodes), then every step's action (steps, k) and d (steps,)
        held over it. Returns shape (steps, n), to compare with the env's states."""
        y, out = self.from_env(dtheta0), []
        for a, d in zip(np.asarray(actions, dtype=float), np.asarray(ds, dtype=float)):
            y = self.advance(y, a, float(d))
            out.append(self.to_env(y, n))
        return np.array(out)

    # -- to and from the env's nodes -------------------------------------------------
    def from_env(self, x: Array) -> Array:
        """δθ given on the env's σ_1 … σ_n (δθ(0) = 0) onto this grid."""
        x = np.asarray(x, dtype=float)
        n = x.shape[0]
        return spectral.interpolation_matrix(n, self.sigma) @ np.concatenate([[0.0], x])

    def to_env(self, y: Array, n: int) -> Array:
        """δθ on this grid at the env's σ_1 … σ_n."""
        return (spectral.interpolation_matrix(self.m, spectral.nodes(n)) @ y)[1:]
