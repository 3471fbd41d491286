"""mobile-ibvs on MobileServo: the law, its exponential decrease with the true depth, the registry names."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from baselines import BASELINES, make_baseline, play_episode
from baselines.mobile import mobile_ibvs_velocity
from vsenvs.envs.mobile_servo import point_depth_interaction
from vsenvs.sim.diffdrive import DiffDriveRobot

ENV_ID = "vsenvs/MobileServo-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()


def test_law_inverts_the_square_feature_jacobian() -> None:
    J = DiffDriveRobot().camera_jacobian()
    rng = np.random.default_rng(2)
    for _ in range(20):
        x, y, Z = rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.0), rng.uniform(0.5, 3.0)
        L = point_depth_interaction(x, y, Z)
        e = rng.normal(size=2) * 0.2
        vw = mobile_ibvs_velocity(L, J, e, 0.7)
        np.testing.assert_allclose((L @ J) @ vw, -0.7 * e, atol=1e-12)  # e_dot = -lambda e
    with pytest.raises(ValueError, match="J"):
        mobile_ibvs_velocity(np.zeros((2, 6)), np.zeros((6, 3)), np.zeros(2), 1.0)


def _near_goal(env) -> tuple[np.ndarray, dict]:
    # 1.25 m from the post, the post 6 deg to the left: unsaturated commands, the true depth known to the law.
    return env.reset(seed=0, options={"base_pose": np.array([-1.25, -0.13, 0.0])})


def test_true_depth_law_decreases_the_error_exponentially(env) -> None:
    policy = make_baseline("mobile-ibvs:depth=true", env, gain=1.0)
    assert policy.oracle
    obs, info = _near_goal(env)
    e0 = info["true_features"].copy()
    assert 0.05 < np.linalg.norm(e0) < 0.4
    for _ in range(25):  # 1 s
        action, _ = policy.predict(obs, info=info)
        assert np.all(np.abs(action) < 1.0)  # no saturation: the decay is the law's
        obs, _, _, _, info = env.step(action)
    e1 = info["true_features"]
    # Each step applies the law's constant (v, w) for dt: e_k+1 = (1 - lambda dt) e_k + O(dt^2) along e_k.
    np.testing.assert_allclose(e1, e0 * (1.0 - 0.04) ** 25, rtol=0.03, atol=2e-3)
    cos = float(e0 @ e1 / (np.linalg.norm(e0) * np.linalg.norm(e1)))
    assert cos > 0.995  # a straight line in feature space


@pytest.mark.parametrize("spec", ["mobile-ibvs", "mobile-ibvs:interaction=desired", "mobile-ibvs:interaction=mean"])
def test_estimated_depth_law_reaches_the_goal_from_a_start(env, spec: str) -> None:
    policy = make_baseline(spec, env)
    obs, info = env.reset(seed=0, options={"base_pose": np.array([-2.2, -0.5, 0.25])})
    for _ in range(300):
        action, _ = policy.predict(obs, info=info)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["is_success"], (spec, info["task_error"], info["estimation_error"])
    assert info["task_error"] < 0.01 and info["estimation_error"] < 0.01


def test_names_and_supported_environments(env) -> None:
    assert "mobile-ibvs" in BASELINES and "ibvs" in BASELINES
    with pytest.raises(ValueError, match="does not support"):
        make_baseline("ibvs", env)
    reach = gym.make("vsenvs/IBVSReach-v0", robot="free")
    assert type(make_baseline("ibvs", reach)).__name__ == "IBVSPolicy"
    with pytest.raises(ValueError, match="does not support"):
        make_baseline("mobile-ibvs", reach)
    reach.close()
    with pytest.raises(ValueError, match="depth"):
        make_baseline("mobile-ibvs:depth=desired", env)
    with pytest.raises(ValueError, match="interaction"):
        make_baseline("mobile-ibvs:interaction=best", env)


def test_random_samples_the_two_dimensional_action_space(env) -> None:
    policy = make_baseline("random", env, seed=0)
    obs, info = env.reset(seed=0)
    actions = np.array([policy.predict(obs, info=info)[0] for _ in range(200)])
    assert actions.shape == (200, 2) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0) and actions.min() < -0.9 and actions.max() > 0.9


def test_lost_point_gives_zero_velocity(env) -> None:
    policy = make_baseline("mobile-ibvs", env)
    _, info = env.reset(seed=0)
    info = dict(info, image_points=np.array([np.nan, np.nan]))
    np.testing.assert_array_equal(policy.action(info), np.zeros(2, dtype=np.float32))


@pytest.mark.slow
def test_success_rate_over_seeds_is_high_but_not_total(env) -> None:
    """The documented claim: the law succeeds on most starts, the failures being starts near Z* (depth unexcited);
    the oracle with the true depth succeeds on every one of them."""
    outcomes = {}
    for spec in ("mobile-ibvs", "mobile-ibvs:depth=true"):
        policy = make_baseline(spec, env)
        ok = []
        for seed in range(40):
            info, _ = play_episode(env, policy, seed)
            ok.append(info["is_success"])
        outcomes[spec] = np.mean(ok)
    assert 0.75 <= outcomes["mobile-ibvs"] < 1.0
    assert outcomes["mobile-ibvs:depth=true"] == 1.0
    assert math.isfinite(outcomes["mobile-ibvs"])
