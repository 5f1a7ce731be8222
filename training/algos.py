"""The algorithms a run may use, and loading their zips without unpickling.

``ppo`` and ``sac`` (stable-baselines3) are what :mod:`eelenv.policies` loads;
``td3`` (stable-baselines3), ``tqc`` and ``recurrentppo`` (sb3-contrib) are added
here. Their SB3 zips store a few more entries as pickles than PPO's and SAC's
(TQC's ``target_entropy``, TD3's ``action_noise``, RecurrentPPO's LSTM policy
class); :func:`load_model` rebuilds those from their readable part, exactly as
:func:`eelenv.policies.load_model` rebuilds the common ones (whose private helpers
it reuses), so still nothing from a file is unpickled.

RecurrentPPO's LSTM state is carried by the caller: SB3's ``predict(obs, state,
episode_start, deterministic)``, which ``baselines.scoring.evaluate`` already uses
(it passes the returned state back and ``episode_start`` True at the first step).
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["ALGOS", "RECURRENT", "algo_class", "default_policy", "load_model", "load_policy"]

#: Every algorithm ``train.py --algo`` accepts.
ALGOS = ("ppo", "sac", "td3", "tqc", "recurrentppo")
#: Algorithms whose policy carries a state between steps (an LSTM).
RECURRENT = ("recurrentppo",)
#: What :mod:`eelenv.policies` loads itself.
_BASE = ("ppo", "sac")


def algo_class(name: str) -> Any:
    """The SB3 / sb3-contrib class of ``name`` (one of :data:`ALGOS`)."""
    if name not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {name!r}")
    if name in ("ppo", "sac", "td3"):
        import stable_baselines3 as sb3

        return getattr(sb3, name.upper())
    try:
        import sb3_contrib
    except ImportError:
        raise ValueError(f"algo {name!r} needs sb3-contrib (pip install 'eelenv[rl]')"
                         ) from None
    return {"tqc": sb3_contrib.TQC, "recurrentppo": sb3_contrib.RecurrentPPO}[name]


def default_policy(name: str) -> str:
    """The policy alias of the RL-Zoo YAML for ``name`` (an MLP; an LSTM for RecurrentPPO)."""
    return "MlpLstmPolicy" if name in RECURRENT else "MlpPolicy"


def _extra_entry(key: str, entry: Mapping[str, Any], Algo: Any, algo: str, label: str) -> Any:
    """The pickled entries of TD3/TQC/RecurrentPPO zips that eelenv.policies does not
    rebuild; ``KeyError`` for the others (handled by :func:`eelenv.policies._rebuilt`)."""
    from eelenv.policies import _entry_class

    if key == "policy_class":
        return _entry_class(entry, Algo.policy_aliases[default_policy(algo)], key, label)
    if key == "target_entropy":
        # TQC stores it only as a pickle. A prediction never uses it; a resumed run
        # passes its YAML's value in ``replace``. "auto" is what TQC recomputes from
        # the action space (-dim a), its default.
        return "auto"
    if key == "action_noise":
        return None  # a prediction needs no exploration noise; training passes its own
    raise KeyError(key)


def load_model(source: str | Path | bytes, algo: str, *, env: Any = None,
               device: str = "cpu", replace: Mapping[str, Any] | None = None,
               label: str | None = None, **kwargs: Any) -> Any:
    """:func:`eelenv.policies.load_model` for every algorithm of :data:`ALGOS`.

    Parameters and errors as there; ``algo`` may also be ``"td3"``, ``"tqc"`` or
    ``"recurrentppo"``.
    """
    from eelenv.policies import _rebuilt
    from eelenv.policies import load_model as base_load

    if algo in _BASE:
        return base_load(source, algo, env=env, device=device, replace=replace, label=label,
                         **kwargs)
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
            if key in given:
                custom[key] = given[key]
                continue
            try:
                custom[key] = _extra_entry(key, entry, Algo, algo, label)
            except KeyError:
                custom[key] = _rebuilt(key, entry, Algo, label)
    custom.update({k: v for k, v in given.items() if k in entries})
    if custom.get("target_entropy") == "auto":  # TQC computes it from the env it may lack
        import numpy as np

        custom["target_entropy"] = -float(np.prod(custom["action_space"].shape))
    return Algo.load(io.BytesIO(data), env=env, device=device, custom_objects=custom,
                     **kwargs)


def load_policy(path: str | Path, device: str = "cpu", name: str | None = None) -> Any:
    """:func:`eelenv.policies.load_policy` for every algorithm of :data:`ALGOS`: the
    model of ``path`` with the observation normalisation of its sidecar (checked by
    SHA-256), as a controller with SB3's ``predict``."""
    from eelenv.io import read_npz
    from eelenv.policies import NormalizedPolicy, sidecar_path
    from eelenv.policies import load_policy as base_policy

    path = Path(path)
    side = sidecar_path(path)
    algo = str(read_npz(side)["algo"]) if side.exists() else "ppo"
    base = base_policy if algo in _BASE else None
    if base is not None:
        return base(path, device=device, name=name)
    # The sidecar and hash checks are eelenv.policies': load as there, model swapped.
    from eelenv.io import sha256_hex

    data = path.read_bytes()
    z = read_npz(side)
    if "sha256" in z and str(z["sha256"]) != sha256_hex(data):
        raise ValueError(f"{path}: its SHA-256 differs from the one in {side.name} "
                         f"(damaged, or not the file exported with it)")
    mean, var = (z["mean"], z["var"]) if "mean" in z else (None, None)
    model = load_model(data, algo, device=device, label=str(path))
    return NormalizedPolicy(model, mean, var, epsilon=float(z["epsilon"]),
                            clip_obs=float(z["clip_obs"]), name=name or path.stem)
