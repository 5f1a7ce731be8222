"""Gymnasium environments: ``GardenEel-v1`` (single), its native batched version and an
SB3 ``VecEnv`` adapter. Importing this package does not import gymnasium; the modules
do (``garden_eel``, ``vector``), and ``sb3`` imports stable-baselines3.
"""

from .registration import ENV_ID, register_envs

__all__ = ["ENV_ID", "register_envs"]
