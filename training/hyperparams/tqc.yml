# TQC (sb3-contrib), RL Zoo format, one entry per ladder rung:
#   python -m eelenv.training.train --algo tqc --scene GardenEelForward-v0 --seed 0
#   python -m rl_zoo3.train --algo tqc --env GardenEel-v1 --gym-packages eelenv \
#       -conf training/hyperparams/tqc.yml   # without -conf the Zoo uses its own defaults
# Not tuned here. TQC is SAC with a distributional critic: the SAC values of sac.yml
# (the repository's, measured on GardenEelForward-v0 there) and sb3-contrib's TQC
# defaults for the critic (n_quantiles 25, n_critics 2, top_quantiles_to_drop_per_net 2).
GardenEelForward-v0: &hold
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  ent_coef: 'auto'
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64], n_quantiles=25, n_critics=2)"
GardenEel-v1: *hold
