# The learned-perception track of `vsenvs benchmark --config benchmarks/agent.yml --workers 2 --out runs/agent`:
# PPO with prediction (estimator=agent: the policy outputs the motion and its own estimate, scored as the observer's
# estimate is; docs/learned-perception.md) on PointDepth-v0 and SphereRadius-v0, beside PPO moving for the observer
# (the observer track, the trials of the committed suite run benchmarks/results/suite.json, re-run here for their
# per-step errors), with that run's seeds, evaluation seeds and budgets (n_timesteps of agents/hyperparams/ppo.yml).
# The baselines of the agent track move with their laws and predict the observer's estimate.
seeds: 0,1,2
episodes: 20
eval_seed: 1000
grid:
  - envs: [vsenvs/PointDepth-v0, vsenvs/SphereRadius-v0]
    algos: [ppo]
  - envs: [vsenvs/PointDepth-v0, vsenvs/SphereRadius-v0]
    algos: [ppo]
    env_kwargs: {estimator: agent}
