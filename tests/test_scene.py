"""Scene: validation, base postures (shipped, cached, solved) and import hygiene."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import eelenv.scene as scene_mod
from eelenv.dynamics.linear_cache import DEFAULT_PROPAGATOR_FILE, propagator_key
from eelenv.scene import DEFAULT_BASE_FILE, BasePosture, Scene, base_posture

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_are_the_issue_scene():
    s = Scene()
    assert (s.drag, s.buoyancy, s.base, s.branch) == (300.0, 0.0, "optimal", "reclining")
    assert s.target_angle == math.pi and s.alpha == math.inf and s.eps == 0.01
    assert (s.curvature_bound, s.moment_bound, s.control_bound) == (28.0, math.inf, 600.0)
    assert s.flow_amplitude == 0.1 and s.dynamics == "linear"


def test_frozen_and_keyword_only():
    s = Scene()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.drag = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        Scene(300.0)  # type: ignore[misc]


@pytest.mark.parametrize("field,value", [
    ("drag", -1.0), ("drag", math.nan), ("drag", "a lot"), ("buoyancy", math.inf),
    ("base", "sleepy"), ("branch", "sideways"), ("alpha", -1.0), ("eps", -0.1),
    ("curvature_bound", 0.0), ("control_bound", math.nan), ("flow_amplitude", 0.9),
    ("flow_time", 0.0), ("init_modes", 0), ("actuators", 2.5), ("actuators", True),
    ("actuator_width", 0.0), ("sensors", 0), ("sense", "smell"), ("n", 4), ("n", 24.0),
    ("dt", 0.0), ("dt", -1e-3), ("horizon", 0), ("dynamics", "quantum"), ("substeps", 0),
    ("angle_weight", -1.0), ("max_deviation", 0.0), ("reward_clip", 0.0),
    ("init_amplitude", 0.6),
])
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Scene(**{field: value})


def test_replace_validates_and_rejects_unknown_fields():
    assert Scene().replace(drag=100.0).drag == 100.0
    with pytest.raises(ValueError, match="dt"):
        Scene().replace(dt=-1.0)
    with pytest.raises(ValueError, match="flux"):
        Scene().replace(flux=1.0)


def test_base_key_depends_on_base_fields_only():
    s = Scene()
    assert s.base_key() == Scene(dt=0.01, actuators=6, horizon=10).base_key()
    assert s.base_key() != Scene(drag=299.0).base_key()
    assert s.base_key() != Scene(branch="forward").base_key()
    # A passive base ignores the optimal-control bounds.
    p = Scene(base="passive")
    assert p.base_key() == Scene(base="passive", control_bound=5.0).base_key()


def test_key_fields_leave_out_a_later_field_only_at_its_neutral_value(monkeypatch):
    """A file keyed by a scene's fields (a ceiling, the references) keeps its key when a
    field is added at its neutral value (KEY_NEUTRAL), and changes with any other."""
    from eelenv.baselines.ceiling import ceiling_key
    from eelenv.baselines.references import shipped_key
    from eelenv.tasks import scene_of

    sc = scene_of("gusts")
    # only the fields added later (noisy sensing), at their neutral values, are left out
    assert sc.key_fields() == {k: v for k, v in dataclasses.asdict(sc).items()
                               if k not in scene_mod.KEY_NEUTRAL}
    assert set(scene_of("sparse-v1").key_fields()) == set(dataclasses.asdict(sc))
    keys = ceiling_key(sc), shipped_key(sc)
    # as if flow_time had been added later with neutral value gusts' own: left out
    monkeypatch.setitem(scene_mod.KEY_NEUTRAL, "flow_time", sc.flow_time)
    assert "flow_time" not in sc.key_fields()
    assert (ceiling_key(sc), shipped_key(sc)) != keys
    other = sc.replace(flow_time=2 * sc.flow_time)
    assert other.key_fields()["flow_time"] == 2 * sc.flow_time
    assert ceiling_key(other) != ceiling_key(sc)
    monkeypatch.delitem(scene_mod.KEY_NEUTRAL, "flow_time")
    assert (ceiling_key(sc), shipped_key(sc)) == keys


def test_the_cache_folder_follows_eelenv_cache_then_xdg(tmp_path, monkeypatch):
    from eelenv.scene import cache_dir

    monkeypatch.delenv("EELENV_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "eelenv"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # not absolute: ignored
    assert cache_dir() == Path.home() / ".cache" / "eelenv"
    monkeypatch.setenv("EELENV_CACHE", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"


def test_disk_cache_written_atomically_reused_and_corruption_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("EELENV_CACHE", str(tmp_path))
    s = Scene(base="passive", drag=123.0)
    b1 = base_posture(s)
    files = list(tmp_path.iterdir())
    assert [f.name for f in files] == [f"base-{s.base_key()}.npz"]  # no temporary left
    calls = []
    real = scene_mod.solve_base_posture

    def counting(scene):
        calls.append(scene)
        return real(scene)

    monkeypatch.setattr(scene_mod, "solve_base_posture", counting)
    b2 = base_posture(s)
    assert calls == [] and np.array_equal(b1.theta, b2.theta)
    files[0].write_bytes(b"not an npz at all")
    b3 = base_posture(s)
    assert len(calls) == 1 and np.allclose(b3.theta, b1.theta, rtol=0, atol=1e-12)
    assert BasePosture.load(files[0], s.base_key()).kind == "passive"
    with pytest.raises(ValueError, match="another scene"):
        BasePosture.load(files[0], "some-other-key")
    keyless = dataclasses.replace(b1, params={k: v for k, v in b1.params.items()
                                              if k != "key"})
    with pytest.raises(ValueError, match=r"params\['key'\]"):
        keyless.save(tmp_path / "keyless.npz")


def test_passive_and_proprioceptive_base_moments():
    """M₀ from (κ₀ + M₀)'' = F(θ₀) with a free tip: 0 for the passive filament and
    the constant −κ₀(1) for the forward-facing proprioceptive shape."""
    pas, _ = scene_mod.solve_base_posture(Scene(base="passive", drag=50.0))
    assert np.max(np.abs(pas.moment)) == 0.0
    pro, posture = scene_mod.solve_base_posture(Scene(base="proprioceptive", drag=40.0))
    assert np.allclose(pro.moment, -posture.kappa[-1], rtol=0, atol=1e-8)
    assert pro.theta[-1] == pytest.approx(math.pi, abs=1e-10)


def test_shipped_default_base_matches_a_fresh_solve():
    pytest.importorskip("casadi")
    shipped = BasePosture.load(DEFAULT_BASE_FILE, Scene().base_key())
    fresh, posture = scene_mod.solve_base_posture(Scene())
    assert posture.branch == shipped.branch == "reclining"
    assert np.allclose(shipped.theta, fresh.theta, rtol=0, atol=1e-6)
    assert np.allclose(shipped.moment, fresh.moment, rtol=0, atol=1e-4)
    assert shipped.params["cost"] == pytest.approx(posture.cost, rel=1e-6)


def test_every_published_base_ships_and_matches_a_fresh_solve():
    """Every published id's base posture is shipped (gym.make needs no casadi and no
    cache for any of them), is the one base_posture returns, and equals a fresh solve."""
    from eelenv.data.make_base_posture import other_bases
    from eelenv.scene import SHIPPED_BASES
    from eelenv.tasks import LADDER, SUPERSEDED, scene_of

    keys = {scene_of(r.scene).base_key() for r in (*LADDER, *SUPERSEDED)}
    others = other_bases()
    assert keys == {Scene().base_key(), *others} and others
    for key, sc in others.items():
        path = SHIPPED_BASES / f"base-{key}.npz"
        shipped = BasePosture.load(path, key)
        got = base_posture(sc)
        assert np.array_equal(got.theta, shipped.theta)  # the shipped file is used
        if importlib.util.find_spec("casadi") is None:
            continue
        fresh, posture = scene_mod.solve_base_posture(sc)
        assert posture.branch == shipped.branch
        assert np.allclose(shipped.theta, fresh.theta, rtol=0, atol=1e-6)
        assert shipped.params["cost"] == pytest.approx(posture.cost, rel=1e-6)


def test_shipped_default_propagator_matches_a_fresh_build():
    from eelenv.dynamics.linear import linear_propagator

    s = Scene()
    with np.load(DEFAULT_PROPAGATOR_FILE) as z:
        assert str(z["key"]) == propagator_key(s)
        E, G = z["E"], z["G_moment"]
    theta0 = BasePosture.load(DEFAULT_BASE_FILE).resample(s.n)[0]
    P = linear_propagator(theta0, s.load, s.dt)
    # Rounding differs between machines (BLAS kernels chosen for the CPU): a fresh build
    # on another machine differed from the file by 1.3e-11 in E (|E| <= 0.2) and 1.9e-11
    # in G (|G| <= 0.053); a stale file (another base or scene) differs by far more.
    assert np.allclose(P.E, E, rtol=0, atol=1e-10)
    assert np.allclose(P.G_moment, G, rtol=0, atol=1e-10)


def test_default_make_imports_neither_casadi_nor_scipy():
    code = ("import sys, gymnasium as gym, eelenv\n"
            "from eelenv.envs import register_envs\nregister_envs()\n"
            "gym.make('GardenEel-v1').reset(seed=0)\n"
            "print(sorted(m for m in ('casadi', 'scipy', 'torch', 'stable_baselines3',"
            " 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("path", ["eelenv/scene.py", *sorted(
    str(p.relative_to(ROOT)) for p in (ROOT / "eelenv" / "dynamics").glob("*.py"))])
def test_physics_never_imports_gymnasium(path):
    tree = ast.parse((ROOT / path).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    assert not names & {"gymnasium", "gym", "torch", "stable_baselines3", "matplotlib"}
