# SAC hyperparameters (Haarnoja et al., 2018), keyed by environment id (see ppo.yml for the special keys).
# Read by both backends: stable-baselines3 (--backend torch) and sbx (--backend jax), so only the arguments both
# take appear here. action_noise (optional): {type: normal | ornstein-uhlenbeck, std: <float>}.
# On goal observations (--env-kwargs obs_mode=goal) the replay buffer is HerReplayBuffer (agents.train.HER_DEFAULTS:
# 4 future goals per transition, copy_info_dict) unless replay_buffer_class is given.
#
# Networks and batch: 64 x 64 and 128, not stable-baselines3's 256 x 256 and 256. Measured on IBVSReach-v0
# (robot=free, one torch thread, 500 steps after a warm-up, all learners side by side in one process,
# 2026-12-24 14:25 UTC): SAC 64 (256 x 256, batch 256) -> 128 steps/s (64 x 64, batch 128) with torch,
# 48 -> 221 with jax. One gradient step per environment step (train_freq 1, gradient_steps 1).
# With the earlier defaults (256 x 256, batch 256, torch), `vsenvs benchmark --envs vsenvs/IBVSReach-v0 --algos sac
# --seeds 0 --timesteps 30000 --episodes 10` took 345 s: score 0.21, 0/10 success (its evaluation curve peaked at 6k
# steps), against PPO's 0.95 in 150k steps and 40 s. SAC is not in the default suite.
default:
  n_timesteps: 50000
  n_envs: 1
  normalize: false
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 128
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]

# One entry per environment (the key of vsenvs.registry: the v0 id; IBVSTrack and EyeToHandReach read IBVSReach's,
# the -v1 ids their v0 entry).
# Only the budgets differ so far, nothing is tuned per environment: 50,000 steps take 2 (TD3) to 14 (CrossQ) minutes
# of one core at the torch rates measured in these files (about half with jax); 10,000 for the two environments that
# render an image every step (DenseDepth, PhotometricServo). They make a run usable, not a learner at its best.
vsenvs/PointDepth-v0:
  n_timesteps: 50000

vsenvs/SphereRadius-v0:
  n_timesteps: 50000

vsenvs/CylinderRadius-v0:
  n_timesteps: 50000

vsenvs/PlaneStructure-v0:
  n_timesteps: 50000

vsenvs/IBVSReach-v0:
  n_timesteps: 50000

vsenvs/ActiveIBVS-v0:
  n_timesteps: 50000

vsenvs/VisualInertialCalib-v0:
  n_timesteps: 50000

vsenvs/MobileServo-v0:
  n_timesteps: 50000

vsenvs/ActiveSLAM-v0:
  n_timesteps: 50000

vsenvs/DenseDepth-v0:
  n_timesteps: 10000

vsenvs/PhotometricServo-v0:
  n_timesteps: 10000
