# SAC on GardenEel-v0, RL Zoo format (the pipeline runs; not tuned like ppo.yml):
#   python -m training.train --algo sac --scene forward --seed 0
#   python -m rl_zoo3.train --algo sac --env GardenEel-v0 --gym-packages eelenv
GardenEel-v0:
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
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64])"
