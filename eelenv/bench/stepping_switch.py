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

:func:`random_action_tradeoff` measures the same trade-off on the workload of the
env benchmark (:func:`eelenv.bench.env.measure_ladder`: small random actions, under
which the reclining start falls to the seabed in ~45 steps, the rung's most violent
motion): the one-step error against the reference from the states of such
episodes, and the time per step as a ratio to the linear ``GardenEel-v1``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

#: Steps counted as the transition (the plan's flip takes about ten).
TRANSIENT = 20
SETTINGS: tuple[tuple[int | None, float | None], ...] = (
    (2, None), (4, None), (8, None), (32, None), (None, 1e-2), (None, 5e-3), (None, 2e-3))
#: Settings of :func:`random_action_tradeoff`: fixed sub-steps, then tolerances.
RANDOM_SETTINGS: tuple[tuple[int | None, float | None], ...] = (
    (2, None), (4, None), (8, None), (None, 5e-2), (None, 2e-2), (None, 1e-2), (None, 5e-3),
    (None, 2e-3))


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
    from ..baselines.switch import transition_plan
    from ..dynamics.task import build_task
    from ..tasks import scene_of

    scene = scene_of("switch")
    plan = transition_plan(build_task(scene))
    runs = [_env_run(scene, plan, sub, tol, seed, steps) for sub, tol in settings]
    task = runs[0]["task"]
    # the reference closed loop: the same expert on the reference's state, same flow
    R = _reference_run(scene, task, plan, seed, steps, m, runs[0])
    # the time ratio's denominator: the same preset in linear mode (exact ZOH step),
    # stepped with the first run's actions
    linear_time = _linear_time(scene, seed, runs[0]["actions"], steps)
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


def _env_run(scene: Any, plan: Any, sub: int | None, tol: float | None, seed: int,
             steps: int) -> dict[str, Any]:
    """The expert's closed loop on the env at one setting, ``steps`` steps from ``seed``."""
    from ..baselines.rollout import play
    from ..baselines.switch import SwitchExpert
    from ..envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(scene=scene.replace(substeps=sub, substep_tol=tol))
    ctrl = SwitchExpert(env, estimator="privileged", plan=plan)
    obs, _ = env.reset(seed=seed)
    xs, flows, fobs, acts = [], [], [], []
    spent, term = 0.0, False
    before = env.task.propagator.refinements  # type: ignore[union-attr]
    for s in play(ctrl, env, obs, steps=steps, stop_at_end=False):
        fobs.append(float(s.obs[-1]))
        acts.append(s.action)
        spent += s.step_seconds
        term = term or bool(s.terminated)
        xs.append(env.dtheta)
        flows.append(float(s.info["flow_speed"]))
    return {"x": np.array(xs), "flow": flows, "flow_obs": fobs, "time": spent / steps,
            "actions": acts,
            "substeps": env.task.propagator.substeps,  # type: ignore[union-attr]
            "refinements": env.task.propagator.refinements - before,  # type: ignore[union-attr]
            "terminated": term, "task": env.task}


def _reference_run(scene: Any, task: Any, plan: Any, seed: int, steps: int, m: int,
                   run0: dict[str, Any]) -> np.ndarray:
    """The reference closed loop (the expert on its state, ``run0``'s flow): δθ per step."""
    from ..baselines.switch import SwitchExpert
    from ..dynamics.reference import CollocationReference
    from ..envs.garden_eel import GardenEelEnv

    n = task.n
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
        o[-1] = run0["flow_obs"][k]  # the flow the env observed (action-independent)
        a, state = ctrl.predict(o, state, np.array([start]))
        start = False
        y = ref.advance(y, a, run0["flow"][k] ** 2 - 1.0)
        want.append(ref.to_env(y, n))
    return np.array(want)


def _linear_time(scene: Any, seed: int, actions: list[Any], steps: int) -> float:
    """Seconds per step of the preset in linear mode (exact ZOH step) under ``actions``."""
    from ..envs.garden_eel import GardenEelEnv

    lin = GardenEelEnv(scene=scene.replace(dynamics="linear"))
    lin.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        lin.step(a)
    return (time.perf_counter() - t0) / steps


def random_action_tradeoff(rung: str = "switch", states: int = 40, seed: int = 0,
                           m: int = 32, rounds: int = 6, steps_per_round: int = 500,
                           settings: tuple[tuple[int | None, float | None], ...]
                           = RANDOM_SETTINGS) -> dict[str, Any]:
    """Error against time of each setting on the env benchmark's random actions.

    The preset env of ``rung`` is stepped under :func:`eelenv.bench.env._small_actions`
    from ``seed`` (restarting when an episode ends) for ``states`` steps. From each
    state x (with its flow ξ and action a) every setting's env makes one step
    (``reset(options={"dtheta": x, "flow": ξ})``), and the collocation/Radau
    reference (resolution ``m``) makes the same step: the error is max over states
    of max_σ |δθ_setting − δθ_ref|, the error of one step along the violent motion
    (steps that end an episode are left out, as in
    :func:`eelenv.bench.stepping.episode_accuracy`: the state they reach is lost).
    The time: ``rounds`` rounds, each timing the linear ``GardenEel-v1`` and every
    setting for ``steps_per_round`` steps of that workload back to back; the ratio
    is the median over rounds of linear rate / setting rate (as the env benchmark).

    Returns {"rung", "states", "max_dtheta", "rows": [{substeps, tol, error, ratio,
    refinements_per_step}]}.
    """
    from ..dynamics.outcome import drag_factor
    from ..dynamics.reference import CollocationReference
    from ..envs.garden_eel import GardenEelEnv
    from ..tasks import scene_of
    from .env import _rate, _small_actions

    scene = scene_of(rung)
    env = GardenEelEnv(scene=scene)
    task = env.task
    acts = _small_actions(task.k)
    env.reset(seed=seed)
    rec = []  # (x, ξ, a) of each state
    while len(rec) < states:
        a = acts[len(rec) % len(acts)]
        x = env.dtheta
        _, _, term, trunc, info = env.step(a)
        if not term:  # as episode_accuracy: the step that ends an episode is not the task's
            rec.append((x, info["flow_speed"] - 1.0, a))  # ξ: the flow held over the step
        if term or trunc:
            env.reset()
    ref = CollocationReference.for_task(task, m=m)
    want = [ref.to_env(ref.advance(ref.from_env(x), np.asarray(a, dtype=float),
                                   drag_factor(xi)), task.n) for x, xi, a in rec]
    envs = [GardenEelEnv(scene=scene.replace(substeps=sub, substep_tol=tol))
            for sub, tol in settings]
    rows = []
    for (_, tol), e in zip(settings, envs):
        err = 0.0
        for (x, xi, a), w in zip(rec, want):
            e.reset(seed=seed, options={"dtheta": x, "flow": xi})
            e.step(a)
            err = max(err, float(np.abs(e.dtheta - w).max()))
        rows.append({"substeps": e.task.propagator.substeps,  # type: ignore[union-attr]
                     "tol": tol, "error": err})
    base = GardenEelEnv()
    base_acts = _small_actions(base.task.k)
    ratios: list[list[float]] = [[] for _ in envs]
    counts = [0] * len(envs)
    for r in range(rounds):
        s0 = seed if r == 0 else None
        lin = _rate(base, base_acts, 4 * steps_per_round, seed=s0)
        for j, e in enumerate(envs):
            before = e.task.propagator.refinements  # type: ignore[union-attr]
            ratios[j].append(lin / _rate(e, acts, steps_per_round, seed=s0))
            counts[j] += e.task.propagator.refinements - before  # type: ignore[union-attr]
    for row, rr, c in zip(rows, ratios, counts):
        row["ratio"] = float(np.median(rr))
        row["refinements_per_step"] = c / (rounds * steps_per_round)
    return {"rung": rung, "states": states,
            "max_dtheta": float(max(np.abs(x).max() for x, _, _ in rec)), "rows": rows}


def format_tradeoff(rep: dict[str, Any]) -> str:
    """The table of :func:`random_action_tradeoff`."""
    lines = [f"{rep['rung']} preset, env benchmark's random actions ({rep['states']} states, "
             f"max|δθ| {rep['max_dtheta']:.2f} rad): one-step error vs the collocation/Radau "
             "reference, time as the env benchmark's ratio to linear GardenEel-v1:",
             f"  {'setting':<22}{'× linear':>9}{'refined/step':>14}{'max error':>11}"]
    for r in rep["rows"]:
        label = (f"{r['substeps']} fixed" if r["tol"] is None
                 else f"tol {r['tol']:g} (base {r['substeps']})")
        lines.append(f"  {label:<22}{r['ratio']:9.1f}{r['refinements_per_step']:14.2f}"
                     f"{r['error']:11.2e}")
    return "\n".join(lines)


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


def short_e(x: float, digits: int = 0) -> str:
    """A number in the docs' short exponent form: 5e-3, 1e-2 (``digits`` after the
    point: 3.5e-3)."""
    return f"{x:.{digits}e}".replace("e-0", "e-").replace("e+0", "e")


def table(rep: dict[str, Any]) -> str:
    """The accuracy of :func:`switching_errors`' report as a markdown table: per
    setting the largest shape error during the transition and over the run (the
    switch preset's own setting in bold; times are left out: they are the
    machine's)."""
    from ..tasks import scene_of

    preset = scene_of("switch").substep_tol
    lines = [f"| setting | error, first {rep['transient']} steps (rad) | "
             f"error, {rep['steps']} steps |", "|---|---|---|"]
    for r in rep["rows"]:
        label = f"{r['substeps']} fixed" if r["fixed"] else f"tol {short_e(r['tol'])}"
        cells = [label, short_e(r["error_transient"], 1), short_e(r["error"], 1)]
        if not r["fixed"] and r["tol"] == preset:
            cells = [f"**{c}**" for c in (label + " (preset)", *cells[1:])]
        if r["terminated"]:
            cells[0] += " (terminated)"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eelenv.bench.stepping_switch [--quick] [--out FILE]``: the switching
    episode's accuracy and time per setting, printed and written as JSON."""
    from .common import check_report_path, write_report

    ap = argparse.ArgumentParser(prog="python -m eelenv.bench.stepping_switch",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="20 steps instead of 60")
    ap.add_argument("--out", default="results/bench/stepping_switch.json",
                    help="the JSON report")
    args = ap.parse_args(argv)
    check_report_path(args.out)
    rep = switching_errors(steps=20 if args.quick else 60)
    print(table(rep))
    write_report(args.out, rep)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
