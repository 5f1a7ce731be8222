"""The typed errors of the baselines, below every controller so that any of them can
raise one (:mod:`eelenv.baselines.controllers` re-exports them)."""

from __future__ import annotations

__all__ = ["NotApplicable"]


class NotApplicable(ValueError):
    """The controller does not apply to this scene (a comparison row says n/a and why)."""
