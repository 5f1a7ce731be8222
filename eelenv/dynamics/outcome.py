"""The outcome of one step: cost parts, reward, termination and drag, written once.

Both envs (one copy and the native batch) and the scoring call these functions;
they take Python floats or NumPy arrays alike (``xp`` is the namespace of the
element-wise minimum: :data:`SCALAR` for floats, ``numpy`` for arrays), as
:meth:`eelenv.posture.model.Load.force` does for the load.

From the read-out of a step (:class:`eelenv.dynamics.task.StepLayout`) — the
actuation terms g·a and a·(H a) and the head-angle deviation δθ₊(1) — the cost
rate of the posture after the step is (docs/model.md §2.3, §4)::

    c = ∫₀¹ (M² + ε u²) dσ + w_θ (θ(1) − θ*)² + w_r |r(1) − r*|²
      = c_M0 + 2 g·a + a·(H a) + w_θ (θ₀(1) − θ* + δθ₊(1))² + w_r |r(1) − r*|²,

with M = M₀ + δM, u = M'', and the last term only on the reach rung (``reach_radius``
> 0: r(1) = (∫cos θ, ∫sin θ) the head position after the step, from
:meth:`eelenv.dynamics.task.TaskDynamics.head_position`, r* the episode's target;
w_r = 0 otherwise),

and the reward, in one of two forms (``Scene.reward``; the env card's version
table says which id uses which). ``"bounded"`` (``GardenEel-v1`` and the ladder)::

    r = 1 − min(c / c_ref, C) / C   while the posture is held (max|δθ₊| ≤ max_deviation),
    r = 0                           on the step that loses it (termination),

and ``"cost"`` (``GardenEel-v0``, kept as published)::

    r = −min(c / c_ref, C)          while the posture is held,
    r = −C·(H − t + 1)              on the step t (1 … H) that loses it: that step
                                    and the rest of the episode charged at the clip,

with C = ``reward_clip``, c_ref = max(c_base, 1) and H the horizon. Bounded: 0 ≤ r ≤ 1;
cost: −C·H ≤ r ≤ 0; a non-finite cost is charged the clip in both. An episode's
return R gives the score's cost rate exactly, ĉ = [Σ_held min(c/c_ref, C) +
C·(steps not held)]/H: ĉ = C (1 − R/H) for "bounded", ĉ = −R/H for "cost"
(:func:`cost_rate_of_return`), so in both forms maximising the return is minimising
the benchmark's cost rate, with a lost posture charged at the clip rate.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from ..scene import REWARD_FORMS

__all__ = ["REWARD_FORMS", "SCALAR", "StepOutcome", "cost_rate_of_return", "drag_factor",
           "finite_or_zero"]



class _ScalarOps:
    """The element-wise minimum for Python floats, NaN-ignoring like ``np.fmin``:
    ``fmin(nan, C) == C``, so a non-finite cost is charged the clip rate."""

    @staticmethod
    def fmin(a: float, b: float) -> float:
        return a if a < b else b


#: ``xp`` for one copy (Python floats).
SCALAR = _ScalarOps()


def drag_factor(xi: Any) -> Any:
    """d = δΛ_D/Λ_D = (v/v₀)² − 1 = ξ(2 + ξ) for a flow speed deviation ξ = v/v₀ − 1."""
    return xi * (2.0 + xi)


def finite_or_zero(*values: Any) -> tuple[Any, ...]:
    """The values with NaN and ±inf replaced by 0: what both envs report in ``info``
    for the cost parts and the head angle of a non-finite (lost) state, whose step
    is terminated with reward 0."""
    import numpy as np

    return tuple(np.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0) if np.ndim(v)
                 else (v if math.isfinite(v) else 0.0) for v in values)


def cost_rate_of_return(ret: Any, horizon: int, reward_clip: float,
                        reward: str = "bounded") -> Any:
    """The benchmark's cost rate of episode returns R (see the module docstring): the
    mean of min(c/c_ref, C) over the horizon, C after a loss; ĉ = C (1 − R/H) for the
    ``"bounded"`` reward, ĉ = −R/H for ``"cost"``."""
    if reward == "bounded":
        return reward_clip * (1.0 - ret / horizon)
    if reward == "cost":
        return -ret / horizon
    raise ValueError(f"reward must be one of {REWARD_FORMS}, got {reward!r}")


class StepOutcome(NamedTuple):
    """The constants of a task's step outcome (built once per task; a NamedTuple,
    which costs an import a tenth of a frozen dataclass).

    Attributes
    ----------
    cost_moment0 : float
        c_M0 = ∫(M₀² + εu₀²) of the base posture.
    head0 : float
        θ₀(1) − θ*.
    angle_weight : float
        w_θ.
    cost_ref : float
        c_ref = max(c_base, 1), the base posture's own cost rate.
    reward_clip : float
        C, the largest cost rate charged per step.
    max_deviation : float
        The held range: the posture is lost when max|δθ| exceeds it. With
        ``termination="admissible"`` it is 0 and the envs pass, as ``dev``, the
        shape's inadmissibility (> 0 below the seabed or crossed:
        :meth:`eelenv.dynamics.task.TaskDynamics.inadmissibility`).
    reach_weight : float
        w_r of the reach rung's distance term (0: no target).
    cost_reward : bool
        The ``"cost"`` form of the reward (``GardenEel-v0``) instead of ``"bounded"``.
    """

    cost_moment0: float
    head0: float
    angle_weight: float
    cost_ref: float
    reward_clip: float
    max_deviation: float
    reach_weight: float = 0.0
    cost_reward: bool = False

    def __call__(self, ga: Any, aha: Any, head_dev: Any, dev: Any,
                 xp: Any, reach: Any = 0.0, steps_left: Any = 0
                 ) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
        """The outcome of a step from its read-out.

        Parameters
        ----------
        ga, aha : float or ndarray (N,)
            g·a and a·(H a) of the (clipped) action.
        head_dev : float or ndarray (N,)
            δθ₊(1), the head's deviation after the step.
        dev : float or ndarray (N,)
            The loss measure: max|δθ₊| (NaN or inf for a non-finite state), or
            the inadmissibility with ``termination="admissible"``.
        xp : :data:`SCALAR` or numpy
        reach : float or ndarray (N,)
            |r(1) − r*|², the head's squared distance from the target after the step
            (reach rung; ignored when ``reach_weight`` is 0).
        steps_left : int or ndarray (N,)
            H − t, the steps of the episode after this one (t = 1 … H): the ``"cost"``
            reward charges them on a loss; ignored by the ``"bounded"`` one.

        Returns
        -------
        cost, cost_actuation, cost_angle, cost_reach, head, held, reward
            ``cost_reach`` is w_r |r(1) − r*|² (0 without a target); ``head`` is
            θ(1) − θ*; ``held`` is max|δθ₊| ≤ max_deviation (False for
            NaN), its negation the termination; ``reward`` as in the module
            docstring, finite whatever the state.
        """
        c0, h0, w, c_ref, clip, max_dev, w_r, cost_reward = self  # one unpack: every step
        cost_act = c0 + 2.0 * ga + aha
        head = h0 + head_dev
        cost_angle = w * head * head
        cost = cost_act + cost_angle
        if w_r:
            cost_reach = w_r * reach
            cost = cost + cost_reach
        else:
            cost_reach = 0.0
        held = dev <= max_dev
        if cost_reward:
            reward = -xp.fmin(cost / c_ref, clip) * held - clip * (1.0 + steps_left) * (
                1.0 - held)
        else:
            reward = (1.0 - xp.fmin(cost / c_ref, clip) / clip) * held
        return cost, cost_act, cost_angle, cost_reach, head, held, reward
