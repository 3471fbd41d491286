# PPO hyperparameters, keyed by environment id; `default:` applies to every id and an id's entry updates it.
# Read with yaml.safe_load only. Keys besides the ones below are PPO constructor arguments (stable-baselines3).
#   n_timesteps   training budget (environment steps) when --timesteps is not given
#   n_envs        parallel environments (DummyVecEnv unless --vec-env subproc)
#   normalize     false, true, or a dict of VecNormalize arguments (e.g. {norm_obs: true, norm_reward: false})
#   env_kwargs    environment arguments (--env-kwargs updates them)
#   policy        policy class name; policy_kwargs as plain data (activation_fn by name: tanh, relu, elu, ...)
#   learning_rate / clip_range may be "lin_<value>": linear decay from <value> to 0 over training.
#   residual_scale  for a residual algorithm ppo+<baseline> (agents/residual.py): applied action =
#                 clip(a_baseline + residual_scale * a_policy, -1, 1); 0.25 when not given.
#   residual_gate   none (default: the residual above) or error: the gated residual, whose authority scales with
#                 the law's feature error relative to its value at the reset, output layer initialised to zero
#   residual_penalty  weight w >= 0 of -w |residual|^2 / dim in the training reward (default 0)
# Image observations (env_kwargs obs_mode=rgb, the pixels track) select policy CnnPolicy without VecNormalize
# (stable-baselines3 scales the images to [0, 1]); obs_mode=both selects MultiInputPolicy with VecNormalize on the
# features only; a policy / normalize given with --hyperparams wins.
default:
  n_timesteps: 200000
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: false}
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh

# The default run of `python train.py` (training and evaluation about 1.5 min on a fast day of 2 cores; README).
# Its table in the README (and docs/results.md#default-agent) comes from these settings: keep them.
vsenvs/PointDepth-v0:
  n_timesteps: 400000

# Budgets of the default suite (benchmarks/suite.yml, 3 seeds each): chosen so that the whole suite, 39 trials and
# the baselines' evaluations, takes about 2 hours with --workers 2 on a slow day of 2 cores (PPO at about 1,000
# steps/s per worker) and about a quarter of that on a fast one (PPO at about 4,000 steps/s). What was tried, each with seed 0 and 10 evaluation
# episodes on the seeds 1000-1009 (`vsenvs benchmark --envs <id> --seeds 0 --episodes 10 --timesteps <n>
# [--hyperparams ...]`; score: (R - R_random) / (R_best - R_random), success: episodes that succeeded):
#   SphereRadius    defaults, 150k: score 0.98, success 10/10: 200k.
#   CylinderRadius  defaults, 150k: 0.72, 8/10; 300k: 0.73, 8/10 (the two failures lose the cylinder after 15-21
#                   steps at 150k, after 4-7 at 300k). More steps did not help: 200k.
#   PlaneStructure  defaults, 150k: 1.00, 10/10: 150k.
#   IBVSReach       defaults, 150k: 0.95, 0/10 (final task error 0.035 against a tolerance of 0.005); 300k: 0.93,
#                   0/10. PPO gets near the goal and does not finish precisely; the residual over an analytic law
#                   (ppo+<law> in the suite) is the remedy tried: 150k.
#   ActiveIBVS      defaults, 150k: 1.14, 0/10; 300k: 1.17, 2/10: 150k.
#   MobileServo     defaults, 150k: 1.09, 10/10: 150k.
#   VisualInertialCalib  defaults, 150k: PPO learned to lose the target after 4 steps while a failure cost a flat
#                   50 (the environment now charges the steps it skips); then 300k: 0.00 (loses it after about 50
#                   steps); 300k with norm_reward: 0.52, 0/10 (keeps the target in 7/10, does not excite enough to
#                   calibrate): norm_reward, 200k (the time of the suite).
#   ActiveSLAM      defaults, 150k with the flat collision charge: 0.70, 0/10 (3 of 10 episodes end on a post);
#                   with the charge of the skipped steps, 300k: -0.35 (2 collisions, worse than random); 300k with
#                   norm_reward: -0.29, no collision, never reaches the goal: norm_reward, 200k (the time of the suite).
#   DenseDepth, PhotometricServo: one rendered image per step (about 250 and 130 PPO steps/s on a fast day, against
#                   2,000-4,000 for the others), so their budgets are what the suite's time allows, not what PPO
#                   needs (defaults, 20k steps of DenseDepth: -0.30; 10k of PhotometricServo: -0.06, both worse
#                   than random); smaller rollouts (4 x 128 steps) give PPO more updates in that budget.
vsenvs/SphereRadius-v0:
  n_timesteps: 200000

vsenvs/CylinderRadius-v0:
  n_timesteps: 200000

vsenvs/PlaneStructure-v0:
  n_timesteps: 150000

vsenvs/IBVSReach-v0:
  n_timesteps: 150000

vsenvs/ActiveIBVS-v0:
  n_timesteps: 150000

vsenvs/VisualInertialCalib-v0:
  n_timesteps: 200000
  normalize: {norm_obs: true, norm_reward: true}

vsenvs/MobileServo-v0:
  n_timesteps: 150000

vsenvs/ActiveSLAM-v0:
  n_timesteps: 200000
  normalize: {norm_obs: true, norm_reward: true}

vsenvs/DenseDepth-v0:
  n_timesteps: 20480
  n_envs: 4
  n_steps: 128
  batch_size: 128

vsenvs/PhotometricServo-v0:
  n_timesteps: 10240
  n_envs: 4
  n_steps: 128
  batch_size: 128
