# TD3 (stable-baselines3), RL Zoo format, one entry per ladder rung:
#   python -m eelenv.training.train --algo td3 --scene GardenEelForward-v0 --seed 0
#   python -m rl_zoo3.train --algo td3 --env GardenEel-v1 --gym-packages eelenv \
#       -conf training/hyperparams/td3.yml   # without -conf the Zoo uses its own defaults
# Not tuned here. Where the values come from:
# * n_envs 16, normalize, batch_size 256, gradient_steps 4, net_arch [64, 64]: sac.yml's
#   (the repository's off-policy settings on the batched env; 4 gradient steps per
#   16-copy step keep the update-to-data ratio at 1/4);
# * noise_type normal, noise_std 0.1, learning_starts 10000, learning_rate 1e-3,
#   gamma 0.99, tau 0.005, policy_delay 2, target noise 0.2/0.5: the RL Zoo's and
#   SB3's TD3 defaults (RL Zoo hyperparams/td3.yml for the MuJoCo tasks).
# GardenEel-v1 (the unstable hold): the same with action noise 0.02. With 0.1 the three
# seeds reached 0.9 of the expert by 2e4-2.5e4 steps and then fell back to 0.66, 0.75 and
# 0.46 at 1e5 (held-out survival 0.38, 0.62, 0.09). Three seeds each at 1e5 steps
# (final held-out score; mean final validation cost rate, the choice's criterion):
#   noise 0.05:                 0.997, 0.562, 0.981 (validation 2.92)
#   noise 0.05, lr lin_1e-3:    0.948, 0.803, 0.969 (validation 2.25)
#   noise 0.02 (kept):          0.938, 0.977, 0.835 (validation 2.11)
# (session 6: ladder_runs --algos td3 --rungs GardenEel-v1 --timesteps 1e5 --eval-freq 5e3
# --hyperparams-dir <a folder with this file>; docs/learning.md).
GardenEelForward-v0: &hold
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  noise_type: 'normal'
  noise_std: 0.1
  learning_rate: !!float 1e-3
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  policy_kwargs: "dict(net_arch=[64, 64])"
GardenEel-v1:
  <<: *hold
  noise_std: 0.02
# GardenEelGusts-v1: the values GardenEelGusts-v0's runs read (GardenEel-v1's entry)
GardenEelGusts-v1:
  <<: *hold
  noise_std: 0.02
