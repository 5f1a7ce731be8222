"""Argument checks shared by every layer: a bad value raises ``ValueError`` naming
the argument and the value."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check_finite"]


def check_finite(value: object, name: str, *, nonnegative: bool = False,
                 allow_inf: bool = False) -> float:
    """Return ``value`` as a float or raise ``ValueError`` naming ``name``."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if nonnegative and v < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return v
