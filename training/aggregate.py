"""Score training runs the way RL papers report them (rliable), per (algorithm, rung).

    python -m eelenv.training.aggregate runs/ladder --out results/aggregate

Reads every run folder given (a folder holding ``summary.json``, or any folder
below which run folders lie, such as an archive of
:mod:`eelenv.training.archive`) written by :mod:`eelenv.training.train`: the final
model's expert-normalised score on the held-out seeds (``summary.json``,
``final.score``: passive 0, the task's expert 1, as on the leaderboard) and the
evaluations during training
(``eval.csv``: ``step``, ``seconds``, ``score``). Runs are grouped by (algorithm,
ladder rung) over their training seeds; for each group, with rliable (Agarwal et
al. 2021, "Deep RL at the edge of the statistical precipice"):

* the interquartile mean IQM (the mean of the middle 50 % of the runs' scores,
  ``scipy.stats.trim_mean(s, 0.25)``) and the mean;
* the optimality gap at γ = 1, ``mean(max(1 − s, 0))``: how far below the expert;
* 95 % stratified-bootstrap confidence intervals of both (``--reps`` resamples of
  the runs within each rung, percentile method);
* steps and wall seconds to 0.9 of the expert: the first evaluation in
  ``eval.csv`` with score ≥ 0.9 (per run; wall time includes the evaluations);
  the median over the runs that reach it and how many did.

A ``scores.csv`` found below RUN_DIRS (:data:`TRANSCRIBED`)
adds runs whose folders are gone, with the scores written down of them: they
count in the statistics; their rows have no learning curve, wall time or
steps-to-0.9 ("n/a": not recorded, which is not "never reached").

Per algorithm over all its rungs (when every rung has the same number of runs,
rliable's runs × tasks matrix): IQM, optimality gap and the performance profile
(fraction of runs with score > τ) with bootstrap bands.

Writes ``aggregate.json``, ``aggregate.md`` (the table) and the PNGs
``performance_profile.png``, ``learning_curves_steps.png`` and
``learning_curves_seconds.png`` (score against env steps and against wall seconds,
one panel per rung, each training seed a thin line, their mean over seeds a thick
one on the steps axis).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import warnings
from collections import defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["THRESHOLD", "TRANSCRIBED", "aggregate", "collect", "first_reach", "main", "markdown",
           "select"]

from eelenv.tasks import REACHED

#: The fraction of the expert reported as "steps and seconds to" (the ladder's).
THRESHOLD = REACHED
#: The optimality gap's γ on the expert-normalised score (the expert is 1).
GAMMA = 1.0
#: τ grid of the performance profiles.
TAUS = np.linspace(-0.25, 1.25, 61)


def _label(scene: str) -> str:
    """A run's rung: the ladder id of its scene (else the scene name)."""
    from eelenv.tasks import LADDER

    return next((r.id for r in LADDER if r.scene == scene), scene)


def _read_eval(path: Path) -> list[dict[str, float]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    try:
        return [{k: float(r[k]) for k in ("step", "seconds", "score")} for r in rows]
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: not an eval.csv of train.py ({e!r})") from None


def first_reach(curve: Sequence[dict[str, float]], threshold: float = THRESHOLD
                ) -> dict[str, float]:
    """Step and seconds of the first evaluation with score ≥ ``threshold`` (NaN: never)."""
    for r in curve:
        if r["score"] >= threshold:
            return {"step": r["step"], "seconds": r["seconds"]}
    return {"step": math.nan, "seconds": math.nan}


def _finite_or_none(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def _run(summary: Path) -> dict[str, Any]:
    try:
        s = json.loads(summary.read_text())
        cfg = s["config"]
        run = {"path": str(summary.parent), "algo": str(cfg["algo"]),
               "rung": _label(str(cfg["scene"])), "seed": int(cfg["seed"]),
               "steps": int(s["steps"]), "train_seconds": float(s["train_seconds"]),
               "score": float(s["final"]["score"]),
               "survival": float(s["final"]["survival"]),
               # best/: the model chosen on the validation seeds, scored on the held-out
               "chosen": _finite_or_none((s.get("best_on_validation") or {}).get("score"))}
    except (OSError, KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{summary}: not a summary.json of train.py ({e!r})") from None
    run["ceiling"], run["ceiling_note"], run["above_ceiling"] = _ceiling_of(s, summary)
    if "expert" not in s.get("references", {}):  # scored on MPC before the ladder's score
        raise ValueError(f"{summary}: scored against MPC (a run from before the score was the "
                         f"task's expert's); its scores do not mix with the others: rerun it")
    if not math.isfinite(run["score"]):
        raise ValueError(f"{summary}: final score {run['score']} is not finite")
    run["curve"] = _read_eval(summary.parent / "eval.csv")
    run["to_threshold"] = first_reach(run["curve"])
    return run


#: A run's episode is above the ceiling where it costs less by more than this (cost
#: rate; the shipped episodes' own rounding is below 1e-9).
ABOVE_TOL = 1e-9


def _ceiling_of(s: dict[str, Any], summary: Path
                ) -> tuple[float | None, str | None, int | None]:
    """The final model's fraction of the hindsight ceiling on its held-out seeds (passive
    0, the ceiling 1; :func:`eelenv.baselines.scoring.ceiling_fraction`), from the cost
    rates the run recorded (its own and its references' passive, on the seeds its
    references name) and the shipped ceilings of its scene, with ``None`` and why where
    it cannot be had: no cost rates recorded, scene overrides (another scene than the
    one the ceilings ship for), or no ceiling shipped for the scene or those seeds.
    Third: on how many of its episodes the run costs less than the ceiling (None
    without per-episode costs): a best-known ceiling (the nonlinear rungs) is a lower
    bound on the optimum, and a run above it shows where it is loose."""
    from eelenv.baselines.ceiling import ceiling_costs
    from eelenv.baselines.scoring import ceiling_fraction
    from eelenv.tasks import scene_of

    cfg, refs, final = s["config"], s.get("references", {}), s["final"]
    cost, passive = final.get("cost_rate"), (refs.get("passive") or {}).get("cost_rate")
    seeds = refs.get("seeds")
    if not (isinstance(cost, (int, float)) and isinstance(passive, (int, float)) and seeds):
        return None, "the run recorded no cost rates", None
    if cfg.get("scene_kwargs"):
        return None, "scene overrides (the shipped ceilings are the named scene's)", None
    if final.get("episodes") not in (None, len(seeds)):
        raise ValueError(f"{summary}: final scored {final.get('episodes')} episodes, its "
                         f"references name {len(seeds)} seeds")
    costs, why = ceiling_costs(scene_of(str(cfg["scene"])), [int(x) for x in seeds],
                               show=False)
    if costs is None:
        return None, why, None
    own = final.get("episode_costs")
    above = (int(np.sum(np.asarray(own, dtype=float) < np.asarray(costs) - ABOVE_TOL))
             if own is not None and len(own) == len(costs) else None)
    return float(ceiling_fraction(float(cost), float(passive), costs)), None, above



#: The file of transcribed run records (runs whose folders are gone).
TRANSCRIBED = "scores.csv"
#: The columns of a transcribed ``scores.csv`` (``chosen``: the best/ model's score or
#: empty; ``source``: where the numbers were read).
TRANSCRIBED_COLUMNS = ("algo", "rung", "seed", "steps", "score", "chosen", "source")


def _transcribed(path: Path) -> list[dict[str, Any]]:
    """The runs of a ``scores.csv``: scores without a curve (see the module docstring)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    runs = []
    for i, r in enumerate(rows, 1):
        try:
            if set(r) != set(TRANSCRIBED_COLUMNS) or not r["source"].strip():
                raise ValueError(f"columns must be {TRANSCRIBED_COLUMNS}, source non-empty")
            run = {"path": f"{path}#{i}", "algo": r["algo"], "rung": _label(r["rung"]),
                   "seed": int(r["seed"]), "steps": int(float(r["steps"])),
                   "train_seconds": None, "score": float(r["score"]), "survival": None,
                   "chosen": float(r["chosen"]) if r["chosen"].strip() else None,
                   "source": r["source"], "curve": None, "ceiling": None,
                   "ceiling_note": "a transcribed score, against the expert of its day, "
                                   "without the cost rates to place it against the ceiling",
                   "to_threshold": {"step": math.nan, "seconds": math.nan}}
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise ValueError(f"{path}, record {i}: not a transcribed run record ({e})") from None
        if not math.isfinite(run["score"]):
            raise ValueError(f"{path}, record {i}: score {run['score']} is not finite")
        runs.append(run)
    return runs


def collect(run_dirs: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Every run below ``run_dirs`` (run folders and transcribed ``scores.csv``);
    ``ValueError`` naming RUN_DIRS for a missing folder, one without runs, or the
    same (algorithm, rung, seed) twice."""
    if not run_dirs:
        raise ValueError("RUN_DIRS: give at least one run folder")
    runs: list[dict[str, Any]] = []
    for d in run_dirs:
        d = Path(d)
        if not d.is_dir():
            raise ValueError(f"RUN_DIRS: {d} is not a folder")
        found = sorted(d.glob("**/summary.json"))
        written = sorted(d.glob(f"**/{TRANSCRIBED}"))
        if not found and not written:
            raise ValueError(f"RUN_DIRS: no summary.json of a finished run below {d}")
        runs.extend(_run(p) for p in found)
        for p in written:
            runs.extend(_transcribed(p))
    seen: dict[tuple[str, str, int], str] = {}
    for r in runs:
        key = (r["algo"], r["rung"], r["seed"])
        if key in seen:
            raise ValueError(f"RUN_DIRS: {key} twice, in {seen[key]} and {r['path']}")
        seen[key] = r["path"]
    return runs


@contextmanager
def _global_seed(seed: int) -> Iterator[None]:
    """Seed NumPy's global RNG for a block and put its state back afterwards.

    rliable 1.2 draws its bootstrap resamples from the global RNG
    (``StratifiedBootstrap.update_indices`` calls ``np.random.choice``) and ignores
    the ``random_state`` it is given, so without this the intervals depend on
    whatever drew from it before (two calls in one process differed).
    """
    state = np.random.get_state()  # noqa: NPY002 - the RNG rliable draws from
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def select(runs: Sequence[dict[str, Any]], *, rungs: Sequence[str] | None = None,
           algos: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The runs of the given rungs (ids or scene names) and algorithms (``None``: all);
    ``ValueError`` naming ``--rungs``/``--algos`` for an unknown rung or a selection
    that leaves no run."""
    from eelenv.tasks import rung_of

    out = list(runs)
    if rungs is not None:
        try:
            ids = {rung_of(r).id for r in rungs}
        except ValueError as e:
            raise ValueError(f"--rungs: {e}") from None
        out = [r for r in out if r["rung"] in ids]
    if algos is not None:
        out = [r for r in out if r["algo"] in set(algos)]
    if not out:
        raise ValueError(f"--rungs/--algos: no run of {rungs or 'any rung'} by "
                         f"{algos or 'any algorithm'} below RUN_DIRS")
    return out


def _interval(scores: dict[str, np.ndarray], func: Any, reps: int, seed: int
              ) -> tuple[dict[str, float], dict[str, list[float]]]:
    """rliable's stratified-bootstrap point estimates and 95 % intervals."""
    from rliable import library as rly

    with warnings.catch_warnings(), _global_seed(seed):
        # arch's note on its own RandomState argument
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates(scores, func, reps=reps,
                                               random_state=np.random.RandomState(seed))
    return ({k: float(np.squeeze(v)) for k, v in point.items()},
            {k: [float(x) for x in np.ravel(v)] for k, v in ci.items()})


def _metrics(scores: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, Any]:
    """IQM, mean and optimality gap (γ = 1) with intervals, for runs × tasks matrices."""
    from rliable import metrics

    out: dict[str, Any] = {k: {} for k in scores}
    funcs = {"iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean,
             "optimality_gap": lambda s: metrics.aggregate_optimality_gap(s, GAMMA)}
    for name, f in funcs.items():
        point, ci = _interval(scores, lambda s, f=f: np.array([f(s)]), reps, seed)
        for k in scores:
            out[k][name] = point[k]
            out[k][f"{name}_ci"] = ci[k]
    return out


def aggregate(runs: Sequence[dict[str, Any]], reps: int = 2000, seed: int = 0
              ) -> dict[str, Any]:
    """Groups (algorithm, rung) and per-algorithm results; see the module docstring."""
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 10:
        raise ValueError(f"reps must be an integer ≥ 10, got {reps!r}")
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        groups[(r["algo"], r["rung"])].append(r)
    mats = {f"{a}|{g}": np.array([[r["score"]] for r in rs]) for (a, g), rs in groups.items()}
    per = _metrics(mats, reps, seed)
    # against the hindsight ceiling (1 = the optimum knowing the current): the groups
    # whose every run has its fraction
    ceiled = {f"{a}|{g}": np.array([[r["ceiling"]] for r in rs])
              for (a, g), rs in groups.items()
              if all(r.get("ceiling") is not None for r in rs)}
    per_ceiling = _metrics(ceiled, reps, seed) if ceiled else {}
    rows = []
    for (a, g), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["seed"])
        st = np.array([r["to_threshold"]["step"] for r in rs])
        se = np.array([r["to_threshold"]["seconds"] for r in rs])
        hit = np.isfinite(st)
        # transcribed runs have no curve: steps-to-threshold is not recorded ("n/a")
        recorded = all(r["curve"] is not None for r in rs)
        rows.append({"algo": a, "rung": g, "n_runs": len(rs), "seeds": [r["seed"] for r in rs],
                     "curves_recorded": recorded,
                     "scores": [r["score"] for r in rs],
                     "chosen_scores": [None if r.get("chosen") is None else float(r["chosen"])
                                       for r in rs],
                     "survival": [r["survival"] for r in rs],
                     "steps": [r["steps"] for r in rs],
                     "train_seconds": [r["train_seconds"] for r in rs],
                     **per[f"{a}|{g}"],
                     "ceiling": ({"fractions": [r["ceiling"] for r in rs],
                                  "episodes_above": [r.get("above_ceiling") for r in rs],
                                  **per_ceiling[f"{a}|{g}"]} if f"{a}|{g}" in per_ceiling
                                 else {"why_not": sorted({r["ceiling_note"] for r in rs
                                                          if r.get("ceiling") is None})}),
                     "reached": int(hit.sum()) if recorded else None,
                     "steps_to_threshold": [None if not h else float(v) for h, v in zip(hit, st)],
                     "seconds_to_threshold": [None if not h else float(v)
                                              for h, v in zip(hit, se)],
                     "median_steps_to_threshold": float(np.median(st[hit]))
                     if recorded and hit.any() else None,
                     "median_seconds_to_threshold": float(np.median(se[hit]))
                     if recorded and hit.any() else None,
                     "paths": [r["path"] for r in rs]})
    # Per algorithm: a runs × rungs matrix, when every rung has as many runs.
    algos: dict[str, dict[str, list[float]]] = defaultdict(dict)
    for (a, g), rs in groups.items():
        algos[a][g] = [r["score"] for r in sorted(rs, key=lambda r: r["seed"])]
    rect = {a: np.array(list(d.values())).T for a, d in algos.items()
            if len({len(v) for v in d.values()}) == 1}
    overall = _metrics(rect, reps, seed) if rect else {}
    profiles: dict[str, Any] = {}
    if rect:
        from rliable import library as rly

        with _global_seed(seed):  # rliable's profile bootstrap draws from it
            prof, prof_ci = rly.create_performance_profile(rect, TAUS, reps=reps)
        profiles = {a: {"fraction_above": [float(x) for x in prof[a]],
                        "ci_low": [float(x) for x in prof_ci[a][0]],
                        "ci_high": [float(x) for x in prof_ci[a][1]]} for a in rect}
    skipped = sorted(set(algos) - set(rect))
    return {"threshold": THRESHOLD, "gamma": GAMMA, "reps": reps, "bootstrap_seed": seed,
            "confidence": 0.95, "groups": rows,
            "algorithms": {a: {"rungs": sorted(algos[a]), **overall[a]} for a in rect},
            "algorithms_not_aggregated": {a: "unequal numbers of runs per rung"
                                          for a in skipped},
            "taus": [float(t) for t in TAUS], "profiles": profiles}


def _fmt(x: float | None, ci: Sequence[float] | None = None) -> str:
    if x is None:
        return "—"
    return f"{x:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]" if ci is not None else f"{x:.3g}"


#: The parts of :func:`markdown`, in order.
PARTS = ("groups", "ceiling", "algorithms")


def markdown(res: dict[str, Any], parts: Sequence[str] = PARTS) -> str:
    """The tables of :func:`aggregate`: ``"groups"``, one row per (algorithm, rung);
    ``"ceiling"``, the groups against the hindsight ceiling; ``"algorithms"``, one row per
    algorithm over its rungs."""
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts:
        raise ValueError(f"parts must be some of {PARTS}, got {list(parts)!r}")
    out = []
    if "groups" in parts:
        out.append(_groups_table(res))
    if "ceiling" in parts:
        out.append(_ceiling_table(res))
    if "algorithms" in parts:
        out.append(_algorithms_table(res))
    return "\n".join(x for x in out if x)


def _groups_table(res: dict[str, Any]) -> str:
    t = res["threshold"]
    lines = [f"| algorithm | rung | runs | IQM [95 % CI] | mean [95 % CI] | optimality gap "
             f"(γ = {res['gamma']:g}) [95 % CI] | scores (by seed) | best/ (by seed) | "
             f"reached {t:g} | median steps to {t:g} | median seconds to {t:g} | "
             f"steps per run |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in res["groups"]:
        na = not g.get("curves_recorded", True)
        lines.append(
            f"| {g['algo']} | {g['rung']} | {g['n_runs']} | {_fmt(g['iqm'], g['iqm_ci'])} | "
            f"{_fmt(g['mean'], g['mean_ci'])} | "
            f"{_fmt(g['optimality_gap'], g['optimality_gap_ci'])} | "
            f"{', '.join(f'{s:.3f}' for s in g['scores'])} | "
            f"{', '.join('—' if s is None else f'{s:.3f}' for s in g.get('chosen_scores', ()))} | "
            + ("n/a | n/a | n/a | " if na else
               f"{g['reached']}/{g['n_runs']} | "
               f"{_fmt(g['median_steps_to_threshold'])} | "
               f"{_fmt(g['median_seconds_to_threshold'])} | ") +
            f"{', '.join(str(s) for s in sorted(set(g['steps'])))} |")
    lines.append("")
    lines.append(f"Score: the final model's expert-normalised score on the held-out seeds "
                 f"(best/: the model each run kept on the validation seeds, scored on the "
                 f"held-out ones; the statistics are the final models') "
                 f"(passive 0, the task's expert 1, as on the leaderboard). Intervals: 95 % "
                 f"stratified bootstrap over "
                 f"the runs (rliable, {res['reps']} resamples). Steps/seconds to {t:g}: first "
                 f"evaluation during training at or above it (wall seconds include the "
                 f"evaluations).")
    if any(not g.get("curves_recorded", True) for g in res["groups"]):
        lines.append("")
        lines.append("n/a: the group has transcribed runs (scores.csv: their folders are "
                     "gone), whose learning curves and times were not recorded.")
    return "\n".join(lines) + "\n"


def _ceiling_table(res: dict[str, Any]) -> str:
    lines: list[str] = []
    ceiled = [g for g in res["groups"] if "fractions" in g.get("ceiling", {})]
    if ceiled:
        lines += ["Against the hindsight ceiling (passive 0, the best return knowing the "
                  "episode's current in advance 1; docs/ladder.md), the groups whose runs "
                  "recorded their cost rates:", "",
                  f"| algorithm | rung | runs | fraction of the ceiling: IQM [95 % CI] | "
                  f"optimality gap to the ceiling (γ = {res['gamma']:g}) [95 % CI] | "
                  f"fractions (by seed) |", "|---|---|---|---|---|---|"]
        for g in ceiled:
            c = g["ceiling"]
            lines.append(f"| {g['algo']} | {g['rung']} | {g['n_runs']} | "
                         f"{_fmt(c['iqm'], c['iqm_ci'])} | "
                         f"{_fmt(c['optimality_gap'], c['optimality_gap_ci'])} | "
                         f"{', '.join(f'{x:.3f}' for x in c['fractions'])} |")
    above = []
    for g in ceiled:
        n = sum(x or 0 for x in g["ceiling"].get("episodes_above", ()))
        if n:
            above.append(f"{g['algo']} on {g['rung']} ({n})")
    if above:
        lines += ["", "Runs above the ceiling on some of their episodes (episodes summed "
                  "over the runs): " + ", ".join(above) + ". A best-known ceiling (the "
                  "nonlinear rungs) is a lower bound on the optimum; such a run shows it is "
                  "loose there (a run's model is not archived, so its episodes cannot raise "
                  "the shipped file)."]
    missing = sorted({w for g in res["groups"] for w in g.get("ceiling", {}).get("why_not", ())})
    if missing:
        n = sum("why_not" in g.get("ceiling", {}) for g in res["groups"])
        lines += ["", f"Not placed against the ceiling ({n} group(s)): " + "; ".join(missing)
                  + "."]
    return "\n".join(lines).strip("\n") + "\n" if lines else ""


def _algorithms_table(res: dict[str, Any]) -> str:
    lines: list[str] = []
    if res["algorithms"]:
        lines += ["| algorithm | rungs | IQM [95 % CI] | optimality gap [95 % CI] |",
                  "|---|---|---|---|"]
        for a, m in sorted(res["algorithms"].items()):
            lines.append(f"| {a} | {', '.join(m['rungs'])} | {_fmt(m['iqm'], m['iqm_ci'])} | "
                         f"{_fmt(m['optimality_gap'], m['optimality_gap_ci'])} |")
    for a, why in sorted(res.get("algorithms_not_aggregated", {}).items()):
        lines.append(f"\n{a}: not aggregated over its rungs ({why}; rliable needs a runs × "
                     f"rungs matrix)")
    return "\n".join(lines).strip("\n") + "\n" if lines else ""


def _png(fig: Any, path: Path) -> None:
    from eelenv.io import atomic_write_bytes

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def figures(runs: Sequence[dict[str, Any]], res: dict[str, Any], out: Path) -> list[Path]:
    """The performance profile and the learning curves (steps, wall seconds) as PNGs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    colors = {a: f"C{i}" for i, a in enumerate(sorted({r["algo"] for r in runs}))}
    if res["profiles"]:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for a, p in sorted(res["profiles"].items()):
            ax.plot(res["taus"], p["fraction_above"], color=colors[a], label=a)
            ax.fill_between(res["taus"], p["ci_low"], p["ci_high"], color=colors[a],
                            alpha=0.2)
        ax.set_xlabel("expert-normalised score τ")
        ax.set_ylabel("fraction of runs with score > τ")
        ax.axvline(1.0, color="k", lw=0.5)
        ax.legend()
        ax.set_title("performance profile (95 % bootstrap bands)")
        _png(fig, out / "performance_profile.png")
        plt.close(fig)
        written.append(out / "performance_profile.png")
    rungs = sorted({r["rung"] for r in runs if r["curve"]})  # transcribed runs: no curve
    if not rungs:
        return written
    cols = min(len(rungs), 3)  # a grid of rungs, three a row
    nrows = -(-len(rungs) // cols)
    for axis, xlabel in (("step", "env steps"), ("seconds", "wall seconds (incl. evaluations)")):
        fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.8 * nrows), squeeze=False)
        for ax in axes.flat[len(rungs):]:
            ax.set_visible(False)
        for ax, rung in zip(axes.flat, rungs):
            for a in sorted(colors):
                rs = [r for r in runs if r["rung"] == rung and r["algo"] == a and r["curve"]]
                if not rs:
                    continue
                for i, r in enumerate(rs):
                    x = [c[axis] for c in r["curve"]]
                    ax.plot(x, [c["score"] for c in r["curve"]], color=colors[a], lw=0.7,
                            alpha=0.5, label=None if i or axis == "step" else a)
                steps = {tuple(c["step"] for c in r["curve"]) for r in rs}
                if axis == "step" and len(steps) == 1 and rs:  # same evaluation steps
                    mean = np.mean([[c["score"] for c in r["curve"]] for r in rs], axis=0)
                    ax.plot(next(iter(steps)), mean, color=colors[a], lw=2,
                            label=f"{a} (mean of {len(rs)})")
            ax.axhline(THRESHOLD, color="k", lw=0.5, ls=":")
            lows = [c["score"] for r in runs if r["rung"] == rung for c in r["curve"] or ()]
            ax.set_ylim(min([-0.2, *lows]) - 0.05, max([1.05, *lows]) + 0.05)  # none clipped
            # log x: off-policy runs of 1e5 steps beside on-policy runs of 1e6-1e7
            ax.set_xscale("log")
            ax.set_xlabel(xlabel + " (log)")
            ax.set_ylabel("held-out score (expert 1)")
            ax.set_title(rung)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
        path = out / f"learning_curves_{'steps' if axis == 'step' else 'seconds'}.png"
        _png(fig, path)
        plt.close(fig)
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.aggregate",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dirs", nargs="+", metavar="RUN_DIRS",
                    help="run folders, or folders below which they lie")
    ap.add_argument("--out", required=True, metavar="DIR", help="where the results go")
    ap.add_argument("--reps", type=int, default=2000, help="bootstrap resamples (2000)")
    ap.add_argument("--rungs", nargs="+", default=None, metavar="RUNG",
                    help="only these rungs (ladder ids or scene names)")
    ap.add_argument("--algos", nargs="+", default=None, metavar="ALGO",
                    help="only these algorithms")
    ap.add_argument("--no-figures", action="store_true", help="JSON and markdown only")
    args = ap.parse_args(argv)
    from eelenv.io import atomic_write_bytes

    try:
        runs = select(collect(args.run_dirs), rungs=args.rungs, algos=args.algos)
        res = aggregate(runs, reps=args.reps)
    except ValueError as e:
        msg = str(e)
        ap.exit(2, f"{ap.prog}: error: {'--' + msg if msg.startswith('reps') else msg}\n")
    out = Path(args.out)
    res["runs"] = [{**{k: v for k, v in r.items() if k not in ("curve", "to_threshold")},
                    **{f"{k}_to_threshold": (None if math.isnan(v) else v)
                       for k, v in r["to_threshold"].items()}} for r in runs]
    atomic_write_bytes(out / "aggregate.json",
                       json.dumps(res, indent=1, allow_nan=False, default=float).encode())
    table = markdown(res)
    atomic_write_bytes(out / "aggregate.md", table.encode())
    pngs = [] if args.no_figures else figures(runs, res, out)
    print(table)
    print(f"wrote {out / 'aggregate.json'}, {out / 'aggregate.md'}"
          + "".join(f", {p}" for p in pngs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
