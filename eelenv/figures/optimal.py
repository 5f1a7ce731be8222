"""Optimal-control figures: Fig. 3, Fig. 4 and the supplementary sweeps.

The data come from :mod:`eelenv.experiments` (resumable sweeps; a finished sweep's
journal in ``--out``'s ``sweeps/`` folder is reused, not recomputed). Parameters (docs/model.md §6):

* ``fig3`` — paper settings 𝒦 = 28, 𝒰 = 600, ℳ = ∞, ε = 0.01, θ(1) = π (hard):
  (a) shapes and (b) moments on the forward branch (upward sweep in Λ_D) and
  the reclining branch (downward sweep from Λ_D = 400); (c) cost J and (c')
  the largest real part of the linearised spectrum (M held fixed) against Λ_D,
  with the located jump; (d) shapes against α at Λ_D = 300, θ* = π.
* ``alpha_sweep`` — SM: J, J_R, J_T and θ(1) against α at Λ_D = 300.
* ``buoyancy_sweep`` — SM: J against Λ_B at Λ_D = 160 (𝒰 = ∞), both sweeps.
* ``moment_bound_sweep`` — SM: J(ℳ) and max |κ| at Λ_D = 300.
* ``fig4`` — feasibility over (Λ_D, Λ_B, θ*) with x(1) = 0 (and 0.15), y(1) = 0.5,
  under the bound sets 𝓑₁ … 𝓑₄ (ℳ_b = 35, 𝒦_b = 13).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..plotting import plt


def _run(name: str, quick: bool, journals: Path | None) -> dict[str, Any]:
    """The sweep ``name``'s data, its journal in ``journals`` (resumed from there)."""
    from .. import experiments

    out = None if journals is None else journals / f"{name}.jsonl"
    return experiments.run(name, quick=quick, out=out, progress=False)[name]


def _solved(points: list[dict]) -> list[dict]:
    """The successful points of a line, in increasing parameter value."""
    return sorted([p for p in points if p.get("success")], key=lambda p: p["value"])


def _pick(points: list[dict], k: int) -> list[dict]:
    main = [p for p in points if p.get("success") and "x" in p and not p.get("refine")]
    if not main:
        return []
    idx = np.unique(np.linspace(0, len(main) - 1, k).round().astype(int))
    return [main[i] for i in idx]


def _shapes(ax: Any, pts: list[dict], key: str, label: str, cmap: str,
            field: str = "shape") -> None:
    import matplotlib as mpl

    if not pts:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
        return
    vals = np.array([p[key] for p in pts], dtype=float)
    logv = np.all(vals > 0) and vals.max() / max(vals.min(), 1e-300) > 50
    vv = np.log10(vals) if logv else vals
    norm = mpl.colors.Normalize(float(vv.min()), float(vv.max()) if vv.max() > vv.min()
                                else float(vv.min()) + 1)
    cm = mpl.colormaps[cmap]
    for p, c in zip(pts, vv):
        if field == "shape":
            ax.plot(p["x"], p["y"], color=cm(norm(c)), lw=1.2,
                    ls="-" if p.get("admissible", True) else "--")
        else:
            ax.plot(p["sigma"], p[field], color=cm(norm(c)), lw=1.2)
    if field == "shape":
        ax.axhline(0, color="k", lw=0.6)
        ax.set_aspect("equal")
    cb = ax.figure.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cm), ax=ax, shrink=0.8)
    cb.set_label(f"log10 {label}" if logv else label)


def fig3(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    br = _run("branches", quick, journals)
    al = _run("alpha", quick, journals)
    pyplot = plt()
    fig, ax = pyplot.subplots(2, 4, figsize=(16, 7))
    up, down = br["points"].get("branches/up", []), br["points"].get("branches/down", [])
    fwd = [p for p in up if p.get("branch") == "forward"]
    rec = [p for p in down if p.get("branch") == "reclining"]
    _shapes(ax[0, 0], _pick(fwd, 6), "value", "Λ_D", "viridis")
    ax[0, 0].set_title("(a) forward branch (upward sweep)")
    _shapes(ax[0, 1], _pick(rec, 6), "value", "Λ_D", "magma")
    ax[0, 1].set_title("(a) reclining branch (downward sweep)")
    _shapes(ax[1, 0], _pick(fwd, 6), "value", "Λ_D", "viridis", field="moment")
    ax[1, 0].set_title("(b) M(σ), forward")
    ax[1, 0].set_xlabel("σ")
    _shapes(ax[1, 1], _pick(rec, 6), "value", "Λ_D", "magma", field="moment")
    ax[1, 1].set_title("(b) M(σ), reclining")
    ax[1, 1].set_xlabel("σ")
    for pts, style, lab in ((up, "C0.-", "upward (from forward)"),
                            (down, "C3.-", "downward (from reclining)")):
        ok = _solved(pts)
        v = [p["value"] for p in ok]
        ax[0, 2].semilogy(v, [p["cost"] for p in ok], style, ms=3, label=lab)
        ax[1, 2].plot(v, [p.get("abscissa", np.nan) for p in ok], style, ms=3, label=lab)
    for jumps in br["jumps"].values():
        for j in jumps:
            for a in (ax[0, 2], ax[1, 2]):
                a.axvline(j["location"], color="k", ls=":", lw=0.8)
    ax[0, 2].set_title("(c) cost J (dotted: located jumps)")
    ax[0, 2].set_xlabel("Λ_D")
    ax[0, 2].legend(fontsize=7)
    ax[1, 2].axhline(0, color="k", lw=0.6)
    ax[1, 2].set_title("(c') largest Re λ of the linearised operator")
    ax[1, 2].set_xlabel("Λ_D")
    # The downward α sweep from the reclining optimum at α = ∞-like values.
    a_pts = sorted(al["points"].get("alpha/down", []), key=lambda p: p["value"])
    _shapes(ax[0, 3], _pick(a_pts, 7), "value", "α", "cividis")
    ax[0, 3].set_title("(d) shapes vs α, Λ_D = 300, θ* = π")
    ax[1, 3].axis("off")
    text = ["located jumps:"]
    for key, jumps in {**br["jumps"], **al["jumps"]}.items():
        for j in jumps:
            text.append(f"{key}: {j['from']} → {j['to']} in [{j['interval'][0]:.4g}, "
                        f"{j['interval'][1]:.4g}]")
    ax[1, 3].text(0.0, 1.0, "\n".join(text), va="top", fontsize=8, family="monospace")
    fig.tight_layout()
    data = {"branches_jumps": br["jumps"], "alpha_jumps": al["jumps"],
            "up": _columns(up), "down": _columns(down), "quick": quick}
    return fig, data


def _columns(points: list[dict]) -> dict[str, list]:
    keys = ("value", "success", "cost", "running_cost", "terminal_cost", "head_x",
            "head_angle", "branch", "admissible", "max_moment", "max_kappa", "max_control",
            "abscissa")
    return {k: [p.get(k) for p in points] for k in keys}


def alpha_sweep(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    al = _run("alpha", quick, journals)
    pyplot = plt()
    fig, (a1, a2) = pyplot.subplots(1, 2, figsize=(10, 3.8))
    for key, pts in al["points"].items():
        ok = _solved(pts)
        v = [p["value"] for p in ok]
        a1.loglog(v, [p["cost"] for p in ok], ".-", ms=3, label=f"J ({key})")
        a1.loglog(v, [p["running_cost"] for p in ok], "--", lw=0.8, label=f"J_R ({key})")
        a1.loglog(v, [max(p["terminal_cost"], 1e-12) for p in ok], ":", lw=0.8,
                  label=f"J_T ({key})")
        a2.semilogx(v, [p["head_angle"] for p in ok], ".-", ms=3, label=key)
    a1.set_xlabel("α")
    a1.legend(fontsize=6)
    a2.axhline(np.pi, color="k", lw=0.6)
    a2.set_xlabel("α")
    a2.set_ylabel("θ(1)")
    a2.legend(fontsize=7)
    fig.suptitle("α sweep at Λ_D = 300, θ* = π")
    return fig, {"jumps": al["jumps"],
                 "lines": {k: _columns(v) for k, v in al["points"].items()}}


def buoyancy_sweep(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    bu = _run("buoyancy", quick, journals)
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(5.5, 3.8))
    for key, pts in bu["points"].items():
        ok = _solved(pts)
        ax.plot([p["value"] for p in ok], [p["cost"] for p in ok], ".-", ms=3, label=key)
    for c in bu.get("crossovers", []):
        loc = c.get("location") if isinstance(c, dict) else None
        if loc is not None:
            ax.axvline(loc, color="k", ls=":", lw=0.8)
    ax.set_xlabel("Λ_B")
    ax.set_ylabel("J")
    ax.set_title("Λ_D = 160, U = ∞ (dotted: reclining becomes cheaper)")
    ax.legend(fontsize=7)
    return fig, {"crossovers": bu.get("crossovers"), "jumps": bu["jumps"],
                 "lines": {k: _columns(v) for k, v in bu["points"].items()}}


def moment_bound_sweep(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    mb = _run("moment-bound", quick, journals)
    pyplot = plt()
    fig, (a1, a2) = pyplot.subplots(1, 2, figsize=(10, 3.8))
    for key, pts in mb["points"].items():
        ok = _solved(pts)
        v = [p["value"] for p in ok]
        a1.plot(v, [p["cost"] for p in ok], ".-", ms=3, label=key)
        a2.plot(v, [p["max_kappa"] for p in ok], ".-", ms=3, label=key)
    a1.set_xlabel("ℳ")
    a1.set_ylabel("J")
    a1.legend(fontsize=7)
    a2.set_xlabel("ℳ")
    a2.set_ylabel("max |κ|")
    fig.suptitle("moment bound ℳ at Λ_D = 300")
    return fig, {"smallest_feasible": mb.get("smallest_feasible"),
                 "lines": {k: _columns(v) for k, v in mb["points"].items()}}


def fig4(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    import matplotlib as mpl

    fe = _run("feasibility", quick, journals)
    pts = fe["points"]
    sets = sorted({p["set"] for p in pts})
    hx = sorted({p["head_x_target"] for p in pts})
    buoy = sorted({p["buoyancy"] for p in pts})
    b0 = min(buoy, key=abs)  # the panel shows Λ_B closest to 0
    costs = [p["cost"] for p in pts if p["feasible"] and p["cost"] and p["cost"] > 0]
    norm = mpl.colors.LogNorm(min(costs), max(costs)) if costs else None
    pyplot = plt()
    fig, axes = pyplot.subplots(len(hx), len(sets), figsize=(3.3 * len(sets), 3.1 * len(hx)),
                                squeeze=False, sharex=True, sharey=True, layout="constrained")
    for i, x in enumerate(hx):
        for j, name in enumerate(sets):
            ax = axes[i, j]
            sel = [p for p in pts if p["head_x_target"] == x and p["set"] == name]
            shown = [p for p in sel if p["buoyancy"] == b0]
            ok = [p for p in shown if p["feasible"]]
            bad = [p for p in shown if not p["feasible"]]
            if ok:
                ax.scatter([p["drag"] for p in ok], [p["target_angle"] for p in ok],
                           c=[p["cost"] for p in ok], norm=norm, cmap="viridis", s=22,
                           edgecolors=["k" if not p.get("admissible", True) else "none"
                                       for p in ok])
            if bad:
                ax.scatter([p["drag"] for p in bad], [p["target_angle"] for p in bad],
                           marker="x", c="C3", s=18)
            nf = sum(p["feasible"] for p in sel)
            ax.set_title(f"{name}, x(1) = {x:g}\n{nf}/{len(sel)} feasible (all Λ_B)",
                         fontsize=8)
            if i == len(hx) - 1:
                ax.set_xlabel("Λ_D")
            if j == 0:
                ax.set_ylabel("θ*")
    if norm is not None:
        fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=axes, shrink=0.7,
                     label="J (feasible)")
    fig.suptitle(f"feasibility at Λ_B = {b0:g} (x: no convergence; black edge: not "
                 f"admissible), y(1) = 0.5")
    return fig, {"counts": fe["counts"], "violations": fe["violations"], "shown_buoyancy": b0,
                 "table": [{k: p.get(k) for k in ("drag", "buoyancy", "target_angle",
                                                  "head_x_target", "set", "feasible",
                                                  "cost", "admissible")} for p in pts]}


FIGURES = {
    "fig3": (fig3, "optimal postures on both branches vs Λ_D, jump, spectrum; shapes vs α"),
    "alpha_sweep": (alpha_sweep, "SM: J, J_R, J_T, θ(1) against α at Λ_D = 300"),
    "buoyancy_sweep": (buoyancy_sweep, "SM: optimal cost against Λ_B at Λ_D = 160"),
    "moment_bound_sweep": (moment_bound_sweep, "SM: J(ℳ) at Λ_D = 300"),
    "fig4": (fig4, "feasibility diagram under the four bound sets"),
}
