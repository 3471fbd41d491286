"""Complementary filters on SO(3) and the camera-IMU observer of Scandaroli, Morin and Silveira (IROS 2011).

Frames (Fig. 1 of the paper): W the world (inertial) frame, z up, gravity ``g0 = (0, 0, -9.81)`` m/s^2 in W by
default; B the body frame, which is the IMU frame; C the camera frame. ``wRb`` (the paper's R_B) is the attitude
of B in W, ``bRc`` (R^B_C) the camera-to-IMU rotation, ``wRc = wRb bRc`` (R_C) the camera attitude; ``bpc`` the
position of the camera centre in B (lever arm, known). Positions and velocities are those of B, in W.

Sensors:

* gyro ``omega = w_B + b_w`` (3,) rad/s, body frame, constant bias ``b_w``;
* accelerometer ``a = wRb^T (p_ddot - g0) + b_a`` (3,) m/s^2 (proper acceleration), body frame, bias ``b_a``;
* camera: the pose of the camera in the world ``wMc`` (4, 4) = (wRc, position of the camera centre), at a lower
  rate than the IMU.

Discretisation (all filters here): one ``update`` per IMU sample. It (1) propagates the estimate over ``dt`` with
the bias-corrected IMU readings (rotation by the exponential map, position/velocity with the mid-step attitude);
(2) propagates the last camera measurement with the same increments (so that between camera frames the
innovations are computed against the measurement predicted by the IMU) or replaces it by the new camera frame;
(3) applies the innovation terms of the continuous observer over ``dt`` (explicit, exponential map on SO(3)).
With no camera frame received yet, only step (1) runs. The gains times dt must stay small (k dt << 1): at the
rates of the IROS 2011 experiment (IMU 200 Hz) k4 dt = 0.04.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsenvs._checks import as_array, check_nonnegative, check_positive
from vsenvs.estimators.vi_kernels import (
    ExcitationState,
    VIGains,
    VIState,
    excitation_delta,
    excitation_update,
    k3_schedule,
    vi_update_samples,
)
from vsenvs.geometry import check_pose, check_rotation, vex
from vsenvs.se3_kernels import polar_step_into, so3_exp_into

__all__ = [
    "AttitudeEstimate",
    "PassiveComplementaryFilter",
    "ExcitationFilter",
    "k3_gain",
    "VisualInertialEstimate",
    "VisualInertialObserver",
    "SEED003_GAINS",
]

SEED003_GAINS = {"k1": 3.33, "k2": 1.0, "k3": 1.0, "k4": 7.85, "k5": 15.14, "k6": 4.11}
"""Gains of the experiment of Scandaroli et al., IROS 2011 (k3 is the scale k3_bar of the variable gain)."""

_GRAVITY = (0.0, 0.0, -9.81)
_NO_FRAME = np.eye(4)


def _exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula (:func:`vsenvs.se3_kernels.so3_exp_into`) without argument checks (the callers validate
    once per update)."""
    R = np.empty((3, 3))
    so3_exp_into(w, R)
    return R


def _reorthonormalise(R: np.ndarray) -> np.ndarray:
    """One Newton step of the polar decomposition (:func:`vsenvs.se3_kernels.polar_step_into`): removes first-order
    round-off drift from a rotation."""
    out = np.empty((3, 3))
    polar_step_into(R, out)
    return out


def _check_dt(dt: float) -> float:
    return check_positive("dt", dt)


# ===================================================================== Mahony passive complementary filter
@dataclass(frozen=True)
class AttitudeEstimate:
    """Attitude ``R`` (3, 3) of the body in the reference frame and gyro bias ``gyro_bias`` (3,) rad/s."""

    R: np.ndarray
    gyro_bias: np.ndarray


class PassiveComplementaryFilter:
    """Passive complementary filter on SO(3) with gyro-bias estimation (Mahony, Hamel, Pflimlin, TAC 2008).

    ``R_hat_dot = R_hat [omega_y - b_hat + k_p w_mes]x``, ``b_hat_dot = -k_i w_mes``,
    ``w_mes = vex(P_a(R_hat^T R_y))`` (docs/maths.md#passive-complementary-filter). With constant gains it is
    semi-globally exponentially stable whatever the motion.

    Args:
        k_p: proportional gain in 1/s (> 0).
        k_i: integral gain in 1/s^2 (> 0).

    ``update(measurement, velocity, dt)``: ``measurement`` the measured attitude ``R_y`` (3, 3) or None when
    there is none at this gyro sample, ``velocity`` the gyro reading (3,) rad/s (body frame), ``dt`` in s.
    """

    def __init__(self, k_p: float = 1.0, k_i: float = 0.3) -> None:
        self.k_p = check_positive("k_p", k_p)
        self.k_i = check_positive("k_i", k_i)
        self.reset()

    def reset(self, initial_estimate: AttitudeEstimate | None = None) -> AttitudeEstimate:
        """Start from ``initial_estimate`` (default identity attitude, zero bias); forgets the last measurement."""
        if initial_estimate is None:
            self._R, self._b = np.eye(3), np.zeros(3)
        else:
            if not isinstance(initial_estimate, AttitudeEstimate):
                raise ValueError(
                    f"initial_estimate must be an AttitudeEstimate or None, got {type(initial_estimate).__name__}"
                )
            self._R = check_rotation("initial_estimate.R", initial_estimate.R).copy()
            self._b = as_array("initial_estimate.gyro_bias", initial_estimate.gyro_bias, (3,)).copy()
        self._R_meas: np.ndarray | None = None
        return self.estimate

    @property
    def estimate(self) -> AttitudeEstimate:
        return AttitudeEstimate(self._R.copy(), self._b.copy())

    def update(self, measurement: object | None, velocity: object, dt: float) -> AttitudeEstimate:
        """One gyro sample: predict, take the measurement if any, correct. Returns the estimate."""
        R_y = None if measurement is None else check_rotation("measurement", measurement)
        gyro = as_array("velocity", velocity, (3,))
        dt = _check_dt(dt)
        E = _exp((gyro - self._b) * dt)
        R = _reorthonormalise(self._R @ E)
        if self._R_meas is not None:
            self._R_meas = _reorthonormalise(self._R_meas @ E)
        if R_y is not None:
            self._R_meas = R_y.copy()
        b = self._b
        if self._R_meas is not None:
            w_mes = vex(R.T @ self._R_meas)  # vex(P_a(.)): vex reads only the skew-symmetric part
            R = R @ _exp(self.k_p * dt * w_mes)
            b = b - (self.k_i * dt) * w_mes
        self._R, self._b = R, b
        return self.estimate


# ===================================================================== excitation (constant-jerk Kalman filter)
class ExcitationFilter:
    """Linear Kalman filter on a constant-angular-jerk model, estimating ``delta = |w_dot x w_ddot|`` from gyros.

    State per axis ``(w, w_dot, w_ddot)`` with ``w_dddot`` white noise of PSD ``q`` ((rad/s^4)^2 s); the
    measurement is the gyro reading ``w + b_w + n``, ``n ~ N(0, gyro_std^2)``. A constant bias shifts only the
    rate estimate, not its derivatives. The three axes share one 3 x 3 covariance (same model and noise).
    Scandaroli et al., IROS 2011 use ``delta`` to schedule the camera-to-IMU gain (:func:`k3_gain`).

    Args:
        q: PSD of the third derivative of the angular velocity (> 0). The default 10 (rad/s^4)^2 s, with gyro
            samples at 200 Hz, tracks motions of a few rad/s at 2-3 rad/s: w_dot within a few percent, w_ddot within
            20-40 %, delta within 10-15 % (rms), while a rotation about a fixed axis keeps delta below 5.
        gyro_std: std of one gyro sample in rad/s (> 0); the default suits a MEMS gyro at 200 Hz.
        initial_std: prior std of (w, w_dot, w_ddot) after the first sample's rate (3 positive numbers).

    ``update(gyro, dt) -> delta`` (rad^2/s^5). Attributes ``rate``, ``acceleration`` (rad/s^2), ``jerk``
    (w_ddot, rad/s^3) and ``delta``.
    """

    def __init__(self, q: float = 10.0, gyro_std: float = 0.01, initial_std: object = (0.1, 10.0, 100.0)) -> None:
        self.q = check_positive("q", q)
        self.gyro_std = check_positive("gyro_std", gyro_std)
        std = as_array("initial_std", initial_std, (3,))
        if np.any(std <= 0.0):
            raise ValueError(f"initial_std must be positive, got {std.tolist()}")
        self._P0 = np.diag(std**2)
        self._model_dt = -1.0
        self.reset()

    def reset(self, initial_estimate: object | None = None) -> float:
        """Forget the state; ``initial_estimate`` is an optional (3, 3) state (rows w, w_dot, w_ddot)."""
        # The state lives in fixed arrays updated in place by the compiled kernel; before the first sample (and
        # without an initial estimate) X holds zeros and _started is False.
        self._started = initial_estimate is not None
        self._X = (np.zeros((3, 3)) if initial_estimate is None
                   else as_array("initial_estimate", initial_estimate, (3, 3)).copy())
        self._P = self._P0.copy()
        self._delta = excitation_delta(self._X)
        return self.delta

    @property
    def estimate(self) -> np.ndarray:
        """(3, 3) state: rows (w, w_dot, w_ddot), columns the body axes (zeros before the first sample)."""
        return self._X.copy()

    @property
    def rate(self) -> np.ndarray:
        return self.estimate[0]

    @property
    def acceleration(self) -> np.ndarray:
        return self.estimate[1]

    @property
    def jerk(self) -> np.ndarray:
        return self.estimate[2]

    @property
    def delta(self) -> float:
        """Excitation ``|w_dot x w_ddot|`` of the current estimate (0 before the first sample)."""
        return self._delta

    def update(self, gyro: object, dt: float) -> float:
        """Predict over ``dt`` and correct with the gyro reading (3,) rad/s; returns ``delta``."""
        return self._update(as_array("gyro", gyro, (3,)), _check_dt(dt))

    def _model(self, dt: float) -> None:
        """The transition ``_F`` and process noise ``_Q`` (3, 3) over ``dt`` (recomputed when dt changes)."""
        if self._model_dt != dt:
            d2, d3, d4, d5 = dt * dt, dt**3, dt**4, dt**5
            self._F = np.array([[1.0, dt, 0.5 * d2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            self._Q = self.q * np.array(
                [[d5 / 20.0, d4 / 8.0, d3 / 6.0], [d4 / 8.0, d3 / 3.0, d2 / 2.0], [d3 / 6.0, d2 / 2.0, dt]]
            )
            self._model_dt = dt

    def _update(self, z: np.ndarray, dt: float) -> float:
        """:meth:`update` of a checked gyro reading z (3,) and dt > 0 (compiled: ``vi_kernels.excitation_update``)."""
        self._model(dt)
        self._delta = excitation_update(self._X, self._P, self._F, self._Q, self.gyro_std**2, z, self._started)
        self._started = True
        return self._delta


def k3_gain(delta: float, k3_bar: float = 1.0, slope: float = 5.0 / 3.0, threshold: float = 10.0) -> float:
    """Variable camera-to-IMU gain of Scandaroli et al., IROS 2011, ``k3 = k3_bar / (1 + exp(-slope (delta -
    threshold)))``.

    The paper's printed slope is hard to read; 5/3 is our reading (docs/maths.md#k3-schedule). ``delta`` in rad^2/s^5.
    """
    return float(k3_schedule(float(delta), float(k3_bar), float(slope), float(threshold)))


# ===================================================================== Scandaroli-Morin-Silveira observer
@dataclass(frozen=True)
class VisualInertialEstimate:
    """State of :class:`VisualInertialObserver`.

    Attributes:
        wRb: (3, 3) body (IMU) attitude in the world.
        gyro_bias: (3,) rad/s, body frame.
        bRc: (3, 3) camera-to-IMU rotation R^B_C (camera axes in the body frame).
        position: (3,) body position in the world, m.
        velocity: (3,) body velocity in the world, m/s.
        accel_bias: (3,) m/s^2, body frame.
    """

    wRb: np.ndarray
    gyro_bias: np.ndarray
    bRc: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    accel_bias: np.ndarray

    @staticmethod
    def default() -> VisualInertialEstimate:
        """Identity rotations and zero vectors."""
        z = np.zeros(3)
        return VisualInertialEstimate(np.eye(3), z, np.eye(3), z, z, z)


class VisualInertialObserver:
    """Attitude, gyro bias, camera-to-IMU rotation, position, velocity and accelerometer bias (Scandaroli et al., IROS
    2011).

    Continuous observer (Theorem 1 and Corollary 1 of Scandaroli et al., IROS 2011; docs/maths.md#camera-imu-observer),
    with ``w = omega - b_w_hat``:

        wRb_hat_dot = wRb_hat S(w + alpha_R),   b_w_hat_dot = alpha_w,   bRc_hat_dot = bRc_hat S(alpha_C)
        p_hat_dot = v_hat + alpha_p,   v_hat_dot = wRb_hat (a - b_a_hat) + g0 + alpha_v,   b_a_hat_dot = alpha_a

    with ``R~_C = wRc wRc_hat^T``, ``wRc_hat = wRb_hat bRc_hat``, ``c = vex(P_a(R~_C))`` and
    ``p~ = p_c - wRb_hat bpc - p_hat`` (camera position corrected by the known lever arm):

        alpha_C = k3 bRc_hat^T (wRb_hat^T P_a(R~_C) wRb_hat) w
        alpha_R = k1 wRb_hat^T c - bRc_hat alpha_C,      alpha_w = -k2 wRb_hat^T c
        alpha_p = k4 p~,   alpha_v = k5 p~,   alpha_a = -k6 (I + S(w)/k4) wRb_hat^T p~

    Stability needs k_i > 0, ``k6 < k4 k5`` (checked here) and the excitation ``|w_dot x w_ddot| > delta > 0``
    for the camera-to-IMU rotation. With ``variable_k3`` (default) the gain is ``k3_gain(delta_hat, k3)`` with
    ``delta_hat`` from an :class:`ExcitationFilter` on the gyro readings, so the calibration is only updated
    when the motion makes it observable. With ``k3 = 0`` and ``bRc = I`` the attitude part is exactly
    :class:`PassiveComplementaryFilter` with ``k_p = k1``, ``k_i = k2``.

    Args:
        k1, k2, k4, k5, k6: positive gains (defaults: Scandaroli et al., IROS 2011). ``k6 < k4 k5`` is required.
        k3: camera-to-IMU gain (>= 0): the scale k3_bar of the variable gain, or the constant gain.
        variable_k3: schedule k3 with the estimated excitation (Scandaroli et al., IROS 2011) or keep it constant.
        k3_slope, k3_threshold: parameters of :func:`k3_gain`.
        camera_position: (3,) position ``bpc`` of the camera centre in the body frame, m (known lever arm).
        gravity: (3,) gravity ``g0`` in the world frame, m/s^2.
        excitation: the :class:`ExcitationFilter` to use (default ``ExcitationFilter()``).

    ``update(measurement, velocity, dt)``: ``measurement`` the camera pose ``wMc`` (4, 4) or None when there is
    no camera frame at this IMU sample; ``velocity`` the IMU readings ``(gyro, accel)`` (two (3,) arrays, or one
    (6,) array gyro first); ``dt`` the IMU period in s.

    Attributes:
        estimate: the current :class:`VisualInertialEstimate`.
        delta: the excitation estimate ``|w_dot x w_ddot|`` of the last update (rad^2/s^5).
        k3_current: the camera-to-IMU gain used by the last update.
    """

    def __init__(
        self,
        k1: float = SEED003_GAINS["k1"],
        k2: float = SEED003_GAINS["k2"],
        k3: float = SEED003_GAINS["k3"],
        k4: float = SEED003_GAINS["k4"],
        k5: float = SEED003_GAINS["k5"],
        k6: float = SEED003_GAINS["k6"],
        variable_k3: bool = True,
        k3_slope: float = 5.0 / 3.0,
        k3_threshold: float = 10.0,
        camera_position: object = (0.0, 0.0, 0.0),
        gravity: object = _GRAVITY,
        excitation: ExcitationFilter | None = None,
    ) -> None:
        self.k1 = check_positive("k1", k1)
        self.k2 = check_positive("k2", k2)
        self.k3 = check_nonnegative("k3", k3)
        self.k4 = check_positive("k4", k4)
        self.k5 = check_positive("k5", k5)
        self.k6 = check_positive("k6", k6)
        if self.k6 >= self.k4 * self.k5:
            raise ValueError(f"k6 must be < k4 * k5 = {self.k4 * self.k5:g} (stability), got k6 = {self.k6:g}")
        self.variable_k3 = bool(variable_k3)
        self.k3_slope = check_positive("k3_slope", k3_slope)
        self.k3_threshold = check_nonnegative("k3_threshold", k3_threshold)
        self.camera_position = as_array("camera_position", camera_position, (3,)).copy()
        self.gravity = as_array("gravity", gravity, (3,)).copy()
        if excitation is not None and not isinstance(excitation, ExcitationFilter):
            raise ValueError(f"excitation must be an ExcitationFilter or None, got {type(excitation).__name__}")
        self.excitation = excitation if excitation is not None else ExcitationFilter()
        self.reset()

    def reset(self, initial_estimate: VisualInertialEstimate | None = None) -> VisualInertialEstimate:
        """Start from ``initial_estimate`` (default :meth:`VisualInertialEstimate.default`)."""
        est = VisualInertialEstimate.default() if initial_estimate is None else initial_estimate
        if not isinstance(est, VisualInertialEstimate):
            raise ValueError(f"initial_estimate must be a VisualInertialEstimate or None, got {type(est).__name__}")
        self._RB = check_rotation("initial_estimate.wRb", est.wRb).copy()
        self._bw = as_array("initial_estimate.gyro_bias", est.gyro_bias, (3,)).copy()
        self._RBC = check_rotation("initial_estimate.bRc", est.bRc).copy()
        self._p = as_array("initial_estimate.position", est.position, (3,)).copy()
        self._v = as_array("initial_estimate.velocity", est.velocity, (3,)).copy()
        self._ba = as_array("initial_estimate.accel_bias", est.accel_bias, (3,)).copy()
        self._RC_meas = np.eye(3)  # the last camera pose measurement, propagated (valid when _has_meas)
        self._pC_meas = np.zeros(3)
        self._state = VIState(self._RB, self._RBC, self._p, self._v, self._bw, self._ba, self._RC_meas, self._pC_meas)
        self._has_meas = False
        self.excitation.reset()
        self.k3_current = 0.0 if self.variable_k3 else self.k3
        return self.estimate

    @property
    def estimate(self) -> VisualInertialEstimate:
        return VisualInertialEstimate(
            self._RB.copy(), self._bw.copy(), self._RBC.copy(), self._p.copy(), self._v.copy(), self._ba.copy()
        )

    @property
    def delta(self) -> float:
        """Current excitation estimate ``|w_dot x w_ddot|`` (rad^2/s^5)."""
        return self.excitation.delta

    def _imu(self, velocity: object) -> tuple[np.ndarray, np.ndarray]:
        if isinstance(velocity, (tuple, list)) and len(velocity) == 2:
            return as_array("gyro", velocity[0], (3,)), as_array("accel", velocity[1], (3,))
        arr = as_array("velocity", velocity)
        if arr.shape != (6,):
            raise ValueError(f"velocity must be (gyro, accel) or a (6,) array, got shape {arr.shape}")
        return arr[:3], arr[3:]

    def update(self, measurement: object | None, velocity: object, dt: float) -> VisualInertialEstimate:
        """One IMU sample (and possibly a camera frame): predict, take the frame if any, correct."""
        wMc = None if measurement is None else check_pose("measurement", measurement)
        gyro, accel = self._imu(velocity)
        self._update(wMc, gyro, accel, _check_dt(dt))
        return self.estimate

    def _update(self, wMc: np.ndarray | None, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        """:meth:`update` of checked arguments: wMc (4, 4) or None, gyro (3,) rad/s, accel (3,) m/s^2, dt > 0."""
        self._update_samples(np.concatenate((gyro, accel)).reshape(1, 6), dt, wMc)

    def _update_samples(self, readings: np.ndarray, dt: float, wMc: np.ndarray | None) -> None:
        """:meth:`_update` for each of n IMU samples ``readings`` (n, 6) float64 (gyro rad/s, accel m/s^2 per row,
        checked) at the period dt > 0 (s), with the camera frame wMc (4, 4) or None at the last sample.

        One compiled call (``vi_kernels.vi_update_samples``): per sample the excitation filter, the scheduled k3,
        then the prediction, the propagation of the last camera pose and the correction of the class docstring,
        in place on the state arrays of the observer and of its excitation filter.
        """
        exc = self.excitation
        exc._model(dt)
        has_frame = wMc is not None
        gains = VIGains(self.k1, self.k2, self.k3, self.k4, self.k5, self.k6, self.variable_k3, self.k3_slope,
                        self.k3_threshold, self.camera_position, self.gravity)
        self._has_meas, exc._started, exc._delta, self.k3_current = vi_update_samples(
            self._state, gains, ExcitationState(exc._X, exc._P, exc._F, exc._Q, exc.gyro_std**2), self._has_meas,
            exc._started, wMc if has_frame else _NO_FRAME, has_frame, readings, dt)
