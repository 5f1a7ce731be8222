"""stable-baselines3 ``VecEnv`` adapter over the native batched ``GardenEel-v1``.

    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from stable_baselines3 import PPO
    venv = GardenEelSB3VecEnv(num_envs=64, seed=0)
    PPO("MlpPolicy", venv).learn(100_000)

SB3 resets finished copies at once and expects the last observation in
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``;
the adapter runs the batched env in ``SAME_STEP`` autoreset mode and translates.
This module is the only one that imports stable_baselines3 (and so torch).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvObs,
    VecEnvStepReturn,
)

from .vector import _INFO_KEYS, GardenEelVectorEnv

__all__ = ["GardenEelSB3VecEnv"]


class GardenEelSB3VecEnv(VecEnv):
    """``num_envs`` copies of ``GardenEel-v1`` as one SB3 ``VecEnv`` (one array step).

    Parameters
    ----------
    num_envs : int
    seed : int, optional
        Copy i is seeded with seed + i at the first reset.
    **kwargs
        Scene fields, as for ``gym.make("GardenEel-v1", ...)``.
    """

    def __init__(self, num_envs: int = 8, seed: int | None = None, **kwargs: Any) -> None:
        self.venv = GardenEelVectorEnv(num_envs=num_envs,
                                       autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        if seed is not None:
            self.seed(seed)

    def reset(self) -> VecEnvObs:
        seeds = self._seeds
        if seeds and any(s is not None for s in seeds):
            obs, _ = self.venv.reset(seed=list(seeds))
        else:
            obs, _ = self.venv.reset()
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async must be called before step_wait"
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        cols = {k: info[k] for k in _INFO_KEYS}
        infos: list[dict[str, Any]] = [
            {k: float(v[i]) for k, v in cols.items()} for i in range(self.num_envs)]
        for i in np.nonzero(dones)[0]:
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # -- attribute plumbing (one shared scene, so every copy answers the same) -----
    def _indices(self, indices: None | int | Iterable[int]) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: None | int | Iterable[int] = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any,
                 indices: None | int | Iterable[int] = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any,
                   indices: None | int | Iterable[int] = None, **method_kwargs: Any) -> list[Any]:
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type,
                       indices: None | int | Iterable[int] = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
