# The learned-perception track of `vsenvs benchmark --config benchmarks/agent.yml --workers 2 --out runs/agent`:
# PPO with prediction (estimator=agent: the policy outputs the motion and its own estimate, scored as the observer's
# estimate is; docs/learned-perception.md) on the two estimation environments of the observer track's committed run,
# with its seeds, evaluation seeds and budgets (n_timesteps of agents/hyperparams/ppo.yml), so that its rows stand
# beside that run's (benchmarks/results/suite.json). The baselines of this track move with their laws and predict
# the observer's estimate.
seeds: 0,1,2
episodes: 20
eval_seed: 1000
grid:
  - envs: [vsenvs/PointDepth-v0, vsenvs/SphereRadius-v0]
    algos: [ppo]
    env_kwargs: {estimator: agent}
