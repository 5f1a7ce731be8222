"""Work-precision of time stepping: exact propagator against the schemes one might try.

Problem: the linearised relaxation about the default scene's base posture (the
optimal reclining posture at Λ_D = 300, linearly unstable), from a smooth start
δθ₀ = 0.05 sin(πσ/2) with a constant moment perturbation and a +10 % drag
offset, integrated to T = 0.05 (10 env steps). Reference: the exact exponential
with one step of length T (the solution is exactly representable: inputs are
constant).

Schemes on the same generator L (the one operator of :mod:`eelenv.posture.model`):
exact zero-order-hold exponential, Crank–Nicolson, implicit (backward) Euler and
explicit Euler, each over step sizes Δt; error = max |δθ(T) − ref|. Then the
nonlinear ETD2RK integrator against sub-steps (error vs a 512-sub-step
reference, a larger start δθ₀ = 0.2 sin(πσ/2) so the nonlinearity matters) with
its observed order, and the spatial resolution n of the exact propagator
against n = 64.

Large transient (the accuracy the nonlinear rungs need): the passive filament at
Λ_D = 300 kicked by δθ₀ = −0.8 sin(πσ/2) swings about 3 rad. The env's single
nonlinear env (fixed sub-steps, and error control at several tolerances) against
the independent collocation/Radau reference of :mod:`eelenv.dynamics.reference`,
every step of the transient: max error over the run against the time per step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..dynamics.linear import linear_propagator
from ..dynamics.nonlinear import nonlinear_propagator
from ..posture import spectral
from ..posture.model import Load, linearised_system
from ..scene import Scene, base_posture
from .common import check_report_path, median_time, write_report

T_END = 0.05


def _setup(n: int) -> dict[str, Any]:
    scene = Scene()
    base = base_posture(scene)
    theta0, _, _, _ = base.resample(n)
    load = scene.load
    s = spectral.nodes(n)
    x0 = 0.05 * np.sin(0.5 * np.pi * s[1:])
    dM = 0.5 * np.exp(-((s - 0.5) / 0.2) ** 2)
    return {"scene": scene, "theta0": theta0, "load": load, "s": s, "x0": x0, "dM": dM,
            "d": 0.1}


def _forcing(st: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L, B, f) with ∂_t φ[1:] = L φ[1:] + B f for the held inputs (see dynamics.linear)."""
    n = st["s"].size - 1
    sysm = linearised_system(st["theta0"], st["load"], n)
    L, B = sysm.nodal_generator()
    Q = spectral.integration_matrix(n)
    c_flow = st["load"].drag * np.asarray(Load.dforce_dparam(st["theta0"], "drag"))
    f = sysm.q * (Q @ st["dM"]) + c_flow * st["d"]
    return L, B, f


def _exact(st: dict[str, Any], dt: float, steps: int, P: Any = None) -> np.ndarray:
    """Exact ZOH steps; pass a prebuilt propagator ``P`` to time the stepping alone."""
    P = P if P is not None else linear_propagator(st["theta0"], st["load"], dt)
    x = st["x0"][None, :]
    for _ in range(steps):
        x = P.step(x, st["dM"][None, :], np.array([st["d"]]))
    return x[0]


def _theta_scheme(st: dict[str, Any], dt: float, steps: int, theta: float) -> np.ndarray:
    """θ-method on φ (θ = 1 backward Euler, ½ Crank–Nicolson, 0 forward Euler)."""
    L, B, f = _forcing(st)
    n = L.shape[0]
    Q1 = spectral.integration_matrix(n)[1:, :]
    phi = st["x0"] + Q1 @ st["dM"]  # φ = δθ + ∫δM (inputs constant from t = 0)
    g = B @ f
    Id = np.eye(n)
    lhs = Id - theta * dt * L
    rhs_m = Id + (1 - theta) * dt * L
    with np.errstate(all="ignore"):
        if theta > 0:
            lu = np.linalg.inv(lhs)
            for _ in range(steps):
                phi = lu @ (rhs_m @ phi + dt * g)
        else:
            for _ in range(steps):
                phi = rhs_m @ phi + dt * g
                if not np.all(np.isfinite(phi)):
                    break
    return phi - Q1 @ st["dM"]


def _order(dts: list[float], errs: list[float]) -> float:
    d, e = np.asarray(dts), np.asarray(errs)
    ok = np.isfinite(e) & (e > 1e-14) & (e < 1)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(d[ok]), np.log(e[ok]), 1)[0])


def run(quick: bool = False) -> dict[str, Any]:
    rep: dict[str, Any] = {"T": T_END}
    st = _setup(24)
    ref = _exact(st, T_END, 1)
    ladder = [T_END / k for k in (1, 10, 100, 1000)] + ([] if quick else [T_END / 10000])
    rows = []
    props = {dt: linear_propagator(st["theta0"], st["load"], dt) for dt in ladder}
    rep["exact_build_time"] = median_time(lambda: linear_propagator(st["theta0"], st["load"],
                                                              ladder[1]), 3)[0]
    for name, fn in (("exact ZOH", lambda dt, k: _exact(st, dt, k, props[dt])),
                     ("Crank-Nicolson", lambda dt, k: _theta_scheme(st, dt, k, 0.5)),
                     ("backward Euler", lambda dt, k: _theta_scheme(st, dt, k, 1.0)),
                     ("forward Euler", lambda dt, k: _theta_scheme(st, dt, k, 0.0))):
        errs = []
        for dt in ladder:
            k = int(round(T_END / dt))
            t, x = median_time(lambda dt=dt, k=k, fn=fn: fn(dt, k), 1 if k > 1000 else 3)
            err = float(np.abs(x - ref).max()) if np.all(np.isfinite(x)) else float("inf")
            errs.append(err)
            rows.append({"scheme": name, "dt": dt, "steps": k, "time": t, "error": err})
        rep.setdefault("order", {})[name] = _order(ladder, errs)
    rep["linear"] = rows
    # Nonlinear: ETD2RK sub-steps at one env step Δt = 0.005 over T.
    dt = 0.005
    k = int(round(T_END / dt))
    big = dict(st, x0=4 * st["x0"])

    def nl(sub: int) -> np.ndarray:
        P = nonlinear_propagator(big["theta0"], big["load"], dt, sub)
        x = big["x0"][None, :]
        for _ in range(k):
            x = P.step(x, big["dM"][None, :], np.array([big["d"]]))
        return x[0]

    # The reference must be far finer than the finest ladder step: against 512
    # sub-steps the order looked like 1.5; against 2048 it climbs to 2 (the
    # reduction at coarse sub-steps, where h·|∂h/∂δθ| ~ 1, is pre-asymptotic).
    nref = nl(2048)
    nrows = []
    subs = [1, 2, 4, 8, 16, 32] + ([] if quick else [64, 128, 256])
    for sub in subs:
        t, x = median_time(lambda sub=sub: nl(sub), 3)
        nrows.append({"substeps": sub, "h": dt / sub, "time": t,
                      "error": float(np.abs(x - nref).max())})
    rep["nonlinear"] = nrows
    rep["order"]["ETD2RK"] = _order([r["h"] for r in nrows], [r["error"] for r in nrows])
    rep["order_last_halving"] = {"ETD2RK": float(np.log2(nrows[-2]["error"]
                                                        / nrows[-1]["error"]))}
    lin = _exact(big, dt, k)
    rep["nonlinear_vs_linear"] = float(np.abs(nref - lin).max())
    # Resolution: exact propagator at n against n = 64, compared on a common grid.
    s_eval = np.linspace(0, 1, 101)[1:]
    fine = _setup(64)
    xf = _exact(fine, T_END, 1)
    xf_eval = spectral.interpolate(np.concatenate([[0.0], xf]), s_eval)
    rrows = []
    for n in (8, 12, 16, 24, 32, 48):
        stn = _setup(n)
        t, x = median_time(lambda stn=stn: _exact(stn, T_END, 1), 3)
        e = spectral.interpolate(np.concatenate([[0.0], x]), s_eval)
        rrows.append({"n": n, "build_time": t, "error": float(np.abs(e - xf_eval).max())})
    rep["resolution"] = rrows
    rep["transient"] = _transient(quick)
    return rep


def _transient(quick: bool) -> dict[str, Any]:
    """Max error over a large transient against the collocation reference, per setting."""
    import time

    from ..dynamics.reference import CollocationReference
    from ..envs.garden_eel import GardenEelEnv

    steps = 20 if quick else 60
    kw = {"base": "passive", "drag": 300.0, "dynamics": "nonlinear", "flow_amplitude": 0.0,
          "init_amplitude": 0.0, "max_deviation": 10.0}
    env = GardenEelEnv(**kw)
    n, sc = env.task.n, env.scene
    x0 = -0.8 * np.sin(0.5 * np.pi * spectral.nodes(n)[1:])
    ref = CollocationReference.for_task(env.task, m=32)
    y, want = ref.from_env(x0), []
    for _ in range(steps):
        y = ref.advance(y, np.zeros(sc.actuators), 0.0)
        want.append(ref.to_env(y, n))
    R = np.array(want)
    settings = [(2, None), (4, None), (16, None), (64, None)]
    settings += [(None, tol) for tol in (1e-2, 5e-3, 2e-3)]
    rows = []
    for sub, tol in settings:
        e = GardenEelEnv(**kw, substeps=sub, substep_tol=tol)
        e.reset(seed=0, options={"dtheta": x0})
        e.step(np.zeros(sc.actuators))  # builds the finer levels outside the timing
        e.reset(seed=0, options={"dtheta": x0})
        before = e.task.propagator.refinements
        got, t0 = [], time.perf_counter()
        for _ in range(steps):
            e.step(np.zeros(sc.actuators))
            got.append(e.dtheta)
        dt = (time.perf_counter() - t0) / steps
        rows.append({"substeps": e.task.propagator.substeps, "tol": tol, "time_per_step": dt,
                     "refinements": e.task.propagator.refinements - before,
                     "error": float(np.abs(np.array(got) - R).max())})
    return {"steps": steps, "max_dtheta": float(np.abs(R).max()), "rows": rows}


class UniformActions:
    """Small random actions for :func:`episode_accuracy`: every actuator uniform in
    [−scale, scale], from a generator seeded once (``predict`` ignores the observation,
    so a replay of the episode's actions is also its closed loop)."""

    def __init__(self, k: int, scale: float, seed: int = 0) -> None:
        if not (np.isfinite(scale) and 0.0 < scale <= 1.0):
            raise ValueError(f"scale must be in (0, 1], got {scale!r}")
        self.k, self.scale = int(k), float(scale)
        self._rng = np.random.default_rng(seed)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self.scale * self._rng.uniform(-1.0, 1.0, (1, self.k)), state


def episode_accuracy(scene: Scene, policy: Any, *, seed: int = 1_000_000, steps: int = 100,
                     m: int = 40, options: dict[str, Any] | None = None,
                     terminal: bool = False, trajectory: bool = False,
                     window: int | None = None) -> dict[str, Any]:
    """The nonlinear mode's error along one controlled episode of ``scene``.

    At every step the collocation/Radau reference (:mod:`eelenv.dynamics.reference`,
    resolution ``m``) is advanced from the env's own state with the same action and
    drag d, and compared with the env's state after the step: the error of one
    step, max over the episode (up to ``steps`` steps or the loss). This is the
    integrator's error along the motion the task produces; a replay of the actions
    from one start would instead measure the instability of the open loop (the
    default base grows like e^{11.4 t}), not the integration.

    ``options`` are the reset's (a given start ``{"dtheta": ..., "flow": ...}``).
    ``terminal``: count the step that ends the episode too (its state decides the
    termination; by default it is not part of the task). ``trajectory``: also the
    trajectory error, the env's states against the reference's replay of the
    episode's actions and drags (:meth:`~eelenv.dynamics.reference.CollocationReference.replay`)
    from its start, or with ``window`` from the env's state ``window`` steps before
    the end (the last swing of a long episode, whose open loop over all of it would
    measure the instability, as above).

    Returns ``{"error", "max_dtheta", "steps", "ms_per_step", "errors"}`` (the env's
    own time per step, without the policy and the reference; the one-step error of
    each step counted), with ``trajectory`` also ``"trajectory_error"`` and
    ``"trajectory_errors"`` (of the steps replayed).
    """
    from ..baselines.rollout import play
    from ..dynamics.reference import CollocationReference
    from ..envs.garden_eel import GardenEelEnv

    if window is not None and window < 1:
        raise ValueError(f"window must be a positive number of steps or None, got {window!r}")
    env = GardenEelEnv(scene=scene)
    n = env.task.n
    ref = CollocationReference.for_task(env.task, m=m)
    obs, _ = env.reset(seed=seed, options=options)
    dev, t_env, done = 0.0, 0.0, 0
    errs: list[float] = []
    before, after, acts, ds = [], [], [], []
    x = env.dtheta.copy()  # the state before each step
    for s in play(policy, env, obs, steps=steps):
        t_env += s.step_seconds
        done += 1
        if s.terminated and not terminal:  # the state that ended it is not part of the task
            break
        a, info, y = s.action, s.info, env.dtheta.copy()
        d = info["flow_speed"] ** 2 - 1.0
        want = ref.to_env(ref.advance(ref.from_env(x), a, d), n)
        errs.append(float(np.abs(y - want).max()))
        dev = max(dev, float(info["deviation"]))
        before.append(x)
        after.append(y)
        acts.append(a)
        ds.append(d)
        x = y
    out = {"error": max(errs, default=0.0), "max_dtheta": dev, "steps": done,
           "ms_per_step": 1e3 * t_env / done, "errors": errs}
    if trajectory:
        j = 0 if window is None else max(len(acts) - window, 0)
        terrs = []
        if acts:
            R = ref.replay(before[j], np.array(acts[j:]), np.array(ds[j:]), n)
            terrs = [float(v) for v in np.abs(np.array(after[j:]) - R).max(axis=1)]
        out.update(trajectory_error=max(terrs, default=0.0), trajectory_errors=terrs)
    return out


#: The large-motion episodes of the Gusts rung, the same for every setting:
#: the transient (zero action from a start of max |δθ| 0.6 rad, δθ ∝ σ(1.2 − σ), and
#: flow +21 %, reset seed 0: v0 reaches 1.05 rad in 5 steps, the step that loses it),
#: small random actions (uniform, 0.03 of full scale, seeded as the episode) on
#: held-out seeds whose episode lasts 6 to 18 steps and swings beyond 0.6 rad, and the
#: expert's (its shape weight 3000, the Gusts references' tuned one) on held-out seeds
#: where it loses the posture (at steps 147 and 22: a swing from under 0.5 rad to
#: beyond the held range in the last steps).
TRANSIENT_FLOW = 0.21
RANDOM_SCALE = 0.03
RANDOM_SEEDS = (1_000_001, 1_000_002, 1_000_004, 1_000_007)
EXPERT_SEEDS = (1_000_000, 1_000_001)
EXPERT_SHAPE_WEIGHT = 3000.0


def gusts_transient_start(n: int) -> np.ndarray:
    """The transient's start on σ_1 … σ_n: δθ ∝ σ(1.2 − σ), max |δθ| 0.6 rad."""
    s = spectral.nodes(n)[1:]
    x = s * (1.2 - s)
    return 0.6 * x / np.abs(x).max()


def large_motion_accuracy(scene: Scene, *, m: int = 24, episodes: tuple[str, ...] = (
        "transient", "random", "expert"), random_seeds: tuple[int, ...] = RANDOM_SEEDS,
        expert_seeds: tuple[int, ...] = EXPERT_SEEDS, expert_steps: int = 400,
        expert_window: int = 5) -> list[dict[str, Any]]:
    """:func:`episode_accuracy` (one-step and trajectory error, the step that loses the
    posture counted) of ``scene`` along the Gusts rung's large-motion episodes (above):
    one row per episode, ``{"episode", "error", "trajectory_error", "max_dtheta",
    "steps", "ms_per_step"}``. The expert's trajectory is the replay on the
    reference over the last ``expert_window`` steps (its swing to the loss); the others'
    from the start."""
    from ..baselines.controllers import Passive
    from ..baselines.references import expert_controller
    from ..dynamics.task import build_task

    task = build_task(scene)
    rows = []

    def row(label: str, got: dict[str, Any]) -> None:
        rows.append({"episode": label, **{k: got[k] for k in (
            "error", "trajectory_error", "max_dtheta", "steps", "ms_per_step")}})

    kw = {"m": m, "terminal": True, "trajectory": True}
    if "transient" in episodes:
        opts = {"dtheta": gusts_transient_start(task.n), "flow": TRANSIENT_FLOW}
        row("transient", episode_accuracy(scene, Passive(task), seed=0, steps=5,
                                          options=opts, **kw))
    if "random" in episodes:
        for s in random_seeds:
            row(f"random {s}", episode_accuracy(
                scene, UniformActions(scene.actuators, RANDOM_SCALE, seed=s), seed=s,
                steps=scene.horizon, **kw))
    if "expert" in episodes:
        for s in expert_seeds:
            row(f"expert {s}", episode_accuracy(
                scene, expert_controller(task, EXPERT_SHAPE_WEIGHT), seed=s,
                steps=expert_steps, window=expert_window, **kw))
    return rows


def speed_ratio(scene: Scene, *, rounds: int = 6, steps: int = 1000) -> float:
    """``scene``'s single env step against the linear GardenEel-v1's, as ``bench env``
    measures it (small random actions, interleaved rounds, the median ratio)."""
    from ..envs.garden_eel import GardenEelEnv
    from ..tasks import scene_of
    from .env import _rate, _small_actions

    base, env = GardenEelEnv(scene=scene_of("default")), GardenEelEnv(scene=scene)
    acts = _small_actions(scene.actuators)
    ratios = []
    for r in range(rounds):
        seed = 0 if r == 0 else None
        lin = _rate(base, acts, 4 * steps, seed=seed)
        ratios.append(lin / _rate(env, acts, steps, seed=seed))
    return float(np.median(ratios))


def gusts_tolerance_table(tols: tuple[float | None, ...] = (None, 0.05, 0.02, 0.01, 5e-3),
                          m: int = 24, **kw: Any) -> list[dict[str, Any]]:
    """The Gusts rung at each ``substep_tol`` (None: v0's 3 fixed sub-steps): the max
    one-step and trajectory error over :func:`large_motion_accuracy`'s episodes and the
    step's time against the linear GardenEel-v1 (:func:`speed_ratio`)."""
    from ..tasks import scene_of

    out = []
    for tol in tols:
        sc = scene_of("gusts", substep_tol=tol)
        rows = large_motion_accuracy(sc, m=m, **kw)
        out.append({"tol": tol, "error": max(r["error"] for r in rows),
                    "trajectory_error": max(r["trajectory_error"] for r in rows),
                    "ratio_vs_linear": speed_ratio(sc), "episodes": rows})
    return out


def format_tolerance_table(table: list[dict[str, Any]]) -> str:
    lines = ["Gusts large motions vs the collocation/Radau reference (max over the episodes):",
             f"  {'substep_tol':<14}{'one-step':>10}{'trajectory':>12}{'vs linear':>11}"]
    for r in table:
        label = "None (v0)" if r["tol"] is None else f"{r['tol']:g}"
        lines.append(f"  {label:<14}{r['error']:10.2e}{r['trajectory_error']:12.2e}"
                     f"{r['ratio_vs_linear']:10.2f}x")
        for e in r["episodes"]:
            lines.append(f"      {e['episode']:<18}{e['error']:10.2e}{e['trajectory_error']:12.2e}"
                         f"  steps {e['steps']:3d}  max|δθ| {e['max_dtheta']:.2f}")
    return "\n".join(lines)


def main(quick: bool = False, out: str | None = "results/bench_stepping.json") -> dict:
    check_report_path(out)  # before the work, not after it
    rep = run(quick=quick)
    print(f"Time stepping to T = {rep['T']:g}: error vs the exact solution "
          "(default scene base, linearised)")
    print(f"  {'scheme':<16}{'dt':>10}{'steps':>7}{'time [ms]':>11}{'error':>11}")
    for r in rep["linear"]:
        print(f"  {r['scheme']:<16}{r['dt']:10.2e}{r['steps']:7d}{1e3 * r['time']:11.3f}"
              f"{r['error']:11.2e}")
    print(f"  (exact ZOH: propagator built once per scene in {1e3 * rep['exact_build_time']:.1f}"
          " ms, not included above)")
    print("  observed orders: " + ", ".join(f"{k} {v:.2f}" for k, v in rep["order"].items()))
    print("\nNonlinear ETD2RK (Δt = 0.005, 10 steps) vs 2048 sub-steps:")
    for r in rep["nonlinear"]:
        print(f"  substeps {r['substeps']:4d}  {1e3 * r['time']:9.3f} ms  error {r['error']:.2e}")
    print(f"  order on the last halving: {rep['order_last_halving']['ETD2RK']:.2f}")
    print(f"  nonlinear − linear at this amplitude: {rep['nonlinear_vs_linear']:.2e}")
    tr = rep["transient"]
    print(f"\nLarge transient ({tr['steps']} steps, max|δθ| {tr['max_dtheta']:.2f} rad) vs the "
          "collocation/Radau reference:")
    for r in tr["rows"]:
        label = f"tol {r['tol']:g}" if r["tol"] is not None else "fixed"
        print(f"  substeps {r['substeps']:3d} {label:<10} {1e3 * r['time_per_step']:8.3f} ms/step"
              f"  refinements {r['refinements']:4d}  max error {r['error']:.2e}")
    print("\nResolution of the exact propagator (build + one step) vs n = 64:")
    for r in rep["resolution"]:
        print(f"  n {r['n']:3d}  {1e3 * r['build_time']:9.3f} ms  error {r['error']:.2e}")
    if quick:  # the rungs' episodes need the Radau reference at every step (minutes)
        print("\n(--quick: the Gusts and Switch episodes against the collocation "
              "reference are skipped; run without --quick)")
    else:
        rep["gusts"] = _gusts()
        print("\nGusts rung (GardenEelGusts-v0), LQR episode, one-step error against the "
              "collocation reference:")
        for r in rep["gusts"]:
            print(f"  {r['setting']:<22} {r['ms_per_step']:8.3f} ms/step  max|δθ| "
                  f"{r['max_dtheta']:.2f}  max error {r['error']:.2e}")
        from . import stepping_switch

        print("\n" + stepping_switch.run(quick))
        # the same trade-off on the env benchmark's random actions
        rep["random_action"] = []
        for rung in ("switch", "reach"):
            tr = stepping_switch.random_action_tradeoff(rung)
            rep["random_action"].append(tr)
            print("\n" + stepping_switch.format_tradeoff(tr))
    write_report(out, rep)
    return rep


def _gusts() -> list[dict[str, Any]]:
    """:func:`episode_accuracy` of the Gusts preset with and without its error control."""
    from ..baselines.controllers import LQR
    from ..dynamics.task import build_task
    from ..tasks import scene_of

    rows = []
    for label, kw in (("preset (auto sub-steps)", {}), ("tol 5e-3", {"substep_tol": 5e-3}),
                      ("1 sub-step", {"substeps": 1})):
        sc = scene_of("gusts", **kw)
        got = episode_accuracy(sc, LQR(build_task(sc), shape_weight=3000.0),
                               steps=60, m=32)
        rows.append({"setting": label, **got})
    return rows


if __name__ == "__main__":
    main()
