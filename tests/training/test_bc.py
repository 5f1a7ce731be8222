"""Behaviour cloning: a linear BC fitted to the proprioceptive law's rollouts recovers
the law (a linear map of the observation), and the saved policy is plain arrays."""

import numpy as np
import pytest

pytest.importorskip("torch")
minari = pytest.importorskip("minari")

from eelenv.training import datasets  # noqa: E402
from eelenv.training.bc import BCPolicy, _pairs, fit  # noqa: E402


def test_linear_bc_recovers_the_proprioceptive_law(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    ds = datasets.make_dataset("forward", "proprioceptive", episodes=3, first_seed=5)
    X, Y = _pairs(ds)
    law, _ = datasets._controller("forward", "proprioceptive")
    # the law is linear in the observation: clipping aside, a = K obs exactly
    assert np.abs(Y).max() < 1.0
    pol = fit(X, Y, hidden=(), epochs=300, lr=1e-2, batch_size=256)
    rng = np.random.default_rng(1)
    probe = X[rng.choice(len(X), 200)]
    want = law.predict(probe, None, episode_start=np.ones(200, bool))[0]
    got = pol.predict(probe)[0]
    scale = np.abs(want).max()
    assert np.abs(got - want).max() < 0.02 * scale
    # saved as checked arrays and read back identically
    pol.save(tmp_path / "bc.npz")
    back = BCPolicy.load(tmp_path / "bc.npz")
    np.testing.assert_array_equal(back.predict(probe)[0], got)


def test_fit_names_bad_input():
    with pytest.raises(ValueError, match="observations and actions"):
        fit(np.zeros((5, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        fit(np.full((5, 3), np.nan), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="epochs"):
        fit(np.zeros((5, 3)), np.zeros((5, 2)), epochs=0)
