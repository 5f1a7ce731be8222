# PPO on GardenEel-v1, RL Zoo format:
#   python -m eelenv.training.train --algo ppo --scene default --seed 0
#   python -m rl_zoo3.train --algo ppo --env GardenEel-v1 --gym-packages eelenv \
#       -conf training/hyperparams/ppo.yml   # without -conf the Zoo uses its own defaults
# Why these values:
# * log_std_init -3.3 (σ ≈ 0.037; -4 at v0's actuator scale 20, the same moments at v1's
#   10): an action noise of 0.2 (δM ≈ 2) loses the default posture within one or two
#   steps, so exploration must be tiny. (SB3's default σ = 1 learns far less: see
#   python -m eelenv.training.defaults_check.)
# * a linear actor (pi=[]) on normalised observations: the needed law is close to a
#   linear feedback (as LQR's), and the linear actor learnt ~5x faster than [64, 64]
#   in a 1M-step trial (score 0.84 against 0.10 at equal steps); the critic is an MLP.
# * n_steps 32: with σ this small each update moves the mean by a fraction of σ
#   (the clip range binds), so more, smaller rollouts learn faster per env step.
# * lin_3e-4: with a constant rate the held-out score reached 0.99 by 1.8M steps and
#   then wandered (0.83-0.99); a decaying rate settles the end of the run.
# * rewards are normalised too (tuned on v0, whose termination step charged up to -4000;
#   v1's reward is in [0, 1] and is not retuned yet).
# One entry per ladder rung (train.py --scene <id>); rungs without one read GardenEel-v1.
# GardenEelForward-v0: the same values but a wider exploration and 1e6 steps. Its
# actuator scale is 1 (v1), so v1's sigma of 0.037 moves the moment 10x less than on
# GardenEel-v1 and PPO crawled: held-out score 0.026 after 1e5 steps and 0.51 after 1e6
# (3 seeds). With log_std_init -1 (sigma 0.37) one seed reached 0.9 of the expert by
# 1e5 steps and ended at 0.994 after 1e6; -2 gave 2e5 and 0.996 (runs/ppofwd, session 5;
# python -m eelenv.training.train --algo ppo --scene GardenEelForward-v0 --seed 0
# --timesteps 1e6 --eval-freq 1e5 --hyperparams <this file with the value>).
# GardenEelWeak-v0: the same values with the exploration scaled to the same moments.
# Its actuator scale is 4 (v1: 10), so v1's sigma of 0.037 moves the moment 2.5x less
# and PPO crawled (seed 0, 1e6 steps: held-out score 0.033); log_std_init -2.4 (sigma
# 0.091) is v1's -3.3 plus ln 2.5.
GardenEel-v1: &hold
  n_envs: 64
  n_timesteps: !!float 1e7
  policy: 'MlpPolicy'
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
  policy_kwargs: "dict(log_std_init=-3.3, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[], vf=[64, 64]))"
GardenEelForward-v0:
  <<: *hold
  n_timesteps: !!float 1e6
  policy_kwargs: "dict(log_std_init=-1.0, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[], vf=[64, 64]))"
GardenEelWeak-v0:
  <<: *hold
  policy_kwargs: "dict(log_std_init=-2.4, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[], vf=[64, 64]))"
# GardenEelSparse-v1 (noisy sensors, the current measured late): v1's values, as
# GardenEelSparse-v0 (which reads them by default) was trained.
GardenEelSparse-v1: *hold
