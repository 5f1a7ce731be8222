"""The references of every score (passive 0, the task's expert 1): one definition, shipped
for the held-out seeds of every rung, kept on disk otherwise, checked when read."""

from __future__ import annotations

import json
import math

import pytest

pytest.importorskip("gymnasium")

from eelenv.baselines import references as R  # noqa: E402
from eelenv.baselines.compare import compare  # noqa: E402
from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate  # noqa: E402
from eelenv.cache import body_digest  # noqa: E402
from eelenv.tasks import LADDER, scene_of  # noqa: E402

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
    R.clear_memo()

    def no_evaluation(*a, **k):
        raise AssertionError("evaluated although the references were on disk")

    with monkeypatch.context() as m:
        m.setattr(R, "_compute", no_evaluation)
        again = R.reference_scores(scene, SEEDS)
    assert again["expert"].cost_rate == first["expert"].cost_rate
    assert again["expert"].episode_costs == first["expert"].episode_costs
    assert again["tuned"]["lqr_shape_weight"] == first["tuned"]["lqr_shape_weight"]

    doc = json.loads(path.read_text())
    doc["body"]["expert"]["return"][0] = 0.0  # an edited episode: the hash no longer matches
    path.write_text(json.dumps(doc))
    R.clear_memo()
    with pytest.warns(RuntimeWarning, match="SHA-256"):
        fixed = R.reference_scores(scene, SEEDS)
    assert fixed["expert"].cost_rate == first["expert"].cost_rate


def test_the_key_depends_on_the_seeds_the_scene_and_the_code(scene, monkeypatch):
    k = R.cache_key(scene, SEEDS)
    assert R.cache_key(scene, SEEDS[:2]) != k
    assert R.cache_key(scene.replace(actuator_scale=5.0), SEEDS) != k
    monkeypatch.setattr(R, "_code_fingerprint", lambda: "edited")
    assert R.cache_key(scene, SEEDS) != k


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


# -- the shipped references ------------------------------------------------------------
@pytest.fixture
def no_compute(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("computed although the references ship")

    monkeypatch.setattr(R, "_compute", refuse)


@pytest.mark.parametrize("rung", [r.id for r in LADDER])
def test_every_rung_ships_its_references_for_the_held_out_seeds(rung, cache, no_compute):
    """Scores on the held-out seeds need no expert run: every rung's passive and expert
    episodes ship, keyed by the task's definition, with their provenance."""
    from eelenv.tasks import rung_of

    sc = scene_of(rung_of(rung).scene)
    refs = R.reference_scores(sc, DEFAULT_SEEDS)
    assert refs["source"].startswith("shipped")
    assert refs["passive"].episodes == refs["expert"].episodes == 32
    assert refs["expert"].cost_rate < refs["passive"].cost_rate
    assert refs["provenance"]["commit"] and refs["provenance"]["numpy"]
    # a subset of the seeds is the same episodes
    sub = R.reference_scores(sc, DEFAULT_SEEDS[5:9])
    assert sub["expert"].episode_costs == refs["expert"].episode_costs[5:9]
    assert sub["expert"].episode_held == refs["expert"].episode_held[5:9]


def test_the_shipped_episodes_are_what_the_expert_does_here(cache):
    """Recomputed on two held-out seeds of Weak (bounds binding, the expert's plan
    active), the passive and expert episodes equal the shipped ones to rounding."""
    sc = scene_of("weak")
    seeds = DEFAULT_SEEDS[:2]
    shipped = R.shipped_references(sc, seeds)
    now = R.reference_scores(sc, seeds, use_shipped=False, use_cache=False)
    for who in ("passive", "expert"):
        d = R.drift(now[who], shipped[who], seeds)
        assert d["flipped"] == [] and d["max_cost_rate_difference"] < 1e-9, (who, d)


def test_a_shipped_file_for_another_task_is_refused(cache, tmp_path, monkeypatch):
    """A file copied to another preset's name (or edited) is refused, naming it; the
    references are then computed, visibly."""
    src = R.shipped_path("weak")
    monkeypatch.setattr(R, "SHIPPED_DIR", tmp_path / "shipped")
    (tmp_path / "shipped").mkdir()
    R.shipped_path("default").write_bytes(src.read_bytes())
    default = scene_of("default", horizon=400)
    with pytest.raises(ValueError, match=r"references_default\.json.*another scene"):
        R.shipped_references(default, SEEDS)
    edited = src.read_bytes().replace(b'"return": [', b'"return": [0.5, ', 1)
    R.shipped_path("weak").write_bytes(edited)
    with pytest.raises(ValueError, match=r"references_weak\.json.*SHA-256"):
        R.shipped_references(scene_of("weak"), SEEDS)
    with pytest.warns(RuntimeWarning, match="shipped references not used"):
        got = R.reference_scores(scene_of("weak", horizon=400), SEEDS[:1])
    assert got["source"] == "computed"


def test_scores_use_the_shipped_references_and_compare_reports_their_drift(cache, tmp_path,
                                                                          monkeypatch):
    """A score depends on the scored controller's episodes only: with the shipped expert
    episode of one seed marked lost at a higher cost (a machine where it flipped), every
    score moves by the same shipped numbers, and compare names the flipped episode
    instead of letting its own expert row renormalise the table."""
    src = R.shipped_path("weak")
    doc = json.loads(src.read_text())
    body = doc["body"]
    i = body["expert"]["failed"].index(False)  # an episode the shipped expert holds
    seeds = tuple(body["seeds"][max(i - 1, 0):max(i - 1, 0) + 3])
    assert seeds[1 if i else 0] == body["seeds"][i]
    body["expert"]["failed"][i] = True
    body["expert"]["return"][i] = body["expert"]["return"][i] / 2
    monkeypatch.setattr(R, "SHIPPED_DIR", tmp_path)
    R.shipped_path("weak").write_text(json.dumps({"body": body, "sha256": body_digest(body)}))
    rep = compare(["weak"], seeds=seeds, out=None, progress=False, workers=1,
                  include_shipped=False, rerun_expert=True)
    block = rep["scenes"]["weak"]
    refs = block["references"]
    assert refs["source"].startswith("shipped")
    assert refs["drift"]["expert"]["flipped"] == [{"seed": body["seeds"][i],
                                                   "shipped": "lost", "now": "held"}]
    assert refs["drift"]["passive"]["episodes_moved"] == []
    shipped = R.shipped_references(scene_of("weak"), seeds)
    cp, ce = shipped["passive"].cost_rate, shipped["expert"].cost_rate
    for row in block["scores"].values():
        if row["status"] == "ok":
            assert row["score"] == pytest.approx((cp - row["cost_rate"]) / (cp - ce),
                                                 rel=1e-12)
    assert block["scores"]["expert"]["score"] > 1  # this run's expert beats the shipped one


@pytest.fixture
def ran(monkeypatch):
    """The controller classes whose episodes ran (compare's jobs, in this process)."""
    from eelenv.baselines import rollout

    got = []
    real = rollout.episode_metrics

    def spy(policy, scene, seeds, **kw):
        got.append(type(policy))
        return real(policy, scene, seeds, **kw)

    monkeypatch.setattr(rollout, "episode_metrics", spy)
    return got


def test_compare_takes_the_experts_shipped_episodes_unless_asked_to_rerun_them(cache, ran):
    """Where its references ship, compare's expert row is the shipped episodes of its
    seeds, in their order, joined to this run's kick test: its episodes are not run
    (on the nonlinear rungs they are most of the ladder's time), the row and the report
    say so, and a run that runs them (``rerun_expert``, which also reports their drift)
    gives the same row, to the rounding of another CPU."""
    from eelenv.baselines.hedge import Hedge

    seeds = (DEFAULT_SEEDS[7], DEFAULT_SEEDS[2], DEFAULT_SEEDS[30])  # not the file's order
    kw = dict(seeds=seeds, out=None, progress=False, workers=1, include_shipped=False)
    fast = compare(["weak"], **kw)["scenes"]["weak"]
    assert Hedge not in ran and ran  # the other rows ran
    ran.clear()
    full = compare(["weak"], rerun_expert=True, **kw)["scenes"]["weak"]
    assert Hedge in ran
    assert fast["references"]["expert_episodes"] == "shipped"
    assert full["references"]["expert_episodes"] == "this run"
    assert set(fast["references"]["drift"]) == {"passive"}
    assert set(full["references"]["drift"]) == {"passive", "expert"}
    shipped = R.shipped_references(scene_of("weak"), seeds)["expert"]
    a, b = fast["scores"]["expert"], full["scores"]["expert"]
    assert "episodes shipped (references_weak.json" in a["note"]
    assert a["status"] == b["status"] == "ok"
    assert a["episode_costs"] == shipped.episode_costs  # exactly: they are the file's
    assert a["episode_held"] == shipped.episode_held == b["episode_held"]
    assert a["score"] == 1.0 and a["cost_rate"] == shipped.cost_rate
    for key in ("cost_rate", "cost_actuation", "head_angle_error", "ceiling_fraction"):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key
    assert a["episode_costs"] == pytest.approx(b["episode_costs"], rel=1e-9)
    # the kick test, the growth rate and the trace ran here both times
    assert (a["recovery_time"], a["recovered"], a["growth_rate"]) == (
        b["recovery_time"], b["recovered"], b["growth_rate"])
    assert fast["traces"]["expert"] == full["traces"]["expert"]
    assert a["extra"]["shipped_report"]["counters"]  # the shipped run's solver counts
    for label in fast["scores"]:  # the other rows do not depend on where it came from
        x, y = fast["scores"][label]["score"], full["scores"][label]["score"]
        assert x == y or (math.isnan(x) and math.isnan(y)), label
    # a scene that is not a preset has no shipped episodes: its expert runs
    ran.clear()
    assert compare(["weak"], horizon=60, **kw)["scenes"]["weak"]["references"][
        "expert_episodes"] == "this run"
    assert Hedge in ran


def test_the_shipped_expert_runs_in_a_worker_process_and_joins_in_seed_order(cache):
    """On two worker processes (the expert's one job without episodes on the pool), the
    rows are those of one process, the expert's the file's episodes in the seeds'
    order."""
    seeds = (DEFAULT_SEEDS[9], DEFAULT_SEEDS[0], DEFAULT_SEEDS[5], DEFAULT_SEEDS[1])
    kw = dict(seeds=seeds, out=None, progress=False, include_shipped=False)
    one = compare(["weak"], workers=1, **kw)["scenes"]["weak"]["scores"]
    two = compare(["weak"], workers=2, **kw)["scenes"]["weak"]["scores"]
    assert two["expert"]["episode_costs"] == one["expert"]["episode_costs"] == \
        R.shipped_references(scene_of("weak"), seeds)["expert"].episode_costs
    assert two["expert"]["recovery_time"] == one["expert"]["recovery_time"]
    for label in one:
        assert one[label]["status"] == two[label]["status"], label
        if one[label]["status"] == "ok":
            assert two[label]["score"] == pytest.approx(one[label]["score"], rel=1e-9), label


def _shipped_weak_edited(tmp_path, monkeypatch, edit):
    """The shipped Weak references with ``edit(body)`` applied, digest renewed, as the
    only shipped file."""
    doc = json.loads(R.shipped_path("weak").read_text())
    body = doc["body"]
    edit(body)
    monkeypatch.setattr(R, "SHIPPED_DIR", tmp_path)
    R.shipped_path("weak").write_text(json.dumps({"body": body, "sha256": body_digest(body)}))


def test_an_expert_tuned_otherwise_or_a_damaged_file_runs_the_expert(cache, ran, tmp_path,
                                                                     monkeypatch):
    """The shipped episodes are the expert's row only for an expert built as the shipped
    one was: a file whose expert had another shape weight (as ``--quick``'s shorter
    tuning may pick), or a file that cannot be used, and the expert runs."""
    from eelenv.baselines.hedge import Hedge

    kw = dict(seeds=SEEDS, out=None, progress=False, workers=1, include_shipped=False)

    def other_weight(body):
        body["tuned"]["lqr_shape_weight"] = 2 * body["tuned"]["lqr_shape_weight"] + 1.0

    _shipped_weak_edited(tmp_path, monkeypatch, other_weight)
    got = compare(["weak"], **kw)["scenes"]["weak"]
    assert Hedge in ran and got["references"]["expert_episodes"] == "this run"
    assert "expert" in got["references"]["drift"]
    ran.clear()
    R.shipped_path("weak").write_text("{not json")
    with pytest.warns(RuntimeWarning, match="shipped references not used"):
        got = compare(["weak"], **kw)["scenes"]["weak"]
    assert Hedge in ran and got["references"]["expert_episodes"] == "this run"
    assert got["scores"]["expert"]["status"] == "ok"


def test_the_rerun_expert_flag_reaches_compare(monkeypatch, tmp_path):
    import importlib

    compare_module = importlib.import_module("eelenv.baselines.compare")
    seen = {}

    def fake(scenes, **kw):
        seen.update(kw)
        raise SystemExit(0)

    monkeypatch.setattr(compare_module, "compare", fake)
    for argv, want in (([], False), (["--rerun-expert"], True)):
        with pytest.raises(SystemExit):
            compare_module.main(["--scenes", "weak", "--out", str(tmp_path), *argv])
        assert seen["rerun_expert"] is want


def test_the_ceiling_fraction_is_against_the_shipped_ceilings(cache):
    """ceiling_fraction = (c_passive − c)/(c_passive − c_ceiling) with the shipped
    certified ceilings; no controller exceeds 1 (the ceiling is a bound)."""
    from eelenv.baselines.ceiling import load_ceilings
    from eelenv.baselines.controllers import LQR
    from eelenv.dynamics.task import build_task

    sc = scene_of("weak")
    seeds = DEFAULT_SEEDS[:4]
    s = evaluate(LQR(build_task(sc), shape_weight=3000.0), sc, seeds=seeds, kicks=0)
    refs = R.reference_scores(sc, seeds)
    ceil = [load_ceilings(sc, seeds)[x]["cost_rate"] for x in seeds]
    cp = refs["passive"].cost_rate
    assert s.ceiling_fraction == pytest.approx((cp - s.cost_rate) / (cp - sum(ceil) / 4),
                                               rel=1e-12)
    assert 0 < s.ceiling_fraction < 1 and s.ceiling_fraction_ci[1] <= 1
    # a nonlinear scene without a shipped ceiling file: NaN and why, not a silent
    # minutes-long computation (eelenv.baselines.ceiling computes it on request)
    gusts = evaluate(lambda obs: 0 * obs[..., :4], scene_of("gusts", horizon=5),
                     seeds=seeds[:2], kicks=0)
    assert math.isnan(gusts.ceiling_fraction) and "shipped" in gusts.extra["ceiling"]
    from eelenv.baselines.ceiling import ceiling_costs

    costs, why = ceiling_costs(scene_of("default-v0"), seeds)  # the "cost" reward
    assert costs is None and "reward='cost'" in why


def test_every_published_task_names_its_expert_and_the_name_decides(monkeypatch):
    """Each rung and superseded id names its expert (Rung.expert); expert_kind follows
    the name, and only a scene that is no published preset gets the rule of its kind."""
    from eelenv.tasks import EXPERT_KINDS, SUPERSEDED, Rung, named_expert

    assert set(R.EXPERT_VERSIONS) == set(EXPERT_KINDS)
    for task in LADDER + SUPERSEDED:
        sc = scene_of(task.scene)
        assert named_expert(sc) == task.expert == R.expert_kind(sc), task.id
    assert {r.scene: r.expert for r in LADDER if r.expert != "hedge"} == {
        "gusts": "nmpc", "gusts-v1": "nmpc", "switch": "switch", "reach": "nmpc"}
    # overridden fields make a scene no rung's: the rule of its kind of task
    for sc, kind in ((scene_of("switch", flow_amplitude=0.06), "switch"),
                     (scene_of("default", dynamics="nonlinear"), "nmpc"),
                     (scene_of("gusts", dynamics="linear"), "hedge"),
                     (scene_of("reach", dynamics="linear"), "nmpc")):
        assert named_expert(sc) is None and R.expert_kind(sc) == kind
    # the name decides, not the fields: a rung that named another expert would get it
    monkeypatch.setattr(R, "named_expert", lambda scene: "hedge")
    assert R.expert_kind(scene_of("switch")) == "hedge"
    with pytest.raises(ValueError, match="expert of GardenEelX-v0 must be one of"):
        Rung("GardenEelX-v0", "default", "x", False, "lqr")
