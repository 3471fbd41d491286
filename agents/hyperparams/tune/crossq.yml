# Search space of `vsenvs tune --algo crossq` (format: tune/ppo.yml): CrossQ (Bhatt et al., 2024) needs no target
# network, so there is no tau; nets no wider than the measured throughput allows here (agents/hyperparams/crossq.yml).
default:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [64, 128, 256]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995]}
  learning_starts: {type: categorical, choices: [100, 1000, 5000]}
