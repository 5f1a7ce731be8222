"""Error against time of the nonlinear stepping on a switching episode (Switch rung).

The episode: the ``switch`` preset (:mod:`eelenv.tasks`), one held-out seed, the
rung's expert (:class:`eelenv.baselines.switch.SwitchExpert`, privileged state)
carrying the body from the reclining to the forward branch, a motion of about
3.4 rad within ten steps. The same closed loop is run on the env at several
settings (fixed ETD2RK sub-steps; error control at several tolerances) and on the
independent collocation/Radau reference (:mod:`eelenv.dynamics.reference`, which
shares no code with the env's integrator), fed the same flow. The shape error is
max_k max_σ |δθ_env − δθ_ref| over the steps, during the transition (first
``TRANSIENT`` steps) and over the run; the time is per env step (the expert's
time excluded), also as a ratio to the same preset in linear mode. The loop is
closed on both sides because the reclining start is linearly unstable: an
open-loop replay amplifies any difference e^{11 t}.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

#: Steps counted as the transition (the plan's flip takes about ten).
TRANSIENT = 20
SETTINGS: tuple[tuple[int | None, float | None], ...] = (
    (2, None), (4, None), (8, None), (32, None), (None, 1e-2), (None, 5e-3), (None, 2e-3))


class _Holder:
    """Gives the privileged expert the state it reads (``dtheta``)."""

    dtheta: np.ndarray


def switching_errors(steps: int = 40, seed: int = 1_000_000, m: int = 32,
                     settings: tuple[tuple[int | None, float | None], ...] = SETTINGS
                     ) -> dict[str, Any]:
    """Closed-loop switching episode on each setting and on the reference (module
    docstring). Returns {"steps", "transient", "max_dtheta", "rows": [...]}, each
    row with substeps, tol, error_transient, error, time_per_step, refinements and
    whether the episode was terminated."""
    from ..baselines.switch import SwitchExpert, transition_plan
    from ..dynamics.reference import CollocationReference
    from ..dynamics.task import build_task
    from ..envs.garden_eel import GardenEelEnv
    from ..tasks import scene_of

    scene = scene_of("switch")
    plan = transition_plan(build_task(scene))

    def run_env(sub: int | None, tol: float | None) -> dict[str, Any]:
        env = GardenEelEnv(scene=scene.replace(substeps=sub, substep_tol=tol))
        ctrl = SwitchExpert(env, estimator="privileged", plan=plan)
        ctrl.bind_env(env)
        obs, _ = env.reset(seed=seed)
        xs, flows, fobs, acts = [], [], [], []
        state, start, spent, term = None, True, 0.0, False
        before = env.task.propagator.refinements  # type: ignore[union-attr]
        for _ in range(steps):
            a, state = ctrl.predict(obs, state, np.array([start]))
            start = False
            fobs.append(float(obs[-1]))
            acts.append(a)
            t0 = time.perf_counter()
            obs, _, terminated, _, info = env.step(a)
            spent += time.perf_counter() - t0
            term = term or bool(terminated)
            xs.append(env.dtheta)
            flows.append(float(info["flow_speed"]))
        return {"x": np.array(xs), "flow": flows, "flow_obs": fobs, "time": spent / steps,
                "actions": acts,
                "substeps": env.task.propagator.substeps,  # type: ignore[union-attr]
                "refinements": env.task.propagator.refinements - before,  # type: ignore[union-attr]
                "terminated": term, "task": env.task}

    runs = [run_env(sub, tol) for sub, tol in settings]
    task = runs[0]["task"]
    n = task.n
    # the reference closed loop: the same expert on the reference's state, same flow
    ref = CollocationReference.for_task(task, m=m)
    holder = _Holder()
    ctrl = SwitchExpert(task, estimator="privileged", plan=plan)
    ctrl.bind_env(holder)
    env0 = GardenEelEnv(scene=scene)
    obs, _ = env0.reset(seed=seed)
    y = ref.from_env(env0.dtheta)
    state, start, want = None, True, []
    for k in range(steps):
        x = ref.to_env(y, n)
        holder.dtheta = x[None, :]
        o = np.array(task.observation(x[None, :], np.zeros(1))[0], dtype=np.float64)
        o[-1] = runs[0]["flow_obs"][k]  # the flow the env observed (action-independent)
        a, state = ctrl.predict(o, state, np.array([start]))
        start = False
        y = ref.advance(y, a, runs[0]["flow"][k] ** 2 - 1.0)
        want.append(ref.to_env(y, n))
    R = np.array(want)
    # the time ratio's denominator: the same preset in linear mode (exact ZOH step),
    # stepped with the first run's actions
    lin = GardenEelEnv(scene=scene.replace(dynamics="linear"))
    lin.reset(seed=seed)
    t0 = time.perf_counter()
    for a in runs[0]["actions"]:
        lin.step(a)
    linear_time = (time.perf_counter() - t0) / steps
    rows = []
    for (_, tol), r in zip(settings, runs):
        err = np.abs(r["x"] - R).max(axis=1)
        rows.append({"substeps": r["substeps"], "tol": tol, "fixed": tol is None,
                     "error_transient": float(err[:TRANSIENT].max()), "error": float(err.max()),
                     "time_per_step": r["time"], "refinements": r["refinements"],
                     "terminated": r["terminated"]})
    return {"steps": steps, "transient": min(TRANSIENT, steps),
            "max_dtheta": float(np.abs(R).max()), "linear_time_per_step": linear_time,
            "rows": rows}


def run(quick: bool = False) -> str:
    """The trade-off table for ``./eel bench stepping`` (quick: 20 steps, else 60)."""
    rep = switching_errors(steps=20 if quick else 60)
    lin = rep["linear_time_per_step"]
    lines = [f"Switching episode (switch preset, {rep['steps']} steps, max|δθ| "
             f"{rep['max_dtheta']:.2f} rad) vs the collocation/Radau reference, closed loop:",
             f"  {'setting':<20}{'ms/step':>9}{'× linear':>10}{'refined':>9}"
             f"{'err, first ' + str(rep['transient']):>16}{'err, run':>11}",
             f"  {'linear (time only)':<20}{1e3 * lin:9.3f}{1.0:10.1f}"]
    for r in rep["rows"]:
        label = (f"{r['substeps']} fixed" if r["fixed"]
                 else f"tol {r['tol']:g} (base {r['substeps']})")
        lines.append(f"  {label:<20}{1e3 * r['time_per_step']:9.3f}"
                     f"{r['time_per_step'] / lin:10.1f}{r['refinements']:9d}"
                     f"{r['error_transient']:16.2e}{r['error']:11.2e}"
                     + ("  (terminated)" if r["terminated"] else ""))
    return "\n".join(lines)
