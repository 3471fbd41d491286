"""ActiveSLAM-v0: the measured bearings against the geometry, the info layout, the filter's consistency inside the
environment (its odometry noise is the base's wheel slip), rewards, termination, options and bad input."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import chi2

import vsenvs  # noqa: F401
from vsenvs.estimators.gaussian_sum_slam import GaussianSumSLAM

ENV_ID = "vsenvs/ActiveSLAM-v0"


def _weave(t: float) -> np.ndarray:
    return np.array([0.6, 0.5 * math.sin(1.2 * t)], dtype=np.float32)


def test_noise_free_bearings_are_the_angles_of_the_markers_from_the_camera() -> None:
    env = gym.make(ENV_ID, pixel_noise=0.0)
    inner = env.unwrapped
    _, info = env.reset(seed=4)
    for _ in range(15):
        _, _, _, _, info = env.step(_weave(info["time"]))
        x, y, th = info["true_value"][:3]
        d = inner.camera_offset
        cam = np.array([x + d[0] * math.cos(th) - d[1] * math.sin(th), y + d[0] * math.sin(th) + d[1] * math.cos(th)])
        np.testing.assert_allclose(cam, info["camera_pose"][:2, 3], atol=1e-12)  # the mount's horizontal offset
        seen = info["landmarks_visible"]
        assert seen.any()
        m = info["true_value"][3:].reshape(-1, 2)[seen]
        expected = np.arctan2(m[:, 1] - cam[1], m[:, 0] - cam[0]) - th
        expected = np.pi - np.mod(np.pi - expected, 2 * np.pi)
        np.testing.assert_allclose(info["features"][seen], expected, atol=1e-9)
        assert np.all(info["features"][~seen] == 0.0) and np.all(info["pixels"][~seen] == -1.0)
    env.close()


def test_info_layout_in_the_state_order() -> None:
    env = gym.make(ENV_ID)
    n = env.unwrapped.n_landmarks
    _, info = env.reset(seed=0)
    for _ in range(30):
        _, _, _, _, info = env.step(_weave(info["time"]))
    est, truth, cov = info["estimate"], info["true_value"], info["estimate_covariance"]
    assert est.shape == truth.shape == (3 + 2 * n,) and cov.shape == (3 + 2 * n, 3 + 2 * n)
    np.testing.assert_array_equal(truth[3:].reshape(-1, 2), env.unwrapped.landmarks)
    seen = info["landmarks_seen"]
    assert seen.any() and not seen.all()
    idx = np.concatenate([[0, 1, 2], (3 + 2 * np.flatnonzero(seen)[:, None] + np.arange(2)).ravel()])
    sub = cov[np.ix_(idx, idx)]
    assert np.all(np.isfinite(cov)) and np.allclose(sub, sub.T)
    assert np.linalg.eigvalsh(sub).min() > -1e-12
    rows = (3 + 2 * np.flatnonzero(~seen)[:, None] + np.arange(2)).ravel()
    assert np.all(est[rows] == 0.0)
    np.testing.assert_array_equal(cov[rows][:, rows], 1e6 * np.eye(rows.size))
    assert np.all(np.delete(cov[rows], rows, axis=1) == 0.0)
    e = est[:3] - truth[:3]
    e[2] = math.remainder(e[2], 2 * math.pi)
    assert info["pose_error"] == pytest.approx(math.sqrt(e @ e))
    err = np.where(seen, np.minimum(np.linalg.norm((est[3:] - truth[3:]).reshape(-1, 2), axis=1), 1.0), 1.0)
    assert info["map_error"] == pytest.approx(err.mean())
    assert info["estimation_error"] == pytest.approx(info["pose_error"] + info["map_error"])
    assert info["task_error"] == pytest.approx(np.linalg.norm(info["goal"] - truth[:2]))
    for key in ("camera_velocity", "base_velocity", "depths", "pixels", "rejected", "collision", "heading_error"):
        assert key in info
    env.close()


def test_pose_nees_within_the_chi_square_bounds_in_the_environment() -> None:
    """The environment's odometry noise (multiplicative wheel slip of the base) and pixel noise are the filter's
    model: the average pose NEES over seeded episodes lies within the 95 % bounds (slip 10 % to make drift matter)."""
    runs, steps = 30, 60
    nees = np.zeros(steps)
    env = gym.make(ENV_ID, odometry_noise=0.1)
    for r in range(runs):
        _, info = env.reset(seed=500 + r)
        for k in range(steps):
            _, _, _, _, info = env.step(_weave(info["time"]))
            e = info["estimate"][:3] - info["true_value"][:3]
            e[2] = math.remainder(e[2], 2 * math.pi)
            nees[k] += e @ np.linalg.solve(info["estimate_covariance"][:3, :3], e) / runs
    env.close()
    lo, hi = chi2.ppf(0.025, 3 * runs) / runs, chi2.ppf(0.975, 3 * runs) / runs
    inside = (nees >= lo) & (nees <= hi)
    assert inside.mean() >= 0.85, (lo, hi, nees.round(2))


def test_reward_terms_sum_and_the_documented_values() -> None:
    env = gym.make(ENV_ID, reward_weights={"task": 2.0, "effort": 0.5})
    _, info = env.reset(seed=2)
    d0 = info["task_error"]
    assert all(v == 0.0 for v in info["reward_terms"].values())
    action = np.array([0.5, -0.2], dtype=np.float32)
    _, reward, _, _, info = env.step(action)
    terms = info["reward_terms"]
    assert set(terms) == {"task", "estimation", "effort", "collision"}
    assert reward == sum(terms.values())
    assert terms["task"] == pytest.approx(-2.0 * min(info["task_error"] / d0, 3.0))
    assert terms["effort"] == pytest.approx(-0.5 * float(action @ action) / 2.0, rel=1e-6)
    assert terms["estimation"] == pytest.approx(-(min(info["pose_error"], 1.0) + info["map_error"]))
    assert terms["collision"] == 0.0
    env.close()


def test_collision_and_success_terminate() -> None:
    env = gym.make(ENV_ID)
    landmarks = np.array([[1.0, 0.0], [3.0, 2.0], [4.0, -2.0], [5.0, 2.0], [2.0, -2.0], [6.0, -2.5], [1.5, 2.5],
                          [3.5, -0.9]])
    _, info = env.reset(seed=0, options={"landmarks": landmarks, "pose": [0.0, 0.0, 0.0], "goal": [6.0, 0.0]})
    n = 0
    while n < 40:  # straight into the post at 1 m
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        n += 1
        if terminated:
            break
    assert terminated and info["collision"] and not info["is_success"]
    # the collision is charged the worst step cost (3 w_t + 2 w_e + w_u) for each step left of the 300
    assert info["reward_terms"]["collision"] == pytest.approx(-(50.0 + 5.01 * (300 - n)), rel=1e-12)
    assert np.linalg.norm(info["true_value"][:2] - landmarks[0]) < env.unwrapped.clearance_radius
    _, info = env.reset(seed=0, options={"landmarks": landmarks + [0.0, 0.0], "pose": [0.0, 0.0, 0.0],
                                         "goal": [0.5, 0.0]})
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["is_success"] and info["task_error"] < 0.3
    env.close()


def test_gate_rejects_about_one_percent_of_the_correct_associations() -> None:
    """With the true noise model the 99 % gate rejects about 1 % of the (correctly associated) bearings."""
    env = gym.make(ENV_ID)
    rejected = measured = 0
    for seed in range(5):
        _, info = env.reset(seed=seed)
        for _ in range(100):
            _, _, terminated, _, info = env.step(_weave(info["time"]))
            rejected += info["rejected"]
            measured += int(info["landmarks_visible"].sum())
            if terminated:
                break
    env.close()
    assert measured > 500 and rejected / measured < 0.03


def test_bad_arguments_and_options_raise() -> None:
    with pytest.raises(ValueError, match="'diffdrive'"):
        gym.make(ENV_ID, robot="panda")
    with pytest.raises(ValueError, match="measurement='image' is not implemented"):
        gym.make(ENV_ID, measurement="image")
    with pytest.raises(ValueError, match="control_mode must be 'kinematic'"):
        gym.make(ENV_ID, control_mode="dynamic")
    with pytest.raises(ValueError, match="n_landmarks"):
        gym.make(ENV_ID, n_landmarks=0)
    with pytest.raises(ValueError, match="reward_weights key"):
        gym.make(ENV_ID, reward_weights={"visibility": 1.0})
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(seed=0, options={"landmark": np.zeros((8, 2))})
    with pytest.raises(ValueError, match=r"options\['landmarks'\] must have shape \(8, 2\)"):
        env.reset(seed=0, options={"landmarks": np.zeros((3, 2))})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(6))
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)


def test_rgb_observation_shows_the_posts() -> None:
    env = gym.make(ENV_ID, obs_mode="rgb+features")
    obs, info = env.reset(seed=0, options={"pose": [0.0, 0.0, 0.0], "goal": [6.0, 0.0],
                                           "landmarks": np.array([[2.0, 0.0]] + [[6.5, 2.5 - 0.6 * i]
                                                                                  for i in range(7)])})
    assert obs["rgb"].shape == (84, 84, 3) and obs["rgb"].min() < 150
    assert info["landmarks_visible"][0]
    env.close()


def test_no_step_without_a_collision_costs_more_than_the_collision_charge_counts() -> None:
    """The collision charge assumes each skipped step would cost at most 3 w_t + 2 w_e + w_u: random driving
    (which wanders away from the goal) never finds a step that costs more."""
    env = gym.make(ENV_ID, reward_weights={"task": 2.0, "estimation": 0.5, "effort": 0.1})
    worst = env.unwrapped._worst_step_cost()
    assert worst == pytest.approx(3 * 2.0 + 2 * 0.5 + 0.1)
    rng = np.random.default_rng(3)
    lowest = 0.0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(300):
            _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if info["collision"]:
                break
            lowest = min(lowest, reward)
            if terminated or truncated:
                break
    assert -worst <= lowest < 0.0
    env.close()


def test_slam_filter_changes_the_estimate_only_and_its_default_is_v0() -> None:
    """``slam_filter`` picks the filter: the default is the standard EKF (v0, bit for bit the same trajectory as
    ``slam_filter="ekf"``); ``"oc-ekf"`` changes the estimate, never the simulated robot under the same actions."""
    runs = {}
    for kwargs in ({}, {"slam_filter": "ekf"}, {"slam_filter": "oc-ekf"}):
        env = gym.make(ENV_ID, **kwargs)
        _, info = env.reset(seed=11)
        rows = []
        for _ in range(40):
            obs, reward, _, _, info = env.step(_weave(info["time"]))
            rows.append(np.concatenate([obs, [reward], info["true_value"], info["estimate"]]))
        runs[kwargs.get("slam_filter", "default")] = (np.array(rows), info)
        env.close()
    np.testing.assert_array_equal(runs["default"][0], runs["ekf"][0])
    n = 3 + 2 * 8
    truth = slice(-2 * n, -n)
    np.testing.assert_array_equal(runs["oc-ekf"][0][:, truth], runs["ekf"][0][:, truth])
    assert np.abs(runs["oc-ekf"][1]["estimate"] - runs["ekf"][1]["estimate"]).max() > 1e-6
    assert gym.make(ENV_ID).unwrapped.ekf.observability_constrained is False
    with pytest.raises(ValueError, match="slam_filter"):
        gym.make(ENV_ID, slam_filter="fej")
    with pytest.raises(ValueError, match="run_to_time_limit must be True or False"):
        gym.make(ENV_ID, run_to_time_limit=1)


@pytest.mark.parametrize("slam_filter", ["log-dd-ekf", "gs-dd-ekf"])
def test_the_depth_filters_change_the_estimate_only(slam_filter: str) -> None:
    """``"log-dd-ekf"`` and ``"gs-dd-ekf"`` get the camera's range as the depth prior's far end, change the estimate
    and never the simulated robot under the same actions, and keep every entry of ``info`` finite."""
    runs = {}
    for name in ("dd-ekf", slam_filter):
        env = gym.make(ENV_ID, slam_filter=name)
        _, info = env.reset(seed=11)
        rows = []
        for _ in range(40):
            obs, reward, _, _, info = env.step(_weave(info["time"]))
            assert np.isfinite(info["estimate"]).all() and np.isfinite(info["estimate_covariance"]).all()
            rows.append(np.concatenate([info["true_value"], info["estimate"]]))
        runs[name] = np.array(rows)
        ekf = env.unwrapped.ekf
        env.close()
    assert ekf.max_range == env.unwrapped.max_range and ekf.divided_difference
    assert ekf.log_inverse_depth == (slam_filter == "log-dd-ekf")
    assert (ekf.depth_hypotheses > 0) == (slam_filter == "gs-dd-ekf")
    n = 3 + 2 * 8
    np.testing.assert_array_equal(runs[slam_filter][:, :n], runs["dd-ekf"][:, :n])
    assert np.abs(runs[slam_filter][:, n:] - runs["dd-ekf"][:, n:]).max() > 1e-6


def test_the_gaussian_sum_filter_changes_the_estimate_only() -> None:
    """``"gsf-dd-ekf"`` (vsenvs.estimators.gaussian_sum_slam) gets the camera's range, changes the estimate and never
    the simulated robot under the same actions, keeps every entry of ``info`` finite and reports the sum's pose
    covariance; v0's default filter stays the EKF."""
    runs = {}
    for name in ("dd-ekf", "gsf-dd-ekf"):
        env = gym.make(ENV_ID, slam_filter=name)
        _, info = env.reset(seed=11)
        rows = []
        for _ in range(40):
            obs, reward, _, _, info = env.step(_weave(info["time"]))
            assert np.isfinite(info["estimate"]).all() and np.isfinite(info["estimate_covariance"]).all()
            rows.append(np.concatenate([info["true_value"], info["estimate"]]))
        runs[name] = np.array(rows)
        ekf = env.unwrapped.ekf
        np.testing.assert_allclose(info["estimate_covariance"][:3, :3], ekf.pose_covariance, rtol=1e-9, atol=1e-15)
        env.close()
    assert isinstance(ekf, GaussianSumSLAM) and ekf.components >= 1
    assert ekf.depth_means[0] == pytest.approx(1.0 / env.unwrapped.max_range)
    n = 3 + 2 * 8
    np.testing.assert_array_equal(runs["gsf-dd-ekf"][:, :n], runs["dd-ekf"][:, :n])
    assert np.abs(runs["gsf-dd-ekf"][:, n:] - runs["dd-ekf"][:, n:]).max() > 1e-6


def test_run_to_time_limit_reports_success_and_collision_without_ending() -> None:
    landmarks = np.array([[1.0, 0.0], [3.0, 2.0], [4.0, -2.0], [5.0, 2.0], [2.0, -2.0], [6.0, -2.5], [1.5, 2.5],
                          [3.5, -0.9]])
    env = gym.make(ENV_ID, run_to_time_limit=True)
    _, info = env.reset(seed=0, options={"landmarks": landmarks, "pose": [0.0, 0.0, 0.0], "goal": [6.0, 0.0]})
    collided = steps = 0
    truncated = False
    while not truncated:  # straight through the post at 1 m, then on to the time limit
        _, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
        steps += 1
        assert not terminated
        collided += info["collision"]
        if info["collision"]:
            assert info["reward_terms"]["collision"] < -50.0
    assert collided > 0 and steps == 300
    _, info = env.reset(seed=0, options={"landmarks": landmarks, "pose": [0.0, 0.0, 0.0], "goal": [0.5, 0.0]})
    successes = 0
    for _ in range(40):  # 1 m at 0.25 m/s: through the goal at 0.5 m and 0.5 m past it
        _, _, terminated, _, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
        assert not terminated
        successes += info["is_success"]
    assert successes > 0 and not info["is_success"]  # it drove through the goal and on
    env.close()
