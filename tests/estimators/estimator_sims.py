"""Ground-truth simulations shared by the estimator tests: a camera moved with ``integrate_pose`` observing
known world geometry, and an IMU + camera rig on a known smooth trajectory."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vsenvs.estimators import (
    CylinderModel,
    PerspectivePointsModel,
    PlaneMomentsModel,
    PlanePointsModel,
    SphereModel,
    SphericalPointModel,
)
from vsenvs.geometry import homogeneous, integrate_pose, inverse, rotation_about

Measure = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def to_camera(wMc: np.ndarray, wP: np.ndarray) -> np.ndarray:
    """(N, 3) world points expressed in the camera frame."""
    cMw = inverse(wMc)
    return wP @ cMw[:3, :3].T + cMw[:3, 3]


# ----------------------------------------------------------------------------- geometry of each model
WORLD_POINTS = np.array([[0.12, 0.06, 1.0], [-0.1, 0.08, 1.15], [0.09, -0.1, 0.9], [-0.13, -0.07, 1.25]])


def points_measure(wP: np.ndarray = WORLD_POINTS) -> Measure:
    return lambda wMc: PerspectivePointsModel.measure(to_camera(wMc, wP))


def spherical_measure(wP: np.ndarray = WORLD_POINTS[0]) -> Measure:
    return lambda wMc: SphericalPointModel.measure(to_camera(wMc, wP[None])[0])


SPHERE_CENTER = np.array([0.05, -0.04, 0.8])
CYLINDER_POINT = np.array([0.03, 0.0, 0.9])
CYLINDER_AXIS = np.array([0.2, 1.0, 0.1])
DEFAULT_BPC = np.array([0.08, 0.005, 0.03])
DEFAULT_GYRO_BIAS = np.array([0.02, -0.01, 0.015])
DEFAULT_ACCEL_BIAS = np.array([0.1, -0.05, 0.08])


def sphere_measure(center: np.ndarray = SPHERE_CENTER, radius: float = 0.07) -> Measure:
    return lambda wMc: SphereModel.measure(to_camera(wMc, center[None])[0], radius)


def cylinder_measure(
    point: np.ndarray = CYLINDER_POINT, axis: np.ndarray = CYLINDER_AXIS, radius: float = 0.04
) -> Measure:
    def measure(wMc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cP = to_camera(wMc, point[None])[0]
        a = inverse(wMc)[:3, :3] @ axis
        return CylinderModel.measure(cP, a, radius)

    return measure


def plane_polygon(n: int = 4, size: float = 0.15, center=(0.02, -0.01, 1.0), tilt=(0.35, -0.25)) -> np.ndarray:
    """(n, 3) vertices, in order, of a convex polygon on a tilted world plane in front of the camera."""
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) + 0.3
    radii = size * (1.0 + 0.25 * np.cos(3 * ang))
    local = np.column_stack([radii * np.cos(ang), 0.8 * radii * np.sin(ang), np.zeros(n)])
    R = rotation_about("x", tilt[0]) @ rotation_about("y", tilt[1])
    return local @ R.T + np.asarray(center)


def plane_points_measure(wP: np.ndarray | None = None) -> Measure:
    wP = plane_polygon(5) if wP is None else wP
    return lambda wMc: PlanePointsModel.measure(to_camera(wMc, wP))


def plane_moments_measure(wP: np.ndarray | None = None) -> Measure:
    wP = plane_polygon(5) if wP is None else wP
    return lambda wMc: PlaneMomentsModel.measure(to_camera(wMc, wP))


# ----------------------------------------------------------------------------- closed-loop run
@dataclass
class Run:
    t: np.ndarray  # (K,) times
    chi: np.ndarray  # (K, p) true chi
    est: np.ndarray  # (K, p) estimates
    sigma_min: np.ndarray  # (K,)
    s_err: np.ndarray  # (K,) |s_hat - s|


def run_observer(
    observer,
    measure: Measure,
    twist: np.ndarray | Callable[[float], np.ndarray],
    dt: float,
    duration: float,
    chi0_scale: float = 0.5,
    wMc0: np.ndarray | None = None,
    noise: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Run:
    """Move the camera with ``twist`` (constant or a function of time) and feed ``observer`` at every ``dt``.

    The observer starts from ``chi0_scale * chi`` (0.5: twice the true depth or radius).
    """
    wMc = np.eye(4) if wMc0 is None else wMc0.copy()
    meas, chi = measure(wMc)
    observer.reset(chi0_scale * chi, meas if noise is None else noise(meas))
    ts, chis, ests, sig, serr = [0.0], [chi], [chi0_scale * chi], [np.nan], [0.0]
    steps = int(round(duration / dt))
    for k in range(steps):
        u = twist(k * dt) if callable(twist) else twist
        wMc = integrate_pose(wMc, u, dt)
        meas, chi = measure(wMc)
        est = observer.update(meas if noise is None else noise(meas), u, dt)
        ts.append((k + 1) * dt)
        chis.append(chi)
        ests.append(est)
        sig.append(observer.sigma_min)
        err = getattr(observer, "s_error", None)
        serr.append(float(np.linalg.norm(err)) if err is not None else np.nan)
    return Run(np.array(ts), np.array(chis), np.array(ests), np.array(sig), np.array(serr))


# ----------------------------------------------------------------------------- IMU + camera rig
def _exp(w: np.ndarray) -> np.ndarray:
    th = math.sqrt(float(w @ w))
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-9:
        return np.eye(3) + W + 0.5 * W @ W
    return np.eye(3) + math.sin(th) / th * W + (1.0 - math.cos(th)) / th**2 * W @ W


GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass
class RigTrajectory:
    """Body rate ``w(t) = amp * f(freq * t + phase)`` (body frame) and body position ``p(t)`` (world frame).

    ``axis`` not None gives an unexciting motion: rotation about a constant body axis with a varying rate.
    """

    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray
    pos_amp: np.ndarray = field(default_factory=lambda: np.array([0.3, 0.2, 0.1]))
    pos_freq: np.ndarray = field(default_factory=lambda: np.array([0.7, 0.9, 1.3]))
    pos_phase: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.5]))
    axis: np.ndarray | None = None

    def omega(self, t: float) -> np.ndarray:
        if self.axis is not None:
            return self.axis * float(self.amp[0] * np.sin(self.freq[0] * t + self.phase[0]) + 0.3)
        return self.amp * np.sin(self.freq * t + self.phase)

    def omega_dot(self, t: float) -> np.ndarray:
        if self.axis is not None:
            return self.axis * float(self.amp[0] * self.freq[0] * np.cos(self.freq[0] * t + self.phase[0]))
        return self.amp * self.freq * np.cos(self.freq * t + self.phase)

    def omega_ddot(self, t: float) -> np.ndarray:
        if self.axis is not None:
            return self.axis * float(-self.amp[0] * self.freq[0] ** 2 * np.sin(self.freq[0] * t + self.phase[0]))
        return -self.amp * self.freq**2 * np.sin(self.freq * t + self.phase)

    def position(self, t: float) -> np.ndarray:
        return self.pos_amp * np.sin(self.pos_freq * t + self.pos_phase)

    def velocity(self, t: float) -> np.ndarray:
        return self.pos_amp * self.pos_freq * np.cos(self.pos_freq * t + self.pos_phase)

    def acceleration(self, t: float) -> np.ndarray:
        return -self.pos_amp * self.pos_freq**2 * np.sin(self.pos_freq * t + self.pos_phase)


EXCITING = RigTrajectory(np.array([1.0, 0.8, 0.9]), np.array([2.0, 2.7, 3.3]), np.array([0.0, 1.0, 2.0]))
SINGLE_AXIS = RigTrajectory(
    np.array([1.2, 0.0, 0.0]), np.array([3.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0]), axis=np.array([0.6, 0.0, 0.8])
)


@dataclass
class RigData:
    """Sampled truth and sensor readings of a rig run (K IMU samples of period dt)."""

    dt: float
    t: np.ndarray  # (K,) time at the end of each IMU sample
    wRb: np.ndarray  # (K, 3, 3) at t
    position: np.ndarray  # (K, 3) at t
    velocity: np.ndarray  # (K, 3) at t
    gyro: np.ndarray  # (K, 3) reading of the sample ending at t
    accel: np.ndarray  # (K, 3)
    camera: list  # K entries: wMc (4, 4) at t or None
    delta: np.ndarray  # (K,) true |w_dot x w_ddot| at mid-sample
    bRc: np.ndarray
    bpc: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    wRb0: np.ndarray
    position0: np.ndarray


def simulate_rig(
    traj: RigTrajectory,
    duration: float,
    dt: float = 0.005,
    camera_every: int = 10,
    bRc: np.ndarray | None = None,
    bpc: np.ndarray = DEFAULT_BPC,
    gyro_bias: np.ndarray = DEFAULT_GYRO_BIAS,
    accel_bias: np.ndarray = DEFAULT_ACCEL_BIAS,
    rng: np.random.Generator | None = None,
    gyro_std: float = 0.0,
    accel_std: float = 0.0,
    cam_rot_std: float = 0.0,
    cam_pos_std: float = 0.0,
) -> RigData:
    """Integrate the true attitude (4 midpoint sub-steps per IMU sample) and sample the sensors.

    Gyro: body rate at mid-sample plus bias (and noise); accelerometer: ``wRb^T (p_ddot - g0) + b_a`` at mid-sample;
    camera: ``wMc = (wRb bRc, p + wRb bpc)`` every ``camera_every`` samples (with rotation/position noise).
    """
    bRc = rotation_about("z", -np.pi / 2) @ rotation_about("x", -np.pi / 2) if bRc is None else bRc
    K = int(round(duration / dt))
    R0 = rotation_about([0.3, -0.2, 1.0], 0.4)
    R = R0.copy()
    out_R = np.empty((K, 3, 3))
    pos, vel = np.empty((K, 3)), np.empty((K, 3))
    gyro, accel = np.empty((K, 3)), np.empty((K, 3))
    delta = np.empty(K)
    cams: list = []
    h = dt / 4.0
    for k in range(K):
        t = k * dt
        R_start = R
        for j in range(4):
            R = R @ _exp(traj.omega(t + (j + 0.5) * h) * h)
        R_mid = R_start @ _exp(traj.omega(t + 0.25 * dt) * 0.5 * dt)
        tm = t + 0.5 * dt
        gyro[k] = traj.omega(tm) + gyro_bias
        accel[k] = R_mid.T @ (traj.acceleration(tm) - GRAVITY) + accel_bias
        wd, wdd = traj.omega_dot(tm), traj.omega_ddot(tm)
        delta[k] = math.sqrt(
            (wd[1] * wdd[2] - wd[2] * wdd[1]) ** 2
            + (wd[2] * wdd[0] - wd[0] * wdd[2]) ** 2
            + (wd[0] * wdd[1] - wd[1] * wdd[0]) ** 2
        )
        out_R[k] = R
        te = t + dt
        pos[k], vel[k] = traj.position(te), traj.velocity(te)
        if (k + 1) % camera_every == 0:
            Rc, pc = R @ bRc, pos[k] + R @ bpc
            if rng is not None and cam_rot_std > 0.0:
                Rc = _exp(rng.normal(0.0, cam_rot_std, 3)) @ Rc
            if rng is not None and cam_pos_std > 0.0:
                pc = pc + rng.normal(0.0, cam_pos_std, 3)
            cams.append(homogeneous(Rc, pc))
        else:
            cams.append(None)
    if rng is not None and gyro_std > 0.0:
        gyro = gyro + rng.normal(0.0, gyro_std, gyro.shape)
    if rng is not None and accel_std > 0.0:
        accel = accel + rng.normal(0.0, accel_std, accel.shape)
    return RigData(
        dt,
        dt * np.arange(1, K + 1),
        out_R,
        pos,
        vel,
        gyro,
        accel,
        cams,
        delta,
        bRc,
        bpc,
        gyro_bias,
        accel_bias,
        R0,
        traj.position(0.0),
    )


def rotation_angle_deg(R: np.ndarray) -> float:
    c = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    return math.degrees(math.acos(c))
