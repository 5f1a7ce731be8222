"""The one continuation stepper: warm-started steps along a parameter, labelled points.

Every continuation in eelenv — the load homotopy of the equilibrium solver, natural
and arclength continuation of equilibria, the landing paths and sweeps of optimal
control, the paper's sweep lines and the quasi-static expert's table — is one of
two loops defined here:

* :func:`walk` — steps through *given* parameter values v₀, v₁, …; each solve is
  warm-started from the last accepted point, a rejected point may be retried from
  a fallback guess, and where consecutive accepted points differ in branch label
  (x(1) sign, docs/model.md §2.3) or in shape by more than a threshold the step is bisected
  (:func:`bisect_jump`) to locate the jump. Returns a :class:`Branch`.
* :func:`adaptive` — chooses the values itself: a :class:`StepRule` proposes the
  next value, grows the step after easy accepted steps, shrinks it after rejected
  ones and reports a stall (a fold, or a failure) when it becomes too small.

Both loops are generic in what a "solve" is: a function of (value, guess) that
returns a result with a ``success`` flag (and, for labels and jumps, a
:class:`~eelenv.posture.result.Posture`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..validation import check_finite
from .result import Posture

__all__ = ["Additive", "Branch", "Jump", "Outcome", "Relative", "StepRule", "adaptive",
           "bisect_jump", "check_step", "check_values", "shape_distance", "walk"]

Array = NDArray[np.float64]


# ----------------------------------------------------------------------------------
# The labelled result
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Jump:
    """A located change of branch between two accepted points of a :func:`walk`.

    ``before`` is the last point found on the old branch (at ``a``), ``after`` the
    first on the new one (at ``b``); ``step`` is the width of the coarse step the
    change was found in, ``distance`` = max over σ of |θ_after − θ_before|. The
    change is ``continuous`` when that distance is at most the jump threshold.
    """

    before: Any
    after: Any
    a: float
    b: float
    step: float
    distance: float
    continuous: bool
    label_flip: bool
    log: bool

    @property
    def location(self) -> float:
        return math.sqrt(self.a * self.b) if self.log else 0.5 * (self.a + self.b)

    def record(self) -> dict[str, Any]:
        """The JSON-able description of the sweeps (``from``, ``to``, ``interval``, …)."""
        return {"from": self.before.branch, "to": self.after.branch,
                "between": [self.a, self.b], "interval": sorted([self.a, self.b]),
                "location": self.location, "distance": self.distance,
                "continuous": self.continuous, "label_flip": self.label_flip,
                "step": self.step, "log": self.log}


@dataclass
class Branch:
    """Points found along one parameter, in the order they were solved.

    Attributes
    ----------
    parameter : str
        Name of the continued parameter.
    postures : list
        The results, one per attempted value (a :func:`walk` keeps rejected points
        too, flagged in ``notes``; :func:`~eelenv.posture.continuation` keeps only
        solutions).
    label : str
        Name of the sweep (e.g. ``"passive drag up"``).
    folds : list of float
        Parameter values where the branch turns back (arclength), or where natural
        continuation stalled without converging.
    jumps : list of Jump
        Located branch changes (:func:`walk` with jump detection).
    notes : list of dict
        Per point: ``refine`` (a bisection point), ``retried`` (solved again from
        the fallback guess), ``accepted``.
    success : bool
        True when the last value was reached.
    message : str
    """

    parameter: str
    postures: list[Any] = field(default_factory=list)
    label: str = ""
    folds: list[float] = field(default_factory=list)
    success: bool = False
    message: str = ""
    solve_time: float = 0.0
    method: str = "natural"
    jumps: list[Jump] = field(default_factory=list)
    notes: list[dict[str, bool]] = field(default_factory=list)
    points: list[float] = field(default_factory=list)

    def add(self, value: float, posture: Any, **note: bool) -> None:
        self.points.append(float(value))
        self.postures.append(posture)
        self.notes.append(note)

    def __len__(self) -> int:
        return len(self.postures)

    def __iter__(self) -> Iterator[Any]:
        return iter(self.postures)

    def __getitem__(self, i: int) -> Any:
        return self.postures[i]

    @property
    def values(self) -> Array:
        """Parameter value of each point."""
        if len(self.points) == len(self.postures):
            return np.array(self.points, dtype=float)
        return np.array([p.params[self.parameter] for p in self.postures], dtype=float)

    @property
    def last(self) -> Any:
        """The last accepted point that is not a bisection point (None if none)."""
        for p, note in zip(reversed(self.postures), reversed(self.notes)):
            if note.get("accepted", True) and not note.get("refine", False):
                return p
        return None

    @property
    def labels(self) -> list[str]:
        """Per-point branch label: "forward" or "reclining"."""
        return [p.branch for p in self.postures]

    @property
    def admissible(self) -> NDArray[np.bool_]:
        return np.array([p.admissible for p in self.postures], dtype=bool)

    def _changes(self, flags: Sequence[object]) -> list[float]:
        v = self.values
        return [0.5 * (v[i] + v[i + 1]) for i in range(len(flags) - 1)
                if flags[i] != flags[i + 1]]

    @property
    def label_changes(self) -> list[float]:
        """Parameter values (midpoints) where the forward/reclining label flips."""
        return self._changes(self.labels)

    @property
    def admissibility_changes(self) -> list[float]:
        """Parameter values (midpoints) where admissibility is lost or regained."""
        return self._changes(list(self.admissible))

    def table(self) -> dict[str, Array]:
        """Columns for plotting or saving: one entry per point."""
        return {
            self.parameter: self.values,
            "head_angle": np.array([p.head_angle for p in self]),
            "head_x": np.array([p.head_x for p in self]),
            "head_height": np.array([p.head_height for p in self]),
            "effective_length": np.array([p.effective_length for p in self]),
            "drag_force": np.array([p.drag_force for p in self]),
            "admissible": self.admissible,
        }


# ----------------------------------------------------------------------------------
# Input checks shared by the continuation front ends
# ----------------------------------------------------------------------------------
def check_values(values: object, name: str = "values") -> list[float]:
    """A non-string sequence of finite-or-infinite reals (``ValueError`` naming it)."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise ValueError(f"{name} must be a sequence of numbers, got {values!r}")
    return [check_finite(v, f"{name}[{i}]", allow_inf=True) for i, v in enumerate(values)]


def check_step(value: object, name: str) -> float | None:
    """None, or a finite step > 0 (``ValueError`` naming ``name``)."""
    if value is None:
        return None
    v = check_finite(value, name)
    if not v > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def shape_distance(a: Posture, b: Posture) -> float:
    """max over σ of |θ_a − θ_b| (on the shared nodes, else on 201 points)."""
    ta, tb = np.asarray(a.theta), np.asarray(b.theta)
    if ta.shape != tb.shape:
        s = np.linspace(0.0, 1.0, 201)
        ta, tb = a.at(s).theta, b.at(s).theta
    return float(np.max(np.abs(ta - tb)))


# ----------------------------------------------------------------------------------
# Given values: walk
# ----------------------------------------------------------------------------------
def _ok(p: Any) -> bool:
    return bool(p.success)


def walk(solve: Callable[[float, Any], Any], values: Sequence[float], start: Any, *,
         parameter: str, label: str = "", accept: Callable[[Any], bool] = _ok,
         retry: Callable[[Any], Any] | None = None,
         jumped: Callable[[Any, Any], bool] | None = None,
         refine: float = 0.0, log: bool = False, jump_angle: float = math.inf,
         stop_on_failure: bool = True, max_failures: int | None = None) -> Branch:
    """Solve at each of ``values`` in order, each warm-started from the last accepted point.

    Parameters
    ----------
    solve : callable
        ``solve(value, guess) -> result`` with ``result.success``.
    values : sequence of float
    start : object
        Guess of the first solve (and of every solve until one is accepted).
    accept : callable
        Whether a result is kept as the new warm start (default: its ``success``).
    retry : callable, optional
        ``retry(last) -> guess``: after a rejected warm solve (with an accepted
        point before it), solve once more from this guess (e.g. the branch label of
        the last point, a cold start); the retry replaces the point if accepted.
    jumped : callable, optional
        ``jumped(last, new) -> bool`` for two consecutive accepted points; when True
        the step is bisected by :func:`bisect_jump` (to width ``refine``, in
        log10(value) when ``log``) and the :class:`Jump` recorded.
    stop_on_failure : bool
        Stop at the first rejected point (kept, flagged ``accepted=False``;
        ``success`` is then False). Otherwise go on from the last accepted point,
        stopping after ``max_failures`` consecutive rejected points.

    Returns
    -------
    Branch
        Every attempted point in solve order (bisection points ``refine=True``
        before the point that triggered them); ``success`` when every value was
        attempted and the last one accepted (True for no values).
    """
    branch = Branch(parameter=parameter, label=label, method="walk")
    last: Any = None
    last_v = math.nan
    consecutive = 0
    for v in values:
        p = solve(v, last if last is not None else start)
        retried = False
        if not accept(p) and last is not None and retry is not None:
            p2 = solve(v, retry(last))
            retried = True
            if accept(p2):
                p = p2
        if not accept(p):
            branch.add(v, p, refine=False, retried=retried, accepted=False)
            consecutive += 1
            if stop_on_failure:
                branch.message = f"rejected at {parameter}={v:g}"
                return branch
            if max_failures is not None and consecutive >= max_failures:
                branch.message = (f"{consecutive} consecutive failures, stopped at "
                                  f"{parameter}={v:g}")
                return branch
            continue
        consecutive = 0
        if last is not None and jumped is not None and jumped(last, p):
            branch.jumps.append(bisect_jump(solve, last, last_v, p, v, branch, log=log,
                                            refine=refine, jump_angle=jump_angle,
                                            retry=retry))
        branch.add(v, p, refine=False, retried=retried, accepted=True)
        last, last_v = p, v
    branch.success = not branch.notes or branch.notes[-1]["accepted"]
    if not branch.notes:
        branch.message = "no values to solve"
    elif branch.success:
        branch.message = f"reached {parameter}={last_v:g} in {len(values)} steps"
    else:
        branch.message = f"the last value of {parameter} was rejected"
    return branch


def bisect_jump(solve: Callable[[float, Any], Any], lo: Posture, a: float, hi: Posture,
                b: float, branch: Branch, *, log: bool, refine: float, jump_angle: float,
                retry: Callable[[Any], Any] | None = None) -> Jump:
    """Bisect [a, b] (lo at a, hi at b) to the last point that stays on lo's branch.

    Each midpoint is warm-started from ``lo``, so the refinement follows the old
    branch as far as it goes; a failed midpoint is retried from ``retry(lo)`` and,
    if still failed, the interval shrinks from the new-branch end. When the labels
    of lo and hi differ the side is decided by the label, otherwise by which of
    the two shapes is nearer. Midpoints are added to ``branch`` (``refine=True``).
    """
    def width(x: float, y: float) -> float:
        return abs(math.log10(y / x)) if log else abs(y - x)

    step = width(a, b)
    label_flip = lo.branch != hi.branch
    while refine > 0 and width(a, b) > refine:
        m = math.sqrt(a * b) if log else 0.5 * (a + b)
        p = solve(m, lo)
        if not p.success and retry is not None:
            p2 = solve(m, retry(lo))
            p = p2 if p2.success else p
        if not p.success:  # cannot tell the side: shrink from the new-branch end
            branch.add(m, p, refine=True, retried=True, accepted=False)
            b = m
            continue
        branch.add(m, p, refine=True, retried=False, accepted=True)
        if label_flip:
            same = p.branch == lo.branch
        else:
            same = shape_distance(p, lo) < shape_distance(p, hi)
        if same:
            lo, a = p, m
        else:
            hi, b = p, m
    d = shape_distance(lo, hi)
    return Jump(before=lo, after=hi, a=a, b=b, step=step, distance=d,
                continuous=bool(d <= jump_angle), label_flip=label_flip, log=log)


# ----------------------------------------------------------------------------------
# Chosen values: adaptive steps
# ----------------------------------------------------------------------------------
class StepRule:
    """Proposes the next parameter value and adapts the step (see :func:`adaptive`)."""

    def trial(self, value: float) -> float:
        raise NotImplementedError

    def accepted(self, value: float, easy: bool) -> None:
        raise NotImplementedError

    def rejected(self, value: float) -> bool:
        """Shrink the step after a rejected trial; True when it is too small (stall)."""
        raise NotImplementedError


class Additive(StepRule):
    """v → v ± h towards ``stop``, landing on it exactly; h ← min(grow·h, max_step)
    after an easy step, h ← shrink·h after a rejected one, stall when h < min_step.
    The step is cut to the distance left, and stays cut."""

    def __init__(self, start: float, stop: float, *, step: float, min_step: float,
                 max_step: float, grow: float = 1.6, shrink: float = 0.5) -> None:
        self.stop, self.h, self.min_step, self.max_step = stop, step, min_step, max_step
        self.sgn = 1.0 if stop > start else -1.0
        self.grow, self.shrink = grow, shrink

    def trial(self, value: float) -> float:
        self.h = min(self.h, abs(self.stop - value))
        if abs(self.stop - value) <= self.h * (1 + 1e-12):
            return self.stop
        return value + self.sgn * self.h

    def accepted(self, value: float, easy: bool) -> None:
        if easy:
            self.h = min(self.h * self.grow, self.max_step)

    def rejected(self, value: float) -> bool:
        self.h *= self.shrink
        return self.h < self.min_step


class Relative(StepRule):
    """Geometric steps up to ``stop`` (> 0): v → min(stop, r·v), the first trial from
    v = 0 being ``first``; r ← min(grow·r, max_ratio) after an easy step,
    r − 1 ← shrink·(r − 1) after a rejected one (from 0: the first trial shrinks by
    ``shrink`` too), stall when r − 1 < min_excess."""

    def __init__(self, first: float, stop: float = 1.0, *, ratio: float = 2.0,
                 max_ratio: float = 4.0, grow: float = 1.5, shrink: float = 0.5,
                 min_excess: float = 1e-6) -> None:
        self.next, self.stop, self.ratio, self.max_ratio = first, stop, ratio, max_ratio
        self.grow, self.shrink, self.min_excess = grow, shrink, min_excess

    def trial(self, value: float) -> float:
        return self.next

    def accepted(self, value: float, easy: bool) -> None:
        if easy:
            self.ratio = min(self.ratio * self.grow, self.max_ratio)
        self.next = min(self.stop, value * self.ratio)

    def rejected(self, value: float) -> bool:
        self.ratio = 1.0 + self.shrink * (self.ratio - 1.0)
        self.next = value * self.ratio if value > 0 else self.shrink * self.next
        return self.ratio < 1.0 + self.min_excess


@dataclass(frozen=True)
class Outcome:
    """How :func:`adaptive` ended: ``"reached"``, ``"stalled"`` or ``"limit"``."""

    status: str
    value: float
    attempts: int
    accepted: int


def adaptive(attempt: Callable[[float, float], tuple[bool, bool]], start: float,
             stop: float, rule: StepRule, *, max_accepted: int | None = None,
             max_attempts: int | None = None) -> Outcome:
    """Step from ``start`` to ``stop`` with values proposed by ``rule``.

    ``attempt(value, trial) -> (accepted, easy)`` solves at ``trial`` warm-started
    from the state at ``value`` and keeps the state when it accepts it (it owns
    the state: a Newton unknown, a posture, a branch). After an accepted step that
    reaches ``stop`` the walk ends (``"reached"``); after an easy one the rule
    grows the step; after a rejected one it shrinks it, and a step below the rule's
    minimum ends the walk (``"stalled"``: a fold, or a failure to converge). At most
    ``max_accepted`` accepted steps and ``max_attempts`` attempts (``"limit"``).
    """
    value, tries, acc = start, 0, 0
    while ((max_accepted is None or acc < max_accepted)
           and (max_attempts is None or tries < max_attempts)):
        trial = rule.trial(value)
        tries += 1
        ok, easy = attempt(value, trial)
        if ok:
            value, acc = trial, acc + 1
            if value == stop:
                return Outcome("reached", value, tries, acc)
            rule.accepted(value, easy)
        elif rule.rejected(value):
            return Outcome("stalled", value, tries, acc)
    return Outcome("limit", value, tries, acc)
