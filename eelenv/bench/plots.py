"""Work-precision diagrams (log–log wall time against error) from the bench reports."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _fig(pyplot: Any, ncols: int) -> tuple[Any, Any]:
    return pyplot.subplots(1, ncols, figsize=(4.6 * ncols, 3.8), squeeze=False)


def equilibrium(rep: dict[str, Any], path: Path) -> Path:
    from ..plotting import plt, save

    pyplot = plt()
    blocks = rep["equilibrium"]
    fig, ax = _fig(pyplot, len(blocks) + 1)
    for i, (drag, block) in enumerate(blocks.items()):
        a = ax[0, i]
        for method, style in (("spectral", "o-"), ("solve_bvp", "s-")):
            rows = [r for r in block["rows"] if r["method"] == method]
            a.loglog([max(r["error"], 1e-16) for r in rows], [r["time"] for r in rows], style,
                     ms=4, label=method)
            for r in rows:
                a.annotate(f"{r['setting']:g}" if isinstance(r["setting"], float)
                           else str(r["setting"]), (max(r["error"], 1e-16), r["time"]),
                           fontsize=6)
        a.set_xlabel("max |θ − θ_ref|")
        a.set_ylabel("wall time [s]")
        a.set_title(f"passive, Λ_D = {float(drag):g}")
        a.legend(fontsize=7)
    a = ax[0, -1]
    rows = [r for r in rep["eigenvalue"]["rows"] if isinstance(r["n"], int)]
    a.loglog([max(r["error"], 1e-16) for r in rows], [r["time"] for r in rows], "o-", ms=4)
    for r in rows:
        a.annotate(str(r["n"]), (max(r["error"], 1e-16), r["time"]), fontsize=6)
    a.set_xlabel("relative error of λ₁")
    a.set_ylabel("wall time [s]")
    a.set_title("leading eigenvalue, Λ_D = 300 (labels: n)")
    fig.tight_layout()
    return save(fig, rep, path)


def stepping(rep: dict[str, Any], path: Path) -> Path:
    from ..plotting import plt, save

    pyplot = plt()
    fig, ax = _fig(pyplot, 3)
    a = ax[0, 0]
    for scheme in dict.fromkeys(r["scheme"] for r in rep["linear"]):
        rows = [r for r in rep["linear"] if r["scheme"] == scheme and np.isfinite(r["error"])]
        if rows:
            a.loglog([r["dt"] for r in rows], [max(r["error"], 1e-16) for r in rows], "o-",
                     ms=4, label=f"{scheme} (order {rep['order'][scheme]:.2f})")
    a.set_xlabel("Δt")
    a.set_ylabel("error at T")
    a.set_title("linearised: error against step")
    a.legend(fontsize=6)
    a = ax[0, 1]
    rows = rep["nonlinear"]
    a.loglog([r["h"] for r in rows], [r["error"] for r in rows], "o-", ms=4,
             label=f"ETD2RK (order {rep['order']['ETD2RK']:.2f})")
    h = np.array([r["h"] for r in rows])
    a.loglog(h, rows[-1]["error"] * (h / h[-1]) ** 2, "k:", lw=0.8, label="slope 2")
    a.set_xlabel("sub-step h")
    a.set_title("nonlinear: error against sub-step")
    a.legend(fontsize=7)
    a = ax[0, 2]
    rows = rep["resolution"]
    a.semilogy([r["n"] for r in rows], [r["error"] for r in rows], "o-", ms=4)
    a.set_xlabel("n")
    a.set_title("exact propagator: error against resolution")
    fig.tight_layout()
    return save(fig, rep, path)


def control(rep: dict[str, Any], path: Path) -> Path:
    from ..plotting import plt, save

    pyplot = plt()
    fig, ax = _fig(pyplot, len(rep))
    for i, (name, res) in enumerate(rep.items()):
        a = ax[0, i]
        for d, style in ((3, "o-"), (5, "s-")):
            rows = [r for r in res["rows"] if r["degree"] == d and r["error_J"] > 0]
            a.loglog([r["error_J"] for r in rows], [r["cold_total"] for r in rows], style,
                     ms=4, label=f"degree {d}, cold")
            a.loglog([r["error_J"] for r in rows], [r["warm_step"] for r in rows], style,
                     ms=3, mfc="none", label=f"degree {d}, warm step")
            for r in rows:
                a.annotate(str(r["intervals"]), (r["error_J"], r["cold_total"]), fontsize=6)
        a.set_xlabel("relative error in J")
        a.set_ylabel("wall time [s]")
        a.set_title(name)
        a.legend(fontsize=6)
    fig.tight_layout()
    return save(fig, rep, path)


def expert(rep: dict[str, Any], path: Path) -> Path:
    """Score against time per step: horizon sweeps, iterations, resolution."""
    from ..plotting import plt, save

    pyplot = plt()
    blocks = [(k, v) for k, v in rep.items() if isinstance(v, dict) and "rows" in v]
    fig, ax = _fig(pyplot, len(blocks))
    for a, (name, block) in zip(ax[0], blocks):
        rows = block["rows"]
        a.semilogx([r["step_median_ms"] for r in rows], [r["score"] for r in rows], "o", ms=5)
        for r in rows:
            a.annotate(f"H{r['horizon']} it{r.get('iterations', 1)} n{r['n']}",
                       (r["step_median_ms"], r["score"]), fontsize=6)
        a.axvline(10.0, color="k", ls=":", lw=0.8)
        a.set_xlabel("median time per step, one copy [ms]")
        a.set_ylabel("score (passive 0, reference 1)")
        a.set_title(name, fontsize=8)
    fig.tight_layout()
    return save(fig, rep, path)
