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

from eelenv.policies import ACTIVATIONS, check_policy_kwargs, parse_literal
from eelenv.validation import FieldError, check_finite, check_int

__all__ = ["ACTIVATIONS", "ENV_ID", "HYPERPARAMS_DIR", "MAX_N_ENVS", "MAX_TIMESTEPS",
           "MAX_YAML_BYTES",
           "MAX_YAML_NODES", "AlgoSpec", "TrainConfig", "check_hyperparams", "hyperparams_key",
           "inside", "load_hyperparams", "parse_literal", "parse_zoo", "record_name"]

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


#: A hyperparameter file is a few kilobytes: larger ones are refused unread.
MAX_YAML_BYTES = 1_000_000
#: Values a hyperparameter file may hold once its aliases are expanded (a
#: "billion laughs" of nested aliases is a few hundred bytes and 10⁸ values).
MAX_YAML_NODES = 100_000
#: The most env copies a run may ask for.
MAX_N_ENVS = 4096
#: The most env steps a run may ask for (about three weeks at the batched linear env's
#: five million steps a second on this project's 2-core machines).
MAX_TIMESTEPS = 10**13
#: Keyword arguments of the algorithms that the run sets itself.
_SET_BY_RUN = {"policy": "the Zoo key policy", "env": "--scene",
               "seed": "--seed", "device": "training runs on the CPU",
               "verbose": "the run's logger", "tensorboard_log": "the run folder",
               "_init_setup_model": "the run", "action_noise": "noise_type/noise_std"}


def _expanded(node: Any, path: Path, memo: dict[int, int], busy: set[int]) -> int:
    """Values under a composed YAML node with every alias expanded (shared nodes are
    counted at each reference, computed once); more than :data:`MAX_YAML_NODES` or a
    node that contains itself is a ``ValueError`` naming the file."""
    key = id(node)
    if key in memo:
        return memo[key]
    if key in busy:
        raise ValueError(f"{path}: an alias refers to a value that contains it; refusing "
                         f"the file")
    busy.add(key)
    n = 1
    if isinstance(node.value, list):
        for child in node.value:
            for c in (child if isinstance(child, tuple) else (child,)):
                n += _expanded(c, path, memo, busy)
                if n > MAX_YAML_NODES:
                    raise ValueError(f"{path}: it holds, with its aliases expanded, more "
                                     f"than {MAX_YAML_NODES} values (a hyperparameter "
                                     f"file holds a few hundred); refusing it")
    busy.discard(key)
    memo[key] = n
    return n


def _read_yaml(path: Path) -> Any:
    """The document of the YAML file ``path``: plain YAML types only (``safe_load``'s
    constructor: no tags that build objects), at most :data:`MAX_YAML_BYTES` bytes and
    :data:`MAX_YAML_NODES` values with the aliases expanded, checked on the composed
    nodes before any value is built; ``ValueError`` naming the file otherwise."""
    import yaml

    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_YAML_BYTES + 1)
    except OSError as e:
        raise ValueError(f"cannot read {path} ({e.strerror})") from None
    if len(raw) > MAX_YAML_BYTES:
        raise ValueError(f"{path}: larger than {MAX_YAML_BYTES} bytes (a hyperparameter "
                         f"file is a few kilobytes); refusing it")
    loader = yaml.SafeLoader(raw)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded(node, path, {}, set())
        return loader.construct_document(node)
    except yaml.YAMLError as e:
        raise ValueError(f"{path} is not valid YAML ({' '.join(str(e).split())})") from None
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply; refusing it") from None
    finally:
        loader.dispose()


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
        if k == "gamma":
            check_finite(v, "normalize: gamma", lo=0, hi=1)
        elif k in ("clip_obs", "clip_reward", "epsilon"):
            check_finite(v, f"normalize: {k}", lo=0, lo_open=True)
    return norm


#: Ranges of the algorithms' numeric keyword arguments: (lo, hi, lo excluded) for
#: reals; ``int`` entries (lo, hi) for whole numbers.
_REALS: dict[str, tuple[float | None, float | None, bool]] = {
    "learning_rate": (0, None, True), "gamma": (0, 1, False), "gae_lambda": (0, 1, False),
    "tau": (0, 1, False), "clip_range": (0, None, True), "clip_range_vf": (0, None, True),
    "ent_coef": (0, None, False), "vf_coef": (0, None, False),
    "max_grad_norm": (0, None, True), "target_kl": (0, None, True),
    "target_policy_noise": (0, None, False), "target_noise_clip": (0, None, False)}
_INTS: dict[str, tuple[int | None, int | None]] = {
    "n_steps": (1, None), "batch_size": (1, None), "n_epochs": (1, None),
    "buffer_size": (1, None), "learning_starts": (0, None), "gradient_steps": (-1, None),
    "policy_delay": (1, None), "target_update_interval": (1, None),
    "sde_sample_freq": (-1, None), "stats_window_size": (1, None),
    "top_quantiles_to_drop_per_net": (0, None)}
_BOOLS = ("normalize_advantage", "use_sde", "use_sde_at_warmup", "optimize_memory_usage")


def _positive_text(text: str) -> bool:
    """Whether ``text`` reads as a finite real number > 0 (``auto_<initial>``'s tail)."""
    try:
        v = float(text)
    except ValueError:
        return False
    return math.isfinite(v) and v > 0


#: The algorithms whose ``ent_coef`` may be learned (``"auto"``, ``"auto_<initial>"``).
_LEARNED_ENTROPY = ("sac", "tqc")


def _check_value(key: str, value: Any, algo: str) -> None:
    """One algorithm keyword argument of a YAML entry, before schedules are built."""
    if key in _SCHEDULES and isinstance(value, str):
        value = float(value.partition("_")[2]) if value.startswith("lin_") else value
    if key == "ent_coef" and isinstance(value, str):
        head, _, tail = value.partition("_")
        if head == "auto" and algo not in _LEARNED_ENTROPY:
            raise ValueError(f"ent_coef {value!r}: a learned entropy coefficient is "
                             f"{' and '.join(_LEARNED_ENTROPY)}'s; {algo} takes a number")
        if value == "auto" or (head == "auto" and _positive_text(tail)):
            return
        raise ValueError(f"ent_coef must be a number >= 0, 'auto' or 'auto_<initial>' "
                         f"(initial > 0), got {value!r}")
    if key == "target_entropy" and value == "auto":
        return
    if key in _REALS:
        if value is None and key in ("clip_range_vf", "target_kl"):
            return
        lo, hi, open_lo = _REALS[key]
        check_finite(value, key, lo=lo, hi=hi, lo_open=open_lo)
    elif key in _INTS:
        check_int(value, key, *_INTS[key])
    elif key in _BOOLS and not isinstance(value, bool):
        raise ValueError(f"{key} must be true or false, got {value!r}")
    elif key == "train_freq":
        if isinstance(value, (list, tuple)) and len(value) == 2 \
                and value[1] in ("step", "episode"):
            check_int(value[0], "train_freq", 1)
        else:
            check_int(value, "train_freq", 1)
    elif key == "target_entropy":
        check_finite(value, key)


def check_hyperparams(spec: AlgoSpec) -> None:
    """Every keyword argument of ``spec`` is one the algorithm's class accepts (its
    ``__init__`` signature, SB3's or sb3-contrib's) and not one the run sets itself
    (``env``, ``seed``, ``device``, ...); every ``policy_kwargs`` key one its policy
    class accepts, no class named by a string (only ``activation_fn``, as
    ``nn.<name>``), and the network's sizes bounded
    (:func:`eelenv.policies.check_policy_kwargs`). ``ValueError`` naming the key."""
    import inspect

    from .algos import algo_class

    Algo = algo_class(spec.algo)
    accepted = set(inspect.signature(Algo.__init__).parameters) - {"self"}
    for key in spec.kwargs:
        if key in _SET_BY_RUN:
            raise ValueError(f"{key}: set by the run ({_SET_BY_RUN[key]}), not by the "
                             f"hyperparameter file")
        if key not in accepted:
            takes = sorted(k for k in accepted - set(_SET_BY_RUN) if not k.endswith("_class"))
            raise ValueError(f"{key}: not a keyword argument of {Algo.__name__} (it takes "
                             f"{takes})")
        if key.endswith("_class"):
            raise ValueError(f"{key}: a class cannot be named in a hyperparameter file "
                             f"(nothing in it is imported)")
    pk = spec.kwargs.get("policy_kwargs")
    if pk is None:
        return
    policy = Algo.policy_aliases[spec.policy]
    takes = set(inspect.signature(policy.__init__).parameters) - {
        "self", "observation_space", "action_space", "lr_schedule"}
    for key, value in pk.items():
        name = f"policy_kwargs.{key}"
        if key not in takes:
            raise ValueError(f"{name}: not a keyword argument of {policy.__name__} (it takes "
                             f"{sorted(k for k in takes if not k.endswith('_class'))})")
        if key.endswith("_class"):
            raise ValueError(f"{name}: a class cannot be named in a hyperparameter file "
                             f"(only activation_fn, as nn.<{'|'.join(ACTIVATIONS)}>)")
        if key == "activation_fn" and not isinstance(value, type):
            raise ValueError(f"{name} must be nn.<{'|'.join(ACTIVATIONS)}>, got {value!r}")
        if key == "log_std_init":
            check_finite(value, name)
        if key in ("ortho_init", "use_sde", "full_std", "use_expln", "squash_output",
                   "share_features_extractor", "normalize_images", "shared_lstm",
                   "enable_critic_lstm") and not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
    check_policy_kwargs(pk)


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
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    p = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    doc = _read_yaml(p)
    if not isinstance(doc, dict) or env_id not in doc:
        raise ValueError(f"{p} has no entry {env_id!r}")
    entry = doc[env_id]
    if not isinstance(entry, dict) or not all(isinstance(k, str) for k in entry):
        raise ValueError(f"{p}: the entry {env_id!r} must be a mapping of hyperparameter "
                         f"names to values, got {type(entry).__name__} {str(entry)[:80]!r}")
    return dict(entry)


def _linear(initial: float) -> Any:
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def parse_zoo(raw: dict[str, Any], algo: str = "ppo") -> AlgoSpec:
    """Preprocess a Zoo entry as ``rl_zoo3.exp_manager`` does.

    Raises ``ValueError`` naming the key for keys this project does not support (Zoo
    wrappers and callbacks), keys the algorithm does not take or the run sets itself
    (:func:`check_hyperparams`), and values of the wrong type or out of range (``n_steps``
    ≥ 1, ``gamma`` in [0, 1], a positive learning rate, VecNormalize's ``epsilon`` and
    ``clip_obs`` > 0, ...), so that a run is refused before anything is written.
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
        if isinstance(std, bool) or not isinstance(std, (int, float)) or not std > 0 \
                or not math.isfinite(std):
            raise ValueError(f"noise_std must be a positive number, got {std!r}")
        noise = {"type": kind, "std": float(std)}
    for key, value in (("n_envs", n_envs), ("n_timesteps", n_timesteps)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 1 \
                or not float(value).is_integer():
            raise ValueError(f"{key} must be a positive integer, got {value!r}")
    if n_envs > MAX_N_ENVS:
        raise ValueError(f"n_envs must be at most {MAX_N_ENVS}, got {n_envs!r}")
    if n_timesteps > MAX_TIMESTEPS:
        raise ValueError(f"n_timesteps must be at most {MAX_TIMESTEPS}, got {n_timesteps!r}")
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
    given = dict(hp)  # the values as written (schedules as "lin_<value>")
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
        # ent_coef's strings ("auto", "auto_<initial>") are checked by _check_value
        if isinstance(value, str) and key not in _SCHEDULES and key != "ent_coef" \
                and value != "auto":
            raise ValueError(f"{key} must be a number, got the string {value!r} "
                             f"(YAML reads 3e-4 as a string: write !!float 3e-4)")
    spec = AlgoSpec(algo=algo, policy=str(policy), n_envs=int(n_envs),
                    n_timesteps=int(n_timesteps), normalize=norm, kwargs=hp,
                    action_noise=noise)
    check_hyperparams(spec)
    for key, value in given.items():
        _check_value(key, value, algo)
    return spec


def hyperparams_key(algo: str, scene: str, path: str | Path | None = None) -> str:
    """The YAML entry a run on ``scene`` reads: its ladder rung's id
    (:func:`eelenv.tasks.rung_of`) when the file has that entry, else the base
    entry :data:`ENV_ID` (a file written for GardenEel-v1 only). The key used is
    in the run's ``summary.json`` (``hyperparams_key``)."""
    from eelenv.tasks import LADDER

    ids = [r.id for r in LADDER if r.scene == scene]
    if not ids:
        return ENV_ID
    p = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        doc = _read_yaml(p)
    except ValueError:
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
            raise FieldError("algo", f"algo must be one of {ALGOS}, got {self.algo!r}")
        from eelenv.tasks import SCENES, rung_of

        if isinstance(self.scene, str) and self.scene not in SCENES:
            try:
                object.__setattr__(self, "scene", rung_of(self.scene).scene)
            except ValueError:
                pass  # scene_of names the bad scene when the run is checked
        for name, hi in (("timesteps", MAX_TIMESTEPS), ("n_envs", None)):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, check_int(v, name, lo=1, hi=hi))
        for name in ("eval_freq", "checkpoint_freq", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise FieldError(name, f"{name} must be a non-negative integer, got {v!r}")
        if self.eval_episodes < 2:
            raise FieldError("eval_episodes",
                             f"eval_episodes must be at least 2, got {self.eval_episodes!r}")
        if self.threads < 1:
            raise FieldError("threads", f"threads must be at least 1, got {self.threads!r}")
        if not math.isfinite(self.target_score):
            raise FieldError("target_score",
                             f"target_score must be finite, got {self.target_score!r}")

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
