# CrossQ hyperparameters (Bhatt et al., 2024: no target networks, batch renormalisation in the critic), keyed by
# environment id (see ppo.yml for the special keys). sb3-contrib (--backend torch) and sbx (--backend jax) read this
# file: only the arguments both take appear here. On goal observations the replay buffer is HerReplayBuffer
# (agents.train.HER_DEFAULTS) unless replay_buffer_class is given; sb3-contrib's CrossQ takes no Dict observations
# (MlpPolicy only), so HER with CrossQ needs --backend jax.
#
# Networks and batch: 64 x 64 and 128, not the paper's and sb3-contrib's 256 x 256 actor, 1024 x 1024 critics and
# batch 256 (CrossQ evaluates each batch and its next states in one pass, so its critic costs twice SAC's). Measured
# on IBVSReach-v0 (as in sac.yml, 2026-12-24 14:25-14:38 UTC): 4 (the library defaults) -> 60 steps/s (64 x 64,
# batch 128) with torch, 8 -> 120 with jax; a second measurement, with a 256 x 256 critic: 20 (torch) and 56-61 (jax)
# against 27-40 and 57-74 for 64 x 64 critics. policy_delay 3 as both libraries.
default:
  n_timesteps: 50000
  n_envs: 1
  normalize: false
  policy: MlpPolicy
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 128
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_delay: 3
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
