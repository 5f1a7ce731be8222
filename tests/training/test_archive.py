"""Run records that outlive the run folders: the archive, and transcribed scores."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("rliable")

from eelenv.training.aggregate import aggregate, collect, main, markdown  # noqa: E402
from eelenv.training.archive import archive  # noqa: E402
from eelenv.training.archive import main as archive_main  # noqa: E402

HEADER = "algo,rung,seed,steps,score,chosen,source\n"


def _heavy(run: Path) -> None:
    """What a real run folder has beside its record (not archived)."""
    (run / "final").mkdir()
    (run / "final" / "model.zip").write_bytes(b"x" * 1000)
    (run / "checkpoint.npz").write_bytes(b"y" * 1000)


def test_the_archive_aggregates_as_the_run_folders_do(tmp_path, fake_run):
    for seed, v in enumerate([0.3, 0.6, 0.9]):
        _heavy(fake_run(tmp_path / "runs" / "x", "ppo", "weak", seed, v,
                    [(100, 1.0, 0.1), (200, 2.0 + seed, v)]))
        fake_run(tmp_path / "runs" / "y", "sac", "GardenEelWeak-v0", seed, v + 0.1)
    done = archive([tmp_path / "runs"], tmp_path / "arch")
    assert len(done["written"]) == 6 and done["same"] == []
    rec = tmp_path / "arch" / "ppo" / "GardenEelWeak-v0" / "seed1"  # ladder id, not scene
    assert sorted(p.name for p in rec.iterdir()) == ["eval.csv", "summary.json"]
    a = aggregate(collect([tmp_path / "runs"]), reps=100)
    b = aggregate(collect([tmp_path / "arch"]), reps=100)
    assert a["groups"] == [{**g, "paths": a["groups"][i]["paths"]}
                           for i, g in enumerate(b["groups"])]
    assert b["groups"][0]["median_seconds_to_threshold"] == pytest.approx(4.0)  # seed 2
    # Archiving again changes nothing; a different record is refused, then replaced.
    assert archive([tmp_path / "runs"], tmp_path / "arch")["same"].__len__() == 6
    s = tmp_path / "runs" / "x" / "ppo" / "weak" / "seed1" / "summary.json"
    d = json.loads(s.read_text())
    d["final"]["score"] = 0.0
    s.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=r"seed1: an archived record of \(ppo, "
                                         r"GardenEelWeak-v0, seed 1\) differs"):
        archive([tmp_path / "runs"], tmp_path / "arch")
    assert json.loads((rec / "summary.json").read_text())["final"]["score"] == 0.6
    archive([tmp_path / "runs"], tmp_path / "arch", replace=True)
    assert json.loads((rec / "summary.json").read_text())["final"]["score"] == 0.0


def test_archive_refuses_bad_input_naming_it(tmp_path, capsys, fake_run):
    with pytest.raises(ValueError, match="RUN_DIRS: .* is not a folder"):
        archive([tmp_path / "nope"], tmp_path / "a")
    with pytest.raises(ValueError, match="RUN_DIRS: no summary.json"):
        archive([tmp_path], tmp_path / "a")
    fake_run(tmp_path / "r1", "td3", "forward", 0, 0.5)
    fake_run(tmp_path / "r2", "td3", "GardenEelForward-v0", 0, 0.5)
    with pytest.raises(ValueError, match=r"\('td3', 'GardenEelForward-v0', 0\) twice"):
        archive([tmp_path / "r1", tmp_path / "r2"], tmp_path / "a")
    assert not (tmp_path / "a").exists()  # refused before anything was written
    with pytest.raises(SystemExit):
        archive_main([str(tmp_path / "nope"), "--into", str(tmp_path / "a")])
    assert "RUN_DIRS: " in capsys.readouterr().err


def test_transcribed_scores_count_in_the_statistics_without_curves(tmp_path, fake_run):
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "scores.csv").write_text(
        "# three runs whose folders are gone\n" + HEADER
        + "tqc,GardenEelGusts-v0,0,50000,0.819,0.819,table\n"
        + "tqc,gusts,1,50000,0.829,,table\n"
        + "tqc,GardenEelGusts-v0,2,50000,0.822,0.822,table\n")
    for seed, v in enumerate([0.5, 0.7, 0.9]):
        fake_run(tmp_path / "new", "tqc", "sparse", seed, v, [(100, 1.0, v)])
    runs = collect([tmp_path / "old", tmp_path / "new"])
    res = aggregate(runs, reps=100)
    g = {r["rung"]: r for r in res["groups"]}
    gusts, sparse = g["GardenEelGusts-v0"], g["GardenEelSparse-v0"]
    assert gusts["scores"] == [0.819, 0.829, 0.822] and gusts["mean"] == pytest.approx(0.8233333)
    assert gusts["chosen_scores"] == [0.819, None, 0.822]
    assert gusts["curves_recorded"] is False and gusts["reached"] is None
    assert gusts["median_steps_to_threshold"] is None
    assert sparse["curves_recorded"] is True and sparse["reached"] == 1
    # Both rungs in the per-algorithm matrix: the mean of the six scores' IQM.
    assert res["algorithms"]["tqc"]["rungs"] == ["GardenEelGusts-v0", "GardenEelSparse-v0"]
    md = markdown(res)
    assert "| tqc | GardenEelGusts-v0 | 3 |" in md and "| n/a | n/a | n/a | 50000 |" in md
    assert "n/a: the group has transcribed runs" in md
    sparse_line = next(line for line in md.splitlines() if "GardenEelSparse-v0 | 3" in line)
    assert "n/a" not in sparse_line and "| 1/3 |" in sparse_line
    # The command writes JSON (no NaN) and figures with a transcribed-only rung in them.
    pytest.importorskip("matplotlib")
    out = tmp_path / "agg"
    assert main([str(tmp_path / "old"), str(tmp_path / "new"), "--out", str(out),
                 "--reps", "50"]) == 0
    got = json.loads((out / "aggregate.json").read_text())
    old = [r for r in got["runs"] if r["rung"] == "GardenEelGusts-v0"]
    assert {r["source"] for r in old} == {"table"} and old[0]["train_seconds"] is None
    assert (out / "learning_curves_steps.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("line, match", [
    ("tqc,GardenEelGusts-v0,0,50000,nan,,table", "score nan is not finite"),
    ("tqc,GardenEelGusts-v0,zero,50000,0.8,,table", "record 1: not a transcribed"),
    ("tqc,GardenEelGusts-v0,0,50000,0.8,,", "source non-empty"),
    ("tqc,GardenEelGusts-v0,0,50000,0.8,0.9", "record 1: not a transcribed"),
])
def test_a_bad_transcribed_record_is_refused_naming_file_and_record(tmp_path, line, match):
    (tmp_path / "scores.csv").write_text(HEADER + line + "\n")
    with pytest.raises(ValueError, match=match) as e:
        collect([tmp_path])
    assert "scores.csv" in str(e.value)


def test_the_shipped_transcription_is_the_first_sweeps_table():
    """docs/runs/ladder/scores.csv: 66 runs, three seeds in each of 22 cells."""
    path = Path(__file__).parents[2] / "docs" / "runs" / "ladder" / "scores.csv"
    if not path.exists():
        pytest.skip("not a source checkout")
    transcribed = [r for r in collect([path.parent]) if r["curve"] is None]
    assert len(transcribed) == 66
    cells = {(r["algo"], r["rung"]) for r in transcribed}
    assert len(cells) == 22
    assert all(sorted(r["seed"] for r in transcribed if (r["algo"], r["rung"]) == c)
               == [0, 1, 2] for c in cells)


def _summary(run: Path, **config) -> Path:
    """A finished run's summary.json (as test_aggregate's ``_run``) with ``config`` set."""
    run.mkdir(parents=True)
    cfg = {"algo": "ppo", "scene": "weak", "seed": 0, **config}
    (run / "summary.json").write_text(json.dumps({
        "config": cfg, "steps": 1000, "train_seconds": 12.5,
        "final": {"score": 0.5, "survival": 1.0},
        "references": {"passive": {"cost_rate": 10.0}, "expert": {"cost_rate": 1.0}}}))
    return run / "summary.json"


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("config, field", [
    ({"algo": "../../escaped"}, "config.algo"),
    ({"algo": "/abs"}, "config.algo"),
    ({"algo": "ppo/x"}, "config.algo"),
    ({"scene": "ABSOLUTE"}, "config.scene"),
    ({"scene": "../../../escaped"}, "config.scene"),
])
def test_names_read_from_a_summary_never_write_outside_into(tmp_path, config, field, fake_run):
    """issue 25.2: config.algo "../../escaped" (or an absolute scene) made archive write
    (and --replace delete) outside --into. Now a ValueError naming the record and the
    field, before anything is written."""
    config = {k: str(tmp_path / "abs") if v == "ABSOLUTE" else v for k, v in config.items()}
    summary = _summary(tmp_path / "runs" / "bad", **config)
    fake_run(tmp_path / "runs" / "good", "sac", "weak", 0, 0.5)
    before = _tree(tmp_path)
    for replace in (False, True):
        with pytest.raises(ValueError, match=rf"{summary}: {field} .* is not a known"):
            archive([tmp_path / "runs"], tmp_path / "a" / "b" / "into", replace=replace)
        assert _tree(tmp_path) == before and not (tmp_path / "a").exists()


def test_an_archive_folder_that_leads_outside_into_is_refused(tmp_path, fake_run):
    """A symbolic link inside --into that points elsewhere: the resolved destination lies
    outside, refused (naming the record), and the files it points at stay as they were."""
    fake_run(tmp_path / "runs", "ppo", "weak", 0, 0.5)
    out = tmp_path / "elsewhere"
    (out / "GardenEelWeak-v0" / "seed0").mkdir(parents=True)
    (out / "GardenEelWeak-v0" / "seed0" / "summary.json").write_text("mine")
    (tmp_path / "into").mkdir()
    (tmp_path / "into" / "ppo").symlink_to(out)
    for replace in (False, True):
        with pytest.raises(ValueError, match=r"summary.json: config.algo, config.scene, "
                                             r"config.seed: the path .* lies outside"):
            archive([tmp_path / "runs"], tmp_path / "into", replace=replace)
        assert (out / "GardenEelWeak-v0" / "seed0" / "summary.json").read_text() == "mine"
