"""SB3 and sb3-contrib model zips loaded without unpickling.

SB3's zip stores the entries of its ``data`` JSON that are not JSON (spaces,
schedules, the policy class, buffers) as cloudpickle, which runs code when read.
:func:`load_model` rebuilds every such entry from its readable part or from what the
caller knows and hands it to SB3 as ``custom_objects``, so SB3 never reads the
pickle; an entry this module does not know is refused. The network weights are read
by ``torch.load(weights_only=True)`` (SB3's own call) after :func:`_check_tensors`
has seen that they are plain tensors.
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..validation import check_choice
from .literals import check_policy_kwargs, parse_literal

#: Every algorithm a policy file may hold: stable-baselines3's PPO, SAC, TD3 and
#: sb3-contrib's TQC and RecurrentPPO (an LSTM policy).
ALGOS = ("ppo", "sac", "td3", "tqc", "recurrentppo")
#: Algorithms whose policy carries a state between steps (an LSTM).
RECURRENT = ("recurrentppo",)


def algo_class(algo: str) -> Any:
    """The SB3 / sb3-contrib class of ``algo`` (one of :data:`ALGOS`)."""
    check_choice(algo, "algo", ALGOS)
    if algo in ("ppo", "sac", "td3"):
        import stable_baselines3 as sb3

        return getattr(sb3, algo.upper())
    try:
        import sb3_contrib
    except ImportError:
        raise ValueError(f"algo {algo!r} needs sb3-contrib (pip install 'eelenv[rl]')"
                         ) from None
    return {"tqc": sb3_contrib.TQC, "recurrentppo": sb3_contrib.RecurrentPPO}[algo]


def default_policy(algo: str) -> str:
    """The policy alias of ``algo`` (an MLP; an LSTM for RecurrentPPO)."""
    return "MlpLstmPolicy" if algo in RECURRENT else "MlpPolicy"


class _NotRestored:
    """Stands in for a schedule that a file stores only as pickled code.

    SB3 calls a learning-rate schedule once at progress 1 to build the optimiser
    (whose saved state then overwrites that rate); any later call means someone is
    training a model loaded for prediction, which fails here, visibly."""

    def __init__(self, key: str, label: str) -> None:
        self.key, self.label = key, label

    def __call__(self, progress_remaining: float) -> float:
        if progress_remaining == 1:
            return 0.0
        raise RuntimeError(f"{self.key} of {self.label} was not loaded (the file stores it "
                           f"as code, which is never unpickled): this model predicts only; "
                           f"resume training from the run's checkpoint instead")

    def __repr__(self) -> str:
        return f"_NotRestored({self.key!r})"


_CLASS_REPR = re.compile(r"<class '([\w.]+)'>")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*(?:e[-+]?\d+)?|\.\d+(?:e[-+]?\d+)?|inf|nan)")


def _entry_class(entry: Mapping[str, Any], expected: type, key: str, label: str) -> type:
    """``expected`` if the readable part of a pickled class entry names it."""
    init = str(entry.get("__init__", ""))
    if entry.get("__module__") != expected.__module__ or \
            f"{expected.__qualname__}.__init__" not in init:
        mod = entry.get("__module__")
        raise ValueError(f"{label}: entry {key!r} names a class of module {mod!r}, not "
                         f"{expected.__module__}.{expected.__qualname__}; refusing it")
    return expected


def _entry_box(entry: Mapping[str, Any], key: str, label: str) -> Any:
    """A ``gymnasium.spaces.Box`` from the readable part of a pickled Box entry."""
    from gymnasium import spaces

    try:
        if entry.get(":type:") != "<class 'gymnasium.spaces.box.Box'>":
            raise ValueError(f"type {entry.get(':type:')!r}")
        shape = tuple(parse_literal(str(entry["_shape"]), key))
        dtype = np.dtype(str(entry["dtype"]))
        if dtype not in (np.float32, np.float64) or not all(
                isinstance(d, int) and d > 0 for d in shape):
            raise ValueError(f"dtype {dtype}, shape {shape}")
        bounds = []
        for side in ("low", "high"):
            text = str(entry[side])
            if "..." in text:
                raise ValueError(f"{side} is abbreviated")
            vals = np.array([float(v) for v in _NUMBER.findall(text)])
            if vals.size != math.prod(shape):
                raise ValueError(f"{side} has {vals.size} values for shape {shape}")
            bounds.append(vals.reshape(shape).astype(dtype))
        return spaces.Box(bounds[0], bounds[1], shape, dtype)
    except (KeyError, ValueError, TypeError) as e:
        raise ValueError(f"{label}: cannot rebuild the space {key!r} from its readable "
                         f"part ({e}); refusing to unpickle it") from None


def _entry_policy_kwargs(entry: Mapping[str, Any], label: str) -> dict[str, Any]:
    """``policy_kwargs`` from the ``repr`` of each value SB3 writes beside the pickle."""
    if entry.get(":type:") != "<class 'dict'>":
        raise ValueError(f"{label}: policy_kwargs of type {entry.get(':type:')!r}; refusing it")
    out: dict[str, Any] = {}
    for k, text in entry.items():
        if k.startswith(":"):
            continue
        text = str(text)
        m = _CLASS_REPR.fullmatch(text)
        if k == "activation_fn" and m and m.group(1).startswith("torch.nn.modules."):
            text = "nn." + m.group(1).rsplit(".", 1)[1]
            out[k] = parse_literal(f"dict(activation_fn={text})", f"policy_kwargs.{k}")[k]
        else:
            out[k] = parse_literal(text, f"{label}: policy_kwargs.{k}")
    return out


def _rebuilt(key: str, entry: Mapping[str, Any], Algo: Any, label: str) -> Any:
    """A pickled entry of an SB3 ``data`` JSON rebuilt without unpickling it."""
    from collections import deque

    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    if key == "policy_class":
        alias = "MlpLstmPolicy" if "MlpLstmPolicy" in Algo.policy_aliases else "MlpPolicy"
        return _entry_class(entry, Algo.policy_aliases[alias], key, label)
    if key == "target_entropy":
        # TQC stores it only as a pickle. A prediction never uses it; a resumed run
        # passes its YAML's value in ``replace``. "auto" (−dim a, TQC's default) is
        # resolved in load_model, which knows the action space.
        return "auto"
    if key == "action_noise":
        return None  # a prediction needs no exploration noise; training passes its own
    if key == "rollout_buffer_class":
        return _entry_class(entry, RolloutBuffer, key, label)
    if key == "replay_buffer_class":
        return _entry_class(entry, ReplayBuffer, key, label)
    if key == "policy_kwargs":
        return _entry_policy_kwargs(entry, label)
    if key in ("observation_space", "action_space"):
        return _entry_box(entry, key, label)
    if key in ("lr_schedule", "learning_rate", "clip_range", "clip_range_vf"):
        return _NotRestored(key, label)
    if key in ("_last_obs", "_last_original_obs", "_last_episode_starts"):
        return None  # the rollout state: a training checkpoint restores it from arrays
    if key in ("ep_info_buffer", "ep_success_buffer"):
        return deque(maxlen=100)
    if key == "train_freq":
        return TrainFreq(1, TrainFrequencyUnit.STEP)
    raise ValueError(f"{label}: entry {key!r} is stored as a pickle, which this loader "
                     f"does not rebuild and never unpickles; refusing the file")


def load_model(source: str | Path | bytes, algo: str, *, env: Any = None,
               device: str = "cpu", replace: Mapping[str, Any] | None = None,
               label: str | None = None, **kwargs: Any) -> Any:
    """Load an SB3 ``.zip`` (PPO or SAC) without unpickling anything from it.

    SB3's ``load`` would ``cloudpickle.loads`` every entry of the zip's ``data``
    JSON that is marked ``:serialized:`` — code runs. Here every such entry is
    passed to SB3 as ``custom_objects`` (SB3 then never decodes it): the value in
    ``replace`` if given, else one rebuilt from the entry's readable part (the
    policy and buffer classes, checked by module and name; the Box spaces from
    their printed bounds; ``policy_kwargs`` from the printed values by
    :func:`parse_literal`); schedules become a stand-in that refuses training
    (:class:`_NotRestored`) and the rollout state is left empty. Any other pickled
    entry is refused. The weights are read by ``torch.load(weights_only=True)``.

    Trust: no code from the file runs, but its plain JSON entries still become the
    model's attributes and its weights its behaviour; load policies whose origin
    you know.

    Parameters
    ----------
    source : path or bytes
        The zip file (or its content).
    algo : {"ppo", "sac"}
    env : VecEnv, optional
        Passed to SB3 (spaces are checked against it).
    replace : mapping, optional
        Values for pickled entries (a training checkpoint passes its spaces,
        schedules, rollout state and episode buffers).
    label : str, optional
        How errors name the file.
    **kwargs
        Passed to ``Algo.load``.

    Raises
    ------
    ValueError
        Not a zip, no readable ``data``, an unknown pickled entry, or an entry whose
        readable part does not describe what it should; naming the file and entry.
    """
    Algo = algo_class(algo)
    label = label or (str(source) if not isinstance(source, bytes) else "model")
    data = source if isinstance(source, bytes) else Path(source).read_bytes()
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            entries = json.loads(z.read("data").decode())
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, json.JSONDecodeError,
            OSError, EOFError) as e:
        raise ValueError(f"{label}: not an SB3 model zip ({type(e).__name__}: {e})") from None
    if not isinstance(entries, dict):
        raise ValueError(f"{label}: its data entry is not a JSON object")
    given = dict(replace or {})
    custom: dict[str, Any] = {}
    for key, entry in entries.items():
        if isinstance(entry, dict) and ":serialized:" in entry:
            custom[key] = given[key] if key in given else _rebuilt(key, entry, Algo, label)
    custom.update({k: v for k, v in given.items() if k in entries})
    if custom.get("target_entropy") == "auto":  # TQC computes it from the env it may lack
        custom["target_entropy"] = -float(np.prod(custom["action_space"].shape))
    pk = custom["policy_kwargs"] if "policy_kwargs" in custom else entries.get("policy_kwargs")
    if pk is not None:  # plain JSON or rebuilt: checked before SB3 allocates the network
        try:
            check_policy_kwargs(pk)
        except ValueError as e:
            raise ValueError(f"{label}: {e}") from None
    _check_tensors(data, label)
    try:
        return Algo.load(io.BytesIO(data), env=env, device=device, custom_objects=custom,
                         **kwargs)
    except RuntimeError as e:  # torch: weights that do not fit the policy the file names
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{label}: its weights do not fit its policy ({first})") from None


def _check_tensors(data: bytes, label: str) -> None:
    """Every ``.pth`` entry of an SB3 zip reads as plain tensors
    (``torch.load(weights_only=True)``, as SB3 reads them), else ``ValueError`` naming
    the entry. A file holding pickled objects is refused, never loaded with
    ``weights_only=False``."""
    import pickle

    import torch

    with zipfile.ZipFile(io.BytesIO(data)) as z:
        for name in z.namelist():
            if not name.endswith(".pth"):
                continue
            try:
                obj = torch.load(io.BytesIO(z.read(name)), map_location="cpu",
                                 weights_only=True)
            except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, KeyError,
                    AttributeError, zipfile.BadZipFile) as e:
                raise ValueError(f"{label}: {name} is not plain tensors (a weights-only read "
                                 f"refused it: {type(e).__name__}); this loader never "
                                 f"unpickles objects, refusing the file") from None
            for key, t in _tensors(obj, name):
                if t.is_floating_point() and not bool(torch.isfinite(t).all()):
                    raise ValueError(f"{label}: {key} holds NaN or infinite values")


def _tensors(obj: Any, name: str) -> Any:
    """(name, tensor) of every tensor in a ``torch.load`` result (nested dicts/lists)."""
    import torch

    if isinstance(obj, torch.Tensor):
        yield name, obj
    elif isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from _tensors(v, f"{name}[{k!r}]")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _tensors(v, f"{name}[{i}]")
