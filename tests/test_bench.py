"""``eelenv bench --quick``: each report has its keys, finite numbers, and errors
ordered as the numerics say (convergence orders, spectral decay, references that
agree). Times are only checked to be positive numbers: no wall-clock asserts."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from eelenv.cli import main as cli_main


def _bench(tmp_path, name):
    assert cli_main(["bench", "--quick", "--out", str(tmp_path), name]) == 0
    return json.loads((tmp_path / f"bench_{name}.json").read_text())


def _positive_times(rows, key="time"):
    for r in rows:
        assert math.isfinite(r[key]) and r[key] > 0, r


def test_bench_stepping(tmp_path):
    rep = _bench(tmp_path, "stepping")
    assert {"T", "order", "linear", "nonlinear", "resolution", "nonlinear_vs_linear"} <= set(rep)
    by = {}
    for r in rep["linear"]:
        by.setdefault(r["scheme"], []).append(r)
    _positive_times(rep["linear"])
    # The exact ZOH step has only round-off error (≤ 1.7e-10 measured) at any Δt;
    # forward Euler is unstable on the stiff spectrum (it blows up).
    assert max(r["error"] for r in by["exact ZOH"]) < 1e-9
    assert by["forward Euler"][0]["error"] > 1 and not math.isfinite(rep["order"]["forward Euler"])
    # Backward Euler is first order (1.09 measured over Δt = 0.05 … 5e-5); Crank–Nicolson
    # and ETD2RK converge faster (1.57, 1.45: order reduction on the stiff operator).
    assert rep["order"]["backward Euler"] == pytest.approx(1.0, abs=0.15)
    assert rep["order"]["Crank-Nicolson"] > rep["order"]["backward Euler"] + 0.3
    assert rep["order"]["ETD2RK"] > rep["order"]["backward Euler"] + 0.3
    for scheme in ("Crank-Nicolson", "backward Euler"):
        errs = [r["error"] for r in sorted(by[scheme], key=lambda r: -r["dt"])]
        assert all(b < a for a, b in zip(errs, errs[1:])), (scheme, errs)
    # At every Δt the second-order scheme beats the first-order one.
    for cn, be in zip(by["Crank-Nicolson"], by["backward Euler"]):
        assert cn["error"] < be["error"]
    # Nonlinear: halving the sub-step lowers the error; spectral resolution: the error
    # falls by orders of magnitude from n = 8 to n = 32 (0.26 → 2.2e-8 measured).
    nl = [r["error"] for r in rep["nonlinear"]]
    assert all(b < a for a, b in zip(nl, nl[1:])) and all(math.isfinite(e) for e in nl)
    res = {r["n"]: r["error"] for r in rep["resolution"]}
    assert res[8] > 1e4 * res[24] and res[32] < 1e-7
    # ETD2RK approaches second order (1.63 on the last halving measured), and the
    # nonlinear − linear gap it resolves (0.17) dwarfs its own error (4e-5).
    assert 1.3 < rep["order_last_halving"]["ETD2RK"] < 2.3
    assert rep["nonlinear_vs_linear"] > 100 * nl[-1]


def test_bench_env(tmp_path):
    rep = _bench(tmp_path, "env")
    rates = [k for k in rep if k.endswith("steps_per_s")]
    assert {"cartpole_steps_per_s", "eel_linear_steps_per_s", "eel_nonlinear_steps_per_s",
            "batched_steps_per_s"} <= set(rates)
    for k, v in rep.items():
        assert math.isfinite(v) and v > 0, k
    # Ratios are of rates measured round by round in one run (not of the means above),
    # so only their presence and sign are checked.
    assert {"ratio_eel_vs_cartpole", "ratio_nonlinear_vs_linear"} <= set(rep)
    assert isinstance(rep["rounds"], int) and rep["rounds"] >= 1
    # the batch-size table (issue 28): every nonlinear rung at every size, and the
    # accepted sub-steps per step behind its bounds at least the rung's fixed count
    from eelenv.bench.env import BATCH_SIZES
    from eelenv.dynamics.task import build_task
    from eelenv.tasks import LADDER, scene_of

    for rung in LADDER:
        sc = scene_of(rung.scene)
        if sc.dynamics != "nonlinear":
            continue
        assert all(f"{rung.id}_x{N}_steps_per_s" in rep for N in BATCH_SIZES)
        base = build_task(sc).propagator.substeps
        assert rep[f"{rung.id}_substeps"] >= base
        if sc.substep_tol is None:  # no error control: exactly the fixed count
            assert rep[f"{rung.id}_substeps"] == base
    # the published table (docs/numerics.md, `eelenv tables`): one row per goal with
    # the report's value and its verdict, then a row per id of the batch-size table
    from eelenv.bench.env import goals, markdown, met

    md = markdown(rep)
    rows = md.split("\n\n")[0].splitlines()[2:]  # the goals table, below its header
    targets = goals()
    assert len(rows) == len(targets)
    for row, (key, (op, target)) in zip(rows, targets.items(), strict=True):
        verdict = "met" if met(rep[key], op, target) else "NOT met"
        assert row.endswith(f"| {op} {target:g} | {verdict} |"), (key, row)
    assert all(f"| {i}" in md for i in ("GardenEel-v1 (linear)", "GardenEelGusts-v1 |"))


def test_a_goal_is_met_at_its_bound_and_never_by_nan():
    from eelenv.bench.env import met

    assert met(3.0, "≤", 3.0) and not met(3.0001, "≤", 3.0)
    assert met(1.0, "≥", 1.0) and not met(0.9999, "≥", 1.0)
    assert not met(50.0, "<", 50.0) and met(49.9, "<", 50.0)
    assert not any(met(float("nan"), op, 1.0) for op in ("≤", "≥", "<"))


@pytest.mark.slow  # ~60 s under load
def test_bench_equilibrium(tmp_path):
    rep = _bench(tmp_path, "equilibrium")
    for drag, block in rep["equilibrium"].items():
        # The two reference solutions (spectral at high n, solve_bvp at tight tol) agree.
        assert block["reference_gap"] < 1e-12, drag
        spec = [r for r in block["rows"] if r["method"] == "spectral"]
        _positive_times(block["rows"])
        errs = [r["error"] for r in sorted(spec, key=lambda r: r["setting"])]
        # Spectral convergence down to round-off (≤ 1e-14), monotone until it is reached.
        assert errs[-1] < 1e-13 and errs[0] > 1e3 * errs[-1]
        k = next(i for i, e in enumerate(errs) if e < 1e-13)
        assert all(b < a for a, b in zip(errs[:k + 1], errs[1:k + 1])), (drag, errs)
        bvp = [r["error"] for r in block["rows"] if r["method"] == "solve_bvp"]
        assert bvp[-1] < 1e-12 and bvp[0] > bvp[-1]
    # Larger drag needs more resolution: the n = 12 error grows with Λ_D.
    e12 = [next(r["error"] for r in rep["equilibrium"][d]["rows"] if r["setting"] == 12)
           for d in sorted(rep["equilibrium"], key=float)]
    assert e12 == sorted(e12)
    eig = rep["eigenvalue"]
    assert all(math.isfinite(x) for x in eig["leading"])
    errs = [r["error"] for r in eig["rows"] if isinstance(r["n"], int)]
    assert errs[0] > 1e-6 and min(errs) < 1e-14


@pytest.mark.slow  # ~90 s under load
def test_bench_control(tmp_path):
    pytest.importorskip("casadi")
    rep = _bench(tmp_path, "control")
    # The fine references are the known optima (optimal() at its defaults gives
    # 19.824610 forward and 415.645203 reclining), converged under mesh halving.
    assert rep["forward"]["reference"]["cost"] == pytest.approx(19.8246101, rel=1e-7)
    assert rep["reclining"]["reference"]["cost"] == pytest.approx(415.6452026, rel=1e-7)
    for key, block in rep.items():
        if not isinstance(block, dict) or "rows" not in block:
            continue
        ref = block["reference"]
        assert ref["success"] and max(ref["gap_to_half_mesh"]) < 1e-9, key
        assert ref["branch"] == ("forward" if key == "forward" else "reclining")
        rows = block["rows"]
        assert all(r["success"] and r["branch"] == ref["branch"] for r in rows), key
        _positive_times(rows, "cold_total")
        # Degree 3: the cost error falls as the mesh is refined, until round-off.
        d3 = [abs(r["cost"] - ref["cost"]) for r in sorted(
            (r for r in rows if r["degree"] == 3), key=lambda r: r["intervals"])]
        assert d3[0] > 1e2 * d3[2], (key, d3)
        assert np.isfinite([r["cost"] for r in rows]).all()
    assert rep["reclining"]["reference"]["cost"] > rep["forward"]["reference"]["cost"]


@pytest.mark.parametrize("name", ["equilibrium", "stepping", "env", "control"])
@pytest.mark.parametrize("where", ["/proc/nope", "a file"])
def test_an_out_folder_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys,
                                                                        monkeypatch, name,
                                                                        where):
    """Before: ``bench equilibrium --out /proc/nope`` ran the whole benchmark, then died
    with a traceback from the write (``env`` and ``control``, which take no path of
    their own, too)."""
    import importlib

    mod = importlib.import_module(f"eelenv.bench.{name}")

    def work(*a, **k):
        raise AssertionError("the benchmark started its work")

    monkeypatch.setattr(mod, "run" if hasattr(mod, "run") else "main", work)
    if where == "a file":
        where = tmp_path / "notes.md"
        where.write_text("mine")
    assert cli_main(["bench", "--quick", "--out", str(where), name]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eelenv bench: error: --out: "), err
    if not isinstance(where, str):
        assert where.read_text() == "mine"


def test_knife_edges_resume_only_rungs_measured_against_the_same_references(tmp_path,
                                                                             monkeypatch):
    """A killed run resumes from the rungs in its report, but only those measured against
    the references shipped now (their SHA-256): a rung from other references, or any
    rung with fresh=True, is measured again; the table names rungs not measured yet."""
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.bench import knife_edges as ke

    row = {"held_shipped": 32, "flipped_here": [], "flipped_perturbed": [],
           "flipped_two_threads": [], "chaotic": []}
    out = tmp_path / "knife.json"
    sha = ke.shipped_sha("default")
    rep = {"seeds": list(DEFAULT_SEEDS), "perturbation": ke.PERTURBATION,
           "rungs": {"GardenEel-v1": {"passive": row, "expert": row}},
           "references": {"GardenEel-v1": sha}}
    out.write_text(json.dumps(rep))
    measured = []

    def episodes(name, controller, seeds, offset=0.0):
        measured.append((name, controller))
        return [True] * len(seeds)

    monkeypatch.setattr(ke, "_episodes", episodes)
    monkeypatch.setattr(ke, "_in_two_threads", lambda n, c, s: [True] * len(s))
    got = ke.run(["default"], out=out, show=False)
    assert measured == [] and got["rungs"] == rep["rungs"]  # resumed, nothing rerun
    rep["references"]["GardenEel-v1"] = "0" * 64  # measured against other references
    out.write_text(json.dumps(rep))
    ke.run(["default"], out=out, show=False)
    assert ("default", "expert") in measured
    measured.clear()
    out.write_text(json.dumps({**rep, "references": {"GardenEel-v1": sha}}))
    ke.run(["default"], out=out, show=False, fresh=True)
    assert ("default", "passive") in measured
    text = ke.table(json.loads(out.read_text()))
    assert "Not measured yet: `GardenEelForward-v0`, `GardenEelGusts-v0`" in text


@pytest.mark.slow  # ~50 s: twelve short SB3 runs
def test_bench_training(tmp_path):
    """PPO and SAC on Pendulum-v1, GardenEel-v1 and each nonlinear rung: a rate and the
    env's share of the run, a fraction in (0, 1)."""
    pytest.importorskip("stable_baselines3")
    from eelenv.bench.common import nonlinear_rung_ids

    rep = _bench(tmp_path, "training")
    ids = ["Pendulum-v1", "GardenEel-v1", *nonlinear_rung_ids()]
    for algo in ("ppo", "sac"):
        for i in ids:
            assert rep[f"train_{algo}_{i}_steps_per_s"] > 0
            assert 0 < rep[f"train_{algo}_{i}_env_share"] < 1
