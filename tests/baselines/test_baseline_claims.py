"""The baselines' headline claims over many seeded episodes on the default (Panda) environments (slow).

Run with ``python -m pytest -m slow tests/baselines/test_baseline_claims.py -s`` to see the measured figures.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from baselines import make_baseline


def rollout(env, policy, seed: int) -> tuple[dict, float]:
    """Run one episode to its end; returns the last info and the time of success (NaN when it did not succeed)."""
    obs, info = env.reset(seed=seed)
    policy.reset()
    while True:
        action, _ = policy.predict(obs, info=info)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info, (info["time"] if info["is_success"] else float("nan"))


@pytest.mark.slow
def test_ibvs_with_estimated_depth_converges_in_95_percent_of_100_episodes() -> None:
    env = gym.make("vsenvs/IBVSReach-v0")
    policy = make_baseline("ibvs:interaction=current,depth=estimated", env)
    results = [rollout(env, policy, seed) for seed in range(100)]
    rate = np.mean([info["is_success"] for info, _ in results])
    times = [t for _, t in results if np.isfinite(t)]
    print(f"IBVSReach-v0 (panda), ibvs current/estimated: success {rate:.0%} of 100, "
          f"median time {np.median(times):.2f} s")
    assert rate >= 0.95
    env.close()


@pytest.mark.slow
def test_active_sfm_estimates_faster_than_constant_velocity_over_50_seeds() -> None:
    env = gym.make("vsenvs/PointDepth-v0")
    times = {}
    for name in ("active-sfm", "constant-velocity"):
        policy = make_baseline(name, env)
        t = np.array([rollout(env, policy, seed)[1] for seed in range(50)])
        times[name] = t
        print(f"PointDepth-v0 (panda), {name}: success {np.isfinite(t).mean():.0%}, median time to success "
              f"{np.nanmedian(t) if np.isfinite(t).any() else float('nan'):.2f} s")
    # Episodes that never succeed count as the time limit (6 s) plus one step, so failures cannot help a law.
    med = {k: np.median(np.where(np.isfinite(v), v, 6.04)) for k, v in times.items()}
    assert med["active-sfm"] < med["constant-velocity"]
    env.close()


@pytest.mark.slow
def test_ibvs_active_ends_with_a_better_estimate_than_ibvs_over_50_seeds() -> None:
    env = gym.make("vsenvs/ActiveIBVS-v0")
    finals = {}
    for spec in ("ibvs:interaction=current,depth=estimated", "ibvs-active"):
        policy = make_baseline(spec, env)
        infos = [rollout(env, policy, seed)[0] for seed in range(50)]
        finals[spec] = infos
        print(f"ActiveIBVS-v0 (panda), {spec}: median final estimation error "
              f"{np.median([i['estimation_error'] for i in infos]):.4f}, median final task error "
              f"{np.median([i['task_error'] for i in infos]):.5f}, "
              f"success {np.mean([i['is_success'] for i in infos]):.0%}")
    tol = env.unwrapped.task_tolerance
    est = {k: np.median([i["estimation_error"] for i in v]) for k, v in finals.items()}
    assert est["ibvs-active"] < est["ibvs:interaction=current,depth=estimated"]
    assert np.median([i["task_error"] for i in finals["ibvs-active"]]) < tol
    env.close()
