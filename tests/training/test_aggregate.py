"""rliable aggregation of training runs: known scores give known IQM, gaps and times."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rliable")

from eelenv.training.aggregate import aggregate, collect, first_reach, main, markdown  # noqa: E402


def test_known_scores_give_the_known_iqm_gap_and_times(tmp_path, fake_run):
    # 8 seeds 0.1..0.8 (shuffled): IQM = mean of the middle four = 0.45; optimality gap
    # at γ = 1: mean(1 − s) = 0.55.
    vals = [0.5, 0.1, 0.8, 0.3, 0.7, 0.2, 0.6, 0.4]
    for seed, v in enumerate(vals):
        curve = [(100, 1.0, 0.2), (200, 2.0 + seed, 0.95 if seed < 2 else 0.5)]
        fake_run(tmp_path, "ppo", "forward", seed, v, curve)
    # A second group: scores above the expert leave no gap; 1.2 and 0.9 → gap 0.05.
    for seed, v in enumerate([1.2, 0.9]):
        fake_run(tmp_path, "sac", "default", seed, v)
    runs = collect([tmp_path])
    res = aggregate(runs, reps=200)
    g = {(r["algo"], r["rung"]): r for r in res["groups"]}
    ppo = g[("ppo", "GardenEelForward-v0")]
    assert ppo["seeds"] == list(range(8)) and ppo["scores"] == vals
    assert ppo["iqm"] == pytest.approx(0.45)
    assert ppo["mean"] == pytest.approx(0.45)
    assert ppo["optimality_gap"] == pytest.approx(0.55)
    lo, hi = ppo["iqm_ci"]
    assert 0.1 < lo < 0.45 < hi < 0.8
    assert ppo["reached"] == 2 and ppo["steps_to_threshold"][:2] == [200.0, 200.0]
    assert ppo["steps_to_threshold"][2] is None
    assert ppo["median_seconds_to_threshold"] == pytest.approx(2.5)  # seeds 0, 1: 2 s, 3 s
    sac = g[("sac", "GardenEel-v1")]
    assert sac["optimality_gap"] == pytest.approx(0.05)
    assert sac["iqm"] == pytest.approx(1.05)
    assert sac["reached"] == 0 and sac["median_steps_to_threshold"] is None
    # Per algorithm over rungs (one rung each here) and the profile: at τ just below 0.45
    # 4/8 of PPO's runs are above... 0.5, 0.8, 0.7, 0.6 → 0.5.
    taus = np.array(res["taus"])
    i = int(np.argmin(np.abs(taus - 0.45)))
    assert res["profiles"]["ppo"]["fraction_above"][i] == pytest.approx(
        np.mean(np.array(vals) > taus[i]))
    assert res["algorithms"]["ppo"]["iqm"] == pytest.approx(0.45)


def test_identical_scores_have_a_zero_width_interval(tmp_path, fake_run):
    for seed in range(3):
        fake_run(tmp_path, "td3", "forward", seed, 0.7)
    (g,) = aggregate(collect([tmp_path]), reps=50)["groups"]
    assert g["iqm_ci"] == pytest.approx([0.7, 0.7]) and g["optimality_gap"] == \
        pytest.approx(0.3)


def test_runs_that_recorded_cost_rates_are_placed_against_the_shipped_ceiling(tmp_path,
                                                                              fake_run):
    """A run's fraction of the ceiling is (c_passive − c)/(c_passive − mean c_ceiling)
    over its held-out seeds, with the shipped ceilings' own cost rates; a group with a
    run that did not record them (a transcribed score) has none, and says why."""
    from eelenv.baselines.ceiling import load_ceilings

    seeds = list(range(1_000_000, 1_000_032))
    top = np.mean([r["cost_rate"] for r in load_ceilings("weak", seeds,
                                                         compute_missing=False).values()])
    cp = 9.87
    for seed, c in enumerate([4.0, 3.0, 2.0]):
        fake_run(tmp_path, "ppo", "weak", seed, 0.5, costs=(c, cp, seeds))
    fake_run(tmp_path, "sac", "weak", 0, 0.5)  # the fixture's run: no cost rates
    res = aggregate(collect([tmp_path]), reps=50)
    g = {r["algo"]: r for r in res["groups"]}
    want = [(cp - c) / (cp - top) for c in (4.0, 3.0, 2.0)]
    assert g["ppo"]["ceiling"]["fractions"] == pytest.approx(want, rel=1e-12)
    assert g["ppo"]["ceiling"]["optimality_gap"] == pytest.approx(np.mean(1 - np.array(want)))
    assert g["sac"]["ceiling"] == {"why_not": ["the run recorded no cost rates"]}
    md = markdown(res)
    assert f"| ppo | GardenEelWeak-v0 | 3 | {np.mean(want):.3f} [" in md
    assert "Not placed against the ceiling (1 group(s)): the run recorded no cost rates" in md


def test_a_run_above_the_ceiling_on_an_episode_is_counted_and_said(tmp_path, fake_run):
    """A run's episodes that cost less than the shipped ceiling's are counted per run
    and named under the table (a best-known ceiling is a lower bound; such a run shows
    where it is loose); a run at or below it everywhere is not named."""
    from eelenv.baselines.ceiling import load_ceilings

    seeds = list(range(1_000_000, 1_000_032))
    ceil = [load_ceilings("weak", seeds, compute_missing=False)[s]["cost_rate"]
            for s in seeds]
    own = [c + 0.1 for c in ceil]
    own[3] = ceil[3] - 0.2
    fake_run(tmp_path, "ppo", "weak", 0, 0.5, costs=(float(np.mean(own)), 9.87, seeds),
             episode_costs=own)
    fake_run(tmp_path, "sac", "weak", 0, 0.5, costs=(float(np.mean(ceil)), 9.87, seeds),
             episode_costs=ceil)
    res = aggregate(collect([tmp_path]), reps=50)
    g = {r["algo"]: r for r in res["groups"]}
    assert g["ppo"]["ceiling"]["episodes_above"] == [1]
    assert g["sac"]["ceiling"]["episodes_above"] == [0]
    md = markdown(res)
    assert "Runs above the ceiling on some of their episodes" in md
    assert "ppo on GardenEelWeak-v0 (1)" in md and "sac on GardenEelWeak-v0" not in md


def test_first_reach():
    c = [{"step": 1.0, "seconds": 0.5, "score": 0.1},
         {"step": 2.0, "seconds": 1.5, "score": 0.9}, {"step": 3.0, "seconds": 2.0,
                                                       "score": 0.2}]
    assert first_reach(c) == {"step": 2.0, "seconds": 1.5}
    assert np.isnan(first_reach(c, 0.95)["step"])


def test_command_writes_json_table_and_pngs(tmp_path, capsys, fake_run):
    pytest.importorskip("matplotlib")
    for seed, v in enumerate([0.2, 0.6, 0.9]):
        fake_run(tmp_path / "runs", "ppo", "forward", seed, v,
             [(100, 1.0, 0.1 * seed), (200, 2.0, v)])
        fake_run(tmp_path / "runs", "sac", "forward", seed, v + 0.05, [(100, 1.5, 0.3)])
    out = tmp_path / "agg"
    assert main([str(tmp_path / "runs"), "--out", str(out), "--reps", "100"]) == 0
    res = json.loads((out / "aggregate.json").read_text())
    assert {(g["algo"], g["n_runs"]) for g in res["groups"]} == {("ppo", 3), ("sac", 3)}
    assert len(res["runs"]) == 6
    md = (out / "aggregate.md").read_text()
    assert "| ppo | GardenEelForward-v0 | 3 | 0.567 [" in md
    for name in ("performance_profile", "learning_curves_steps", "learning_curves_seconds"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    assert "aggregate.md" in capsys.readouterr().out


def test_bad_input_names_the_argument(tmp_path, capsys, fake_run):
    with pytest.raises(ValueError, match="RUN_DIRS: .* is not a folder"):
        collect([tmp_path / "nope"])
    with pytest.raises(ValueError, match="RUN_DIRS: no summary.json"):
        collect([tmp_path])
    with pytest.raises(ValueError, match="RUN_DIRS: give at least one"):
        collect([])
    d = fake_run(tmp_path / "a", "ppo", "forward", 0, 0.5)
    fake_run(tmp_path / "b", "ppo", "forward", 0, 0.6)
    with pytest.raises(ValueError, match=r"RUN_DIRS: \('ppo', 'GardenEelForward-v0', 0\) twice"):
        collect([tmp_path / "a", tmp_path / "b"])
    with pytest.raises(ValueError, match="reps must be"):
        aggregate(collect([tmp_path / "a"]), reps=0)
    (d / "summary.json").write_text('{"config": {}}')
    with pytest.raises(ValueError, match="summary.json: not a summary.json of train.py"):
        collect([tmp_path / "a"])
    old = {"config": {"algo": "ppo", "scene": "forward", "seed": 0}, "steps": 1,
           "train_seconds": 1.0, "final": {"score": 0.5, "survival": 1.0},
           "references": {"passive": {"cost_rate": 10.0}, "mpc": {"cost_rate": 1.0}}}
    (d / "summary.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="scored against MPC"):  # not mixed in
        collect([tmp_path / "a"])
    old["references"]["expert"] = {"cost_rate": 1.0}
    (d / "summary.json").write_text(json.dumps(old))
    (d / "eval.csv").write_text("step,seconds\n1,2\n")
    with pytest.raises(ValueError, match="eval.csv: not an eval.csv"):
        collect([tmp_path / "a"])
    with pytest.raises(SystemExit):
        main([str(tmp_path / "b"), "--out", str(tmp_path / "o"), "--reps", "1"])
    assert "--reps must be" in capsys.readouterr().err


def test_an_algorithm_with_unequal_runs_per_rung_is_named_not_dropped(tmp_path, fake_run):
    for seed in (0, 1):
        fake_run(tmp_path, "sac", "GardenEel-v1", seed, 0.9 + 0.01 * seed)
    fake_run(tmp_path, "sac", "GardenEelWeak-v0", 0, 0.8)
    res = aggregate(collect([tmp_path]), reps=50)
    assert res["algorithms"] == {} and "sac" in res["algorithms_not_aggregated"]
    assert "sac: not aggregated over its rungs (unequal numbers of runs per rung" in \
        markdown(res)


def test_the_intervals_do_not_depend_on_numpy_s_global_rng(tmp_path, fake_run):
    # rliable draws its resamples from np.random and ignores the random_state it is
    # given: the aggregate seeds (and restores) the global RNG itself.
    for seed, v in enumerate([0.3, 0.6, 0.9]):
        fake_run(tmp_path, "ppo", "forward", seed, v)
        fake_run(tmp_path, "ppo", "default", seed, v / 2)
    runs = collect([tmp_path])
    first = aggregate(runs, reps=100)
    np.random.seed(12345)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    again = aggregate(runs, reps=100)
    assert again == first
    assert (np.random.get_state()[1] == before).all()  # noqa: NPY002 - left as it was
    assert aggregate(runs, reps=100, seed=1) != first  # the seed is what decides


def test_select_keeps_the_named_rungs_and_algorithms(tmp_path, capsys, fake_run):
    from eelenv.training.aggregate import select

    for seed in range(2):
        fake_run(tmp_path, "ppo", "forward", seed, 0.5)
        fake_run(tmp_path, "sac", "weak", seed, 0.6)
        fake_run(tmp_path, "sac", "default", seed, 0.7)
    runs = collect([tmp_path])
    got = select(runs, rungs=["GardenEelForward-v0", "weak"])
    assert sorted({(r["algo"], r["rung"]) for r in got}) == [
        ("ppo", "GardenEelForward-v0"), ("sac", "GardenEelWeak-v0")]
    assert {r["rung"] for r in select(runs, algos=["sac"])} == {"GardenEel-v1",
                                                               "GardenEelWeak-v0"}
    with pytest.raises(ValueError, match="--rungs: "):
        select(runs, rungs=["nope"])
    with pytest.raises(ValueError, match="--rungs/--algos: no run"):
        select(runs, rungs=["weak"], algos=["ppo"])
    out = tmp_path / "o"
    assert main([str(tmp_path), "--out", str(out), "--reps", "20", "--algos", "ppo",
                 "--no-figures"]) == 0
    assert {g["algo"] for g in json.loads((out / "aggregate.json").read_text())["groups"]} \
        == {"ppo"}
