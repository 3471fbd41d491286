"""VisualInertialCalib-v0: excite a camera + IMU rig so that the IMU biases and the camera-to-IMU rotation are
estimated (Scandaroli, Morin & Silveira, IROS 2011; seed 003)."""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from vsenvs._checks import check_choice
from vsenvs.envs.base import Measurement, VisualServoEnv
from vsenvs.envs.measure import detect_markers, project_points
from vsenvs.estimators.attitude import VisualInertialEstimate, VisualInertialObserver
from vsenvs.geometry import (
    exp_so3,
    homogeneous,
    inverse,
    rotation_about,
    rotation_error_deg,
    theta_u,
)
from vsenvs.se3_kernels import rigid_between, se3_exp, se3_log
from vsenvs.sim import DEFAULT_BPC, Imu
from vsenvs.sim.imu import _body_motion

__all__ = ["VisualInertialCalibEnv", "TARGET_POINTS"]

#: The known planar target: 4 discs on a 0.3 x 0.22 m plate, in the plate's frame o (metres, z_o = 0).
TARGET_POINTS = np.array([[-0.1, -0.075, 0.0], [0.1, -0.075, 0.0], [0.1, 0.075, 0.0], [-0.1, 0.075, 0.0]])
MARKER_RGBA = (1.0, 0.0, 0.0, 1.0)
#: Scales that normalise the three estimation errors (the expected size of the initial errors).
ROTATION_SCALE_DEG = 5.0


class VisualInertialCalibEnv(VisualServoEnv):
    """Excite a camera + IMU rig so that its IMU biases and camera-to-IMU rotation are estimated.

    ## Description

    The camera (on the Panda's hand, or free-flying) carries an IMU at a fixed offset ``bPc`` (known) and an unknown
    rotation ``R^B_C`` (a mounting error of 3 to 6 degrees about a random axis, drawn per episode). The camera sees a
    known planar target (4 discs), so each frame gives the camera pose (``cv2.solvePnP`` on the measured discs, or
    the exact pose with ``measurement="projection"`` and no pixel noise). Inside the env, the observer of
    Scandaroli, Morin & Silveira (IROS 2011) runs at the IMU rate (200 Hz) and takes one camera frame per control
    step (20 Hz at the default dt = 0.05 s). The camera-to-IMU rotation is observable only while
    ``|w_dot x w_ddot|`` (the excitation delta, estimated by the observer from the gyro) stays large: the observer's
    gain k3 is scheduled on it. Within a control step the commanded twist ramps linearly from the previous command
    to the new one (finite accelerations, so the accelerometer reads a physical signal).

    ## Action space

    ``Box(-1, 1, (6,), float32)``: camera twist (v, w) in the camera frame; v scaled by ``max_linear_velocity``
    (default 0.8 m/s) and limited in norm to it, w by ``max_angular_velocity`` (default 1.5 rad/s) per component.
    (Orbiting the target, ``v = -w x c`` with c its centre, excites all axes while keeping it in view.)

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 2 | mean gyro reading over the last step (body frame) | rad/s | [-10, 10] |
    | 3 .. 5 | mean accelerometer reading over the last step (body frame) | m/s^2 | [-50, 50] |
    | 6 .. 8 | theta-u of the estimated R^B_C | deg | [-30, 30] |
    | 9 .. 11 | estimated gyro bias | rad/s | [-1, 1] |
    | 12 .. 14 | estimated accelerometer bias | m/s^2 | [-5, 5] |
    | 15 | log10(1 + delta), delta = estimated excitation |w_dot x w_ddot| | - | [0, 10] |
    | 16 | current gain k3 of the observer | - | [0, 10] |
    | 17 .. 24 | the 4 measured target points, normalized image coordinates | - | [-2, 2] |
    | 25 .. 30 | the twist applied during the last step, divided by the action scale | - | [-1, 1] |

    ## Rewards

    ``rotation = -w_r min(e_R, 2)``, ``gyro_bias = -w_g min(e_g, 2)``, ``accel_bias = -w_a min(e_a, 2)`` with the
    normalised errors e_R = (R^B_C error in degrees) / 5, e_g = |b_g-hat - b_g| / (sqrt(3) gyro_bias_std),
    e_a = |b_a-hat - b_a| / (sqrt(3) accel_bias_std); ``effort = -w_u |a|^2 / 6``; ``visibility = -w_v`` when a disc
    is lost. Defaults w_r = w_g = w_a = 1, w_u = 0.01, w_v = 50 (losing the target must cost more than
    estimating, or a policy learns to end episodes early). ``info["estimation_error"] = max(e_R, e_g, e_a)``;
    ``info["rotation_error_deg"]``, ``info["gyro_bias_error"]``, ``info["accel_bias_error"]`` give the raw errors.
    ``info["sigma_min"]`` is the observer's excitation estimate delta (rad^2/s^5).

    ## Starting state

    The target faces the camera 0.6 m ahead; the camera is at rest. IMU biases drawn from N(0, 0.02^2) rad/s and
    N(0, 0.1^2) m/s^2 per axis; R^B_C as above. The observer starts at R^B_C-hat = I, zero biases, the attitude
    and position of the first camera frame, zero velocity.

    ## Episode end

    Success: ``estimation_error < 0.02`` (0.1 degree, 2 % of the bias scales) for 1 s. Failure: a disc leaves the
    image. Truncation: 800 steps (40 s).

    ## Arguments

    The common arguments (``dt`` = 0.05 s: one camera frame per step; it must be a multiple of the IMU period),
    plus ``imu_rate`` (Hz, default 200), ``imu_noise`` (True: the MEMS noise of :class:`vsenvs.sim.Imu`; False:
    noise-free readings) and ``variable_k3`` (schedule k3 on the excitation, seed 003; default True).

    ## Version history

    * v0: initial version.
    """

    reward_term_names: ClassVar[tuple[str, ...]] = ("rotation", "gyro_bias", "accel_bias", "effort", "visibility")
    default_reward_weights: ClassVar[dict[str, float]] = {"rotation": 1.0, "gyro_bias": 1.0, "accel_bias": 1.0,
                                                          "effort": 0.01, "visibility": 50.0}
    default_dt: ClassVar[float] = 0.05
    # Large enough to orbit the target (v = -w x c, |c| = 0.6 m) at |w| ~ 1 rad/s, which keeps it in view while
    # exciting all three axes.
    default_max_linear_velocity: ClassVar[float] = 0.8
    default_max_angular_velocity: ClassVar[float] = 1.5
    estimation_tolerance: ClassVar[float] = 0.02
    success_hold_time: ClassVar[float] = 1.0
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, imu_rate: float = 200.0, imu_noise: bool = True, variable_k3: bool = True,
                 **kwargs: Any) -> None:
        self.imu_rate = float(imu_rate)
        if not np.isfinite(self.imu_rate) or self.imu_rate <= 0.0:
            raise ValueError(f"imu_rate must be a positive number of Hz, got {imu_rate!r}")
        self.imu_noise = bool(check_choice("imu_noise", imu_noise, (True, False)))
        self.variable_k3 = bool(check_choice("variable_k3", variable_k3, (True, False)))
        super().__init__(**kwargs)
        n = self.dt * self.imu_rate
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"dt * imu_rate must be a positive integer (IMU samples per step), got "
                             f"dt = {self.dt}, imu_rate = {self.imu_rate}")
        self.imu_substeps = int(round(n))
        self.observer = VisualInertialObserver(variable_k3=self.variable_k3, camera_position=DEFAULT_BPC)
        self.imu: Imu | None = None

    # ------------------------------------------------------------------ spaces
    def _feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        high = np.concatenate([np.full(3, 10.0), np.full(3, 50.0), np.full(3, 30.0), np.full(3, 1.0),
                               np.full(3, 5.0), [10.0], [10.0], np.full(8, 2.0), np.ones(6)])
        low = -high
        low[15:17] = 0.0
        return low, high

    # ------------------------------------------------------------------ episode
    def _spawn(self, options: dict[str, Any]) -> None:
        rng = self.np_random
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        bRc = exp_so3(axis * np.radians(rng.uniform(3.0, 6.0)))
        gyro_noise, accel_noise = (0.003, 0.03) if self.imu_noise else (0.0, 0.0)
        self.imu = Imu(rng, rate_hz=self.imu_rate, gyro_noise_std=gyro_noise, accel_noise_std=accel_noise,
                       bRc=bRc, bPc=DEFAULT_BPC)
        # The plate faces the camera (its +z_o side towards the camera), 0.6 m ahead.
        cMo = homogeneous(rotation_about("x", np.pi), np.array([0.0, 0.0, 0.6]))
        self._wMo = self.robot.camera_pose() @ cMo
        self._wP = (self._wMo[:3, :3] @ TARGET_POINTS.T).T + self._wMo[:3, 3]
        self.sim.add_plane("target", self._wMo, size=(0.3, 0.22), points=TARGET_POINTS[:, :2], point_radius=0.012,
                           point_rgba=MARKER_RGBA)
        self._u_prev = np.zeros(6)
        self._applied_prev = np.zeros(6)
        self._imu_mean = np.zeros(6)
        self._pose_meas: np.ndarray | None = None

    def _points_camera(self) -> np.ndarray:
        wMc = self.robot.camera_pose()
        return (self._wP - wMc[:3, 3]) @ wMc[:3, :3]

    def _measure(self) -> Measurement:
        xy, uv, visible = project_points(self.camera, self._points_camera(), self.pixel_noise, self.np_random,
                                         self.border_margin)
        if self.measurement == "image" and visible:
            rgb = self.sim.render(self.camera, self.robot.camera_pose())
            uv, visible = detect_markers(rgb, MARKER_RGBA, uv)
            visible = visible and bool(np.all(self.camera.in_image(uv, margin=self.border_margin)))
            xy = self.camera.pixel_to_normalized(uv)
        self._pose_meas = self._camera_pose_from(uv) if visible else None
        centroid = xy.mean(axis=0) if visible else np.full(2, np.nan)
        return Measurement(s=xy.reshape(-1), visible=visible, centroid=centroid, pixels=uv)

    def _camera_pose_from(self, uv: np.ndarray) -> np.ndarray:
        """Camera pose in the world from the measured target pixels (PnP); exact without noise or detection."""
        if self.measurement == "projection" and self.pixel_noise == 0.0:
            return self.robot.camera_pose().copy()
        ok, rvec, tvec = cv2.solvePnP(TARGET_POINTS, uv.astype(np.float64), self.camera.K, None,
                                      flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return None
        cMo = np.eye(4)
        cMo[:3, :3] = cv2.Rodrigues(rvec)[0]
        cMo[:3, 3] = tvec.reshape(3)
        return self._wMo @ inverse(cMo)

    def _reset_observer(self) -> None:
        wMc = self._pose_meas if self._pose_meas is not None else self.robot.camera_pose()
        wRb = wMc[:3, :3]  # with R^B_C-hat = I
        position = wMc[:3, 3] - wRb @ DEFAULT_BPC
        z = np.zeros(3)
        self.observer.reset(VisualInertialEstimate(wRb=wRb, gyro_bias=z, bRc=np.eye(3), position=position,
                                                   velocity=z, accel_bias=z))

    # ------------------------------------------------------------------ stepping at the IMU rate
    def _advance(self, u_new: np.ndarray) -> tuple[np.ndarray, Measurement]:
        """The control step at the IMU rate: the commanded twist ramps from the previous command, the observer takes
        every IMU sample and the camera frame at the last one. Returns the mean applied twist and the frame."""
        n = self.imu_substeps
        h = self.dt / n
        cMb = inverse(self.imu.bMc)
        applied = np.zeros(6)
        readings = np.zeros(6)
        for j in range(n):
            u_mid = self._u_prev + (u_new - self._u_prev) * ((j + 0.5) / n)
            wMc0 = self.robot.camera_pose()
            realised = self.robot._apply(u_mid, h)[0]  # u_mid is a mean of checked twists
            applied += realised / n
            # The true motion: the realised twist is constant within a sub-step, so the velocity change from the
            # previous sub-step is the sample's (mean) acceleration; the IMU is sampled at the middle of the
            # sub-step, as the observer's midpoint prediction assumes. Using the realised twists (not the
            # commanded ramp) keeps the readings true when the arm cannot follow the command.
            u_dot = (realised - self._applied_prev) / h
            self._applied_prev = realised
            wMc1 = self.robot.camera_pose()
            wMc_mid = _midpose(wMc0, wMc1)
            reading = self.imu._measure(*_body_motion(wMc_mid, realised, u_dot, cMb))
            readings += np.concatenate([reading.gyro, reading.accel]) / n
            if j < n - 1:
                self.observer._update(None, reading.gyro, reading.accel, h)
            else:
                meas = self._measure()
                self.observer._update(self._pose_meas if meas.visible else None, reading.gyro, reading.accel, h)
        self._u_prev = u_new
        self._imu_mean = readings
        return applied, meas

    # ------------------------------------------------------------------ errors, reward, observation
    def _errors(self) -> tuple[float, float, float]:
        est = self.observer.estimate
        e_r = rotation_error_deg(self.imu.bRc, est.bRc) / ROTATION_SCALE_DEG
        e_g = float(np.linalg.norm(est.gyro_bias - self.imu.gyro_bias)) / (np.sqrt(3.0) * self.imu.gyro_bias_std)
        e_a = float(np.linalg.norm(est.accel_bias - self.imu.accel_bias)) / (np.sqrt(3.0) * self.imu.accel_bias_std)
        return e_r, e_g, e_a

    def _reward_terms(self, est_err: float, task_err: float, action: np.ndarray, visible: bool) -> dict[str, float]:
        w = self.reward_weights
        e_r, e_g, e_a = self._errors()
        return {
            "rotation": -w["rotation"] * min(e_r, 2.0),
            "gyro_bias": -w["gyro_bias"] * min(e_g, 2.0),
            "accel_bias": -w["accel_bias"] * min(e_a, 2.0),
            "effort": -w["effort"] * float(action @ action) / 6.0,
            "visibility": -w["visibility"] * (0.0 if visible else 1.0),
        }

    @staticmethod
    def _pack(bRc: np.ndarray, gyro_bias: np.ndarray, accel_bias: np.ndarray) -> np.ndarray:
        return np.concatenate([np.degrees(theta_u(bRc)), gyro_bias, accel_bias])

    def _estimation(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        est = self.observer.estimate
        estimate = self._pack(est.bRc, est.gyro_bias, est.accel_bias)
        truth = self._pack(self.imu.bRc, self.imu.gyro_bias, self.imu.accel_bias)
        return max(self._errors()), estimate, truth, float(self.observer.delta)

    def _feature_vector(self, meas: Measurement) -> np.ndarray:
        est = self.observer.estimate
        return np.concatenate([
            self._imu_mean, np.degrees(theta_u(est.bRc)), est.gyro_bias, est.accel_bias,
            [np.log10(1.0 + max(self.observer.delta, 0.0))], [self.observer.k3_current],
            np.nan_to_num(meas.s, nan=0.0), self._scaled_twist(),
        ])

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        e_r, _, _ = self._errors()
        est = self.observer.estimate
        return {
            "depths": self._points_camera()[:, 2].copy(),
            "rotation_error_deg": e_r * ROTATION_SCALE_DEG,
            "gyro_bias_error": float(np.linalg.norm(est.gyro_bias - self.imu.gyro_bias)),
            "accel_bias_error": float(np.linalg.norm(est.accel_bias - self.imu.accel_bias)),
            "excitation": float(self.observer.delta),
            "k3": float(self.observer.k3_current),
            "centroid_depth": float(np.mean(self._points_camera()[:, 2])),
        }


def _midpose(wMc0: np.ndarray, wMc1: np.ndarray) -> np.ndarray:
    """Pose half-way along the constant-twist motion from ``wMc0`` to ``wMc1``."""
    return wMc0 @ se3_exp(0.5 * se3_log(rigid_between(wMc0, wMc1)))
