"""Equilibrium figures: Fig. 2a/2b and the supplementary passive-filament figures.

Parameters used (docs/model.md §6):

* ``fig2a`` — proprioceptive forward-facing shapes (θ(1) = π) against Λ̄_D ∈ [0, 300]
  (quick: [0, 150]), followed by pseudo-arclength continuation through its folds;
  dashed where not admissible (docs/model.md §2.5).
* ``fig2b`` — exposed length against flow speed, total length 1 m, ceiling
  Λ̄_D ∫ sin²θ ≤ 25, C_D = 0.5, B_a = 0, drag only; fitted power law and local slopes.
* ``passive_drag`` — passive shapes against Λ_D (Λ_B = 0), and l*/l, h/l and the
  drag force Λ_D l*/l against Λ_D ∈ [0.1, 1e4] with local slopes and a fit over
  Λ_D ∈ [1e3, 1e4].
* ``passive_buoyancy`` — passive shapes against Λ_B at Λ_D = 10.

They solve their shapes directly and keep no sweep journal (their ``journals`` argument,
the figures' common signature, is unused).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..plotting import plt
from ..posture import continuation, passive
from ..posture.exposure import exposure_tradeoff, local_slopes


def _shape_panel(ax: Any, postures: list, values: list[float], label: str,
                 cmap: str = "viridis", log: bool = False) -> None:
    import matplotlib as mpl

    v = np.asarray(values, dtype=float)
    vv = np.log10(np.maximum(v, 1e-3)) if log else v
    norm = mpl.colors.Normalize(vmin=float(vv.min()), vmax=float(vv.max()) or 1.0)
    cm = mpl.colormaps[cmap]
    for p, c in zip(postures, vv):
        s = np.linspace(0, 1, 200)
        smp = p.at(s)
        ax.plot(smp.x, smp.y, color=cm(norm(c)), lw=1.4,
                ls="-" if p.admissible else "--")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x / l")
    ax.set_ylabel("y / l")
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=cm)
    cb = ax.figure.colorbar(sm, ax=ax, shrink=0.8)
    cb.set_label(f"log10 {label}" if log else label)


def fig2a(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    stop = 150.0 if quick else 300.0
    b = continuation("proprioceptive", "drag", stop, method="arclength", scale=30.0,
                     max_step=0.5)
    pyplot = plt()
    fig, (ax1, ax2) = pyplot.subplots(1, 2, figsize=(9, 3.8))
    pick = np.unique(np.linspace(0, len(b) - 1, 12).round().astype(int))
    _shape_panel(ax1, [b[i] for i in pick], [b[i].drag for i in pick], "Λ̄_D")
    ax1.set_title("proprioceptive, θ(1) = π")
    t = b.table()
    ax2.plot(t["drag"], t["head_x"], "k-", lw=1)
    bad = ~t["admissible"]
    ax2.plot(t["drag"][bad], t["head_x"][bad], "r.", ms=3, label="not admissible")
    for f in b.folds:
        ax2.axvline(f, color="C1", lw=0.6, ls=":")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_xlabel("Λ̄_D")
    ax2.set_ylabel("x(1): < 0 forward, > 0 reclining")
    ax2.legend(loc="best")
    ax2.set_title(f"{len(b.folds)} folds (dotted)")
    data = {"branch": {k: v for k, v in t.items()}, "folds": b.folds,
            "label_changes": b.label_changes,
            "admissibility_changes": b.admissibility_changes, "message": b.message,
            "parameters": {"tip_angle": "pi", "stop": stop, "method": "arclength"}}
    return fig, data


def fig2b(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    v = np.geomspace(0.02, 0.3, 8 if quick else 30)
    r = exposure_tradeoff(v, total_length=1.0, drag_ceiling=25.0, progress=False)
    slope_l, win = r.power_law("longest")
    slope_h, _ = r.power_law("highest")
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(5, 3.8))
    ax.loglog(v, r.longest, "o-", ms=3, label=f"(i) longest exposure, slope {slope_l:.4f}")
    ax.loglog(v, r.highest, "s-", ms=3, label=f"(ii) highest head, slope {slope_h:.4f}")
    ax.loglog(v, r.head_height, "^-", ms=3, label="head height l·y(1) at (ii)")
    ax.axvspan(*win, color="0.9", zorder=0, label="fit window (ceiling binds)")
    ax.set_xlabel("flow speed v [m/s]")
    ax.set_ylabel("length [m]")
    ax.set_title("exposed length, L = 1 m, ceiling 25")
    ax.legend(fontsize=7)
    data = {"speed": v, "longest": r.longest, "highest": r.highest,
            "head_height": r.head_height, "ceiling_binds": r.ceiling_binds,
            "slope_longest": slope_l, "slope_highest": slope_h, "fit_window": win,
            "local_slopes_longest": local_slopes(v, r.longest),
            "local_slopes_highest": local_slopes(v, r.highest),
            "parameters": {"total_length": 1.0, "drag_ceiling": 25.0, "gain": 0.0,
                           "drag_coefficient": 0.5}}
    return fig, data


def passive_drag(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    b = continuation("passive", "drag", 1e4)
    values = [0, 1, 10, 30, 100, 300, 1000, 1e4]
    shapes = [passive(d) for d in values]
    grid = np.geomspace(0.1, 1e4, 25 if quick else 81)
    ps = []
    guess = None
    for d in grid:  # warm-started sweep in log steps
        p = passive(float(d), guess=guess)
        ps.append(p)
        guess = p
    le = np.array([p.effective_length for p in ps])
    hh = np.array([p.head_height for p in ps])
    force = grid * le
    win = (1e3, 1e4)
    sel = (grid >= win[0]) & (grid <= win[1])
    fits = {name: float(np.polyfit(np.log(grid[sel]), np.log(y[sel]), 1)[0])
            for name, y in (("effective_length", le), ("head_height", hh),
                            ("drag_force", force))}
    pyplot = plt()
    fig, (ax1, ax2) = pyplot.subplots(1, 2, figsize=(9, 3.8))
    _shape_panel(ax1, shapes, values, "Λ_D", log=True)
    ax1.set_title("passive, Λ_B = 0")
    ax2.loglog(grid, le, label=f"l*/l  (fit {fits['effective_length']:.3f})")
    ax2.loglog(grid, hh, label=f"h/l  (fit {fits['head_height']:.3f})")
    ax2.loglog(grid, force, label=f"Λ_D l*/l  (fit {fits['drag_force']:.3f})")
    ax2.axvspan(*win, color="0.9", zorder=0)
    ax2.set_xlabel("Λ_D")
    ax2.set_title("fit window shaded; local slopes in the data")
    ax2.legend(fontsize=7)
    data = {"drag": grid, "effective_length": le, "head_height": hh, "drag_force": force,
            "local_slopes": {"effective_length": local_slopes(grid, le),
                             "head_height": local_slopes(grid, hh),
                             "drag_force": local_slopes(grid, force)},
            "fit_window": win, "fits": fits, "continuation_points": len(b),
            "all_success": bool(all(p.success for p in ps))}
    return fig, data


def passive_buoyancy(quick: bool, journals: Path | None = None) -> tuple[Any, dict]:
    values = [-6.0, -3.0, 0.0, 3.0, 10.0, 20.0, 45.0]
    shapes = [passive(10.0, b) for b in values]
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(5, 3.8))
    _shape_panel(ax, shapes, values, "Λ_B", cmap="coolwarm")
    ax.set_title("passive, Λ_D = 10")
    data = {"buoyancy": values, "head_angle": [p.head_angle for p in shapes],
            "effective_length": [p.effective_length for p in shapes],
            "head_height": [p.head_height for p in shapes],
            "admissible": [p.admissible for p in shapes],
            "success": [p.success for p in shapes]}
    return fig, data


FIGURES = {
    "fig2a": (fig2a, "proprioceptive shapes against Λ̄_D through the folds"),
    "fig2b": (fig2b, "exposed length against flow speed"),
    "passive_drag": (passive_drag, "SM: passive shapes and power laws against Λ_D"),
    "passive_buoyancy": (passive_buoyancy, "SM: passive shapes against Λ_B"),
}
