"""The hedging expert: receding-horizon control that plans against the current's law.

The expert (:mod:`eelenv.baselines.expert`) plans on the Ornstein–Uhlenbeck mean of
the current: it expects every gust to die away and enforces the held range only
through the quadratic design weight β∫δθ². On the linear rungs :class:`Hedge`
solves, every env step, from the Kalman estimate x̂ of δθ and the observed flow ξ₀,

    min_{U, s ≥ 0}  Σ_{j<H} [ 2g·a_j + a_jᵀH a_j + w (h₀ + x_{j+1}(1))² + β ∫x_{j+1}² ]
                    + V(x_H, ξ_H) + ρ Σ_{j<H} s_j
    s.t.   x_{j+1} = E x_j + B a_j + f d̂_j,          |a_j| ≤ 1,
           |x_{j+1,i}| ≤ m·max_deviation − κ_c σ_{j+1,i} + s_j   (every node i),

and applies a_0. The pieces are the expert's (the env's one linear step
``TaskDynamics.linear_step`` condensed over the horizon, its cost read off the env's
read-out, the LQ relative value V, the Kalman observer); what is new is how the
flow's law enters:

* **forecast** d̂_j of the cost and of the nominal rows, from ξ_{j+1} = ρ ξ_j + k z_j
  (ρ = ``TaskDynamics.ou_decay``, k = ``ou_kick``, d = ``drag_factor(ξ)`` = ξ(2 + ξ)):
  ``"mean"`` E[d_j | ξ₀] (the expert's), ``"persist"`` d_j = d₀ (the gust lasts), or
  ``"quantile"`` ξ_j = ρ^j ξ₀ + q σ_j sign(ξ₀) with σ_j² = k²(1 − ρ^{2j})/(1 − ρ²) the
  OU's conditional variance (q = ``quantile``: the gust grows to its q-quantile).
* **chance-constrained tube**: the held range tightened by κ_c standard deviations
  of x_{j+1,i} under the future flow noise, propagated through the closed loop of
  the LQ gain (x̃₊ = (A − B_z K) x̃ + k e_ξ z on z = (δθ, ξ)): a Gaussian chance
  constraint P(|x| ≤ m·max_dev) ≳ Φ(κ_c) per node, a tube whose feedback is the LQR's.
* **soft constraint**: the rows have one slack s_j ≥ 0 per step, charged ρ·s_j (an
  exact L1 penalty: where the tube can be met, the QP's answer is the hard-constrained
  one for ρ above its multipliers; where it cannot, the least violation), so the QP is
  always feasible.

Solution. The unconstrained optimum of every copy of a batch is one batched linear
solve; where it breaks |a| ≤ 1 or a row, CasADi's qpOASES (dense active set, hot-started
from its last active set, the copy's previous plan shifted by one step as the initial
guess) solves the box-only QP (the expert's), and, if that plan breaks a row, the QP in
(U, s) (H·k + H variables) with the broken rows and those near their limit, adding rows
until none is broken (constraint generation: the answer is the QP with all 2nH rows;
at most two rounds a step measured on Weak).
A qpOASES failure is re-solved with Clarabel (interior point, sparse); each failure is
counted in :meth:`Hedge.report` (``qp_failures``, ``fallbacks``, the reasons), and a
plan that neither solver returns falls back to the clipped unconstrained plan,
counted as a ``fallback`` (the comparison row's note says so) and warned about.

Settings (:data:`TUNED`, per rung) were tuned on the training seeds
(:data:`~eelenv.baselines.scoring.TRAIN_SEEDS`) against the benchmark's cost rate;
``python -m eelenv.baselines.hedge [rung ...]`` reruns the final sweep (:data:`SWEEP`).
Measured: on Weak the quantile forecast with the soft range holds 0.56 of the
held-out episodes (expert 0.31, shipped PPO 0.375), and without the soft range (penalty
below the exact-penalty threshold) the same forecast loses nearly every episode; where no
bound binds (default, forward, sparse) the tuned plan is the OU mean (certainty
equivalence is the LQ optimum there) and the soft range never activates.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eelenv.dynamics.outcome import drag_factor
from eelenv.validation import FieldError

from .controllers import NotApplicable, quiet_stdout
from .expert import Expert
from .model import NO_BOUND

Array = NDArray[np.float64]

__all__ = ["FORECASTS", "HEDGE_SETTINGS", "TUNED", "Hedge", "tune_hedge", "tuned_settings"]

FORECASTS = ("mean", "persist", "quantile")

#: A row the plan breaks by more than ROW_TOL (rad) joins the QP, with the rows within
#: ROW_BAND (a fraction of their limit) of theirs.
ROW_TOL = 1e-9
ROW_BAND = 0.1

#: The settings of a scene that is not a tuned rung: the expert's plan (OU mean, H = 5,
#: the LQR's tuned β) with the held range as a soft constraint.
HEDGE_SETTINGS: dict[str, Any] = {
    "horizon": 5, "forecast": "mean", "quantile": 0.0, "tube": 0.0,
    "margin": 0.9, "penalty": 1e3,
}

#: The settings tuned per rung on TRAIN_SEEDS against the cost rate (tune_hedge). A
#: scene equal to one of these presets (``eelenv.tasks.scene_of(name)``) takes them;
#: "shape_weight" None: the LQR's tuned β (the expert's).
TUNED: dict[str, dict[str, Any]] = {
    "weak": {"horizon": 8, "forecast": "quantile", "quantile": 0.9, "tube": 0.0,
             "margin": 0.9, "penalty": 1e3, "shape_weight": 1e3},
    "default": {**HEDGE_SETTINGS, "shape_weight": 1e3},
    "forward": {**HEDGE_SETTINGS, "shape_weight": None},
    "sparse": {**HEDGE_SETTINGS, "shape_weight": 1e3},
    # Sparse-v0's, not swept again: the same dynamics and bounds, noisier estimates
    "sparse-v1": {**HEDGE_SETTINGS, "shape_weight": 1e3},
}


def tuned_settings(task: Any) -> tuple[str | None, dict[str, Any]]:
    """(rung name, settings) of a task: the tuned entry of :data:`TUNED` whose preset is
    the task's scene, else (None, :data:`HEDGE_SETTINGS` with the LQR's tuned β)."""
    from eelenv.tasks import scene_of

    for name, kw in TUNED.items():
        if task.scene == scene_of(name):
            return name, dict(kw)
    return None, {**HEDGE_SETTINGS, "shape_weight": None}


def _number(name: str, value: Any, *, low: float, high: float = math.inf,
            low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < low or (low_open and v == low) or v > high:
        rng = f"({low:g}, {high:g}]" if low_open else f"[{low:g}, {high:g}]"
        raise ValueError(f"{name} must be finite and in {rng}, got {value!r}")
    return v


class Hedge(Expert):
    """Receding-horizon control hedged against the current (see the module docstring).

    Every setting left None takes the rung's tuned value (:data:`TUNED`, by the task's
    scene; :data:`HEDGE_SETTINGS` for another scene).

    Parameters
    ----------
    horizon : int
        H, in env steps (≥ 1).
    shape_weight : float or None
        β of the design term β∫δθ² (≥ 0). None: the rung's tuned β (:data:`TUNED`);
        a task without one (``"forward"``, whose sweep chose the LQR's β, or a scene
        that is no tuned rung) needs it given, as the comparison does with the LQR's
        weight tuned on the training seeds, ``tuned_shape_weight(task)``: the hedge
        does not tune itself (:class:`~eelenv.baselines.expert.Expert`).
    forecast : {"mean", "persist", "quantile"}
        The flow forecast of the plan (module docstring).
    quantile : float
        q ≥ 0 of the "quantile" forecast (0 there is the mean's linear part).
    tube : float
        κ_c ≥ 0: the held range tightened by κ_c standard deviations of the future
        shape under the flow noise (0: the nominal plan's rows only).
    margin : float
        m ∈ (0, 1]: the rows' limit m·max_deviation before tightening.
    penalty : float
        ρ > 0 of the exact L1 penalty on the rows' slack (per radian of excess,
        in the plan's cost units).
    estimator : {"auto", "kalman", "privileged"}
        As the expert's (the Kalman filter by default).
    """

    name = "hedge"

    def __init__(self, env_or_task: Any, horizon: int | None = None,
                 shape_weight: float | None = None, forecast: str | None = None,
                 quantile: float | None = None, tube: float | None = None,
                 margin: float | None = None, penalty: float | None = None,
                 estimator: str = "auto") -> None:
        from .controllers import _task_of

        task = _task_of(env_or_task)
        if task.step_matrix_T is None:
            raise NotApplicable("the hedging expert plans on the linear step (linear rungs "
                                "only); nonlinear dynamics: see the expert")
        if task.reach_center is not None or task.scene.termination != "deviation":
            raise NotApplicable("the hedging expert holds the base within the held range "
                                "(termination 'deviation', no reach target)")
        self.rung, s = tuned_settings(task)
        if shape_weight is None:
            shape_weight = s["shape_weight"]
            if shape_weight is None:
                raise FieldError("shape_weight", "shape_weight must be given: no tuned β "
                                 f"ships for the hedge of {self.rung or 'this scene'} (the "
                                 "comparison passes tuned_shape_weight(task), from "
                                 "eelenv.baselines.controllers)")
        horizon = s["horizon"] if horizon is None else horizon
        forecast = s["forecast"] if forecast is None else forecast
        if forecast not in FORECASTS:
            raise ValueError(f"forecast must be one of {FORECASTS}, got {forecast!r}")
        self.forecast = forecast
        self.quantile = _number("quantile", s["quantile"] if quantile is None else quantile,
                                low=0.0, high=10.0)
        self.tube = _number("tube", s["tube"] if tube is None else tube, low=0.0, high=10.0)
        self.margin = _number("margin", s["margin"] if margin is None else margin,
                              low=0.0, high=1.0, low_open=True)
        self.penalty = _number("penalty", s["penalty"] if penalty is None else penalty,
                               low=0.0, low_open=True)
        if estimator not in ("auto", "kalman", "privileged"):
            raise ValueError(f"estimator must be 'auto', 'kalman' or 'privileged', got "
                             f"{estimator!r}")
        super().__init__(task, horizon=horizon, shape_weight=shape_weight,
                         estimator=estimator, iterations=1)
        self.name = "hedge" + (" (privileged)" if estimator == "privileged" else "")
        self._setup_hedge()
        self.stats.update(qp_failures=0, clarabel_solves=0, soft_active=0, row_rounds=0)
        self.qp_reason = ""
        self._warned = False

    # -- set-up ---------------------------------------------------------------------------
    def _setup_hedge(self) -> None:
        import casadi as ca

        t, m = self.task, self.model
        n, k, Hh = t.n, self.k, self.horizon
        rho, kick = t.ou_decay, t.ou_kick
        j = np.arange(Hh + 1)
        # σ_j of ξ_j given ξ₀: k²(1 − ρ^{2j})/(1 − ρ²) (= a²(1 − ρ^{2j}))
        self._xi_sd = kick * np.sqrt((1.0 - rho ** (2 * j)) / max(1.0 - rho * rho, 1e-300))
        self._rho_j = rho**j
        # the tube: closed loop of the LQ gain on z = (δθ, ξ), noise kick on ξ
        Acl = m.A - m.Bz @ m.lqr.K
        Sig = np.zeros((n + 1, n + 1))
        e = np.zeros(n + 1)
        e[n] = 1.0
        sd = np.zeros((Hh, n))
        for jj in range(Hh):
            # X[:, jj] = x_{jj+1}: Σ of z_{jj+1}; the first noise enters ξ_1
            Sig = Acl @ Sig @ Acl.T + (kick * kick) * np.outer(e, e) if jj else (
                (kick * kick) * np.outer(e, e))
            sd[jj] = np.sqrt(np.maximum(np.diag(Sig)[:n], 0.0))
        # Σ_1 = k² e eᵀ gives x_1 variance 0 (d_0 known); x_{j+1} sees ξ_1 … ξ_j
        self._x_sd = sd
        limit = self.margin * t.scene.max_deviation - self.tube * sd  # (H, n)
        if (limit <= 0).any():
            raise ValueError(f"tube: κ_c = {self.tube:g} tightens the held range "
                             f"{self.margin:g}·max_deviation below zero (largest σ "
                             f"{sd.max():.3g} rad); choose a smaller tube or a larger margin")
        self._limit = limit
        self._limit_flat = limit.reshape(-1)
        nv, ns = Hh * k, Hh
        # rows: x_flat = X0_flat + Gr U ∓ s_j  (Gr (H·n, H·k)); slack of row (j, i) is s_j
        Gr = self._G.reshape(Hh * n, nv)
        Sm = np.kron(np.eye(Hh), np.ones((n, 1)))  # (H·n, H)
        self._Arow = np.block([[Gr, -Sm], [Gr, Sm]])
        self._Gr, self._Sm = Gr, Sm
        # Hessian of (U, s): Hc on U, a tiny curvature on s for the active-set solver
        # (exactness of the L1 penalty is kept: 1e-9 of Hc's scale)
        Hs = np.zeros((nv + ns, nv + ns))
        Hs[:nv, :nv] = self._Hc
        self._s_curv = 1e-9 * float(np.abs(np.diag(self._Hc)).max())
        Hs[nv:, nv:] = self._s_curv * np.eye(ns)
        self._Hs = Hs
        self._Hs_c = ca.DM(Hs)
        self._A_c = ca.DM(self._Arow)
        opts = {"printLevel": "none", "print_time": False, "error_on_fail": False,
                "sparse": False}
        with quiet_stdout():
            self._qp_h = ca.conic("hedge", "qpoases",
                                  {"h": ca.Sparsity.dense(nv + ns, nv + ns),
                                   "a": ca.Sparsity.dense(2 * Hh * n, nv + ns)}, opts)
        self._clarabel: Any = None
        self._Uw: Array | None = None  # warm start (N, H·k + H)

    # -- the forecast ------------------------------------------------------------------
    def _forecast_xi(self, xi: Array) -> Array:
        """ξ̂_j for j = 0 … H (N, H + 1) of the chosen forecast."""
        Hh = self.horizon
        base = (np.repeat(xi[:, None], Hh + 1, axis=1) if self.forecast == "persist"
                else np.outer(xi, self._rho_j))
        if self.quantile:
            base = base + self.quantile * np.outer(np.sign(xi), self._xi_sd)
        return base

    def _forecast_d(self, xi: Array) -> tuple[Array, Array]:
        """(d̂_j for j < H, ξ̂_H): the plan's drag factors and its terminal flow."""
        if self.forecast == "mean" and not self.quantile:
            return self._forecast(xi), self._rhoH * xi
        X = self._forecast_xi(xi)
        return drag_factor(X[:, :-1]), X[:, -1]

    # -- the step -------------------------------------------------------------------------
    def _control(self, x0: Array, xi: Array, starts: NDArray[np.bool_],
                 ctx: tuple[Array, ...] | None = None) -> Array:
        N, k, Hh = x0.shape[0], self.k, self.horizon
        nv = Hh * k
        D, xi_H = self._forecast_d(xi)
        X0 = (np.einsum("jnm,bm->bjn", self._Phi, x0)
              + np.einsum("jnh,bh->bjn", self._Psi, D))
        grad = self._gradient(X0, np.zeros((N, nv)), self._G, xi_H)
        U = -grad @ self._Hc_inv
        Xf = (X0.reshape(N, -1) + U @ self._Gr.T)
        bad = (np.abs(U).max(axis=1) > 1.0) | (np.abs(Xf) > self._limit_flat).any(axis=1)
        if self._Uw is None or self._Uw.shape[0] != N:
            self._Uw = np.zeros((N, nv + Hh))
            starts = np.ones(N, dtype=bool)
        self._Uw[starts] = 0.0
        self.stats["unconstrained"] += int((~bad).sum())
        out = U.copy()
        X0f = X0.reshape(N, -1)
        for i in np.nonzero(bad)[0]:
            v = self._solve_soft(grad[i], X0f[i], self._Uw[i], U[i])
            out[i] = v[:nv]
            if v[nv:].max() > 1e-9:
                self.stats["soft_active"] += 1
            self._Uw[i] = np.concatenate([v[k:nv], v[nv - k:nv], v[nv + 1:], v[-1:]])
        good = ~bad
        if good.any():
            self._Uw[good, :nv] = np.concatenate([U[good, k:], U[good, -k:]], axis=1)
            self._Uw[good, nv:] = 0.0
        return out[:, :k]

    def _solve_soft(self, grad: Array, X0f: Array, warm: Array, Uunc: Array) -> Array:
        """The soft-constrained QP of one copy: first with |a| ≤ 1 only; if its plan
        breaks a row, again with the broken rows (and those within ROW_BAND of their
        limit) as soft rows, adding any row the answer breaks (constraint generation:
        the last QP's answer satisfies every row it left out, so it is the full QP's).
        qpOASES, Clarabel on failure."""
        Hh, k = self.horizon, self.k
        nv = Hh * k
        lim = self._limit_flat
        v = self._qp_call(grad, X0f, warm, Uunc, None)
        if v is None:
            return np.concatenate([np.clip(Uunc, -1.0, 1.0), np.zeros(Hh)])
        rows = np.zeros(lim.size, dtype=bool)
        for _ in range(lim.size):
            Xf = X0f + self._Gr @ v[:nv]
            broken = (np.abs(Xf) > lim + ROW_TOL) & ~rows
            if not broken.any():
                return v
            rows |= broken | (np.abs(Xf) > (1.0 - ROW_BAND) * lim)
            self.stats["row_rounds"] += 1
            v = self._qp_call(grad, X0f, v, Uunc, rows)
            if v is None:
                return np.concatenate([np.clip(Uunc, -1.0, 1.0), np.zeros(Hh)])
        return v

    def _qp_call(self, grad: Array, X0f: Array, warm: Array, Uunc: Array,
                 rows: NDArray[np.bool_] | None) -> Array | None:
        """One QP: the box only (``rows`` None, the expert's qpOASES problem) or with the
        soft rows ``rows``; (U, s), or None after both solvers failed (counted)."""
        Hh, k = self.horizon, self.k
        nv = Hh * k
        x0 = warm.copy()
        x0[:nv] = np.clip(x0[:nv], -1.0, 1.0)
        self.stats["qp_solves"] += 1
        if rows is None:
            with quiet_stdout():
                sol = self._qp(h=self._Hc, g=grad, lbx=-np.ones(nv), ubx=np.ones(nv),
                               x0=x0[:nv])
            st = self._qp.stats()
        else:
            gs = np.concatenate([grad, np.full(Hh, self.penalty)])
            lim = self._limit_flat
            up = np.where(rows, lim - X0f, NO_BOUND)
            lo = np.where(rows, -lim - X0f, -NO_BOUND)
            lba = np.concatenate([np.full(X0f.size, -NO_BOUND), lo])
            uba = np.concatenate([up, np.full(X0f.size, NO_BOUND)])
            lbx = np.concatenate([-np.ones(nv), np.zeros(Hh)])
            ubx = np.concatenate([np.ones(nv), np.full(Hh, NO_BOUND)])
            with quiet_stdout():
                sol = self._qp_h(h=self._Hs_c, g=gs, a=self._A_c, lba=lba, uba=uba, lbx=lbx,
                                 ubx=ubx, x0=x0)
            st = self._qp_h.stats()
        self.stats["qp_iterations"] += int(st.get("iter_count", 0) or 0)
        v = np.asarray(sol["x"]).ravel()
        if st.get("success", False) and np.all(np.isfinite(v)):
            return v if rows is not None else np.concatenate([v, np.zeros(Hh)])
        self.stats["qp_failures"] += 1
        self.qp_reason = f"qpOASES: {st.get('return_status', 'unknown')}"
        v = self._clarabel_solve(grad, X0f, rows)
        if v is not None:
            return v
        self.stats["fallbacks"] += 1
        self.fallback_reason = f"{self.qp_reason}; Clarabel: {self._clarabel_status}"
        if not self._warned:
            warnings.warn(f"hedge: QP failed ({self.fallback_reason}); the clipped "
                          "unconstrained plan is applied (counted in report())",
                          RuntimeWarning, stacklevel=2)
            self._warned = True
        return None

    def _clarabel_solve(self, grad: Array, X0f: Array, rows: NDArray[np.bool_] | None
                        ) -> Array | None:
        """The same QP by Clarabel (sparse interior point); None if it fails."""
        import clarabel
        import scipy.sparse as sp

        Hh, k = self.horizon, self.k
        nv = Hh * k
        nvar = nv + Hh
        lim = self._limit_flat
        r = np.zeros(lim.size, dtype=bool) if rows is None else rows
        Gr, Sm = self._Gr[r], self._Sm[r]
        # A v ≤ b: Gr U − S s ≤ lim − X0; −Gr U − S s ≤ lim + X0; |U| ≤ 1; −s ≤ 0
        I = np.eye(nvar)
        A = np.vstack([np.hstack([Gr, -Sm]), np.hstack([-Gr, -Sm]), I[:nv], -I[:nv], -I[nv:]])
        b = np.concatenate([lim[r] - X0f[r], lim[r] + X0f[r], np.ones(2 * nv), np.zeros(Hh)])
        gs = np.concatenate([grad, np.full(Hh, self.penalty)])
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(self._Hs)), gs,
                                        sp.csc_matrix(A), b,
                                        [clarabel.NonnegativeConeT(A.shape[0])], settings)
        sol = solver.solve()
        self.stats["clarabel_solves"] += 1
        self._clarabel_status = str(sol.status)
        v = np.asarray(sol.x, dtype=float)
        if "Solved" in self._clarabel_status and np.all(np.isfinite(v)):
            return v
        return None

    def report(self) -> dict[str, Any]:
        s = super().report()
        s.update(rung=self.rung, forecast=self.forecast, quantile=self.quantile, tube=self.tube,
                 margin=self.margin, penalty=self.penalty, qp_reason=self.qp_reason)
        return s


#: Cost rates within this relative distance of the lowest are ties (16 seeds cannot
#: tell them apart: one episode lost more moves the mean by ~0.3).
TIE_RTOL = 1e-3


def tune_hedge(scene: Any, grid: Sequence[dict[str, Any]], *,
               seeds: Sequence[int] | None = None, shape_weight: float | str = "tuned"
               ) -> tuple[dict[str, Any], list[tuple[dict[str, Any], float]]]:
    """The setting of ``grid`` (dicts of :class:`Hedge` keyword arguments) with the lowest
    cost rate on training seeds (never the held-out ones: :func:`scoring.tune`'s check);
    settings within TIE_RTOL of the lowest are ties, won by the first in grid order (list
    the simpler settings first). Also every (setting, cost rate)."""
    from eelenv.dynamics.task import build_task

    from .controllers import tuned_shape_weight
    from .rollout import DEFAULT_SEEDS, TRAIN_SEEDS, measure

    seeds = TRAIN_SEEDS if seeds is None else tuple(seeds)
    if set(seeds) & set(DEFAULT_SEEDS):
        raise ValueError("seeds: tuning seeds must not overlap the held-out evaluation seeds")
    if not grid:
        raise ValueError("grid must not be empty")
    task = build_task(scene)
    beta = tuned_shape_weight(task) if shape_weight == "tuned" else shape_weight
    results = []
    for kw in grid:
        kw = dict(kw)
        kw.setdefault("shape_weight", beta)
        s = measure(Hedge(task, **kw), scene, seeds, kicks=0, growth_rate=False)
        results.append((kw, s.cost_rate))
    low = min(c for _, c in results)
    return next(kw for kw, c in results if c <= low * (1.0 + TIE_RTOL)), results


#: The candidate settings of ``python -m eelenv.baselines.hedge`` (tune_hedge per rung;
#: β None: the LQR's tuned weight).
SWEEP: tuple[dict[str, Any], ...] = tuple(
    {"forecast": "mean" if q == 0 else "quantile", "quantile": q, "horizon": h,
     "shape_weight": b, "margin": m, "penalty": 1e3}
    for q in (0.0, 0.9, 1.0) for h in (5, 8) for b in (None, 1e3) for m in (0.9, 0.95))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eelenv.baselines.hedge [rung ...]``: the tuning sweep (:data:`SWEEP`) on
    TRAIN_SEEDS, one line per setting and the best per rung."""
    import argparse

    from eelenv.dynamics.task import build_task
    from eelenv.tasks import scene_of

    from .controllers import tuned_shape_weight

    ap = argparse.ArgumentParser(prog="python -m eelenv.baselines.hedge")
    ap.add_argument("rungs", nargs="*", default=list(TUNED), choices=list(TUNED))
    args = ap.parse_args(argv)
    for name in args.rungs:
        sc = scene_of(name)
        beta = tuned_shape_weight(build_task(sc))
        grid = [{**kw, "shape_weight": beta if kw["shape_weight"] is None else kw["shape_weight"]}
                for kw in SWEEP]
        t0 = time.perf_counter()
        best, res = tune_hedge(sc, grid)
        for kw, c in res:
            print(name, kw, f"cost rate {c:.4f}", flush=True)
        print(name, "best", best, f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
