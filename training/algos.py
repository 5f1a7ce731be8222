"""The algorithms a run may use: ``ppo``, ``sac``, ``td3`` (stable-baselines3),
``tqc`` and ``recurrentppo`` (sb3-contrib).

One definition, in :mod:`eelenv.policies` (below the training layer, so that the
comparison loads any shipped policy): the algorithm table, and loading their zips
without unpickling (TD3's ``action_noise``, TQC's ``target_entropy`` and
RecurrentPPO's LSTM policy class are rebuilt from their readable part there, as the
common entries are). This module names them for the training code.

RecurrentPPO's LSTM state is carried by the caller: SB3's ``predict(obs, state,
episode_start, deterministic)``, which ``baselines.scoring.evaluate`` already uses
(it passes the returned state back and ``episode_start`` True at the first step).
"""

from __future__ import annotations

from eelenv.policies import ALGOS, RECURRENT, algo_class, default_policy, load_model, load_policy

__all__ = ["ALGOS", "RECURRENT", "algo_class", "default_policy", "load_model", "load_policy"]
