"""Optimal posture control by direct collocation (docs/model.md §2.3–2.4).

The eel chooses its active moment M(σ) to hold a posture at least cost. With
state X = (x, y, θ, κ, κ', M, M') and control u = M'' the shape equation (E)
becomes the first-order system

    X' = (cos θ, sin θ, κ, κ', F(θ; Λ) − u, M', u),   F = Λ_B cos θ − Λ_D sin²θ,

and the problem is

    minimise  J[u] = ∫₀¹ j_R dσ + α (θ(1) − θ*)² [+ w_x (x(1) − x*)² + w_y (y(1) − y*)²]

    subject to  x(0) = y(0) = 0,  θ(0) = π/2,
                κ(1) = −M(1),  κ'(1) = −M'(1)         (moment- and force-free tip),
                |κ| ≤ 𝒦,  |M| ≤ ℳ,  |u| ≤ 𝒰              (any may be ∞),

with j_R = M² + εu² (``"effort"``, the paper's), M² (``"moment"``) or the
work-like Mκ (``"work"``). α = ∞ is the hard constraint θ(1) = θ*; ``head_x`` /
``head_y`` prescribe x(1), y(1) exactly (docs/model.md §2.4) or, with ``terminal_weights``,
through the soft terms in brackets.

The solver is four modules, each one job:

* :mod:`.collocation` — the Legendre collocation mesh (one control value per
  collocation point; docs/model.md §7: this converges much faster under mesh refinement
  than a piecewise-constant control);
* :mod:`.ocp` — the problem's data (:class:`~.ocp.ControlProblem`), the NLP built
  and cached once per structure, and one Ipopt solve from a given start;
* :mod:`.guesses` — starting points and the named guesses' landing paths;
* this module — :func:`optimal` (validate, then solve from a posture or a named
  guess) and :func:`optimal_sweep` (a warm-started
  :func:`~eelenv.posture.stepper.walk`).

casadi is imported only when an NLP is built or solved, so ``import eelenv``
stays light.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from ..validation import check_choice, check_finite, check_int
from .collocation import MAX_DEGREE, STATES, Mesh, collocation_tables
from .guesses import GUESSES, MAX_DRAG, reclining_shape, solve_from, solve_named, states_from_shape
from .model import Load
from .ocp import ControlProblem, clear_cache
from .result import Posture, SolverError
from .stepper import Branch, check_values, walk

__all__ = ["optimal", "optimal_sweep", "RUNNING_COSTS", "GUESSES", "MAX_DRAG",
           "SWEEP_PARAMETERS", "clear_cache", "Mesh", "STATES", "collocation_tables",
           "reclining_shape", "states_from_shape"]

RunningCost = Literal["moment", "effort", "work"]

RUNNING_COSTS = ("moment", "effort", "work")
SWEEP_PARAMETERS = ("drag", "buoyancy", "alpha", "target_angle", "moment_bound",
                    "curvature_bound", "control_bound", "eps")


def _problem(drag: object, buoyancy: object, *, target_angle: object, alpha: object,
             eps: object, curvature_bound: object, moment_bound: object,
             control_bound: object, intervals: object, degree: object,
             running_cost: object, head_x: object, head_y: object,
             terminal_weights: object, load: Any, ipopt_options: object) -> ControlProblem:
    """Validate the arguments of :func:`optimal` (``ValueError`` naming the argument)."""
    d = check_finite(drag, "drag", nonnegative=True)
    b = check_finite(buoyancy, "buoyancy")
    check_choice(running_cost, "running_cost", RUNNING_COSTS)
    hx = None if head_x is None else check_finite(head_x, "head_x")
    hy = None if head_y is None else check_finite(head_y, "head_y")
    if terminal_weights is not None and not isinstance(terminal_weights, Mapping):
        raise ValueError(f"terminal_weights must be a mapping {{'x': w_x, 'y': w_y}}, got "
                         f"{terminal_weights!r}")
    tw = dict(terminal_weights or {})
    for name in tw:
        if name not in ("x", "y"):
            raise ValueError(f"terminal_weights keys must be 'x' or 'y', got {name!r}")
        tw[name] = check_finite(tw[name], f"terminal_weights[{name!r}]", nonnegative=True)
    if "x" in tw and hx is None:
        raise ValueError("terminal_weights['x'] needs head_x (the target)")
    if "y" in tw and hy is None:
        raise ValueError("terminal_weights['y'] needs head_y (the target)")
    if ipopt_options is not None and not (isinstance(ipopt_options, Mapping) and all(
            isinstance(k, str) for k in ipopt_options)):
        raise ValueError(f"ipopt_options must be a mapping of Ipopt option names to values, "
                         f"got {ipopt_options!r}")
    if load is not None and not callable(getattr(load, "force", None)):
        raise ValueError("load must have a force(theta, xp) method")
    if isinstance(load, Load):
        d, b, load = load.drag, load.buoyancy, None  # parametrised, cached
    return ControlProblem(
        drag=d, buoyancy=b, target_angle=check_finite(target_angle, "target_angle"),
        alpha=check_finite(alpha, "alpha", nonnegative=True, allow_inf=True),
        eps=check_finite(eps, "eps", nonnegative=True),
        curvature_bound=check_finite(curvature_bound, "curvature_bound", nonnegative=True,
                                     allow_inf=True),
        moment_bound=check_finite(moment_bound, "moment_bound", nonnegative=True,
                                  allow_inf=True),
        control_bound=check_finite(control_bound, "control_bound", nonnegative=True,
                                   allow_inf=True),
        intervals=check_int(intervals, "intervals", 2, 100_000, exact=True),
        degree=check_int(degree, "degree", 1, MAX_DEGREE, exact=True),
        running_cost=str(running_cost),
        head_x=hx, head_y=hy, terminal_weights=tuple(tw.items()), load=load,
        ipopt_options=ipopt_options)  # type: ignore[arg-type]


def optimal(drag: float, buoyancy: float = 0.0, *, target_angle: float = math.pi,
            alpha: float = math.inf, eps: float = 0.01, curvature_bound: float = 28.0,
            moment_bound: float = math.inf, control_bound: float = 600.0,
            intervals: int = 100, degree: int = 3,
            guess: Literal["forward", "reclining"] | Posture = "forward",
            running_cost: RunningCost = "effort", head_x: float | None = None,
            head_y: float | None = None, terminal_weights: Mapping[str, float] | None = None,
            load: Any = None, ipopt_options: Mapping[str, Any] | None = None,
            raise_on_failure: bool = False) -> Posture:
    """Least-cost posture: minimise J[u] = ∫ j_R dσ + α (θ(1) − θ*)² (docs/model.md §2.3).

    Parameters
    ----------
    drag, buoyancy : float
        Λ_D ≥ 0 and Λ_B of F(θ) = Λ_B cos θ − Λ_D sin²θ. With a named guess
        Λ_D ≤ ``MAX_DRAG`` = 1e4: its landing path takes a warm step per 25 of Λ_D.
    target_angle : float
        θ*, the head angle aimed at (π: pointing upstream).
    alpha : float
        Weight α ≥ 0 of (θ(1) − θ*)²; ``math.inf`` imposes θ(1) = θ* exactly.
    eps : float
        ε ≥ 0 in j_R = M² + ε u².
    curvature_bound, moment_bound, control_bound : float
        𝒦, ℳ, 𝒰 ≥ 0 in |κ| ≤ 𝒦, |M| ≤ ℳ, |u| ≤ 𝒰 at every node (``inf``: no bound).
        Defaults are the paper's 𝒦 = 28, ℳ = ∞, 𝒰 = 600.
    intervals, degree : int
        Mesh: ``intervals`` ≥ 2 equal intervals, Legendre ``degree`` 1 … 9 (paper: 100 × 3).
    guess : {"forward", "reclining"} or Posture
        Starting point: a forward-leaning shape (x(1) < 0), a question-mark
        reclining shape (x(1) > 0), or a previous posture. A posture solved on the
        same structure warm-starts Ipopt from its primal and dual solution; one
        from another mesh is interpolated (primal only). A named guess lands on
        the paper's 100 × 3 mesh along its fixed path of warm steps
        (:func:`~eelenv.posture.guesses.landing` lists them) and is interpolated
        from there, so which solution it finds depends neither on the mesh nor on
        the linear algebra. The path taken is in ``stats.guess``; check
        ``posture.branch`` (small-Λ_D reclining guesses end forward: the downward
        sweep jumps to the forward branch between Λ_D = 50 and 40).
    running_cost : {"effort", "moment", "work"}
        j_R = M² + εu², M², or M κ (docs/model.md §2.4).
    head_x, head_y : float, optional
        Prescribed x(1), y(1): hard constraints, or soft targets when
        ``terminal_weights`` gives them a weight.
    terminal_weights : mapping, optional
        ``{"x": w_x, "y": w_y}``: adds w_x (x(1) − head_x)² + w_y (y(1) − head_y)²
        to J instead of the hard constraint for that coordinate.
    load : object, optional
        A general load with ``force(theta, xp)`` (e.g. a :class:`Load` or any
        object built on casadi-compatible ``xp.sin``/``xp.cos``); replaces
        Λ_B cos θ − Λ_D sin²θ. ``drag``/``buoyancy`` are still recorded in
        ``params`` (the stability analysis reads them).
    ipopt_options : mapping, optional
        Extra Ipopt options (each distinct set compiles its own solver).
    raise_on_failure : bool
        Raise :class:`~eelenv.posture.result.SolverError` instead of returning
        ``success=False``.

    Returns
    -------
    Posture
        ``kind="optimal"`` on the collocation nodes (base → head), with ``moment``,
        ``control``, ``cost`` = ``running_cost`` + ``terminal_cost``; ``at(s)``
        evaluates the collocation polynomials, ``quadrature @ f ≈ ∫ f``; ``stats``
        (:class:`~eelenv.posture.result.SolveStats`): Ipopt's statistics, timings,
        start; ``collocation``: the solution and multipliers later solves warm-start
        from. ``success``: Ipopt's Solve_Succeeded or Solved_To_Acceptable_Level.

    """
    t_start = time.perf_counter()
    problem = _problem(drag, buoyancy, target_angle=target_angle, alpha=alpha, eps=eps,
                       curvature_bound=curvature_bound, moment_bound=moment_bound,
                       control_bound=control_bound, intervals=intervals, degree=degree,
                       running_cost=running_cost, head_x=head_x, head_y=head_y,
                       terminal_weights=terminal_weights, load=load,
                       ipopt_options=ipopt_options)
    result = _solve_guess(problem, guess, drag)
    result = result.replace(solve_time=time.perf_counter() - t_start)
    if raise_on_failure and not result.success:
        raise SolverError(f"optimal control solve failed: {result.status}", result)
    return result


def _solve_guess(problem: ControlProblem, guess: Any, drag: float) -> Posture:
    """:func:`optimal`'s solve from its ``guess`` (a posture or a named one; ``drag``
    as given, for the message)."""
    if isinstance(guess, Posture):
        return solve_from(problem, guess)
    if isinstance(guess, str) and guess in GUESSES:
        if problem.drag > MAX_DRAG:
            raise ValueError(f"drag must be at most MAX_DRAG = {MAX_DRAG:g} with a named guess "
                             f"(its landing path takes a warm step per 25 of Λ_D; start "
                             f"from a Posture instead), got {drag!r}")
        return solve_named(problem, guess)
    raise ValueError(f"guess must be a Posture or one of {GUESSES}, got {guess!r}")


def optimal_sweep(parameter: str, values: Sequence[float], *,
                  guess: Literal["forward", "reclining"] | Posture = "forward",
                  stop_on_failure: bool = True, branch: str | None = None,
                  progress: bool = False, **fixed: Any) -> Branch:
    """Solve :func:`optimal` along ``values`` of one parameter, warm-starting each step.

    Each solve starts from the previous accepted posture (same structure: primal
    and dual warm start with a small barrier, docs/model.md §7), so the sweep follows one
    branch: a :func:`~eelenv.posture.stepper.walk`. Every point carries its label
    ``posture.branch``; where two consecutive accepted points differ in label (a
    jump to the other branch, e.g. past a fold) the change is in ``jumps``.

    Parameters
    ----------
    parameter : str
        One of ``SWEEP_PARAMETERS`` (drag, buoyancy, alpha, target_angle,
        moment_bound, curvature_bound, control_bound, eps).
    values : sequence of float
        Parameter values in sweep order (e.g. increasing Λ_D from small values
        for the forward branch, decreasing from 300 for the reclining one).
    guess : {"forward", "reclining"} or Posture
        Start of the first solve.
    stop_on_failure : bool
        Stop at the first rejected solve (it is included, ``success=False``);
        otherwise keep going from the last accepted posture.
    branch : {"forward", "reclining"}, optional
        Accept only postures with this label: a solve that lands on the other
        branch counts as a failure (a table that must stay on one branch).
    **fixed
        The other arguments of :func:`optimal` (``drag`` is required unless it
        is the swept parameter).

    Returns
    -------
    Branch
        One posture per attempted value, in order (``values``, ``notes``,
        ``jumps``, ``success``: every value solved and accepted).
    """
    check_choice(parameter, "parameter", SWEEP_PARAMETERS)
    if parameter in fixed:
        raise ValueError(f"{parameter!r} is swept; do not also pass it as fixed")
    if "guess" in fixed:
        raise ValueError("pass guess as the keyword argument of optimal_sweep")
    if parameter != "drag" and "drag" not in fixed:
        raise ValueError("drag must be given when it is not the swept parameter")
    if branch is not None and branch not in GUESSES:
        raise ValueError(f"branch must be None or one of {GUESSES}, got {branch!r}")
    vals = check_values(values)
    it: Sequence[float] = vals
    if progress:
        from tqdm import tqdm

        it = tqdm(vals, desc=f"optimal sweep in {parameter}")

    def solve(v: float, start: Any) -> Posture:
        kw = dict(fixed)
        kw[parameter] = v
        d = kw.pop("drag")
        return optimal(d, guess=start, **kw)

    def accept(p: Posture) -> bool:
        return bool(p.success) and (branch is None or p.branch == branch)

    return walk(solve, it, guess, parameter=parameter, label=f"optimal {parameter} sweep",
                accept=accept, jumped=lambda a, b: a.branch != b.branch, jump_angle=1.0,
                stop_on_failure=stop_on_failure)
