"""Trained policies as controllers: load a model file, apply its observation normalisation.

A model is an SB3 ``.zip`` with a sidecar ``<stem>.sidecar.npz`` beside it holding
the algorithm name, the ``VecNormalize`` observation statistics (mean, var, epsilon,
clip) and the SHA-256 of the zip — a checked ``.npz`` of plain arrays, no pickle (not
a file of SB3's ``VecNormalize.save``, which pickles; it was named
``<stem>.vecnormalize.npz`` before, which is still read when the new name is absent).
:func:`load_policy` returns an object with SB3's ``predict`` that normalises raw
env observations exactly as training did, so ``baselines.scoring.evaluate`` can
score it like any controller.

Loading never unpickles (:func:`load_model`): SB3's zip stores the entries of its
``data`` JSON that are not JSON (spaces, schedules, the policy class, buffers) as
cloudpickle, which runs code when read. Every such entry is rebuilt here from its
readable part or from what the caller knows and handed to SB3 as ``custom_objects``,
so SB3 never reads the pickle; an entry this module does not know is refused. The
network weights are read by ``torch.load(weights_only=True)`` (SB3's own call).
:func:`parse_literal` is the one parser of the restricted literals (RL-Zoo
``policy_kwargs``, ``normalize``) used here and by :mod:`eelenv.training.config`.
"""

from __future__ import annotations

import ast
import io
import json
import math
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ACTIVATIONS", "ALGOS", "BCPolicy", "MAX_LAYERS", "MAX_LAYER_UNITS",
           "NormalizedPolicy", "RECURRENT", "check_policy_kwargs", "default_policy",
           "export_policy", "fold_normalization", "fold_policy_file", "input_layers",
           "load_model", "load_policy", "parse_literal", "replace_policy_state", "shipped_algo",
           "shipped_model", "shipped_model_path", "shipped_policy", "shipped_policy_path",
           "sidecar_path", "SHIPPED_SUFFIX",
           "existing_sidecar", "SIDECAR_SUFFIX", "LEGACY_SIDECAR_SUFFIX"]

#: ``nn.<name>`` activations a ``policy_kwargs`` literal may name (``activation_fn``).
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus",
               "Identity")
_MAX_LITERAL = 10_000  # characters: a hyperparameter literal is a line, not a program
#: The largest hidden layer a policy file or a hyperparameter file may ask for (units;
#: also an LSTM's hidden size and TQC's quantiles), and the most hidden layers (also
#: LSTM layers and critics). The project's networks have at most 256 units and three
#: layers; these bounds keep a crafted ``net_arch`` (``[200000, 200000]``: 160 GB) from
#: being allocated before anything else is checked.
MAX_LAYER_UNITS = 4096
MAX_LAYERS = 16


def _check_layers(value: Any, name: str) -> None:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{name}: a list of layer sizes, got {value!r}")
    if len(value) > MAX_LAYERS:
        raise ValueError(f"{name}: at most {MAX_LAYERS} hidden layers, got {len(value)}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_LAYER_UNITS:
            raise ValueError(f"{name}: each layer has 1 to at most {MAX_LAYER_UNITS} units "
                             f"(a whole number), got {v!r}")


def check_policy_kwargs(pk: Mapping[str, Any], name: str = "policy_kwargs") -> None:
    """The sizes in a policy's ``policy_kwargs`` are bounded: ``net_arch`` a list of
    layer sizes or a mapping ``pi``/``vf``/``qf`` of such lists, each layer 1 to
    :data:`MAX_LAYER_UNITS` units and at most :data:`MAX_LAYERS` layers;
    ``lstm_hidden_size`` and ``n_quantiles`` at most :data:`MAX_LAYER_UNITS`,
    ``n_lstm_layers`` and ``n_critics`` at most :data:`MAX_LAYERS` (all at least 1).
    ``ValueError`` naming ``name.<key>`` otherwise."""
    from .validation import check_int

    if not isinstance(pk, Mapping):
        raise ValueError(f"{name}: a mapping, got {pk!r}")
    arch = pk.get("net_arch")
    if isinstance(arch, Mapping):
        for k, v in arch.items():
            if k not in ("pi", "vf", "qf"):
                raise ValueError(f"{name}.net_arch: keys are 'pi', 'vf' and 'qf', got {k!r}")
            _check_layers(v, f"{name}.net_arch.{k}")
    elif arch is not None:
        _check_layers(arch, f"{name}.net_arch")
    for key, hi in (("lstm_hidden_size", MAX_LAYER_UNITS), ("n_quantiles", MAX_LAYER_UNITS),
                    ("n_lstm_layers", MAX_LAYERS), ("n_critics", MAX_LAYERS)):
        if key in pk:
            v = pk[key]
            if isinstance(v, float):  # an int in a model file; 2.0 is not a size
                raise ValueError(f"{name}.{key} must be a whole number, got {v!r}")
            check_int(v, f"{name}.{key}", 1, hi)


# -- restricted literals ----------------------------------------------------------------
def parse_literal(text: str, key: str) -> Any:
    """The value of the literal ``text`` (the value of configuration key ``key``).

    Nothing is evaluated: the text is parsed by :func:`ast.parse` and its tree read
    node by node. The grammar: numbers (with a sign), strings, booleans, ``None``,
    lists, tuples, ``{"k": v}`` with string keys, ``dict(k=v, ...)``, and
    ``nn.<activation>`` (one of :data:`ACTIVATIONS`, returned as the ``torch.nn``
    class) as the value of an ``activation_fn`` entry only.

    Raises
    ------
    ValueError
        Naming ``key`` and the first construct outside the grammar (a call, a name,
        an attribute, an operator, a comprehension, ...).
    """
    if not isinstance(text, str) or len(text) > _MAX_LITERAL:
        raise ValueError(f"{key} must be a literal string of at most {_MAX_LITERAL} "
                         f"characters, got {str(text)[:80]!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as e:
        raise ValueError(f"{key}: {text[:80]!r} is not a literal ({type(e).__name__})"
                         ) from None
    try:
        return _node_value(tree.body, key, activation=False)
    except RecursionError:
        raise ValueError(f"{key}: {text[:80]!r} is nested too deeply") from None


def _node_value(node: ast.AST, key: str, *, activation: bool) -> Any:
    if isinstance(node, ast.Constant) and (node.value is None or isinstance(
            node.value, (bool, int, float, str))):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)) \
            and isinstance(node.operand, ast.Constant) \
            and type(node.operand.value) in (int, float):
        v = node.operand.value
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.List):
        return [_node_value(e, key, activation=False) for e in node.elts]
    if isinstance(node, ast.Tuple):
        return tuple(_node_value(e, key, activation=False) for e in node.elts)
    if isinstance(node, ast.Dict):
        out: dict[str, Any] = {}
        for k, v in zip(node.keys, node.values):
            if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
                raise ValueError(f"{key}: dict keys must be strings, got "
                                 f"{ast.unparse(k) if k is not None else '**'}")
            out[k.value] = _node_value(v, key, activation=k.value == "activation_fn")
        return out
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
            and node.func.id == "dict" and not node.args \
            and all(kw.arg is not None for kw in node.keywords):
        return {kw.arg: _node_value(kw.value, key, activation=kw.arg == "activation_fn")
                for kw in node.keywords}
    if activation and isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
            and node.value.id == "nn" and node.attr in ACTIVATIONS:
        import torch.nn as nn

        return getattr(nn, node.attr)
    raise ValueError(
        f"{key}: {ast.unparse(node)[:80]!r} is not allowed (nothing is evaluated: only "
        f"numbers, strings, booleans, None, lists, dict(...) and, for activation_fn, "
        f"nn.<{'|'.join(ACTIVATIONS)}>)")


# -- SB3 zips without unpickling ---------------------------------------------------------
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
    Algo = _algo_class(algo)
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

def shipped_policy_path(scene: str = "default") -> Path:
    """Path of the learned policy shipped for ``scene`` (a scene name of
    :mod:`eelenv.tasks`): ``eelenv/data/<algo>_<scene>.zip``, at most one algorithm
    per scene (two is a ``ValueError``).

    Each was trained on its own scene only (a base posture is a different task: the
    default-scene policy loses the forward posture). ``<algo>_<scene>.command.txt``
    beside it holds the commands that made it and its scores. Without one, the PPO
    path is returned, which does not exist (check ``.exists()``).
    """
    import eelenv

    data = Path(eelenv.__file__).resolve().parent / "data"
    found = [data / f"{a}_{scene}.zip" for a in ALGOS if (data / f"{a}_{scene}.zip").exists()]
    if len(found) > 1:
        raise ValueError(f"more than one policy ships for scene {scene!r}: "
                         f"{[p.name for p in found]}")
    return found[0] if found else data / f"ppo_{scene}.zip"


#: The suffix of a shipped learned policy's name (``"sac (shipped)"``): the label of
#: its comparison row.
SHIPPED_SUFFIX = " (shipped)"


def shipped_policy(scene: str, *, name: str | None = None, missing_ok: bool = True) -> Any:
    """The learned policy shipped for the preset ``scene`` (:func:`load_policy`, named
    ``name``, by default ``"<algo> (shipped)"``), or None when none ships for it.

    Without torch or stable-baselines3 (the ``[rl]`` extra): None when ``missing_ok``,
    else the ``ImportError``.
    """
    path = shipped_policy_path(scene)
    if not path.exists():
        return None
    try:
        return load_policy(path, name=name or shipped_algo(path) + SHIPPED_SUFFIX)
    except ImportError:
        if missing_ok:
            return None
        raise


def shipped_model_path(task: str) -> Path:
    """The file of the learned policy shipped for ``task``, a ladder id
    (``"GardenEelGusts-v0"``) or a scene name (``"gusts"``), wherever it is installed;
    ``ValueError`` naming the task when none ships for it."""
    from eelenv.tasks import LADDER, SCENES, rung_of

    if not isinstance(task, str):
        raise ValueError(f"task must be a ladder id or a scene name, got {task!r}")
    scene = task if task in SCENES else rung_of(task).scene
    path = shipped_policy_path(scene)
    if not path.exists():
        shipped = [r.id for r in LADDER if shipped_policy_path(r.scene).exists()]
        raise ValueError(f"task: no learned policy ships for {task!r}; tasks with one: "
                         f"{shipped}")
    return path


def shipped_model(task: str, *, device: str = "cpu") -> Any:
    """The learned policy shipped for ``task`` (a ladder id or a scene name) as its SB3
    model (PPO, SAC, TD3, TQC or RecurrentPPO), acting on the raw observations of
    ``gym.make(task)`` (its normalisation is folded into the weights), ready for
    ``model.predict`` and ``stable_baselines3.common.evaluation.evaluate_policy``.

    Loaded by :func:`load_policy`: nothing in the file is unpickled, and the zip must
    match the SHA-256 its sidecar holds. The file itself is :func:`shipped_model_path`.
    """
    pol = load_policy(shipped_model_path(task), device=device)
    if pol.mean is not None:  # every shipped policy has its normalisation folded in
        raise ValueError(f"task: the policy shipped for {task!r} normalises its "
                         "observations outside the model; load it with load_policy")
    return pol.model


def shipped_algo(path: str | Path) -> str:
    """The algorithm of a policy file, from its sidecar (PPO without one)."""
    from eelenv.io import read_npz

    side = existing_sidecar(path)
    return str(read_npz(side)["algo"]) if side.exists() else "ppo"


#: The sidecar of ``<stem>.zip`` is ``<stem>`` + SIDECAR_SUFFIX; files written before
#: the rename carry LEGACY_SIDECAR_SUFFIX (the same content), read when no new one is there.
SIDECAR_SUFFIX = ".sidecar.npz"
LEGACY_SIDECAR_SUFFIX = ".vecnormalize.npz"


def sidecar_path(model_path: str | Path) -> Path:
    """``<stem>.sidecar.npz`` next to ``<stem>.zip``: where a sidecar is written."""
    p = Path(model_path)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


def existing_sidecar(model_path: str | Path) -> Path:
    """The sidecar to read for ``<stem>.zip``: ``<stem>.sidecar.npz``, else a legacy
    ``<stem>.vecnormalize.npz`` if only that exists, else the new path (absent)."""
    new = sidecar_path(model_path)
    p = Path(model_path)
    old = p.with_name(p.stem + LEGACY_SIDECAR_SUFFIX)
    return old if not new.exists() and old.exists() else new


class NormalizedPolicy:
    """``model.predict`` on ``clip((obs − mean)/sqrt(var + eps), ±clip)``.

    Parameters
    ----------
    model : SB3 algorithm
    mean, var : (obs_dim,) arrays or None
        Observation statistics; None means no normalisation.
    epsilon, clip_obs : float
    name : str
    """

    def __init__(self, model: Any, mean: np.ndarray | None = None,
                 var: np.ndarray | None = None, epsilon: float = 1e-8,
                 clip_obs: float = 10.0, name: str = "ppo") -> None:
        self.model, self.name = model, name
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)
        self.std = None if var is None else np.sqrt(np.asarray(var, dtype=np.float64)
                                                    + epsilon)
        self.clip_obs = float(clip_obs)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.mean is None:
            return obs
        z = np.clip((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs)
        return z.astype(np.float32)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for raw env observations (one (obs_dim,) or a batch (N, obs_dim))."""
        return self.model.predict(self.normalize(obs), state=state,
                                  episode_start=episode_start, deterministic=deterministic)


#: Every algorithm a policy file may hold: stable-baselines3's PPO, SAC, TD3 and
#: sb3-contrib's TQC and RecurrentPPO (an LSTM policy).
ALGOS = ("ppo", "sac", "td3", "tqc", "recurrentppo")
#: Algorithms whose policy carries a state between steps (an LSTM).
RECURRENT = ("recurrentppo",)


def _algo_class(algo: str) -> Any:
    """The SB3 / sb3-contrib class of ``algo`` (one of :data:`ALGOS`)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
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


def export_policy(model: Any, obs_rms: Any, path: str | Path, algo: str,
                  clip_obs: float = 10.0, epsilon: float = 1e-8) -> Path:
    """Write ``path`` (SB3 zip) and its sidecar (algo, observation statistics and the
    zip's SHA-256, as a checked ``.npz``)."""
    from eelenv.io import atomic_write_bytes, atomic_write_npz, sha256_hex

    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"model path must end in .zip, got {path}")
    buf = io.BytesIO()
    model.save(buf)
    payload = buf.getvalue()
    atomic_write_bytes(path, payload)
    arrays: dict[str, Any] = {"algo": np.array(algo), "epsilon": np.array(epsilon),
                              "clip_obs": np.array(clip_obs),
                              "sha256": np.array(sha256_hex(payload))}
    if obs_rms is not None:
        arrays["mean"] = np.asarray(obs_rms.mean, dtype=np.float64)
        arrays["var"] = np.asarray(obs_rms.var, dtype=np.float64)
    atomic_write_npz(sidecar_path(path), arrays)
    return path


def load_policy(path: str | Path, device: str = "cpu", name: str | None = None
                ) -> NormalizedPolicy:
    """A trained model as a controller with SB3's ``predict(obs, state, episode_start,
    deterministic=True)``, applying the saved observation normalisation.

    The zip is read by :func:`load_model`: nothing in it is unpickled (an entry
    edited to carry code, e.g. ``lr_schedule``, is never decoded), and the model is
    for prediction (its training schedules are not restored). The zip must still
    come from a source you trust: its weights and plain settings are what the
    policy does.

    Parameters
    ----------
    path : str or Path
        An SB3 ``.zip``; its sidecar ``<stem>.sidecar.npz`` (written by
        :func:`export_policy`) names the algorithm, holds the statistics and the
        zip's SHA-256. The sidecar and its hash are required (every shipped policy
        has them): a zip without them is refused, not loaded unchecked.

    Notes
    -----
    The sidecar's entries are checked before they are used: ``algo`` one of
    :data:`ALGOS`; ``epsilon`` positive and finite; ``clip_obs`` positive (``inf``:
    no clip, as in a folded policy); ``mean`` and ``var`` together or not at all,
    finite, of the model's observation shape, ``var`` ≥ 0. In the zip, every
    ``.pth`` entry must read as plain tensors, and the network's sizes are bounded
    (:func:`check_policy_kwargs`: at most :data:`MAX_LAYERS` hidden layers of at most
    :data:`MAX_LAYER_UNITS` units) before anything is allocated.

    Raises
    ------
    ValueError
        Naming the file and the entry: missing, no sidecar or no hash, damaged (the
        hash differs), an entry out of its range or of the wrong shape, pickled
        weights, a network larger than the bounds, or not a model this loads.
    """
    from eelenv.io import read_npz, sha256_hex

    path = Path(path)
    if not path.exists():
        raise ValueError(f"policy file {path} does not exist")
    data = path.read_bytes()
    side = existing_sidecar(path)
    if not side.exists():
        raise ValueError(f"{path}: no sidecar {side.name} beside it (it names the algorithm "
                         f"and holds the zip's SHA-256, which is required; write both with "
                         f"eelenv.policies.export_policy)")
    z = read_npz(side)
    algo = _side_text(z, "algo", side)
    if algo not in ALGOS:
        raise ValueError(f"{side}: algo must be one of {ALGOS}, got {algo!r}")
    if "sha256" not in z:
        raise ValueError(f"{side}: no entry 'sha256' (the SHA-256 of {path.name}, required: "
                         f"an unchecked zip is not loaded)")
    if _side_text(z, "sha256", side) != sha256_hex(data):
        raise ValueError(f"{path}: its SHA-256 differs from the one in {side.name} "
                         f"(damaged, or not the file exported with it)")
    eps = _side_real(z, "epsilon", side)
    clip = _side_real(z, "clip_obs", side)
    if not (math.isfinite(eps) and eps > 0):
        raise ValueError(f"{side}: epsilon must be a positive finite number, got {eps!r}")
    if not clip > 0:  # +inf: nothing clipped (a folded policy)
        raise ValueError(f"{side}: clip_obs must be positive (or inf), got {clip!r}")
    if ("mean" in z) != ("var" in z):
        raise ValueError(f"{side}: mean and var come together, got only "
                         f"{'mean' if 'mean' in z else 'var'}")
    model = load_model(data, algo, device=device, label=str(path))
    mean = var = None
    if "mean" in z:
        shape = tuple(model.observation_space.shape)
        mean, var = z["mean"], z["var"]
        for key, a in (("mean", mean), ("var", var)):
            if a.dtype.kind not in "fiu" or a.shape != shape:
                raise ValueError(f"{side}: {key} must be numbers of the model's observation "
                                 f"shape {shape}, got {a.dtype} of shape {a.shape}")
            if not np.isfinite(a).all():
                raise ValueError(f"{side}: {key} holds NaN or infinite values")
        if (var < 0).any():
            raise ValueError(f"{side}: var must be non-negative, got {float(var.min())!r}")
    return NormalizedPolicy(model, mean, var, epsilon=eps, clip_obs=clip,
                            name=name or path.stem)


def _side_text(z: Mapping[str, np.ndarray], key: str, side: Path) -> str:
    """A sidecar's text entry (a 0-d string array)."""
    if key not in z:
        raise ValueError(f"{side}: no entry {key!r}")
    a = z[key]
    if a.shape != () or a.dtype.kind != "U":
        raise ValueError(f"{side}: {key} must be a text, got {a.dtype} of shape {a.shape}")
    return str(a)


def _side_real(z: Mapping[str, np.ndarray], key: str, side: Path) -> float:
    """A sidecar's number (a 0-d numeric array; NaN is refused)."""
    if key not in z:
        raise ValueError(f"{side}: no entry {key!r}")
    a = z[key]
    if a.shape != () or a.dtype.kind not in "fiu" or math.isnan(float(a)):
        got = repr(a.item()) if a.size == 1 else f"an array of shape {a.shape}"
        raise ValueError(f"{side}: {key} must be a number, got {got}")
    return float(a)


# -- the observation normalisation folded into the network ---------------------------
def _first_linear(seq: Any) -> Any:
    """The first ``nn.Linear`` of a ``nn.Sequential`` (None when it has none)."""
    import torch.nn as nn

    return next((m for m in seq if isinstance(m, nn.Linear)), None)


def input_layers(model: Any, algo: str) -> list[Any]:
    """The layers of ``model`` that read the observation: ``nn.Linear`` (the
    observation is their first ``obs_dim`` inputs; a critic's next inputs are the
    action) or ``nn.LSTM``. Every feature extractor must be SB3's
    ``FlattenExtractor`` (the observation passed on unchanged), else ``ValueError``."""
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    p = model.policy
    for name, m in p.named_modules():
        if name.endswith("features_extractor") and not isinstance(m, FlattenExtractor):
            raise ValueError(f"{name} is {type(m).__name__}; only FlattenExtractor "
                             f"policies can have their normalisation folded")
    if algo == "ppo":
        ex = p.mlp_extractor
        return [_first_linear(ex.policy_net) or p.action_net,
                _first_linear(ex.value_net) or p.value_net]
    if algo == "recurrentppo":
        return [m for m in (p.lstm_actor, p.lstm_critic, p.critic) if m is not None]
    sde = getattr(p, "use_sde", False) or getattr(getattr(p, "actor", None), "use_sde", False)
    if sde and algo in ("ppo", "sac", "tqc") and not (
            _first_linear(p.mlp_extractor.policy_net) if algo == "ppo"
            else _first_linear(p.actor.latent_pi)):
        raise ValueError(f"a {algo} policy with gSDE and no hidden actor layer: its noise "
                         f"features are the observation itself, which folding would change")
    if algo in ("sac", "tqc"):
        a = p.actor
        first = _first_linear(a.latent_pi)
        layers = [first] if first is not None else [_first_linear(a.mu) if isinstance(
            a.mu, torch.nn.Sequential) else a.mu, a.log_std]
    elif algo == "td3":
        layers = [_first_linear(p.actor.mu), _first_linear(p.actor_target.mu)]
    else:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    for critic in (p.critic, p.critic_target):
        layers += [_first_linear(q) for q in critic.q_networks]
    return layers


def fold_normalization(model: Any, algo: str, mean: np.ndarray, var: np.ndarray,
                       epsilon: float = 1e-8) -> None:
    """Fold VecNormalize's ``z = (obs − μ)/σ``, σ = sqrt(var + ε), into the layers that
    read the observation (:func:`input_layers`), in place: for each, on its first
    ``obs_dim`` input columns, ``W ← W/σ`` and ``b ← b − W μ/σ`` (an LSTM's input
    weights and input bias alike). The model then acts on raw observations as it
    acted on normalised ones, except where VecNormalize's clip (|z| ≤ clip_obs)
    would have bound, which folding cannot reproduce (count those steps).
    """
    import torch

    mean = np.asarray(mean, dtype=np.float64)
    std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
    d = mean.shape[0]
    if mean.shape != (d,) or std.shape != (d,) or not (np.isfinite(mean).all()
                                                       and np.isfinite(std).all()):
        raise ValueError(f"mean and var must be finite arrays of one shape, got "
                         f"{mean.shape} and {std.shape}")
    k = int(np.prod(model.action_space.shape))
    with torch.no_grad():
        for layer in input_layers(model, algo):
            pairs = ([(layer.weight_ih_l0, layer.bias_ih_l0)] if isinstance(
                layer, torch.nn.LSTM) else [(layer.weight, layer.bias)])
            for W, b in pairs:
                if W.shape[1] not in (d, d + k):  # an actor's or a critic's (obs, action)
                    raise ValueError(f"mean: {d} statistics, but a layer reading the "
                                     f"observation has {W.shape[1]} inputs (observation "
                                     f"{d}, or {d + k} with the action)")
                s = torch.as_tensor(std, dtype=W.dtype)
                m = torch.as_tensor(mean, dtype=W.dtype)
                Wo = W[:, :d] / s
                b -= Wo @ m
                W[:, :d] = Wo


def replace_policy_state(zip_bytes: bytes, state_dict: Mapping[str, Any],
                         label: str = "model") -> bytes:
    """An SB3 zip with its ``policy.pth`` replaced by ``state_dict`` (``torch.save``);
    every other entry, SB3's ``data`` included, copied byte for byte, so stock
    ``Algo.load`` still reads it."""
    import torch

    with zipfile.ZipFile(io.BytesIO(zip_bytes)) as z:
        entries = {info.filename: z.read(info) for info in z.infolist()}
    if "policy.pth" not in entries:
        raise ValueError(f"{label}: no policy.pth in the zip")
    buf = io.BytesIO()
    torch.save(dict(state_dict), buf)
    entries["policy.pth"] = buf.getvalue()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, payload in entries.items():
            z.writestr(name, payload)
    return out.getvalue()


def fold_policy_file(src: str | Path, dst: str | Path) -> Path:
    """Write ``dst``: the policy ``src`` (with its sidecar, :func:`export_policy`) with
    the observation normalisation folded into its weights, so that stock SB3 loads it
    and acts on the env's raw observations (``PPO.load(dst)``, ``SAC.load(dst)``, …).

    Only ``policy.pth`` in the zip is rewritten; every other entry is copied byte for
    byte. The new sidecar names the algorithm, holds the zip's SHA-256, no statistics
    (nothing left to apply) and ``folded_clip_obs``, the clip that no longer applies.
    """

    from eelenv.io import atomic_write_bytes, atomic_write_npz, read_npz, sha256_hex

    src, dst = Path(src), Path(dst)
    if dst.suffix != ".zip":
        raise ValueError(f"dst must end in .zip, got {dst}")
    pol = load_policy(src)
    if pol.mean is None:
        raise ValueError(f"{src}: its sidecar holds no observation statistics to fold")
    side = read_npz(existing_sidecar(src))
    algo = str(side["algo"])
    fold_normalization(pol.model, algo, pol.mean, np.asarray(side["var"]),
                       float(side["epsilon"]))
    payload = replace_policy_state(src.read_bytes(), pol.model.policy.state_dict(),
                                   label=str(src))
    atomic_write_bytes(dst, payload)
    atomic_write_npz(sidecar_path(dst), {
        "algo": np.array(algo), "epsilon": np.array(float(side["epsilon"])),
        "clip_obs": np.array(math.inf), "folded_clip_obs": np.array(float(side["clip_obs"])),
        "sha256": np.array(sha256_hex(payload))})
    return dst


# -- behaviour cloning (NumPy inference; fitted by eelenv.training.bc) ---------------
class BCPolicy:
    """A cloned policy: ``a = clip(W_L … tanh(W_1 z + b_1) … + b_L, ±1)``.

    The input is the last ``history`` observations, newest first,
    h_t = (o_t, o_{t−1}, …, o_{t−k+1}) with o_j = o_0 for j < 0 (the episode's first
    observation repeated), standardised: z = (h_t − mean)/std. With ``history`` 1 the
    policy is memoryless; otherwise ``predict`` carries the window as its state (SB3's
    ``state``/``episode_start``), as :func:`eelenv.baselines.scoring.evaluate` passes it.

    Parameters
    ----------
    mean, std : ndarray (history · obs_dim,)
        Statistics of the stacked input.
    weights, biases : lists of ndarray
        Layer ℓ maps R^{d_ℓ} → R^{d_{ℓ+1}} as ``x @ weights[ℓ] + biases[ℓ]``; tanh
        between layers (none after the last; no hidden layer: a linear law).
    name : str
    history : int
        Observations in the input window (≥ 1).
    """

    def __init__(self, mean: np.ndarray, std: np.ndarray, weights: list[np.ndarray],
                 biases: list[np.ndarray], name: str = "bc", history: int = 1) -> None:
        if len(weights) != len(biases) or not weights:
            raise ValueError("weights and biases must be non-empty lists of equal length")
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) \
                or history < 1:
            raise ValueError(f"history must be a positive integer, got {history!r}")
        _check_bc({"mean": mean, "std": std,
                   **{f"weights[{i}]": w for i, w in enumerate(weights)},
                   **{f"biases[{i}]": b for i, b in enumerate(biases)}},
                  len(weights), int(history), "", w="weights[{}]", b="biases[{}]")
        self.history = int(history)
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.asarray(std, dtype=np.float64)
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        self.name = name

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = (np.atleast_2d(np.asarray(obs, dtype=np.float64)) - self.mean) / self.std
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = x @ w + b
            if i < len(self.weights) - 1:
                x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's signature; ``state`` is the (N, history, obs_dim) window, reset to the
        current observation where ``episode_start`` is True (or ``state`` is None)."""
        o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        if self.history == 1:
            a = self.act(o)
            return (a[0] if np.ndim(obs) == 1 else a).astype(np.float32), None
        N = o.shape[0]
        # SB3's convention: episode_start None means no copy starts (only state None resets)
        starts = (np.ones(N, dtype=bool) if state is None
                  else np.zeros(N, dtype=bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, dtype=bool), (N,)))
        if state is None:
            window = np.repeat(o[:, None, :], self.history, axis=1)
        else:
            window = np.concatenate([o[:, None, :], np.asarray(state)[:, :-1]], axis=1)
            window[starts] = o[starts, None, :]
        a = self.act(window.reshape(N, -1))
        return (a[0] if np.ndim(obs) == 1 else a).astype(np.float32), window

    def save(self, path: str | Path) -> Path:
        from eelenv.io import atomic_write_npz

        arrays = {"mean": self.mean, "std": self.std, "layers": np.array(len(self.weights)),
                  "history": np.array(self.history)}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        atomic_write_npz(Path(path), arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> BCPolicy:
        """Read a policy written by :meth:`save` (hash checked; plain arrays only)."""
        from eelenv.io import read_npz

        from .validation import check_int

        z = read_npz(Path(path))
        where = f"{path}: "
        for key in ("layers", "mean", "std"):
            if key not in z:
                raise ValueError(f"{where}{key} missing (not a BC policy file)")
        counts = {}
        for key in ("layers", "history"):
            a = z.get(key, np.array(1))
            if a.shape != () or a.dtype.kind not in "iu":
                raise ValueError(f"{where}{key} must be a whole number, got {a!r}")
            counts[key] = check_int(a.item(), f"{where}{key}", 1,
                                    MAX_LAYERS + 1 if key == "layers" else None)
        layers = counts["layers"]
        for key in sorted(z):
            m = re.fullmatch(r"[wb](\d+)", key)
            if key not in ("layers", "history", "mean", "std") and (
                    m is None or int(m.group(1)) >= layers):
                raise ValueError(f"{where}layers is {layers}, but the file holds {key!r}")
        for i in range(layers):
            for key in (f"w{i}", f"b{i}"):
                if key not in z:
                    raise ValueError(f"{where}layers is {layers}, but {key} is missing")
        _check_bc(z, layers, counts["history"], where)
        return cls(z["mean"], z["std"], [z[f"w{i}"] for i in range(layers)],
                   [z[f"b{i}"] for i in range(layers)], name=name or Path(path).stem,
                   history=counts["history"])


def _check_bc(arrays: Mapping[str, Any], layers: int, history: int, where: str, *,
              w: str = "w{}", b: str = "b{}") -> None:
    """A BC policy's arrays (named ``mean``, ``std``, ``w.format(i)``, ``b.format(i)``)
    are finite numbers that chain: mean and std (d,), std > 0, layer i's weights
    (d_i, d_i+1) and bias (d_i+1,), d_0 = d a multiple of ``history``, each layer at
    most :data:`MAX_LAYER_UNITS` wide; ``ValueError`` naming ``where`` and the entry."""
    names = ["mean", "std", *(n.format(i) for i in range(layers) for n in (w, b))]
    got = {}
    for key in names:
        try:
            a = np.asarray(arrays[key])
        except (TypeError, ValueError):
            raise ValueError(f"{where}{key} must be an array of numbers") from None
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{where}{key} must be numbers, got {a.dtype}")
        if not np.isfinite(a).all():
            raise ValueError(f"{where}{key} holds NaN or infinite values")
        got[key] = a
    w0 = got[w.format(0)]
    if w0.ndim != 2:
        raise ValueError(f"{where}{w.format(0)} must be a 2-D array, got shape {w0.shape}")
    d = w0.shape[0]
    for key in ("mean", "std"):
        if got[key].shape != (d,):
            raise ValueError(f"{where}{key} has shape {got[key].shape}, but "
                             f"{w.format(0)} reads {d} inputs")
    if (got["std"] <= 0).any():
        raise ValueError(f"{where}std must be positive (it divides the input), got "
                         f"{float(got['std'].min())!r}")
    if d % history:
        raise ValueError(f"{where}history {history} does not divide the input size {d}")
    rows = d
    for i in range(layers):
        wi, bi = got[w.format(i)], got[b.format(i)]
        if wi.ndim != 2 or wi.shape[0] != rows:
            raise ValueError(f"{where}{w.format(i)} has shape {wi.shape}, expected "
                             f"({rows}, n): layer {i} reads {rows} inputs")
        if wi.shape[1] > MAX_LAYER_UNITS or wi.shape[1] < 1:
            raise ValueError(f"{where}{w.format(i)}: each layer has 1 to at most "
                             f"{MAX_LAYER_UNITS} units, got {wi.shape[1]}")
        if bi.shape != (wi.shape[1],):
            raise ValueError(f"{where}{b.format(i)} has shape {bi.shape}, expected "
                             f"({wi.shape[1]},)")
        rows = wi.shape[1]
