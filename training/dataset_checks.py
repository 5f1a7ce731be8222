"""The check of a Minari dataset's ``data/metadata.json`` as data, before Minari reads it
(Minari builds the env of a recorded spec, to rebuild a missing space or in
``recover_environment``): :func:`check_metadata`, used by every reader of
:mod:`eelenv.training.datasets`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["check_metadata"]


def _registered_spec(env_id: str) -> Any:
    import gymnasium as gym

    from eelenv.envs import register_envs

    register_envs()
    return gym.spec(env_id)


def _check_spec(where: str, text: Any, rung_id: str) -> None:
    """``text`` (the JSON of an env spec in a dataset's metadata) is the rung's registered
    spec in every field that decides what is built; ``ValueError`` naming ``where``."""
    from eelenv.tasks import published_ids

    try:
        spec = json.loads(text) if isinstance(text, str) else None
    except json.JSONDecodeError:
        spec = None
    if not isinstance(spec, dict):
        raise ValueError(f"{where}: not the JSON of an env spec")
    ids = list(published_ids())  # every id eelenv registers (register_envs)
    env_id = spec.get("id")
    if env_id not in ids:
        raise ValueError(f"{where}: id {env_id!r} is not one of eelenv's registered ids "
                         f"{ids}")
    if env_id != rung_id:
        raise ValueError(f"{where}: id {env_id!r} is not the rung's ({rung_id!r})")
    want = _registered_spec(rung_id)
    if spec.get("entry_point") != want.entry_point:
        raise ValueError(f"{where}: entry point {spec.get('entry_point')!r} is not eelenv's "
                         f"{want.entry_point!r}")
    if spec.get("vector_entry_point") not in (None, want.vector_entry_point):
        raise ValueError(f"{where}: vector entry point {spec.get('vector_entry_point')!r} "
                         f"is not eelenv's {want.vector_entry_point!r}")
    if spec.get("kwargs") != want.kwargs:
        raise ValueError(f"{where}: kwargs {spec.get('kwargs')!r} are not the registered "
                         f"{want.kwargs!r}")
    if spec.get("additional_wrappers") not in (None, []):
        raise ValueError(f"{where}: additional_wrappers {spec.get('additional_wrappers')!r}: "
                         "a dataset of the rung records its env without wrappers")
    if spec.get("max_episode_steps") != want.max_episode_steps:
        raise ValueError(f"{where}: max_episode_steps {spec.get('max_episode_steps')!r} is "
                         f"not the registered {want.max_episode_steps!r}")


def check_metadata(path: str | Path, rung_id: str) -> dict[str, Any]:
    """Check a dataset's ``data/metadata.json`` as data, before Minari reads it.

    Its ``env_spec`` (and ``eval_env_spec``, if any) must be the rung's registered spec
    in each field that decides what ``gym.make`` builds (id, entry points, kwargs,
    ``max_episode_steps``, no wrappers), and its ``observation_space`` and ``action_space`` must
    be present and the rung's (a missing one is refused, never rebuilt from the spec).
    Nothing in the file is built or imported. Returns the parsed metadata.

    Raises
    ------
    ValueError
        Naming ``path`` and the entry.
    """
    import gymnasium as gym
    from minari.serialization import serialize_space

    from eelenv.io import read_json_object

    path = Path(path)
    meta = read_json_object(path)
    if "env_spec" not in meta:
        raise ValueError(f"{path}: no env_spec (the rung's env is recorded with its data)")
    for key in ("env_spec", "eval_env_spec"):
        if key in meta:
            _check_spec(f"{path}: {key}", meta[key], rung_id)
    _registered_spec(rung_id)  # registered, then built: our own env, for its spaces
    env = gym.make(rung_id)
    try:
        for key, want in (("observation_space", env.observation_space),
                          ("action_space", env.action_space)):
            if key not in meta:
                raise ValueError(f"{path}: no {key} (the rung's is recorded with its data; "
                                 "it is not rebuilt)")
            try:
                got = json.loads(meta[key]) if isinstance(meta[key], str) else None
            except json.JSONDecodeError:
                got = None
            if got != json.loads(serialize_space(want)):
                shown = meta[key] if len(str(meta[key])) < 200 else f"{str(meta[key])[:200]}…"
                raise ValueError(f"{path}: {key} {shown} is not the rung's ({want})")
    finally:
        env.close()
    return meta
