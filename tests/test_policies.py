"""The policy loader's contract (eelenv.policies.load_policy): a policy is its zip and
its sidecar; the sidecar's SHA-256 is required and checked, its statistics must fit
the model, the weights are plain tensors and the network's layers are bounded. Every
refusal is a ValueError naming the file and the entry."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from eelenv.io import atomic_write_npz, read_npz, sha256_hex  # noqa: E402
from eelenv.policies import (  # noqa: E402
    MAX_LAYER_UNITS,
    MAX_LAYERS,
    export_policy,
    load_policy,
    sidecar_path,
)


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    """A tiny PPO with observation statistics, exported with its sidecar."""
    from stable_baselines3 import PPO

    from eelenv.envs.sb3 import GardenEelSB3VecEnv

    env = GardenEelSB3VecEnv(num_envs=1, seed=0)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    d = env.observation_space.shape[0]
    rng = np.random.default_rng(0)
    rms = SimpleNamespace(mean=rng.normal(size=d), var=rng.uniform(0.5, 2.0, d))
    path = tmp_path_factory.mktemp("policy") / "ppo.zip"
    return export_policy(model, rms, path, "ppo")


def _copy(src: Path, dst: Path, zip_bytes: bytes | None = None, **side: object) -> Path:
    """``dst``: the zip ``zip_bytes`` (default ``src``'s) with ``src``'s sidecar edited by
    ``side`` (None deletes an entry), its SHA-256 recomputed unless ``sha256`` is given."""
    data = src.read_bytes() if zip_bytes is None else zip_bytes
    dst.write_bytes(data)
    arrays = dict(read_npz(sidecar_path(src)))
    arrays["sha256"] = np.array(sha256_hex(data))
    for k, v in side.items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = np.asarray(v)
    atomic_write_npz(sidecar_path(dst), arrays)
    return dst


def _zip_with(src: Path, name: str, payload: bytes | None = None, data_edit=None) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename == name and payload is not None:
                raw = payload
            if item.filename == "data" and data_edit is not None:
                d = json.loads(raw)
                data_edit(d)
                raw = json.dumps(d).encode()
            zout.writestr(item, raw)
    return out.getvalue()


class Harmless:
    """A class a weights-only load refuses (any pickled object that is not tensors)."""


def test_the_exported_policy_loads(policy):
    pol = load_policy(policy)
    assert pol.mean is not None and pol.mean.shape == (17,)


def test_a_pickled_policy_pth_is_refused_naming_the_entry(policy, tmp_path):
    buf = io.BytesIO()
    torch.save({"weights": Harmless()}, buf)
    path = _copy(policy, tmp_path / "p.zip", _zip_with(policy, "policy.pth", buf.getvalue()))
    with pytest.raises(ValueError, match=rf"{path}: policy.pth .*not plain tensors") as e:
        load_policy(path)
    assert "weights_only=False" not in str(e.value)


def test_nan_weights_are_refused_naming_the_tensor(policy, tmp_path):
    with zipfile.ZipFile(policy) as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
    key = next(k for k in state if k.endswith("weight"))
    state[key] = torch.full_like(state[key], float("nan"))
    buf = io.BytesIO()
    torch.save(state, buf)
    path = _copy(policy, tmp_path / "p.zip", _zip_with(policy, "policy.pth", buf.getvalue()))
    with pytest.raises(ValueError, match=rf"{path}: policy.pth\['{key}'\] holds NaN"):
        load_policy(path)


def test_the_hash_is_required(policy, tmp_path):
    path = _copy(policy, tmp_path / "p.zip", sha256=None)
    with pytest.raises(ValueError, match=rf"{sidecar_path(path)}: .*'sha256'"):
        load_policy(path)
    sidecar_path(path).unlink()
    with pytest.raises(ValueError, match=rf"{path}: no sidecar .*{sidecar_path(path).name}"):
        load_policy(path)
    # An edited zip with the original hash: refused.
    edited = _copy(policy, tmp_path / "e.zip", _zip_with(policy, "_stable_baselines3_version",
                                                         b"9.9.9"),
                   sha256=sha256_hex(policy.read_bytes()))
    with pytest.raises(ValueError, match="SHA-256 differs"):
        load_policy(edited)


@pytest.mark.parametrize("entry, value", [
    ("mean", np.zeros(5)), ("var", np.ones(5)), ("mean", np.zeros((17, 1))),
    ("var", -np.ones(17)), ("var", np.full(17, np.nan)), ("mean", np.full(17, np.inf)),
    ("clip_obs", np.nan), ("clip_obs", -1.0), ("clip_obs", 0.0),
    ("epsilon", -1e-8), ("epsilon", np.nan), ("epsilon", np.array([1e-8, 1e-8])),
    ("algo", "dqn"), ("clip_obs", "abc"),
])
def test_sidecar_entries_are_checked(policy, tmp_path, entry, value):
    path = _copy(policy, tmp_path / "p.zip", **{entry: value})
    with pytest.raises(ValueError, match=rf"{sidecar_path(path)}: {entry}"):
        load_policy(path)


def test_a_sidecar_with_mean_but_no_var_is_refused(policy, tmp_path):
    path = _copy(policy, tmp_path / "p.zip", var=None)
    with pytest.raises(ValueError, match=rf"{sidecar_path(path)}: .*var"):
        load_policy(path)


def test_an_unfolded_clip_of_inf_still_loads(policy, tmp_path):
    """A folded policy's sidecar has clip_obs inf (nothing to clip) and no statistics."""
    path = _copy(policy, tmp_path / "p.zip", clip_obs=np.inf, mean=None, var=None)
    assert load_policy(path).mean is None


@pytest.mark.parametrize("net_arch", [
    [MAX_LAYER_UNITS + 1, 8], [200_000], {"pi": [8], "vf": [MAX_LAYER_UNITS + 1]},
    [8] * (MAX_LAYERS + 1), [0], [-4], [8.5], "big", {"pi": [8], "qf": "x"},
])
def test_layer_sizes_are_bounded(policy, tmp_path, net_arch):
    def edit(d):
        d["policy_kwargs"]["net_arch"] = net_arch  # the zip's plain JSON entry

    path = _copy(policy, tmp_path / "p.zip", _zip_with(policy, "", data_edit=edit))
    with pytest.raises(ValueError, match=rf"{path}: policy_kwargs.net_arch"):
        load_policy(path)


def test_the_160_gb_net_arch_is_refused_before_it_is_built(policy, tmp_path):
    def edit(d):
        d["policy_kwargs"]["net_arch"] = [200_000, 200_000]

    path = _copy(policy, tmp_path / "p.zip", _zip_with(policy, "", data_edit=edit))
    with pytest.raises(ValueError, match=rf"at most {MAX_LAYER_UNITS} units"):
        load_policy(path)


def test_a_shipped_policy_loads_by_task_name_from_anywhere(tmp_path, monkeypatch):
    """``eelenv.shipped_model(id)`` is the shipped file's SB3 model, whatever the working
    folder, and acts as the benchmark's controller does (load_policy, which applies the
    sidecar): the same actions on the env's raw observations, and SB3's
    evaluate_policy runs on it."""
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.evaluation import evaluate_policy

    import eelenv
    from eelenv.policies import load_policy

    monkeypatch.chdir(tmp_path)  # not the repository's root
    model = eelenv.shipped_model("GardenEelGusts-v0")
    assert isinstance(model, SAC)
    assert eelenv.shipped_model_path("gusts") == eelenv.shipped_model_path("GardenEelGusts-v0")
    env = gym.make("GardenEelGusts-v0")
    obs, _ = env.reset(seed=5)
    ref = load_policy(eelenv.shipped_model_path("GardenEelGusts-v0"))
    for _ in range(5):
        a, _ = model.predict(obs, deterministic=True)
        b, _ = ref.predict(obs, deterministic=True)
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
        obs, *_ = env.step(a)
    mean, _ = evaluate_policy(model, gym.make("GardenEelGusts-v0"), n_eval_episodes=1)
    assert np.isfinite(mean)


def test_a_task_without_a_shipped_policy_is_named():
    import eelenv

    # (every rung has one; GardenEel-v0's preset, superseded, has none)
    with pytest.raises(ValueError, match="no learned policy ships for 'default-v0'"):
        eelenv.shipped_model("default-v0")
    with pytest.raises(ValueError, match="no ladder rung 'nosuch'"):
        eelenv.shipped_model_path("nosuch")


def test_a_sidecar_under_its_old_name_is_still_read(policy, tmp_path):
    """Policies exported before the rename carry <stem>.vecnormalize.npz (the same
    content): they load as before; a new sidecar beside it wins."""
    import shutil

    from eelenv.policies import LEGACY_SIDECAR_SUFFIX, existing_sidecar, load_policy

    path = tmp_path / "old.zip"
    shutil.copy(policy, path)
    legacy = path.with_name("old" + LEGACY_SIDECAR_SUFFIX)
    shutil.copy(sidecar_path(policy), legacy)
    assert existing_sidecar(path) == legacy and not sidecar_path(path).exists()
    obs = np.zeros(load_policy(policy).model.observation_space.shape, np.float32)
    a, _ = load_policy(path).predict(obs, deterministic=True)
    b, _ = load_policy(policy).predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, b)
    shutil.copy(sidecar_path(policy), sidecar_path(path))
    assert existing_sidecar(path) == sidecar_path(path)


def test_every_shipped_policy_has_a_sidecar_by_its_new_name():
    from eelenv.policies import LEGACY_SIDECAR_SUFFIX, shipped_policy_path
    from eelenv.tasks import LADDER

    data = shipped_policy_path("default").parent
    assert not list(data.glob("*" + LEGACY_SIDECAR_SUFFIX))
    for r in LADDER:
        p = shipped_policy_path(r.scene)
        if p.exists():
            assert sidecar_path(p).exists(), p
