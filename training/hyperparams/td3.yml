# TD3 (stable-baselines3), RL Zoo format, one entry per ladder rung:
#   python -m eelenv.training.train --algo td3 --scene GardenEelForward-v0 --seed 0
#   python -m rl_zoo3.train --algo td3 --env GardenEel-v1 --gym-packages eelenv
# Not tuned here. Where the values come from:
# * n_envs 16, normalize, batch_size 256, gradient_steps 4, net_arch [64, 64]: sac.yml's
#   (the repository's off-policy settings on the batched env; 4 gradient steps per
#   16-copy step keep the update-to-data ratio at 1/4);
# * noise_type normal, noise_std 0.1, learning_starts 10000, learning_rate 1e-3,
#   gamma 0.99, tau 0.005, policy_delay 2, target noise 0.2/0.5: the RL Zoo's and
#   SB3's TD3 defaults (RL Zoo hyperparams/td3.yml for the MuJoCo tasks).
# GardenEel-v1 (the unstable hold) shares them: an action noise of 0.1 may lose that
# posture (ppo.yml: above ~0.03 it is lost in one or two steps); untested there.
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
GardenEel-v1: *hold
