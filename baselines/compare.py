"""The controller comparison — the project's main job (``eelenv compare``).

For each scene: solve (or load) its base posture, say whether it is linearly
stable (from :func:`eelenv.posture.stability`, not assumed), tune the
proprioceptive gain and the LQR shape weight on training seeds, score every
controller on the same held-out seeds, normalise (passive 0, expert 1), print a
table, and write ``compare.json`` and ``compare.png`` (base and controlled
postures, cost and deviation over time) atomically.

Scenes: ``default`` (the optimal reclining posture at Λ_D = 300, GardenEel-v1's
default) and ``forward`` (the same on the forward-leaning branch).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.scene import Scene
from eelenv.tasks import SCENES, scene_of

from .expert import SHAPE_WEIGHTS
from .scoring import DEFAULT_SEEDS, TRAIN_SEEDS, Score, evaluate, normalise, tune

__all__ = ["GAINS", "SHAPE_WEIGHTS", "base_stability", "compare", "main"]

#: Candidate values tuned on TRAIN_SEEDS.
GAINS = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 4.0)


def base_stability(scene: Scene) -> dict[str, Any]:
    """Spectrum of the scene's base posture (linearised operator, M held fixed)."""
    from eelenv.posture import spectral
    from eelenv.posture.stability import spectrum_of
    from eelenv.scene import base_posture

    base = base_posture(scene)
    m = base.sigma.shape[0] - 1

    def theta0(s: np.ndarray) -> np.ndarray:
        return spectral.interpolation_matrix(m, s) @ base.theta

    sp = spectrum_of(theta0, scene.load, count=4, rtol=1e-6, modes=False)
    lead = sp.eigenvalues[:3]
    return {"branch": base.branch, "stable": bool(sp.stable), "abscissa": sp.abscissa,
            "leading": [[float(z.real), float(z.imag)] for z in lead],
            "converged": sp.success, "message": sp.message}


def _controllers(scene: Scene, *, quick: bool, extra: Sequence[tuple[str, Any]]
                 ) -> tuple[list[tuple[str, Any]], dict[str, Any], dict[str, Score]]:
    """The controllers of a scene, tuned on training seeds. A controller that does not
    apply (``NotApplicable``) or fails to build is a row saying so (third value), not
    an abort."""
    from eelenv.dynamics.task import build_task

    from .controllers import LQR, MPC, NotApplicable, Passive, Proprioceptive, QuasiStaticExpert
    from .expert import Expert

    task = build_task(scene)
    seeds = TRAIN_SEEDS[:8] if quick else TRAIN_SEEDS
    rows: dict[str, Score] = {}
    tuned: dict[str, Any] = {}

    def build(label: str, make: Any) -> Any:
        try:
            return make()
        except NotApplicable as exc:
            rows[label] = Score.unavailable(label, "n/a", str(exc))
        except Exception as exc:  # noqa: BLE001 - a row with the message, not an abort
            rows[label] = Score.unavailable(label, "failed", f"{type(exc).__name__}: {exc}")
        return None

    ctrls: list[tuple[str, Any]] = [("passive", Passive(task))]
    if build("proprioceptive", lambda: Proprioceptive(task)) is not None:
        g, g_table = tune(lambda v: Proprioceptive(task, gain=v), GAINS, scene, seeds=seeds)
        tuned.update(proprioceptive_gain=g, gain_table=g_table)
        ctrls.append(("proprioceptive", Proprioceptive(task, gain=g)))
    w, w_table = tune(lambda v: LQR(task, shape_weight=v), SHAPE_WEIGHTS, scene, seeds=seeds)
    tuned.update(lqr_shape_weight=w, shape_weight_table=w_table)
    make_expert = lambda: Expert(task, shape_weight=w)  # noqa: E731
    if scene.termination == "admissible":  # the Switch rung: its own expert
        from .switch import rung_expert

        make_expert = lambda: rung_expert(task, w)  # noqa: E731
    for label, make in (("lqr", lambda: LQR(task, shape_weight=w)),
                        ("mpc", lambda: MPC(task, shape_weight=w)),
                        ("expert", make_expert),
                        ("expert-static", lambda: QuasiStaticExpert(task))):
        c = build(label, make)
        if c is not None:
            ctrls.append((label, c))
    ctrls.extend(extra)
    return ctrls, tuned, rows


def _shipped_policy(scene: str) -> Any:
    """The PPO policy shipped for ``scene``, or None when absent or torch/SB3 are missing."""
    try:
        from eelenv.policies import load_policy, shipped_policy_path
    except ImportError:
        return None
    path = shipped_policy_path(scene)
    if not path.exists():
        return None
    try:
        return load_policy(path, name="ppo (shipped)")
    except ImportError:
        return None


def _trace(policy: Any, scene: Scene, seed: int) -> dict[str, Any]:
    """One episode on the single env: deviation, cost and the final shape."""
    from eelenv.envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(scene=scene)
    obs, _ = env.reset(seed=seed)
    dev, cost, state, start = [], [], None, True
    shape = env.dtheta
    for _ in range(scene.horizon):
        a, state = policy.predict(obs, state, episode_start=start, deterministic=True)
        start = False
        obs, _, term, trunc, info = env.step(np.asarray(a, dtype=np.float64))
        dev.append(info["deviation"])
        cost.append(info["cost"])
        shape = env.dtheta
        if term or trunc:
            break
    t = env.task
    env.close()
    return {"deviation": dev, "cost": cost, "dtheta": shape.tolist(),
            "theta0": t.theta0.tolist(), "sigma": t.sigma.tolist()}


def compare(scenes: Sequence[str] = ("default", "forward"), *, seeds: Sequence[int] | None = None,
            episodes: int = 32, quick: bool = False, policies: Sequence[tuple[str, Any]] = (),
            out: str | Path | None = "results/compare", progress: bool = True,
            include_shipped: bool = True, **scene_kwargs: Any) -> dict[str, Any]:
    """Score every controller on every scene; returns the report (also written).

    The PPO policy shipped for a scene (``eelenv/data/ppo_<scene>.zip``, trained on
    that unmodified scene) joins it when present and torch/stable-baselines3 import.
    """
    unknown = [s for s in scenes if s not in SCENES]
    if unknown:
        raise ValueError(f"unknown scene(s) {unknown}; choose from {list(SCENES)}")
    if seeds is None:
        if episodes < 2:
            raise ValueError(f"episodes must be at least 2, got {episodes!r}")
        seeds = tuple(range(DEFAULT_SEEDS[0], DEFAULT_SEEDS[0] + episodes))
    from eelenv.progress import progress as progress_bar

    report: dict[str, Any] = {"seeds": [int(s) for s in seeds], "scenes": {}}
    t0 = time.perf_counter()
    for name in scenes:
        scene = scene_of(name, **scene_kwargs)  # unknown fields: ValueError
        stab = base_stability(scene)
        extra = list(policies)
        if include_shipped and not scene_kwargs:  # trained on the unmodified scene only
            shipped = _shipped_policy(name)
            if shipped is not None:
                extra.append(("ppo (shipped)", shipped))
        ctrls, tuned, rows = _controllers(scene, quick=quick, extra=extra)
        bar = progress_bar(ctrls, desc=f"compare {name}", unit="ctrl", enabled=progress,
                           leave=False)
        for label, ctrl in bar:
            bar.set_postfix_str(label)
            try:
                rows[label] = evaluate(ctrl, scene, seeds=seeds, name=label,
                                       kicks=4 if quick else 8, normalise_score=False)
            except Exception as exc:  # noqa: BLE001 - the row says so; the others run
                rows[label] = Score.unavailable(label, "failed",
                                                f"{type(exc).__name__}: {exc}", len(seeds))
        order = ["passive", "proprioceptive", "lqr", "mpc", "expert", "expert-static"]
        scores = {k: rows[k] for k in order if k in rows}
        scores.update({k: v for k, v in rows.items() if k not in scores})
        normalise(scores, passive="passive", expert="expert")
        ok = [(label, c) for label, c in ctrls if scores[label].status == "ok"]
        traces = {label: _trace(ctrl, scene, int(seeds[0])) for label, ctrl in ok}
        report["scenes"][name] = {
            "scene": {k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf")
                      for k, v in scene.__dict__.items()},
            "stability": stab, "tuned": tuned,
            "scores": {k: v.as_dict() for k, v in scores.items()}, "traces": traces}
    report["seconds"] = time.perf_counter() - t0
    if out is not None:
        _write(report, Path(out))
    return report


def table(report: dict[str, Any]) -> str:
    """The comparison as text, one block per scene."""
    lines = []
    cols = ("score", "cost_rate", "cost_actuation", "cost_angle", "head_angle_error",
            "drag_force", "survival", "time_to_failure", "recovery_time", "growth_rate")
    heads = ("score", "cost", "J_act", "J_angle", "|Δθ(1)|", "drag", "surv", "t_fail",
             "t_rec", "growth")
    for name, block in report["scenes"].items():
        st = block["stability"]
        verdict = "STABLE" if st["stable"] else "UNSTABLE"
        kind = block["scene"].get("base", "optimal")
        lines.append(f"\nscene {name!r}: base = {kind} {st['branch']} posture at "
                     f"Λ_D = {block['scene']['drag']:g}; linearised spectrum: leading "
                     f"λ = {st['abscissa']:+.4g} → {verdict} (M held fixed)")
        tu = block["tuned"]
        g = tu.get("proprioceptive_gain")
        lines.append("  tuned on training seeds: proprioceptive gain g = "
                     + (f"{g:g}" if g is not None else "n/a")
                     + f", LQR shape weight β = {tu['lqr_shape_weight']:g} (also the expert's)")
        lines.append("  " + f"{'controller':<16}" + f"{'score [95% CI]':>22}"
                     + "".join(f"{h:>9}" for h in heads[1:]))
        notes = []
        for label, s in block["scores"].items():
            if s.get("status", "ok") != "ok":
                lines.append(f"  {label:<16}{s['status']:>22}  {s['note']}")
                continue
            lo, hi = s.get("score_ci", (math.nan, math.nan))
            sc = s["score"]
            cell = ("—" if sc is None or not math.isfinite(sc)
                    else f"{sc:.4g} [{lo:.4g}, {hi:.4g}]" if math.isfinite(lo) else f"{sc:.4g}")
            row = [s[c] for c in cols[1:]]
            cells = "".join(f"{'—':>9}" if v is None or (isinstance(v, float) and
                                                         math.isnan(v))
                            else f"{v:9.3g}" for v in row)
            lines.append(f"  {label:<16}{cell:>22}{cells}")
            if s.get("note") and "normalised" not in s["note"]:
                notes.append(f"  ({label}: {s['note']})")
        lines.extend(notes)
    lines.append("\ncost = mean env cost per step (1 ≈ the base posture's own cost rate; a "
                 "lost posture is charged at the clip rate for the rest of the episode); "
                 "score: passive 0, expert 1 (receding-horizon optimal control on the env's "
                 "model), with a 95 % paired bootstrap interval over episodes; surv = "
                 "fraction of episodes held to the "
                 "horizon; t_fail, t_rec in env time units; growth = closed-loop "
                 "log(spectral radius)/Δt for linear controllers.")
    return "\n".join(lines)


def _write(report: dict[str, Any], out: Path) -> None:
    from eelenv.io import atomic_write_bytes

    out.mkdir(parents=True, exist_ok=True)
    slim = json.loads(json.dumps(report, default=float))
    atomic_write_bytes(out / "compare.json", json.dumps(slim, indent=1).encode())
    atomic_write_bytes(out / "compare.txt", table(report).encode())
    try:
        _figure(report, out / "compare.png")
    except ImportError:  # matplotlib is optional
        pass


def _figure(report: dict[str, Any], path: Path) -> None:
    import io

    from eelenv.io import atomic_write_bytes
    from eelenv.plotting import plt
    from eelenv.posture import spectral

    pyplot = plt()
    scenes = list(report["scenes"])
    fig, axes = pyplot.subplots(len(scenes), 3, figsize=(13, 3.6 * len(scenes)),
                                squeeze=False)
    for row, name in enumerate(scenes):
        block = report["scenes"][name]
        ax_s, ax_d, ax_c = axes[row]
        for i, (label, tr) in enumerate(block["traces"].items()):
            s = np.asarray(tr["sigma"])
            th0 = np.asarray(tr["theta0"])
            Q = spectral.integration_matrix(s.size - 1)
            if i == 0:
                ax_s.plot(Q @ np.cos(th0), Q @ np.sin(th0), color="0.6", lw=4, alpha=0.5,
                          label="base")
            th = th0 + np.concatenate([[0.0], tr["dtheta"]])
            ax_s.plot(Q @ np.cos(th), Q @ np.sin(th), lw=1.2, label=label)
            t = np.arange(1, len(tr["deviation"]) + 1) * block["scene"]["dt"]
            ax_d.semilogy(t, tr["deviation"], lw=1, label=label)
            ax_c.semilogy(t, np.maximum(tr["cost"], 1e-3), lw=1, label=label)
        ax_s.set_aspect("equal")
        ax_s.set_title(f"{name}: final shapes (seed {report['seeds'][0]})")
        ax_s.legend(fontsize=6)
        ax_d.axhline(block["scene"]["max_deviation"], color="k", ls=":", lw=0.8)
        ax_d.set_title("max |δθ| (posture lost above the dotted line)")
        ax_d.set_xlabel("t")
        ax_c.set_title("cost rate")
        ax_c.set_xlabel("t")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    pyplot.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from eelenv.progress import terminal_text

    ap = argparse.ArgumentParser(prog="eelenv compare", description=terminal_text(__doc__))
    ap.add_argument("--scenes", nargs="+", default=["default", "forward"],
                    help=f"scenes to compare: {list(SCENES)}")
    ap.add_argument("--episodes", type=int, default=32, help="held-out episodes per scene")
    ap.add_argument("--first-seed", type=int, default=DEFAULT_SEEDS[0],
                    help="episodes use seeds first-seed … first-seed + episodes − 1")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a Scene field in every scene, e.g. --set drag=200 "
                         "(repeatable)")
    ap.add_argument("--quick", action="store_true", help="fewer tuning seeds and kicks")
    ap.add_argument("--policy", action="append", default=[],
                    help="extra policy to score: NAME=path/to/model.zip (repeatable)")
    ap.add_argument("--out", default="results/compare", help="output folder")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    args = ap.parse_args(argv)
    extra = []
    for spec in args.policy:
        label, _, path = spec.partition("=")
        if not path:
            raise ValueError(f"--policy must be NAME=PATH, got {spec!r}")
        from .scoring import as_policy

        extra.append((label, as_policy(path)))
    overrides: dict[str, Any] = {}
    for spec in args.set:
        field, _, value = spec.partition("=")
        if not value:
            raise ValueError(f"--set must be FIELD=VALUE, got {spec!r}")
        try:
            overrides[field] = json.loads(value)
        except json.JSONDecodeError:
            overrides[field] = value  # a string field, e.g. dynamics=nonlinear
    if args.episodes < 2:
        raise ValueError(f"--episodes must be at least 2, got {args.episodes!r}")
    seeds = tuple(range(args.first_seed, args.first_seed + args.episodes))
    if set(seeds) & set(TRAIN_SEEDS):
        raise ValueError("evaluation seeds must not overlap the tuning seeds "
                         f"{TRAIN_SEEDS[0]}…{TRAIN_SEEDS[-1]}")
    rep = compare(args.scenes, seeds=seeds, quick=args.quick, policies=extra,
                  out=args.out, progress=args.progress, **overrides)
    print(table(rep))
    print(f"\nwrote {args.out}/compare.json, compare.txt, compare.png "
          f"({rep['seconds']:.0f} s)")
    return 0


def comparison_controllers(scene: Scene, *, quick: bool = False) -> dict[str, Any]:
    """The comparison's controllers of ``scene`` by label ("passive", "proprioceptive",
    "lqr", "mpc", "expert", "expert-static"), tuned on the training seeds exactly as
    :func:`compare` tunes them; a controller that does not apply or fails to build is
    left out (``compare`` reports why). For the datasets and the animation."""
    ctrls, _, _ = _controllers(scene, quick=quick, extra=())
    return dict(ctrls)
