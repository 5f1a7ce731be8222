# SAC on GardenEel-v0, RL Zoo format. The pipeline runs (training, checkpoints,
# resume with the replay buffer are tested) but these values do NOT learn yet: on the
# forward scene after 1e5 steps the held-out survival is 0 (worse than passive); a
# target_entropy of -16 with learning_starts 2000 did not help either. Likely culprit:
# any action noise above ~0.03 loses the posture (see ppo.yml), and SAC's uniform warm-up
# and entropy bonus both explore far wider than that. Untuned: use PPO.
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
