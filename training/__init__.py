"""Training PPO and SAC on ``GardenEel-v0`` (stable-baselines3 on the native batched env).

* :mod:`training.config` — the typed run config and RL-Zoo-format hyperparameters;
* :mod:`training.train` — ``python -m training.train``: one command per run,
  atomic checkpoints, ``--resume``;
* :mod:`training.callbacks` — held-out evaluation (expert-normalised score),
  checkpoints, progress bar;
* :mod:`training.policy` — trained models as controllers (``load_policy``) and the
  shipped policy (``shipped_policy_path``).

Importing this package is light; torch and SB3 load with the modules that need them.
"""
