"""VisualInertialCalib-v0: excite a camera + IMU rig so that the IMU biases and the camera-to-IMU rotation are
estimated (Scandaroli, Morin & Silveira, IROS 2011)."""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import cv2
import numpy as np
from numba import njit

from vsenvs._checks import check_choice, check_positive
from vsenvs.envs.base import Measurement, VisualServoEnv, failure_charge, steps_left
from vsenvs.envs.measure import measure_markers
from vsenvs.estimators.attitude import VisualInertialEstimate, VisualInertialObserver
from vsenvs.estimators.vi_kernels import rotation_error_deg, theta_u_deg
from vsenvs.geometry import exp_so3, homogeneous, inverse, rotation_about
from vsenvs.se3_kernels import mul4, rigid_between, se3_exp, se3_log
from vsenvs.sim import DEFAULT_BPC, Imu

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
    e_a = |b_a-hat - b_a| / (sqrt(3) accel_bias_std); ``effort = -w_u |a|^2 / 6``; ``visibility`` when a disc is
    lost (a failure, which ends the episode): ``-(w_v + c n)``, n the steps of the registered time limit that are
    left and c = 2 (w_r + w_g + w_a) + w_u the largest cost of one step, so that losing the target never costs
    less than estimating to the end (with ``-w_v`` alone PPO learned to lose it after 4 steps). Defaults
    w_r = w_g = w_a = 1, w_u = 0.01, w_v = 50. ``info["estimation_error"] = max(e_R, e_g, e_a)``;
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
    noise-free readings) and ``variable_k3`` (schedule k3 on the excitation, docs/maths.md#k3-schedule; default True).

    ## Version history

    * v1 (``VisualInertialCalib-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1
      rewards"), with the dynamics, observations and success rule of v0: c = 2 (w_r + w_g + w_a) + w_u (6.01 by
      default); a ``success`` term ``B = c (T + 1)`` on the step that ends in success (T = 1600 steps, the registered
      time limit), and the loss of the target charged as in v0. Every other step returns a reward in ``[-c, 0]``, so a
      success returns at least ``B - c k >= c > 0`` and any other episode at most 0. **The time limit doubles to 1600
      steps (80 s).** The law ``vi-excitation`` met the success rule in 1 of 10 seeded starts on the Panda within 800
      steps (5 of 10 with the free camera): the accelerometer-bias error decays exponentially with a time constant of
      10 to 14 s (normalised error 2.1, 0.79, 0.10, 0.025 at 10, 20, 40, 60 s, seed 1 on the Panda, the same without
      IMU noise: not a noise floor) and was still 0.03 to 0.15 at 40 s against the rule's 0.02. With 1600 steps it
      succeeds in 10 of 10 on the Panda (773 to 1273 steps) and 10 of 10 with the free camera (586 to 892 steps); the
      rule and the law are unchanged.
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
        self.imu_rate = check_positive("imu_rate", imu_rate)
        self.imu_noise = bool(check_choice("imu_noise", imu_noise, (True, False)))
        self.variable_k3 = bool(check_choice("variable_k3", variable_k3, (True, False)))
        super().__init__(**kwargs)
        n = self.dt * self.imu_rate
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"dt * imu_rate must be a positive integer (IMU samples per step), got "
                             f"dt = {self.dt}, imu_rate = {self.imu_rate}")
        self.imu_substeps = int(round(n))
        #: fractions (j + 1/2) / n of the control step at the middle of each IMU sub-step, (n,).
        self._ramp = (np.arange(self.imu_substeps) + 0.5) / self.imu_substeps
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
        self._wP = np.ascontiguousarray((self._wMo[:3, :3] @ TARGET_POINTS.T).T + self._wMo[:3, 3])
        self.sim.add_plane("target", self._wMo, size=(0.3, 0.22), points=TARGET_POINTS[:, :2], point_radius=0.012,
                           point_rgba=MARKER_RGBA)
        self._u_prev = np.zeros(6)
        self._applied_prev = np.zeros(6)
        self._imu_mean = np.zeros(6)
        self._imu_samples = np.zeros((self.imu_substeps, 6))
        self._pose_meas: np.ndarray | None = None
        # The truth is constant over the episode: packed once (as info["true_value"]).
        self._true_bRc = self.imu.bRc
        self._truth = _pack(self._true_bRc, self.imu.gyro_bias, self.imu.accel_bias)
        self._summary: _StepSummary | None = None

    def _measure(self) -> Measurement:
        # the true camera-frame points are kept for the info of this step
        self._cP, xy, uv, visible, centroid = measure_markers(
            self.camera, self._wP, self.robot.camera_pose(), self.pixel_noise, self.np_random, self.border_margin,
            self._renderer(), color=MARKER_RGBA)
        self._pose_meas = self._camera_pose_from(uv) if visible else None
        return Measurement(s=xy.reshape(-1), visible=visible, centroid=centroid, pixels=uv)

    def _camera_pose_from(self, uv: np.ndarray) -> np.ndarray | None:
        """Camera pose (4, 4) in the world from the measured target pixels (PnP), None when PnP fails; exact without
        noise or detection."""
        if self.measurement == "projection" and self.pixel_noise == 0.0:
            return self.robot.camera_pose()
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
        self._summary = None

    # ------------------------------------------------------------------ stepping at the IMU rate
    def _advance(self, u_new: np.ndarray) -> tuple[np.ndarray, Measurement]:
        """The control step at the IMU rate: the commanded twist ramps from the previous command, the observer takes
        every IMU sample and the camera frame at the last one. Returns the mean applied twist and the frame.

        The arm moves sub-step by sub-step (``robot._apply_sequence``: u_mid is a mean of checked twists); the true
        motion at the IMU samples, the readings and the observer's updates then run in one compiled call each. The IMU
        noise of the n samples is drawn at once before the frame's pixel noise, as sample by sample."""
        n = self.imu_substeps
        h = self.dt / n
        u_mid = self._u_prev + (u_new - self._u_prev) * self._ramp[:, None]
        realised, poses = self.robot._apply_sequence(u_mid, h)
        # The true motion: the realised twist is constant within a sub-step, so the velocity change from the
        # previous sub-step is the sample's (mean) acceleration; the IMU is sampled at the middle of the sub-step,
        # as the observer's midpoint prediction assumes. Using the realised twists (not the commanded ramp) keeps
        # the readings true when the arm cannot follow the command.
        wMc_mid, u_dot = _sample_motion(poses, realised, self._applied_prev, h)
        readings = self.imu._measure_rig(wMc_mid, realised, u_dot)
        meas = self._measure()
        self.observer._update_samples(readings, h, self._pose_meas if meas.visible else None)
        self._applied_prev = realised[-1].copy()
        self._u_prev = u_new
        self._imu_mean = np.add.reduce(readings / n, axis=0)
        self._imu_samples = readings
        self._summary = None
        return np.add.reduce(realised / n, axis=0), meas

    # ------------------------------------------------------------------ errors, reward, observation
    def _step_summary(self) -> _StepSummary:
        """The estimate and its errors at the current state, computed once per step (reset and step invalidate it;
        the reward, the estimation, the observation and the info all read it)."""
        if self._summary is None:
            est = self.observer.estimate
            estimate = _pack(est.bRc, est.gyro_bias, est.accel_bias)
            errors, rot_err, gyro_err, accel_err = self._errors_of(est.bRc, est.gyro_bias, est.accel_bias,
                                                                   self._true_bRc, self._truth)
            self._summary = _StepSummary(estimate, errors, rot_err, gyro_err, accel_err, float(self.observer.delta),
                                         float(self.observer.k3_current))
        return self._summary

    def _errors_of(self, bRc: np.ndarray, gyro_bias: np.ndarray, accel_bias: np.ndarray, true_bRc: np.ndarray,
                   truth: np.ndarray) -> tuple[tuple[float, float, float], float, float, float]:
        """``((e_R, e_g, e_a), rotation error deg, gyro bias error rad/s, accel bias error m/s^2)`` of an estimate
        (R^B_C (3, 3), biases (3,)) against the true R^B_C (3, 3) and the packed truth (9,): the error measure of
        the class docstring (observer and agent alike)."""
        imu = self.imu
        rot_err = rotation_error_deg(true_bRc, bRc)
        gyro_err = float(np.linalg.norm(gyro_bias - truth[3:6]))
        accel_err = float(np.linalg.norm(accel_bias - truth[6:]))
        errors = (rot_err / ROTATION_SCALE_DEG, gyro_err / (np.sqrt(3.0) * imu.gyro_bias_std),
                  accel_err / (np.sqrt(3.0) * imu.accel_bias_std))
        return errors, rot_err, gyro_err, accel_err

    def _packed_errors(self, estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
        """The normalised errors (e_R, e_g, e_a) of a packed estimate (9,) against a packed truth (9,) (theta-u in
        degrees, gyro bias, accelerometer bias: ``info["estimate"]``'s layout)."""
        return self._errors_of(exp_so3(np.radians(estimate[:3])), estimate[3:6], estimate[6:],
                               exp_so3(np.radians(truth[:3])), truth)[0]

    def _errors(self) -> tuple[float, float, float]:
        """The normalised errors (e_R, e_g, e_a) of the class docstring: of the observer's estimate, or with
        ``estimator="agent"`` of the step's prediction."""
        if self.estimator == "agent":
            return self._packed_errors(self._scored_prediction, self._scored_target)
        return self._step_summary().errors

    # ------------------------------------------------------------------ agent estimation
    def _prediction_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The prediction: packed as ``info["estimate"]`` (9,), the theta-u vector of R^B_C (rotation vector,
        degrees, in [-30, 30]), the gyro bias (rad/s, [-1, 1]) and the accelerometer bias (m/s^2, [-5, 5])."""
        high = np.concatenate([np.full(3, 30.0), np.full(3, 1.0), np.full(3, 5.0)])
        return -high, high

    def _estimate_columns(self) -> np.ndarray:
        return np.arange(6, 17)  # the estimate, the observer's excitation estimate and its gain

    def _agent_feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Every IMU sample of the step (n x 6: gyro rad/s in [-10, 10], accelerometer m/s^2 in [-50, 50]), which
        the observer integrates one by one (the feature vector states their mean)."""
        n = max(1, int(round(self.dt * self.imu_rate)))  # imu_substeps, set (and checked) after the spaces
        high = np.tile(np.concatenate([np.full(3, 10.0), np.full(3, 50.0)]), n)
        return -high, high

    def _agent_features(self, meas: Measurement) -> np.ndarray:
        return self._imu_samples.reshape(-1)

    def _estimate_error(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """``max(e_R, e_g, e_a)`` of the class docstring."""
        return max(self._packed_errors(estimate, truth))

    estimation_term_names: ClassVar[tuple[str, ...]] = ("rotation", "gyro_bias", "accel_bias")

    def _estimation_cost(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """The negated rotation, gyro-bias and accelerometer-bias terms, ``sum_i w_i min(e_i, 2)``."""
        w = self.reward_weights
        e_r, e_g, e_a = self._packed_errors(estimate, truth)
        return w["rotation"] * min(e_r, 2.0) + w["gyro_bias"] * min(e_g, 2.0) + w["accel_bias"] * min(e_a, 2.0)

    def _reward_terms(self, est_err: float, task_err: float, action: np.ndarray, visible: bool) -> dict[str, float]:
        w = self.reward_weights
        e_r, e_g, e_a = self._errors()
        return {
            "rotation": -w["rotation"] * min(e_r, 2.0),
            "gyro_bias": -w["gyro_bias"] * min(e_g, 2.0),
            "accel_bias": -w["accel_bias"] * min(e_a, 2.0),
            "effort": -w["effort"] * float(action @ action) / 6.0,
            "visibility": 0.0 if visible else failure_charge(w["visibility"], self._worst_step_cost(),
                                                              steps_left(self, self._t, self.dt)),
        }

    def _worst_step_cost(self) -> float:
        """The largest cost of one step that does not fail: each error term is capped at 2, the effort at w_u."""
        w = self.reward_weights
        return 2.0 * (w["rotation"] + w["gyro_bias"] + w["accel_bias"]) + w["effort"]

    def _estimation(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        summary = self._step_summary()
        return max(summary.errors), summary.estimate.copy(), self._truth.copy(), summary.delta

    def _feature_vector(self, meas: Measurement) -> np.ndarray:
        summary = self._step_summary()
        features = np.empty(self._feature_space.shape[0])  # the layout of _feature_bounds
        features[:6] = self._imu_mean
        features[6:15] = summary.estimate
        features[15] = np.log10(1.0 + max(summary.delta, 0.0))
        features[16] = summary.k3
        features[17:25] = meas.finite_s()
        features[25:] = self._scaled_twist()
        return features

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        summary = self._step_summary()
        depths = self._cP[:, 2].copy()
        return {
            "depths": depths,
            "rotation_error_deg": summary.rotation_error_deg,
            "gyro_bias_error": summary.gyro_bias_error,
            "accel_bias_error": summary.accel_bias_error,
            "excitation": summary.delta,
            "k3": summary.k3,
            "centroid_depth": float(np.add.reduce(depths)) / depths.shape[0],  # np.mean's sum and division
        }


def _pack(bRc: np.ndarray, gyro_bias: np.ndarray, accel_bias: np.ndarray) -> np.ndarray:
    """(9,) ``(theta-u of bRc in degrees, gyro bias rad/s, accelerometer bias m/s^2)``: info's estimate and truth."""
    out = np.empty(9)
    theta_u_deg(bRc, out[:3])
    out[3:6] = gyro_bias
    out[6:] = accel_bias
    return out


class _StepSummary(NamedTuple):
    """What the step reports about the estimate: ``estimate`` (9,) the packed estimate (theta-u of bRc-hat in
    degrees, gyro bias rad/s, accelerometer bias m/s^2), ``errors`` the normalised (e_R, e_g, e_a), the raw errors
    (degrees, rad/s, m/s^2), the excitation ``delta`` (rad^2/s^5) and the gain ``k3`` of the last update."""

    estimate: np.ndarray
    errors: tuple[float, float, float]
    rotation_error_deg: float
    gyro_bias_error: float
    accel_bias_error: float
    delta: float
    k3: float


@njit(cache=True)
def _sample_motion(poses: np.ndarray, realised: np.ndarray, applied_prev: np.ndarray,
                   h: float) -> tuple[np.ndarray, np.ndarray]:
    """The true camera motion at the n IMU samples of a control step.

    Args:
        poses: (n + 1, 4, 4) camera poses at the sub-step boundaries.
        realised: (n, 6) the twists realised over each sub-step (m/s, rad/s, camera frame).
        applied_prev: (6,) the twist realised over the sub-step before the first.
        h: sub-step duration, s.

    Returns:
        ``(wMc (n, 4, 4), u_dot (n, 6))``: the pose half-way along each sub-step (:func:`_midpose`) and the
        twist's rate of change ``(realised[j] - realised[j - 1]) / h`` (m/s^2, rad/s^2).
    """
    n = realised.shape[0]
    wMc = np.empty((n, 4, 4))
    u_dot = np.empty((n, 6))
    for j in range(n):
        wMc[j] = _midpose(poses[j], poses[j + 1])
        for i in range(6):
            u_dot[j, i] = (realised[j, i] - (applied_prev[i] if j == 0 else realised[j - 1, i])) / h
    return wMc, u_dot


@njit(cache=True)
def _midpose(wMc0: np.ndarray, wMc1: np.ndarray) -> np.ndarray:
    """Pose (4, 4) half-way along the constant-twist motion from ``wMc0`` to ``wMc1`` (4, 4)."""
    return mul4(wMc0, se3_exp(0.5 * se3_log(rigid_between(wMc0, wMc1))))
