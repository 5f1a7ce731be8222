"""Training PPO and SAC on ``GardenEel-v1`` (stable-baselines3 on the native batched env).

* :mod:`eelenv.training.config` — the typed run config and RL-Zoo-format hyperparameters;
* :mod:`eelenv.training.train` — ``python -m eelenv.training.train``: one command per run,
  atomic checkpoints, ``--resume``;
* :mod:`eelenv.training.callbacks` — held-out evaluation (expert-normalised score),
  checkpoints, progress bar;
* :mod:`eelenv.policies` — trained models as controllers (``load_policy``) and the
  shipped policy (``shipped_policy_path``).

Importing this package is light; torch and SB3 load with the modules that need them.
"""
