# Search space of `vsenvs tune --algo sac` (format: tune/ppo.yml). Ranges after rl-baselines3-zoo's SAC sampler,
# with nets and batches no wider than the measured throughput allows here (agents/hyperparams/sac.yml).
default:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [64, 128, 256]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995]}
  tau: {type: categorical, choices: [0.005, 0.01, 0.02]}
  learning_starts: {type: categorical, choices: [100, 1000, 5000]}
  policy_kwargs.net_arch:
    type: categorical
    choices: {small: [64, 64], medium: [128, 128], large: [256, 256]}
