"""Register ``GardenEel-v0`` with Gymnasium (idempotent)."""

from __future__ import annotations

__all__ = ["ENV_ID", "register_envs"]

ENV_ID = "GardenEel-v0"


def register_envs() -> None:
    """Register ``GardenEel-v0`` (single and native batched entry points) once.

    Safe to call any number of times; gymnasium is imported only here, and
    without gymnasium installed (it is the optional ``env`` extra) this does nothing.
    """
    try:
        import gymnasium as gym
    except ImportError:
        return

    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="eelenv.envs.garden_eel:GardenEelEnv",
        vector_entry_point="eelenv.envs.vector:GardenEelVectorEnv",
        max_episode_steps=None,  # the env truncates itself at Scene.horizon
        # Scenes differ widely in cost scale; no single threshold makes sense.
        reward_threshold=None,
    )
