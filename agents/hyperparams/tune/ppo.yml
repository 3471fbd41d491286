# Search space of `vsenvs tune --algo ppo`, keyed by environment id like the hyperparameter files: `default:` applies
# to every id and an id's entry updates it parameter by parameter. Read with yaml.safe_load only.
# Each parameter is a hyperparameter of agents/hyperparams/ppo.yml (a dotted name reaches into a dict:
# policy_kwargs.net_arch) with one of
#   {type: float, low: L, high: H [, log: true] [, step: S]}    a range (log-uniform with log: true)
#   {type: int, low: L, high: H [, log: true] [, step: S]}
#   {type: categorical, choices: [a, b, ...]}                  numbers, strings, booleans
#   {type: categorical, choices: {name: value, ...}}           Optuna draws the name, the trial gets the value
# The ranges follow rl-baselines3-zoo's PPO sampler (rl_zoo3/hyperparams_opt.py), narrowed to what trains in the
# budgets of this suite; n_steps x n_envs (8) stays a multiple of every batch size.
default:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  n_steps: {type: categorical, choices: [64, 128, 256, 512]}
  batch_size: {type: categorical, choices: [64, 128, 256]}
  n_epochs: {type: categorical, choices: [5, 10, 20]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995]}
  gae_lambda: {type: categorical, choices: [0.9, 0.95, 0.98]}
  ent_coef: {type: float, low: 1.0e-8, high: 1.0e-2, log: true}
  clip_range: {type: categorical, choices: [0.1, 0.2, 0.3]}
  policy_kwargs.net_arch:
    type: categorical
    choices: {small: [64, 64], medium: [128, 128], large: [256, 256]}
