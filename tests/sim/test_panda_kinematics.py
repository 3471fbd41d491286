"""The numpy Panda kinematics (used by kinematic mode) against PyBullet and against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from vsenvs.geometry import exp_se3, inverse, log_se3
from vsenvs.sim import PANDA_EMC, PANDA_HOME_Q, PANDA_JOINT_LOWER, PANDA_JOINT_UPPER, PandaRobot, Simulation
from vsenvs.sim.panda_kinematics import PandaKinematics

CONFIGS = [PANDA_HOME_Q, np.array([-0.5, 0.1, 0.3, -2.0, -0.4, 2.2, 0.0]),
           np.array([0.8, -0.4, -0.6, -2.6, 0.5, 1.9, -1.2]), np.array([2.0, 1.2, -2.5, -0.5, 2.5, 3.5, 2.8])]


@pytest.fixture(scope="module")
def pybullet_arm():
    sim = Simulation()
    arm = PandaRobot(sim, control_mode="dynamic")  # dynamic mode reads poses and Jacobians from PyBullet
    yield arm
    sim.close()


@pytest.mark.parametrize("q", CONFIGS)
def test_pose_and_jacobian_match_pybullet(pybullet_arm: PandaRobot, q: np.ndarray) -> None:
    wMc = pybullet_arm.reset(q=q)
    M, J = PandaKinematics(PANDA_EMC).camera_pose_and_jacobian(q)
    # PyBullet's link poses are single precision.
    np.testing.assert_allclose(M, wMc, atol=2e-7)
    np.testing.assert_allclose(J, pybullet_arm.camera_jacobian(), atol=2e-7)


@pytest.mark.parametrize("q", CONFIGS)
def test_jacobian_is_the_derivative_of_the_camera_pose(q: np.ndarray) -> None:
    kin = PandaKinematics(PANDA_EMC)
    M, J = kin.camera_pose_and_jacobian(q)
    h = 1e-6
    for k in range(7):
        dq = np.zeros(7)
        dq[k] = h
        # The camera twist (camera frame) of a joint velocity: log(M(q)^-1 M(q + dq)) / h, central difference.
        fd = (log_se3(inverse(M) @ kin.camera_pose(q + dq)) - log_se3(inverse(M) @ kin.camera_pose(q - dq))) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, atol=1e-8)


def test_kinematic_mode_moves_the_camera_on_the_constant_twist_path() -> None:
    sim = Simulation()
    arm = PandaRobot(sim)
    wMc0 = arm.reset()
    u = np.array([0.05, -0.1, 0.08, 0.2, -0.3, 0.4])
    arm.apply_camera_twist(u, 0.04)
    err = log_se3(inverse(wMc0 @ exp_se3(u * 0.04)) @ arm.camera_pose())
    # Two chord-Newton corrections leave a residual below 1e-5 of the displacement (linear convergence).
    assert np.linalg.norm(err) < 1e-5 * np.linalg.norm(u * 0.04)
    assert np.all(arm.joint_positions <= PANDA_JOINT_UPPER) and np.all(arm.joint_positions >= PANDA_JOINT_LOWER)
    sim.close()
