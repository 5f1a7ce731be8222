"""Starting points of the optimal-control solve, and the named landing paths.

A start is a consistent state and control on the mesh (:func:`states_from_shape`:
any smooth θ(σ) fixes M and u through the equations), a previous posture
(primal-dual warm start on the same structure, interpolation otherwise) or a
named guess:

* ``"forward"`` — the proprioceptive shape at Λ̄_D = min(Λ_D, 25) (x(1) < 0);
* ``"reclining"`` — a question mark that leans downstream and curls back (x(1) > 0).

Several local optima exist at large Λ_D, and where Ipopt lands from a rough shape
depends on the mesh and even on the sparse pivoting order. A named guess
therefore lands on the paper's 100 × 3 mesh along a fixed path (:func:`landing`:
forward, warm steps up in Λ_D from 25, the branch an upward sweep follows, docs/model.md
§2.3; reclining, a cold solve from the question mark, with fallbacks) and other
meshes are interpolated from that landing (:func:`solve_named`). Every path is a
:func:`~eelenv.posture.stepper.walk`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import spectral
from .collocation import NX, Mesh
from .equilibrium import proprioceptive
from .model import BASE_ANGLE, holding_moment
from .ocp import ControlProblem, Start, compiled, solve
from .result import Posture
from .stepper import walk

__all__ = ["GUESSES", "PRESOLVE_MESH", "MAX_DRAG", "initial_guess", "landing",
           "reclining_shape", "solve_from", "solve_named", "states_from_shape"]

Array = NDArray[np.float64]

GUESSES = ("forward", "reclining")
#: Cold solves on other meshes first land on this one (the paper's).
PRESOLVE_MESH = (100, 3)
#: Λ_D where the forward landing path starts, and its largest warm step.
_FORWARD_START = 25.0
_RECLINING_START = 300.0
_LANDING_STEP = 25.0
_ALPHA_START = 1e4
#: Largest Λ_D of a named guess: the forward landing path takes ⌈(Λ_D − 25)/25⌉
#: warm steps (400 at this bound), so its cost grows with Λ_D.
MAX_DRAG = 1e4
_GUESS_N = 64


def states_from_shape(theta: Callable[[Array], Array], force: Callable[[Array], Array],
                      sigma: Array) -> tuple[Array, Array]:
    """States (size, 7) and control at ``sigma`` that hold a given shape θ(σ).

    Any smooth θ satisfies the dynamics and the tip conditions exactly with

        M = R R F(θ) − κ (:func:`~eelenv.posture.model.holding_moment`),
        M'(σ) = −κ'(σ) − ∫_σ¹ F(θ) ds,   u = M'',

    so a shape alone makes a consistent initial guess. Computed on a Chebyshev
    grid (n = 64) and interpolated to ``sigma``.
    """
    n = _GUESS_N
    s = spectral.nodes(n)
    Dm = spectral.differentiation_matrix(n)
    Q = spectral.integration_matrix(n)
    R = spectral.tail_integration_matrix(n)
    th = np.asarray(theta(s), dtype=float)
    ka = Dm @ th
    dka = Dm @ ka
    F = np.asarray(force(th), dtype=float)
    dm = -dka - R @ F
    mo = holding_moment(F, ka)
    u = Dm @ dm
    table = np.column_stack([Q @ np.cos(th), Q @ np.sin(th), th, ka, dka, mo, dm, u])
    vals = spectral.interpolation_matrix(n, sigma) @ table
    return vals[:, :NX], vals[:, NX]


def _arc(angle: float) -> Callable[[Array], Array]:
    return lambda s: BASE_ANGLE + (angle - BASE_ANGLE) * s


def reclining_shape(s: Array, lean: float = 1.2, curl: float = 6.0,
                    angle: float = math.pi) -> Array:
    """A question-mark θ(σ): leans downstream, then curls back to θ(1) = ``angle``.

    θ = π/2 − lean·σ + (angle − π/2 + lean)·σ^curl; with the defaults the body
    bends towards +x (θ ≈ 0.3 near σ ≈ 0.7) and the head ends upstream at
    x(1) > 0.
    """
    s = np.asarray(s, dtype=float)
    return BASE_ANGLE - lean * s + (angle - BASE_ANGLE + lean) * s ** curl


def initial_guess(guess: Any, problem: ControlProblem, structure: tuple) -> Start:
    """The start of a solve of ``problem`` (compiled as ``structure``) from ``guess``.

    Duals only for a posture solved on the same structure; a posture from another
    mesh is interpolated (primal only), one of another kind gives its shape; a
    named guess gives its shape, bent to reach a prescribed head.
    """
    mesh: Mesh = problem.mesh
    sigma = mesh.sigma
    ic = mesh.collocation_index
    force = problem.force()
    if isinstance(guess, Posture):
        sol = guess.collocation
        if sol is not None and sol.structure == structure:
            return Start(np.array(sol.w), np.array(sol.lam_x), np.array(sol.lam_g),
                         "warm start from a posture on the same mesh (primal and dual)")
        if sol is not None:
            old: Mesh = sol.mesh
            X = old.interpolate(np.asarray(sol.states), sigma)
            u = old.interpolate_control(np.asarray(sol.controls), sigma[ic])
            how = f"interpolated from a {old.intervals}×{old.degree} optimal posture"
        else:
            X, uall = states_from_shape(lambda s: guess.at(s).theta, force, sigma)
            u = uall[ic]
            how = f"shape of a {guess.kind} posture"
    else:
        target = problem.target_angle
        if guess == "forward":
            shape = _forward_shape(min(problem.drag, 25.0), problem.buoyancy, target)
            how = "forward: proprioceptive shape at Λ̄_D = min(Λ_D, 25)"
        else:
            shape = lambda s: reclining_shape(s, angle=target)  # noqa: E731
            how = "reclining: question-mark shape"
        if problem.head_x is not None or problem.head_y is not None:
            shape, fit = _head_shape(shape, target, (problem.head_x, problem.head_y))
            how += f", bent by a sin(πσ) + b sin(2πσ) to reach the head (miss {fit:.1e})"
        X, uall = states_from_shape(shape, force, sigma)
        u = uall[ic]
    # vec of the (7, m) casadi matrix is node by node: the row-major ravel of X.
    return Start(np.concatenate([X.ravel(), u]), None, None, how)


def solve_from(problem: ControlProblem, guess: Any) -> Posture:
    """One Ipopt solve of ``problem`` from ``guess`` (a posture or a named shape)."""
    nlp, hit = compiled(problem)
    return solve(problem, initial_guess(guess, problem, nlp.key), nlp, hit)


def _head_shape(shape: Callable[[Array], Array], target: float,
                head: tuple[float | None, float | None]) -> tuple[Callable[[Array], Array], float]:
    """Add a sin(πσ) + b sin(2πσ) to θ (ends unchanged) so the head reaches (x*, y*).

    (a, b) minimise the head miss by least squares from a few starts; the best fit
    is returned with its miss distance.
    """
    from scipy.optimize import least_squares

    n = _GUESS_N
    s = spectral.nodes(n)
    wq = spectral.quadrature_weights(n)
    base = np.asarray(shape(s), dtype=float)
    hx, hy = head

    def bent(c: Array, ss: Array, b0: Array) -> Array:
        return b0 + c[0] * np.sin(np.pi * ss) + c[1] * np.sin(2 * np.pi * ss)

    def miss(c: Array) -> Array:
        th = bent(c, s, base)
        r = []
        if hx is not None:
            r.append(wq @ np.cos(th) - hx)
        if hy is not None:
            r.append(wq @ np.sin(th) - hy)
        return np.array(r + [1e-3 * c[0], 1e-3 * c[1]])

    best = None
    for c0 in ((0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.5), (0.0, -1.5)):
        r = least_squares(miss, np.array(c0))
        if best is None or r.cost < best.cost:
            best = r
    c = best.x
    fit = float(np.linalg.norm(best.fun[:-2]))
    return (lambda ss: bent(c, np.asarray(ss), np.asarray(shape(ss), dtype=float))), fit


def _forward_shape(drag: float, buoyancy: float, target: float) -> Callable[[Array], Array]:
    try:
        p = proprioceptive(drag, max(min(buoyancy, 40.0), -40.0), tip_angle=target)
    except ValueError:
        p = None
    if p is not None and p.success and p.head_x < 0:
        return lambda s: p.at(s).theta
    return _arc(target)


# ----------------------------------------------------------------------------------
# Landing paths
# ----------------------------------------------------------------------------------
def _walk_in(problem: ControlProblem, name: str, values: Any, start: Posture
             ) -> Posture | None:
    """Warm steps from ``start`` through ``values`` of ``name``; None on a failure."""
    b = walk(lambda v, g: solve_from(problem.replace(**{name: float(v)}), g), values, start,
             parameter=name, label=f"landing in {name}")
    return b.last if b.success else None


def _drag_steps(d0: float, drag: float) -> Array:
    """Warm steps of ≤ 25 in Λ_D from d0 (excluded) to ``drag``."""
    n = max(1, math.ceil(abs(drag - d0) / _LANDING_STEP))
    return np.linspace(d0, drag, n + 1)[1:]


def _alpha_steps(alpha: float) -> list[float]:
    """α from 1e4 (included: the released solve starts there) down to α, factor ≤ 10."""
    n = max(1, math.ceil(math.log10(max(_ALPHA_START / max(alpha, 1e-12), 1.0))))
    return [float(a if a > 1e-12 else alpha)
            for a in np.geomspace(_ALPHA_START, max(alpha, 1e-12), n + 1)]


def landing(problem: ControlProblem, guess: str) -> tuple[Posture, str]:
    """Solve a named guess along its fixed path (on ``problem``'s mesh). Returns
    (posture, path).

    Cold solves from a rough shape at large Λ_D land on one of several local
    optima depending on details (mesh, pivoting order); continuation is what
    defines the branches (docs/model.md §2.3), so it is used where it matters:

    * forward (Λ_D > 25, built-in load): cold at Λ_D = 25, then warm steps of ≤ 25
      in Λ_D up to Λ_D;
    * reclining with a soft head angle: land with θ(1) = θ* held, then warm steps down
      in α from 1e4 (factor ≤ 10), whatever a cold solve would find;
    * otherwise a cold solve from the shape; for reclining, if that lands elsewhere
      below Λ_D = 300: the question mark at 300, then warm steps of ≤ 25 down in Λ_D.

    A path that fails falls through to the next (the cold solve last), and the path
    taken is returned.
    """
    drag = problem.drag
    if guess == "forward" and drag > _FORWARD_START and problem.load is None:
        start = solve_from(problem.replace(drag=_FORWARD_START), "forward")
        if start.success:
            p = _walk_in(problem, "drag", _drag_steps(start.drag, drag), start)
            if p is not None:
                return p, (f"forward: proprioceptive shape at Λ_D = {_FORWARD_START:g}, "
                           f"then warm steps of ≤ {_LANDING_STEP:g} in Λ_D up to {drag:g}")
    if guess == "reclining" and not problem.hard_angle:
        # With a soft head angle the reclining branch is the continuation of the
        # hard-angle optimum: land with θ(1) = θ* held, then release it (α from 1e4 down
        # in warm steps). A cold solve lands on whichever local optimum the solver's
        # version finds (at Λ_D = 300, α = 10: the forward branch with casadi 3.8.1, a
        # reclining-signed one of cost 70 with 3.8.2, against the branch's 396).
        hard, _ = landing(problem.replace(alpha=math.inf), "reclining")
        if hard.success and hard.branch == "reclining":
            p = _walk_in(problem, "alpha", _alpha_steps(problem.alpha), hard)
            if p is not None:
                return p, (f"reclining: landed with θ(1) = θ* held, then warm steps "
                           f"down in α from {_ALPHA_START:g} to {problem.alpha:g}")
    direct = solve_from(problem, guess)
    how = direct.stats.guess if direct.stats is not None else guess
    landed = direct.success and direct.branch == "reclining"
    if (guess == "reclining" and drag < _RECLINING_START and problem.load is None
            and not landed):
        start = solve_from(problem.replace(drag=_RECLINING_START), "reclining")
        if start.success and start.branch == "reclining":
            p = _walk_in(problem, "drag", _drag_steps(start.drag, drag), start)
            if p is not None:
                return p, (f"reclining: question mark at Λ_D = {_RECLINING_START:g}, then "
                           f"warm steps of ≤ {_LANDING_STEP:g} in Λ_D down to {drag:g}")
    return direct, how


def solve_named(problem: ControlProblem, guess: str) -> Posture:
    """Solve ``problem`` from a named guess: land on the paper's mesh along the fixed
    path (:func:`landing`), then, on another mesh, solve from that landing
    (interpolated). ``stats.guess`` tells the path; ``stats.presolve_*`` its cost."""
    paper = problem.replace(intervals=PRESOLVE_MESH[0], degree=PRESOLVE_MESH[1])
    presolve, path = landing(paper, guess)
    assert presolve.stats is not None
    if (problem.intervals, problem.degree) == PRESOLVE_MESH:
        return presolve.replace(stats=replace(presolve.stats, guess=path, presolve_time=0.0,
                                              presolve_build_time=0.0))
    p = solve_from(problem, presolve if presolve.success else guess)
    assert p.stats is not None
    how = p.stats.guess
    if presolve.success:
        how = (f"{how} (presolved on {PRESOLVE_MESH[0]}×{PRESOLVE_MESH[1]} in "
               f"{presolve.solve_time:.3g} s: {path})")
    return p.replace(stats=replace(p.stats, guess=how, presolve_time=presolve.solve_time,
                                   presolve_build_time=presolve.stats.build_time))
