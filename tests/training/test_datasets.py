"""Minari datasets of the ladder's controllers: made from the rung's own registered env
by one call, provenance recorded, the actions the rung's expert's (compare's
build_controller), an episode replays bit for bit in the env the dataset recovers, and
a policy that does not apply is a counted skip."""

import json

import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

from eelenv.training import datasets  # noqa: E402


def test_a_weak_rung_expert_episode_replays_bit_for_bit(tmp_path, monkeypatch):
    from eelenv.baselines.compare import build_controller
    from eelenv.tasks import SCENES, scene_of

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    ds = datasets.make_dataset("GardenEelWeak-v0", "expert", episodes=3, first_seed=17,
                               progress=False, say=lambda *a, **k: None)
    again = datasets.load("weak", "expert")
    assert again.spec.dataset_id == "eelenv/weak/expert-v0"
    assert again.total_episodes == 3 and again.total_steps == ds.total_steps
    assert again.recover_environment().spec.id == "GardenEelWeak-v0"
    prov = datasets.provenance(again)
    assert prov["rung"] == "GardenEelWeak-v0" and prov["policy"] == "expert"
    assert prov["seeds"] == [17, 18, 19] and prov["first_seed"] == 17
    assert prov["scene_overrides"] == dict(SCENES["weak"])
    assert prov["scene"]["actuator_scale"] == 4.0
    assert prov["controller"]["class"] == "Hedge"  # the linear holds' expert (expert_kind)
    assert prov["commit"] and prov["eelenv_version"] and prov["record_seconds"] > 0
    lengths = []
    for k in range(3):
        ep = next(iter(again.iterate_episodes([k])))
        obs, rew = datasets.replay(again, k)
        np.testing.assert_array_equal(obs, ep.observations)
        np.testing.assert_array_equal(rew, ep.rewards)
        assert len(ep.rewards) == 400 or ep.terminations[-1]
        lengths.append(len(ep.rewards))
    # another seed gives another episode: the seed is what makes the replay exact
    ep0, ep1 = (next(iter(again.iterate_episodes([k]))) for k in (0, 1))
    assert not np.array_equal(ep0.observations[0], ep1.observations[0])
    # the actions are the rung's expert's, as compare builds it with the recorded tuning:
    # the same expert fed the recorded observations alone (not in lock-step with the
    # other episodes) acts the same up to rounding
    expert = build_controller(scene_of("weak"), "expert", prov["tuned"])
    state, got = None, []
    for t, o in enumerate(ep0.observations[:-1]):
        a, state = expert.predict(o, state, episode_start=t == 0, deterministic=True)
        got.append(a)
    np.testing.assert_allclose(np.array(got), ep0.actions, rtol=0, atol=1e-5)
    assert np.abs(ep0.actions).max() > 0.1  # not a trivially passive episode


def test_a_policy_that_does_not_apply_is_a_counted_skip(tmp_path, capsys, monkeypatch):
    from eelenv.baselines.controllers import NotApplicable

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))  # restored after --root

    tuned = datasets.rung_parameters("sparse")
    assert "proprioceptive" in tuned["not_applicable"]
    with pytest.raises(NotApplicable, match="curvature"):
        datasets.make_dataset("sparse", "proprioceptive", episodes=1, tuned=tuned,
                              root=str(tmp_path))
    rep = tmp_path / "rep.json"
    code = datasets.main(["--tasks", "GardenEelSparse-v0", "--policies", "proprioceptive",
                          "--root", str(tmp_path), "--report", str(rep), "--no-progress"])
    assert code == 0
    out = json.loads(rep.read_text())
    assert out["counts"] == {"made": 0, "kept": 0, "n/a": 1, "failed": 0}
    assert out["rows"][0]["status"] == "n/a" and "curvature" in out["rows"][0]["note"]
    assert "skipped eelenv/sparse/proprioceptive-v0" in capsys.readouterr().out


def test_bad_arguments_are_named(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(ValueError, match="rung"):
        datasets.make_dataset("nope", "expert")
    with pytest.raises(ValueError, match="episodes"):
        datasets.make_dataset("forward", "expert", episodes=0)
    with pytest.raises(ValueError, match="policy"):
        datasets.make_dataset("forward", "ppo", episodes=1)
    assert [r.id for r in datasets.rungs(["ladder"])][:2] == ["GardenEelForward-v0",
                                                              "GardenEel-v1"]
    with pytest.raises(FileNotFoundError, match="no local dataset"):
        datasets.load("reach", "expert")


def test_a_report_that_cannot_be_written_is_refused_before_any_dataset(tmp_path, monkeypatch,
                                                                      capsys):
    """--report under /proc or under a regular file: argparse's error naming --report
    (exit 2) before any tuning or recording (it was written, and failed, at the end)."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    afile = tmp_path / "afile"
    afile.write_text("x")
    for rep in ("/proc/nope/rep.json", str(afile / "rep.json")):
        with pytest.raises(SystemExit) as e:
            datasets.main(["--tasks", "forward", "--policies", "expert", "--root",
                           str(tmp_path), "--report", rep, "--no-progress"])
        assert e.value.code == 2
        captured = capsys.readouterr()
        assert "--report" in captured.err and "tuning" not in captured.out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


# -- a dataset is data: nothing in its files runs, its env and spaces are the rung's -------


def test_a_tiny_dataset_loads_and_replays_in_the_rungs_env(tmp_path, monkeypatch, tiny_dataset):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    tiny_dataset(tmp_path)
    ds = datasets.load("weak", "expert")
    assert ds.total_episodes == 2 and ds.total_steps == 6
    for k in (0, 1):
        ep = next(iter(ds.iterate_episodes([k])))
        obs, rew = datasets.replay(ds, k)
        np.testing.assert_array_equal(obs, ep.observations)
        np.testing.assert_array_equal(rew, ep.rewards)


@pytest.mark.parametrize("reader", ["load", "main", "replay"])
def test_a_crafted_env_spec_runs_nothing_and_is_refused(tmp_path, monkeypatch, reader,
                                                        capsys, code_spec, craft_dataset,
                                                        tiny_dataset):
    """issue 25.1: no observation space and an entry point ``subprocess:getoutput``:
    Minari would build that "env" (run the command) to get the space. Every reader
    refuses the dataset, naming the file and the entry, and nothing runs."""
    root, marker = tmp_path / "root", tmp_path / "pwned"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    meta = tiny_dataset(root)
    if reader == "replay":  # spaces intact: Minari loads it; replay would build the spec
        craft_dataset(meta, **code_spec(marker))
        ds = minari.load_dataset("eelenv/weak/expert-v0")
        call = lambda: datasets.replay(ds, 0)  # noqa: E731
    else:
        craft_dataset(meta, drop=("observation_space",), **code_spec(marker))
        call = {"load": lambda: datasets.load("weak", "expert"),
                "main": lambda: datasets.main(["--tasks", "weak", "--policies", "expert",
                                               "--report", "", "--no-progress"])}[reader]
    if reader == "main":
        with pytest.raises(SystemExit):
            call()
        err = capsys.readouterr().err
    else:
        with pytest.raises(ValueError) as e:
            call()
        err = str(e.value)
    assert not marker.exists()
    assert str(meta) in err and "env_spec" in err and "subprocess:getoutput" in err


def test_the_evaluation_env_spec_is_checked_too(tmp_path, monkeypatch, code_spec, craft_dataset,
                                                tiny_dataset):
    root, marker = tmp_path / "root", tmp_path / "pwned"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    craft_dataset(tiny_dataset(root), field="eval_env_spec", **code_spec(marker))
    with pytest.raises(ValueError, match=r"metadata.json: eval_env_spec: entry point "
                                         r"'subprocess:getoutput'"):
        datasets.load("weak", "expert")
    assert not marker.exists()


@pytest.mark.parametrize("edit, match", [
    (dict(id="CartPole-v1", entry_point="gymnasium.envs.classic_control.cartpole:CartPoleEnv",
          kwargs={}), r"env_spec: id 'CartPole-v1' is not one of eelenv's registered ids"),
    (dict(id="GardenEelForward-v0", kwargs={"task": "forward"}),
     r"env_spec: id 'GardenEelForward-v0' is not the rung's \('GardenEelWeak-v0'\)"),
    (dict(kwargs={"task": "weak", "actuator_scale": 1.0}),
     r"env_spec: kwargs \{'task': 'weak', 'actuator_scale': 1.0\} are not the registered "
     r"\{'task': 'weak'\}"),
    (dict(additional_wrappers=[{"name": "W", "entry_point": "os:system", "kwargs": {}}]),
     "env_spec: additional_wrappers"),
    (dict(vector_entry_point="os:system"), "env_spec: vector entry point 'os:system'"),
])
def test_an_env_spec_that_is_not_the_registered_ones_is_refused(tmp_path, monkeypatch,
                                                                 edit, match, craft_dataset,
                                                                 tiny_dataset):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    meta = tiny_dataset(tmp_path)
    craft_dataset(meta, **edit)
    with pytest.raises(ValueError, match=match) as e:
        datasets.load("weak", "expert")
    assert str(meta) in str(e.value)


@pytest.mark.parametrize("entry", ["observation_space", "action_space"])
def test_spaces_are_the_rungs_and_a_missing_one_is_refused_not_rebuilt(tmp_path,
                                                                       monkeypatch, entry,
                                                                       craft_dataset, tiny_dataset):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    meta = tiny_dataset(tmp_path)
    good = meta.read_text()
    craft_dataset(meta, drop=(entry,))
    with pytest.raises(ValueError, match=f"metadata.json: no {entry}"):
        datasets.load("weak", "expert")
    m = json.loads(good)
    space = json.loads(m[entry])
    space["high"] = [2 * h for h in space["high"]]
    m[entry] = json.dumps(space)
    meta.write_text(json.dumps(m))
    with pytest.raises(ValueError, match=f"metadata.json: {entry} .* is not the rung's"):
        datasets.load("weak", "expert")
    m[entry] = "not json"
    meta.write_text(json.dumps(m))
    with pytest.raises(ValueError, match=f"metadata.json: {entry}"):
        datasets.load("weak", "expert")
    meta.write_text("{not json")
    with pytest.raises(ValueError, match="metadata.json: not JSON"):
        datasets.load("weak", "expert")


def test_another_id_eelenv_registers_is_still_not_the_rungs(tmp_path, monkeypatch, craft_dataset,
                                                            tiny_dataset):
    """GardenEel-v0 (superseded, registered) with its own kwargs: eelenv's, not the rung's."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    craft_dataset(tiny_dataset(tmp_path, "default"), id="GardenEel-v0",
                  kwargs={"task": "default-v0"})
    with pytest.raises(ValueError, match=r"env_spec: id 'GardenEel-v0' is not the rung's "
                                         r"\('GardenEel-v1'\)"):
        datasets.load("default", "expert")
