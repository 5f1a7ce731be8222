"""Warnings that point at the caller's code, not at eelenv's own frames.

A fixed ``stacklevel`` is right for one call path only: the error control's warning
is raised from the single env's fused step, the batch's step and direct calls of the
propagator, each at another depth. :func:`warn` attributes the warning to the first
frame outside this package and Gymnasium's wrappers (the convention of pandas'
``find_stack_level``), so that its file and line are the user's code that stepped the
env, and ``-W error`` or a filter by module sees them.
"""

from __future__ import annotations

import inspect
import os
import sys
import warnings

__all__ = ["caller_stacklevel", "warn"]

_PACKAGE = os.path.dirname(os.path.abspath(__file__)) + os.sep


def _skipped() -> tuple[str, ...]:
    """The folders whose frames are not the caller's: eelenv's, and Gymnasium's where
    it is imported (``gym.make``'s wrappers step the env)."""
    gym = sys.modules.get("gymnasium")
    where = getattr(gym, "__file__", None)
    return (_PACKAGE,) if where is None else (
        _PACKAGE, os.path.dirname(os.path.abspath(where)) + os.sep)


def caller_stacklevel() -> int:
    """The ``stacklevel`` of :func:`warnings.warn`, called by our caller, that names
    the first frame outside the eelenv package and Gymnasium."""
    skip = _skipped()
    frame = inspect.currentframe()
    level = 1  # our caller's own frame, where it calls warnings.warn
    try:
        frame = frame.f_back if frame is not None else None
        while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(
                skip):
            frame = frame.f_back
            level += 1
    finally:
        del frame  # no reference cycle through the frames
    return level


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """:func:`warnings.warn` with the stack level of the first frame outside eelenv."""
    warnings.warn(message, category, stacklevel=caller_stacklevel())
