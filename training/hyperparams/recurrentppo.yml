# RecurrentPPO (sb3-contrib, an LSTM policy), RL Zoo format, one entry per ladder rung:
#   python -m eelenv.training.train --algo recurrentppo --scene GardenEelSparse-v0 --seed 0
#   python -m rl_zoo3.train --algo ppo_lstm --env GardenEelSparse-v0 --gym-packages eelenv \
#       -conf training/hyperparams/recurrentppo.yml   # without -conf the Zoo uses its own defaults
# Not tuned here. The PPO values are ppo.yml's (measured on GardenEel-v1: tiny
# exploration, log_std_init -3.3; n_steps 32; lin_3e-4), with sb3-contrib's LSTM
# defaults (one layer, a critic LSTM of its own) at a hidden size of 32 instead of 256
# (the task's state is 4-8 angles: the memory needed is an estimator's, and 256 units
# cost ~8x the time per step). GardenEelSparse-v0, two angle sensors, is the rung
# where memory matters (docs/ladder.md).
# GardenEel-v1 (the unstable hold): the critic is an MLP on the observation
# (enable_critic_lstm=False, vf [64, 64], as ppo.yml's), which halves the time per step,
# and a run needs 6e6 steps. Session 6, seed 0, final held-out score:
#   critic LSTM, 3e6 steps:               0.585 (23 min)
#   MLP critic, 2e6 steps:                0.523 (11 min); with lr lin_1e-3: 0.38
#   MLP critic, 6e6 steps (kept):         see docs/learning.md (0.999 at 5.2e6)
# (ladder_runs --algos recurrentppo --rungs GardenEel-v1 --timesteps 6e6 --eval-freq 2e5
# --hyperparams-dir <a folder with this file>).
GardenEel-v1: &hold
  n_envs: 64
  n_timesteps: !!float 1e7
  policy: 'MlpLstmPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 32
  batch_size: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.3, ortho_init=True, activation_fn=nn.Tanh, lstm_hidden_size=32, enable_critic_lstm=False, net_arch=dict(pi=[], vf=[64, 64]))"
# GardenEelForward-v0: actuator scale 1, so a wider exploration (as ppo.yml's entry).
GardenEelForward-v0:
  <<: *hold
  policy_kwargs: "dict(log_std_init=-1.0, ortho_init=True, activation_fn=nn.Tanh, lstm_hidden_size=32, net_arch=dict(pi=[], vf=[64]))"
# GardenEelSparse-v0: the critic keeps its own LSTM (two angle sensors: the value needs the
# memory too); not run in session 6.
GardenEelSparse-v0:
  <<: *hold
  policy_kwargs: "dict(log_std_init=-3.3, ortho_init=True, activation_fn=nn.Tanh, lstm_hidden_size=32, net_arch=dict(pi=[], vf=[64]))"
# GardenEelWeak-v0: v1's entry with the exploration scaled to the same moments (the
# actuator scale is 4, v1's 10: log_std_init -3.3 + ln 2.5), as in ppo.yml.
GardenEelWeak-v0:
  <<: *hold
  policy_kwargs: "dict(log_std_init=-2.4, ortho_init=True, activation_fn=nn.Tanh, lstm_hidden_size=32, enable_critic_lstm=False, net_arch=dict(pi=[], vf=[64, 64]))"
# GardenEelSparse-v1 (noisy sensors, the current measured late): v1's entry (an MLP
# critic), not Sparse-v0's: with the critic LSTM, Sparse-v0's three seeds ended at a
# validation cost rate of 8.6-8.8 at 3e6 steps, next to passive's 9.9
# (eelenv/data/ppo_sparse.command.txt), while the MLP critic learnt GardenEel-v1.
GardenEelSparse-v1: *hold
