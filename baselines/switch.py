"""The Switch rung's expert: an optimal transition in time, tracked (rung 6).

The episode starts on the reclining optimum (the scene's base, c_ref = its cost
rate) and the cheap forward branch must be reached. Two parts:

1. :func:`transition_plan`, the feasibility proof: a time-dependent optimal-control
   problem on the env's own nonlinear step (:func:`~eelenv.dynamics.step_model.casadi_step`,
   ETD2RK), solved once per scene with Ipopt (multiple shooting)::

       min_{a_0 … a_{N−1}}  [Σ_{j<N} c(x_{j+1}, a_j) + (T − N) c(x_N, a_{N−1})] / (T c_ref)
       s.t.  x_0 = 0 (the reclining base),  x_{j+1} = f(x_j, a_j, d̄),  |a_j| ≤ 1,
             y_j(σᵢ) = ∫₀^σᵢ sin θ_j ≥ m σᵢ   (above the seabed, margin m),
             x_N = f(x_N, a_{N−1}, d̄)        (the plan ends at rest),

   over the episode's T = horizon steps (the plan's last state is held for the
   rest), with c the env's cost rate after the step (c₀ + 2g·a + aᵀHa + w(h₀ + x₊(1))²,
   :func:`~eelenv.baselines.expert.cost_terms`) and d̄ = E[d] = a_f² the mean drag
   factor of the flow. Solved to its optimum (:func:`solve_transition`: a first
   solve to :data:`FIRST_TOL`, then a polish to :data:`POLISH_TOL`; the objective's
   valley is flat, so a path stopped at tol 1e-6 may lie 5e-2 rad from it). The
   rung's plan ships (:data:`SHIPPED_PLAN`, the one the shipped references tracked);
   any other is cached on disk
   (``switch-plan-<key>.npz``, hash-checked). Its status is part of the plan: a
   failed solve is reported, never used silently.

2. :class:`SwitchExpert`: the plan tracked by time-varying LQR on the env's step
   linearised along it (:func:`~eelenv.dynamics.step_model.step_sensitivities`), with
   the observed flow fed forward, then LQR about the plan's end equilibrium; the
   state comes from the :class:`~eelenv.baselines.expert.Expert`'s EKF on the
   env's nonlinear step (it is an :class:`Expert` whose control law is replaced).
   Per step and copy k inputs: a gain product, so 32 episodes take seconds.

The tracking problem at step j, with δx = x − X_j, δa = a − A_j, δd = d − d̄::

    δx₊ = A_j δx + B_j δa + F_j δd,    ℓ_j = δx₊ᵀ Q δx₊ + δaᵀ R δa,
    S = Q + P_{j+1},   δa = −(R + B_jᵀ S B_j)⁻¹ B_jᵀ S (A_j δx + F_j δd),
    P_j = A_jᵀ S A_j − A_jᵀ S B_j (R + B_jᵀ S B_j)⁻¹ B_jᵀ S A_j,

P_N from the same recursion at the end point (iterated to convergence), Q the
Expert's state weight (head angle + β∫δθ²), R = H + ρI with H the actuation
Hessian (:data:`SHAPE_WEIGHT` β, :data:`ACTION_WEIGHT` ρ).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import eelenv
from eelenv.cache import key_of
from eelenv.dynamics.outcome import drag_factor
from eelenv.dynamics.step_model import casadi_namespace, casadi_step, step_sensitivities
from eelenv.dynamics.task import TaskDynamics, build_task
from eelenv.validation import check_int

from .controllers import quiet_stdout
from .expert import Expert
from .model import cost_terms

Array = NDArray[np.float64]

__all__ = ["ACTION_WEIGHT", "FIRST_TOL", "PLAN_STEPS", "PLAN_SUBSTEPS", "PLAN_THREADS",
           "POLISH_MAX_ITER", "POLISH_OPTIONS", "POLISH_TOL", "SEABED_MARGIN", "SHAPE_WEIGHT",
           "SHIPPED_PLAN",
           "SwitchExpert", "TransitionPlan", "plan_cost", "plan_nlp", "plan_start", "plan_task",
           "polish_plan", "rung_expert", "solve_plan", "solve_transition", "transition_plan"]

#: Steps of the planned transition (0.5 time units at dt = 0.005): 60 steps end at
#: rest in a costlier equilibrium; 100 reach the cheapest one found (measured, see
#: docs/ladder-switch.md).
PLAN_STEPS = 100
#: ETD2RK sub-steps of the plan's model (the env refines its own steps by error
#: control; the plan's rollout must be as accurate, docs/ladder-switch.md).
PLAN_SUBSTEPS = 4
#: ρ of the tracking's action weight R = H + ρI. H alone has near-null directions
#: (8 overlapping actuators: eigenvalues 0 … 3e3) along which the gains grow large
#: and the clip then breaks the balance of the combination (measured: diverged).
#: With SHAPE_WEIGHT, tuned on the training seeds 0–15 over β ∈ {1e2, 1e3, 1e4} ×
#: ρ ∈ {1e2, 3e2, 1e3} (survival 0.94, cost rate 0.44; β = 1e3: 0.75, 0.94).
ACTION_WEIGHT = 1000.0
#: β of the tracking's state weight (with ACTION_WEIGHT).
SHAPE_WEIGHT = 1e4
#: m of the plan's seabed constraint y(σᵢ) ≥ m σᵢ (the base has y/σ ≥ 0.2).
SEABED_MARGIN = 0.18
#: The Switch rung's plan as shipped (read when its key is this problem's, before the
#: cache): the plan the shipped references tracked, so that every machine tracks it
#: without solving it, and a plan cached by another state of the planner under
#: the same key (the key holds the problem's fields, not the code) is not read instead.
SHIPPED_PLAN = Path(eelenv.__file__).resolve().parent / "data" / "switch_plan.npz"
#: Bump when the plan's problem or its solve changes (invalidates cached plans). 5: the
#: converged optimum (a first solve, then a polish to POLISH_TOL); 4 was Ipopt's
#: stopping point at tol 1e-6, 5.1e-2 rad from that optimum.
_PLAN_FORMAT = 5
#: Ipopt's tolerance of the plan's first solve (from :func:`plan_start`, Ipopt's
#: default options otherwise). Its first ~90 iterations follow the central path to
#: the optimum's neighbourhood; to tol 1e-6 it then converges linearly for ~180
#: more in the objective's flat valley (275 in all, about a minute here). Stopped
#: at 1e-4, the polish takes over.
FIRST_TOL = 1e-4
#: Threads of the plan's step map (CasADi's "thread" map; the machines have 2 cores).
PLAN_THREADS = 2
#: Ipopt's tolerance of the polish (:func:`polish_plan`): two paths to the optimum agree
#: in the mean cost to 3e-8 at this tolerance (tools/switch_plan.py).
POLISH_TOL = 1e-8
#: Ipopt's iteration limit of the polish (measured: 19–36 iterations from a first solve).
POLISH_MAX_ITER = 200


@dataclass(frozen=True, eq=False)
class TransitionPlan:
    """An open-loop transition of the nominal flow (see the module docstring).

    Attributes
    ----------
    X : ndarray (N + 1, n)
        δθ along the plan (X[0] = 0, the base).
    A : ndarray (N, k)
        Actions.
    cost : ndarray (N,)
        c(x_{j+1}, a_j)/c_ref along the plan.
    success : bool
        Ipopt's success flag. status : str (its return status).
    iterations : int
    seconds : float
        Solve time (0 when read from the cache).
    d : float
        The drag factor assumed (E[d]).
    """

    X: Array
    A: Array
    cost: Array
    success: bool
    status: str
    iterations: int
    seconds: float
    d: float

    @property
    def steps(self) -> int:
        return int(self.A.shape[0])


def plan_task(task: TaskDynamics) -> TaskDynamics:
    """The scene's task with the plan's fixed sub-steps (no error control)."""
    sc = task.scene.replace(dynamics="nonlinear", substeps=PLAN_SUBSTEPS, substep_tol=None)
    return task if sc == task.scene else build_task(sc, base=task.base)


def plan_cost(task: TaskDynamics, X: Array, A: Array) -> Array:
    """c(x_{j+1}, a_j)/c_ref of a trajectory: the env's cost rate (StepOutcome's
    terms) of the posture after each step, normalised as the reward is."""
    Ha, g, _ = cost_terms(task)
    sc = task.scene
    act = task.cost_moment0 + 2.0 * A @ g + np.einsum("jk,kl,jl->j", A, Ha, A)
    head = task.head0 + X[1:, -1]
    return (act + sc.angle_weight * head**2) / task.cost_ref


def _plan_key(task: TaskDynamics, steps: int) -> str:
    sc = task.scene
    fields = ("drag", "buoyancy", "eps", "actuators", "actuator_width", "actuator_scale",
              "n", "dt", "angle_weight", "flow_amplitude", "target_angle")
    payload = {"format": _PLAN_FORMAT, "base": sc.base_key(), "steps": steps,
               "margin": SEABED_MARGIN,
               "substeps": PLAN_SUBSTEPS, **{f: repr(getattr(sc, f)) for f in fields}}
    return key_of(payload)


def transition_plan(task: TaskDynamics, steps: int = PLAN_STEPS, *, use_cache: bool = True,
                    max_iter: int = 1000) -> TransitionPlan:
    """The optimal transition of ``steps`` steps from the base (module docstring).

    Cached on disk by the fields that define it (:func:`eelenv.cache.cached`): a cached
    file that fails its hash, is stored under another key (a plan of another scene
    copied to this name) or has other shapes is re-solved with a
    :class:`RuntimeWarning`. A failed solve is returned with ``success=False`` (and not
    cached).
    """
    from eelenv.cache import cached

    steps = check_int(steps, "steps", lo=2, exact=True)
    n, k = task.n, task.k

    def decode(z: dict[str, Array]) -> TransitionPlan:
        X, A = np.array(z["X"], dtype=float), np.array(z["A"], dtype=float)
        if X.shape != (steps + 1, n) or A.shape != (steps, k) or not (
                np.isfinite(X).all() and np.isfinite(A).all()):
            raise ValueError(f"shapes {X.shape}, {A.shape} or non-finite values")
        return TransitionPlan(X=X, A=A, cost=plan_cost(task, X, A), success=True,
                              status=str(z["status"]), iterations=int(z["iterations"]),
                              seconds=0.0, d=float(z["d"]))

    def encode(plan: TransitionPlan) -> dict[str, Any]:
        return {"X": plan.X, "A": plan.A, "status": np.array(plan.status),
                "iterations": np.array(plan.iterations), "d": np.array(plan.d)}

    return cached("switch-plan", _plan_key(task, steps),
                  lambda: _solve_plan(task, steps, max_iter), encode=encode, decode=decode,
                  shipped=[SHIPPED_PLAN], use_cache=use_cache,
                  keep=lambda plan: plan.success, what="switch plan")


def plan_nlp(task: TaskDynamics, steps: int = PLAN_STEPS) -> tuple[Any, Any, Any, float]:
    """The transition's NLP (the module docstring's problem) as a CasADi ``Opti``:
    ``(opti, X (n, N + 1), A (k, N), d̄)``, without a start or a solver. What
    :func:`transition_plan` solves; a check of a plan (``tools/switch_plan.py``)
    solves it again from the plan."""
    import casadi as ca

    fine = plan_task(task)
    n, k, N = task.n, task.k, check_int(steps, "steps", lo=2, exact=True)
    sc = task.scene
    Ha, g, _ = cost_terms(task)
    F = casadi_step(fine, mx=True)
    dbar = sc.flow_amplitude**2  # E[ξ(2 + ξ)] of the stationary flow
    opti = ca.Opti()
    X = opti.variable(n, N + 1)
    A = opti.variable(k, N)
    opti.subject_to(X[:, 0] == 0)
    # the N steps (and their derivatives) evaluated on two threads: each step alone, so
    # the same numbers as serially (measured bit for bit), a quarter less time
    step_all = F.map(N, "thread", PLAN_THREADS)
    opti.subject_to(X[:, 1:] == step_all(X[:, :-1], A, ca.DM.ones(1, N) * dbar))
    opti.subject_to(X[:, N] == F(X[:, N], A[:, N - 1], dbar))
    opti.subject_to(opti.bounded(-1.0, ca.vec(A), 1.0))
    # above the seabed with a margin: y(σᵢ) ≥ m σᵢ at the nodes (the env ends an
    # episode at y(σᵢ) < 0; the margin leaves the feedback room)
    clearance = task.seabed_clearance(X[:, 1:], SEABED_MARGIN, casadi_namespace())
    opti.subject_to(ca.vec(clearance) >= 0)
    Hm, gm = ca.DM(Ha), ca.DM(g)
    head = task.head0 + X[n - 1, 1:]
    act = (N * task.cost_moment0 + 2.0 * ca.sum2(ca.mtimes(gm.T, A))
           + ca.sum1(ca.sum2(A * ca.mtimes(Hm, A))))
    # the last stage is the rest state, charged for the rest of the episode too
    rest = max(sc.horizon - N, 0)
    last = (task.cost_moment0 + 2.0 * ca.dot(gm, A[:, -1]) + ca.bilin(Hm, A[:, -1], A[:, -1])
            + sc.angle_weight * head[-1] ** 2)
    opti.minimize((act + sc.angle_weight * ca.sumsqr(head) + rest * last)
                  / (task.cost_ref * (N + rest)))
    return opti, X, A, dbar


def plan_start(task: TaskDynamics, steps: int = PLAN_STEPS) -> tuple[Array, Array]:
    """The plan's start, (X (n, N + 1), A (k, N)): a straight ramp to the forward
    optimum (its shape on the env's grid) over the first half, held by the actions
    closest to its moment. Ipopt from the base alone stays there."""
    from eelenv.scene import base_posture

    N = steps
    fwd = base_posture(task.scene.replace(branch="forward"))
    thf, _, Mf, _ = fwd.resample(task.n)
    xf = (thf - task.theta0)[1:]
    a0 = np.clip(np.linalg.lstsq(task.actuators, Mf - task.moment0, rcond=None)[0], -1, 1)
    ramp = np.minimum(1.0, np.arange(N + 1) / (N / 2))
    return np.outer(xf, ramp), np.outer(a0, np.ones(N))


def solve_plan(task: TaskDynamics, nlp: tuple[Any, Any, Any, float], start: tuple[Array, Array],
               *, max_iter: int = 1000, tol: float = 1e-6,
               options: dict[str, Any] | None = None) -> tuple[TransitionPlan, dict[str, Any]]:
    """Ipopt on ``nlp`` (:func:`plan_nlp`) from ``start`` (X (n, N + 1), A (k, N)) to
    ``tol``; ``options``: further Ipopt options. The plan (``success`` False where
    Ipopt did not succeed) and Ipopt's statistics (``opti.stats()`` and ``seconds``,
    the solve's wall time)."""
    opti, X, A, dbar = nlp
    n, k, N = task.n, task.k, int(A.shape[1])
    opti.set_initial(X, start[0])
    opti.set_initial(A, start[1])
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "max_iter": int(max_iter), "tol": float(tol), "sb": "yes",
                 **(options or {})})
    t0 = time.perf_counter()
    with quiet_stdout():
        try:
            opti.solve()
        except RuntimeError:
            pass  # reported through the stats below
    seconds = time.perf_counter() - t0
    st = {**opti.stats(), "seconds": seconds}
    Xs = np.asarray(opti.debug.value(X), dtype=float).T.reshape(N + 1, n)
    As = np.asarray(opti.debug.value(A), dtype=float).T.reshape(N, k)
    ok = bool(st.get("success", False)) and np.isfinite(Xs).all() and np.isfinite(As).all()
    # Ipopt's bounds hold to its tolerance: the plan's actions clipped, and its cost
    # theirs (as a cached or shipped plan's, decoded)
    As = np.clip(As, -1.0, 1.0)
    plan = TransitionPlan(X=Xs, A=As, cost=plan_cost(task, Xs, As),
                          success=ok, status=str(st.get("return_status", "unknown")),
                          iterations=int(st.get("iter_count", 0)), seconds=seconds, d=dbar)
    return plan, st


#: Ipopt options of :func:`polish_plan`: a warm start that keeps the given point (small
#: pushes off the bounds, a small barrier parameter), and no "acceptable" stop (Ipopt
#: would otherwise accept a point 1e-6 from optimal with constraints violated by up to
#: 1e-2): the polish reaches POLISH_TOL or fails visibly.
POLISH_OPTIONS = {"warm_start_init_point": "yes", "mu_init": 1e-7,
                  "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9,
                  "bound_push": 1e-9, "bound_frac": 1e-9, "acceptable_iter": 0}


def polish_plan(task: TaskDynamics, plan: TransitionPlan, *, tol: float = POLISH_TOL,
                max_iter: int = POLISH_MAX_ITER) -> tuple[TransitionPlan, dict[str, Any]]:
    """Ipopt on the plan's NLP again from ``plan``, warm-started, to ``tol``: the
    converged optimum next to it, and Ipopt's statistics (the second stage of
    :func:`solve_transition`; from any plan, a check that it is converged)."""
    return solve_plan(task, plan_nlp(task, plan.steps), (plan.X.T, plan.A.T), tol=tol,
                      max_iter=max_iter, options=POLISH_OPTIONS)


def solve_transition(task: TaskDynamics, steps: int = PLAN_STEPS, *, max_iter: int = 1000,
                     first_options: dict[str, Any] | None = None
                     ) -> tuple[TransitionPlan, list[dict[str, Any]]]:
    """The plan as :func:`transition_plan` solves it, uncached: Ipopt from
    :func:`plan_start` to :data:`FIRST_TOL` (``first_options``: further Ipopt options
    of that solve, e.g. another path for a check), then :func:`polish_plan` from its
    result. The plan (its iterations and seconds those of both solves; a failed solve,
    the first or the polish, gives ``success`` False and its status: the first
    solve's less converged plan is not used instead) and each solve's Ipopt
    statistics. ``max_iter`` bounds the first solve, :data:`POLISH_MAX_ITER` the polish."""
    one, st1 = solve_plan(task, plan_nlp(task, steps), plan_start(task, steps),
                          max_iter=max_iter, tol=FIRST_TOL, options=first_options)
    if not one.success:
        return one, [st1]
    two, st2 = polish_plan(task, one)
    return replace(two, iterations=one.iterations + two.iterations,
                   seconds=one.seconds + two.seconds), [st1, st2]


def _solve_plan(task: TaskDynamics, steps: int, max_iter: int) -> TransitionPlan:
    return solve_transition(task, steps, max_iter=max_iter)[0]


def _flow_sensitivity(task: TaskDynamics, X: Array, A: Array, d: float) -> Array:
    """∂x₊/∂d along a trajectory by central differences of the env's step, (N, n)."""
    h = 1e-4
    dp = np.full(X.shape[0], d + h)
    dm = np.full(X.shape[0], d - h)
    assert task.propagator is not None
    dM = A @ task.actuators.T
    return (task.propagator.step(X, dM, dp) - task.propagator.step(X, dM, dm)) / (2 * h)


class SwitchExpert(Expert):
    """The transition plan tracked by time-varying LQR (module docstring).

    Parameters
    ----------
    env_or_task : env or TaskDynamics
        A Switch scene (nonlinear dynamics).
    shape_weight : float
        β of the state weight β∫δθ² (≥ 0), as for :class:`Expert`.
    estimator : {"auto", "ekf", "privileged"}
        As for :class:`Expert` ("auto": the EKF).
    plan : TransitionPlan, optional
        Default: :func:`transition_plan` of the scene.
    """

    name = "expert"

    def __init__(self, env_or_task: Any, shape_weight: float = SHAPE_WEIGHT,
                 estimator: str = "auto",
                 plan: TransitionPlan | None = None, action_weight: float = ACTION_WEIGHT
                 ) -> None:
        if not (math.isfinite(action_weight) and action_weight >= 0):
            raise ValueError(f"action_weight must be finite and ≥ 0, got {action_weight!r}")
        self.action_weight = float(action_weight)
        super().__init__(env_or_task, horizon=1, shape_weight=shape_weight,
                         estimator=estimator, iterations=1)
        t = self.task
        if t.propagator is None:
            raise ValueError("SwitchExpert needs a nonlinear scene (dynamics='nonlinear'), "
                             f"got dynamics={t.scene.dynamics!r}")
        self.plan = transition_plan(t) if plan is None else plan
        if self.plan.X.shape[1] != t.n or self.plan.A.shape[1] != t.k:
            raise ValueError(f"plan has shapes {self.plan.X.shape}, {self.plan.A.shape} for "
                             f"a scene with n = {t.n}, actuators = {t.k}")
        self.stats.update(plan_success=self.plan.success, plan_status=self.plan.status,
                          plan_steps=self.plan.steps, plan_seconds=self.plan.seconds,
                          plan_cost=float(self.plan.cost.mean()), saturated=0)
        if not self.plan.success:
            self.fallback_reason = f"transition plan failed: {self.plan.status}"
        self._gains()

    def _gains(self) -> None:
        """K_j, K_d,j along the plan and K_f, K_d,f at its end (module docstring)."""
        t, P = self.task, self.plan
        fine = plan_task(t)
        N, n, k = P.steps, t.n, t.k
        Xs, As = P.X, P.A
        _, Aj, Bj = step_sensitivities(fine, Xs[:-1], As, np.full(N, P.d))
        Fj = _flow_sensitivity(fine, Xs[:-1], As, P.d)
        _, Af, Bf = step_sensitivities(fine, Xs[-1:], As[-1:], np.array([P.d]))
        Ff = _flow_sensitivity(fine, Xs[-1:], As[-1:], P.d)
        Q, R = self._Qx, self._Ha + self.action_weight * np.eye(k)

        def back(Pn: Array, A: Array, B: Array, F: Array) -> tuple[Array, Array, Array]:
            S = Q + Pn
            SB = S @ B
            M = R + B.T @ SB
            K = np.linalg.solve(M, SB.T @ A)
            Kd = np.linalg.solve(M, SB.T @ F)
            Pj = A.T @ S @ A - (A.T @ SB) @ K
            return 0.5 * (Pj + Pj.T), K, Kd

        Pn = np.zeros((n, n))
        for _ in range(2000):  # the end point's Riccati recursion, to convergence
            Pnew, Kf, Kdf = back(Pn, Af[0], Bf[0], Ff[0])
            if np.abs(Pnew - Pn).max() <= 1e-10 * max(1.0, np.abs(Pnew).max()):
                break
            Pn = Pnew
        else:
            self.fallback_reason = self.fallback_reason or "end-point Riccati did not converge"
        self._Kf, self._Kdf = Kf, Kdf
        K = np.zeros((N, k, n))
        Kd = np.zeros((N, k))
        Pj = Pn
        for j in range(N - 1, -1, -1):
            Pj, K[j], Kd[j] = back(Pj, Aj[j], Bj[j], Fj[j])
        self._K, self._Kd = K, Kd

    def _act(self, obs: Array, state: Any, starts: NDArray[np.bool_]) -> tuple[Array, Any]:
        t0 = time.perf_counter()
        xhat, xi, new_state = self._estimate(obs, state, starts)
        P = self.plan
        N = P.steps
        j = new_state[:, -1].astype(int)
        on = j < N
        jc = np.minimum(j, N - 1)
        Xref = np.where(on[:, None], P.X[jc], P.X[-1])
        Aref = np.where(on[:, None], P.A[jc], P.A[-1])
        K = np.where(on[:, None, None], self._K[jc], self._Kf[None])
        Kd = np.where(on[:, None], self._Kd[jc], self._Kdf[None])
        dd = drag_factor(xi) - P.d
        a = Aref - np.einsum("bkn,bn->bk", K, xhat - Xref) - Kd * dd[:, None]
        sat = np.abs(a) > 1.0
        a = np.clip(a, -1.0, 1.0)
        n = self.task.n
        new_state[:, n:n + self.k] = a
        self.stats["steps"] += 1
        self.stats["decisions"] += obs.shape[0]
        self.stats["saturated"] += int(sat.any(axis=1).sum())
        self.stats["seconds"] += time.perf_counter() - t0
        return a, new_state


def rung_expert(task: TaskDynamics, shape_weight: float | None = None) -> SwitchExpert:
    """The Switch rung's expert for ``baselines.compare.tuned_controllers``.

    ``shape_weight`` is the comparison's LQR weight, accepted for the common
    interface and not used: LQR loses every Switch episode, so its tuned weight
    says nothing about tracking; the expert keeps its own weights (SHAPE_WEIGHT,
    ACTION_WEIGHT, tuned on the training seeds)."""
    if shape_weight is not None and not (math.isfinite(shape_weight) and shape_weight >= 0):
        raise ValueError(f"shape_weight must be finite and ≥ 0, got {shape_weight!r}")
    return SwitchExpert(task)
