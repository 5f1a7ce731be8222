"""The one disk cache (eelenv.cache) and the five artefacts that go through it: a file
of another definition copied to the right name, an edited file, a read-only folder."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from eelenv.cache import cache_file, cached, code_fingerprint, key_of, read_cached, write_cached


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EELENV_CACHE", str(tmp_path))
    return tmp_path


def _builder(value):
    calls = []

    def build():
        calls.append(1)
        return value
    return build, calls


ENC = {"encode": lambda v: {"x": v}, "decode": lambda z: np.array(z["x"])}


def test_the_suite_runs_on_its_own_temporary_cache():
    """tests/conftest.py points ``EELENV_CACHE`` at a fresh temporary folder for the run
    (unless ``EELENV_TEST_CACHE`` names one): not the user's ``~/.cache/eelenv``."""
    import tempfile
    from pathlib import Path

    from eelenv.cache import cache_dir

    here = cache_dir().resolve()
    assert here != (Path.home() / ".cache" / "eelenv").resolve()
    if not os.environ.get("EELENV_TEST_CACHE"):
        assert here.parent == Path(tempfile.gettempdir()).resolve()
        assert here.name.startswith("eelenv-test-cache-")


def test_key_of_is_the_hash_every_artefact_was_keyed_with():
    """The shipped files' keys were made with sha256(json, sorted keys)[:24]: the one
    formula keeps them (the shipped default base is found under Scene().base_key())."""
    import hashlib

    payload = {"b": 1, "a": [1.5, "x"]}
    want = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]
    assert key_of(payload) == want and key_of({"a": [1.5, "x"], "b": 1}) == want
    assert key_of({"a": 1}) != key_of({"a": 2})


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_cached_builds_once_then_reads_its_file(cache, suffix):
    enc = ENC if suffix == ".npz" else {"encode": lambda v: {"x": v.tolist()},
                                        "decode": lambda b: np.array(b["x"])}
    build, calls = _builder(np.arange(3.0))
    a = cached("thing", key_of({"n": 3}), build, suffix=suffix, **enc)
    b = cached("thing", key_of({"n": 3}), build, suffix=suffix, **enc)
    assert calls == [1] and np.array_equal(a, b)
    assert [p.name for p in cache.iterdir()] == [f"thing-{key_of({'n': 3})}{suffix}"]


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_a_file_of_another_key_under_the_right_name_is_refused_and_rebuilt(cache, suffix):
    enc = ENC if suffix == ".npz" else {"encode": lambda v: {"x": v.tolist()},
                                        "decode": lambda b: np.array(b["x"])}
    key = key_of({"scene": "mine"})
    path = cache_file("thing", key, suffix)
    write_cached(path, key_of({"scene": "other"}), enc["encode"](np.full(3, 7.0)))
    with pytest.raises(ValueError, match="another key"):
        read_cached(path, key)
    build, calls = _builder(np.zeros(3))
    with pytest.warns(RuntimeWarning, match=f"cached thing not used.*{path.name}.*another key"):
        got = cached("thing", key, build, suffix=suffix, **enc)
    assert calls == [1] and np.array_equal(got, np.zeros(3))
    assert np.array_equal(read_cached(path, key, enc["decode"]), np.zeros(3))  # replaced


def test_an_edited_an_unhashed_or_an_undecodable_file_is_refused(cache):
    key = key_of({"k": 1})
    path = cache_file("thing", key)
    write_cached(path, key, {"x": np.arange(4.0)})
    data = bytearray(path.read_bytes())
    data[100] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=f"{path.name}.*corrupt"):
        read_cached(path, key)
    np.savez(path.with_suffix(".tmp.npz"), x=np.arange(4.0), key=np.array(key))
    os.replace(path.with_suffix(".tmp.npz"), path)  # plain np.savez: no hash
    with pytest.raises(ValueError, match="no content hash"):
        read_cached(path, key)
    write_cached(path, key, {"x": np.arange(4.0)})

    def shape_check(z):
        if z["x"].shape != (3,):
            raise ValueError(f"shape {z['x'].shape}")
        return z["x"]
    with pytest.raises(ValueError, match=f"{path.name}: shape \\(4,\\)"):
        read_cached(path, key, shape_check)
    doc = cache_file("thing", key, ".json")
    write_cached(doc, key, {"x": [1, 2]})
    body = json.loads(doc.read_text())
    body["body"]["x"] = [1, 3]
    doc.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="SHA-256 does not match"):
        read_cached(doc, key)


def test_read_only_cache_keep_and_use_cache(cache, monkeypatch):
    key = key_of({"k": 2})
    build, calls = _builder(np.ones(2))
    cached("thing", key, build, keep=lambda v: False, **ENC)  # a failure: not kept
    assert not cache_file("thing", key).exists()
    cached("thing", key, build, use_cache=False, **ENC)
    assert not cache_file("thing", key).exists() and len(calls) == 2
    (cache / "a-file").write_text("")
    monkeypatch.setenv("EELENV_CACHE", str(cache / "a-file" / "cache"))  # cannot be made
    got = cached("thing", key, build, **ENC)  # no error: just not reused
    assert np.array_equal(got, np.ones(2)) and len(calls) == 3
    with pytest.raises(OSError):
        write_cached(cache_file("thing", key), key, {"x": np.ones(2)})


def test_code_fingerprint_ignores_docstrings_and_comments_not_code(tmp_path):
    mod = tmp_path / "m.py"
    mod.write_text('"""Doc."""\n\ndef f(x):\n    """Doc."""\n    return x + 1  # one\n')
    a = code_fingerprint([tmp_path])
    mod.write_text('"""Other words."""\n\ndef f(x):\n    """More."""\n    return x + 1\n')
    assert code_fingerprint([tmp_path]) == a
    mod.write_text('"""Doc."""\n\ndef f(x):\n    """Doc."""\n    return x - 1\n')
    assert code_fingerprint([tmp_path]) != a


# -- the five artefacts ---------------------------------------------------------------
def test_base_posture_of_another_scene_copied_to_the_right_name_is_recomputed(cache):
    from eelenv.scene import Scene, base_posture

    mine, other = Scene(base="passive", drag=123.0), Scene(base="passive", drag=40.0)
    want = base_posture(mine)
    foreign = base_posture(other)
    path = cache / f"base-{mine.base_key()}.npz"
    os.replace(cache / f"base-{other.base_key()}.npz", path)
    with pytest.warns(RuntimeWarning, match="another key"):
        got = base_posture(mine)
    assert np.array_equal(got.theta, want.theta) and not np.array_equal(got.theta,
                                                                        foreign.theta)


def test_propagator_of_another_scene_copied_to_the_right_name_is_rebuilt(cache):
    from eelenv.dynamics.task import build_task
    from eelenv.scene import Scene

    mine, other = Scene(dt=0.04), Scene(dt=0.03)
    want = build_task(mine).linear_step().E
    build_task(other)
    files = {p.name for p in cache.glob("linear-*.npz")}
    assert len(files) == 2
    # put the other scene's file under mine's name
    a, b = sorted(cache.glob("linear-*.npz"))
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    with pytest.warns(RuntimeWarning, match="another key"):
        got = build_task(mine).linear_step().E
    assert np.array_equal(got, want)


def test_switch_plan_of_another_scene_is_not_returned_for_this_one(cache, task_of,
                                                                   named_scene, monkeypatch):
    """A plan for another scene copied under this scene's name was returned as this
    scene's plan; it is now refused (its stored key) and solved again."""
    import eelenv.baselines.switch as S

    task = task_of(named_scene("switch"))
    n, k, steps = task.n, task.k, 10
    solved = []

    def fake_solve(task_, steps_, max_iter):  # the Ipopt solve, minutes: a stand-in
        solved.append(steps_)
        return S.TransitionPlan(X=np.full((steps_ + 1, n), 0.25), A=np.zeros((steps_, k)),
                                cost=np.zeros(steps_), success=True, status="fake",
                                iterations=1, seconds=1.0, d=0.0)

    monkeypatch.setattr(S, "_solve_plan", fake_solve)
    first = S.transition_plan(task, steps)
    assert solved == [steps] and first.seconds == 1.0
    assert S.transition_plan(task, steps).seconds == 0.0 and solved == [steps]  # read
    (path,) = cache.glob("switch-plan-*.npz")
    other = task_of(named_scene("switch", flow_amplitude=0.011))
    monkeypatch.setenv("EELENV_CACHE", str(cache / "other"))
    S.transition_plan(other, steps)
    (foreign,) = (cache / "other").glob("switch-plan-*.npz")
    assert foreign.name != path.name
    os.replace(foreign, path)
    monkeypatch.setenv("EELENV_CACHE", str(cache))
    with pytest.warns(RuntimeWarning, match="cached switch plan not used.*another key"):
        again = S.transition_plan(task, steps)
    assert again.seconds == 1.0 and len(solved) == 3


def test_expert_static_table_of_another_scene_is_not_used(cache, task_of, named_scene,
                                                          monkeypatch):
    from eelenv.baselines import controllers as C

    task = task_of(named_scene("default"))
    tables = []

    def fake_table(self, d_grid):  # the optimal-control solves: a stand-in
        tables.append(len(tables) + 1.0)
        return np.full((len(d_grid), self.k), tables[-1]), np.ones(len(d_grid), bool), ""

    monkeypatch.setattr(C.QuasiStaticExpert, "_solve_table", fake_table)
    a = C.QuasiStaticExpert(task)
    assert C.QuasiStaticExpert(task).table[0, 0] == a.table[0, 0] == 1.0 and tables == [1.0]
    (path,) = cache.glob("expert-static-*.npz")
    z = dict(np.load(path))
    write_cached(path, key_of({"another": "scene"}), {**z, "table": np.full_like(z["table"], 9)})
    with pytest.warns(RuntimeWarning, match="quasi-static expert table not used.*another key"):
        b = C.QuasiStaticExpert(task)
    assert b.table[0, 0] == 2.0


def test_references_of_another_key_are_not_used(cache, named_scene, monkeypatch):
    import eelenv.cache as cache_mod
    from eelenv.baselines import references as R

    monkeypatch.setattr(R, "_MEMO", {})
    scene = named_scene("weak", horizon=20)

    def failing(scene_, seeds_):  # the expert's runs: a stand-in that fails
        raise RuntimeError("stand-in")

    monkeypatch.setattr(R, "_compute", failing)
    asked, orig = [], cache_mod.cache_file

    def spy(kind, key, suffix=".npz"):
        asked.append(orig(kind, key, suffix))
        return asked[-1]

    monkeypatch.setattr(cache_mod, "cache_file", spy)
    assert "stand-in" in R.reference_scores(scene, [1, 2], use_shipped=False)
    (path,) = asked
    assert path.name.startswith("references-") and not path.exists()  # failures not kept
    # a valid references body of another key, under the name this key looks for
    write_cached(path, "somebody-else", {"seeds": [1, 2], "passive": {}, "expert": {},
                                         "tuned": {}, "notes": {}})
    with pytest.warns(RuntimeWarning, match="another key"):
        got = R.reference_scores(scene, [1, 2], use_shipped=False)
    assert "stand-in" in got  # computed again (and failed), not read from the foreign file


def test_the_switch_plan_ships_and_is_the_one_the_references_were_computed_with(
        cache, task_of, named_scene, monkeypatch):
    """The plan ships (a plan cached by another state of the planner under the same
    key was once read instead): with an empty cache and no solver it is read, under
    this problem's key, and its mean cost is the one the shipped references' expert
    recorded (the references' expert tracked this plan; the cost is recomputed from the
    plan's arrays, so it agrees to this CPU's rounding, 4e-16 on a second CPU)."""
    import json

    import eelenv.baselines.switch as S
    from eelenv.baselines.references import SHIPPED_DIR

    def no_solve(*args):
        raise AssertionError("the shipped plan was not read")

    monkeypatch.setattr(S, "_solve_plan", no_solve)
    plan = S.transition_plan(task_of(named_scene("switch")))
    assert plan.success and plan.seconds == 0.0 and not list(cache.iterdir())
    body = json.loads((SHIPPED_DIR / "references_switch.json").read_text())["body"]
    assert float(plan.cost.mean()) == pytest.approx(body["expert"]["report"]["plan_cost"],
                                                    rel=1e-12, abs=0)
