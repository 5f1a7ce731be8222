"""The arguments both envs check: reset options, seeds, actions, and the
``max_episode_steps`` that Gymnasium's ``make`` passes, each a ``ValueError`` naming
the argument (the single env :mod:`eelenv.envs.garden_eel` and the batched
:mod:`eelenv.envs.vector` call the same checks)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..scene import MAX_HORIZON

__all__ = ["FLOW_OPTION_BOUND", "SEED_LIMIT", "check_action_dtype", "check_finite_action",
           "check_reset_options", "check_seed", "horizon_kwargs"]


def _option_array(options: Mapping[str, Any], key: str) -> np.ndarray:
    """``options[key]`` as a float array: real numbers only (a complex, string, object
    or nested-mapping value is a ``ValueError`` naming ``options[key]``, never a
    silently dropped imaginary part or numpy's own message)."""
    value = options[key]
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ValueError(f"options[{key!r}] must be an array of real numbers, got "
                         f"{value!r} ({exc})") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"options[{key!r}] must be real numbers, got {value!r} "
                         f"(dtype {arr.dtype})")
    return arr.astype(float)


def check_reset_options(options: object, n: int, copies: int
                        ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The reset options of both envs, checked before a reset changes anything:
    ``"dtheta"`` (δθ on σ_1 … σ_n, shape (n,) or (copies, n)) and ``"flow"``
    (v/v₀ − 1, a scalar or (copies,)) replace the random start; any other key is an
    error. ``options`` must be a mapping (or None). Returns them broadcast to
    (copies, n) and (copies,), or None. Every bad value is a ``ValueError`` naming
    ``options`` and the key."""
    if options is None:
        return None, None
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict (keys 'dtheta', 'flow') or None, got "
                         f"{type(options).__name__} {options!r}")
    unknown = {k for k in options if k not in ("dtheta", "flow")}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(map(repr, unknown))} in options; "
                         "expected 'dtheta' and/or 'flow'")
    x = xi = None
    if "dtheta" in options:
        x = _option_array(options, "dtheta")
        try:
            x = np.broadcast_to(x, (copies, n))
        except ValueError:
            raise ValueError(f"options['dtheta'] must have shape ({n},) or ({copies}, {n}) "
                             f"(δθ on σ_1 … σ_n), got {x.shape}") from None
        if not np.isfinite(x).all():
            raise ValueError("options['dtheta'] must be finite")
    if "flow" in options:
        xi = _option_array(options, "flow")
        try:
            xi = np.broadcast_to(xi, (copies,))
        except ValueError:
            raise ValueError(f"options['flow'] must be a scalar or have shape ({copies},), "
                             f"got {xi.shape}") from None
        if not np.isfinite(xi).all():
            raise ValueError("options['flow'] must be finite")
        if not ((xi >= -1.0) & (xi <= FLOW_OPTION_BOUND)).all():
            raise ValueError(f"options['flow'] (v/v₀ − 1) must be in [−1, {FLOW_OPTION_BOUND:g}] "
                             f"(a non-negative speed at most {FLOW_OPTION_BOUND + 1:g} v₀), "
                             f"got {float(xi.min())!r} … {float(xi.max())!r}")
    return x, xi


#: Largest |v/v₀ − 1| a reset option may set (v ≤ 11 v₀: Λ_D(t) ≤ 121 Λ_D).
FLOW_OPTION_BOUND = 10.0
#: Seeds are non-negative integers below 2⁶⁴ (the stream keys are 64-bit).
SEED_LIMIT = 2**64


def check_seed(seed: object, name: str = "seed") -> int | None:
    """``seed`` as an int (or None), or ``ValueError`` naming ``name``: a
    non-negative integer below 2⁶⁴ (not a bool or a float)."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"{name} must be a non-negative integer or None, got {seed!r}")
    if not 0 <= int(seed) < SEED_LIMIT:
        raise ValueError(f"{name} must be in [0, 2**64), got {seed!r}")
    return int(seed)


def check_action_dtype(a: np.ndarray, name: str = "action") -> None:
    """Real actions only: a complex (or object, string) array is a ``ValueError``."""
    if a.dtype.kind not in "fiub":
        raise ValueError(f"{name} must be real numbers, got dtype {a.dtype}")


def check_finite_action(al: list[float], a: np.ndarray) -> None:
    """``ValueError`` unless every entry of ``al`` (the action ``a`` as floats) is finite."""
    if not all(map(math.isfinite, al)):
        raise ValueError(f"action must be finite (no NaN or inf), got {a!r}")


def horizon_kwargs(kwargs: dict[str, Any], max_episode_steps: Any) -> dict[str, Any]:
    """The env's keyword arguments with ``max_episode_steps`` mapped onto ``horizon``.

    Parameters
    ----------
    kwargs : dict
        Scene fields (and ``scene``, ``render_mode``) as given to ``gym.make``.
    max_episode_steps : int or None
        The episode length asked of Gymnasium; ``None`` (or -1, Gymnasium's "no
        TimeLimit") leaves ``kwargs`` unchanged.

    Returns
    -------
    dict
        ``kwargs`` plus ``horizon=max_episode_steps`` (a ``scene`` given too has
        its horizon replaced, as any other field given with it).

    Raises
    ------
    ValueError
        ``max_episode_steps`` not an integer in [1, 10⁹], or an explicit ``horizon``
        that differs from it.
    """
    if max_episode_steps is None or max_episode_steps == -1:
        return kwargs
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) \
            or not 1 <= max_episode_steps <= MAX_HORIZON:
        raise ValueError(f"max_episode_steps must be an integer in [1, {MAX_HORIZON}] (or "
                         f"None), got {max_episode_steps!r}")
    horizon = kwargs.get("horizon")
    if horizon is not None and horizon != max_episode_steps:
        raise ValueError(f"max_episode_steps={max_episode_steps!r} disagrees with "
                         f"horizon={horizon!r}: the episode length of GardenEel-v1 is the "
                         "scene's horizon; give one of them")
    return {**kwargs, "horizon": max_episode_steps}
