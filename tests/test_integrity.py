"""Stored files are checked, not trusted: checked .npz, cached base postures and
propagators edited under their own key or damaged are recomputed with a warning."""

from __future__ import annotations

import io
import warnings
import zipfile

import numpy as np
import pytest

import eelenv.dynamics.linear_cache as linear_cache
import eelenv.scene as scene_mod
from eelenv.dynamics.task import build_task
from eelenv.io import atomic_write_npz, npz_bytes, read_npz
from eelenv.scene import Scene, base_posture


def test_checked_npz_round_trips_and_stays_a_plain_npz(tmp_path):
    arrays = {"a": np.arange(6.0).reshape(2, 3), "k": np.array("clé"),
              "u": np.array([2**64 - 1], np.uint64)}
    atomic_write_npz(tmp_path / "x.npz", arrays)
    back = read_npz(tmp_path / "x.npz")
    for k, v in arrays.items():
        assert back[k].dtype == v.dtype and np.array_equal(back[k], v), k
    with np.load(tmp_path / "x.npz", allow_pickle=False) as z:  # numpy reads it as is
        assert np.array_equal(z["a"], arrays["a"])
    with pytest.raises(ValueError, match="object"):
        npz_bytes({"o": np.array([{}], dtype=object)})


def test_every_changed_byte_of_a_checked_npz_is_detected(tmp_path, damaged):
    data = npz_bytes({"a": np.linspace(0, 1, 50), "s": np.array("meta")})
    path = tmp_path / "x.npz"
    for bad in damaged(data).values():
        with pytest.raises(ValueError, match=str(path)):
            read_npz(path, data=bad)
    undetected = []
    for i in range(len(data)):  # one flipped bit anywhere: always caught
        d = bytearray(data)
        d[i] ^= 0x01
        try:
            read_npz(path, data=bytes(d))
            undetected.append(i)
        except ValueError:
            pass
    assert undetected == []
    with pytest.raises(ValueError, match="no content hash"):  # a plain np.savez file
        buf = io.BytesIO()
        np.savez(buf, a=np.zeros(3))
        read_npz(path, data=buf.getvalue())


def _edit_array(path, name, delta):
    """Rewrite ``path`` with ``delta`` added to array ``name`` keeping the rest."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[name] = arrays[name] + delta
    return arrays


def _count_calls(monkeypatch, module, name):
    calls = []
    real = getattr(module, name)

    def counting(*a, **kw):
        calls.append(a)
        return real(*a, **kw)

    monkeypatch.setattr(module, name, counting)
    return calls


def test_a_cached_base_posture_edited_under_its_key_is_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("EELENV_CACHE", str(tmp_path))
    s = Scene(base="passive", drag=123.0)
    good = base_posture(s)
    path = tmp_path / f"base-{s.base_key()}.npz"
    calls = _count_calls(monkeypatch, scene_mod, "solve_base_posture")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.array_equal(base_posture(s).theta, good.theta)  # reused, silently
    assert calls == []
    edited = _edit_array(path, "theta", 0.05)  # θ + 0.05 rad under the same key
    # (a) re-saved with a fresh plain np.savez: no hash; (b) bytes edited in place
    # with the old hash kept: a mismatch. Both are refused and recomputed.
    buf = io.BytesIO()
    np.savez(buf, **edited)
    plain = buf.getvalue()
    inplace = npz_bytes(edited)[:-64] + path.read_bytes()[-64:]
    for n, content in enumerate((plain, inplace), start=1):
        path.write_bytes(content)
        with pytest.warns(RuntimeWarning, match=f"cached base posture not used.*{path.name}"):
            b = base_posture(s)
        assert len(calls) == n
        assert np.array_equal(b.theta, good.theta)  # the fresh solve, not the edit
        assert np.array_equal(read_npz(path)["theta"], good.theta)  # the cache healed


def test_a_cached_propagator_edited_under_its_key_is_rebuilt(tmp_path, monkeypatch, damaged):
    monkeypatch.setenv("EELENV_CACHE", str(tmp_path))
    s = Scene(base="passive", drag=123.0, n=16)
    good = build_task(s).step_matrix_T
    [path] = tmp_path.glob("linear-*.npz")
    calls = _count_calls(monkeypatch, linear_cache, "linear_propagator")
    assert np.array_equal(build_task(s).step_matrix_T, good) and calls == []
    for damage, content in damaged(path.read_bytes()).items():
        path.write_bytes(content)
        with pytest.warns(RuntimeWarning, match="cached propagator not used"):
            got = build_task(s).step_matrix_T
        assert np.array_equal(got, good), damage
    edited = _edit_array(path, "E", 0.05)
    with zipfile.ZipFile(io.BytesIO(npz_bytes(edited))) as z:  # a valid file, wrong hash
        assert "E.npy" in z.namelist()
    path.write_bytes(npz_bytes(edited)[:-64] + path.read_bytes()[-64:])
    with pytest.warns(RuntimeWarning, match="does not match"):
        assert np.array_equal(build_task(s).step_matrix_T, good)
    assert len(calls) == 5
