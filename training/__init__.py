"""Training PPO, SAC, TD3, TQC and RecurrentPPO on the ladder (SB3, sb3-contrib, batched env).

* :mod:`eelenv.training.config` — the typed run config and RL-Zoo-format hyperparameters;
* :mod:`eelenv.training.train` — ``python -m eelenv.training.train``: one command per run,
  atomic checkpoints, ``--resume``;
* :mod:`eelenv.training.algos` — the algorithms and loading their zips without unpickling;
* :mod:`eelenv.training.ladder_runs` — a resumable plan of (algorithm, rung, seed) runs;
* :mod:`eelenv.training.aggregate` — rliable's IQM, optimality gap, performance profiles
  and learning curves over a plan's runs (docs/learning.md);
* :mod:`eelenv.training.callbacks` — held-out evaluation (expert-normalised score),
  checkpoints, progress bar;
* :mod:`eelenv.policies` — trained models as controllers (``load_policy``) and the
  shipped policy (``shipped_policy_path``).

Importing this package is light; torch and SB3 load with the modules that need them.
"""
