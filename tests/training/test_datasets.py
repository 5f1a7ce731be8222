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
    assert prov["controller"]["class"] == "Expert"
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

    tuned = datasets.tuned_parameters("sparse")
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
