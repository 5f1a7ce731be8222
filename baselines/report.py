"""The comparison's rows and how a report is shown: its labels, the text table, the
markdown leaderboard (score and fraction of the ceiling), the figure, the files
:func:`eelenv.baselines.compare.compare` writes, and which rows went unscored.

Everything here reads a report (the dict that ``compare`` returns and writes as
``compare.json``), so :mod:`eelenv.tables` renders the published tables from the JSON
alone.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.policies import SHIPPED_SUFFIX

__all__ = ["CLONE", "LABELS", "LEADERBOARD_PARTS", "LEARNED", "leaderboard", "scene_rows",
           "score_number", "score_text", "table", "unscored", "write_report"]

#: The comparison's own controllers, in table order.
LABELS = ("passive", "proprioceptive", "lqr", "mpc", "expert", "expert-static")
#: The leaderboard's column of the shipped learned policies, whatever their algorithm.
LEARNED = "learned" + SHIPPED_SUFFIX
#: The row of the behaviour clone of the expert shipped for a scene
#: (``eelenv/data/bc_<scene>.npz``, fitted by ``eelenv.training.bc``).
CLONE = "bc (expert clone)"


def table(report: dict[str, Any], *, legend: bool = True) -> str:
    """The comparison as text, one block per scene, then (``legend``) what the columns
    are."""
    lines = []
    cols = ("score", "ceiling_fraction", "cost_rate", "cost_actuation", "cost_angle",
            "head_angle_error", "drag_force", "survival", "time_to_failure", "recovery_time",
            "growth_rate")
    heads = ("score", "ceiling", "cost", "J_act", "J_angle", "|Δθ(1)|", "drag", "surv",
             "t_fail", "t_rec", "growth")
    # every label fits its column, however long (a policy file's name, the clone's)
    width = max([16, *(len(k) + 2 for b in report["scenes"].values() for k in b["scores"])])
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
                     + f", LQR shape weight β = {tu['lqr_shape_weight']:g} (also MPC's)")
        refs = block.get("references", {})
        if refs:
            lines.append(f"  references: {refs.get('source', 'this run')}; ceiling: "
                         f"{refs.get('ceiling', '—')}")
        lines.append("  " + f"{'controller':<{width}}" + f"{'score [95% CI]':>28}"
                     + "".join(f"{h:>9}" for h in heads[1:]))
        notes = []
        for label, s in block["scores"].items():
            if s.get("status", "ok") != "ok":
                lines.append(f"  {label:<{width}}{s['status']:>28}  {s['note']}")
                continue
            cell = score_text(s)
            row = [s.get(c) for c in cols[1:]]
            cells = "".join(f"{'—':>9}" if v is None or (isinstance(v, float) and
                                                         math.isnan(v))
                            else f"{score_number(v):>9}" if c == "ceiling_fraction"
                            else f"{v:9.3g}" for c, v in zip(cols[1:], row, strict=True))
            lines.append(f"  {label:<{width}}{cell:>28}{cells}")
            if s.get("note") and "normalised" not in s["note"]:
                notes.append(f"  ({label}: {s['note']})")
        lines.extend(notes)
    if not legend:
        return "\n".join(lines).lstrip("\n")
    lines.append("\ncost = mean env cost per step (1 ≈ the base posture's own cost rate; a "
                 "lost posture is charged at the clip rate for the rest of the episode); "
                 "score: passive 0, expert 1 (receding-horizon optimal control on the env's "
                 "model), with a 95 % paired bootstrap interval over episodes; ceiling: "
                 "the fraction of the hindsight ceiling (passive 0, the best return any "
                 "controller could get knowing the episode's current in advance: 1); surv = "
                 "fraction of episodes held to the "
                 "horizon; t_fail, t_rec in env time units; growth = closed-loop "
                 "log(spectral radius)/Δt for linear controllers.")
    return "\n".join(lines)


def score_number(x: float) -> str:
    """A score as printed: rounded to 4 decimals, trailing zeros dropped, never "-0"
    ("0.7168", "1", "0.0076"). The scale is passive 0, expert (or ceiling) 1, and a row
    recomputed on another CPU moves by about 1e-10 (its BLAS rounds differently;
    ``drift`` in the comparison's references), far below the last printed digit."""
    r = round(float(x), 4) + 0.0  # + 0.0 turns -0.0 into 0.0
    return f"{r:.4f}".rstrip("0").rstrip(".")


def score_text(s: dict[str, Any], interval: bool = True, key: str = "score") -> str:
    """A row's score (or ``key``: "ceiling_fraction") as printed: "0.7168 [0.5521, 0.8794]"
    (— when undefined; :func:`score_number`)."""
    sc = s.get(key)
    if sc is None or not math.isfinite(sc):
        return "—"
    lo, hi = s.get(key + "_ci", (math.nan, math.nan))
    if interval and math.isfinite(lo):
        return f"{score_number(sc)} [{score_number(lo)}, {score_number(hi)}]"
    return score_number(sc)


#: The parts of :func:`leaderboard`.
LEADERBOARD_PARTS = ("all", "score", "ceiling")


def _learned(block: dict[str, Any]) -> str | None:
    """The row label of a scene block's shipped learned policy (its ``learned`` entry)."""
    if "learned" not in block:
        raise ValueError("a report without the scenes' 'learned' entry (written before "
                         "eelenv named the shipped policy's row): run compare again")
    return None if block["learned"] is None else block["learned"]["label"]


def _algo(block: dict[str, Any]) -> str:
    """The algorithm of a scene block's shipped learned policy."""
    return str(block["learned"]["algo"])


def leaderboard(report: dict[str, Any], part: str = "all") -> str:
    """The comparison as markdown tables, a row per scene (its ladder id where it is a
    rung): each controller's score [95 % CI] and survival (passive 0, expert 1), then
    each controller's fraction of the hindsight ceiling [95 % CI] (passive 0, ceiling
    1) for the scenes that have one. ``part`` "score" or "ceiling": that table alone
    (the score table with its line on the rungs below REACHED)."""
    from eelenv.tasks import LADDER, REACHED

    if part not in LEADERBOARD_PARTS:
        raise ValueError(f"part must be one of {LEADERBOARD_PARTS}, got {part!r}")
    ids = {r.scene: r.id for r in LADDER}

    labels = [lab for lab in LABELS
              if any(lab in b["scores"] for b in report["scenes"].values())]
    if any(_learned(b) for b in report["scenes"].values()):
        labels.append(LEARNED)
    if any(CLONE in b["scores"] for b in report["scenes"].values()):
        labels.append(CLONE)

    def board(key: str, exact: tuple[str, ...], blocks: dict[str, Any]) -> list[str]:
        lines = ["| task | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        for name, block in blocks.items():
            cells = []
            for lab in labels:
                k = _learned(block) if lab == LEARNED else lab
                s = block["scores"].get(k) if k is not None else None
                if s is None:
                    cells.append("—")
                elif s.get("status", "ok") != "ok":
                    cells.append(s["status"])
                else:  # a reference is its own value by definition: no interval
                    cells.append(f"{score_text(s, lab not in exact, key)}, "
                                 f"{s['survival']:.2g}"
                                 + (f" ({_algo(block)})" if lab == LEARNED else ""))
            lines.append(f"| `{ids.get(name, name)}` | " + " | ".join(cells) + " |")
        return lines

    blocks = report["scenes"]
    shipped = all(str(b.get("references", {}).get("source", "")).startswith("shipped")
                  for b in blocks.values())
    ceiled = {n: b for n, b in blocks.items()
              if any(math.isfinite(s.get("ceiling_fraction") or math.nan)
                     for s in b["scores"].values())}
    if part == "ceiling":
        return "\n".join(board("ceiling_fraction", (), ceiled)) if ceiled else ""
    lines = board("score", () if shipped else ("passive", "expert"), blocks)
    below = []  # rungs whose shipped learned policy stays below REACHED
    for name, block in blocks.items():
        k = _learned(block)
        s = block["scores"].get(k) if k else None
        if s and s.get("status", "ok") == "ok" and s["score"] is not None \
                and math.isfinite(s["score"]) and s["score"] < REACHED:
            below.append(f"`{ids.get(name, name)}` ({s['score']:.3g})")
    if below:
        lines += ["", f"No shipped learned policy reaches {REACHED:g} of the expert on "
                      f"{', '.join(below)}."]
    above = []  # rungs whose shipped learned policy beats the expert beyond its interval
    for name, block in blocks.items():
        k = _learned(block)
        s = block["scores"].get(k) if k else None
        ci = s.get("score_ci") if s else None
        if s and s.get("status", "ok") == "ok" and ci and ci[0] is not None \
                and math.isfinite(ci[0]) and ci[0] > 1.0:
            above.append(f"`{ids.get(name, name)}` ({_algo(block)}, "
                         f"{score_text(s)})")
    if above:
        lines += ["", "The shipped learned policy beats the expert on " + ", ".join(above)
                  + ": no causal controller built here reaches it (docs/expert.md lists the "
                    "attempts), so it is that rung's causal reference and the expert is not "
                    "its optimum."]
    if ceiled and part == "all":
        lines += ["", "Fraction of the hindsight ceiling [95 % CI], survival (passive 0, "
                      "ceiling 1):", ""] + board("ceiling_fraction", (), ceiled)
    return "\n".join(lines)


def scene_rows(report: dict[str, Any], scene: str, labels: Sequence[str],
               extra: Sequence[tuple[str, str]] = ()) -> str:
    """One scene's rows ``labels`` of the comparison as a markdown table: score [95 %
    CI] (:func:`score_text`), cost rate, survival and the ``extra`` (key, header)
    columns of each row (a row that failed or does not apply: its status)."""
    block = report["scenes"].get(scene)
    if block is None:
        raise ValueError(f"scene {scene!r} is not in the report: {list(report['scenes'])}")
    heads = ["controller", "score [95 % CI]", "cost rate", "survival",
             *(h for _, h in extra)]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for lab in labels:
        s = block["scores"].get(lab)
        if s is None:
            raise ValueError(f"no row {lab!r} for scene {scene!r}: {list(block['scores'])}")
        if s.get("status", "ok") != "ok":
            cells = [lab, s["status"], *["—"] * (len(heads) - 2)]
        else:
            cells = [lab, score_text(s), f"{s['cost_rate']:.4g}", f"{s['survival']:.2g}",
                     *(f"{s[k]:.4g}" for k, _ in extra)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_report(report: dict[str, Any], out: Path) -> None:
    """``compare.json``, ``compare.txt``, ``leaderboard.md`` and (with matplotlib)
    ``compare.png`` of ``report`` in ``out``, each written atomically."""
    from eelenv.io import atomic_write_bytes

    out.mkdir(parents=True, exist_ok=True)
    slim = json.loads(json.dumps(report, default=float))
    atomic_write_bytes(out / "compare.json", json.dumps(slim, indent=1).encode())
    atomic_write_bytes(out / "compare.txt", table(report).encode())
    atomic_write_bytes(out / "leaderboard.md", (leaderboard(report) + "\n").encode())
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


def unscored(report: dict[str, Any]) -> dict[str, list[tuple[str, str]]]:
    """The rows of a :func:`compare` report without a score, by scene: ``(label,
    "failed")`` for a row that failed to build or run, ``(label, "not normalised")`` for
    one that ran but whose score is undefined (passive or the expert did not run, or
    cost what the other costs). A row that does not apply ("n/a") is not among them.
    ``eelenv compare`` exits 1 when there is any."""
    bad: dict[str, list[tuple[str, str]]] = {}
    for name, block in report["scenes"].items():
        for label, s in block["scores"].items():
            status = s.get("status", "ok")
            if status == "failed":
                bad.setdefault(name, []).append((label, "failed"))
            elif status == "ok" and (s["score"] is None or not math.isfinite(s["score"])):
                bad.setdefault(name, []).append((label, "not normalised"))
    return bad
