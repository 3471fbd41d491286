"""MobileServo-v0: the base's action mapping, the features and their interaction matrix, the observer, arguments."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.envs.mobile_servo import point_depth_interaction
from vsenvs.estimators.point_kernels import points_sigma_min
from vsenvs.geometry import inverse, twist_transform
from vsenvs.sim.diffdrive import CAMERA_TILT, DIFFDRIVE_EJE, DIFFDRIVE_EMC, unicycle_step

ENV_ID = "vsenvs/MobileServo-v0"
#: A start 2 m from the post, the post 15 deg to the left of the optical axis.
START = {"base_pose": np.array([-2.2, -0.5, 0.25])}


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()


def _features(inner, pose: np.ndarray) -> np.ndarray:
    """True s = (x, log(Z / Z*)) and the point (x, y, Z) of the marker seen from base pose (x, y, theta)."""
    wMc = inner.robot.camera_pose_at(pose)
    cP = wMc[:3, :3].T @ (inner._wP[0] - wMc[:3, 3])
    return np.array([cP[0] / cP[2], math.log(cP[2] / inner.desired_depth)]), cP


def test_feature_jacobian_matches_finite_differences_of_the_simulated_features(env) -> None:
    inner = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.reset(seed=int(rng.integers(1000)))
        pose = inner.robot.pose
        s0, cP = _features(inner, pose)
        LJ = point_depth_interaction(cP[0] / cP[2], cP[1] / cP[2], cP[2]) @ inner.robot.camera_jacobian()
        h = 1e-6
        for k, vw in enumerate(np.eye(2)):
            plus = _features(inner, np.array(unicycle_step(*pose, *(vw), h)))[0]
            minus = _features(inner, np.array(unicycle_step(*pose, *(-vw), h)))[0]
            np.testing.assert_allclose((plus - minus) / (2 * h), LJ[:, k], rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("forward", [0.20, 0.0, -0.3])
def test_feature_matrix_determinant_is_the_points_distance_ahead_of_the_axle(forward: float) -> None:
    """det(L_s cVe eJe) = cos(tau) X / Z^2 with X the point's forward coordinate in the base frame
    (docs/maths.md#mobile-servo): invertible for a camera on the axle too, singular only for a point abeam of the
    axle."""
    eMc = DIFFDRIVE_EMC.copy()
    eMc[0, 3] = forward
    J = twist_transform(inverse(eMc)) @ DIFFDRIVE_EJE
    rng = np.random.default_rng(1)
    for _ in range(50):
        x, y, Z = rng.uniform(-0.77, 0.77), rng.uniform(-0.77, 0.77), rng.uniform(0.3, 5.0)
        X = (eMc @ np.array([x * Z, y * Z, Z, 1.0]))[0]
        det = np.linalg.det(point_depth_interaction(x, y, Z) @ J)
        assert det == pytest.approx(math.cos(CAMERA_TILT) * X / Z**2, rel=1e-12, abs=1e-14)
        if forward >= 0.0:
            assert det > 0.1
    if forward < 0.0:  # the point abeam of the axle: X = 0
        y = 0.1
        Z = -forward / (math.cos(CAMERA_TILT) - y * math.sin(CAMERA_TILT))
        assert abs(np.linalg.det(point_depth_interaction(0.3, y, Z) @ J)) < 1e-12


def test_forward_motion_excites_the_depth_by_the_markers_height_above_the_camera(env) -> None:
    """sigma_min of straight driving is v^2 (x^2 cos^2 tau + (h / Z)^2), h the marker's height above the camera."""
    inner = env.unwrapped
    v = 0.3
    twist = inner.action_to_twist(np.array([v / inner.max_linear_velocity, 0.0]))
    for seed in range(5):
        _, info = env.reset(seed=seed)
        x, y = info["image_points"][:2]
        Z = info["depths"][0]
        h = inner.marker_height - inner.robot.camera_pose()[2, 3]
        assert h == pytest.approx(0.15)
        expected = v * v * (x * x * math.cos(CAMERA_TILT) ** 2 + (h / Z) ** 2)
        assert points_sigma_min(np.array([[x, y]]), twist[:3]) == pytest.approx(expected, rel=1e-9)


def test_desired_point_is_straight_ahead_at_the_desired_depth(env) -> None:
    inner = env.unwrapped
    p = inner.desired_point
    assert p[0] == pytest.approx(0.0, abs=1e-15) and p[2] == pytest.approx(inner.desired_depth)
    # The base placed so that the marker is dead ahead at that depth sees exactly that point.
    env.reset(seed=0, options={"target": np.array([0.0, 0.0])})
    e_x = inner.robot.cMe[:3, :3].T @ (p - inner.robot.cMe[:3, 3])  # the marker in e: (D, 0, h_m - r)
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    env.reset(seed=0, options={"base_pose": np.array([-e_x[0], 0.0, 0.0])})
    _, cP = _features(inner, inner.robot.pose)
    np.testing.assert_allclose(cP, p, atol=1e-12)
    assert e_x[2] == pytest.approx(inner.marker_height - inner.robot.wheel_radius)


def test_action_maps_to_the_base_velocity_and_the_camera_twist(env) -> None:
    inner = env.unwrapped
    env.reset(seed=0, options=START)
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.uniform(-1.3, 1.3, 2)
        vw = np.clip(a, -1, 1) * [inner.max_linear_velocity, inner.max_angular_velocity]
        np.testing.assert_allclose(inner.action_to_base_velocity(a), vw, rtol=1e-15)
        _, _, term, trunc, info = env.step(a.astype(np.float32))
        np.testing.assert_allclose(info["base_velocity"], inner.action_to_base_velocity(a.astype(np.float32)))
        np.testing.assert_allclose(info["camera_velocity"], inner.robot.camera_jacobian() @ info["base_velocity"],
                                   atol=1e-15)
        np.testing.assert_allclose(inner.action_to_twist(a), info["camera_velocity"], rtol=1e-6, atol=1e-7)
        inside = rng.uniform(-1, 1, 2) * [inner.max_linear_velocity, inner.max_angular_velocity]
        np.testing.assert_allclose(inner.action_to_base_velocity(inner.base_velocity_to_action(inside)), inside,
                                   rtol=1e-6)
        # twist_to_action inverts action_to_twist (least squares through cVe eJe, exact on its range)
        np.testing.assert_allclose(inner.twist_to_action(inner.action_to_twist(a)), np.clip(a, -1, 1), atol=1e-6)
        if term or trunc:
            env.reset(seed=0, options=START)
    # Outside the box the base velocity is scaled uniformly: its direction is kept.
    a = inner.base_velocity_to_action(np.array([2.0, 1.0]))
    assert a[0] == pytest.approx(1.0) and a[1] / a[0] == pytest.approx(0.5 * 0.5 / 1.0)


def test_info_reports_the_base_and_the_features(env) -> None:
    _, info = env.reset(seed=3, options=START)
    for key in ("base_pose", "odometry_pose", "base_velocity", "wheel_speeds", "image_points", "true_features",
                "desired_point", "camera_jacobian", "depth_estimates"):
        assert key in info, key
    np.testing.assert_array_equal(info["base_pose"], START["base_pose"])
    assert info["desired_features"].shape == (2,) and np.all(info["desired_features"] == 0)
    Z_hat = info["depth_estimates"][0]
    np.testing.assert_allclose(info["features"], [info["image_points"][0], math.log(Z_hat / 1.0)])
    np.testing.assert_allclose(info["true_features"][1], math.log(info["depths"][0]))
    assert info["task_error"] == pytest.approx(float(np.linalg.norm(info["true_features"])))
    assert info["estimate"][0] == pytest.approx(1.0 / Z_hat)
    assert info["true_value"][0] == pytest.approx(1.0 / info["depths"][0])


def test_depth_observer_converges_under_forward_motion(env) -> None:
    """Driving straight towards the post (the marker 0.15 m above the camera, off the direction of travel) makes its
    depth observable."""
    _, info = env.reset(seed=0, options={**START, "initial_depth": 4.0})
    assert info["estimation_error"] > 0.4
    for _ in range(60):  # 2.4 s at 0.3 m/s
        _, _, term, _, info = env.step(np.array([0.6, 0.0], dtype=np.float32))
        assert not term or info["is_success"]
    assert info["estimation_error"] < 0.01
    assert info["sigma_min"] > 0.0


def test_wheel_speed_limit_scales_a_large_command() -> None:
    env = gym.make(ENV_ID, max_linear_velocity=1.0, max_angular_velocity=3.0)
    env.reset(seed=0, options=START)
    _, _, _, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert info["wheel_limited"]
    inner = env.unwrapped
    assert np.max(np.abs(info["wheel_speeds"])) == pytest.approx(inner.robot.wheel_speed_limit)
    assert info["base_velocity"][1] / info["base_velocity"][0] == pytest.approx(3.0)  # curvature kept
    env.close()


def test_odometry_noise_makes_dead_reckoning_drift_and_is_seeded() -> None:
    runs = []
    for _ in range(2):
        env = gym.make(ENV_ID, odometry_noise=0.05)
        env.reset(seed=4, options=START)
        for _ in range(60):
            _, _, term, trunc, info = env.step(np.array([0.5, 0.3], dtype=np.float32))
            if term or trunc:
                break
        runs.append((info["base_pose"], info["odometry_pose"]))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert np.linalg.norm(runs[0][0][:2] - runs[0][1][:2]) > 1e-3


@pytest.mark.parametrize("kwargs, match", [
    ({"robot": "panda"}, "robot must be one of 'diffdrive'"),
    ({"robot": "free"}, "robot must be one of 'diffdrive'"),
    ({"control_mode": "dynamic"}, "control_mode must be 'kinematic'"),
    ({"desired_depth": -1.0}, "desired_depth"),
    ({"odometry_noise": -0.1}, "odometry_noise"),
])
def test_bad_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kwargs)


@pytest.mark.parametrize("options, match", [
    ({"pose": [0, 0, 0]}, "'base_pose', 'target', 'initial_depth'"),
    ({"base_pose": [0.0, 0.0]}, r"base_pose.*shape \(3,\)"),
    ({"base_pose": [0.5, 0.0, 0.0]}, "marker must be measured in the image"),  # the post behind the camera
    ({"target": [0.0, 0.0, 0.0]}, r"target.*shape \(2,\)"),
    ({**START, "initial_depth": -1.0}, "initial_depth"),
])
def test_bad_options_raise(env, options: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_starting_state_follows_the_documented_distribution(env) -> None:
    inner = env.unwrapped
    D, beta = [], []
    for seed in range(200):
        _, info = env.reset(seed=seed)
        x, y, th = info["base_pose"]
        c = np.array([x, y]) + 0.2 * np.array([math.cos(th), math.sin(th)])
        d = info["target_position"] - c
        D.append(np.linalg.norm(d))
        beta.append(math.atan2(d[1], d[0]) - th)
        assert info["visible"]
    beta = np.angle(np.exp(1j * np.array(beta)))
    assert inner.start_distance[0] <= min(D) and max(D) <= inner.start_distance[1]
    assert np.max(np.abs(beta)) <= inner.start_bearing + 1e-12
    assert np.mean(D) == pytest.approx(1.8, abs=0.15) and abs(np.mean(beta)) < 0.08
