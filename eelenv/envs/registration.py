"""Register ``GardenEel-v1``, the task ladder's ids and the superseded ``GardenEel-v0``
with Gymnasium (idempotent).

Every rung of :data:`eelenv.tasks.LADDER` is an id whose spec names its scene preset
(``gym.spec("GardenEelGusts-v0").kwargs == {"task": "gusts"}``): ``gym.make(id)``
builds that scene, keyword arguments override its fields
(``gym.make("GardenEelGusts-v0", flow_amplitude=0.2)``), and a ``scene=`` given to
``gym.make`` replaces the preset (fields given with it still override).

The episode length is the scene's ``horizon``, enforced by the env itself (and
natively by the batched env), so ``gym.make`` adds no TimeLimit wrapper and its
per-step cost. A ``max_episode_steps`` given to ``gym.make`` or ``gym.make_vec``
becomes the horizon (Gymnasium's own TimeLimit, which ``gym.make`` then adds,
agrees with it); one that disagrees with an explicit ``horizon`` is a ValueError.
"""

from __future__ import annotations

import sys
import warnings
from typing import Any

__all__ = ["ENV_ID", "make_env", "make_vector_env", "register_envs"]

ENV_ID = "GardenEel-v1"


def _max_episode_steps_of_make() -> Any:
    """The ``max_episode_steps`` that ``gymnasium.make``, our caller, is applying.

    ``gym.make`` consumes that argument for its TimeLimit wrapper and never passes it
    to the env, so the env cannot otherwise know it; we read it (and the spec's
    default, as ``make`` does) from ``make``'s frame. Called from anywhere else
    (not from ``gymnasium.make`` itself), this returns None.
    """
    from gymnasium.envs import registration as reg

    frame = sys._getframe(2)  # 0: here, 1: make_env, 2: its caller
    if frame.f_code is not reg.make.__code__:
        return None
    steps = frame.f_locals.get("max_episode_steps")
    if steps is None:
        spec = frame.f_locals.get("env_spec")
        steps = getattr(spec, "max_episode_steps", None)
    return steps


#: Superseded ids already warned about in this process (each warns once).
_WARNED: set[str] = set()

# Gymnasium's own convention for its deprecation warnings (gymnasium/logger.py): shown
# once, and never turned into an error by ``-W error`` (a published id stays makeable
# under any warning filter given at start-up). For this module's warnings only.
warnings.filterwarnings("once", category=DeprecationWarning, module=r"^eelenv\.envs\.registration$")


def _warn_superseded(task: str) -> None:
    """Gymnasium's deprecation warning (``gymnasium.logger.deprecation``: a
    ``DeprecationWarning``, "WARN: …"), once per process, when ``task`` is the preset of
    a superseded id (:data:`eelenv.tasks.SUPERSEDED`): it works, and says why the
    successor is recommended."""
    from ..tasks import superseded_of

    old = superseded_of(task)
    if old is None or old.id in _WARNED:
        return
    from gymnasium import logger

    _WARNED.add(old.id)
    logger.deprecation(f"{old.id} is kept as published for reproducing results on it; "
                       f"{old.successor} is recommended: {old.why}.")


def _task_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with the registered ``task`` (a scene name of :data:`eelenv.tasks.SCENES`)
    turned into its ``scene``, unless a scene is given."""
    if "task" not in kwargs:
        return kwargs
    from ..tasks import scene_of

    kwargs = dict(kwargs)
    task = kwargs.pop("task")
    _warn_superseded(task)
    if kwargs.get("scene") is None:
        kwargs["scene"] = scene_of(task)  # unknown name: ValueError naming it
    return kwargs


def make_env(**kwargs: Any) -> Any:
    """``GardenEel-v1``'s entry point: the single env, horizon = ``max_episode_steps``.

    See :func:`~eelenv.envs.arguments.horizon_kwargs`;
    ``gym.make("GardenEel-v1", max_episode_steps=1000)`` runs episodes of 1000 steps
    (the scene's default horizon is 400).
    """
    from .arguments import horizon_kwargs
    from .garden_eel import GardenEelEnv

    return GardenEelEnv(**horizon_kwargs(_task_kwargs(kwargs), _max_episode_steps_of_make()))


def make_vector_env(num_envs: int = 1, max_episode_steps: Any = None,
                    **kwargs: Any) -> Any:
    """``GardenEel-v1``'s vector entry point: the native batched env (``gym.make_vec``)."""
    from .arguments import horizon_kwargs
    from .vector import GardenEelVectorEnv

    return GardenEelVectorEnv(num_envs=num_envs,
                              **horizon_kwargs(_task_kwargs(kwargs), max_episode_steps))


def register_envs() -> None:
    """Register ``GardenEel-v1``, every ladder rung and every superseded id
    (``GardenEel-v0``: :data:`eelenv.tasks.SUPERSEDED`), single and native batched
    entry points, each once.

    Safe to call any number of times; gymnasium is imported only here, and
    without gymnasium installed (it is the optional ``env`` extra) this does nothing.
    """
    try:
        import gymnasium as gym
    except ImportError:
        return

    from ..tasks import LADDER, SUPERSEDED

    for rung in LADDER + SUPERSEDED:
        if rung.id in gym.registry:
            continue
        gym.register(
            id=rung.id,
            entry_point="eelenv.envs.registration:make_env",
            vector_entry_point="eelenv.envs.registration:make_vector_env",
            max_episode_steps=None,  # the env truncates itself at Scene.horizon (no TimeLimit)
            # Scenes differ widely in cost scale; no single threshold makes sense.
            reward_threshold=None,
            kwargs={"task": rung.scene},
        )
