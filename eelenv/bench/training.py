"""SB3 training throughput on the task ladder's rungs, against Pendulum-v1 in the same
run, and the env's share of the training time (the goal: ≤ 25 % on the nonlinear
rungs).

    python -m eelenv.bench.training [--quick]    (or: eelenv bench training)

Needs the ``rl`` extra (stable-baselines3, torch). Each cell is one ``learn`` of a
fresh model with default hyperparameters (PPO's rollout 512 steps, SAC's learning
starts 100), one env, CPU, one torch thread; the env's share is the time inside its
``step`` and ``reset``, measured by a wrapper, over the time of ``learn``.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

__all__ = ["main", "measure", "table"]


def measure(quick: bool = False) -> dict[str, float] | None:
    """SB3 PPO and SAC training steps/s on GardenEel-v1 and each nonlinear rung and on
    ``Pendulum-v1`` (module docstring), and the env's share of each ``learn``; None,
    with a message, without the ``rl`` extra."""
    try:
        import gymnasium as gym
        from stable_baselines3 import PPO, SAC
    except ImportError as e:
        print(f"training throughput skipped: {e} (pip install 'eelenv[rl]')")
        return None
    from ..envs import register_envs
    from .common import nonlinear_rung_ids

    register_envs()

    class Timed(gym.Wrapper):
        """Accumulates the seconds spent in the wrapped env's step and reset."""

        seconds = 0.0

        def step(self, action):  # noqa: ANN001, ANN202
            t0 = time.perf_counter()
            out = self.env.step(action)
            self.seconds += time.perf_counter() - t0
            return out

        def reset(self, **kwargs):  # noqa: ANN003, ANN202
            t0 = time.perf_counter()
            out = self.env.reset(**kwargs)
            self.seconds += time.perf_counter() - t0
            return out

    ids = ["Pendulum-v1", "GardenEel-v1", *nonlinear_rung_ids()]
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small networks: one thread is the fastest here
    steps = {"ppo": 512 if quick else 4096, "sac": 200 if quick else 1000}
    res: dict[str, float] = {}
    for algo, cls in (("ppo", PPO), ("sac", SAC)):
        kw = {"n_steps": 512, "batch_size": 64} if algo == "ppo" else {"learning_starts": 100}
        for i in ids:
            env = Timed(gym.make(i))
            model = cls("MlpPolicy", env, seed=0, device="cpu", verbose=0, **kw)
            t0 = time.perf_counter()
            model.learn(total_timesteps=steps[algo])
            total = time.perf_counter() - t0
            res[f"train_{algo}_{i}_steps_per_s"] = steps[algo] / total
            res[f"train_{algo}_{i}_env_share"] = env.seconds / total
            env.close()
    torch.set_num_threads(threads)
    return res


def table(res: dict[str, float]) -> None:
    """The training table with its goal marked: on a nonlinear rung the env's
    share of training time ≤ 25 %."""
    from .common import nonlinear_rung_ids

    nonlinear = set(nonlinear_rung_ids())
    print("\nSB3 training steps/s (one env, CPU) and the env's share of the time")
    print("| id | PPO steps/s | PPO env share | SAC steps/s | SAC env share | "
          "goal: share ≤ 25 % |")
    print("|---|---|---|---|---|---|")
    ids = [k[len("train_ppo_"):-len("_steps_per_s")] for k in res
           if k.startswith("train_ppo_") and k.endswith("_steps_per_s")]
    for i in ids:
        sp, ss = res[f"train_ppo_{i}_env_share"], res[f"train_sac_{i}_env_share"]
        goal = ("met" if max(sp, ss) <= 0.25 else "NOT met") if i in nonlinear else ""
        print(f"| {i} | {res[f'train_ppo_{i}_steps_per_s']:.0f} | {100 * sp:.0f} % | "
              f"{res[f'train_sac_{i}_steps_per_s']:.0f} | {100 * ss:.0f} % | {goal} |")


def main(quick: bool = False) -> dict[str, Any]:
    """Measure, print the table and the JSON; returns the measurements ({} without the
    ``rl`` extra)."""
    res = measure(quick)
    if res is None:
        return {}
    table(res)
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
