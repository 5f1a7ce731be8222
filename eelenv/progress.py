"""What a person at a terminal sees: progress bars and help text.

``progress`` is the one progress bar of the project (sweeps, training, the
comparison): it is drawn only when standard error is a terminal, and only once the
work has lasted ``delay`` seconds, so logs and sub-second work show nothing.
``EELENV_PROGRESS=1`` forces bars on (``0`` off) whatever standard error is.

``terminal_text`` turns a NumPy/reST docstring into plain text for ``--help``.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Iterable
from typing import Any

__all__ = ["DELAY", "progress", "show_progress", "terminal_text"]

#: Seconds of work before a bar appears: shorter work prints nothing at all.
DELAY = 1.0


def show_progress(stream: Any = None) -> bool:
    """Whether progress bars are drawn: ``EELENV_PROGRESS`` if set, else ``stream.isatty()``.

    Parameters
    ----------
    stream : file-like, optional
        Where the bars go (default ``sys.stderr``, read at call time).

    Raises
    ------
    ValueError
        ``EELENV_PROGRESS`` set to anything but ``0`` or ``1``.
    """
    forced = os.environ.get("EELENV_PROGRESS", "")
    if forced:
        if forced not in ("0", "1"):
            raise ValueError(f"EELENV_PROGRESS must be 0 or 1, got {forced!r}")
        return forced == "1"
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


def progress(iterable: Iterable[Any] | None = None, *, enabled: bool = True,
             delay: float | None = None, **kwargs: Any) -> Any:
    """A tqdm bar that shows only on a terminal and only for work longer than ``delay``.

    Parameters
    ----------
    iterable : iterable, optional
        Wrapped as ``tqdm(iterable)``; without it, call ``update`` yourself.
    enabled : bool
        The caller's own switch (e.g. ``--no-progress``); ``False`` always hides the bar.
    delay : float, optional
        Seconds before the bar is first drawn (tqdm's ``delay``; default ``DELAY``,
        read at call time): work that ends sooner leaves no trace, not even a
        finished bar.
    **kwargs
        Passed to ``tqdm.tqdm`` (``total``, ``desc``, ``unit``, ``initial``, ``leave`` …).

    Returns
    -------
    tqdm.tqdm
        Disabled (a no-op with the same methods) when not shown.
    """
    from tqdm import tqdm

    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, disable=not (enabled and show_progress()),
                delay=DELAY if delay is None else delay, **kwargs)


_ROLE = re.compile(r":(?:py:)?[a-z]+:`~?([^`<]*?)(?:\s*<[^>]*>)?`")
_LITERAL = re.compile(r"``(.+?)``")
_SINGLE = re.compile(r"(?<![`\w])`([^`]+)`(?![`\w])")


def terminal_text(doc: str | None) -> str:
    """A docstring as plain terminal text: no reST roles, literals or ``::`` markers.

    ``:func:`eelenv.posture.stability``` and ``:class:`~eelenv.Scene``` become the
    name (the last dotted part after ``~``), double and single back-quotes are
    dropped, and a paragraph ending in ``::`` ends in ``:``. Line breaks are kept
    (argparse re-wraps descriptions anyway).
    """
    if not doc:
        return ""
    import inspect

    text = inspect.cleandoc(doc)

    def role(m: re.Match[str]) -> str:
        name = m.group(1).strip()
        return name.rsplit(".", 1)[-1] if m.group(0).split("`", 1)[1].startswith("~") else name

    text = _ROLE.sub(role, text)
    text = _LITERAL.sub(r"\1", text)
    text = _SINGLE.sub(r"\1", text)
    text = re.sub(r"\s*::$", ":", text, flags=re.MULTILINE)
    return text
