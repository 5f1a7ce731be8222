# PPO on GardenEel-v1, RL Zoo format:
#   python -m eelenv.training.train --algo ppo --scene default --seed 0
#   python -m rl_zoo3.train --algo ppo --env GardenEel-v1 --gym-packages eelenv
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
# GardenEelForward-v0: the same values (the repository's measured settings above; the
# shipped ppo_forward.zip was trained with them), through a YAML anchor.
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
GardenEelForward-v0: *hold
