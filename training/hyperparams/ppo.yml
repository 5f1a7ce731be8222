# PPO on GardenEel-v0, RL Zoo format:
#   python -m eelenv.training.train --algo ppo --scene default --seed 0
#   python -m rl_zoo3.train --algo ppo --env GardenEel-v0 --gym-packages eelenv
# Why these values:
# * log_std_init -4 (σ ≈ 0.018): an action noise of 0.1 (δM ≈ 2 with actuator_scale 20)
#   loses the default posture within one or two steps, so exploration must be tiny.
# * a linear actor (pi=[]) on normalised observations: the needed law is close to a
#   linear feedback (as LQR's), and the linear actor learnt ~5x faster than [64, 64]
#   in a 1M-step trial (score 0.84 against 0.10 at equal steps); the critic is an MLP.
# * n_steps 32: with σ this small each update moves the mean by a fraction of σ
#   (the clip range binds), so more, smaller rollouts learn faster per env step.
# * lin_3e-4: with a constant rate the held-out score reached 0.99 by 1.8M steps and
#   then wandered (0.83-0.99); a decaying rate settles the end of the run.
# * rewards are normalised too: a lost posture charges the rest of the episode in one
#   step (up to -4000), which would swamp the value loss.
GardenEel-v0:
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
  policy_kwargs: "dict(log_std_init=-4.0, ortho_init=True, activation_fn=nn.Tanh, net_arch=dict(pi=[], vf=[64, 64]))"
