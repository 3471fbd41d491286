# The default suite of `vsenvs benchmark --config benchmarks/suite.yml --workers 2 --out runs/suite`:
# the eleven v0 environments of the committed run with PPO (named, so that a v0 environment added later joins a new
# run, not this one; a grid block without envs: means every v0 id), and PPO learning a residual on
# top of the best analytic law of each of the two reaching tasks. Options given on the command line win over the
# ones here (--envs / --algos replace the grid). Training budgets: n_timesteps of each environment's entry in agents/hyperparams/<algo>.yml (or
# timesteps: here for every trial).
seeds: 0,1,2
episodes: 20
eval_seed: 1000
# The residual of each reaching task is learnt over its best analytic law that reads no ground truth, by mean
# return on the suite's 20 evaluation seeds (`vsenvs bench --env <id> --episodes 20 --seed 1000`): on IBVSReach
# pbvs:pose=estimated -7.58 (ibvs:interaction=desired -7.93, ibvs mean/estimated -9.06, ibvs current/estimated
# -9.80); on ActiveIBVS ibvs-active -35.07 (ibvs mean/estimated -41.15, ibvs current/estimated -49.60).
grid:
  - envs: [vsenvs/PointDepth-v0, vsenvs/SphereRadius-v0, vsenvs/CylinderRadius-v0, vsenvs/PlaneStructure-v0,
           vsenvs/IBVSReach-v0, vsenvs/ActiveIBVS-v0, vsenvs/VisualInertialCalib-v0, vsenvs/MobileServo-v0,
           vsenvs/DenseDepth-v0, vsenvs/ActiveSLAM-v0, vsenvs/PhotometricServo-v0]
    algos: [ppo]
  - envs: [vsenvs/IBVSReach-v0]
    algos: ["ppo+pbvs:pose=estimated"]
  - envs: [vsenvs/ActiveIBVS-v0]
    algos: ["ppo+ibvs-active"]
