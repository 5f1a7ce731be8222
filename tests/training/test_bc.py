"""Behaviour cloning: a linear BC fitted to the proprioceptive law's rollouts recovers
the law (a linear map of the observation), the saved policy is plain arrays, and a
rung's BC score is the one the ladder comparison gives the same policy."""

import numpy as np
import pytest

pytest.importorskip("torch")
minari = pytest.importorskip("minari")

from eelenv.training import datasets  # noqa: E402
from eelenv.training.bc import BCPolicy, fit, training_pairs  # noqa: E402


def test_linear_bc_recovers_the_proprioceptive_law(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    tuned = datasets.rung_parameters("forward")
    ds = datasets.make_dataset("forward", "proprioceptive", episodes=3, first_seed=5,
                               tuned=tuned, progress=False, say=lambda *a, **k: None)
    X, Y = training_pairs(ds)
    from eelenv.baselines.compare import build_controller
    from eelenv.tasks import scene_of

    law = build_controller(scene_of("forward"), "proprioceptive", tuned)  # the recorded one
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


def test_a_rungs_bc_score_is_the_ladder_comparisons(tmp_path, monkeypatch):
    """score_rung's score of the clone equals the score ``compare`` gives the same policy
    file on the same seeds (its passive and expert rows, its normalisation), and the
    record's fields obey score = (c_passive − c)/(c_passive − c_expert)."""
    from eelenv.baselines.compare import compare
    from eelenv.training.bc import score_rung, table

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    datasets.make_dataset("GardenEelForward-v0", "expert", episodes=3, first_seed=7,
                          progress=False, say=lambda *a, **k: None)
    seeds = tuple(range(1_000_000, 1_000_004))
    rec = score_rung("GardenEelForward-v0", tmp_path / "bc", hidden=(16,), epochs=30,
                     seeds=seeds, progress=False)
    assert rec["dataset_episodes"] == 3 and rec["dataset_steps"] == 1200
    cp, ce, c = rec["passive_cost_rate"], rec["expert_cost_rate"], rec["cost_rate"]
    assert rec["score"] == pytest.approx((cp - c) / (cp - ce), rel=1e-12)
    assert rec["score_ci"][0] <= rec["score"] <= rec["score_ci"][1]
    pol = BCPolicy.load(tmp_path / "bc" / "forward" / "bc.npz", name="bc")
    rep = compare(["forward"], seeds=seeds, workers=1, out=None, progress=False,
                  include_shipped=False, policies=[("bc", pol)])
    rows = rep["scenes"]["forward"]["scores"]
    # both score against the shipped references; compare's own passive row is
    # recomputed here, equal to them to the bit on the CPU that wrote them and to its
    # rounding elsewhere (docs/ladder.md), and its expert row is the shipped episodes
    shipped = rep["scenes"]["forward"]["references"]["drift"]
    assert shipped["passive"]["cost_rate"]["shipped"] == cp
    assert rows["passive"]["cost_rate"] == pytest.approx(cp, rel=1e-9)
    assert rows["expert"]["cost_rate"] == ce
    assert rows["bc"]["cost_rate"] == c
    assert rows["bc"]["score"] == pytest.approx(rec["score"], rel=1e-12)
    assert list(rows["bc"]["score_ci"]) == pytest.approx(rec["score_ci"], rel=1e-12)
    # a second fit reads the references back (the leaderboard's, kept on disk): nothing
    # of the passive body or the expert is evaluated again
    from eelenv.baselines import references as R

    monkeypatch.setattr(R, "_MEMO", {})

    def no_evaluation(*a, **k):
        raise AssertionError("the references were evaluated again")

    monkeypatch.setattr(R, "_compute", no_evaluation)
    again = score_rung("GardenEelForward-v0", tmp_path / "bc", hidden=(16,), epochs=30,
                       seeds=seeds, progress=False)
    assert again["expert_cost_rate"] == ce and again["score"] == rec["score"]
    assert "`GardenEelForward-v0`" in table([rec])


def test_a_windowed_clone_sees_what_it_was_fitted_on(tmp_path, monkeypatch):
    """With history k the fitted inputs (training_pairs) are the windows predict builds step by
    step: newest first, the first observation repeated before the start, reset per copy
    at episode_start; saved and loaded with its window length."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    ds = datasets.make_dataset("sparse", "expert", episodes=2, first_seed=3,
                               progress=False, say=lambda *a, **k: None)
    k = 3
    X, Y = training_pairs(ds, history=k)
    X1, _ = training_pairs(ds)
    d = X1.shape[1]
    assert X.shape == (len(Y), k * d)
    np.testing.assert_array_equal(X[:, :d], X1)  # the newest entry is the observation
    ep = next(iter(ds.iterate_episodes([0])))
    o = np.asarray(ep.observations, dtype=np.float64)
    np.testing.assert_array_equal(X[0], np.tile(o[0], k))  # o_0 repeated at the start
    np.testing.assert_array_equal(X[5], np.concatenate([o[5], o[4], o[3]]))
    rng = np.random.default_rng(0)
    pol = BCPolicy(np.zeros(k * d), np.ones(k * d), [rng.normal(size=(k * d, 4)) * 0.1],
                   [np.zeros(4)], history=k)
    # two copies: copy 0 runs episode 0 from its start; copy 1 restarts at step 4
    state, got, got1 = None, [], []
    for t in range(8):
        obs = np.stack([o[t], o[t]])
        a, state = pol.predict(obs, state, episode_start=np.array([t == 0, t in (0, 4)]))
        got.append(a[0])
        got1.append(a[1])
    want = pol.act(X[:8]).astype(np.float32)
    np.testing.assert_array_equal(np.array(got), want)
    restarted = np.stack([np.tile(o[4], k), np.concatenate([o[5], o[4], o[4]])])
    np.testing.assert_array_equal(np.array(got1[4:6]), pol.act(restarted).astype(np.float32))
    pol.save(tmp_path / "h.npz")
    back = BCPolicy.load(tmp_path / "h.npz")
    assert back.history == k
    with pytest.raises(ValueError, match="history"):
        BCPolicy(np.zeros(d), np.ones(d), [np.zeros((d, 4))], [np.zeros(4)], history=0)


def test_bc_reads_its_dataset_through_the_checked_loader(tmp_path, capsys, code_spec,
                                                         craft_dataset, tiny_dataset):
    """issue 25.1: ``python -m eelenv.training.bc --task default`` on a dataset whose
    metadata names another entry point (and no observation space) runs nothing: the
    rung fails, naming the file and the entry."""
    from eelenv.training.bc import main
    root, marker = tmp_path / "root", tmp_path / "pwned"
    meta = tiny_dataset(root, "default")
    craft_dataset(meta, drop=("observation_space",), **code_spec(marker))
    code = main(["--task", "default", "--root", str(root), "--out", str(tmp_path / "bc"),
                 "--no-progress"])
    assert code == 1 and not marker.exists()
    out = capsys.readouterr().out
    assert f"FAILED GardenEel-v1: ValueError: {meta}: env_spec: entry point " \
           "'subprocess:getoutput'" in out


def _bc_file(tmp_path, **edit):
    """A saved two-layer BC policy whose arrays are edited by ``edit`` (None deletes an
    entry) and written back with a recomputed hash: content a hash cannot vouch for."""
    from eelenv.io import atomic_write_npz, read_npz

    rng = np.random.default_rng(0)
    pol = BCPolicy(rng.normal(size=6), rng.uniform(0.5, 2.0, 6),
                   [rng.normal(size=(6, 4)), rng.normal(size=(4, 2))],
                   [rng.normal(size=4), rng.normal(size=2)], history=2)
    path = pol.save(tmp_path / "bc.npz")
    arrays = dict(read_npz(path))
    for k, v in edit.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = np.asarray(v)
    atomic_write_npz(path, arrays)
    return path


def test_a_good_bc_file_reads_back(tmp_path):
    pol = BCPolicy.load(_bc_file(tmp_path))
    assert pol.history == 2 and len(pol.weights) == 2
    assert np.isfinite(pol.predict(np.zeros(3))[0]).all()


@pytest.mark.parametrize("entry, value", [
    ("std", np.zeros(6)), ("std", np.full(6, np.nan)), ("std", -np.ones(6)),
    ("mean", np.full(6, np.inf)), ("mean", np.zeros(5)), ("std", np.ones(7)),
    ("w0", np.full((6, 4), np.nan)), ("b1", np.array([0.0, np.nan])),
    ("w1", np.zeros((5, 2))), ("b0", np.zeros(3)), ("w0", np.zeros(6)),
    ("layers", 3), ("layers", 1), ("layers", 0), ("layers", 1.5), ("layers", "x"),
    ("layers", None), ("history", 0), ("history", 4), ("history", "x"),
    ("w0", np.array(["a"] * 24).reshape(6, 4)),
])
def test_bc_file_content_is_checked_naming_the_entry(tmp_path, entry, value):
    path = _bc_file(tmp_path, **{entry: value})
    with pytest.raises(ValueError, match=rf"{path}: {entry}"):
        BCPolicy.load(path)


def test_bc_policy_refuses_arrays_that_do_not_chain():
    with pytest.raises(ValueError, match="std"):
        BCPolicy(np.zeros(3), np.zeros(3), [np.ones((3, 2))], [np.zeros(2)])
    with pytest.raises(ValueError, match="weights"):
        BCPolicy(np.zeros(3), np.ones(3), [np.ones((3, 2)), np.ones((3, 1))],
                 [np.zeros(2), np.zeros(1)])
