"""IMU model: rigid-rig kinematics against closed-form trajectories, noise and bias statistics, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from vsenvs.geometry import exp_se3, homogeneous, inverse, log_se3, rotation_about, vex
from vsenvs.sim import DEFAULT_BPC, DEFAULT_BRC, GRAVITY, Imu, ImuReading, body_motion

R0 = rotation_about("x", np.pi) @ rotation_about("z", 0.3)  # camera looking down, yawed
CENTRE = np.array([0.4, -0.1, 0.6])
RHO = 0.25


def noiseless(**kw: object) -> Imu:
    return Imu(np.random.default_rng(0), gyro_noise_std=0.0, accel_noise_std=0.0, gyro_bias_std=0.0,
               accel_bias_std=0.0, **kw)


def circle(t: float, theta0: float, omega0: float, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera yawing with its position on a horizontal circle: angle theta(t) = theta0 + omega0 t + alpha t^2 / 2.

    Returns the pose wMc, the camera-frame twist u and its time derivative u_dot, all in closed form: the rig turns
    about the fixed vertical axis through CENTRE, so the camera-frame twist is R0^T (0, rho Omega, 0, 0, 0, Omega)
    with Omega = omega0 + alpha t.
    """
    theta = theta0 + omega0 * t + 0.5 * alpha * t * t
    Om = omega0 + alpha * t
    Rz = rotation_about("z", theta)
    wMc = homogeneous(Rz @ R0, CENTRE + Rz @ np.array([RHO, 0.0, 0.0]))
    u = np.concatenate([R0.T @ np.array([0.0, RHO * Om, 0.0]), R0.T @ np.array([0.0, 0.0, Om])])
    u_dot = np.concatenate([R0.T @ np.array([0.0, RHO * alpha, 0.0]), R0.T @ np.array([0.0, 0.0, alpha])])
    return wMc, u, u_dot


def test_circle_twist_is_the_true_twist() -> None:
    """The closed-form twist of :func:`circle` reproduces the trajectory (checks the test's own algebra)."""
    wMc, u, _ = circle(0.0, 0.2, 1.5, 0.0)
    wMc1, _, _ = circle(0.1, 0.2, 1.5, 0.0)
    np.testing.assert_allclose(wMc @ exp_se3(0.1 * u), wMc1, atol=1e-12)


@pytest.mark.parametrize("alpha", [0.0, 2.0])
def test_imu_on_a_circle_matches_closed_form(alpha: float) -> None:
    imu = noiseless()
    bMc = imu.bMc
    cPb = inverse(bMc)[:3, 3]
    for t in (0.0, 0.3, 1.1):
        wMc, u, u_dot = circle(t, 0.2, 1.5, alpha)
        wRb, omega_b, a_w = body_motion(wMc, u, u_dot, bMc)
        # The IMU origin turns about the vertical axis through CENTRE: centripetal plus tangential acceleration.
        Om = 1.5 + alpha * t
        r = (wMc @ np.append(cPb, 1.0))[:3] - CENTRE
        r[2] = 0.0
        a_true = -Om * Om * r + alpha * np.cross([0.0, 0.0, 1.0], r)
        np.testing.assert_allclose(a_w, a_true, atol=1e-12)
        np.testing.assert_allclose(wRb, wMc[:3, :3] @ DEFAULT_BRC.T, atol=1e-14)
        np.testing.assert_allclose(wRb @ omega_b, [0.0, 0.0, Om], atol=1e-12)
        reading = imu.measure(wRb, omega_b, a_w)
        assert isinstance(reading, ImuReading)
        np.testing.assert_allclose(reading.gyro, omega_b, atol=1e-15)
        np.testing.assert_allclose(reading.accel, wRb.T @ (a_true - GRAVITY), atol=1e-12)
        np.testing.assert_allclose(imu.measure_camera(wMc, u, u_dot).accel, reading.accel, atol=1e-15)


def test_imu_at_rest_reads_gravity_upwards() -> None:
    imu = noiseless(bRc=np.eye(3), bPc=np.zeros(3))
    wMc = homogeneous(np.eye(3), np.array([1.0, 2.0, 3.0]))
    r = imu.measure(*body_motion(wMc, np.zeros(6), np.zeros(6), imu.bMc))
    np.testing.assert_allclose(r.accel, [0.0, 0.0, 9.81])
    np.testing.assert_allclose(r.gyro, 0.0)


def pose(t: float) -> np.ndarray:
    """A generic smooth camera trajectory (rotation and translation both accelerating)."""
    R = rotation_about("z", 0.7 * t + 0.2 * t * t) @ rotation_about("x", 0.4 * np.sin(1.3 * t)) @ R0
    p = np.array([0.3 * np.cos(0.9 * t), 0.2 * np.sin(1.7 * t), 0.5 + 0.1 * t * t])
    return homogeneous(R, p)


def test_generic_trajectory_against_finite_differences() -> None:
    """u, u_dot and the IMU truth all from finite differences of the pose: independent of body_motion's algebra."""
    bMc = homogeneous(rotation_about(np.array([1.0, -2.0, 0.5]), 0.4), np.array([0.08, 0.005, 0.03]))
    cMb = inverse(bMc)
    h = 1e-4

    def twist(t: float) -> np.ndarray:
        return (log_se3(inverse(pose(t)) @ pose(t + h)) - log_se3(inverse(pose(t)) @ pose(t - h))) / (2 * h)

    def imu_position(t: float) -> np.ndarray:
        return (pose(t) @ cMb)[:3, 3]

    for t in (0.1, 0.8, 1.7):
        u = twist(t)
        u_dot = (twist(t + h) - twist(t - h)) / (2 * h)
        wRb, omega_b, a_w = body_motion(pose(t), u, u_dot, bMc)
        a_fd = (imu_position(t + h) - 2 * imu_position(t) + imu_position(t - h)) / (h * h)
        wRb_dot = ((pose(t + h) @ cMb)[:3, :3] - (pose(t - h) @ cMb)[:3, :3]) / (2 * h)
        np.testing.assert_allclose(a_w, a_fd, atol=2e-5)
        np.testing.assert_allclose(omega_b, vex(wRb.T @ wRb_dot), atol=1e-7)
        np.testing.assert_allclose(wRb, (pose(t) @ cMb)[:3, :3], atol=1e-14)


def test_noise_and_bias_statistics() -> None:
    imu = Imu(np.random.default_rng(1), gyro_noise_std=0.01, accel_noise_std=0.05, gyro_bias_std=0.02,
              accel_bias_std=0.1)
    R = rotation_about("y", 0.3)
    omega, a = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, -0.2])
    n = 20000
    samples = [imu.measure(R, omega, a) for _ in range(n)]
    gyro = np.array([s.gyro for s in samples])
    accel = np.array([s.accel for s in samples])
    np.testing.assert_allclose(gyro.std(axis=0), 0.01, rtol=0.03)
    np.testing.assert_allclose(accel.std(axis=0), 0.05, rtol=0.03)
    np.testing.assert_allclose(gyro.mean(axis=0), omega + imu.gyro_bias, atol=4 * 0.01 / np.sqrt(n))
    np.testing.assert_allclose(accel.mean(axis=0), R.T @ (a - GRAVITY) + imu.accel_bias, atol=4 * 0.05 / np.sqrt(n))
    # Biases: constant between resets, drawn from the generator given to reset.
    biases = []
    rng = np.random.default_rng(2)
    for _ in range(4000):
        imu.reset(rng)
        biases.append(np.concatenate([imu.gyro_bias, imu.accel_bias]))
    biases = np.array(biases)
    np.testing.assert_allclose(biases[:, :3].std(axis=0), 0.02, rtol=0.06)
    np.testing.assert_allclose(biases[:, 3:].std(axis=0), 0.1, rtol=0.06)
    assert np.all(np.abs(biases.mean(axis=0)) < 4 * np.array([0.02] * 3 + [0.1] * 3) / np.sqrt(4000))


def test_same_seed_same_readings() -> None:
    def readings(seed: int) -> np.ndarray:
        imu = Imu(np.random.default_rng(seed))
        return np.array([np.concatenate(imu.measure(np.eye(3), np.zeros(3), np.zeros(3))) for _ in range(5)])

    np.testing.assert_array_equal(readings(3), readings(3))
    assert not np.array_equal(readings(3), readings(4))


def test_defaults_are_documented() -> None:
    imu = Imu(np.random.default_rng(0))
    assert imu.rate_hz == 200.0 and imu.period == pytest.approx(0.005)
    np.testing.assert_allclose(imu.bPc, (0.08, 0.005, 0.03))
    angle = np.degrees(np.linalg.norm(log_se3(homogeneous(imu.bRc, np.zeros(3)))[3:]))
    assert 2.0 < angle < 5.0  # a few degrees of mounting rotation
    np.testing.assert_array_equal(imu.bMc[:3, :3], DEFAULT_BRC)
    np.testing.assert_array_equal(imu.bMc[:3, 3], DEFAULT_BPC)


@pytest.mark.parametrize("kwargs,match", [
    ({"rate_hz": 0.0}, "rate_hz"),
    ({"gyro_noise_std": -0.1}, "gyro_noise_std"),
    ({"accel_noise_std": float("nan")}, "accel_noise_std"),
    ({"gyro_bias_std": -1.0}, "gyro_bias_std"),
    ({"accel_bias_std": -1.0}, "accel_bias_std"),
    ({"bRc": 2 * np.eye(3)}, "bRc"),
    ({"bPc": np.zeros(2)}, r"bPc must have shape \(3,\)"),
])
def test_bad_imu_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Imu(np.random.default_rng(0), **kwargs)


def test_bad_measure_arguments() -> None:
    imu = Imu(np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        imu.reset(0)
    with pytest.raises(ValueError, match="wRb"):
        imu.measure(np.ones((3, 3)), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="omega_b must be finite"):
        imu.measure(np.eye(3), [np.nan, 0.0, 0.0], np.zeros(3))
    with pytest.raises(ValueError, match=r"a_w must have shape \(3,\)"):
        imu.measure(np.eye(3), np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match=r"u_dot must have shape \(6,\)"):
        body_motion(np.eye(4), np.zeros(6), np.zeros(3), np.eye(4))
    with pytest.raises(ValueError, match="bMc"):
        body_motion(np.eye(4), np.zeros(6), np.zeros(6), np.zeros((4, 4)))


def test_compiled_rig_readings_match_body_motion_and_measure() -> None:
    """Imu._measure_rig (n samples in one compiled pass, the noise drawn at once) against measure(body_motion)
    sample by sample from a generator with the same seed: the same readings and the same draws."""
    bMc = homogeneous(rotation_about(np.array([1.0, -2.0, 0.5]), 0.4), np.array([0.08, 0.005, 0.03]))
    imus = [Imu(np.random.default_rng(7), bRc=bMc[:3, :3], bPc=bMc[:3, 3]) for _ in range(2)]
    ts = np.linspace(0.1, 1.9, 10)
    rng = np.random.default_rng(8)
    wMc = np.array([pose(t) for t in ts])
    u, u_dot = rng.normal(0.0, 1.0, (10, 6)), rng.normal(0.0, 3.0, (10, 6))
    batch = imus[0]._measure_rig(wMc, u, u_dot)
    one_by_one = np.array([np.concatenate(imus[1].measure(*body_motion(wMc[k], u[k], u_dot[k], bMc)))
                           for k in range(10)])
    assert batch.shape == (10, 6)
    np.testing.assert_allclose(batch, one_by_one, rtol=1e-13, atol=1e-13)
    assert imus[0]._rng.bit_generator.state == imus[1]._rng.bit_generator.state
    # the readings carry noise and biases (the comparison is not of noiseless readings)
    noiseless_gyro = np.array([body_motion(wMc[k], u[k], u_dot[k], bMc)[1] for k in range(10)])
    assert np.min(np.abs(batch[:, :3] - noiseless_gyro - imus[0].gyro_bias)) > 0.0
