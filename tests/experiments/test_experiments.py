"""The paper's sweeps on coarse grids: they run, resume, and show the physics facts.

Every fact checked here can fail: a warm start that hops branches, a cost that does
not grow with drag, a bound set that is feasible where a looser one is not.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

from eelenv import experiments as ex  # noqa: E402


def _main_points(points: list[dict]) -> list[dict]:
    return [p for p in points if not p["refine"]]


def test_branches_up_forward_down_reclining_and_the_jump(tmp_path: Path) -> None:
    data = ex.branches(out=tmp_path / "b.jsonl", workers=1, progress=False,
                       drag_min=5.0, drag_max=400.0, step=79.0, refine=20.0, arrays=False)
    up = _main_points(data["points"]["branches/up"])
    down = _main_points(data["points"]["branches/down"])
    assert all(p["success"] for p in up + down)
    # The upward sweep from the forward guess stays forward at small (here: all) Λ_D.
    assert all(p["branch"] == "forward" for p in up if p["drag"] <= 100)
    # On the forward branch the cost grows with the drag it holds against.
    fwd = [p for p in up if p["branch"] == "forward"]
    assert len(fwd) >= 4 and np.all(np.diff([p["cost"] for p in fwd]) > 0)
    # The downward sweep from the reclining start is reclining at large Λ_D ...
    assert all(p["branch"] == "reclining" and p["head_x"] > 0 for p in down
               if p["drag"] >= 300)
    # ... and jumps to the forward branch on the way down, located within `refine`.
    jumps = data["jumps"]["branches/down"]
    assert len(jumps) >= 1
    j = jumps[0]
    assert (j["from"], j["to"], j["continuous"]) == ("reclining", "forward", False)
    lo, hi = j["interval"]
    assert 5.0 <= lo < hi <= 400.0 and hi - lo <= 20.0
    assert down[-1]["branch"] == "forward"
    # Every point carries the spectral abscissa of the linearised operator.
    assert all(math.isfinite(p["abscissa"]) for p in up + down)
    cols = data["down"]
    assert cols["value"].shape == cols["cost"].shape
    assert np.all(np.diff(cols["value"]) <= 0)  # refinement points sorted into the sweep


def test_alpha_sweep_costs_and_jump(tmp_path: Path) -> None:
    data = ex.alpha(quick=True, out=tmp_path / "a.jsonl", workers=1, progress=False,
                    arrays=False)
    up = _main_points(data["points"]["alpha/up"])
    assert all(p["success"] for p in up)
    for p in up:
        assert p["cost"] == pytest.approx(p["running_cost"] + p["terminal_cost"], rel=1e-9)
    # Small α: the head angle hardly matters and the eel barely works (passive-like).
    assert up[0]["running_cost"] < 1e-2 and up[0]["head_angle"] < 1.0
    # Large α: θ(1) → θ* = π and the terminal cost vanishes relative to J.
    assert abs(up[-1]["head_angle"] - math.pi) < 0.02
    assert up[-1]["terminal_cost"] < 1e-2 * up[-1]["cost"]
    # In between, the optimum jumps (a shape change, not a smooth one).
    jumps = data["jumps"]["alpha/up"]
    assert len(jumps) == 1 and not jumps[0]["continuous"]
    assert 1.0 < jumps[0]["location"] < 1e3


def test_buoyancy_crossover(tmp_path: Path) -> None:
    data = ex.buoyancy(out=tmp_path / "bu.jsonl", workers=1, progress=False, arrays=False,
                       buoyancy_min=0.0, buoyancy_max=60.0, step=20.0, refine=10.0)
    fu = _main_points(data["points"]["buoyancy/forward-up"])
    assert all(p["branch"] == "forward" for p in fu)
    # Buoyancy at Λ_D = 160 makes holding the forward posture dearer ...
    assert np.all(np.diff([p["cost"] for p in fu]) > 0)
    # ... until the reclining branch is the cheaper one.
    cross = data["crossovers"]
    assert len(cross) == 1 and cross[0]["cheaper_after"] == "reclining"
    assert 0.0 < cross[0]["value"] < 60.0


def test_moment_bound_respected_and_cost_grows(tmp_path: Path) -> None:
    data = ex.moment_bound(out=tmp_path / "m.jsonl", workers=1, progress=False,
                           arrays=False, values=[math.inf, 9.5, 8.0], starts=["forward"])
    fwd = data["points"]["moment-bound/forward"]
    ok = [p for p in fwd if p["success"]]
    assert [p["value"] for p in ok][:3] == [math.inf, 9.5, 8.0]
    for p in ok:
        assert p["max_moment"] <= p["value"] * (1 + 1e-6) + 1e-6
    assert np.all(np.diff([p["cost"] for p in ok]) >= -1e-6)  # tighter bound, dearer
    assert data["smallest_feasible"]["moment-bound/forward"] <= 8.0


def test_feasibility_nesting(tmp_path: Path) -> None:
    data = ex.feasibility(quick=True, out=tmp_path / "f.jsonl", workers=1, progress=False)
    pts = data["points"]
    assert len(pts) == 2 * 2 * 4
    assert data["violations"] == []  # feasible under 𝓑₄ ⇒ feasible under 𝓑₁ (and 𝓑₂, 𝓑₃)
    c = data["counts"]["x=0"]
    assert c["B1"] >= c["B2"] >= c["B4"] and c["B1"] >= c["B3"] >= c["B4"]
    by = {(p["target_angle"], p["drag"], p["set"]): p for p in pts}
    for (th, d, s), p in by.items():
        if s == "B4" and p["feasible"]:  # looser bounds never cost more
            assert by[(th, d, "B1")]["cost"] <= p["cost"] * (1 + 1e-6)
    for p in pts:
        if p["feasible"]:
            assert p["max_moment"] <= p["moment_bound"] * (1 + 1e-6) + 1e-6
            assert p["max_kappa"] <= p["curvature_bound"] * (1 + 1e-6) + 1e-6


def test_main_writes_summary_and_resumes(tmp_path: Path, capsys: pytest.CaptureFixture
                                         ) -> None:
    out = tmp_path / "branches.jsonl"
    argv = ["branches", "--quick", "--out", str(out), "--workers", "1", "--no-progress"]
    assert ex.main(argv) == 0
    text = capsys.readouterr().out
    assert "branches/down: jump reclining -> forward" in text
    summary = json.loads(out.with_name("branches.summary.json").read_text())
    assert summary["computed"] == 2 and summary["jumps"]["branches/down"]
    assert ex.main(argv) == 0  # a rerun reuses both lines
    assert "0 line(s) computed, 2 reused" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["branches", "all"])
def test_a_journal_path_that_cannot_be_written_is_refused_before_any_line(
        tmp_path: Path, capsys: pytest.CaptureFixture, name: str) -> None:
    """--out under /proc, under a regular file, or naming a file that is not a journal:
    exit 2 with one line naming --out (or out=), before any line runs and nothing
    written (they were raw FileNotFoundError / FileExistsError tracebacks)."""
    afile = tmp_path / "afile"
    afile.write_text("x\n")
    notes = tmp_path / "notes.md"
    notes.write_text("# notes\n")
    cases = ["/proc/nope/deeper.jsonl", str(afile / "sub.jsonl")]
    if name == "branches":
        cases.append(str(notes))
    for out in cases:
        argv = [name, "--quick", "--out", out, "--workers", "1", "--no-progress"]
        assert ex.main(argv) == 2
        err = capsys.readouterr().err
        assert "--out" in err or "out=" in err, err
        assert len(err.strip().splitlines()) == 1
    assert afile.read_text() == "x\n" and notes.read_text() == "# notes\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "notes.md"]


def test_bad_arguments() -> None:
    assert ex.main(["nope"]) == 2
    with pytest.raises(ValueError, match="experiment name"):
        ex.run("nope")
    with pytest.raises(ValueError, match="workers"):
        ex.run("branches", workers=0)
    with pytest.raises(ValueError, match="guess"):
        ex.optimal_line("drag", [1.0], "sideways", {})
    with pytest.raises(ValueError, match="values"):
        ex.optimal_line("drag", [], "forward", {})


def test_crossovers_and_columns_on_synthetic_records() -> None:
    pts = [{"value": v, "success": True, "branch": b, "cost": c, "refine": False}
           for v, b, c in [(0, "forward", 1.0), (0, "reclining", 3.0), (10, "forward", 2.0),
                           (10, "reclining", 1.0), (20, "forward", 3.0)]]
    cross = ex.crossovers(pts)
    assert len(cross) == 1 and cross[0]["cheaper_after"] == "reclining"
    assert cross[0]["value"] == pytest.approx(20 / 3)
    cols = ex.point_columns(pts)
    assert cols["cost"].dtype == float and cols["success"].dtype == bool


@pytest.mark.slow
def test_paper_resolution_branches_jump_location(tmp_path: Path) -> None:
    """Full Λ_D grid (step 5, refined to 0.5): the downward sweep leaves the reclining
    branch near Λ_D ≈ 45.5 and the upward sweep stays forward up to 400."""
    data = ex.branches(out=tmp_path / "b.jsonl", workers=2, progress=False, arrays=False,
                       spectrum=False)
    assert data["jumps"]["branches/up"] == []
    (j,) = data["jumps"]["branches/down"]
    lo, hi = j["interval"]
    assert hi - lo <= 0.5 and 40.0 < lo < hi < 50.0


def test_sweep_help_names_the_command_and_every_flag() -> None:
    ap = ex.build_parser()
    assert ap.format_usage().startswith("usage: eelenv sweep ")
    for action in ap._actions:
        assert action.help, f"{action.option_strings or action.dest} has no help"
