"""The env's nonlinear step, written once against an array namespace (docs/model.md §3).

One step of the full relaxation is ``substeps`` ETD2RK sub-steps (Cox & Matthews 2002)
of :mod:`eelenv.dynamics.nonlinear`'s formulation, in φ = δθ + ∫₀^σ δM with φ(0) = 0::

    h(φ) = q∘φ + g(θ) + k₀ + c₀ d,   g(θ) = cos θ (c₁ + c₂(1 + d) cos θ),   θ = φ + θ₀ − QδM,
    a    = e^{Lh} φ + h φ₁(Lh) B h(φ),
    φ₊   = a + h φ₂(Lh) B (h(a) − h(φ)),          δθ₊ = φ₊ − QδM,

with F(θ; Λ(t)) = c₀(1 + d) + c₁ cos θ + c₂(1 + d) cos²θ (:meth:`Load.cos_coefficients`),
k₀ = c₀ − F(θ₀; Λ) and E = e^{Lh}, P₁ = h φ₁(Lh) B, P₂ = h φ₂(Lh) B the propagator's
matrices (:class:`StepParts`). :func:`etd2rk` is that formula, once, for a namespace
``xp`` (as :mod:`eelenv.posture.model` takes one):

* :data:`NUMPY` — a batch as rows (N, ·); with ``tangent`` the same loop carries the
  forward tangents (the jvp), so :func:`step_sensitivities` gives x₊ and ∂x₊/∂(x, a);
* the CasADi namespace (:func:`casadi_step`, which imports CasADi when it is called)
  — SX column vectors: what the expert, the Switch planner and the reach solve plan with.

The NumPy instance is the definition that the fast forms are held to: the propagator's
folded matrix products (``NonlinearPropagator._advance_level``: the affine part of h
folded into two matrices, one product per stage) and the compiled kernel
(:mod:`eelenv.dynamics._kernels`, the same folded arithmetic column by column, which
numba cannot share as source). They agree to rounding (tests/dynamics/test_step_model.py,
test_kernels.py); the env steps with them, so :func:`step_sensitivities` returns the
env's own x₊ and this formula's tangents. In linear mode the step is the ZOH matrix
δθ₊ = E δθ + B a + f d (:func:`linear_parts`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .nonlinear import NonlinearPropagator
    from .task import TaskDynamics

__all__ = ["NUMPY", "StepParts", "casadi_namespace", "casadi_step", "etd2rk", "etd2rk_jvp",
           "linear_parts", "step_jacobians", "step_parts", "step_sensitivities"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class StepParts:
    """What one ETD2RK step needs (:func:`step_parts` reads them off a propagator).

    E (n, n), P1, P2 (n, n + 1): e^{Lh}, h φ₁(Lh) B, h φ₂(Lh) B of one sub-step; q,
    k0, theta0 (n + 1,): the linear coefficient, c₀ − F(θ₀; Λ) and θ₀; c0, c1, c2: F's
    cos-coefficients; substeps: sub-steps per step.
    """

    E: Array
    P1: Array
    P2: Array
    q: Array
    k0: Array
    theta0: Array
    c0: float
    c1: float
    c2: float
    substeps: int


def step_parts(p: NonlinearPropagator) -> StepParts:
    """The :class:`StepParts` of a propagator's step (its level-0 sub-steps)."""
    c0, c1, c2 = p.load.cos_coefficients()
    return StepParts(E=p.E, P1=p.P1, P2=p.P2, q=p.q, k0=c0 - p.force0, theta0=p.theta0,
                     c0=c0, c1=c1, c2=c2, substeps=p.substeps)


class _NumpyRows:
    """NumPy, a batch as rows (N, m), or stacked batches (…, N, m): every product is the
    one of its own (N, m) batch (``matmul`` by slices), so a stack of batches gives each
    batch's result bit for bit."""

    symbolic = False
    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)

    @staticmethod
    def const(v: Any) -> Any:
        return v

    @staticmethod
    def apply(M: Array, y: Array) -> Array:
        """M y for every row of ``y``."""
        return y @ M.T

    @staticmethod
    def inner(y: Array) -> Array:
        """The entries on σ_1 … σ_n (the burrow node σ_0 dropped)."""
        return y[..., 1:]

    @staticmethod
    def with_base(v: Array) -> Array:
        """``v`` on σ_1 … σ_n with 0 prepended at σ_0."""
        out = np.zeros((*v.shape[:-1], v.shape[-1] + 1))
        out[..., 1:] = v
        return out

    @staticmethod
    def per_node(v: Array, like: Array) -> Array:
        """A value per node ``v``, to add to every row of ``like``."""
        return v


#: The NumPy namespace of :func:`etd2rk` (a batch as rows).
NUMPY = _NumpyRows()


class _CasadiColumn:
    """CasADi SX, one column vector."""

    symbolic = True

    def __init__(self, ca: Any) -> None:
        self.ca = ca
        self.cos, self.sin = ca.cos, ca.sin

    def const(self, v: Any) -> Any:
        return self.ca.DM(v)

    def apply(self, M: Any, y: Any) -> Any:
        return self.ca.mtimes(M, y)

    @staticmethod
    def inner(y: Any) -> Any:
        return y[1:]

    def with_base(self, v: Any) -> Any:
        return self.ca.vertcat(0, v)

    def per_node(self, v: Any, like: Any) -> Any:
        return self.ca.repmat(self.ca.DM(v), 1, like.shape[1])


def casadi_namespace() -> Any:
    """The CasADi namespace of :func:`etd2rk` and
    :meth:`~eelenv.dynamics.task.TaskDynamics.seabed_clearance` (imports CasADi)."""
    import casadi as ca

    return _CasadiColumn(ca)


def etd2rk(x: Any, QdM: Any, d: Any, parts: StepParts, xp: Any = NUMPY,
           tangent: tuple[Array, Array] | None = None) -> Any:
    """δθ₊ after one step from δθ ``x`` with ∫₀^σ δM ``QdM`` and drag factor ``d`` held
    over it (the module docstring's formula).

    NumPy (:data:`NUMPY`): ``x`` (N, n), ``QdM`` (N, n + 1), ``d`` (N, 1), or stacks of
    such batches (…, N, ·), each stepped as its own batch. CasADi: column vectors and a
    scalar ``d``. ``tangent`` (NumPy only): (dx (N or 1, n, r), dQdM (N or 1, n + 1, r)),
    r directions of (x, QdM) (``d`` held), broadcast against the batch; then returns
    (δθ₊, dδθ₊ (…, N, n, r)).
    """
    E, P1, P2 = xp.const(parts.E), xp.const(parts.P1), xp.const(parts.P2)
    q, k0 = xp.const(parts.q), xp.const(parts.k0)
    c0, c1, c2 = parts.c0, parts.c1, parts.c2
    shift = xp.const(parts.theta0) - QdM  # θ = φ + shift

    def h(y: Any) -> tuple[Any, Any]:
        """h(y) and, with tangents, its slope ∂g/∂θ = −sin θ (c₁ + 2c₂(1 + d) cos θ)."""
        th = y + shift
        c2d = c2 * (1.0 + d)
        c = xp.cos(th)
        # a symbolic namespace takes cos θ twice: its graph, and so the derivatives Ipopt
        # takes through it, stay those the planners were measured with, bit for bit
        value = q * y + c * (c1 + c2d * (xp.cos(th) if xp.symbolic else c)) + k0 + c0 * d
        if tangent is None:
            return value, None
        return value, -xp.sin(th) * (c1 + 2.0 * c2d * c)

    phi = xp.with_base(x + xp.inner(QdM))
    if tangent is not None:
        dx, dQdM = tangent
        # in place, two (N, n + 1, r) arrays (a fresh large array costs its page faults);
        # dshift full-size (a broadcast operand slows the sub-steps' sums), and 0.0 − dQdM
        # (0.0, not −0.0, where dQdM is 0)
        T = np.zeros((*x.shape[:-1], dx.shape[-2] + 1, dx.shape[-1]))
        T[..., 1:, :] = dx
        T[..., 1:, :] += dQdM[..., 1:, :]
        dshift = np.zeros_like(T)
        dshift -= dQdM
        qT = q[:, None]
    for _ in range(parts.substeps):
        hp, sp = h(phi)
        av = xp.with_base(xp.apply(E, xp.inner(phi)) + xp.apply(P1, hp))
        if tangent is not None:  # (NumPy: rows of (n + 1, r) tangents, updated in place)
            dhp = qT * T + sp[..., None] * (T + dshift)
            Ta = np.zeros_like(T)
            Ta[..., 1:, :] = np.matmul(E, T[..., 1:, :]) + np.matmul(P1, dhp)
        ha, sa = h(av)
        phi = av + xp.with_base(xp.apply(P2, ha - hp))
        if tangent is not None:
            dha = qT * Ta + sa[..., None] * (Ta + dshift)
            T = Ta
            T[..., 1:, :] += np.matmul(P2, dha - dhp)
    out = xp.inner(phi) - xp.inner(QdM)
    if tangent is None:
        return out
    T[..., 1:, :] -= dQdM[..., 1:, :]
    return out, T[..., 1:, :]


def etd2rk_jvp(x: Array, QdM: Array, d: Array, parts: StepParts, dx: Array, dQdM: Array
               ) -> tuple[Array, Array]:
    """:func:`etd2rk` (NumPy) and its jvp: (δθ₊ (N, n), J·(dx, dQdM) (N, n, r)) for ``x``
    (N, n), ``QdM`` (N, n + 1), ``d`` (N,) and r tangent directions ``dx`` (N or 1, n,
    r), ``dQdM`` (N or 1, n + 1, r) (the drag factor held)."""
    x, QdM = np.atleast_2d(x), np.atleast_2d(QdM)
    d = np.atleast_1d(np.asarray(d, dtype=float))
    return etd2rk(x, QdM, d[..., None], parts, NUMPY, tangent=(dx, dQdM))


def linear_parts(task: TaskDynamics) -> tuple[Array, Array, Array]:
    """(E, B, f) of the linear step δθ₊ = E δθ + B a + f d (linear mode)."""
    if task.step_matrix_T is None:
        raise ValueError("linear_parts: the task is in nonlinear mode (no ZOH matrix)")
    ls = task.linear_step()
    return ls.E, ls.B, ls.f


def casadi_step(task: TaskDynamics, *, mx: bool = False) -> Any:
    """The env's step as a CasADi function ``f(x, a, d) -> x₊`` (built from the env's
    own matrices): the ZOH matrix in linear mode, :func:`etd2rk` on the CasADi
    namespace with ``task.propagator``'s matrices and sub-steps in nonlinear mode.

    SX by default (scalar expressions: fastest for the small problems of the experts).
    With ``mx``, MX: the matrix products stay matrix operations, so a large NLP's
    derivatives cost about a quarter of SX's scalar expansion (the Switch plan: 275
    Ipopt iterations in 63 s instead of 400 s); the same function, its sums rounded in
    another order."""
    import casadi as ca

    n, k = task.n, task.k
    Sym = ca.MX if mx else ca.SX
    x = Sym.sym("x", n)
    a = Sym.sym("a", k)
    d = Sym.sym("d")
    if task.step_matrix_T is not None:
        E, B, gf = linear_parts(task)
        return ca.Function("step", [x, a, d], [ca.mtimes(ca.DM(E), x) + ca.mtimes(ca.DM(B), a)
                                               + ca.DM(gf) * d], ["x", "a", "d"], ["x_next"])
    p = task.propagator
    if p is None:
        raise ValueError("casadi_step: the task has neither a ZOH matrix nor a propagator")
    QdM = ca.mtimes(ca.DM(task.moment_integral), a)  # ∫₀^σ δM per unit action, (n + 1, k)
    x_next = etd2rk(x, QdM, d, step_parts(p), casadi_namespace())
    return ca.Function("step", [x, a, d], [x_next], ["x", "a", "d"], ["x_next"])


def step_jacobians(task: TaskDynamics, x: Array, a: Array, d: Array) -> tuple[Array, Array]:
    """∂x₊/∂x and ∂x₊/∂a of the env's step at (``x``, ``a``, ``d``), for a batch ``x``
    (N, n), ``a`` (N, k), ``d`` (N,) or for stacked batches (…, N, ·) at once (a horizon
    of states: each batch's Jacobians bit for bit those of its own call, one NumPy pass for
    all). Linear mode: the ZOH matrices. Nonlinear mode: the forward tangents of
    :func:`etd2rk` (NumPy: a CasADi Jacobian per copy and horizon step was 10–100× too
    slow for a step budget of milliseconds)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    a = np.atleast_2d(np.asarray(a, dtype=float))
    d = np.atleast_1d(np.asarray(d, dtype=float))
    n, k = x.shape[-1], a.shape[-1]
    if task.step_matrix_T is not None:
        E, B, _ = linear_parts(task)
        lead = x.shape[:-1]
        return np.broadcast_to(E, (*lead, n, n)), np.broadcast_to(B, (*lead, n, k))
    p = task.propagator
    if p is None:
        raise ValueError("step_jacobians: the task has neither a ZOH matrix nor a "
                         "propagator")
    Qa = task.moment_integral  # ∫₀^σ δM per unit action, (n + 1, k)
    # the directions [δx (n) | δa (k)]
    dx = np.zeros((1, n, n + k))
    dx[0, :, :n] = np.eye(n)
    dQdM = np.zeros((1, n + 1, n + k))
    dQdM[0, :, n:] = Qa
    _, J = etd2rk_jvp(x, a @ Qa.T, d, step_parts(p), dx, dQdM)
    return J[..., :n], J[..., n:]


def step_sensitivities(task: TaskDynamics, x: Array, a: Array, d: Array
                       ) -> tuple[Array, Array, Array]:
    """The env's step and its Jacobians for a batch: (x₊, ∂x₊/∂x, ∂x₊/∂a), ``x`` (N, n),
    ``a`` (N, k), ``d`` (N,): x₊ is the env's own step (the ZOH matrices, or
    :meth:`NonlinearPropagator.step`), the Jacobians :func:`step_jacobians`."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    a = np.atleast_2d(np.asarray(a, dtype=float))
    d = np.atleast_1d(np.asarray(d, dtype=float))
    A, B = step_jacobians(task, x, a, d)  # (refuses a task with neither step)
    if task.step_matrix_T is not None:
        E, Ba, gf = linear_parts(task)
        return x @ E.T + a @ Ba.T + np.outer(d, gf), A, B
    assert task.propagator is not None
    return task.propagator.step(x, a @ task.actuators.T, d), A, B
