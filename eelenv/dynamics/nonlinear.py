"""Exponential integrator of the full (nonlinear) relaxation (docs/model.md §3).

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

Accuracy for large motions (error control). The stability rule alone leaves a
large transient (a 0.8 rad kick at Λ_D = 300 that carries the body 3 rad away) off
by 0.3 rad at 2 sub-steps. With a tolerance ``tol`` each column of a step measures
the ETD2RK correction |φ₊ − a| (the first-order stage's local error, O(h²)) on
every sub-step; a column whose largest correction exceeds ``tol`` is stepped again
from its start with twice the sub-steps, up to 2^max_level times the base count.
Each column decides alone (a copy of the batch is stepped exactly as alone), and
near the base, where the correction is tiny, a step costs one reduction more.

Backends. The step's definition is :func:`eelenv.dynamics.step_model.etd2rk`, written
once for NumPy and CasADi (the expert plans with its CasADi instance); the NumPy
products below fold its affine part into two matrices per sub-step
(``_advance_level``), and tests hold them to it (tests/dynamics/test_step_model.py).
For a few columns (a single env's step: one), NumPy's cost is its per-call overhead, a
dozen array operations per sub-step on arrays of 25 numbers, so with
``backend="numba"`` batches of at most
:data:`KERNEL_COLUMNS` columns are stepped by a compiled kernel
(:mod:`eelenv.dynamics._kernels`) that does the same arithmetic column by column
(four columns at a time, each matrix entry read once for the four, and a rejected
level stopped at the first sub-step where its columns are all over the tolerance);
larger batches keep the matrix products (BLAS is faster there). The two agree to
rounding (tests/dynamics/test_kernels.py). A column's result is therefore exact across batch
sizes on one side of :data:`KERNEL_COLUMNS` and equal to rounding across it. The
backend is chosen here, not by the env's keywords. ``backend="auto"`` (the default) is
"numba" when numba is installed (the ``env`` extra installs it) and "numpy"
otherwise; the propagator's ``backend`` says which was taken.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral
from ..posture.model import Load, linearised_system
from ..scene import MAX_SUBSTEPS
from ..validation import check_choice
from ..warn import warn
from .linear import augmented_exponential, flush_tiny

__all__ = ["BACKENDS", "DEFAULT_TOL", "KERNEL_COLUMNS", "NonlinearPropagator", "auto_substeps",
           "compiled_kernels", "kernels", "nonlinear_propagator"]

Array = NDArray[np.float64]

#: Largest h·max|F'(θ) − F'(θ₀)| per sub-step. ETD2RK treats the remainder
#: explicitly; with this bound a 2-rad kick at Λ_D = 300 is stable and within
#: 2e-4 of a 64-sub-step reference (tests/dynamics/test_dynamics.py).
_STIFFNESS_PER_SUBSTEP = 6.0
#: A tolerance on the largest ETD2RK correction per sub-step (rad) for large motions,
#: and the most halvings of the sub-step: against the collocation reference
#: (:mod:`eelenv.dynamics.reference`) a 3-rad transient stays within 5e-3 rad at 5e-3
#: (within 7.9e-3 at 1e-2, 2.1e-3 at 2e-3; 0.29 rad with 2 fixed sub-steps).
DEFAULT_TOL = 5e-3
MAX_LEVEL = 6
#: Batches of at most this many columns go to the compiled kernel (backend "numba").
#: Its cost grows with the columns and the products' barely (Switch's step, 2
#: sub-steps, loaded machine: the kernel 3.9 / 20 / 70 µs for 1 / 4 / 16 columns, the
#: products 18 / 58 / 50 µs), but 64 covers every batch the benchmark evaluates (32
#: seeds, the expert's rollouts of them) and the training envs' copies, so each of
#: those results comes from one path and does not depend on how episodes are batched
#: (with 8, Reach's expert lost a held-out episode in one batching and held it in
#: another). Batches of more (the 1024-copy benchmark) take the products.
KERNEL_COLUMNS = 64
BACKENDS = ("auto", "numba", "numpy")
_NO_ERR = np.empty(0)


def kernels():  # noqa: ANN201 (the module, or None)
    """The compiled kernels (:mod:`eelenv.dynamics._kernels`), or None when numba is
    not installed. Imported on first call only (numba's import costs ~0.2 s). A numba
    that is installed but fails to import (a NumPy it does not support, say) is
    warned about once and treated as absent."""
    if not _KERNELS:
        try:
            from . import _kernels
        except ImportError as e:
            if getattr(e, "name", None) not in ("numba", "llvmlite"):
                warnings.warn(f"numba is installed but cannot be used ({e}); the nonlinear "
                              "mode steps with the NumPy forms", RuntimeWarning, stacklevel=2)
            _KERNELS.append(None)
        else:
            _KERNELS.append(_kernels)
    return _KERNELS[0]


def compiled_kernels():  # noqa: ANN201
    """The kernels for a propagator whose backend is "numba" (also one unpickled in a
    process that has not imported them yet); an error naming the fix without numba."""
    k = _KERNELS[0] if _KERNELS else kernels()
    if k is None:
        raise RuntimeError("this propagator was built with backend='numba', but numba "
                           "cannot be imported here; rebuild it (or the env) with "
                           "backend='numpy' or install numba")
    return k


_KERNELS: list = []


def _flow_vector(d: Array | float) -> Array:
    """``d`` as the 1-d array the kernels take (a 0-d or scalar flow: one entry)."""
    if type(d) is np.ndarray and d.ndim == 1:
        return d
    return np.atleast_1d(np.asarray(d, dtype=float))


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
    L, B : ndarray, shapes (n, n) and (n, n + 1)
        The nodal generator (finer sub-steps' matrices are built from it).
    tol : float or None
        Error control (module docstring); None steps ``substeps`` always.
    max_level : int
        At most ``substeps·2^max_level`` sub-steps.
    backend : {"numba", "numpy"}
        Who steps batches of at most :data:`KERNEL_COLUMNS` columns (module docstring).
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
    L: Array | None = None
    B: Array | None = None
    tol: float | None = None
    max_level: int = MAX_LEVEL
    backend: str = "numpy"

    def __post_init__(self) -> None:
        if self.backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy' (resolved), got "
                             f"{self.backend!r}")

    def step(self, dtheta: Array, dmoment: Array, d: Array) -> Array:
        """Advance δθ on σ_1 … σ_n, shape (batch, n), by one step.

        ``dmoment`` has shape (batch, n + 1), ``d`` = δΛ_D/Λ_D shape (batch,).
        """
        dtheta = np.atleast_2d(dtheta)
        dmoment = np.atleast_2d(dmoment)
        d = np.atleast_1d(np.asarray(d, dtype=float))
        out = np.empty((self.n, dtheta.shape[0]))
        self.advance(dtheta.T, np.dot(self.Q, dmoment.T), d, out)
        return out.T

    def advance(self, x: Array, QdM: Array, d: Array, out: Array) -> None:
        """:meth:`step` by columns, without checks: δθ ``x`` (n, N), ∫₀^σ δM
        ``QdM`` (n + 1, N), ``d`` (N,); writes δθ₊ into ``out`` (n, N).

        With :attr:`tol`, columns whose ETD2RK correction exceeded it are stepped
        again, alone, with twice the sub-steps (see the module docstring);
        :attr:`refinements` counts the columns stepped again.
        """
        if self.controls_in_kernel and x.shape[1] <= KERNEL_COLUMNS:
            # the same control per column, inside the compiled kernel
            d = _flow_vector(d)
            N = x.shape[1]
            if N == 1:
                self.column_advance()(x, QdM, d, out)
                return
            S1Ts, S2Ts, counts = self._stacked_levels
            err, levels = np.empty(N), np.empty(N, dtype=np.int64)
            _, c1, c2 = self._cos
            compiled_kernels().etd2rk_controlled(x, QdM, d, self.theta0, S1Ts, S2Ts, counts,
                                                 self.tol, c1, c2, out, err, levels)
            self._counts[0] += int(levels.sum())
            self._counts[3] += int(counts[levels].sum())
            bad = np.nonzero((levels == self.max_level) & ~(err <= self.tol))[0]
            if bad.size:
                self._unresolved(err[bad])
            return
        err = self._advance_level(x, QdM, d, out, 0)
        self._counts[3] += self.substeps * x.shape[1]
        if err is None or (err.shape[0] == 1 and err.item() <= self.tol):  # one column
            return
        level = 0
        while True:
            bad = np.nonzero(~(err <= self.tol))[0]  # NaN: refine too (then give up)
            if bad.size == 0:
                return
            if level == self.max_level:  # accepted above the tolerance: counted, visible
                self._unresolved(err[bad])
                return
            level += 1
            self._counts[0] += bad.size
            self._counts[3] += bad.size * self.substeps * (2**level - 2**(level - 1))
            sub_out = np.empty((self.n, bad.size))
            err_sub = self._advance_level(x[:, bad], QdM[:, bad], np.asarray(d)[bad]
                                          if np.size(d) > 1 else d, sub_out, level)
            out[:, bad] = sub_out
            err = np.zeros(err.shape)
            err[bad] = err_sub

    @property
    def controls_in_kernel(self) -> bool:
        """Whether error control runs inside the compiled kernel (a tolerance and the
        numba backend): then :meth:`column_advance` and :meth:`column_step` are one
        compiled call a column."""
        return self.tol is not None and self.backend == "numba"

    def column_advance(self) -> Callable[[Array, Array, Array, Array], None]:
        """:meth:`advance` for one column at a time (the single env's step, bound once):
        the same results, without the batch's dispatch where error control runs in the
        compiled kernel. Its ``d`` must be a 1-d float array (one entry).

        Where it does, the function returned is one column's controlled step in the
        compiled kernel with its fixed arguments bound (a closure: call this again in a
        copy of the propagator; it is not pickled with it)."""
        if not self.controls_in_kernel:
            return self.advance
        kernel = compiled_kernels().etd2rk_controlled
        (theta0, S1Ts, S2Ts, counts, tol, c1, c2), err, levels, _ = self._one_column
        tally = self._tally_one

        def advance_one(x: Array, QdM: Array, d: Array, out: Array) -> None:
            kernel(x, QdM, d, theta0, S1Ts, S2Ts, counts, tol, c1, c2, out, err, levels)
            tally(levels.item(), err.item())

        return advance_one

    def column_step(self, measure: tuple[Any, ...]
                    ) -> Callable[[Array, Array, Array, Array], list[float]] | None:
        """:meth:`column_advance`'s step and the compiled shape measures of its δθ₊
        (``measure``: their fixed arguments, :meth:`TaskDynamics.shape_measures
        <eelenv.dynamics.task.TaskDynamics.shape_measures>`'s) in one compiled call,
        its fixed arguments packed: the function returned writes δθ₊ into ``out`` and
        returns [Σwᵢsin²θᵢ, x, y of r(1), inadmissibility], bit for bit what the two
        calls give. None where the step is not one compiled call (no error control, or
        the NumPy backend). A closure, as :meth:`column_advance`'s."""
        if not self.controls_in_kernel:
            return None
        k = compiled_kernels()
        kernel = k.column_step
        (theta0, S1Ts, S2Ts, counts, tol, c1, c2), _, _, _ = self._one_column
        F, ints = k.pack_column_step(theta0, S1Ts, S2Ts, counts, tol, c1, c2, *measure)
        res = np.empty(6)
        tally = self._tally_one

        def step_one(x: Array, QdM: Array, d: Array, out: Array) -> list[float]:
            kernel(x, QdM, d, F, ints, out, res)
            err, lev, *measured = res.tolist()
            tally(int(lev), err)
            return measured

        return step_one

    def _tally_one(self, lev: int, err: float) -> None:
        """Count one column's controlled step accepted at level ``lev`` with largest
        correction ``err`` (:attr:`refinements`, :attr:`accepted_substeps`,
        :attr:`unresolved`)."""
        tally = self._counts
        tally[0] += lev
        tally[3] += self._one_column[3][lev]
        if lev == self.max_level and not err <= self.tol:
            self._unresolved(np.array([err]))

    @cached_property
    def _one_column(self) -> tuple[tuple[Any, ...], Array, NDArray[np.int64], list[int]]:
        """A one-column controlled step's fixed kernel arguments (θ₀ … c₂), its outputs
        (error, level), reused, and the sub-step count of each level as ints."""
        S1Ts, S2Ts, counts = self._stacked_levels
        _, c1, c2 = self._cos
        return ((self.theta0, S1Ts, S2Ts, counts, self.tol, c1, c2), np.empty(1),
                np.empty(1, dtype=np.int64), counts.tolist())

    def _unresolved(self, err: Array) -> None:
        """Count the columns accepted at the finest level above the tolerance (their
        corrections ``err``) and warn the first time."""
        self._counts[1] += err.size
        if not self._counts[2]:
            self._counts[2] = 1
            warn(f"ETD2RK error control: {err.size} column(s) stepped with "
                 f"{self.substeps * 2**self.max_level} sub-steps still exceed "
                 f"tol={self.tol:g} (largest correction "
                 f"{float(np.fmax.reduce(err)):.2g}); accepted (see "
                 f"NonlinearPropagator.unresolved)", RuntimeWarning)

    @cached_property
    def _stacked_levels(self) -> tuple[Array, Array, NDArray[np.int64]]:
        """Every level's transposed matrices, stacked, and sub-step counts (the
        controlled kernel's; all levels are built on its first call)."""
        got = [self._level_T(level) for level in range(self.max_level + 1)]
        return (np.stack([g[0] for g in got]), np.stack([g[1] for g in got]),
                np.array([g[2] for g in got], dtype=np.int64))

    @property
    def refinements(self) -> int:
        """Columns stepped again with finer sub-steps since the propagator was built."""
        return self._counts[0]

    @property
    def unresolved(self) -> int:
        """Columns accepted at the finest level above the tolerance (warned once)."""
        return self._counts[1]

    @property
    def accepted_substeps(self) -> int:
        """Sub-steps of the accepted steps, summed over columns, since the propagator was
        built (without error control: ``substeps`` per column step; with it, each
        column's accepted level's count; the rejected levels' work is not counted)."""
        return self._counts[3]

    @cached_property
    def _counts(self) -> list[int]:
        return [0, 0, 0, 0]  # refinements, unresolved, warned, accepted sub-steps

    def _advance_level(self, x: Array, QdM: Array, d: Array, out: Array,
                       level: int) -> Array | None:
        """One step with ``substeps·2^level`` ETD2RK sub-steps; returns the largest
        correction per column when error control is on (else None).

        φ is kept on all n + 1 nodes (φ(0) = 0: the matrices have a zero row and
        column 0). With F(θ; Λ(t)) = c₀(1 + d) + c₁ cos θ + c₂(1 + d) cos²θ
        (:meth:`Load.cos_coefficients`) and θ = φ + (θ₀ − QδM), the remainder is
        h(φ) = q∘φ + g(φ) + k₀ + c₀d with g(φ) = cos θ·(c₁ + c₂(1 + d) cos θ) and
        k₀ = c₀ − F(θ₀; Λ). Its affine part is folded into the matrices, so each
        ETD2RK stage is one matrix product written in place::

            [a; r] = [[E + P₁q, P₁, P₁k₀, c₀P₁1]; [−P₂q, 0, 0, 0]] [φ; g(φ); 1; d],
            φ₊     = [I + P₂q | I | P₂] [a; r; g(a) − g(φ)],

        (P q = P diag(q)), which is a = e^{Lh}φ + P₁h(φ), φ₊ = a + P₂(h(a) − h(φ)).
        g is five array operations (four without buoyancy).
        """
        m = self.n + 1
        N = x.shape[1]
        if self.backend == "numba" and N <= KERNEL_COLUMNS:
            d = _flow_vector(d)
            S1T, S2T, count = self._level_T(level)
            err = np.empty(N) if self.tol is not None else _NO_ERR
            _, c1, c2 = self._cos
            compiled_kernels().etd2rk(x, QdM, d, self.theta0, S1T, S2T, count, c1, c2, out, err)
            return err if self.tol is not None else None
        # Cached for the batch sizes the envs step (level 0); a refinement's subset has
        # sizes that vary step to step, so its buffers are not kept.
        Z, Z2, c = self._workspace(N) if level == 0 else self._new_workspace(N)
        _, c1, c2 = self._cos
        shift = self._theta0_col - QdM  # θ = φ + shift
        # c₂(1 + d): (N,), broadcast along the rows; one copy: a scalar (cheaper).
        c2d = c2 * (1.0 + float(d[0])) if np.size(d) == 1 and np.ndim(d) == 1 \
            else c2 + c2 * np.asarray(d)
        phi, gphi = Z[:m], Z[m:2 * m]
        Z[2 * m + 1] = d
        ar, ga = Z2[:2 * m], Z2[2 * m:]
        a = Z2[:m]
        phi[0] = 0.0  # the matrices keep it 0, but 0·NaN is NaN: reset it every call
        np.add(x, QdM[1:], out=phi[1:])

        def g(y: Array, res: Array) -> None:
            np.add(y, shift, out=c)
            np.cos(c, out=c)
            np.multiply(c, c2d, out=res)
            if c1:  # buoyancy; without it g = c₂(1 + d) cos²θ, one operation less
                np.add(res, c1, out=res)
            np.multiply(res, c, out=res)

        S1, S2, count = self._level(level)
        # the corrections φ₊ − a of every sub-step, reduced once after the loop (one
        # operation a sub-step instead of four: the max of |·| is exact in any order)
        corr = np.empty((count, m, N)) if self.tol is not None else None
        for i in range(count):
            g(phi, gphi)
            np.dot(S1, Z, out=ar)
            g(a, ga)
            np.subtract(ga, gphi, out=ga)
            np.dot(S2, Z2, out=phi)
            if corr is not None:
                np.subtract(phi, a, out=corr[i])
        np.subtract(phi[1:], QdM[1:], out=out)
        if corr is None:
            return None
        np.abs(corr, out=corr)
        return corr.reshape(count * m, N).max(axis=0)

    def _level(self, level: int) -> tuple[Array, Array, int]:
        """(S1, S2, sub-steps) for sub-steps of dt/(substeps·2^level)."""
        got = self._levels.get(level)
        if got is None:
            if level == 0:
                got = (self._S1, self._S2, self.substeps)
            else:
                if self.L is None or self.B is None:
                    raise ValueError("error control needs the generator (L, B): build the "
                                     "propagator with nonlinear_propagator")
                count = self.substeps * 2**level
                E, P1, P2 = augmented_exponential(self.L, [self.B, self.B], self.dt / count)
                fine = replace(self, E=flush_tiny(E), P1=flush_tiny(P1), P2=flush_tiny(P2))
                got = (fine._S1, fine._S2, count)
            self._levels[level] = got
        return got

    @cached_property
    def _levels(self) -> dict[int, tuple[Array, Array, int]]:
        return {}

    def _level_T(self, level: int) -> tuple[Array, Array, int]:
        """:meth:`_level`'s matrices transposed (C order), for the kernel."""
        got = self._levels_T.get(level)
        if got is None:
            S1, S2, count = self._level(level)
            m = self.n + 1
            # the kernels skip these entries (zero and identity by construction, _S1, _S2)
            if S1[m:, m:].any() or not np.array_equal(S2[:, m:2 * m], np.eye(m)):
                raise RuntimeError("the folded ETD2RK matrices lost their block structure")
            got = self._levels_T[level] = (np.ascontiguousarray(S1.T),
                                           np.ascontiguousarray(S2.T), count)
        return got

    @cached_property
    def _levels_T(self) -> dict[int, tuple[Array, Array, int]]:
        return {}

    def _workspace(self, N: int) -> tuple[Array, Array, Array]:
        """Buffers for a batch of N, kept per N: Z = [φ; g; 1; d] (φ(0) = 0),
        Z2 = [a; r; g(a) − g(φ)] and scratch."""
        ws = self._buffers.get(N)
        if ws is None:
            ws = self._buffers[N] = self._new_workspace(N)
        return ws

    def _new_workspace(self, N: int) -> tuple[Array, Array, Array]:
        m = self.n + 1
        Z = np.zeros((2 * m + 2, N))
        Z[2 * m] = 1.0
        return Z, np.zeros((3 * m, N)), np.empty((m, N))

    @cached_property
    def _buffers(self) -> dict[int, tuple[Array, Array, Array]]:
        return {}

    @cached_property
    def _cos(self) -> tuple[float, float, float]:
        return self.load.cos_coefficients()

    def _embedded(self, M: Array, square: bool) -> Array:
        out = np.zeros((self.n + 1, self.n + 1))
        if square:
            out[1:, 1:] = M
        else:
            out[1:, :] = M
        return out

    @cached_property
    def _S1(self) -> Array:
        """[[E + P₁q, P₁, P₁k₀, c₀P₁1]; [−P₂q, 0, 0, 0]], embedded with zero rows and
        columns for σ = 0."""
        E, P1, P2 = (self._embedded(self.E, True), self._embedded(self.P1, False),
                     self._embedded(self.P2, False))
        q = self.q[None, :]
        c0 = self.load.cos_coefficients()[0]
        k0 = c0 - self.force0
        top = np.hstack([E + P1 * q, P1, (P1 @ k0)[:, None], c0 * P1.sum(axis=1)[:, None]])
        bottom = np.hstack([-P2 * q, np.zeros((self.n + 1, self.n + 3))])
        return flush_tiny(np.ascontiguousarray(np.vstack([top, bottom])))

    @cached_property
    def _S2(self) -> Array:
        """[I + P₂q | I | P₂]."""
        eye = np.eye(self.n + 1)
        P2 = self._embedded(self.P2, False)
        return flush_tiny(np.ascontiguousarray(np.hstack([eye + P2 * self.q[None, :], eye, P2])))

    @cached_property
    def _theta0_col(self) -> Array:
        return self.theta0[:, None].copy()



def nonlinear_propagator(theta0: Array, load: Load, dt: float, substeps: int,
                         tol: float | None = None, backend: str = "auto"
                         ) -> NonlinearPropagator:
    """Build the ETD2RK matrices about θ₀ (given on ``spectral.nodes(n)``); ``tol``
    turns on error control, ``backend`` picks who steps a few columns (module
    docstring: "auto", "numba" or "numpy"; "numba" without numba is an error)."""
    check_choice(backend, "backend", BACKENDS)
    if backend != "numpy" and kernels() is None:
        if backend == "numba":
            raise ValueError("backend='numba' needs numba (pip install 'eelenv[env]' or "
                             "numba itself); backend='auto' uses NumPy without it")
        backend = "numpy"
    elif backend == "auto":
        backend = "numba"
    theta0 = np.asarray(theta0, dtype=float)
    n = theta0.shape[0] - 1
    system = linearised_system(theta0, load, n)
    L, B = system.nodal_generator()
    h = dt / substeps
    E, P1, P2 = augmented_exponential(L, [B, B], h)
    Q = np.array(spectral.integration_matrix(n))
    if tol is not None and not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number or None, got {tol!r}")
    # error control refines up to 2^max_level times, within MAX_SUBSTEPS sub-steps a
    # step; a copy still above tol there is counted and warned (unresolved)
    max_level = max(0, min(MAX_LEVEL, int(math.floor(math.log2(MAX_SUBSTEPS / substeps)))))
    return NonlinearPropagator(
        n=n, dt=float(dt), substeps=int(substeps), load=load, theta0=theta0, max_level=max_level,
        q=np.asarray(system.q, dtype=float), force0=np.asarray(load.force(theta0), dtype=float),
        E=flush_tiny(E), P1=flush_tiny(P1), P2=flush_tiny(P2), Q=Q,
        L=np.asarray(L), B=np.asarray(B), tol=tol, backend=backend)
