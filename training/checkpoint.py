"""The checkpoint of a training run: one ``.npz`` of plain arrays and JSON, nothing pickled.

A checkpoint holds, with the SHA-256 of the whole file (:func:`eelenv.io.read_npz`):
the SB3 model zip (policy, optimiser state, step count; read by
:func:`eelenv.policies.load_model`, which unpickles nothing), the frozen state of the
batched env (:meth:`~eelenv.envs.vector.GardenEelVectorEnv.get_state`), the VecMonitor
sums and VecNormalize statistics, the rollout state (last observation, episode starts,
episode-info buffer), the replay buffer of off-policy algorithms, and as JSON the
config, the callbacks' state and the RNG states of torch, NumPy and Python. A damaged
one (truncated, emptied, bytes changed) is refused naming the file; so is one whose
hash matches content that is wrong (entries of the wrong type or range, non-finite
arrays, rollout or env state that does not fit the run's env), naming the entry.
:func:`latest_checkpoint` falls back to the previous checkpoint
(``checkpoint.prev.npz``) when the newest is refused.

The training loop that writes and resumes them is :mod:`eelenv.training.train`.
"""

from __future__ import annotations

import base64
import io
import json
import os
import random
import warnings
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .config import TrainConfig

__all__ = ["CHECKPOINT", "PREVIOUS", "RESUMABLE", "CheckpointError", "checkpoint_candidates",
           "env_state",
           "latest_checkpoint", "load_checkpoint", "restored_rollout", "set_env_state",
           "set_replay", "set_rng_state", "write_checkpoint"]


class CheckpointError(ValueError):
    """A run cannot start or resume as asked: its folder holds no usable checkpoint, or
    one that does not fit this run (its config, env, buffers or RNG state), or it
    already holds a run. ``eelenv train`` prints it as one line and exits 1."""

CHECKPOINT = "checkpoint.npz"
#: The checkpoint before the newest one, the fallback when the newest is damaged.
PREVIOUS = "checkpoint.prev.npz"
#: 3: one checked .npz of plain arrays + JSON (2 was a pickle).
_CHECKPOINT_VERSION = 3
#: Config fields a resumed run may change (they do not alter what is learnt).
RESUMABLE = ("timesteps", "progress", "eval_freq", "checkpoint_freq", "keep_checkpoints")


# -- env and RNG state ----------------------------------------------------------------
def _layers(venv: Any) -> Iterator[Any]:
    """VecNormalize → VecMonitor → SB3 adapter → native batched env."""
    layer = venv
    while layer is not None:
        yield layer
        layer = getattr(layer, "venv", None)


def _wrapper_arrays(venv: Any) -> dict[str, np.ndarray]:
    """The mutable state of the SB3 wrappers: VecMonitor's episode sums and clock,
    VecNormalize's running statistics, discounted returns and last raw step."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    out: dict[str, np.ndarray] = {}
    for layer in _layers(venv):
        if isinstance(layer, VecNormalize):
            for name in ("obs_rms", "ret_rms"):
                rms = getattr(layer, name)
                out[f"vecnormalize/{name}.mean"] = np.asarray(rms.mean, np.float64)
                out[f"vecnormalize/{name}.var"] = np.asarray(rms.var, np.float64)
                out[f"vecnormalize/{name}.count"] = np.array(rms.count, np.float64)
            for name in ("returns", "old_obs", "old_reward"):
                if vars(layer).get(name) is not None:  # the last two exist after a step
                    out[f"vecnormalize/{name}"] = np.asarray(vars(layer)[name])
        elif isinstance(layer, VecMonitor):
            out["vecmonitor/episode_returns"] = np.asarray(layer.episode_returns)
            out["vecmonitor/episode_lengths"] = np.asarray(layer.episode_lengths)
            out["vecmonitor/episode_count"] = np.array(layer.episode_count, np.int64)
            out["vecmonitor/t_start"] = np.array(layer.t_start, np.float64)
    return out


def _wrapper_layout(venv: Any) -> dict[str, tuple[tuple[int, ...], str]]:
    """What :func:`_wrapper_arrays` of this run must look like (VecNormalize makes
    its last-step arrays only at the first step, so they are not read off the env)."""
    from stable_baselines3.common.vec_env import VecNormalize

    have = {k: (v.shape, v.dtype.str) for k, v in _wrapper_arrays(venv).items()}
    for layer in _layers(venv):
        if isinstance(layer, VecNormalize):
            n, obs = layer.num_envs, layer.observation_space
            have["vecnormalize/old_obs"] = ((n, *obs.shape), np.dtype(obs.dtype).str)
            have["vecnormalize/old_reward"] = ((n,), np.dtype(np.float32).str)
    return have


def env_state(venv: Any) -> dict[str, np.ndarray]:
    """The whole mutable state of the training env as plain arrays.

    ``env/*``: the batched env's frozen :class:`~eelenv.envs.state.EnvState`
    (``to_arrays``); ``vecmonitor/*`` and ``vecnormalize/*``: the wrappers'. The rest
    (task matrices, spaces, scene, wrapper settings) is rebuilt from the config.
    """
    from eelenv.envs.vector import GardenEelVectorEnv

    inner = [layer for layer in _layers(venv) if isinstance(layer, GardenEelVectorEnv)]
    if len(inner) != 1:
        raise ValueError(f"expected one GardenEelVectorEnv below {type(venv).__name__}")
    return {**inner[0].get_state().to_arrays("env/"), **_wrapper_arrays(venv)}


def set_env_state(venv: Any, arrays: dict[str, np.ndarray]) -> None:
    """Restore :func:`env_state`. Every name, shape and dtype (and the env state's
    version) is checked against this run's env before anything is set; a state of
    another env version or another number of copies is refused, naming the
    difference."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from eelenv.envs.state import EnvState
    from eelenv.envs.vector import GardenEelVectorEnv

    inner = next(layer for layer in _layers(venv) if isinstance(layer, GardenEelVectorEnv))
    state = EnvState.from_arrays(arrays, "env/")
    wrap = {k: v for k, v in arrays.items() if not k.startswith("env/")}
    want = _wrapper_layout(venv)
    have = {k: (v.shape, v.dtype.str) for k, v in wrap.items()}
    if have != want:
        diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
        raise CheckpointError(f"checkpoint env state does not fit this env: wrapper arrays "
                         f"{diff[:5]} differ (checkpoint {[have.get(k) for k in diff[:2]]}, "
                         f"env {[want.get(k) for k in diff[:2]]})")
    try:
        inner.set_state(state)  # checks before it changes anything
    except ValueError as e:
        raise CheckpointError(f"checkpoint env state does not fit this env: {e}") from None
    for layer in _layers(venv):
        if isinstance(layer, VecNormalize):
            for name in ("obs_rms", "ret_rms"):
                rms = getattr(layer, name)
                rms.mean = wrap[f"vecnormalize/{name}.mean"].copy()
                rms.var = wrap[f"vecnormalize/{name}.var"].copy()
                rms.count = float(wrap[f"vecnormalize/{name}.count"])
            for name in ("returns", "old_obs", "old_reward"):
                setattr(layer, name, wrap[f"vecnormalize/{name}"].copy())
        elif isinstance(layer, VecMonitor):
            layer.episode_returns = wrap["vecmonitor/episode_returns"].copy()
            layer.episode_lengths = wrap["vecmonitor/episode_lengths"].copy()
            layer.episode_count = int(wrap["vecmonitor/episode_count"])
            layer.t_start = float(wrap["vecmonitor/t_start"])


def _rng_state() -> dict[str, Any]:
    """torch, NumPy's global and Python's RNG states as JSON-able values."""
    import torch

    name, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 - SB3 seeds it
    version, internal, gauss_next = random.getstate()
    return {"torch": base64.b64encode(torch.get_rng_state().numpy().tobytes()).decode(),
            "numpy": {"name": name, "keys": [int(k) for k in keys], "pos": int(pos),
                      "has_gauss": int(has_gauss), "gauss": float(gauss)},
            "random": {"version": version, "internal": list(internal),
                       "gauss_next": gauss_next}}


def set_rng_state(d: dict[str, Any]) -> None:
    import torch

    raw = np.frombuffer(base64.b64decode(d["torch"]), np.uint8).copy()
    torch.set_rng_state(torch.from_numpy(raw))
    n = d["numpy"]
    np.random.set_state((n["name"], np.array(n["keys"], np.uint32), n["pos"],  # noqa: NPY002
                         n["has_gauss"], n["gauss"]))
    r = d["random"]
    random.setstate((r["version"], tuple(r["internal"]), r["gauss_next"]))


# -- checkpoints ------------------------------------------------------------------------
def _json_entry(obj: Any) -> np.ndarray:
    return np.frombuffer(json.dumps(obj, allow_nan=True).encode(), np.uint8)


def _rollout_arrays(model: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The model's rollout state that SB3's zip stores only as pickles: the last
    observation(s) and episode starts, and the episode-info buffers (logging)."""
    arrays: dict[str, np.ndarray] = {}
    for name in ("_last_obs", "_last_original_obs", "_last_episode_starts"):
        v = getattr(model, name, None)
        if v is not None:
            arrays[f"model/{name}"] = np.asarray(v)
    lstm = getattr(model, "_last_lstm_states", None)  # RecurrentPPO (not in its zip)
    if lstm is not None:
        for part, pair in zip(("pi", "vf"), lstm):
            for i, t in enumerate(pair):
                arrays[f"model/_last_lstm_states.{part}.{i}"] = t.detach().cpu().numpy()
    meta: dict[str, Any] = {}
    for name in ("ep_info_buffer", "ep_success_buffer"):
        buf = list(getattr(model, name) or [])
        if buf and isinstance(buf[0], dict):
            keys = sorted(buf[0])
            if any(sorted(e) != keys for e in buf):
                raise CheckpointError(f"{name}: entries with different keys")
            for k in keys:
                arrays[f"model/{name}.{k}"] = np.array([e[k] for e in buf])
            meta[name] = {"keys": keys, "maxlen": getattr(model, name).maxlen}
        else:
            arrays[f"model/{name}"] = np.array(buf)
            meta[name] = {"keys": None, "maxlen": getattr(model, name).maxlen}
    return arrays, meta


def restored_rollout(ck: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`_rollout_arrays`: values for SB3's ``custom_objects``."""
    a, meta = ck["arrays"], ck["state"]["rollout"]
    out: dict[str, Any] = {name: (a[f"model/{name}"].copy() if f"model/{name}" in a else None)
                           for name in ("_last_obs", "_last_original_obs",
                                        "_last_episode_starts")}
    for name, m in meta.items():
        if m["keys"] is None:
            entries = list(a[f"model/{name}"])
        else:
            cols = [a[f"model/{name}.{k}"] for k in m["keys"]]
            entries = [dict(zip(m["keys"], row)) for row in zip(*cols)]
        out[name] = deque(entries, maxlen=m["maxlen"])
    return out


_REPLAY = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _replay_arrays(model: Any) -> dict[str, np.ndarray]:
    rb = getattr(model, "replay_buffer", None)
    if rb is None:
        return {}
    out = {f"replay/{k}": getattr(rb, k) for k in _REPLAY if getattr(rb, k, None) is not None}
    out["replay/pos"] = np.array(rb.pos, np.int64)
    out["replay/full"] = np.array(rb.full, bool)
    return out


def set_replay(model: Any, arrays: dict[str, np.ndarray], path: Path) -> None:
    rb = model.replay_buffer
    want = {k: (getattr(rb, k).shape, getattr(rb, k).dtype.str)
            for k in _REPLAY if getattr(rb, k, None) is not None}
    have = {k[len("replay/"):]: (v.shape, v.dtype.str) for k, v in arrays.items()
            if k.startswith("replay/") and k not in ("replay/pos", "replay/full")}
    if have != want:
        raise CheckpointError(f"{path}: replay buffer {have} does not fit this run's {want}")
    pos = int(arrays["replay/pos"])
    if not 0 <= pos <= rb.buffer_size:
        raise CheckpointError(f"{path}: replay buffer position {pos} out of range")
    for k in want:
        setattr(rb, k, arrays[f"replay/{k}"].copy())
    rb.pos, rb.full = pos, bool(arrays["replay/full"])


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint: ``{"state": JSON part, "model": zip bytes, "arrays": {...},
    "step": int, "path": Path}``.

    Nothing is unpickled. Raises ``ValueError`` naming the file when it is damaged
    (its SHA-256 fails: truncated, empty, bytes changed), of another version, or
    lacks an entry.
    """
    from eelenv.io import read_npz

    path = Path(path)
    arrays = read_npz(path)
    try:
        state = json.loads(arrays.pop("state.json").tobytes().decode())
        model = arrays.pop("model.zip").tobytes()
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: not a training checkpoint ({type(e).__name__}: {e})"
                         ) from None
    if not isinstance(state, dict) or state.get("version") != _CHECKPOINT_VERSION:
        got = state.get("version") if isinstance(state, dict) else state
        raise CheckpointError(f"{path}: checkpoint version {got!r}, expected {_CHECKPOINT_VERSION}")
    missing = [k for k in ("step", "rng", "callbacks", "elapsed", "config", "rollout")
               if k not in state]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {missing}")
    _check_content(state, arrays, path)
    return {"state": state, "model": model, "arrays": arrays, "step": int(state["step"]),
            "path": path}


def _check_content(state: dict[str, Any], arrays: dict[str, np.ndarray], path: Path) -> None:
    """What a recomputed hash cannot vouch for: the checkpoint's entries have the
    types, ranges and cross-references the resume relies on. ``ValueError`` naming
    the file and the entry (``callbacks.eval.next_eval``, ``env/xi``, ...)."""
    from eelenv.validation import check_finite, check_int

    from .callbacks import Checkpointer, ScoreEval

    where = f"{path}: "
    check_int(state["step"], f"{where}step", 0)
    check_finite(state["elapsed"], f"{where}elapsed", nonnegative=True)
    if not isinstance(state["config"], dict):
        raise CheckpointError(f"{where}config must be a run config (a mapping), got "
                         f"{type(state['config']).__name__}")
    try:
        TrainConfig.from_dict(state["config"])
    except (ValueError, TypeError) as e:
        raise CheckpointError(f"{where}config is not a run config ({e})") from None
    cbs = state["callbacks"]
    if not isinstance(cbs, dict) or sorted(cbs) != ["checkpoint", "eval"]:
        raise CheckpointError(f"{where}callbacks must hold the states of 'eval' and "
                         f"'checkpoint', got {sorted(cbs) if isinstance(cbs, dict) else cbs!r}")
    try:
        ScoreEval.check_state(cbs["eval"], "callbacks.eval")
        Checkpointer.check_state(cbs["checkpoint"], "callbacks.checkpoint")
    except ValueError as e:
        raise CheckpointError(f"{where}{e}") from None
    rollout = state["rollout"]
    names = ("ep_info_buffer", "ep_success_buffer")
    if not isinstance(rollout, dict) or sorted(rollout) != sorted(names):
        raise CheckpointError(f"{where}rollout must describe {list(names)}, got "
                         f"{sorted(rollout) if isinstance(rollout, dict) else rollout!r}")
    for name in names:
        m, at = rollout[name], f"{where}rollout.{name}"
        if not isinstance(m, dict) or sorted(m) != ["keys", "maxlen"]:
            raise CheckpointError(f"{at} must be a mapping of keys and maxlen, got {m!r}")
        maxlen = m["maxlen"]
        if maxlen is not None:
            if isinstance(maxlen, float):  # json gives an int for a length
                raise CheckpointError(f"{at}.maxlen must be a whole number, got {maxlen!r}")
            check_int(maxlen, f"{at}.maxlen", 1)
        keys = m["keys"]
        if keys is not None and not (isinstance(keys, list) and keys and all(
                isinstance(k, str) for k in keys) and len(set(keys)) == len(keys)):
            raise CheckpointError(f"{at}.keys must be None or a list of distinct names, got "
                             f"{keys!r}")
        cols = [f"model/{name}"] if keys is None else [f"model/{name}.{k}" for k in keys]
        lengths = set()
        for col in cols:
            if col not in arrays:
                raise CheckpointError(f"{at}: {col} is missing (keys {keys!r})")
            if arrays[col].ndim != 1:
                raise CheckpointError(f"{at}: {col} must be 1-D, got shape {arrays[col].shape}")
            lengths.add(len(arrays[col]))
        if len(lengths) > 1 or (maxlen is not None and max(lengths) > maxlen):
            raise CheckpointError(f"{at}: columns of lengths {sorted(lengths)} (maxlen {maxlen})")
    _check_rng(state["rng"], where)
    for key, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise CheckpointError(f"{where}{key} holds NaN or infinite values")
    for key in ("vecnormalize/obs_rms.var", "vecnormalize/ret_rms.var",
                "vecnormalize/obs_rms.count", "vecnormalize/ret_rms.count"):
        if key in arrays and (arrays[key] < 0).any():
            raise CheckpointError(f"{where}{key} must be non-negative")


def _check_rng(d: Any, where: str) -> None:
    """The RNG states read back (set on scratch generators, so nothing global changes)."""
    import binascii

    import torch

    try:
        raw = np.frombuffer(base64.b64decode(d["torch"], validate=True), np.uint8).copy()
        torch.Generator().set_state(torch.from_numpy(raw))
        n = d["numpy"]
        np.random.RandomState().set_state((n["name"], np.array(n["keys"], np.uint32),  # noqa: NPY002
                                           n["pos"], n["has_gauss"], n["gauss"]))
        r = d["random"]
        random.Random().setstate((r["version"], tuple(r["internal"]), r["gauss_next"]))
    except (KeyError, TypeError, ValueError, RuntimeError, OverflowError, binascii.Error) as e:
        raise CheckpointError(f"{where}rng does not read back ({type(e).__name__}: {e})") from None


def _check_fits(ck: dict[str, Any], venv: Any) -> None:
    """A checkpoint's arrays fit this run's env (what the file alone cannot say): the
    last observations (n, *obs) and episode starts (n,) of its n copies, and the env
    and wrapper state's names, shapes and dtypes. ``ValueError`` naming the file and
    the entry."""
    a, where = ck["arrays"], f"{ck['path']}: "
    n, obs = venv.num_envs, tuple(venv.observation_space.shape)
    for key, shape, kind in (("model/_last_obs", (n, *obs), "f"),
                             ("model/_last_original_obs", (n, *obs), "f"),
                             ("model/_last_episode_starts", (n,), "b")):
        if key in a and (a[key].shape != shape or a[key].dtype.kind != kind):
            raise CheckpointError(f"{where}{key} is {a[key].dtype} of shape {a[key].shape}; this "
                             f"run's env needs shape {shape}")

    def layout(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        return {k: (v.shape, v.dtype.kind if v.dtype.kind == "U" else v.dtype.str)
                for k, v in arrays.items() if k.startswith("env/")}

    have, want = layout(a), layout(env_state(venv))
    if have != want:
        diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
        raise CheckpointError(f"{where}{diff[0]} does not fit this run's env (checkpoint "
                         f"{have.get(diff[0])}, env {want.get(diff[0])}; {len(diff)} "
                         f"entries differ)")


def checkpoint_candidates(out: Path) -> list[Path]:
    """Checkpoints of a run folder, newest first."""
    kept = sorted((out / "checkpoints").glob("step_*.npz"), reverse=True)
    return [p for p in (out / CHECKPOINT, out / PREVIOUS, *kept) if p.exists()]


def latest_checkpoint(out: str | Path, venv: Any = None) -> dict[str, Any]:
    """The newest checkpoint of ``out`` that reads back (and, given the run's
    ``venv``, fits its env: :func:`_check_fits`); each damaged one is reported with a
    :class:`RuntimeWarning` naming it and the next older one is tried.

    Raises ``ValueError`` when there is none, or none that reads.
    """
    out = Path(out)
    errors = []
    for path in checkpoint_candidates(out):
        try:
            ck = load_checkpoint(path)
            if venv is not None:
                _check_fits(ck, venv)
        except ValueError as e:
            errors.append(str(e))
            warnings.warn(f"checkpoint not used: {e}; trying the previous one",
                          RuntimeWarning, stacklevel=2)
            continue
        return ck
    if not errors:
        raise CheckpointError(f"--resume: no checkpoint in {out}")
    raise CheckpointError(f"--resume: no usable checkpoint in {out}: " + "; ".join(errors))


def write_checkpoint(out: Path, model: Any, cfg: TrainConfig, callbacks: dict[str, Any],
                      clock: Any) -> None:
    from eelenv.io import atomic_write_bytes, npz_bytes

    buf = io.BytesIO()
    model.save(buf)  # policy, optimiser state, step count (the pickled parts are ignored)
    rollout, meta = _rollout_arrays(model)
    state = {"version": _CHECKPOINT_VERSION, "step": int(model.num_timesteps),
             "rng": _rng_state(), "callbacks": {k: cb.state_dict() for k, cb in
                                                callbacks.items()},
             "elapsed": clock.elapsed(), "config": cfg.to_dict(), "rollout": meta}
    payload = npz_bytes({"state.json": _json_entry(state),
                         "model.zip": np.frombuffer(buf.getvalue(), np.uint8),
                         **env_state(model.get_env()), **rollout, **_replay_arrays(model)})
    newest = out / CHECKPOINT
    if newest.exists():
        os.replace(newest, out / PREVIOUS)  # a kill here leaves PREVIOUS to resume from
    atomic_write_bytes(newest, payload)
    if cfg.keep_checkpoints:
        atomic_write_bytes(out / "checkpoints" / f"step_{model.num_timesteps:010d}.npz",
                           payload)
