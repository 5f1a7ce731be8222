"""Run time against error for equilibria and the leading eigenvalue.

Passive posture at Λ_D ∈ {10, 100, 1000}: the spectral Newton solver over its
resolution n against scipy's solve_bvp over its tolerance, error = max |θ − θ_ref|
on 201 points against a spectral solution at n = 256 (itself checked against
solve_bvp at tol 1e-12). Then the leading eigenvalue against resolution.

Times are medians of repeated runs in this process (operators are cached per
resolution, as in use); the ratio spectral/solve_bvp at equal accuracy is what
to read, since this machine is noisy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..posture import passive, spectral, stability
from ..posture.model import Load
from ..posture.stability import raw_spectrum
from .common import check_report_path, median_time, write_report


def run(quick: bool = False) -> dict[str, Any]:
    rep = 3 if quick else 7
    s_eval = np.linspace(0.0, 1.0, 201)
    report: dict[str, Any] = {"equilibrium": {}, "eigenvalue": {}}
    for drag in (10.0, 100.0, 1000.0):
        ref = passive(drag, n=256)
        chk = passive(drag, method="solve_bvp", tol=1e-12)
        th_ref = ref.at(s_eval).theta
        ref_gap = float(np.abs(chk.at(s_eval).theta - th_ref).max())
        rows = []
        for n in (12, 16, 20, 24, 32, 48, 64):
            t, p = median_time(lambda n=n, drag=drag: passive(drag, n=n), rep)
            err = float(np.abs(p.at(s_eval).theta - th_ref).max()) if p.success else np.nan
            rows.append({"method": "spectral", "setting": n, "time": t, "error": err})
        t, p = median_time(lambda drag=drag: passive(drag), rep)
        rows.append({"method": "spectral-auto", "setting": p.spectral.n, "time": t,
                     "error": float(np.abs(p.at(s_eval).theta - th_ref).max())})
        for tol in (1e-4, 1e-6, 1e-8, 1e-10):
            t, p = median_time(
                lambda tol=tol, drag=drag: passive(drag, method="solve_bvp", tol=tol),
                max(1, rep // 3))
            err = float(np.abs(p.at(s_eval).theta - th_ref).max()) if p.success else np.nan
            rows.append({"method": "solve_bvp", "setting": tol, "time": t, "error": err})
        report["equilibrium"][str(drag)] = {"rows": rows, "reference_gap": ref_gap}
    # Leading eigenvalue of the passive posture at Λ_D = 300 against resolution.
    p = passive(300.0)
    load = Load(drag=300.0)
    lam_ref = stability(p, count=8).leading
    erows = []
    for n in (8, 12, 16, 24, 32, 48, 64, 96):
        th = p.at(spectral.nodes(n)).theta
        t, (lam, _) = median_time(lambda n=n, th=th: raw_spectrum(th, load, n, False), rep)
        erows.append({"n": n, "time": t, "error": float(abs(lam[0] - lam_ref) / abs(lam_ref))})
    t, sp = median_time(lambda: stability(p, count=5, modes=False), rep)
    erows.append({"n": f"stability() auto -> {sp.n}", "time": t, "error": 0.0})
    report["eigenvalue"] = {"leading": [lam_ref.real, lam_ref.imag], "rows": erows}
    return report


def _fastest(rows: list[dict[str, Any]], method: str, target: float) -> dict[str, Any] | None:
    ok = [r for r in rows if r["method"] == method and r["error"] <= target]
    return min(ok, key=lambda r: r["time"]) if ok else None


def main(quick: bool = False, out: str | None = "results/bench_equilibrium.json") -> dict:
    check_report_path(out)  # before the work, not after it
    report = run(quick=quick)
    print("Equilibrium: run time against error (max |θ − θ_ref|, θ_ref = spectral n=256)")
    for drag, block in report["equilibrium"].items():
        print(f"\n  Λ_D = {float(drag):g}   (reference vs solve_bvp tol=1e-12: "
              f"{block['reference_gap']:.1e})")
        print(f"  {'method':<15}{'setting':>10}{'time [ms]':>12}{'error':>12}")
        for r in block["rows"]:
            print(f"  {r['method']:<15}{r['setting']!s:>10}{1e3 * r['time']:12.3f}"
                  f"{r['error']:12.1e}")
        for target in (1e-6, 1e-8):
            a = _fastest(block["rows"], "spectral", target)
            b = _fastest(block["rows"], "solve_bvp", target)
            if a and b:
                print(f"  at error ≤ {target:.0e}: spectral n={a['setting']} "
                      f"{1e3 * a['time']:.2f} ms vs solve_bvp tol={b['setting']:g} "
                      f"{1e3 * b['time']:.1f} ms  → {b['time'] / a['time']:.0f}× faster")
            elif a:
                print(f"  at error ≤ {target:.0e}: spectral n={a['setting']} "
                      f"{1e3 * a['time']:.2f} ms; solve_bvp did not reach it")
    e = report["eigenvalue"]
    print(f"\nLeading eigenvalue, passive Λ_D = 300 (λ₁ = {e['leading'][0]:.10g}):")
    print(f"  {'n':<24}{'time [ms]':>12}{'rel. error':>12}")
    for r in e["rows"]:
        print(f"  {r['n']!s:<24}{1e3 * r['time']:12.3f}{r['error']:12.1e}")
    write_report(out, report)
    return report


if __name__ == "__main__":
    main()
