"""Run time against error for the optimal-control solver.

Three problems at Λ_D = 300 with the paper settings (𝒦 = 28, 𝒰 = 600, ε = 0.01):
the forward branch and the reclining branch with θ(1) = π hard, and the
reclining start with a soft head angle (α = 100). For each Legendre degree
(3, 5) and mesh (25 … 800 intervals):

* cold solve — a fresh process-level cache, so it includes compiling every NLP
  it needs (``build``) and the landing path on the paper's 100 × 3 mesh that fixes
  the branch (forward: warm steps up in Λ_D from 25); ``ipopt`` is the final
  Ipopt call alone;
* warm continuation step — Λ_D → Λ_D + 1 from the previous posture (same
  structure: p changes, primal and dual warm start, small barrier), the median
  of a few steps after one untimed step that compiles the warm solver;
* error — |J − J_ref|/J_ref, |θ(1) − θ_ref(1)| and |x(1) − x_ref(1)| against a
  converged reference (degree 5 on the finest mesh, refined from the paper-mesh
  solution so it is on the same branch); the reference's own gap to the next
  coarser degree-5 mesh is printed with it.

Times are wall-clock on a shared machine: read the ratios, not the digits.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from ..posture.control import clear_cache, optimal
from ..posture.ocp import _CACHE

CASES: dict[str, dict[str, Any]] = {
    "forward": {"guess": "forward"},
    "reclining": {"guess": "reclining"},
    "reclining α=100": {"guess": "reclining", "alpha": 100.0},
}
DRAG = 300.0


def _errors(p: Any, ref: Any) -> tuple[float, float, float]:
    return (abs(p.cost - ref.cost) / abs(ref.cost), abs(p.head_angle - ref.head_angle),
            abs(p.head_x - ref.head_x))


def run(quick: bool = False, verbose: bool = False) -> dict[str, Any]:
    meshes = (25, 50, 100, 200) if quick else (25, 50, 100, 200, 400, 800)
    degrees = (3, 5)
    ref_n = 400 if quick else 1600
    steps = 2 if quick else 4
    report: dict[str, Any] = {}
    for name, kw in CASES.items():
        base = optimal(DRAG, **kw)
        fixed = {k: v for k, v in kw.items() if k != "guess"}
        coarse_ref = optimal(DRAG, guess=base, intervals=ref_n // 2, degree=5, **fixed)
        ref = optimal(DRAG, guess=coarse_ref, intervals=ref_n, degree=5, **fixed)
        rows = []
        for d in degrees:
            for N in meshes:
                clear_cache()
                t0 = time.perf_counter()
                p = optimal(DRAG, intervals=N, degree=d, **kw)
                cold = time.perf_counter() - t0
                # Everything in the (cleared) cache was compiled by this cold solve,
                # including the landing path on the paper mesh.
                build = sum(n.build_time for n in _CACHE.values())
                eJ, eth, ex = _errors(p, ref) if p.success else (math.nan,) * 3
                # Warm continuation in Λ_D: one untimed step compiles the warm solver.
                q = optimal(DRAG + 1.0, intervals=N, degree=d, guess=p, **fixed)
                warm_build = q.stats.build_time
                tw, ti, its, same = [], [], [], True
                for k in range(steps):
                    t0 = time.perf_counter()
                    q = optimal(DRAG + 2.0 + k, intervals=N, degree=d, guess=q, **fixed)
                    tw.append(time.perf_counter() - t0)
                    ti.append(q.stats.ipopt_time)
                    its.append(q.iterations)
                    same &= q.success and q.branch == p.branch
                rows.append({
                    "degree": d, "intervals": N, "variables": p.stats.n_variables,
                    "success": p.success, "branch": p.branch, "cost": p.cost,
                    "cold_total": cold, "cold_build": build,
                    "cold_ipopt": p.stats.ipopt_time, "cold_iterations": p.iterations,
                    "warm_build": warm_build, "warm_step": float(np.median(tw)),
                    "warm_ipopt": float(np.median(ti)),
                    "warm_iterations": float(np.median(its)), "warm_same_branch": same,
                    "error_J": eJ, "error_theta1": eth, "error_x1": ex,
                })
                if verbose:
                    print(f"  [{name}] {d}×{N}: cold {cold:.2f} s, warm {np.median(tw):.3f} s, "
                          f"err J {eJ:.1e}", file=sys.stderr, flush=True)
        report[name] = {
            "reference": {"intervals": ref_n, "degree": 5, "cost": ref.cost,
                          "head_x": ref.head_x, "head_angle": ref.head_angle,
                          "branch": ref.branch, "success": ref.success,
                          "gap_to_half_mesh": _errors(coarse_ref, ref)},
            "rows": rows,
        }
    return report


def _order(rows: list[dict[str, Any]], key: str, degree: int) -> float:
    """Observed order −d log(error)/d log(N), fitted over the rows above the floor.

    The floor (Ipopt's tolerance, ~1e-10 relative in J) is the smallest error seen;
    only errors more than 30 times above it enter the fit.
    """
    errs = [r[key] for r in rows if r["degree"] == degree and np.isfinite(r[key])]
    floor = min((e for e in errs if e > 0), default=0.0)
    pts = [(r["intervals"], r[key]) for r in rows
           if r["degree"] == degree and np.isfinite(r[key]) and r[key] > 30 * floor]
    if len(pts) < 2:
        return math.nan
    n, e = np.array(pts, dtype=float).T
    return float(-np.polyfit(np.log(n), np.log(e), 1)[0])


def main(quick: bool = False) -> dict[str, Any]:
    """Run the benchmark and print one table per problem."""
    t0 = time.perf_counter()
    report = run(quick=quick, verbose=True)
    for name, res in report.items():
        ref = res["reference"]
        gJ, gth, gx = ref["gap_to_half_mesh"]
        print(f"\n== Λ_D = {DRAG:g}, {name}: reference {ref['intervals']}×{ref['degree']} "
              f"J = {ref['cost']:.12g}, x(1) = {ref['head_x']:.9f}, θ(1) = "
              f"{ref['head_angle']:.9f} [{ref['branch']}]; gap to {ref['intervals'] // 2}×5: "
              f"J {gJ:.1e}, θ(1) {gth:.1e}, x(1) {gx:.1e}")
        print(f"{'d':>2}{'N':>5}{'vars':>7}  {'cold s':>7}{'build':>7}{'ipopt':>7}{'it':>4}"
              f"  {'warm s':>7}{'ipopt':>7}{'it':>4}{'wbuild':>7}  "
              f"{'err J':>8}{'err θ(1)':>9}{'err x(1)':>9}  branch")
        for r in res["rows"]:
            ok = "" if r["success"] and r["warm_same_branch"] else " (FAILED/JUMPED)"
            print(f"{r['degree']:>2}{r['intervals']:>5}{r['variables']:>7}  "
                  f"{r['cold_total']:7.3f}{r['cold_build']:7.3f}{r['cold_ipopt']:7.3f}"
                  f"{r['cold_iterations']:>4}  {r['warm_step']:7.3f}{r['warm_ipopt']:7.3f}"
                  f"{r['warm_iterations']:>4.0f}{r['warm_build']:7.3f}  {r['error_J']:8.1e}"
                  f"{r['error_theta1']:9.1e}{r['error_x1']:9.1e}  {r['branch']}{ok}")
        for d in (3, 5):
            oJ, ox = _order(res["rows"], "error_J", d), _order(res["rows"], "error_x1", d)
            note = (" (nan: fewer than two errors above the floor)"
                    if np.isnan([oJ, ox]).any() else "")
            print(f"   degree {d}: observed order J {oJ:.2f}, x(1) {ox:.2f}{note}")
        paper = [r for r in res["rows"] if r["degree"] == 3 and r["intervals"] == 100]
        if paper:
            r = paper[0]
            print(f"   paper mesh (100×3): warm step {r['warm_step'] * 1e3:.1f} ms "
                  f"({r['warm_ipopt'] * 1e3:.1f} ms in Ipopt), cold solve "
                  f"{r['cold_total']:.2f} s, cold/warm = {r['cold_total'] / r['warm_step']:.0f}×")
    print(f"\n(total benchmark time {time.perf_counter() - t0:.0f} s)")
    return report


if __name__ == "__main__":  # pragma: no cover
    main(quick="--quick" in sys.argv)
