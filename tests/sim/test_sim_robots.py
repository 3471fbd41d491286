"""Panda with eye-in-hand camera and free camera: twist tracking, Jacobian, camera frame, limits, determinism."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pybullet_data
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.geometry import exp_se3, homogeneous, integrate_pose, inverse, log_se3, rotation_about
from vsenvs.se3_kernels import rigid_between, se3_exp, se3_log
from vsenvs.sim import (
    DEFAULT_CAMERA_POSE,
    PANDA_EMC,
    PANDA_HOME_Q,
    PANDA_JOINT_LOWER,
    PANDA_JOINT_UPPER,
    PANDA_VELOCITY_LIMITS,
    FreeCamera,
    PandaRobot,
    Simulation,
    TwistResult,
    make_robot,
)
from vsenvs.sim.resolved_rate import dls, factorize, kinematic_step, masked_svd, solve

DT = 0.05
TWISTS = {
    "vx": [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
    "vy": [0.0, -0.2, 0.0, 0.0, 0.0, 0.0],
    "vz": [0.0, 0.0, 0.2, 0.0, 0.0, 0.0],
    "wx": [0.0, 0.0, 0.0, 0.5, 0.0, 0.0],
    "wy": [0.0, 0.0, 0.0, 0.0, -0.5, 0.0],
    "wz": [0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
    "mixed": [0.12, -0.1, 0.11, 0.3, -0.25, 0.3],
    "mixed2": [-0.15, 0.1, -0.08, -0.2, 0.35, -0.25],
}


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    yield s
    s.close()


@pytest.fixture(scope="module")
def panda(sim: Simulation) -> PandaRobot:
    return make_robot("panda", sim)


@pytest.fixture()
def arm(panda: PandaRobot) -> PandaRobot:
    panda.reset()
    return panda


def measured_twist(M0: np.ndarray, M1: np.ndarray, dt: float) -> np.ndarray:
    return log_se3(inverse(M0) @ M1) / dt


# ---------------------------------------------------------------------------------------------- independent FK
def _rpy(r: float, p: float, y: float) -> np.ndarray:
    return rotation_about("z", y) @ rotation_about("y", p) @ rotation_about("x", r)


def urdf_camera_pose(q: np.ndarray) -> np.ndarray:
    """Camera pose from the URDF's joint origins (parsed here, no PyBullet) and the documented PANDA_EMC."""
    root = ET.parse(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf").getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    chain = [f"panda_joint{i}" for i in range(1, 9)] + ["panda_hand_joint"]
    M = np.eye(4)
    for k, name in enumerate(chain):
        j = joints[name]
        o = j.find("origin")
        xyz = [float(x) for x in o.get("xyz", "0 0 0").split()]
        rpy = [float(x) for x in o.get("rpy", "0 0 0").split()]
        M = M @ homogeneous(_rpy(*rpy), np.array(xyz))
        if j.get("type") == "revolute":
            axis = np.array([float(x) for x in j.find("axis").get("xyz").split()])
            M = M @ homogeneous(rotation_about(axis, q[k]), np.zeros(3))
    return M @ PANDA_EMC


CONFIGS = [
    PANDA_HOME_Q,
    PANDA_HOME_Q + np.array([0.3, 0.2, -0.2, 0.3, 0.2, -0.3, 0.5]),
    np.array([-0.5, 0.1, 0.3, -2.0, -0.4, 2.2, 0.0]),
    np.array([0.8, -0.4, -0.6, -2.6, 0.5, 1.9, -1.2]),
]


@pytest.mark.parametrize("q", CONFIGS)
def test_camera_pose_is_the_documented_mount(arm: PandaRobot, q: np.ndarray) -> None:
    wMc = arm.reset(q=q)
    np.testing.assert_allclose(wMc, urdf_camera_pose(q), atol=1e-6)
    np.testing.assert_array_equal(arm.joint_positions, q)
    np.testing.assert_array_equal(arm.eMc, PANDA_EMC)


def test_home_pose_looks_down_with_image_up_forward(arm: PandaRobot) -> None:
    # The documented mount: 5 cm along the hand z, camera x along the hand y, optical axis along the hand z.
    np.testing.assert_allclose(PANDA_EMC, [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0.05], [0, 0, 0, 1]], atol=1e-15)
    wMc = arm.camera_pose()
    np.testing.assert_allclose(wMc, DEFAULT_CAMERA_POSE, atol=1e-6)
    np.testing.assert_allclose(wMc[:3, 2], (0.0, 0.0, -1.0), atol=1e-9)  # optical axis down
    np.testing.assert_allclose(-wMc[:3, 1], (1.0, 0.0, 0.0), atol=1e-9)  # image up = away from the robot
    assert 0.5 < wMc[2, 3] < 0.6


@pytest.mark.parametrize("q", CONFIGS)
def test_eye_in_hand_render_agrees_with_projection(sim: Simulation, arm: PandaRobot, q: np.ndarray) -> None:
    """World markers placed independently of the camera: detected centroids match the analytic projection."""
    camera = PinholeCamera.from_fov(320, 240, 60.0)
    wMc = arm.reset(q=q)
    wMc_urdf = urdf_camera_pose(q)
    rng = np.random.default_rng(7)
    # Fixed world points chosen in front of this configuration's camera, from the URDF pose only.
    cP = np.c_[rng.uniform(-0.2, 0.2, 4), rng.uniform(-0.15, 0.15, 4), rng.uniform(0.5, 0.8, 4)]
    wP = (wMc_urdf @ np.c_[cP, np.ones(4)].T).T[:, :3]
    sim.clear_targets()
    for i, P in enumerate(wP):
        sim.add_points(f"m{i}", P[None, :], radius=0.008)
    rgb = sim.render(camera, wMc)
    mask = ((rgb[:, :, 0] > 120) & (rgb[:, :, 1] < 60)).astype(np.uint8)
    n, labels = cv2.connectedComponents(mask)
    assert n - 1 == 4
    found = []
    for k in range(1, n):
        m = cv2.moments((labels == k).astype(np.uint8), binaryImage=True)
        found.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
    found = np.array(found)
    expected = camera.project(cP).pixels
    for uv in expected:
        assert np.min(np.linalg.norm(found - uv, axis=1)) < 1.0
    sim.clear_targets()


# ---------------------------------------------------------------------------------------------- Jacobian
@pytest.mark.parametrize("q", CONFIGS[:3])
def test_camera_jacobian_matches_finite_differences(arm: PandaRobot, q: np.ndarray) -> None:
    arm.reset(q=q)
    J = arm.camera_jacobian()
    assert J.shape == (6, 7)
    M0 = arm.camera_pose()
    # PyBullet's link poses are single precision (~3e-8), hence a step of 1e-3 rad: truncation ~1e-7,
    # round-off ~3e-5 on the columns.
    h = 1e-3
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        Mp, Mm = arm.reset(q=q + dq), arm.reset(q=q - dq)
        col = (log_se3(inverse(M0) @ Mp) - log_se3(inverse(M0) @ Mm)) / (2 * h)
        np.testing.assert_allclose(J[:, j], col, atol=2e-4)
    arm.reset(q=q)


def test_camera_jacobian_is_cVe_eJe(arm: PandaRobot) -> None:
    """The point and the frame of the Jacobian: a hand-frame twist maps to the camera through cVe."""
    from vsenvs.geometry import twist_transform

    q = CONFIGS[1]
    arm.reset(q=q)
    h = 1e-3
    eJe = np.zeros((6, 7))
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        wMe = [M @ inverse(PANDA_EMC) for M in (arm.reset(q=q + dq), arm.reset(q=q - dq))]
        eJe[:, j] = log_se3(inverse(wMe[1]) @ wMe[0]) / (2 * h)
    arm.reset(q=q)
    np.testing.assert_allclose(arm.camera_jacobian(), twist_transform(inverse(PANDA_EMC)) @ eJe, atol=2e-4)


# ---------------------------------------------------------------------------------------------- twist tracking
@pytest.mark.parametrize("name", list(TWISTS))
def test_panda_realises_constant_twist_within_one_percent(arm: PandaRobot, name: str) -> None:
    u = np.array(TWISTS[name])
    M = arm.camera_pose()
    for _ in range(15):
        res = arm.apply_camera_twist(u, DT)
        M1 = arm.camera_pose()
        realised = measured_twist(M, M1, DT)
        assert np.linalg.norm(realised - u) / np.linalg.norm(u) < 0.01
        np.testing.assert_allclose(res.applied, realised, atol=1e-12)
        assert res.ratio > 0.99 and not res.limited
        M = M1


def test_euler_alone_is_not_enough(sim: Simulation) -> None:
    """Why the corrector exists: the first-order step misses the 1 % target at dt = 0.05 s."""
    u = np.array(TWISTS["mixed"])
    errors = {}
    for it in (0, 2):
        with Simulation() as other:
            robot = PandaRobot(other, corrector_iterations=it)
            M0 = robot.camera_pose()
            robot.apply_camera_twist(u, DT)
            errors[it] = np.linalg.norm(measured_twist(M0, robot.camera_pose(), DT) - u) / np.linalg.norm(u)
    assert errors[0] > 0.01 > 100 * errors[2]


def test_one_robot_per_simulation(sim: Simulation, panda: PandaRobot) -> None:
    with pytest.raises(ValueError, match="one robot"):
        PandaRobot(sim)
    state = sim.save_state()
    with Simulation() as other:
        other.load_urdf("extra", "cube_small.urdf")
        snapshot = other.save_state()
        other.load_urdf("extra2", "cube_small.urdf")
        with pytest.raises(ValueError, match="not a snapshot of the current scene"):
            other.restore_state(snapshot)
    sim.restore_state(state)


def test_zero_twist_keeps_the_pose(arm: PandaRobot) -> None:
    M = arm.camera_pose()
    res = arm.apply_camera_twist(np.zeros(6), DT)
    np.testing.assert_allclose(arm.camera_pose(), M, atol=1e-12)
    assert res.ratio == 1.0 and not res.limited


# ---------------------------------------------------------------------------------------------- limits
def test_joint_limits_hold_over_long_random_runs(arm: PandaRobot) -> None:
    rng = np.random.default_rng(0)
    scale = np.array([0.3, 0.3, 0.3, 1.0, 1.0, 1.0])
    limited = 0
    u = np.zeros(6)
    for k in range(2000):
        if k % 25 == 0:  # persistent random directions drive the arm into its limits
            u = rng.uniform(-1.0, 1.0, 6) * scale
        res = arm.apply_camera_twist(u, DT)
        q = arm.joint_positions
        assert np.all(q >= PANDA_JOINT_LOWER) and np.all(q <= PANDA_JOINT_UPPER), (k, q)
        assert np.all(np.abs(arm.joint_velocities) <= PANDA_VELOCITY_LIMITS * (1 + 1e-9)), k
        assert 0.0 <= res.ratio <= 1.0
        limited += res.limited
    assert limited > 50  # the run did reach limits


def test_joint_at_its_limit_is_clamped_and_the_others_carry_the_twist(arm: PandaRobot) -> None:
    q = PANDA_HOME_Q.copy()
    q[6] = PANDA_JOINT_UPPER[6]
    arm.reset(q=q)
    assert arm.camera_jacobian()[5, 6] > 0.99  # joint 7 alone would turn the camera about +z
    u = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    for _ in range(20):
        M0 = arm.camera_pose()
        res = arm.apply_camera_twist(u, DT)
        assert arm.joint_positions[6] == PANDA_JOINT_UPPER[6]
        assert np.linalg.norm(measured_twist(M0, arm.camera_pose(), DT) - u) / np.linalg.norm(u) < 0.01
        assert res.ratio > 0.99


def test_sustained_push_into_a_limit_is_reported(arm: PandaRobot) -> None:
    u = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # spin about the optical axis until every joint is spent
    for _ in range(400):
        res = arm.apply_camera_twist(u, DT)
    assert res.limited and res.ratio < 0.1
    q = arm.joint_positions
    assert np.all(q >= PANDA_JOINT_LOWER) and np.all(q <= PANDA_JOINT_UPPER)


def test_velocity_limits_scale_the_step_uniformly(arm: PandaRobot) -> None:
    u = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 2.0])  # far beyond what the joints can do in one step
    M0 = arm.camera_pose()
    res = arm.apply_camera_twist(u, DT)
    assert res.limited and 0.05 < res.ratio < 1.0
    assert np.max(np.abs(arm.joint_velocities) / PANDA_VELOCITY_LIMITS) == pytest.approx(0.95, abs=0.02)
    realised = measured_twist(M0, arm.camera_pose(), DT)
    cos = realised @ u / (np.linalg.norm(realised) * np.linalg.norm(u))
    assert cos > 0.999  # same direction as the command


def test_near_singularity_joint_velocities_stay_bounded(arm: PandaRobot) -> None:
    stretched = np.array([0.0, 0.05, 0.0, -0.0698, 0.0, 0.3, 0.785])  # elbow straight, wrist nearly aligned
    arm.reset(q=stretched)
    assert arm.manipulability < arm.manipulability_threshold
    J = arm.camera_jacobian()
    U, s, Vt = np.linalg.svd(J)
    u_bad = 0.2 * U[:, 5]  # the least reachable direction
    undamped = np.linalg.pinv(J) @ u_bad
    assert np.max(np.abs(undamped)) > 2.0  # what an undamped inverse would ask for
    res = arm.apply_camera_twist(u_bad, DT)
    assert res.limited
    assert np.max(np.abs(arm.joint_velocities)) < 0.5 * np.max(np.abs(undamped))
    rng = np.random.default_rng(1)
    for _ in range(200):
        res = arm.apply_camera_twist(0.2 * U[:, 5] + 0.05 * rng.normal(size=6), DT)
        assert np.all(np.isfinite(arm.joint_velocities))
        assert np.all(np.abs(arm.joint_velocities) <= PANDA_VELOCITY_LIMITS * (1 + 1e-9))
        q = arm.joint_positions
        assert np.all(q >= PANDA_JOINT_LOWER) and np.all(q <= PANDA_JOINT_UPPER)


def test_no_damping_in_the_workspace(arm: PandaRobot) -> None:
    assert arm.manipulability > 5 * arm.manipulability_threshold
    for q in CONFIGS[:2]:
        arm.reset(q=q)
        assert arm.manipulability > arm.manipulability_threshold


# ---------------------------------------------------------------------------------------------- reset
def test_reset_is_exact_and_runs_are_bit_identical(arm: PandaRobot) -> None:
    rng = np.random.default_rng(5)
    us = rng.uniform(-0.2, 0.2, (30, 6))

    def run() -> list[np.ndarray]:
        poses = [arm.reset(q=CONFIGS[2])]
        for u in us:
            arm.apply_camera_twist(u, DT)
            poses.append(arm.camera_pose())
        return poses

    a, b = run(), run()
    for Ma, Mb in zip(a, b):
        np.testing.assert_array_equal(Ma, Mb)
    np.testing.assert_array_equal(arm.reset(), arm.reset())


def test_in_place_kinematic_step_equals_the_pure_one(arm: PandaRobot) -> None:
    """The step the arm runs (state overwritten in place) is the tested pure kernel, bit for bit, and leaves no
    alias between the returned twist and the arm's state."""
    rng = np.random.default_rng(11)
    arm.reset(q=CONFIGS[1])
    kin = arm._kinematics
    for u in rng.uniform(-0.3, 0.3, (40, 6)):
        q0, M0, J0 = arm.joint_positions, arm.camera_pose(), arm.camera_jacobian()
        q1, M1, J1, applied, limited = kinematic_step(
            kin.origins, kin.tail, q0, M0, J0, u, DT, arm.velocity_limits, 0.95, arm.lower, arm.upper,
            arm.damping, arm.manipulability_threshold, arm.corrector_iterations)
        res = arm.apply_camera_twist(u, DT)
        np.testing.assert_array_equal(arm.joint_positions, q1)
        np.testing.assert_array_equal(arm.camera_pose(), M1)
        np.testing.assert_array_equal(arm.camera_jacobian(), J1)
        np.testing.assert_array_equal(arm.joint_velocities, (q1 - q0) / DT)
        np.testing.assert_array_equal(res.applied, applied)
        assert res.limited == limited
        res.applied[:] = 0.0  # the caller's copy
        assert np.array_equal(arm.camera_pose(), M1)


def test_a_sequence_of_twists_equals_one_call_per_twist(arm: PandaRobot) -> None:
    """_apply_sequence (one compiled call on the kinematic Panda and the free camera) is n _apply calls, bit for
    bit, and leaves the robot in the same state."""
    us = np.random.default_rng(12).uniform(-0.2, 0.2, (10, 6))
    for robot, reset in ((arm, lambda r: r.reset(q=CONFIGS[1])), (FreeCamera(), lambda r: r.reset())):
        reset(robot)
        applied, poses = robot._apply_sequence(us, 0.004)
        state = (robot.camera_pose(), robot.joint_velocities)
        reset(robot)
        ref_poses = [robot.camera_pose()]
        ref_applied = []
        for u in us:
            ref_applied.append(robot._apply(u, 0.004)[0])
            ref_poses.append(robot.camera_pose())
        np.testing.assert_array_equal(applied, np.array(ref_applied))
        np.testing.assert_array_equal(poses, np.array(ref_poses))
        np.testing.assert_array_equal(state[0], robot.camera_pose())
        np.testing.assert_array_equal(state[1], robot.joint_velocities)


def test_reset_to_a_camera_pose(arm: PandaRobot) -> None:
    goal = DEFAULT_CAMERA_POSE @ exp_se3(np.array([0.05, -0.04, 0.1, 0.2, -0.1, 0.4]))
    wMc = arm.reset(wMc=goal)
    np.testing.assert_allclose(wMc, goal, atol=1e-6)
    far = homogeneous(np.eye(3), np.array([3.0, 0.0, 0.5]))
    with pytest.raises(ValueError, match="not reachable"):
        arm.reset(wMc=far)
    with pytest.raises(ValueError, match="not both"):
        arm.reset(q=PANDA_HOME_Q, wMc=goal)


def test_dynamic_mode_tracks_and_is_deterministic() -> None:
    with Simulation() as s:
        robot = make_robot("panda", s, control_mode="dynamic")
        u = np.array(TWISTS["mixed"]) * 0.5

        def run() -> list[np.ndarray]:
            robot.reset()
            out = []
            for _ in range(10):
                M0 = robot.camera_pose()
                res = robot.apply_camera_twist(u, 0.04)
                np.testing.assert_allclose(res.applied, measured_twist(M0, robot.camera_pose(), 0.04), atol=1e-12)
                assert np.linalg.norm(res.applied - u) / np.linalg.norm(u) < 0.02
                out.append(robot.camera_pose())
            return out

        for Ma, Mb in zip(run(), run()):
            np.testing.assert_array_equal(Ma, Mb)
        q = robot.joint_positions
        assert np.all(q >= PANDA_JOINT_LOWER - 1e-3) and np.all(q <= PANDA_JOINT_UPPER + 1e-3)


# ---------------------------------------------------------------------------------------------- free camera
def test_free_camera_is_exact() -> None:
    cam = make_robot("free", None)
    assert isinstance(cam, FreeCamera)
    np.testing.assert_array_equal(cam.reset(), DEFAULT_CAMERA_POSE)
    rng = np.random.default_rng(2)
    M = cam.camera_pose()
    for _ in range(200):
        u = rng.uniform(-1.0, 1.0, 6)
        res = cam.apply_camera_twist(u, 0.04)
        assert isinstance(res, TwistResult)
        np.testing.assert_array_equal(res.applied, u)
        assert res.ratio == 1.0 and res.limited is False
        M1 = cam.camera_pose()
        np.testing.assert_allclose(measured_twist(M, M1, 0.04), u, atol=1e-10)
        np.testing.assert_allclose(M1, integrate_pose(M, u, 0.04), atol=1e-15)
        M = M1
    np.testing.assert_array_equal(cam.camera_jacobian(), np.eye(6))
    start = homogeneous(rotation_about("y", 0.3), np.array([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(cam.reset(wMc=start), start)
    with pytest.raises(ValueError, match="no joints"):
        cam.reset(q=np.zeros(7))


# ---------------------------------------------------------------------------------------------- compiled kernels
def test_compiled_se3_maps_match_geometry() -> None:
    rng = np.random.default_rng(4)
    for angle in (0.0, 1e-9, 1e-5, 3e-3, 0.0101, 0.5, 2.0, 3.0, 3.1, 3.14159):
        for _ in range(10):
            u = rng.normal(size=6)
            n = np.linalg.norm(u[3:])
            u[3:] = u[3:] / n * angle
            M = se3_exp(u)
            np.testing.assert_allclose(M, exp_se3(u), atol=1e-9)
            np.testing.assert_allclose(se3_log(M), u, atol=1e-8 if angle > 3.14 else 1e-9)
            np.testing.assert_allclose(se3_log(M), log_se3(M), atol=1e-9)
            B = exp_se3(rng.normal(size=6))
            np.testing.assert_allclose(rigid_between(M, B), inverse(M) @ B, atol=1e-14)
    # exactly pi: the axis comes from the symmetric part, the translation from the half-angle form
    M = exp_se3(np.array([0.1, -0.2, 0.3, 0.0, np.pi, 0.0]))
    np.testing.assert_allclose(se3_exp(se3_log(M)), M, atol=1e-12)


@pytest.mark.parametrize("mask", [(1, 1, 1, 1, 1, 1, 1), (1, 1, 0, 1, 1, 1, 1), (1, 0, 1, 1, 0, 1, 1),
                                  (0, 0, 1, 1, 0, 1, 0)])
def test_masked_svd_matches_lapack(mask) -> None:
    rng = np.random.default_rng(sum(mask))
    active = np.array(mask, dtype=bool)
    for _ in range(20):
        J = rng.normal(size=(6, 7))
        U, s, W = masked_svd(J, active)
        np.testing.assert_allclose(U @ W.T, np.where(active, J, 0.0), atol=1e-12)
        np.testing.assert_allclose(U.T @ U, np.eye(6), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(W, axis=0), s, atol=1e-12)
        np.testing.assert_allclose(np.sort(s)[::-1][: active.sum()], np.linalg.svd(J[:, active], compute_uv=False),
                                   rtol=1e-10)
        assert np.all(np.sort(s)[: 6 - min(6, active.sum())] < 1e-13)  # the rank defect shows as zeros


@pytest.mark.parametrize("mask", [(1, 1, 1, 1, 1, 1, 1), (1, 1, 0, 1, 1, 1, 1), (1, 0, 1, 1, 0, 1, 1)])
@pytest.mark.parametrize("lam2", [0.0, 1e-4, 0.0025])
def test_cholesky_least_squares_equals_the_svd_form(mask, lam2) -> None:
    """J_a^T (J_a J_a^T + lam2 I)^-1 r against sum_i s_i / (s_i^2 + lam2) v_i u_i^T r, and against numpy."""
    rng = np.random.default_rng(7)
    active = np.array(mask, dtype=bool)
    for _ in range(20):
        J, r = rng.normal(size=(6, 7)), rng.normal(size=6)
        cholesky, L, U, s, W = factorize(J, active, lam2)
        assert cholesky == (lam2 > 0.0 or active.sum() >= 6)  # rank-deficient and undamped: the SVD form
        dq = solve(J, active, lam2, cholesky, L, U, s, W, r)
        Us, ss, Ws = masked_svd(J, active)
        np.testing.assert_allclose(dq, dls(Us, ss, Ws, r, lam2), atol=1e-10)
        Ja = J[:, active]
        ref = np.zeros(7)
        ref[active] = (np.linalg.pinv(Ja) @ r if lam2 == 0.0
                       else Ja.T @ np.linalg.solve(Ja @ Ja.T + lam2 * np.eye(6), r))
        np.testing.assert_allclose(dq, ref, atol=1e-9)


# ---------------------------------------------------------------------------------------------- bad input
def test_unknown_robot_or_mode(sim: Simulation) -> None:
    with pytest.raises(ValueError, match="robot must be one of 'panda', 'free'"):
        make_robot("ur5", sim)
    with pytest.raises(ValueError, match="control_mode must be one of"):
        make_robot("panda", sim, control_mode="torque")
    with pytest.raises(ValueError, match="kinematic"):
        make_robot("free", sim, control_mode="dynamic")
    with pytest.raises(ValueError, match="sim must be"):
        make_robot("panda", None)


@pytest.mark.parametrize("robot", ["panda", "free"])
@pytest.mark.parametrize("u,dt,match", [
    (np.full(6, np.nan), DT, "u must be finite"),
    ([0.0, 0.0, np.inf, 0.0, 0.0, 0.0], DT, "u must be finite"),
    (np.zeros(5), DT, r"u must have shape \(6,\)"),
    (np.zeros((6, 1)), DT, r"u must have shape \(6,\)"),
    (np.zeros(6), 0.0, "dt must be a finite number > 0"),
    (np.zeros(6), -0.1, "dt must be a finite number > 0"),
    (np.zeros(6), float("nan"), "dt"),
])
def test_bad_twists_raise(panda: PandaRobot, robot: str, u, dt, match: str) -> None:
    carrier = panda if robot == "panda" else FreeCamera()
    with pytest.raises(ValueError, match=match):
        carrier.apply_camera_twist(u, dt)


@pytest.mark.parametrize("kwargs,match", [
    ({"damping": 0.0}, "damping"),
    ({"manipulability_threshold": -1.0}, "manipulability_threshold"),
    ({"velocity_scale": 1.5}, "velocity_scale"),
    ({"corrector_iterations": -1}, "corrector_iterations"),
    ({"home_q": np.zeros(7)}, r"home_q\[3\]"),
    ({"eMc": np.eye(3)}, "eMc"),
])
def test_bad_panda_arguments(kwargs: dict, match: str) -> None:
    with Simulation() as s, pytest.raises(ValueError, match=match):
        PandaRobot(s, **kwargs)


def test_bad_reset_arguments(arm: PandaRobot) -> None:
    with pytest.raises(ValueError, match=r"q\[3\] = 0.5 is outside the joint range"):
        arm.reset(q=np.array([0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match=r"q must have shape \(7,\)"):
        arm.reset(q=np.zeros(6))
    with pytest.raises(ValueError, match="wMc"):
        arm.reset(wMc=np.eye(3))


def test_velocity_limit_constants_match_the_urdf(sim: Simulation) -> None:
    for j in range(7):
        info = sim.joint_info("panda", j)
        assert info["max_velocity"] == pytest.approx(PANDA_VELOCITY_LIMITS[j])
        assert info["lower"] <= PANDA_JOINT_LOWER[j] < PANDA_JOINT_UPPER[j] <= info["upper"]
    assert math.isclose(float(np.linalg.det(PANDA_EMC[:3, :3])), 1.0)


def test_free_camera_stays_rigid_and_exact_over_a_long_run() -> None:
    """integrate_twists: wMc exp(u dt) with one Newton polar step; 20,000 random steps stay orthonormal to round-off
    and equal to the product of exact exponentials (computed independently with geometry.exp_se3)."""
    rng = np.random.default_rng(1)
    cam = FreeCamera()
    M = cam.camera_pose()
    for _ in range(20000):
        u = np.concatenate([rng.normal(0.0, 0.1, 3), rng.normal(0.0, 0.5, 3)])
        cam.apply_camera_twist(u, 0.04)
        M = M @ exp_se3(u * 0.04)
    R = cam.camera_pose()[:3, :3]
    assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-14
    np.testing.assert_allclose(cam.camera_pose(), M, atol=1e-9)
