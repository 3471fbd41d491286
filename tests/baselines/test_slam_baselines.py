"""The ActiveSLAM baselines (baselines/slam.py): the planning functions against known answers, then the policies on
the environment (their claims over seeded episodes are in the slow test at the end)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from baselines import make_baseline, play_episode
from baselines.slam import arc_poses, dwa_scores, dynamic_window, go_to_goal, information_gain
from tools.slam_errors import run as run_episodes
from vsenvs.estimators.ekf_slam import motion


def test_go_to_goal_signs_and_convergence_on_the_exact_unicycle() -> None:
    v, w = go_to_goal(np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0]))
    assert v > 0 and w == 0.0
    v, w = go_to_goal(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0]))  # goal on the left: turn left, no advance
    assert v == pytest.approx(0.0, abs=1e-12) and w > 0
    v, w = go_to_goal(np.array([0.0, 0.0, 0.0]), np.array([-1.0, -0.1]))  # behind: turn on the spot
    assert v == 0.0 and w < 0
    pose = np.array([0.0, 0.0, 2.5])
    goal = np.array([3.0, -1.0])
    for _ in range(600):
        v, w = go_to_goal(pose, goal, max_linear_velocity=0.5, max_angular_velocity=1.0)
        b = 0.3
        pose = motion(pose, np.array([(v + b * w) * 0.05, (v - b * w) * 0.05]), b)[0]
    assert np.linalg.norm(pose[:2] - goal) < 0.02


def test_dynamic_window_is_the_reachable_velocities_within_the_limits() -> None:
    assert dynamic_window(0.2, 0.0, 0.5, 1.0, 0.5, 2.0, 0.1) == pytest.approx((0.15, 0.25, -0.2, 0.2))
    assert dynamic_window(0.48, 0.95, 0.5, 1.0, 0.5, 2.0, 0.1) == pytest.approx((0.43, 0.5, 0.75, 1.0))
    assert dynamic_window(0.0, 0.0, 0.5, 1.0, 0.5, 2.0, 0.1)[0] == 0.0  # no reversing by default


def test_arc_poses_are_the_exact_unicycle_arcs() -> None:
    pose = np.array([0.5, -0.2, 0.7])
    v, w = np.array([0.3, 0.4, 0.0]), np.array([0.5, -1.0, 0.8])
    times = np.array([0.4, 1.3])
    got = arc_poses(pose, v, w, times)
    b = 0.25
    for k in range(3):
        for j, t in enumerate(times):
            ds_r, ds_l = (v[k] + b * w[k]) * t, (v[k] - b * w[k]) * t
            np.testing.assert_allclose(got[k, j], motion(pose, np.array([ds_r, ds_l]), b)[0], atol=1e-12)


def test_dwa_rejects_the_arc_into_an_obstacle_and_heads_to_the_goal() -> None:
    pose = np.array([0.0, 0.0, 0.0])
    goal = np.array([5.0, 0.0])
    v = np.array([0.5, 0.5, 0.5, 0.1])
    w = np.array([0.0, 0.6, -0.6, 0.0])
    score, ok, _ = dwa_scores(pose, v, w, goal, np.zeros((0, 2)), 0.45, 1.5, 0.5, 0.5)
    assert ok.all() and np.argmax(score) == 0  # free field: straight at full speed
    # a post 0.65 m ahead (clearance 0.45 m: contact after 0.2 m): at 0.5 m/s the robot needs 0.5 dt + 0.5^2 / (2 a)
    # = 0.3 m to stop, so driving straight is not admissible; at 0.1 m/s it never reaches the post within the horizon
    score, ok, _ = dwa_scores(pose, v, w, goal, np.array([[0.65, 0.0]]), 0.45, 1.5, 0.5, 0.5, dt=0.1)
    assert not ok[0] and ok[3]
    # the same post 0.9 m ahead: contact after 0.45 m, the robot can stop in time
    _, ok, _ = dwa_scores(pose, v, w, goal, np.array([[0.9, 0.0]]), 0.45, 1.5, 0.5, 0.5, dt=0.1)
    assert ok[0]
    # a post beside the left-turning arc: that arc is penalised in clearance, the straight one is not
    score, ok, _ = dwa_scores(pose, v, w, goal, np.array([[0.8, 0.75]]), 0.45, 1.5, 0.5, 0.5, dt=0.1)
    assert ok[0] and score[0] > score[1]


def test_information_gain_is_the_log_det_reduction_of_the_ekf_update() -> None:
    rng = np.random.default_rng(0)
    n_lm = 3
    est = np.array([0.0, 0.0, 0.1, 2.0, 0.5, 3.0, -0.8, -2.0, 0.0])  # the third landmark is behind
    a = rng.standard_normal((9, 9))
    cov = 0.01 * (a @ a.T) + 1e-3 * np.eye(9)
    r = 1e-4
    offset = (0.2, 0.0)
    gain = information_gain(est[:3], est, cov, math.radians(40), 5.0, r, offset)
    # explicit: stack the two visible bearings, P+ = P - P H^T S^-1 H P
    c = est[:2] + 0.2 * np.array([math.cos(0.1), math.sin(0.1)])
    h = np.zeros((2, 9))
    for row, i in enumerate((0, 1)):
        d = est[3 + 2 * i:5 + 2 * i] - c
        q = d @ d

        def beta(x: np.ndarray, i: int = i) -> float:
            cc = x[:2] + 0.2 * np.array([math.cos(x[2]), math.sin(x[2])])
            dd = x[3 + 2 * i:5 + 2 * i] - cc
            return math.atan2(dd[1], dd[0]) - x[2]

        for k in range(9):
            e = np.zeros(9)
            e[k] = 1e-6
            h[row, k] = (beta(est + e) - beta(est - e)) / 2e-6
        assert q > 0
    s = h @ cov @ h.T + r * np.eye(2)
    post = cov - cov @ h.T @ np.linalg.solve(s, h @ cov)
    expected = np.linalg.slogdet(cov)[1] - np.linalg.slogdet(post)[1]
    assert gain == pytest.approx(expected, rel=1e-6)
    assert n_lm == 3
    # nothing in view (facing away) or nothing seen: no gain
    assert information_gain(np.array([0.0, 0.0, math.pi / 2]), est, cov, math.radians(40), 5.0, r, offset) == 0.0
    unseen = est.copy()
    unseen[3:] = np.nan
    assert information_gain(est[:3], unseen, cov, math.radians(40), 5.0, r, offset) == 0.0


@pytest.fixture
def slam_env():
    env = gym.make("vsenvs/ActiveSLAM-v0")
    yield env
    env.close()


@pytest.mark.parametrize("name", ["go-to-goal", "dwa", "active-slam", "random"])
def test_policies_give_base_actions(slam_env, name: str) -> None:
    policy = make_baseline(name, slam_env)
    obs, info = slam_env.reset(seed=3)
    policy.reset(seed=3)
    for _ in range(20):
        action, _ = policy.predict(obs, info=info)
        assert action.shape == (2,) and action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = slam_env.step(action)
        assert not terminated


def test_go_to_goal_reaches_the_goal_through_the_free_corridor(slam_env) -> None:
    policy = make_baseline("go-to-goal", slam_env)
    info, _ = play_episode(slam_env, policy, 5)  # to its end: success, collision or the 300-step limit
    assert info["is_success"] and not info["collision"]


def test_bad_arguments_raise(slam_env) -> None:
    with pytest.raises(ValueError, match="k_rho"):
        make_baseline("go-to-goal", slam_env, k_rho=0.0)
    with pytest.raises(ValueError, match="n_v"):
        make_baseline("dwa", slam_env, n_v=1)
    with pytest.raises(ValueError, match="explore_time"):
        make_baseline("active-slam", slam_env, explore_time=-1.0)
    with pytest.raises(ValueError, match="does not support"):
        make_baseline("dwa", gym.make("vsenvs/PointDepth-v0", robot="free"))


@pytest.mark.slow
def test_claims_active_slam_ends_more_accurate_than_go_to_goal_at_a_cost_in_time() -> None:
    seeds = range(2000, 2012)
    goal = run_episodes("go-to-goal", seeds)
    dwa = run_episodes("dwa", seeds)
    active = run_episodes("active-slam", seeds)
    assert dwa[:, 1].sum() == 0 and active[:, 1].sum() == 0  # no collision
    # measured on these seeds: success go-to-goal 11/12, dwa 10/12 (both failures stop where the *estimated* pose is
    # at the goal, just outside the tolerance), active-slam 12/12
    assert dwa[:, 0].mean() >= 0.8 and active[:, 0].mean() >= 0.9
    # active-slam: smaller final pose and map errors than go-to-goal, and it takes longer
    assert active[:, 3].mean() < goal[:, 3].mean() and active[:, 4].mean() < goal[:, 4].mean()
    assert active[:, 2].mean() > goal[:, 2].mean()
