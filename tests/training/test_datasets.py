"""Minari datasets of controller rollouts: made by one call, provenance recorded, and an
episode replays bit for bit in the env the dataset recovers."""

import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

from eelenv.training import datasets  # noqa: E402


def test_an_episode_replays_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    ds = datasets.make_dataset("forward", "proprioceptive", episodes=2, first_seed=17)
    again = minari.load_dataset(datasets.dataset_id("forward", "proprioceptive"))
    assert again.total_episodes == 2 and again.total_steps == ds.total_steps
    prov = datasets.provenance(again)
    assert prov["first_seed"] == 17 and prov["policy"] == "proprioceptive"
    assert prov["scene_overrides"] == {"branch": "forward", "actuator_scale": 1.0}
    assert prov["controller"]["class"] == "Proprioceptive" and "gain" in prov["controller"]
    assert prov["commit"] and prov["eelenv_version"]
    for k in range(2):
        ep = next(iter(again.iterate_episodes([k])))
        obs, rew = datasets.replay(again, k)
        np.testing.assert_array_equal(obs, ep.observations)
        np.testing.assert_array_equal(rew, ep.rewards)
        assert len(ep.rewards) == 400 or ep.terminations[-1]
    # another seed gives another episode: the seed is what makes the replay exact
    ep0 = next(iter(again.iterate_episodes([0])))
    ep1 = next(iter(again.iterate_episodes([1])))
    assert not np.array_equal(ep0.observations[0], ep1.observations[0])


def test_bad_arguments_are_named(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(ValueError, match="task"):
        datasets.make_dataset("nope", "expert")
    with pytest.raises(ValueError, match="episodes"):
        datasets.make_dataset("forward", "expert", episodes=0)
    with pytest.raises(ValueError, match="policy"):
        datasets.make_dataset("forward", "ppo", episodes=1)
