"""Figures: quick passes write PNG + data, and the data carry the known physics."""

import json

import pytest

pytest.importorskip("matplotlib")

from eelenv.figures import main  # noqa: E402


def test_equilibrium_figures_quick(tmp_path):
    assert main(["--quick", "--out", str(tmp_path), "passive_drag", "fig2b"]) == 0
    for name in ("passive_drag", "fig2b"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    d = json.loads((tmp_path / "passive_drag.json").read_text())
    # Large-drag reconfiguration (Alben, Shelley & Zhang 2002; Luhar & Nepf 2011):
    # l*/l ∝ Λ_D^(−1/3) and the drag force ∝ Λ_D^(2/3).
    assert d["fits"]["effective_length"] == pytest.approx(-1 / 3, abs=0.005)
    assert d["fits"]["drag_force"] == pytest.approx(2 / 3, abs=0.005)
    assert d["local_slopes"]["effective_length"][-1] == pytest.approx(-1 / 3, abs=0.002)
    b = json.loads((tmp_path / "fig2b.json").read_text())
    assert b["slope_longest"] == pytest.approx(-2 / 3, abs=1e-5)


def test_an_out_folder_that_cannot_be_written_is_refused_before_any_figure(tmp_path):
    """figures --out /proc/nope computed the figure and then died writing it; a regular
    file as --out gave NotADirectoryError on its sweeps/ folder."""
    afile = tmp_path / "f"
    afile.write_text("x")
    for out in ("/proc/nope", str(afile)):
        with pytest.raises(ValueError, match="--out"):
            main(["--quick", "--out", out, "fig2b"])
    assert afile.read_text() == "x" and [p.name for p in tmp_path.iterdir()] == ["f"]


def test_unknown_figure_name():
    with pytest.raises(ValueError, match="unknown figure"):
        main(["--quick", "fig99"])


def test_feasibility_figure_quick(tmp_path, monkeypatch):
    pytest.importorskip("casadi")
    monkeypatch.chdir(tmp_path)  # nothing may land here, outside --out
    assert main(["--quick", "--out", str(tmp_path / "figs"), "fig4"]) == 0
    d = json.loads((tmp_path / "figs" / "fig4.json").read_text())
    assert d["violations"] == []  # feasible under a tighter set ⇒ under a looser one
    c = d["counts"]["x=0"]
    assert c["B1"] >= c["B4"]
    # the sweep's journal is kept under --out, and nothing is written outside it
    assert (tmp_path / "figs" / "sweeps" / "feasibility.jsonl").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs"]


def test_proprioceptive_and_buoyancy_figures_quick(tmp_path):
    """fig2a and passive_buoyancy: the data carry known answers."""
    import math

    import numpy as np

    assert main(["--quick", "--out", str(tmp_path), "fig2a", "passive_buoyancy"]) == 0
    for name in ("fig2a", "passive_buoyancy"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    a = json.loads((tmp_path / "fig2a.json").read_text())
    b = a["branch"]
    # Λ̄_D = 0 with θ(1) = π held: θ''' = 0 and θ''(1) = 0 make θ linear, π/2 → π, so
    # x(1) = −2/π, y(1) = 2/π and l*/l = ∫ sin²θ = 1/2.
    assert b["drag"][0] == 0.0
    assert b["head_x"][0] == pytest.approx(-2 / math.pi, abs=1e-12)
    assert b["head_height"][0] == pytest.approx(2 / math.pi, abs=1e-12)
    assert b["effective_length"][0] == pytest.approx(0.5, abs=1e-12)
    assert np.allclose(b["head_angle"], math.pi, atol=1e-12)  # held along the branch
    assert np.allclose(b["drag_force"], np.multiply(b["drag"], b["effective_length"]),
                       rtol=1e-12)
    # Through a fold pair the branch turns back and forth: two folds below the stop,
    # the parameter reverses between them, and the head crosses x = 0 (forward → reclining).
    assert len(a["folds"]) == 2 and all(0 < f < 150 for f in a["folds"])
    assert "2 fold(s)" in a["message"] and max(b["drag"]) == pytest.approx(150.0)
    assert np.any(np.diff(b["drag"]) < 0)
    assert min(b["head_x"]) < 0 < max(b["head_x"])
    p = json.loads((tmp_path / "passive_buoyancy.json").read_text())
    assert p["success"] == [True] * len(p["buoyancy"])
    # A lighter body stands more upright: head angle, height and l*/l grow with Λ_B,
    # and the head angle stays below π/2 (bent downstream by Λ_D = 10).
    for key in ("head_angle", "head_height", "effective_length"):
        assert np.all(np.diff(p[key]) > 0), key
    assert max(p["head_angle"]) < math.pi / 2


@pytest.mark.slow  # ~45 s under load: four optimal-control sweeps
def test_optimal_figures_quick(tmp_path, monkeypatch):
    """fig3, alpha_sweep, buoyancy_sweep, moment_bound_sweep: known answers in the data."""
    import math

    import numpy as np

    pytest.importorskip("casadi")
    monkeypatch.chdir(tmp_path)
    names = ["fig3", "alpha_sweep", "buoyancy_sweep", "moment_bound_sweep"]
    assert main(["--quick", "--out", str(tmp_path / "f"), *names]) == 0
    d = {n: json.loads((tmp_path / "f" / f"{n}.json").read_text()) for n in names}
    f3 = d["fig3"]
    for side, branch in (("up", "forward"), ("down", "reclining")):
        c = f3[side]
        ok = [i for i, s in enumerate(c["success"]) if s and c["branch"][i] == branch]
        assert len(ok) >= 5, side
        # α = ∞: no terminal cost, θ(1) = π; the cost grows with Λ_D along a branch.
        assert all(c["terminal_cost"][i] == 0.0 for i in ok)
        assert np.allclose([c["head_angle"][i] for i in ok], math.pi, atol=1e-9)
        v, J = np.array(c["value"])[ok], np.array(c["cost"])[ok]
        assert np.all(np.diff(J[np.argsort(v)]) > 0), side
    (jump,) = f3["branches_jumps"]["branches/down"]
    assert jump["from"] == "reclining" and jump["to"] == "forward"
    lo, hi = jump["interval"]
    assert lo <= jump["location"] <= hi and jump["cost_after"] < jump["cost_before"]
    # α sweep: J_T = α (θ(1) − π)², and α·Δ tends to a constant (λ/2 ≈ 34.9, see
    # tests/posture/test_stress_control.py) while Δ → 0.
    ln = d["alpha_sweep"]["lines"]["alpha/down"]
    a, th, JT = (np.array(ln[k], dtype=float) for k in ("value", "head_angle", "terminal_cost"))
    assert np.allclose(JT, a * (th - math.pi) ** 2, rtol=1e-9, atol=1e-12)
    big = a >= 1e3
    assert np.allclose(a[big] * (th[big] - math.pi), 34.9, rtol=0.01)
    # Buoyancy: holding the head upstream against a lift costs more (forward branch);
    # the crossover lies inside its bracket.
    fu = d["buoyancy_sweep"]["lines"]["buoyancy/forward-up"]
    assert np.all(np.diff(fu["cost"]) > 0) and fu["value"] == sorted(fu["value"])
    for c in d["buoyancy_sweep"]["crossovers"]:
        assert c["between"][0] <= c["value"] <= c["between"][1]
    # Moment bound: the forward optimum (max|M| = 9.015) is unchanged while the bound
    # is looser than that, and dearer once it binds.
    mf = d["moment_bound_sweep"]["lines"]["moment-bound/forward"]
    free = mf["cost"][mf["value"].index(math.inf)] if math.inf in mf["value"] else None
    costs = dict(zip(mf["value"], mf["cost"]))
    free = costs[max(mf["value"])] if free is None else free
    for bound, cost in costs.items():
        if bound > 9.1:
            assert cost == pytest.approx(free, rel=1e-7), bound
        else:
            assert cost > free, bound
