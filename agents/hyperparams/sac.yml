# SAC hyperparameters, keyed by environment id (see ppo.yml for the special keys).
# action_noise (optional): {type: normal | ornstein-uhlenbeck, std: <float>}.
# Not in the default suite: SAC here trains at about 90 steps/s (one gradient step of a 256 x 256 network per
# environment step on one core), some 40 times slower than PPO, so three seeds of every environment would take
# days. Tried: `vsenvs benchmark --envs vsenvs/IBVSReach-v0 --algos sac --seeds 0 --timesteps 30000 --episodes 10`
# (defaults below): 345 s, score 0.21, 0/10 success; its evaluation curve peaked at 6k steps (return -24.5, then
# -34.7 to -103.3), against PPO's 0.95 in 150k steps and 40 s. Worth a longer budget, not in this suite's time.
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
