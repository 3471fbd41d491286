"""VisualInertialCalib's step at the IMU rate (compiled sample motion, readings and observer runs) against its
definition written sample by sample with the public pieces: the robot's twist, body_motion, Imu.measure and the
observer's update."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.envs.visual_inertial import ROTATION_SCALE_DEG, _midpose, _sample_motion
from vsenvs.geometry import exp_se3, inverse, log_se3, rotation_error_deg, theta_u
from vsenvs.sim import body_motion


def test_compiled_sample_motion_matches_geometry() -> None:
    rng = np.random.default_rng(0)
    n, h = 6, 0.005
    poses = [exp_se3(rng.normal(0.0, 0.6, 6))]
    realised = rng.normal(0.0, 1.0, (n, 6))
    for j in range(n):
        poses.append(poses[-1] @ exp_se3(realised[j] * h))
    poses = np.array(poses)
    before = rng.normal(0.0, 1.0, 6)
    wMc, u_dot = _sample_motion(poses, realised, before, h)
    for j in range(n):
        mid = poses[j] @ exp_se3(0.5 * log_se3(inverse(poses[j]) @ poses[j + 1]))
        np.testing.assert_allclose(wMc[j], mid, atol=1e-13)
        np.testing.assert_allclose(wMc[j], poses[j] @ exp_se3(0.5 * h * realised[j]), atol=1e-12)
        np.testing.assert_allclose(u_dot[j], (realised[j] - (before if j == 0 else realised[j - 1])) / h, rtol=1e-15)
    # a rotation of almost pi between the two poses
    A = exp_se3(np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.4]))
    B = A @ exp_se3(np.array([0.2, 0.0, 0.1, 0.0, np.pi - 1e-6, 0.0]))
    np.testing.assert_allclose(_midpose(A, B), A @ exp_se3(0.5 * log_se3(inverse(A) @ B)), atol=1e-9)


def _reference_step(env: gym.Env, state: dict, action: np.ndarray) -> dict:
    """One control step sample by sample through the public pieces (the env docstring's definition): the twist ramps
    from the previous command, the IMU is sampled at the middle of each sub-step, the frame at the last sample."""
    e = env.unwrapped
    u_new = e._action_and_twist(action)[1]  # the step's own mapping of the action
    n = e.imu_substeps
    h = e.dt / n
    readings = []
    for j in range(n):
        u_mid = state["u_prev"] + (u_new - state["u_prev"]) * ((j + 0.5) / n)
        wMc0 = e.robot.camera_pose()
        realised = e.robot.apply_camera_twist(u_mid, h).applied
        u_dot = (realised - state["applied_prev"]) / h
        state["applied_prev"] = realised
        wMc1 = e.robot.camera_pose()
        wMc_mid = wMc0 @ exp_se3(0.5 * log_se3(inverse(wMc0) @ wMc1))
        reading = e.imu.measure(*body_motion(wMc_mid, realised, u_dot, e.imu.bMc))
        readings.append(np.concatenate(reading))
        frame = None
        if j == n - 1:
            meas = e._measure()  # the env's camera frame (and its pixel noise, drawn after the IMU noise)
            frame = e._pose_meas if meas.visible else None
        e.observer.update(frame, reading, h)
    state["u_prev"] = u_new
    est = e.observer.estimate
    return {"imu_mean": np.mean(readings, axis=0), "estimate": est, "visible": meas.visible,
            "rotation_error_deg": rotation_error_deg(e.imu.bRc, est.bRc),
            "packed": np.concatenate([np.degrees(theta_u(est.bRc)), est.gyro_bias, est.accel_bias])}


@pytest.mark.parametrize("robot, pixel_noise", [("free", 0.0), ("free", 0.5), ("panda", 0.0)])
def test_step_is_the_sample_by_sample_definition(robot: str, pixel_noise: float) -> None:
    env = gym.make("vsenvs/VisualInertialCalib-v0", robot=robot, pixel_noise=pixel_noise)
    ref = gym.make("vsenvs/VisualInertialCalib-v0", robot=robot, pixel_noise=pixel_noise)
    env.reset(seed=4)
    ref.reset(seed=4)
    state = {"u_prev": np.zeros(6), "applied_prev": np.zeros(6)}
    rng = np.random.default_rng(5)
    steps = 0
    for _ in range(30):
        a = rng.uniform(-0.4, 0.4, 6).astype(np.float32)
        obs, reward, terminated, _, info = env.step(a)
        expected = _reference_step(ref, state, a)
        e = env.unwrapped
        np.testing.assert_array_equal(info["camera_pose"], ref.unwrapped.robot.camera_pose())
        assert info["visible"] == expected["visible"]
        np.testing.assert_allclose(e._imu_mean, expected["imu_mean"], rtol=1e-12, atol=1e-12)
        est, exp_est = e.observer.estimate, expected["estimate"]
        for name in ("wRb", "gyro_bias", "bRc", "position", "velocity", "accel_bias"):
            np.testing.assert_allclose(getattr(est, name), getattr(exp_est, name), rtol=1e-10, atol=1e-12,
                                       err_msg=name)
        assert e.observer.delta == pytest.approx(ref.unwrapped.observer.delta, rel=1e-9, abs=1e-9)
        assert info["k3"] == pytest.approx(ref.unwrapped.observer.k3_current, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(info["estimate"], expected["packed"], rtol=1e-10, atol=1e-12)
        assert info["rotation_error_deg"] == pytest.approx(expected["rotation_error_deg"], rel=1e-9)
        assert info["reward_terms"]["rotation"] == pytest.approx(
            -min(expected["rotation_error_deg"] / ROTATION_SCALE_DEG, 2.0), rel=1e-9)
        np.testing.assert_allclose(obs[:6], expected["imu_mean"].astype(np.float32), rtol=1e-6)
        steps += 1
        if terminated:
            break
    assert steps >= 10
    assert np.max(np.abs(info["estimate"][:3])) > 0.0  # the calibration estimate moved from identity
    env.close()
    ref.close()


def test_losing_the_target_costs_the_worst_step_for_every_step_left() -> None:
    """A failure at step n of the 800 is charged -(w_v + c (800 - n)), c = 2 (w_r + w_g + w_a) + w_u: losing the
    target early (which a flat -w_v made the best return) costs more than any way of estimating to the end, since
    no step that keeps the target costs more than c (checked on the steps before the loss)."""
    env = gym.make("vsenvs/VisualInertialCalib-v0", robot="free")
    env.reset(seed=4)
    worst = 2.0 * 3 + 0.01
    action = np.array([1.0, 0, 0, 0, 0, 0], dtype=np.float32)  # full speed sideways: the discs leave the image
    rewards = []
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        if terminated:
            break
    n = len(rewards)
    assert terminated and not info["visible"] and not info["is_success"]
    assert info["reward_terms"]["visibility"] == pytest.approx(-(50.0 + worst * (800 - n)), rel=1e-12)
    assert min(rewards[:-1]) >= -worst
    assert sum(rewards) < -worst * 800
    env.close()
