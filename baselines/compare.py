"""The controller comparison — the project's main job (``eelenv compare``).

For each scene: solve (or load) its base posture, say whether it is linearly
stable (from :func:`eelenv.posture.stability`, not assumed), tune the
proprioceptive gain and the LQR shape weight on training seeds, score every
controller on the same held-out seeds, normalise (passive 0, expert 1), print a
table, and write ``compare.json`` and ``compare.png`` (base and controlled
postures, cost and deviation over time) atomically.

Scenes: ``default`` (the optimal reclining posture at Λ_D = 300, GardenEel-v1's
default) and ``forward`` (the same on the forward-leaning branch).

Bad flags (seeds outside the env's range [0, 2**64), an ``--out`` folder that
cannot be created or written) are refused before any work (exit status 2). A run
in which a row failed or a score could not be normalised exits 1, its last line
naming those rows.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.policies import SHIPPED_SUFFIX
from eelenv.scene import Scene
from eelenv.tasks import LADDER, SCENES, ladder_scenes, rung_of, scene_of

from .controllers import SHAPE_WEIGHTS
from .references import GAINS, build_controller, clone_path, shipped_label, tuned_parameters
from .report import CLONE, LABELS, LEARNED, leaderboard, table, unscored, write_report
from .scoring import DEFAULT_SEEDS, TRAIN_SEEDS, Score, normalise

__all__ = ["CLONE", "GAINS", "LABELS", "LEARNED", "SHAPE_WEIGHTS", "SHIPPED_SUFFIX",
           "base_stability", "build_controller", "compare", "comparison_controllers",
           "leaderboard", "main", "shipped_label", "tuned_controllers", "unscored"]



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


def tuned_controllers(scene: Scene, *, quick: bool, extra: Sequence[tuple[str, Any]] = ()
                      ) -> tuple[list[tuple[str, Any]], dict[str, Any], dict[str, Score]]:
    """The controllers of a scene, tuned on training seeds. A controller that does not
    apply (``NotApplicable``) or fails to build is a row saying so (third value), not
    an abort."""
    from .controllers import NotApplicable

    tuned, rows = tuned_parameters(scene, quick=quick)
    ctrls: list[tuple[str, Any]] = []
    for label in LABELS:
        if label in rows:
            continue
        try:
            ctrls.append((label, build_controller(scene, label, tuned)))
        except NotApplicable as exc:
            rows[label] = Score.unavailable(label, "n/a", str(exc))
        except Exception as exc:  # noqa: BLE001 - a row with the message, not an abort
            rows[label] = Score.unavailable(label, "failed", f"{type(exc).__name__}: {exc}")
    ctrls.extend(extra)
    return ctrls, tuned, rows


def _has_shipped(scene: str) -> bool:
    """A policy ships for ``scene`` and stable-baselines3 is installed (without
    importing it here)."""
    import importlib.util

    from eelenv.policies import shipped_policy_path

    return (shipped_policy_path(scene).exists()
            and importlib.util.find_spec("stable_baselines3") is not None)


#: Steps of the probe that times every controller before the evaluation.
PROBE_STEPS = 3
#: Aimed-at length (s) of one job of the evaluation; longer runs are split by seeds.
CHUNK_SECONDS = 4.0


def _probe(policy: Any, scene: Scene, copies: int) -> tuple[float, float]:
    """Seconds of the first step (where a controller does its per-episode set-up, e.g.
    a static optimum) and per later step (the median of PROBE_STEPS) of ``policy`` and
    the batched env with ``copies`` copies."""
    from eelenv.envs.vector import GardenEelVectorEnv

    env = GardenEelVectorEnv(num_envs=copies, scene=scene)
    if hasattr(policy, "bind_env"):
        policy.bind_env(env)
    try:
        obs, _ = env.reset(seed=list(range(copies)))
        state, start, times = None, np.ones(copies, dtype=bool), []
        for _ in range(PROBE_STEPS + 1):
            t0 = time.perf_counter()
            a, state = policy.predict(obs, state, episode_start=start, deterministic=True)
            start = np.zeros(copies, dtype=bool)
            obs, *_ = env.step(np.asarray(a, dtype=np.float64).reshape(copies, -1))
            times.append(time.perf_counter() - t0)
    finally:
        env.close()
    return float(times[0]), float(np.median(times[1:]))


def _prepare(name: str, scene: Scene, *, quick: bool, copies: int, kicks: int,
             labels: Sequence[str], unprobed: Sequence[str] = ()) -> dict[str, Any]:
    """Phase 1 of a scene (one job): its stability, the tuning, which controllers
    apply and the expected seconds of each one's evaluation (from a probe; NaN for
    the labels ``unprobed``, whose episodes are not run)."""
    stab = base_stability(scene)
    ctrls, tuned, rows = tuned_controllers(scene, quick=quick)
    built = dict(ctrls)
    for label in labels:
        try:
            built[label] = build_controller(scene, label, tuned, name)
        except Exception as exc:  # noqa: BLE001 - a row with the message, not an abort
            rows[label] = Score.unavailable(label, "failed", f"{type(exc).__name__}: {exc}")
    expected = {}
    for label, ctrl in built.items():
        if label in unprobed:
            expected[label] = math.nan
            continue
        try:
            first, per_step = _probe(ctrl, scene, copies)
        except Exception as exc:  # noqa: BLE001 - the evaluation will report it
            first = per_step = math.nan
            rows.setdefault(label, Score.unavailable(label, "failed",
                                                     f"{type(exc).__name__}: {exc}"))
        # the episodes plus the kick test (2 copies per kick, in still water)
        expected[label] = ((first + per_step * (scene.horizon - 1))
                           * (1.0 + 2.0 * kicks / copies))
    return {"stability": stab, "tuned": tuned, "rows": rows,
            "expected": {k: v for k, v in expected.items() if k not in rows}}


def _run_chunk(name: str, scene: Scene, label: str, tuned: dict[str, Any],
               seeds: Sequence[int], kick_seeds: Sequence[int], first: bool,
               policy: Any = None) -> dict[str, Any]:
    """Phase 2 (one job): one controller on a chunk of the held-out seeds, rebuilt in
    this process from its tuned parameters unless given. The first chunk also runs
    the kick test, the growth rate and the trace of the figure; with no ``seeds``, only
    those (the expert whose episodes ship)."""
    from .rollout import episode_metrics, growth_rate_of, kick_metrics

    ctrl = policy if policy is not None else build_controller(scene, label, tuned, name)
    out: dict[str, Any] = {"metrics": episode_metrics(ctrl, scene, seeds, kick_seeds=kick_seeds)
                           if len(seeds) else kick_metrics(ctrl, scene, kick_seeds)}
    if first:
        out["growth"] = growth_rate_of(ctrl, scene.dt)
        # the first held-out seed (the kick test's first one, without episodes)
        out["trace"] = _trace(ctrl, scene, int((seeds if len(seeds) else kick_seeds)[0]))
    return out


def _trace(policy: Any, scene: Scene, seed: int) -> dict[str, Any]:
    """One episode on the single env: deviation, cost and the final shape."""
    from eelenv.envs.garden_eel import GardenEelEnv

    from .rollout import play

    env = GardenEelEnv(scene=scene)
    obs, _ = env.reset(seed=seed)
    dev, cost = [], []
    shape = env.dtheta
    for s in play(policy, env, obs):
        dev.append(s.info["deviation"])
        cost.append(s.info["cost"])
        shape = env.dtheta
    t = env.task
    env.close()
    return {"deviation": dev, "cost": cost, "dtheta": shape.tolist(),
            "theta0": t.theta0.tolist(), "sigma": t.sigma.tolist()}


def compare(scenes: Sequence[str] = ("default", "forward"), *, seeds: Sequence[int] | None = None,
            episodes: int = 32, quick: bool = False, policies: Sequence[tuple[str, Any]] = (),
            out: str | Path | None = "results/compare", progress: bool = True,
            include_shipped: bool = True, workers: int | None = None, scheduler: Any = None,
            rerun_expert: bool = False, **scene_kwargs: Any) -> dict[str, Any]:
    """Score every controller on every scene; returns the report (also written).

    Two phases, each parallel (processes, or the Dask cluster ``scheduler``, as the
    sweeps: :func:`eelenv.workers.executor`): (1) per scene, its stability, the
    tuning on training seeds and a probe timing every controller whose episodes run;
    the expected time
    of (2) is printed; (2) per controller and chunk of the held-out seeds, the
    episodes (each chunk rebuilds its controller from the tuned parameters; the
    per-episode results are joined in seed order, so the scores do not depend on
    the chunking). ``workers=1`` runs everything in this process.

    The PPO policy shipped for a scene (``eelenv/data/ppo_<scene>.zip``, trained on
    that unmodified scene) joins it when present and torch/stable-baselines3 import.
    ``policies`` are (label, policy) pairs: a policy given as a file path runs in the
    workers, any other object in this process.

    The expert's episodes on seeds whose references ship (every rung's held-out seeds)
    are the shipped ones (:func:`~eelenv.baselines.references.shipped_episodes`), not
    run again: the scores are normalised against them anyway, and on the nonlinear
    rungs they are most of the comparison's time (about three minutes each). The kick
    test, the growth rate and the figure's trace of the expert still run, and its row
    says where its episodes come from (its ``seconds`` and solver counts are then the
    kick test's; ``extra["shipped_report"]`` is the shipped run's, over the file's
    seeds). Only an expert built as the shipped one was (the same tuned shape weight;
    ``quick`` tunes on fewer seeds) takes them. ``rerun_expert`` runs its episodes too
    and reports their drift from the shipped ones (as the passive row's always is).

    ``seeds`` (or ``episodes``) and ``out`` are checked before the work: a seed the env
    would refuse, or a folder that cannot be created and written, is a ``ValueError``
    naming it.
    """
    # The episodes need the env extra (gymnasium) and the expert the control extra
    # (casadi): import them here so a missing one fails in this process, naming it,
    # and not as a failed row from every worker.
    import eelenv.envs.vector  # noqa: F401
    from eelenv.validation import check_int, check_out_dir
    from eelenv.workers import executor

    unknown = [s for s in scenes if s not in SCENES]
    if unknown:
        raise ValueError(f"unknown scene(s) {unknown}; choose from {list(SCENES)}")
    if workers is not None:
        workers = check_int(workers, "workers", lo=1)
    seeds = _checked_seeds(seeds, episodes)
    kicks = 4 if quick else 8
    paths = [(lab, str(p)) for lab, p in policies if isinstance(p, (str, Path))]
    objects = [(lab, p) for lab, p in policies if not isinstance(p, (str, Path))]
    say = print if progress else (lambda *a, **k: None)
    built = {name: scene_of(name, **scene_kwargs) for name in scenes}  # bad fields: ValueError
    if out is not None:  # before the work, not after it
        check_out_dir(out, "out")

    report: dict[str, Any] = {"seeds": list(seeds), "scenes": {}}
    t0 = time.perf_counter()
    shipped = {} if rerun_expert else _shipped_expert_episodes(built, seeds)
    with executor(scheduler, workers) as (ex, slots):
        # -- phase 1: stability, tuning, probes (one job per scene) ------------------
        say(f"compare: tuning {len(scenes)} scene(s) on {slots} worker(s)…", flush=True)
        prep, asked, learned = _prepare_scenes(ex, built, [path for _, path in paths],
                                               include_shipped and not scene_kwargs,
                                               quick=quick, copies=len(seeds), kicks=kicks,
                                               expert_shipped=set(shipped),
                                               progress=progress)
        label_of = {path: lab for lab, path in paths}
        shipped = _as_shipped(shipped, prep)

        # -- phase 2: the episodes (one job per controller and chunk of seeds) -------
        jobs, total = _submit_episodes(ex, slots, scenes, built, prep, seeds, kicks, shipped)
        say(f"compare: expected time of the evaluation ≈ {total / slots:.0f} s on {slots} "
            f"worker(s) ({len(jobs)} jobs; from the first {PROBE_STEPS + 1} steps of every "
            "controller: lost episodes end sooner, nonlinear motions that grow later "
            "take longer)", flush=True)
        t_eval = time.perf_counter()
        results = _gather(jobs, objects, built, seeds, kicks, label_of, progress)
        report["expected_seconds"] = total / slots
        report["evaluation_seconds"] = time.perf_counter() - t_eval
        say(f"compare: the evaluation took {report['evaluation_seconds']:.0f} s "
            f"(expected {report['expected_seconds']:.0f} s)", flush=True)

    for name in scenes:
        parts = {label: r for (sc_name, label), r in results.items() if sc_name == name}
        report["scenes"][name] = _scene_report(built[name], prep[name], parts, label_of,
                                               asked[name], learned[name], seeds, say,
                                               progress, shipped.get(name))
    report["seconds"] = time.perf_counter() - t0
    report["workers"] = slots
    if out is not None:
        write_report(report, Path(out))
    return report


def _prepare_scenes(ex: Any, built: dict[str, Scene], paths: list[str], shipped: bool, *,
                    quick: bool, copies: int, kicks: int, expert_shipped: set[str],
                    progress: bool
                    ) -> tuple[dict[str, Any], dict[str, list[str]], dict[str, Any]]:
    """Phase 1, one job per scene (:func:`_prepare`); returns each scene's preparation,
    its extra rows in table order (the policy files, then, ``shipped``: the
    unmodified scene, the shipped learned policy and the expert clone where they ship)
    and its shipped learned policy's row, ``{"label", "algo"}`` (None where none is
    compared): the report's ``learned`` entry, which the leaderboard's column reads.
    The scenes of ``expert_shipped`` do not probe their expert (its episodes ship)."""
    import concurrent.futures as cf

    from eelenv.policies import shipped_algo, shipped_policy_path
    from eelenv.progress import progress as progress_bar

    jobs, asked, learned = {}, {}, {}
    for name, scene in built.items():
        labels = list(paths)
        learned[name] = None
        if shipped and _has_shipped(name):  # trained on the unmodified scene only
            learned[name] = {"label": shipped_label(name),
                             "algo": shipped_algo(shipped_policy_path(name))}
            labels.append(learned[name]["label"])
        if shipped and clone_path(name).exists():
            labels.append(CLONE)
        asked[name] = labels
        jobs[name] = ex.submit(_prepare, name, scene, quick=quick, copies=copies,
                               kicks=kicks, labels=labels,
                               unprobed=("expert",) if name in expert_shipped else ())
    bar = progress_bar(total=len(jobs), desc="compare: tuning", unit="scene",
                       enabled=progress, leave=False)
    for fut in cf.as_completed(jobs.values()):
        bar.update(1)
        fut.result()
    bar.close()
    return {name: fut.result() for name, fut in jobs.items()}, asked, learned


def _gather(jobs: list[tuple[str, str, int, Any]], objects: list[tuple[str, Any]],
            built: dict[str, Scene], seeds: tuple[int, ...], kicks: int,
            label_of: dict[str, str], progress: bool) -> dict[tuple[str, str], dict[int, Any]]:
    """Phase 2's results by (scene, label) and chunk: the in-process policies run here
    while the workers work, then the workers' chunks as they finish (an exception is
    kept as the chunk's result: the row says so, the others run)."""
    import concurrent.futures as cf

    from eelenv.progress import progress as progress_bar

    results: dict[tuple[str, str], dict[int, Any]] = {}
    for name, scene in built.items():
        for label, pol in objects:
            try:
                results.setdefault((name, label), {})[0] = _run_chunk(
                    name, scene, label, {}, seeds, seeds[:kicks], True, policy=pol)
            except Exception as exc:  # noqa: BLE001 - the row says so
                results.setdefault((name, label), {})[0] = exc
    bar = progress_bar(total=len(jobs), desc="compare: episodes", unit="job",
                       enabled=progress, leave=False)
    index = {fut: (name, label, i) for name, label, i, fut in jobs}
    for fut in cf.as_completed(index):
        name, label, i = index[fut]
        try:
            res = fut.result()
        except Exception as exc:  # noqa: BLE001 - the row says so; the others run
            res = exc
        results.setdefault((name, label), {})[i] = res
        bar.update(1)
        bar.set_postfix_str(f"{name}: {label_of.get(label, label)}")
    bar.close()
    return results


def _checked_seeds(seeds: Sequence[int] | None, episodes: int) -> tuple[int, ...]:
    """The held-out seeds: ``seeds``, or ``episodes`` from the first default one, each
    by the env's own rule (a seed it refuses would fail every row)."""
    from eelenv.envs.garden_eel import check_seed
    from eelenv.validation import check_int

    if seeds is None:
        episodes = check_int(episodes, "episodes", lo=2)
        seeds = tuple(range(DEFAULT_SEEDS[0], DEFAULT_SEEDS[0] + episodes))
    if len(seeds) == 0:
        raise ValueError("seeds must not be empty")
    checked = []
    for i, s in enumerate(seeds):
        seed = check_seed(s, f"seeds[{i}]")
        if seed is None:
            raise ValueError(f"seeds[{i}] must be a non-negative integer, got None")
        checked.append(seed)
    return tuple(checked)


def _submit_episodes(ex: Any, slots: int, scenes: Sequence[str], built: dict[str, Scene],
                     prep: dict[str, Any], seeds: tuple[int, ...], kicks: int,
                     shipped: dict[str, Any]) -> tuple[list[tuple[str, str, int, Any]], float]:
    """Phase 2's jobs: per scene and controller, its held-out seeds in chunks (as many as
    its probed time fills, at most one per worker and two seeds each), submitted
    longest first (the last job to finish is then a short one); the expert of a scene
    in ``shipped`` (its episodes ship) runs one job without episodes, not probed and
    so neither counted in the expected total nor ranked: it goes first, with the
    controllers whose probe failed. Returns the jobs (scene, label, chunk, future) and
    their expected total seconds."""
    specs: list[tuple[float, str, str, int, tuple[int, ...]]] = []
    total = 0.0
    for name in scenes:
        for label, secs in prep[name]["expected"].items():
            if label == "expert" and name in shipped:  # not probed: a trace episode and the
                specs.append((math.inf, name, label, 0, ()))  # kicks, first among equals
                continue
            chunks = 1
            if math.isfinite(secs):
                total += secs
                chunks = max(1, min(slots, math.ceil(secs / CHUNK_SECONDS), len(seeds) // 2))
            each = secs / chunks if math.isfinite(secs) else math.inf
            for i, part in enumerate(np.array_split(np.asarray(seeds), chunks)):
                specs.append((each, name, label, i, tuple(int(s) for s in part)))
    specs.sort(key=lambda spec: -spec[0])  # stable: equal times keep their order
    jobs: list[tuple[str, str, int, Any]] = []
    for _, name, label, i, part in specs:
        fut = ex.submit(_run_chunk, name, built[name], label, prep[name]["tuned"], part,
                        seeds[:kicks] if i == 0 else (), i == 0)
        jobs.append((name, label, i, fut))
    return jobs, total


def _shipped_expert_episodes(built: dict[str, Scene], seeds: tuple[int, ...]
                             ) -> dict[str, dict[str, Any]]:
    """The scenes of ``built`` whose expert episodes on ``seeds`` ship, with what
    :func:`~eelenv.baselines.references.shipped_episodes` gives of them; a file that
    cannot be used leaves its scene out (its expert runs, and the normalisation warns
    why)."""
    from .references import shipped_episodes

    out = {}
    for name, scene in built.items():
        try:
            got = shipped_episodes(scene, seeds, "expert")
        except ValueError:
            continue
        if got is not None:
            out[name] = got
    return out


def _as_shipped(shipped: dict[str, dict[str, Any]], prep: dict[str, Any]
                ) -> dict[str, dict[str, Any]]:
    """Those of ``shipped`` whose expert this run builds as the shipped one was built
    (the same tuned shape weight: ``--quick`` tunes on fewer seeds and may pick
    another; then the expert runs)."""
    def weight(tuned: dict[str, Any]) -> float:
        return tuned.get("lqr_shape_weight", 0.0)  # as build_controller reads it

    return {name: got for name, got in shipped.items()
            if weight(prep[name]["tuned"]) == weight(got["tuned"])}


def _scene_report(scene: Scene, p: dict[str, Any], results: dict[str, dict[int, Any]],
                  label_of: dict[str, str], asked: list[str], learned: dict[str, str] | None,
                  seeds: tuple[int, ...], say: Any, progress: bool,
                  expert_shipped: dict[str, Any] | None = None) -> dict[str, Any]:
    """One scene's entry of the report: its rows (each joined from its chunks in seed
    order, or failed with the first chunk's error), in table order, normalised against
    the shipped references, and which row is the shipped learned policy (``learned``).
    ``expert_shipped``: the expert's shipped episodes (:func:`_shipped_expert_episodes`),
    which its row joins to the kick test of its one job."""
    from .scoring import merge_metrics, summarise

    rows = {label_of.get(k, k): v for k, v in p["rows"].items()}
    traces = {}
    from_shipped = False  # the expert's row is its shipped episodes
    for label, parts in results.items():
        shown = label_of.get(label, label)
        errors = [r for r in parts.values() if isinstance(r, Exception)]
        if errors:
            e = errors[0]
            rows[shown] = Score.unavailable(shown, "failed", f"{type(e).__name__}: {e}",
                                            len(seeds))
            continue
        ordered = [parts[i] for i in sorted(parts)]
        metrics = [r["metrics"] for r in ordered]
        reused = label == "expert" and expert_shipped is not None
        if reused:  # the shipped episodes; this run's kick test, its report and time
            metrics = [{**expert_shipped["episodes"], "recovery": metrics[0]["recovery"],
                        "report": metrics[0]["report"], "seconds": metrics[0]["seconds"]}]
        try:
            rows[shown] = summarise(shown, scene, merge_metrics(metrics),
                                    growth_rate=ordered[0]["growth"])
        except Exception as exc:  # noqa: BLE001 - the row says so; the others stand
            rows[shown] = Score.unavailable(shown, "failed",
                                            f"{type(exc).__name__}: {exc}", len(seeds))
            continue
        traces[shown] = ordered[0]["trace"]
        if reused:
            from_shipped = True
            row = rows[shown]
            shipped_report = expert_shipped["episodes"]["report"]
            row.extra["shipped_report"] = shipped_report
            fell = shipped_report.get("fallbacks")
            row.note = ((row.note + "; ") if row.note else "") + (
                f"episodes shipped ({expert_shipped['file']}"
                + (f", whose run had {fell} solver fallbacks" if fell else "")
                + "; --rerun-expert runs them; seconds and solver counts: the kick test's)")
    # table order: the comparison's own, then the extra rows as asked (not as the jobs
    # happened to finish)
    order = [*LABELS, *(label_of.get(k, k) for k in asked)]
    scores = {k: rows[k] for k in order if k in rows}
    scores.update({k: v for k, v in rows.items() if k not in scores})
    references = _normalise_against_references(scene, seeds, scores, say, progress=progress,
                                               rerun=("passive",) if from_shipped
                                               else ("passive", "expert"))
    return {"scene": {k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf")
                      for k, v in scene.__dict__.items()},
            "stability": p["stability"], "tuned": p["tuned"], "references": references,
            "scores": {k: v.as_dict() for k, v in scores.items()},
            "traces": {k: traces[k] for k in scores if k in traces}, "learned": learned}


def _normalise_against_references(scene: Scene, seeds: Sequence[int],
                                  scores: dict[str, Score], say: Any, *,
                                  progress: bool, rerun: Sequence[str] = ("passive", "expert")
                                  ) -> dict[str, Any]:
    """Score the rows of one scene against its references: the shipped ones where they
    cover the seeds (this run's rows of ``rerun``, the passive and expert rows whose
    episodes ran here, are then compared with them,
    :func:`~eelenv.baselines.references.drift`, and scored like any row), else this
    run's own passive and expert rows; and against the hindsight ceiling where one is
    defined. Returns what the report says of the references (``expert_episodes``:
    "this run" or "shipped")."""
    import warnings

    from .ceiling import ceiling_costs
    from .references import drift, shipped_references

    try:
        refs = shipped_references(scene, seeds)
        refused = ""
    except ValueError as exc:
        refs, refused = None, str(exc)
        warnings.warn(f"shipped references not used, this run's are: {exc}",
                      RuntimeWarning, stacklevel=2)
    costs, ceiling_note = ceiling_costs(scene, seeds, show=progress)
    out: dict[str, Any] = {"ceiling": ceiling_note,
                           "expert_episodes": "this run" if "expert" in rerun else "shipped"}
    if refs is None:
        normalise(scores, passive="passive", expert="expert", ceiling=costs,
                  ceiling_note=ceiling_note)
        out["source"] = "this run" + (f" (shipped refused: {refused})" if refused else "")
        return out
    normalise(scores, refs=refs, ceiling=costs, ceiling_note=ceiling_note)
    out.update(source=refs["source"], provenance=refs["provenance"], drift={})
    for who in rerun:
        row = scores.get(who)
        if row is None or row.status != "ok":
            continue
        d = drift(row, refs[who], seeds)
        out["drift"][who] = d
        if d["episodes_moved"]:
            flips = ", ".join(f"{f['seed']} {f['shipped']}→{f['now']}" for f in d["flipped"])
            say(f"compare: this run's {who} differs from the shipped references on "
                f"{len(d['episodes_moved'])} episode(s) (largest cost-rate difference "
                f"{d['max_cost_rate_difference']:.3g}"
                + (f"; flipped: {flips}" if flips else "") + "); the scores use the "
                "shipped references", flush=True)
    return out


def build_parser() -> Any:
    """The ``eelenv compare`` command line."""
    import argparse

    from eelenv.progress import terminal_text

    ap = argparse.ArgumentParser(prog="eelenv compare", description=terminal_text(__doc__))
    ap.add_argument("--scenes", nargs="+", default=None,
                    help=f"scenes to compare: {list(SCENES)} (default: default forward)")
    ap.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                    help="ladder rungs to compare, by id or scene name, or 'ladder' for the "
                         "whole ladder: " + ", ".join(r.id for r in LADDER))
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
    ap.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: one per core; 1: this process only)")
    ap.add_argument("--scheduler", default=None,
                    help="a Dask scheduler address: run the jobs on that cluster")
    ap.add_argument("--rerun-expert", action="store_true",
                    help="run the expert's episodes although its references ship for the "
                         "seeds, and print their drift from the shipped ones (the nonlinear "
                         "rungs' experts take about three minutes each)")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    return ap


def _policy_flags(specs: Sequence[str]) -> list[tuple[str, str]]:
    """``--policy NAME=PATH`` flags as (label, path), each file present (the workers
    load it)."""
    extra = []
    for spec in specs:
        label, _, path = spec.partition("=")
        if not path:
            raise ValueError(f"--policy must be NAME=PATH, got {spec!r}")
        if not Path(path).exists():
            raise ValueError(f"--policy {spec!r}: no file {path!r}")
        extra.append((label, path))
    return extra


def _set_flags(specs: Sequence[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` flags as Scene overrides (a value JSON where it parses, else
    the string, e.g. dynamics=nonlinear)."""
    overrides: dict[str, Any] = {}
    for spec in specs:
        field, _, value = spec.partition("=")
        if not value:
            raise ValueError(f"--set must be FIELD=VALUE, got {spec!r}")
        try:
            overrides[field] = json.loads(value)
        except json.JSONDecodeError:
            overrides[field] = value
    return overrides


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.scenes is not None and args.tasks is not None:
        ap.error("give --scenes or --tasks, not both")
    if args.tasks is not None:
        keys = ladder_scenes() if args.tasks == ["ladder"] else args.tasks
        try:
            scenes = [rung_of(k).scene for k in keys]
        except ValueError as exc:
            ap.error(f"--tasks: {exc}")
    else:
        scenes = args.scenes or ["default", "forward"]
    extra = _policy_flags(args.policy)
    overrides = _set_flags(args.set)
    if args.episodes < 2:
        raise ValueError(f"--episodes must be at least 2, got {args.episodes!r}")
    # every seed within the env's range, before the work (a refused seed fails every row)
    from eelenv.envs.garden_eel import check_seed

    check_seed(args.first_seed, "--first-seed")
    check_seed(args.first_seed + args.episodes - 1,
               "--first-seed + --episodes - 1 (the last episode's seed)")
    seeds = tuple(range(args.first_seed, args.first_seed + args.episodes))
    if set(seeds) & set(TRAIN_SEEDS):
        raise ValueError("evaluation seeds must not overlap the tuning seeds "
                         f"{TRAIN_SEEDS[0]}…{TRAIN_SEEDS[-1]}")
    from eelenv.validation import check_out_dir

    check_out_dir(args.out, "--out")  # before the work, not after it
    rep = compare(scenes, seeds=seeds, quick=args.quick, policies=extra, out=args.out,
                  progress=args.progress, workers=args.workers, scheduler=args.scheduler,
                  rerun_expert=args.rerun_expert, **overrides)
    print(table(rep))
    print("\nleaderboard (score [95 % CI], survival):\n" + leaderboard(rep))
    print(f"\nwrote {args.out}/compare.json, compare.txt, leaderboard.md, compare.png "
          f"({rep['seconds']:.0f} s)", flush=True)
    bad = unscored(rep)
    if bad:
        n = sum(map(len, bad.values()))
        rows = "; ".join(f"{name}: " + ", ".join(f"{label} ({why})" for label, why in got)
                         for name, got in bad.items())
        print(f"eelenv compare: {n} row{'s' if n != 1 else ''} failed or could not be "
              f"normalised: {rows}", file=sys.stderr)
        return 1
    return 0


def comparison_controllers(scene: Scene, *, quick: bool = False) -> dict[str, Any]:
    """The comparison's controllers of ``scene`` by label ("passive", "proprioceptive",
    "lqr", "mpc", "expert", "expert-static"), tuned on the training seeds exactly as
    :func:`compare` tunes them; a controller that does not apply or fails to build is
    left out (``compare`` reports why). For the datasets and the animation."""
    ctrls, _, _ = tuned_controllers(scene, quick=quick)
    return dict(ctrls)
