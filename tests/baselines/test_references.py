"""The references of every score (passive 0, the task's expert 1): one definition, kept
on disk, checked when read."""

from __future__ import annotations

import json
import math

import pytest

pytest.importorskip("gymnasium")

from eelenv.baselines import references as R  # noqa: E402
from eelenv.baselines.compare import compare  # noqa: E402
from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate  # noqa: E402

from eelenv.tasks import scene_of  # noqa: E402

SEEDS = DEFAULT_SEEDS[:3]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EELENV_CACHE", str(tmp_path))
    monkeypatch.setattr(R, "_MEMO", {})
    return tmp_path


@pytest.fixture(scope="module")
def scene():
    return scene_of("weak", horizon=60)  # bounds bind: the expert is not the LQR


def test_the_references_are_the_comparisons_passive_and_expert_rows(cache, scene):
    """The expert that scores a policy is the comparison's expert, with its tuning:
    the same costs on the same seeds as the leaderboard's rows."""
    refs = R.reference_scores(scene, SEEDS)
    rep = compare(["weak"], seeds=SEEDS, out=None, progress=False, workers=1, horizon=60,
                  include_shipped=False)
    rows = rep["scenes"]["weak"]["scores"]
    for name in ("passive", "expert"):
        assert refs[name].cost_rate == pytest.approx(rows[name]["cost_rate"], rel=1e-12)
    assert refs["tuned"]["lqr_shape_weight"] == rep["scenes"]["weak"]["tuned"][
        "lqr_shape_weight"]
    # evaluate() normalises on them: the LQR's score is the leaderboard's.
    lqr = rows["lqr"]
    assert math.isfinite(lqr["score"]) and lqr["score"] != 1.0
    from eelenv.baselines.controllers import LQR

    from eelenv.dynamics.task import build_task

    s = evaluate(LQR(build_task(scene), shape_weight=refs["tuned"]["lqr_shape_weight"]),
                 scene, seeds=SEEDS, kicks=0)
    assert s.score == pytest.approx(lqr["score"], rel=1e-12)


def test_the_cache_is_read_back_and_a_damaged_file_is_recomputed(cache, scene, monkeypatch):
    first = R.reference_scores(scene, SEEDS)
    (path,) = cache.glob("references-*.json")
    R._MEMO.clear()

    def no_evaluation(*a, **k):
        raise AssertionError("evaluated although the references were on disk")

    with monkeypatch.context() as m:
        m.setattr(R, "evaluate", no_evaluation)
        again = R.reference_scores(scene, SEEDS)
    assert again["expert"].cost_rate == first["expert"].cost_rate
    assert again["expert"].episode_costs == first["expert"].episode_costs
    assert again["tuned"]["lqr_shape_weight"] == first["tuned"]["lqr_shape_weight"]

    doc = json.loads(path.read_text())
    doc["body"]["expert"]["cost_rate"] = 0.0  # an edited cost: the hash no longer matches
    path.write_text(json.dumps(doc))
    R._MEMO.clear()
    with pytest.warns(RuntimeWarning, match="SHA-256"):
        fixed = R.reference_scores(scene, SEEDS)
    assert fixed["expert"].cost_rate == first["expert"].cost_rate


def test_the_key_depends_on_the_seeds_the_scene_and_the_code(scene, monkeypatch):
    k = R._key(scene, SEEDS)
    assert R._key(scene, SEEDS[:2]) != k
    assert R._key(scene.replace(actuator_scale=5.0), SEEDS) != k
    monkeypatch.setattr(R, "_code_fingerprint", lambda: "edited")
    assert R._key(scene, SEEDS) != k


def test_an_expert_that_fails_is_a_reason_not_a_cost(cache, scene, monkeypatch):
    def broken(task, w):
        raise RuntimeError("no solver")

    monkeypatch.setattr(R, "expert_controller", broken)
    why = R.reference_scores(scene, SEEDS)
    assert isinstance(why, str) and "no solver" in why
    assert not list(cache.glob("references-*.json"))  # failures are not cached
    s = evaluate(lambda obs: 0 * obs[..., :4], scene, seeds=SEEDS, kicks=0)
    assert math.isnan(s.score) and "no solver" in s.note
    with pytest.raises(ValueError, match="seeds"):
        R.reference_scores(scene, ())
