"""EyeToHandReach: the eye-to-hand interaction sign by finite differences, IBVS converging at the gain's rate with
the eye-to-hand sign and diverging with the eye-in-hand one, and bad input."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from baselines import make_baseline
from baselines.laws import eye_to_hand_twist, pinv, saturate_twist
from vsenvs.envs.ibvs_reach import DEFAULT_CDMO
from vsenvs.features import eye_to_hand_jacobian, feature_jacobian, point_interaction
from vsenvs.geometry import exp_so3

ENV_ID = "vsenvs/EyeToHandReach-v0"


def _near_goal(dx: float = 0.01, angle_deg: float = 2.0) -> np.ndarray:
    """The marker's pose in the camera a little off the desired pose (linear regime of IBVS)."""
    cMo = DEFAULT_CDMO.copy()
    cMo[:3, 3] += np.array([dx, -0.5 * dx, 0.5 * dx])
    cMo[:3, :3] = exp_so3(np.radians(angle_deg) * np.array([0.6, 0.0, 0.8])) @ cMo[:3, :3]
    return cMo


def _true_L(info: dict) -> np.ndarray:
    s = np.asarray(info["features"])
    return point_interaction(s[0::2], s[1::2], np.asarray(info["depths"]))


@pytest.mark.parametrize("robot", ["free", "panda"])
def test_image_motion_under_an_end_effector_twist_is_minus_L_cVe(robot: str) -> None:
    """Finite differences: (s(t + h) - s(t)) / h against -L_s cVe u_e (and -L_s cVe eJe q_dot on the Panda); the
    eye-in-hand sign +L_s cVe is wrong by twice the motion."""
    h = 1e-3
    env = gym.make(ENV_ID, robot=robot, dt=h)
    base = env.unwrapped
    _, info = env.reset(seed=3)
    action = np.array([0.4, -0.3, 0.2, 0.3, -0.2, 0.25], dtype=np.float32)
    L, cVe, s0 = _true_L(info), info["cVe"], np.asarray(info["features"])
    _, _, _, _, info1 = env.step(action)
    u_e = info1["camera_velocity"]
    assert np.linalg.norm(u_e) > 0.1
    rate = (np.asarray(info1["features"]) - s0) / h
    predicted = eye_to_hand_jacobian(L, cVe) @ u_e
    assert np.linalg.norm(rate - predicted) < 2e-3 * np.linalg.norm(predicted)
    wrong = (L @ cVe) @ u_e
    assert np.linalg.norm(rate - wrong) > 1.9 * np.linalg.norm(predicted)
    if robot == "panda":  # per joint velocity: -L cVe eJe (the Panda's carried frame is the marker frame e)
        eJe, q_dot = base.robot.camera_jacobian(), base.robot.joint_velocities
        joint_rate = eye_to_hand_jacobian(L, cVe, eJe) @ q_dot
        assert np.linalg.norm(rate - joint_rate) < 1e-2 * np.linalg.norm(predicted)
        np.testing.assert_allclose(eye_to_hand_jacobian(L, cVe, eJe), -feature_jacobian(L, cVe, eJe))
    env.close()


def test_the_mapped_law_is_minus_lambda_pseudo_inverse_of_L_e() -> None:
    """``ibvs`` on the eye-to-hand env commands ``-lambda L_e^+ e`` with ``L_e = -L cVe`` (ViSP's EYETOHAND_L_cVe)."""
    env = gym.make(ENV_ID, robot="free")
    base = env.unwrapped
    policy = make_baseline("ibvs:interaction=current,depth=true,gain=0.7", env)
    obs, info = env.reset(seed=5)
    e = np.asarray(info["features"]) - np.asarray(info["desired_features"])
    u_e = -0.7 * pinv(eye_to_hand_jacobian(_true_L(info), info["cVe"])) @ e
    expected = base.twist_to_action(saturate_twist(u_e, base.max_linear_velocity, base.max_angular_velocity))
    np.testing.assert_allclose(policy.predict(obs, info=info)[0], expected, atol=1e-6)
    env.close()


def _error_rate(robot: str, sign: float, steps: int, gain: float = 1.0) -> tuple[float, np.ndarray]:
    """Fitted exponential rate (1/s) of ||s - s*|| under IBVS (true depths, current L) from near the goal, the law's
    camera twist mapped to the end effector with ``sign * cVe^-1`` (sign -1: eye-to-hand, +1: eye-in-hand)."""
    env = gym.make(ENV_ID, robot=robot)
    base = env.unwrapped
    policy = make_baseline(f"ibvs:interaction=current,depth=true,gain={gain}", env)
    _, info = env.reset(seed=0, options={"cMo": _near_goal()})
    errors = [info["task_error"]]
    for _ in range(steps):
        u_c = policy.twist(info)
        u_e = -sign * eye_to_hand_twist(info["cVe"], u_c)
        a = base.twist_to_action(saturate_twist(u_e, base.max_linear_velocity, base.max_angular_velocity))
        _, _, terminated, _, info = env.step(a)
        errors.append(info["task_error"])
        if terminated:
            break
    env.close()
    errors = np.array(errors)
    t = base.dt * np.arange(errors.size)
    return float(-np.polyfit(t, np.log(errors), 1)[0]), errors


@pytest.mark.parametrize("robot", ["free", "panda"])
def test_ibvs_converges_at_the_gain_rate_with_the_eye_to_hand_sign(robot: str) -> None:
    """Ideal case (true depths, current L, no noise): ||e|| decays as exp(-lambda t); with the per-step update
    e_{k+1} = (1 - lambda dt) e_k the fitted rate is -ln(1 - lambda dt) / dt = 1.02 lambda at dt = 0.04 s."""
    gain = 1.0
    rate, errors = _error_rate(robot, -1.0, 25, gain)
    expected = -math.log(1.0 - gain * 0.04) / 0.04
    assert abs(rate - expected) < 0.03 * expected, (rate, expected)
    assert errors[-1] < 0.45 * errors[0]


@pytest.mark.parametrize("robot", ["free", "panda"])
def test_ibvs_diverges_with_the_eye_in_hand_sign(robot: str) -> None:
    """The eye-in-hand sign (+cVe^-1 u_c, i.e. L_e = +L cVe) makes e_dot = +lambda e: the error grows at the gain's
    rate (1 + lambda dt per step)."""
    gain = 1.0
    rate, errors = _error_rate(robot, +1.0, 10, gain)
    assert np.all(np.diff(errors) > 0.0)
    expected = -math.log(1.0 + gain * 0.04) / 0.04  # negative: growth
    assert abs(rate - expected) < 0.05 * abs(expected), (rate, expected)


def test_ibvs_succeeds_from_the_default_starts_of_the_free_marker() -> None:
    """The environment's own starts (rotations up to 30 degrees): IBVS with the true depths reaches the goal from
    each of 10 seeded starts, and with the eye-in-hand sign from none (the marker is lost, or the error has more than
    doubled at the time limit: the marker recedes from the camera and its image shrinks towards the centre)."""
    env = gym.make(ENV_ID, robot="free")
    base = env.unwrapped
    policy = make_baseline("ibvs:interaction=current,depth=true", env)
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        e0 = info["task_error"]
        for _ in range(250):
            obs, _, terminated, truncated, info = env.step(policy.predict(obs, info=info)[0])
            if terminated or truncated:
                break
        assert info["is_success"], seed
        obs, info = env.reset(seed=seed)
        for _ in range(250):
            u_e = eye_to_hand_twist(info["cVe"], -policy.twist(info))  # +cVe^-1 u_c: the eye-in-hand sign
            a = base.twist_to_action(saturate_twist(u_e, base.max_linear_velocity, base.max_angular_velocity))
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
        assert not info["is_success"], seed
        assert not info["visible"] or info["task_error"] > 2.0 * e0, (seed, e0, info["task_error"])
    env.close()


def test_pbvs_reaches_the_goal_with_the_eye_to_hand_sign() -> None:
    env = gym.make(ENV_ID, robot="free")
    policy = make_baseline("pbvs:pose=estimated", env)
    obs, info = env.reset(seed=2)
    for _ in range(250):
        obs, _, terminated, truncated, info = env.step(policy.predict(obs, info=info)[0])
        if terminated or truncated:
            break
    assert info["is_success"]
    env.close()


def test_the_observer_sees_the_relative_twist_and_the_info_names_the_frames() -> None:
    env = gym.make(ENV_ID, robot="free")
    base = env.unwrapped
    _, info = env.reset(seed=1)
    wMc = info["camera_pose"]
    _, _, _, _, info = env.step(np.array([0.5, 0.0, 0.0, 0.0, 0.2, 0.0], dtype=np.float32))
    np.testing.assert_array_equal(info["camera_pose"], wMc)  # the camera is fixed
    np.testing.assert_allclose(np.linalg.inv(wMc) @ info["end_effector_pose"], info["cMo"], atol=1e-12)
    np.testing.assert_allclose(info["relative_velocity"], -info["cVe"] @ info["camera_velocity"], atol=1e-12)
    cP = base.points_camera()
    np.testing.assert_allclose(info["depths"], cP[:, 2], atol=1e-12)
    env.close()


def test_bad_input_raises_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="cVe"):
        eye_to_hand_jacobian(np.zeros((8, 6)), np.zeros((6, 5)))
    with pytest.raises(ValueError, match="eJe"):
        eye_to_hand_jacobian(np.zeros((8, 6)), np.eye(6), np.zeros((5, 7)))
    with pytest.raises(ValueError, match="u_c"):
        eye_to_hand_twist(np.eye(6), np.full(6, np.nan))
    env = gym.make(ENV_ID, robot="free")
    behind = DEFAULT_CDMO.copy()
    behind[2, 3] = -0.5
    with pytest.raises(ValueError, match="options\\['cMo'\\]"):
        env.reset(seed=0, options={"cMo": behind})
    with pytest.raises(ValueError, match="does not support"):
        make_baseline("ibvs-pi", env)
    env.close()
