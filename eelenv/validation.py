"""Argument checks shared by every layer: a bad value raises ``ValueError`` naming
the argument and the value.

* :func:`check_finite`: a finite real number, optionally bounded;
* :func:`check_choice`: one of a fixed set of options;
* :func:`check_int`: a whole number (an integer, or a real with no fraction such as
  ``2e5``), optionally bounded; :func:`int_arg` is the same check as an argparse
  ``type`` for command-line text (the error then names the flag);
* :func:`check_out_dir`: an output folder that can be created and written, checked
  before the work that fills it.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable, Collection
from pathlib import Path
from typing import TypeVar

import numpy as np

_T = TypeVar("_T")

__all__ = ["FieldError", "check_choice", "check_finite", "check_int", "check_out_dir", "int_arg"]


class FieldError(ValueError):
    """A ``ValueError`` about one named argument or field: ``field`` names it, so that a
    caller can say which flag or key to fix without reading the message."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def check_finite(value: object, name: str, *, nonnegative: bool = False,
                 allow_inf: bool = False, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False) -> float:
    """Return ``value`` as a float or raise :class:`FieldError` naming ``name``.

    A real number (bools and strings are refused), finite unless ``allow_inf``.
    ``lo`` / ``hi``: inclusive bounds, where given (``lo`` excluded when
    ``lo_open``); ``nonnegative`` is ``lo=0``.
    """
    if nonnegative and (lo is None or lo < 0):
        lo = 0.0
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise FieldError(name, f"{name} must be a real number, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise FieldError(name, f"{name} must be a real number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise FieldError(name, f"{name} must be finite, got {value!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise FieldError(name, f"{name} must be {'>' if lo_open else '≥'} {lo:g}, got {value!r}")
    if hi is not None and v > hi:
        raise FieldError(name, f"{name} must be ≤ {hi:g}, got {value!r}")
    return v


def check_choice(value: object, name: str, options: Collection[_T]) -> _T:
    """The option of ``options`` equal to ``value`` (so ``np.str_("a")`` comes back
    as the option ``"a"``), else :class:`FieldError` naming ``name`` and listing them."""
    for option in options:
        try:
            if bool(value == option):
                return option
        except (TypeError, ValueError):  # an array's truth: not an option
            break
    raise FieldError(name, f"{name} must be one of {options}, got {value!r}")


def _as_int(value: object, lo: int | None, hi: int | None, exact: bool = False
            ) -> tuple[int | None, str]:
    """(the int, "") or (None, what is wrong): the one rule of :func:`check_int` and
    :func:`int_arg`."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        v = int(value)
    elif exact:
        return None, "must be an integer"
    else:
        f = math.nan
        if not isinstance(value, (str, bytes, bool, np.bool_, complex, np.complexfloating)):
            try:
                f = float(value)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                pass
        if not (math.isfinite(f) and f.is_integer()):
            return None, "must be a whole number"
        v = int(f)
    if lo is not None and v < lo:
        return None, f"must be at least {lo}"
    if hi is not None and v > hi:
        return None, f"must be at most {hi}"
    return v, ""


def check_int(value: object, name: str, lo: int | None = None, hi: int | None = None, *,
              exact: bool = False) -> int:
    """``value`` as an ``int``, or :class:`FieldError` naming ``name``.

    An integer (Python's or NumPy's) is taken exactly; a real number only when it is
    finite and whole (``2e5``, not ``1.5``, NaN or ±inf), unless ``exact``: then
    only an integer, as NumPy's and Gymnasium's integer arguments (a ``Scene``
    field, a batch size). Bools, strings and complex numbers are refused. ``lo`` /
    ``hi``: inclusive bounds, where given.
    """
    v, why = _as_int(value, lo, hi, exact)
    if v is None:
        raise FieldError(name, f"{name} {why}, got {value!r}")
    return v


def int_arg(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: command-line text as a whole number by the rule of
    :func:`check_int` ("200000" read exactly, "2e5" as a real). A bad value is
    argparse's usage error ``argument --FLAG: must be ..., got 'TEXT'`` (exit 2)."""

    def whole_number(text: str) -> int:
        value: object = text
        for read in (int, float):
            try:
                value = read(text)
                break
            except ValueError:
                continue
        v, why = _as_int(value, lo, hi)
        if v is None:
            raise argparse.ArgumentTypeError(f"{why}, got {text!r}")
        return v

    return whole_number


def check_out_dir(path: str | os.PathLike[str], name: str) -> Path:
    """The output folder ``path``, created if missing, once a file could be written in
    it; else ``ValueError`` naming ``name`` (the flag, e.g. ``--out``). Call it before
    the work whose results go there, so a bad folder costs nothing."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{name}: {p} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):  # unnamed where it can be: leaves nothing
            pass
    except OSError as e:
        raise ValueError(f"{name}: cannot create or write the folder {p} "
                         f"({e.strerror or type(e).__name__})") from None
    return p
