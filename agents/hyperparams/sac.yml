# SAC hyperparameters, keyed by environment id (see ppo.yml for the special keys).
# action_noise (optional): {type: normal | ornstein-uhlenbeck, std: <float>}.
default:
  n_timesteps: 100000
  n_envs: 1
  normalize: false
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [256, 256]
