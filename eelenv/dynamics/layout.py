"""The step's two layouts as data: :class:`LinearStep`, the linear model of one step
that LQ design and the ceiling read, and :class:`StepLayout`, the rows of ``Y`` in
the order the envs read them (built by :class:`eelenv.dynamics.task.TaskDynamics`), and
:func:`readout`, the matrix that computes those rows.

Never imports gymnasium.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..posture import spectral

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["LinearStep", "StepLayout", "readout"]

Array = NDArray[np.float64]


class LinearStep(NamedTuple):
    """The linear model of one step and its read-out (:meth:`TaskDynamics.linear_step`)::

        δθ₊ = E δθ + B a + f d,     y = C δθ (sensors),
        ∫(M² + εu²) = c_M0 + 2 g·a + a·(H a),   θ₊(1) − θ* = head0 + δθ₊(1),

    with δθ on σ_1 … σ_n, a the (clipped) action and d = δΛ_D/Λ_D held over the
    step. In nonlinear mode it is the linearisation about the base that the linear
    mode steps exactly.

    Attributes
    ----------
    E : ndarray (n, n)
    B : ndarray (n, k)
    f : ndarray (n,)
    C : ndarray (n_sensors, n)
        Sensor rows of the observation (without the flow entry).
    H : ndarray (k, k)
    g : ndarray (k,)
    """

    E: Array
    B: Array
    f: Array
    C: Array
    H: Array
    g: Array


@dataclass(frozen=True, eq=False)
class StepLayout:
    """The step as ``Y = matrix @ W`` with rows ordered so that every read of it is
    one contiguous view of ``Y`` (for one copy a vector, for a batch columns)::

        Y = [(−δθ₊ (n), if neg_state) | δθ₊ (n) | a, d, f slots (k + 2, zero rows) |
             obs (p) | (−obs (p), if obs_blocks = 2) | H a (k) | g·a (1) | s·δθ₊ (1) |
             (δθ₊(1) again, for one read of every scalar of a single copy)]

    The next step's input ``W = [δθ₊, a, d, f]`` is the view :attr:`w_slice` of
    ``Y`` (the envs write a, d, f into the slots and alternate two buffers). With
    ``neg_state``, ``max|δθ₊|`` is one reduction over ``Y[:2n]``; with two obs
    blocks, ``max|obs|`` is one over the ±obs rows. Linear mode: ``matrix`` is
    the whole step (propagator and read-out); nonlinear mode: only the read-out,
    applied to ``[δθ₊, a, d, f]``. The rows are those of ``step_matrix_T`` /
    ``readout_T``, rearranged.
    """

    matrix: Array
    n: int
    k: int
    obs_dim: int
    neg_state: bool
    obs_blocks: int
    linear: bool
    head_row: bool = False

    @property
    def rows(self) -> int:
        return self.matrix.shape[0]

    @property
    def state_start(self) -> int:
        """Row of δθ₊(σ_1)."""
        return self.n if self.neg_state else 0

    @property
    def w_slice(self) -> slice:
        s = self.state_start
        return slice(s, s + self.n + self.k + 2)

    @property
    def obs_slice(self) -> slice:
        s = self.w_slice.stop
        return slice(s, s + self.obs_dim)

    @property
    def obs_pm_slice(self) -> slice:
        assert self.obs_blocks == 2
        s = self.w_slice.stop
        return slice(s, s + 2 * self.obs_dim)

    @cached_property
    def state_rows(self) -> Array:
        """The δθ₊ rows of ``matrix`` (contiguous)."""
        s = self.state_start
        return np.ascontiguousarray(self.matrix[s:s + self.n])

    @cached_property
    def readout_rows(self) -> Array:
        """The rows after W's slots (obs, cost terms): with :attr:`state_rows`, all
        that a product must compute (the slot rows are zero)."""
        return np.ascontiguousarray(self.matrix[self.w_slice.stop:])

    @property
    def tail_slice(self) -> slice:
        """[H a (k), g·a, s·δθ₊ (, δθ₊(1))]: read by the offsets below."""
        return slice(self.w_slice.stop + self.obs_blocks * self.obs_dim, self.rows)

    @property
    def tail_ha(self) -> slice:
        """H a (k) within the tail."""
        return slice(0, self.k)

    @property
    def tail_ga(self) -> int:
        """g·a within the tail."""
        return self.k

    @property
    def tail_drag(self) -> int:
        """s·δθ₊ (the linearised drag's read-out) within the tail."""
        return self.k + 1

    @property
    def tail_head(self) -> int:
        """δθ₊(1) within the tail (layouts with ``head_row``)."""
        if not self.head_row:
            raise ValueError("this layout has no head row (head_row=False)")
        return self.k + 2


def readout(scene: Scene, theta0: Array, w: Array, H: Array, g: Array
            ) -> tuple[Array, int]:
    """The read-out R (rows of Y from [δθ₊ (n), a (k), d, f]: δθ₊, −δθ₊, the
    observation, the actuation cost's H a and g·a, the drag's slope) and the
    observation's size (sensors and the flow)."""
    n, k = scene.n, scene.actuators
    # Sensors: δθ and δκ at σ_i = i/sensors, from δθ on σ_1 … σ_n (δθ(0) = 0).
    sens = np.arange(1, scene.sensors + 1) / scene.sensors
    Es = spectral.interpolation_matrix(n, sens)
    D = spectral.differentiation_matrix(n)
    rows = []
    if scene.sense in ("angle", "both"):
        rows.append(Es[:, 1:] / scene.max_deviation)
    if scene.sense in ("curvature", "both"):
        rows.append((Es @ D)[:, 1:] / (2.0 * scene.max_deviation))
    O = np.vstack(rows)
    obs_dim = O.shape[0] + 1
    size = n + k + 2
    R = np.zeros((2 * n + obs_dim + k + 2, size))
    R[:n, :n] = np.eye(n)
    R[n:2 * n, :n] = -np.eye(n)
    R[2 * n:2 * n + O.shape[0], :n] = O
    R[2 * n + O.shape[0], n + k + 1] = 1.0  # flow observation passes through
    r = 2 * n + obs_dim
    R[r:r + k, n:n + k] = H
    R[r + k, n:n + k] = g
    R[r + k + 1, :n] = w[1:] * np.sin(2 * theta0[1:])  # d/dθ sin²θ = sin 2θ
    return R, obs_dim
