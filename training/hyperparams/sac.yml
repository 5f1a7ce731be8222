# SAC on GardenEel-v1, RL Zoo format. The pipeline runs (training, checkpoints,
# resume with the replay buffer are tested) but these values do NOT learn yet: on the
# forward scene after 1e5 steps the held-out survival is 0 (worse than passive); a
# target_entropy of -16 with learning_starts 2000 did not help either. Likely culprit:
# any action noise above ~0.03 loses the posture (see ppo.yml), and SAC's uniform warm-up
# and entropy bonus both explore far wider than that. Also tried, 1e5 steps on forward,
# survival 0 both times: gSDE (log_std_init -4, sde_sample_freq 8) with a fixed
# ent_coef 1e-6 and learning_starts 256; the same with a linear actor (pi=[]),
# qf=[256, 256], lr 1e-4 and no reward normalisation. Untuned: use PPO.
#   python -m eelenv.training.train --algo sac --scene forward --seed 0
#   python -m rl_zoo3.train --algo sac --env GardenEel-v1 --gym-packages eelenv \
#       -conf training/hyperparams/sac.yml   # without -conf the Zoo uses its own defaults
# Measured since, on v1's reward (the above was v0's): on GardenEelForward-v0 these
# values reach 0.9 of the expert by 1.5e4 steps and end at 0.95-0.97 after 1e5 steps
# (3 seeds; docs/learning.md, runs/ladder-small). GardenEelForward-v0 takes the same
# values (a YAML anchor); rungs without an entry read GardenEel-v1 (untested on it since).
GardenEel-v1: &hold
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
GardenEelForward-v0: *hold
# GardenEelGusts-v1: the values GardenEelGusts-v0's runs read (this base entry)
GardenEelGusts-v1: *hold
