# TD3 hyperparameters, keyed by environment id (see ppo.yml for the special keys).
# action_noise: {type: normal | ornstein-uhlenbeck, std: <float>} (std in action units, actions in [-1, 1]).
default:
  n_timesteps: 100000
  n_envs: 1
  normalize: false
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  action_noise: {type: normal, std: 0.1}
  policy_kwargs:
    net_arch: [400, 300]
