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


def test_unknown_figure_name():
    with pytest.raises(ValueError, match="unknown figure"):
        main(["--quick", "fig99"])


def test_feasibility_figure_quick(tmp_path, monkeypatch):
    pytest.importorskip("casadi")
    monkeypatch.chdir(tmp_path)  # the sweep journal goes to ./results/quick/
    assert main(["--quick", "--out", str(tmp_path / "figs"), "fig4"]) == 0
    d = json.loads((tmp_path / "figs" / "fig4.json").read_text())
    assert d["violations"] == []  # feasible under a tighter set ⇒ under a looser one
    c = d["counts"]["x=0"]
    assert c["B1"] >= c["B4"]
    assert (tmp_path / "results" / "quick" / "feasibility.jsonl").exists()
