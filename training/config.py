"""One typed config per training run, and RL-Zoo-format hyperparameter YAML.

The hyperparameters live in ``training/hyperparams/{algo}.yml`` under the env id
key, exactly as RL Zoo reads them (``python -m rl_zoo3.train --algo ppo --env
GardenEel-v1 --gym-packages eelenv``): besides the algorithm's own keyword
arguments, the Zoo keys ``n_envs``, ``n_timesteps``, ``policy`` and ``normalize``
(a bool or a dict literal for ``VecNormalize``), ``policy_kwargs`` (a dict literal,
activations written ``nn.Tanh``), and schedules ``"lin_3e-4"``.
:func:`parse_zoo` turns such an entry into an :class:`AlgoSpec` the way the Zoo's
``ExperimentManager`` does, so what trains here is what trains there.

Nothing in a YAML file is evaluated. The Zoo ``eval``s ``normalize`` and
``policy_kwargs``; here they are parsed (:func:`eelenv.policies.parse_literal`) in a restricted
grammar: numbers, strings, booleans, ``None``, lists, tuples, ``{...}`` and
``dict(key=value, ...)``, and, as the value of ``activation_fn`` only,
``nn.<name>`` for the activations in :data:`ACTIVATIONS`. Anything else (a call,
an attribute, a name, an operator) is a ``ValueError`` naming the key.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

from eelenv.policies import ACTIVATIONS, parse_literal

__all__ = ["ACTIVATIONS", "ENV_ID", "HYPERPARAMS_DIR", "AlgoSpec", "TrainConfig",
           "hyperparams_key", "inside", "load_hyperparams", "parse_literal", "parse_zoo",
           "record_name"]

from eelenv.envs.registration import ENV_ID  # the one definition of the id

HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")
from .algos import ALGOS, default_policy  # noqa: E402 - after the id

#: Zoo keys that are not keyword arguments of the algorithm.
_ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_wrapper", "callback",
             "vec_env_wrapper", "frame_stack", "noise_type", "noise_std")
#: Zoo schedule keys ("lin_<value>" strings become linear schedules).
_SCHEDULES = ("learning_rate", "clip_range", "clip_range_vf")
#: ``VecNormalize`` keyword arguments a ``normalize`` literal may set, and their types.
_NORMALIZE_KEYS: dict[str, tuple[type, ...]] = {
    "norm_obs": (bool,), "norm_reward": (bool,), "clip_obs": (int, float),
    "clip_reward": (int, float), "gamma": (int, float), "epsilon": (int, float)}


def _parse_normalize(value: Any) -> dict[str, Any] | None:
    """``normalize``: a bool, or a literal ``dict(norm_obs=..., ...)`` of VecNormalize
    keywords (:data:`_NORMALIZE_KEYS`)."""
    if isinstance(value, bool):
        return {} if value else None
    if not isinstance(value, str):
        raise ValueError(f"normalize must be a bool or a dict literal, got {value!r}")
    norm = parse_literal(value, "normalize")
    if not isinstance(norm, dict):
        raise ValueError(f"normalize must be a bool or a dict literal, got {value!r}")
    for k, v in norm.items():
        types = _NORMALIZE_KEYS.get(k)
        if types is None:
            raise ValueError(f"normalize: unsupported VecNormalize keyword {k!r} "
                             f"(supported: {sorted(_NORMALIZE_KEYS)})")
        if not isinstance(v, types) or (bool not in types and isinstance(v, bool)):
            raise ValueError(f"normalize: {k} must be {' or '.join(t.__name__ for t in types)}"
                             f", got {v!r}")
    return norm


def _check_plain(value: Any, key: str) -> None:
    """A YAML value given as a mapping or list holds plain data only."""
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{key}: keys must be strings, got {k!r}")
            _check_plain(v, f"{key}.{k}")
    elif isinstance(value, (list, tuple)):
        for v in value:
            _check_plain(v, key)
    elif not (value is None or isinstance(value, (bool, int, float, str))):
        raise ValueError(f"{key}: unsupported value {value!r}")


@dataclass(frozen=True, kw_only=True)
class AlgoSpec:
    """A parsed hyperparameter entry: what the Zoo would build.

    ``kwargs`` go straight to ``PPO(policy, env, **kwargs)`` (or SAC);
    ``normalize`` is None (no ``VecNormalize``) or its keyword arguments;
    ``action_noise`` is None or the Zoo's ``noise_type``/``noise_std`` (TD3, TQC:
    ``{"type": "normal", "std": σ}``, built as ``NormalActionNoise(0, σ)``);
    ``key`` the YAML entry it came from.
    """

    algo: str
    policy: str
    n_envs: int
    n_timesteps: int
    normalize: dict[str, Any] | None
    kwargs: dict[str, Any]
    action_noise: dict[str, Any] | None = None
    key: str = ENV_ID


def load_hyperparams(algo: str, env_id: str = ENV_ID, path: str | Path | None = None
                     ) -> dict[str, Any]:
    """The raw YAML entry ``env_id`` of ``hyperparams/{algo}.yml`` (or ``path``)."""
    import yaml

    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    p = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        with open(p) as f:
            doc = yaml.safe_load(f)  # plain YAML types only: no tags that build objects
    except OSError as e:
        raise ValueError(f"cannot read {p} ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{p} is not valid YAML ({' '.join(str(e).split())})") from None
    if not isinstance(doc, dict) or env_id not in doc:
        raise ValueError(f"{p} has no entry {env_id!r}")
    return dict(doc[env_id])


def _linear(initial: float) -> Any:
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def parse_zoo(raw: dict[str, Any], algo: str = "ppo") -> AlgoSpec:
    """Preprocess a Zoo entry as ``rl_zoo3.exp_manager`` does.

    Raises ``ValueError`` for keys this project does not support (Zoo wrappers and
    callbacks) and for values of the wrong type, naming the key.
    """
    hp = dict(raw)
    for key in ("env_wrapper", "callback", "vec_env_wrapper", "frame_stack"):
        if key in hp:
            raise ValueError(f"hyperparameter {key!r} is not supported here")
    n_envs = hp.pop("n_envs", 1)
    n_timesteps = hp.pop("n_timesteps", 1_000_000)
    want = default_policy(algo) if algo in ALGOS else "MlpPolicy"
    policy = hp.pop("policy", want)
    if policy != want:  # what the loaders rebuild (the observations are a Box)
        raise ValueError(f"policy must be {want!r} for {algo}, got {policy!r}")
    noise = None
    if "noise_type" in hp or "noise_std" in hp:  # the Zoo's action noise (TD3, TQC, SAC)
        kind, std = hp.pop("noise_type", "normal"), hp.pop("noise_std", 0.1)
        if kind != "normal":
            raise ValueError(f"noise_type: only 'normal', got {kind!r}")
        if isinstance(std, bool) or not isinstance(std, (int, float)) or not std > 0:
            raise ValueError(f"noise_std must be a positive number, got {std!r}")
        noise = {"type": kind, "std": float(std)}
    for key, value in (("n_envs", n_envs), ("n_timesteps", n_timesteps)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 1 \
                or not float(value).is_integer():
            raise ValueError(f"{key} must be a positive integer, got {value!r}")
    norm = _parse_normalize(hp.pop("normalize", False))
    if norm is not None and "gamma" in hp:
        norm["gamma"] = hp["gamma"]  # the Zoo discounts normalised returns with gamma
    for key, value in hp.items():
        if key != "policy_kwargs":
            _check_plain(value, key)
    pk = hp.get("policy_kwargs")
    if isinstance(pk, str):
        hp["policy_kwargs"] = pk = parse_literal(pk, "policy_kwargs")
    if pk is not None:
        if not isinstance(pk, dict):
            raise ValueError(f"policy_kwargs must be a dict literal, got {pk!r}")
        if not isinstance(raw.get("policy_kwargs"), str):
            _check_plain(pk, "policy_kwargs")
    for key in _SCHEDULES:
        value = hp.get(key)
        if isinstance(value, str):
            kind, _, initial = value.partition("_")
            try:
                start = float(initial)
            except ValueError:
                start = math.nan
            if kind != "lin" or not math.isfinite(start):
                raise ValueError(f"{key}: only 'lin_<value>' schedules, got {value!r}")
            hp[key] = _linear(start)
        elif value is not None and not isinstance(value, (int, float)):
            raise ValueError(f"{key} must be a number or 'lin_<value>', got {value!r}")
    for key in ("learning_rate", "gamma", "gae_lambda", "ent_coef", "vf_coef",
                "max_grad_norm", "tau"):
        value = hp.get(key)
        if isinstance(value, str) and key not in _SCHEDULES and value != "auto":
            raise ValueError(f"{key} must be a number, got the string {value!r} "
                             f"(YAML reads 3e-4 as a string: write !!float 3e-4)")
    return AlgoSpec(algo=algo, policy=str(policy), n_envs=int(n_envs),
                    n_timesteps=int(n_timesteps), normalize=norm, kwargs=hp,
                    action_noise=noise)


def hyperparams_key(algo: str, scene: str, path: str | Path | None = None) -> str:
    """The YAML entry a run on ``scene`` reads: its ladder rung's id
    (:func:`eelenv.tasks.rung_of`) when the file has that entry, else the base
    entry :data:`ENV_ID` (a file written for GardenEel-v1 only). The key used is
    in the run's ``summary.json`` (``hyperparams_key``)."""
    import yaml

    from eelenv.tasks import LADDER

    ids = [r.id for r in LADDER if r.scene == scene]
    if not ids:
        return ENV_ID
    p = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        with open(p) as f:
            doc = yaml.safe_load(f)
    except (OSError, yaml.YAMLError):
        return ENV_ID  # load_hyperparams reports the file's error
    return ids[0] if isinstance(doc, dict) and ids[0] in doc else ENV_ID


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Everything one run depends on (written to ``out/config.json``).

    Parameters
    ----------
    algo : {"ppo", "sac", "td3", "tqc", "recurrentppo"}
    scene : str
        A scene of ``eelenv.tasks.SCENES`` ("default", "forward", ...) or a ladder id
        ("GardenEelForward-v0"; stored as its scene name).
    scene_kwargs : dict
        Scene field overrides (e.g. a calmer flow for a curriculum).
    seed : int
        Seeds torch, NumPy, Python and the env copies (copy i: seed + i).
    timesteps : int, optional
        Total env steps (default: the YAML's ``n_timesteps``).
    n_envs : int, optional
        Copies of the batched env (default: the YAML's ``n_envs``).
    out : str
        Run folder: ``config.json``, ``checkpoint.npz`` (and the one before it,
        ``checkpoint.prev.npz``), ``progress.csv``, ``eval.csv``, TensorBoard
        events, ``final/model.zip``, ``summary.json``, the lock ``.lock``.
    hyperparams : str, optional
        A YAML file in RL Zoo format (default ``training/hyperparams/{algo}.yml``).
    eval_freq : int
        Env steps between evaluations on held-out seeds (0: only at the end).
    eval_episodes : int
        Held-out episodes per evaluation (the first of ``DEFAULT_SEEDS``).
    target_score : float
        The expert-normalised score whose first crossing is reported.
    checkpoint_freq : int
        Env steps between checkpoints (taken at the next rollout boundary).
    keep_checkpoints : bool
        Also keep every checkpoint as ``checkpoints/step_<n>.npz``.
    threads : int
        ``torch.set_num_threads``.
    progress : bool
        A progress bar.
    """

    algo: Literal["ppo", "sac", "td3", "tqc", "recurrentppo"] = "ppo"
    scene: str = "default"
    scene_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    timesteps: int | None = None
    n_envs: int | None = None
    out: str = "runs/ppo-default-0"
    hyperparams: str | None = None
    eval_freq: int = 200_000
    eval_episodes: int = 32
    target_score: float = 0.9
    checkpoint_freq: int = 200_000
    keep_checkpoints: bool = False
    threads: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        from eelenv.tasks import SCENES, rung_of

        if isinstance(self.scene, str) and self.scene not in SCENES:
            try:
                object.__setattr__(self, "scene", rung_of(self.scene).scene)
            except ValueError:
                pass  # scene_of names the bad scene when the run is checked
        for name in ("timesteps", "n_envs"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"{name} must be a positive integer or None, got {v!r}")
        for name in ("eval_freq", "checkpoint_freq", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        if self.eval_episodes < 2:
            raise ValueError(f"eval_episodes must be at least 2, got {self.eval_episodes!r}")
        if self.threads < 1:
            raise ValueError(f"threads must be at least 1, got {self.threads!r}")
        if not math.isfinite(self.target_score):
            raise ValueError(f"target_score must be finite, got {self.target_score!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown}")
        return cls(**d)

    @classmethod
    def from_json(cls, path: str | Path) -> TrainConfig:
        return cls.from_dict(json.loads(Path(path).read_text()))

    def spec(self) -> AlgoSpec:
        """The parsed hyperparameters, with this config's overrides applied."""
        key = hyperparams_key(self.algo, self.scene, self.hyperparams)
        spec = parse_zoo(load_hyperparams(self.algo, key, path=self.hyperparams), self.algo)
        return AlgoSpec(algo=spec.algo, policy=spec.policy,
                        n_envs=self.n_envs or spec.n_envs,
                        n_timesteps=self.timesteps or spec.n_timesteps,
                        normalize=spec.normalize, kwargs=spec.kwargs,
                        action_noise=spec.action_noise, key=key)


def record_name(value: Any, kind: Literal["algo", "scene", "rung"], *, record: str | Path,
                field: str) -> str:
    """A name read from a record (a run's ``config.json`` or ``summary.json``: a file
    anyone may have edited) before it becomes part of a path.

    Parameters
    ----------
    value : object
        The name as read.
    kind : {"algo", "scene", "rung"}
        ``"algo"``: one of :data:`ALGOS`; ``"scene"``: a scene name of
        :data:`eelenv.tasks.SCENES`; ``"rung"``: a ladder id of :data:`eelenv.tasks.LADDER`.
    record, field : str
        The file and its entry, for the error (e.g. ``config.algo``).

    Returns
    -------
    str
        ``value``, one of the known names (so no separator, ``..`` or absolute path).

    Raises
    ------
    ValueError
        Naming ``record`` and ``field``.
    """
    from eelenv.tasks import LADDER, SCENES

    known = {"algo": tuple(ALGOS), "scene": tuple(SCENES),
             "rung": tuple(r.id for r in LADDER)}[kind]
    if not isinstance(value, str) or value not in known:
        raise ValueError(f"{record}: {field} {value!r} is not a known {kind} "
                         f"(one of {list(known)})")
    return value


def inside(root: str | Path, *parts: str, record: str | Path, field: str) -> Path:
    """``root / parts``, resolved (symbolic links followed), checked to lie inside
    ``root`` resolved; ``ValueError`` naming ``record`` and ``field`` (the entry the
    parts were made of) otherwise."""
    base = Path(root).resolve()
    path = Path(base, *parts).resolve()
    if not path.is_relative_to(base):
        raise ValueError(f"{record}: {field}: the path {path} lies outside {base}")
    return path
