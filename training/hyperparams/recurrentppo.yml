# RecurrentPPO (sb3-contrib, an LSTM policy), RL Zoo format, one entry per ladder rung:
#   python -m eelenv.training.train --algo recurrentppo --scene GardenEelSparse-v0 --seed 0
#   python -m rl_zoo3.train --algo ppo_lstm --env GardenEelSparse-v0 --gym-packages eelenv
# Not tuned here. The PPO values are ppo.yml's (measured on GardenEel-v1: tiny
# exploration, log_std_init -3.3; n_steps 32; lin_3e-4), with sb3-contrib's LSTM
# defaults (one layer, a critic LSTM of its own) at a hidden size of 32 instead of 256
# (the task's state is 4-8 angles: the memory needed is an estimator's, and 256 units
# cost ~8x the time per step). GardenEelSparse-v0, two angle sensors, is the rung
# where memory matters (docs/ladder.md).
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
  policy_kwargs: "dict(log_std_init=-3.3, ortho_init=True, activation_fn=nn.Tanh, lstm_hidden_size=32, net_arch=dict(pi=[], vf=[64]))"
# GardenEelForward-v0: actuator scale 1, so a wider exploration (as ppo.yml's entry).
GardenEelForward-v0:
  <<: *hold
  policy_kwargs: "dict(log_std_init=-1.0, ortho_init=True, activation_fn=nn.Tanh, lstm_hidden_size=32, net_arch=dict(pi=[], vf=[64]))"
GardenEelSparse-v0: *hold
