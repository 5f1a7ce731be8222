"""Train PPO, SAC, TD3, TQC or RecurrentPPO on the native batched env (one command per run).

    python -m eelenv.training.train --algo ppo --scene default --seed 0 --timesteps 5e6 \\
        --out runs/ppo-default-0
    python -m eelenv.training.train --out runs/ppo-default-0 --resume   # after a kill
    python -m eelenv.training.train --algo td3 --scene GardenEelForward-v0 --out runs/td3-f-0

``--scene`` takes a scene name or a ladder id; the hyperparameters are the YAML
entry of that rung's id (else of ``GardenEel-v1``). TD3 is stable-baselines3's,
TQC and RecurrentPPO sb3-contrib's (:mod:`eelenv.training.algos`).

The run folder holds ``config.json`` (the :class:`~eelenv.training.config.TrainConfig`),
``checkpoint.npz`` (written atomically at rollout boundaries; the one before it is
kept as ``checkpoint.prev.npz``), ``progress.csv`` and TensorBoard events (if
tensorboard is installed) from SB3's logger, ``eval.csv`` (expert-normalised score
on held-out seeds over training), ``references.json`` (the baselines' costs on
those seeds), ``final/model.zip`` with its ``model.vecnormalize.npz`` and
``summary.json``. A run holds a lock on its folder (``.lock``): a second process
on the same folder is refused.

A checkpoint is one ``.npz`` of plain arrays with the SHA-256 of the whole file
(:func:`eelenv.io.read_npz`): the SB3 model zip (policy, optimiser state, step
count; read by :func:`eelenv.policies.load_model`, which unpickles nothing), the
frozen state of the batched env (:meth:`GardenEelVectorEnv.get_state`), the
VecMonitor sums and VecNormalize statistics, the rollout state (last observation,
episode starts, episode-info buffer), SAC's replay buffer, and as JSON the
config, the callbacks' state and the RNG states of torch, NumPy and Python. No
part of it is a pickle, so a checkpoint from elsewhere cannot run code on
``--resume``; a damaged one (truncated, emptied, bytes changed) is refused naming
the file, and ``--resume`` falls back to the previous checkpoint. So is one whose hash
matches content that is wrong (entries of the wrong type or range, non-finite arrays,
rollout state or env state that does not fit the run's env), naming the entry.

``--resume`` continues from the newest good checkpoint and reaches the same final
model as an uninterrupted run (same machine, one thread): nothing is redone or lost.
"""

from __future__ import annotations

import argparse
import base64
import csv
import inspect
import io
import json
import os
import random
import sys
import time
import warnings
from collections import deque
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import TrainConfig

__all__ = ["CHECKPOINT", "PREVIOUS", "env_state", "load_checkpoint", "main",
           "set_env_state", "train"]

CHECKPOINT = "checkpoint.npz"
#: The checkpoint before the newest one, the fallback when the newest is damaged.
PREVIOUS = "checkpoint.prev.npz"
#: 3: one checked .npz of plain arrays + JSON (2 was a pickle).
_CHECKPOINT_VERSION = 3
#: Config fields a resumed run may change (they do not alter what is learnt).
_RESUMABLE = ("timesteps", "progress", "eval_freq", "checkpoint_freq", "keep_checkpoints")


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
        raise ValueError(f"checkpoint env state does not fit this env: wrapper arrays "
                         f"{diff[:5]} differ (checkpoint {[have.get(k) for k in diff[:2]]}, "
                         f"env {[want.get(k) for k in diff[:2]]})")
    try:
        inner.set_state(state)  # checks before it changes anything
    except ValueError as e:
        raise ValueError(f"checkpoint env state does not fit this env: {e}") from None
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


def _set_rng_state(d: dict[str, Any]) -> None:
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
                raise ValueError(f"{name}: entries with different keys")
            for k in keys:
                arrays[f"model/{name}.{k}"] = np.array([e[k] for e in buf])
            meta[name] = {"keys": keys, "maxlen": getattr(model, name).maxlen}
        else:
            arrays[f"model/{name}"] = np.array(buf)
            meta[name] = {"keys": None, "maxlen": getattr(model, name).maxlen}
    return arrays, meta


def _restored_rollout(ck: dict[str, Any]) -> dict[str, Any]:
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


def _set_replay(model: Any, arrays: dict[str, np.ndarray], path: Path) -> None:
    rb = model.replay_buffer
    want = {k: (getattr(rb, k).shape, getattr(rb, k).dtype.str)
            for k in _REPLAY if getattr(rb, k, None) is not None}
    have = {k[len("replay/"):]: (v.shape, v.dtype.str) for k, v in arrays.items()
            if k.startswith("replay/") and k not in ("replay/pos", "replay/full")}
    if have != want:
        raise ValueError(f"{path}: replay buffer {have} does not fit this run's {want}")
    pos = int(arrays["replay/pos"])
    if not 0 <= pos <= rb.buffer_size:
        raise ValueError(f"{path}: replay buffer position {pos} out of range")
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
        raise ValueError(f"{path}: not a training checkpoint ({type(e).__name__}: {e})"
                         ) from None
    if not isinstance(state, dict) or state.get("version") != _CHECKPOINT_VERSION:
        got = state.get("version") if isinstance(state, dict) else state
        raise ValueError(f"{path}: checkpoint version {got!r}, expected {_CHECKPOINT_VERSION}")
    missing = [k for k in ("step", "rng", "callbacks", "elapsed", "config", "rollout")
               if k not in state]
    if missing:
        raise ValueError(f"{path}: checkpoint lacks {missing}")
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
        raise ValueError(f"{where}config must be a run config (a mapping), got "
                         f"{type(state['config']).__name__}")
    try:
        TrainConfig.from_dict(state["config"])
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}config is not a run config ({e})") from None
    cbs = state["callbacks"]
    if not isinstance(cbs, dict) or sorted(cbs) != ["checkpoint", "eval"]:
        raise ValueError(f"{where}callbacks must hold the states of 'eval' and "
                         f"'checkpoint', got {sorted(cbs) if isinstance(cbs, dict) else cbs!r}")
    try:
        ScoreEval.check_state(cbs["eval"], "callbacks.eval")
        Checkpointer.check_state(cbs["checkpoint"], "callbacks.checkpoint")
    except ValueError as e:
        raise ValueError(f"{where}{e}") from None
    rollout = state["rollout"]
    names = ("ep_info_buffer", "ep_success_buffer")
    if not isinstance(rollout, dict) or sorted(rollout) != sorted(names):
        raise ValueError(f"{where}rollout must describe {list(names)}, got "
                         f"{sorted(rollout) if isinstance(rollout, dict) else rollout!r}")
    for name in names:
        m, at = rollout[name], f"{where}rollout.{name}"
        if not isinstance(m, dict) or sorted(m) != ["keys", "maxlen"]:
            raise ValueError(f"{at} must be a mapping of keys and maxlen, got {m!r}")
        maxlen = m["maxlen"]
        if maxlen is not None:
            if isinstance(maxlen, float):  # json gives an int for a length
                raise ValueError(f"{at}.maxlen must be a whole number, got {maxlen!r}")
            check_int(maxlen, f"{at}.maxlen", 1)
        keys = m["keys"]
        if keys is not None and not (isinstance(keys, list) and keys and all(
                isinstance(k, str) for k in keys) and len(set(keys)) == len(keys)):
            raise ValueError(f"{at}.keys must be None or a list of distinct names, got "
                             f"{keys!r}")
        cols = [f"model/{name}"] if keys is None else [f"model/{name}.{k}" for k in keys]
        lengths = set()
        for col in cols:
            if col not in arrays:
                raise ValueError(f"{at}: {col} is missing (keys {keys!r})")
            if arrays[col].ndim != 1:
                raise ValueError(f"{at}: {col} must be 1-D, got shape {arrays[col].shape}")
            lengths.add(len(arrays[col]))
        if len(lengths) > 1 or (maxlen is not None and max(lengths) > maxlen):
            raise ValueError(f"{at}: columns of lengths {sorted(lengths)} (maxlen {maxlen})")
    _check_rng(state["rng"], where)
    for key, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise ValueError(f"{where}{key} holds NaN or infinite values")
    for key in ("vecnormalize/obs_rms.var", "vecnormalize/ret_rms.var",
                "vecnormalize/obs_rms.count", "vecnormalize/ret_rms.count"):
        if key in arrays and (arrays[key] < 0).any():
            raise ValueError(f"{where}{key} must be non-negative")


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
        raise ValueError(f"{where}rng does not read back ({type(e).__name__}: {e})") from None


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
            raise ValueError(f"{where}{key} is {a[key].dtype} of shape {a[key].shape}; this "
                             f"run's env needs shape {shape}")

    def layout(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        return {k: (v.shape, v.dtype.kind if v.dtype.kind == "U" else v.dtype.str)
                for k, v in arrays.items() if k.startswith("env/")}

    have, want = layout(a), layout(env_state(venv))
    if have != want:
        diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
        raise ValueError(f"{where}{diff[0]} does not fit this run's env (checkpoint "
                         f"{have.get(diff[0])}, env {want.get(diff[0])}; {len(diff)} "
                         f"entries differ)")


def _candidates(out: Path) -> list[Path]:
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
    for path in _candidates(out):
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
        raise ValueError(f"--resume: no checkpoint in {out}")
    raise ValueError(f"--resume: no usable checkpoint in {out}: " + "; ".join(errors))


def _write_checkpoint(out: Path, model: Any, cfg: TrainConfig, callbacks: dict[str, Any],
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


def _restore_model(ck: dict[str, Any], Algo: Any, venv: Any, spec: Any, algo: str) -> Any:
    """The SB3 model of checkpoint ``ck`` on ``venv``, without unpickling: the
    pickled entries of SB3's zip are given from this run (spaces, the YAML's
    schedules and classes) and from the checkpoint's arrays (rollout state)."""
    from .algos import load_model

    defaults = {k: p.default for k, p in inspect.signature(Algo.__init__).parameters.items()}
    replace: dict[str, Any] = {"observation_space": venv.observation_space,
                               "action_space": venv.action_space, **_restored_rollout(ck)}
    for key in ("learning_rate", "clip_range", "clip_range_vf", "train_freq",
                "target_entropy"):
        if key in defaults:
            replace[key] = spec.kwargs.get(key, defaults[key])
    if "action_noise" in defaults:
        replace["action_noise"] = _action_noise(spec, venv)
    replace["lr_schedule"] = replace["learning_rate"]  # rebuilt by SB3's _setup_model
    if spec.kwargs.get("policy_kwargs") is not None:
        replace["policy_kwargs"] = dict(spec.kwargs["policy_kwargs"])
    return load_model(ck["model"], algo, env=venv, device="cpu", replace=replace,
                      label=f"{ck['path']} (model)", force_reset=False)


# -- logging --------------------------------------------------------------------------
def _logger(out: Path, resume_step: int | None) -> Any:
    """SB3 logger to CSV, log.txt and TensorBoard (when installed).

    SB3 truncates progress.csv on open; a resumed run first keeps the rows up to
    its checkpoint (rows written after it, by the killed process, are dropped).
    """
    from stable_baselines3.common.logger import CSVOutputFormat, configure

    kept: list[list[str]] = []
    header: list[str] = []
    path = out / "progress.csv"
    if resume_step is not None and path.exists():
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        if rows:
            header = rows[0]
            col = header.index("time/total_timesteps") if "time/total_timesteps" in \
                header else None
            for r in rows[1:]:
                if col is None or (r[col] and float(r[col]) <= resume_step):
                    kept.append(r)
    formats = ["csv", "log"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        pass
    logger = configure(str(out), formats)
    if header:
        for fmt in logger.output_formats:
            if isinstance(fmt, CSVOutputFormat):
                w = csv.writer(fmt.file)
                w.writerow(header)
                w.writerows(kept)
                fmt.file.flush()
                fmt.keys = list(header)
    return logger


# -- the run ----------------------------------------------------------------------------
def _build_env(cfg: TrainConfig, spec: Any, scene: Any) -> Any:
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from eelenv.envs.sb3 import GardenEelSB3VecEnv

    venv: Any = VecMonitor(GardenEelSB3VecEnv(num_envs=spec.n_envs, scene=scene))
    if spec.normalize is not None:
        venv = VecNormalize(venv, **spec.normalize)
    return venv


def _export(model: Any, vn: Any, path: Path, algo: str) -> None:
    from eelenv.policies import export_policy

    norm = vn is not None and vn.norm_obs
    export_policy(model, vn.obs_rms if norm else None, path, algo,
                  clip_obs=vn.clip_obs if vn is not None else 10.0,
                  epsilon=vn.epsilon if vn is not None else 1e-8)


def _algo(name: str) -> Any:
    from .algos import algo_class

    return algo_class(name)


def _action_noise(spec: Any, venv: Any) -> Any:
    """The YAML's ``noise_type``/``noise_std`` as SB3's NormalActionNoise (or None)."""
    if spec.action_noise is None:
        return None
    from stable_baselines3.common.noise import NormalActionNoise

    n = int(np.prod(venv.action_space.shape))
    return NormalActionNoise(np.zeros(n), spec.action_noise["std"] * np.ones(n))


def _set_lstm_states(model: Any, arrays: dict[str, np.ndarray], path: Path) -> None:
    """Restore RecurrentPPO's last LSTM states from a checkpoint's arrays."""
    import torch
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    old = model._last_lstm_states
    parts = []
    for part, pair in zip(("pi", "vf"), old):
        got = []
        for i, t in enumerate(pair):
            a = arrays.get(f"model/_last_lstm_states.{part}.{i}")
            if a is None or a.shape != tuple(t.shape):
                raise ValueError(f"{path}: LSTM state {part}.{i} missing or of shape "
                                 f"{None if a is None else a.shape}, expected {tuple(t.shape)}")
            got.append(torch.as_tensor(a.copy(), dtype=t.dtype))
        parts.append(tuple(got))
    model._last_lstm_states = RNNStates(*parts)


def _resolve(cfg: TrainConfig, resume: bool) -> TrainConfig:
    out = Path(cfg.out)
    saved = out / "config.json"
    if resume:
        if not _candidates(out):
            raise ValueError(f"--resume: no checkpoint ({CHECKPOINT}) in {out}")
        if not saved.exists():
            raise ValueError(f"--resume: no config.json in {out}")
        old = TrainConfig.from_json(saved)
        bad = [k for k, v in cfg.to_dict().items()
               if k not in _RESUMABLE and k != "out" and v != getattr(old, k)]
        if bad:
            raise ValueError(f"--resume: config differs from {saved} in {bad}")
        return cfg
    if _candidates(out):
        raise ValueError(f"{out} already holds a run; pass --resume to continue it "
                         f"or choose another --out")
    return cfg


def prepare(cfg: TrainConfig, resume: bool = False) -> tuple[TrainConfig, Any, Any]:
    """Check a run before it starts: (config, parsed hyperparameters, scene).

    Raises ``ValueError`` naming the field for a bad scene name or scene keyword,
    bad hyperparameters, a folder that already holds a run (without ``resume``) or
    none to resume, or a resumed config that differs from the saved one.
    """
    from eelenv.tasks import scene_of

    cfg = _resolve(cfg, resume)
    spec = cfg.spec()
    scene = scene_of(cfg.scene, **(cfg.scene_kwargs or {}))
    return cfg, spec, scene


def _lock(out: Path) -> int:
    from eelenv.io import open_locked

    return open_locked(out / ".lock", f"{out} is in use by another training run (it holds "
                                      f"{out / '.lock'}); wait for it or stop it first")


def train(cfg: TrainConfig, *, resume: bool = False) -> dict[str, Any]:
    """Run (or resume) one training run; returns the summary (also ``summary.json``).

    The run folder is locked for the whole run: a second ``train`` on it (another
    ``--resume``, say) raises ``ValueError`` instead of interleaving the logs. Bad
    hyperparameters (:func:`~eelenv.training.config.parse_zoo`) are a ``ValueError``
    naming the key before the folder is created.
    """
    out = Path(cfg.out)
    cfg.spec()  # the hyperparameters are checked before the folder (and its lock) is made
    lock = _lock(out)
    try:
        return _train(cfg, resume)
    finally:
        os.close(lock)


def _train(cfg: TrainConfig, resume: bool) -> dict[str, Any]:
    import torch
    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate

    from eelenv.io import atomic_write_bytes

    from .algos import load_policy
    from .callbacks import (
        VALIDATION_SEEDS,
        Checkpointer,
        Clock,
        ProgressBar,
        ScoreEval,
        live_policy,
        normalised,
        references,
    )

    torch.set_num_threads(cfg.threads)
    cfg, spec, scene = prepare(cfg, resume)
    out = Path(cfg.out)
    venv = _build_env(cfg, spec, scene)
    try:
        ck = latest_checkpoint(out, venv) if resume else None
    except ValueError:
        venv.close()
        raise
    seeds = DEFAULT_SEEDS[:cfg.eval_episodes] if cfg.eval_episodes <= len(DEFAULT_SEEDS) \
        else tuple(range(DEFAULT_SEEDS[0], DEFAULT_SEEDS[0] + cfg.eval_episodes))
    ref_path = out / "references.json"
    # Reused only by a resumed run, whose config (scene, seeds) was checked equal; a
    # new run in a folder left by a run killed before its first checkpoint recomputes.
    refs = json.loads(ref_path.read_text()) if ck is not None and ref_path.exists() else None
    if refs is not None and "expert" not in refs:
        raise ValueError(f"{out}: this run was scored against MPC (before the score was the "
                         f"task's expert's); its evaluation history cannot be continued in "
                         f"the new score: start it again in a new folder")
    if refs is None:
        refs = references(scene, seeds)
        atomic_write_bytes(ref_path, json.dumps(refs, indent=1).encode())
    atomic_write_bytes(out / "config.json", json.dumps(cfg.to_dict(), indent=1).encode())

    Algo = _algo(cfg.algo)
    if ck is None:
        noise = {"action_noise": _action_noise(spec, venv)} if spec.action_noise else {}
        model = Algo(spec.policy, venv, seed=cfg.seed, device="cpu", verbose=0,
                     **spec.kwargs, **noise)
        clock = Clock()
    else:
        model = _restore_model(ck, Algo, venv, spec, cfg.algo)
        set_env_state(venv, {k: v for k, v in ck["arrays"].items()
                             if k.startswith(("env/", "vecmonitor/", "vecnormalize/"))})
        if getattr(model, "replay_buffer", None) is not None:
            _set_replay(model, ck["arrays"], ck["path"])
        if getattr(model, "_last_lstm_states", None) is not None:
            _set_lstm_states(model, ck["arrays"], ck["path"])
        try:
            _set_rng_state(ck["state"]["rng"])
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            raise ValueError(f"{ck['path']}: its RNG state does not read back ({e!r})"
                             ) from None
        clock = Clock(ck["state"]["elapsed"])
    model.set_logger(_logger(out, ck["step"] if ck else None))

    def save_best() -> None:
        vn = model.get_vec_normalize_env()
        _export(model, vn, out / "best" / "model.zip", cfg.algo)
        best_step.update(step=int(model.num_timesteps), seconds=clock.elapsed())
        atomic_write_bytes(out / "best" / "step.json", json.dumps(best_step).encode())

    best_step: dict[str, Any] = {}
    bar = ProgressBar(cfg.progress)
    evaluator = ScoreEval(scene, refs, freq=cfg.eval_freq, seeds=seeds,
                          target=cfg.target_score, csv_path=out / "eval.csv", clock=clock,
                          bar=bar, val_seeds=VALIDATION_SEEDS, save_best=save_best)
    named: dict[str, Any] = {"eval": evaluator}
    ckpt = Checkpointer(lambda: _write_checkpoint(out, model, cfg, named, clock),
                        cfg.checkpoint_freq)
    named["checkpoint"] = ckpt
    if ck is not None:
        for k, cb in named.items():
            cb.load_state_dict(ck["state"]["callbacks"][k])

    total = spec.n_timesteps
    remaining = total - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=[evaluator, ckpt, bar], reset_num_timesteps=ck is None,
                    log_interval=1, progress_bar=False)
    train_seconds = clock.elapsed()
    if not evaluator.history or evaluator.history[-1]["step"] != model.num_timesteps:
        evaluator.evaluate()
    _write_checkpoint(out, model, cfg, named, clock)

    _export(model, model.get_vec_normalize_env(), out / "final" / "model.zip", cfg.algo)
    s = evaluate(live_policy(model), scene, seeds=seeds, name=cfg.algo, normalise_score=False)
    best: dict[str, Any] | None = None
    if (out / "best" / "model.zip").exists():
        b = evaluate(load_policy(out / "best" / "model.zip"), scene, seeds=seeds,
                     name=f"{cfg.algo}-best", normalise_score=False)
        best = {**b.as_dict(), "score": normalised(b.cost_rate, refs),
                **json.loads((out / "best" / "step.json").read_text())}
    summary = {
        "config": cfg.to_dict(), "hyperparams_key": spec.key,
        "steps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "final": {**s.as_dict(), "score": normalised(s.cost_rate, refs)},
        "best_on_validation": best,
        "references": refs,
        "score_vs": {k: refs[k]["cost_rate"] for k in ("passive", "proprioceptive", "lqr",
                                                        "mpc", "expert")},
        "target_score": cfg.target_score, "reached_target": evaluator.reached,
        "best_eval": max(evaluator.history, key=lambda r: r["score"]),
    }
    atomic_write_bytes(out / "summary.json",
                       json.dumps(summary, indent=1, default=float).encode())
    venv.close()
    return summary


_DESCRIPTION = """\
Train PPO, SAC, TD3, TQC or RecurrentPPO on the native batched env (one command
per run); --scene takes a scene name or a ladder id (GardenEelForward-v0, ...).

The run folder (--out) gets config.json, checkpoint.npz (+ checkpoint.prev.npz),
progress.csv, eval.csv, references.json, best/ and final/model.zip, summary.json.
Flags left out take the defaults below; with --resume they take the saved run's
values instead (only --timesteps, --eval-freq, --checkpoint-freq,
--keep-checkpoints and --no-progress may differ from them)."""

_EPILOG = """\
examples:
  python -m eelenv.training.train --algo ppo --scene default --seed 0 --timesteps 5e6 \\
      --out runs/ppo-default-0
  python -m eelenv.training.train --out runs/ppo-default-0 --resume    # continue a killed run
  python -m eelenv.training.train --scene forward \\
      --scene-kwargs '{"flow_amplitude": 0.05}' --out runs/forward-calm"""


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the flag (exit 2), never a traceback."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


def _whole(text: str) -> int:
    """A whole number, written as an integer or in exponent form (5e6)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number such as 5e6, got {text!r}"
                                         ) from None
    if not v.is_integer():
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}")
    return int(v)


def _json_object(text: str) -> dict[str, Any]:
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not JSON ({e.msg}): {text!r}") from None
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return v


def _default(name: str) -> Any:
    from dataclasses import fields

    return next(f for f in fields(TrainConfig) if f.name == name).default


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m eelenv.training.train", description=_DESCRIPTION,
                 epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)

    def add(flag: str, field: str, what: str, shown: Any = None, **kw: Any) -> None:
        d = _default(field)
        shown = shown if shown is not None else repr(d) if isinstance(d, str) else d
        ap.add_argument(flag, dest=field, default=None, help=f"{what} (default: {shown})",
                        **kw)

    from eelenv.tasks import LADDER, SCENES

    from .algos import ALGOS

    add("--algo", "algo", "the algorithm", choices=ALGOS)
    add("--scene", "scene", f"a named scene of eelenv.tasks.SCENES: {', '.join(SCENES)}; "
        f"or a ladder id: {', '.join(r.id for r in LADDER)}", metavar="NAME")
    ap.add_argument("--scene-kwargs", dest="scene_kwargs", type=_json_object, default=None,
                    metavar="JSON", help='Scene field overrides as a JSON object, e.g. '
                    '\'{"flow_amplitude": 0.05}\' (default: none)')
    add("--seed", "seed", "seeds torch, NumPy, Python and the env copies (copy i: seed + i)",
        type=int)
    add("--timesteps", "timesteps", "total env steps, e.g. 5e6", "the YAML's n_timesteps",
        type=_whole, metavar="N")
    add("--n-envs", "n_envs", "copies of the batched env", "the YAML's n_envs", type=int,
        metavar="N")
    ap.add_argument("--out", required=True, metavar="DIR",
                    help="run folder (required; created if missing)")
    add("--hyperparams", "hyperparams", "an RL-Zoo-format YAML file",
        "training/hyperparams/<algo>.yml", metavar="YAML")
    add("--eval-freq", "eval_freq", "env steps between held-out evaluations (0: at the "
        "end only)", type=_whole, metavar="N")
    add("--eval-episodes", "eval_episodes", "held-out episodes per evaluation", type=int,
        metavar="N")
    add("--target-score", "target_score", "the expert-normalised score whose first "
        "crossing is reported", type=float, metavar="X")
    add("--checkpoint-freq", "checkpoint_freq", "env steps between checkpoints (taken at "
        "the next rollout boundary)", type=_whole, metavar="N")
    add("--keep-checkpoints", "keep_checkpoints", "also keep every checkpoint as "
        "checkpoints/step_<n>.npz", action="store_true")
    add("--threads", "threads", "torch threads", type=int, metavar="N")
    ap.add_argument("--no-progress", dest="progress", action="store_false", default=None,
                    help="no progress bar (default: a bar)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its newest good checkpoint")
    return ap


#: A config field named at the start of an error message -> its flag.
def _flag_of(message: str) -> str | None:
    from dataclasses import fields

    names = sorted((f.name for f in fields(TrainConfig)), key=len, reverse=True)
    for name in names:
        if message.startswith(name):
            return "--no-progress" if name == "progress" else "--" + name.replace("_", "-")
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; usage errors print one line and return 2."""
    ap = _parser()
    args = vars(ap.parse_args(argv))
    resume = args.pop("resume")
    given = {k: v for k, v in args.items() if v is not None}
    try:
        cfg = _checked_config(given, resume)
    except ValueError as e:
        ap.error(str(e))
    t0 = time.perf_counter()
    try:
        summary = train(cfg, resume=resume)
    except ValueError as e:
        if "in use by another training run" not in str(e) and "checkpoint" not in str(e):
            raise
        print(f"{ap.prog}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    f = summary["final"]
    print(f"{cfg.algo} {cfg.scene} seed {cfg.seed}: {summary['steps']} steps, "
          f"{summary['train_seconds']:.0f} s; held-out cost {f['cost_rate']:.3f}, survival "
          f"{f['survival']:.2f}, score {f['score']:.3f} (expert 1, passive 0); reached "
          f"{cfg.target_score:g}: {summary['reached_target']}; "
          f"wall {time.perf_counter() - t0:.0f} s")
    return 0


def _checked_config(given: dict[str, Any], resume: bool) -> TrainConfig:
    """The run's config from the given flags (and, with ``resume``, the saved config),
    checked as :func:`prepare` checks it; ``ValueError`` messages start with the flag
    to blame."""
    from eelenv.tasks import scene_of

    saved = Path(given["out"]) / "config.json"
    base: dict[str, Any] = {}
    if resume and saved.exists():
        try:
            base = TrainConfig.from_json(saved).to_dict()
        except (ValueError, TypeError) as e:
            raise ValueError(f"--resume: {saved} is not a readable run config ({e})") from None
    try:
        cfg = TrainConfig.from_dict({**base, **given})
    except ValueError as e:
        flag = _flag_of(str(e))
        raise ValueError(f"{flag}: {e}" if flag else str(e)) from None
    _resolve(cfg, resume)  # its messages name --resume or the folder
    try:
        cfg.spec()
    except (ValueError, OSError) as e:
        raise ValueError(f"--hyperparams: {e}") from None
    try:
        scene_of(cfg.scene, **(cfg.scene_kwargs or {}))
    except ValueError as e:
        flag = "--scene" if str(e).startswith("scene must be") else "--scene-kwargs"
        raise ValueError(f"{flag}: {e}") from None
    return cfg


if __name__ == "__main__":
    raise SystemExit(main())
