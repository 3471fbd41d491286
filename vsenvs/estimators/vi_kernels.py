"""Compiled kernels of :class:`~vsenvs.estimators.attitude.VisualInertialObserver` (numba, ``cache=True``), in
place on the state arrays, 3 x 3 products written out (no BLAS):

* :func:`vi_update`: one IMU sample (prediction, camera-pose propagation and innovation terms), allocation-free;
* :func:`excitation_update`: one sample of the constant-jerk Kalman filter of
  :class:`~vsenvs.estimators.attitude.ExcitationFilter`, returning ``delta = |w_dot x w_ddot|``;
* :func:`vi_update_samples`: a run of IMU samples (excitation filter, scheduled k3 and :func:`vi_update` per
  sample), the camera frame, if any, at the last one;
* :func:`theta_u_deg`: :func:`vsenvs.se3_kernels.so3_log_into` in degrees, and :func:`rotation_error_deg` (that of
  :mod:`vsenvs.se3_kernels`), for the per-step errors of the environment.

The SO(3) exponential and the re-orthonormalisation are those of :mod:`vsenvs.se3_kernels`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from vsenvs.se3_kernels import polar_step_into, rotation_error_deg, so3_exp_into, so3_log_into

__all__ = ["VIState", "VIGains", "ExcitationState", "vi_update", "excitation_update", "excitation_delta",
           "k3_schedule", "vi_update_samples", "rotation_error_deg", "theta_u_deg"]


class VIState(NamedTuple):
    """The state arrays of the observer, overwritten by :func:`vi_update` (a record the kernels take as one
    argument)."""

    RB: np.ndarray
    """(3, 3) wRb_hat, the body attitude."""
    RBC: np.ndarray
    """(3, 3) bRc_hat, the camera-to-IMU rotation."""
    p: np.ndarray
    """(3,) body position in the world, m."""
    v: np.ndarray
    """(3,) body velocity in the world, m/s."""
    bw: np.ndarray
    """(3,) gyro bias, rad/s."""
    ba: np.ndarray
    """(3,) accelerometer bias, m/s^2."""
    RC_meas: np.ndarray
    """(3, 3) the last camera attitude measurement, propagated with the IMU (valid while a measurement is held)."""
    pC_meas: np.ndarray
    """(3,) the last camera position measurement, propagated, m."""


class VIGains(NamedTuple):
    """The constant parameters of the observer."""

    k1: float
    k2: float
    k3: float
    """the camera-to-IMU gain, or the scale k3_bar of the scheduled gain when ``variable_k3``."""
    k4: float
    k5: float
    k6: float
    variable_k3: bool
    k3_slope: float
    k3_threshold: float
    bpc: np.ndarray
    """(3,) camera position in the body frame, m."""
    gravity: np.ndarray
    """(3,) g0 in the world, m/s^2."""


class ExcitationState(NamedTuple):
    """The constant-jerk Kalman filter of :func:`excitation_update`: state X (3, 3) (rows w, w_dot, w_ddot) and its
    covariance P (3, 3), overwritten; transition F and process noise Q (3, 3) over the sample period; r the
    variance of one gyro sample, (rad/s)^2."""

    X: np.ndarray
    P: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    r: float


@njit(cache=True)
def _mul_into(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """C = A B (3, 3), C distinct from A and B."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _mul_tn_into(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """C = A^T B (3, 3), C distinct from A and B."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]


@njit(cache=True)
def _mul_nt_into(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """C = A B^T (3, 3), C distinct from A and B."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]


@njit(cache=True)
def _mv_into(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """y = A x (3,), y distinct from x."""
    for i in range(3):
        y[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(cache=True)
def _mtv_into(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """y = A^T x (3,), y distinct from x."""
    for i in range(3):
        y[i] = A[0, i] * x[0] + A[1, i] * x[1] + A[2, i] * x[2]


_N_MAT = 5  # 3 x 3 scratch matrices of vi_update
_N_VEC = 11  # 3-vector scratch of vi_update


@njit(cache=True)
def vi_update(st: VIState, g: VIGains, k3: float, has_meas: bool, frame: np.ndarray, has_frame: bool,
              gyro: np.ndarray, accel: np.ndarray, dt: float, T: np.ndarray, V: np.ndarray) -> bool:
    """One IMU sample of the observer, overwriting its state.

    Args:
        st: the state arrays (:class:`VIState`); RC_meas and pC_meas are valid when ``has_meas``.
        g: the gains and constants (:class:`VIGains`); ``k3`` the camera-to-IMU gain of this sample (scheduled).
        frame: (4, 4) a new camera pose wMc taken at this sample (when ``has_frame``).
        gyro, accel: (3,) IMU readings (rad/s, m/s^2); dt: IMU period (s).
        T, V: scratch, (_N_MAT, 3, 3) and (_N_VEC, 3) (nothing is allocated per sample).

    Returns:
        whether a camera measurement is held after the sample.

    The state is overwritten in an order that reads every old value before it is replaced: the same arithmetic,
    operation for operation, as the formulas of the VisualInertialObserver docstring applied to copies of the state.
    """
    RB, RBC, p, v, bw, ba, RC_meas, pC_meas = st
    k1, k2, k4, k5, k6, bpc, gravity = g.k1, g.k2, g.k4, g.k5, g.k6, g.bpc, g.gravity
    E_half, E, A, B, C = T[0], T[1], T[2], T[3], T[4]
    w, x, a_w, cam_before, rb_pc, c, RBt_c, alpha_C, alpha_R, p_err, pb_err = (
        V[0], V[1], V[2], V[3], V[4], V[5], V[6], V[7], V[8], V[9], V[10])
    for i in range(3):
        w[i] = gyro[i] - bw[i]
    # (1) prediction with the IMU.
    h = 0.5 * dt
    for i in range(3):
        x[i] = h * w[i]
    so3_exp_into(x, E_half)
    _mul_into(E_half, E_half, E)
    _mul_into(RB, E_half, A)
    for i in range(3):
        x[i] = accel[i] - ba[i]
    _mv_into(A, x, a_w)
    for i in range(3):
        a_w[i] = a_w[i] + gravity[i]
    _mv_into(RB, bpc, rb_pc)
    half_dt2 = 0.5 * dt * dt
    for i in range(3):
        cam_before[i] = p[i] + rb_pc[i]
        p[i] = p[i] + v[i] * dt + half_dt2 * a_w[i]
        v[i] = v[i] + a_w[i] * dt
    _mul_into(RB, E, A)
    polar_step_into(A, RB)
    _mv_into(RB, bpc, rb_pc)  # with the predicted attitude, for (2) and (3)
    # (2) predicted or new camera measurement.
    if has_meas:
        _mul_tn_into(RBC, E, A)
        _mul_into(A, RBC, B)
        _mul_into(RC_meas, B, A)
        polar_step_into(A, RC_meas)
        for i in range(3):
            pC_meas[i] = pC_meas[i] + (p[i] + rb_pc[i] - cam_before[i])
    if has_frame:
        for i in range(3):
            for j in range(3):
                RC_meas[i, j] = frame[i, j]
            pC_meas[i] = frame[i, 3]
        has_meas = True
    # (3) innovations.
    if has_meas:
        _mul_into(RB, RBC, A)
        _mul_nt_into(RC_meas, A, B)  # RC_err
        Pa = C
        for i in range(3):
            for j in range(3):
                Pa[i, j] = 0.5 * (B[i, j] - B[j, i])
        c[0], c[1], c[2] = Pa[2, 1], Pa[0, 2], Pa[1, 0]
        _mtv_into(RB, c, RBt_c)
        _mul_tn_into(RB, Pa, A)
        _mul_into(A, RB, B)
        _mul_tn_into(RBC, B, A)
        _mv_into(A, w, alpha_C)
        for i in range(3):
            alpha_C[i] = k3 * alpha_C[i]
        _mv_into(RBC, alpha_C, x)
        for i in range(3):
            alpha_R[i] = k1 * RBt_c[i] - x[i]
            p_err[i] = pC_meas[i] - rb_pc[i] - p[i]
        _mtv_into(RB, p_err, pb_err)
        # alpha_a = -k6 (pb_err + w x pb_err / k4), kept in x.
        x[0] = -k6 * (pb_err[0] + (w[1] * pb_err[2] - w[2] * pb_err[1]) / k4)
        x[1] = -k6 * (pb_err[1] + (w[2] * pb_err[0] - w[0] * pb_err[2]) / k4)
        x[2] = -k6 * (pb_err[2] + (w[0] * pb_err[1] - w[1] * pb_err[0]) / k4)
        for i in range(3):
            bw[i] = bw[i] + (-k2 * RBt_c[i]) * dt
            p[i] = p[i] + (k4 * dt) * p_err[i]
            v[i] = v[i] + (k5 * dt) * p_err[i]
            ba[i] = ba[i] + x[i] * dt
        for i in range(3):
            x[i] = alpha_R[i] * dt
        so3_exp_into(x, A)
        _mul_into(RB, A, B)
        for i in range(3):  # element copies, not RB[:, :] = B (see vsenvs.sim.resolved_rate.kinematic_step_into)
            for j in range(3):
                RB[i, j] = B[i, j]
        for i in range(3):
            x[i] = alpha_C[i] * dt
        so3_exp_into(x, A)
        _mul_into(RBC, A, B)
        polar_step_into(B, RBC)
    return has_meas


@njit(cache=True)
def excitation_delta(X: np.ndarray) -> float:
    """``|w_dot x w_ddot|`` of an excitation state X (3, 3) (rows w, w_dot, w_ddot), rad^2/s^5."""
    a, b = X[1], X[2]
    c0 = a[1] * b[2] - a[2] * b[1]
    c1 = a[2] * b[0] - a[0] * b[2]
    c2 = a[0] * b[1] - a[1] * b[0]
    return math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)


@njit(cache=True)
def excitation_update(X: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray, r: float, z: np.ndarray,
                      started: bool) -> float:
    """One gyro sample of the constant-jerk Kalman filter, overwriting its state; returns the new delta.

    Args:
        X: (3, 3) state, rows (w, w_dot, w_ddot), columns the body axes; P: (3, 3) its shared covariance.
        F, Q: (3, 3) transition and process noise over the sample period.
        r: variance of one gyro sample (rad/s)^2.
        z: (3,) gyro reading, rad/s.
        started: False before the first sample, which only sets the rate row of X to z (P is kept).
    """
    if not started:
        for j in range(3):
            X[0, j] = z[j]
            X[1, j] = 0.0
            X[2, j] = 0.0
        return excitation_delta(X)
    Xp, FP, Pp = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    _mul_into(F, X, Xp)
    _mul_into(F, P, FP)
    _mul_nt_into(FP, F, Pp)
    for i in range(3):
        for j in range(3):
            Pp[i, j] += Q[i, j]
    S = Pp[0, 0] + r
    K = np.empty(3)
    for i in range(3):
        K[i] = Pp[i, 0] / S
    for i in range(3):
        for j in range(3):
            X[i, j] = Xp[i, j] + K[i] * (z[j] - Xp[0, j])
    Pu = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Pu[i, j] = Pp[i, j] - K[i] * Pp[0, j]
    for i in range(3):
        for j in range(3):
            P[i, j] = 0.5 * (Pu[i, j] + Pu[j, i])
    return excitation_delta(X)


@njit(cache=True)
def k3_schedule(delta: float, k3_bar: float, slope: float, threshold: float) -> float:
    """``k3_bar / (1 + exp(-slope (delta - threshold)))`` (:func:`~vsenvs.estimators.attitude.k3_gain`)."""
    z = -slope * (delta - threshold)
    if z > 700.0:
        return 0.0
    return k3_bar / (1.0 + math.exp(z))


@njit(cache=True)
def vi_update_samples(st: VIState, g: VIGains, exc: ExcitationState, has_meas: bool, started: bool,
                      frame: np.ndarray, has_frame: bool, readings: np.ndarray,
                      dt: float) -> tuple[bool, bool, float, float]:
    """Samples ``readings`` (n, 6) (gyro rad/s, accel m/s^2 per row) of the observer, overwriting its state.

    Per sample: :func:`excitation_update` of the gyro (``started`` False before the filter's first sample), k3 from
    :func:`k3_schedule` when ``g.variable_k3`` (else the constant ``g.k3``), then :func:`vi_update`. The frame
    (4, 4), when ``has_frame``, is taken at the last sample.

    Returns:
        ``(has_meas, started, delta, k3)`` after the last sample: whether a camera measurement is held, whether the
        excitation filter has started, its delta (rad^2/s^5) and the gain k3 used by the last sample.
    """
    n = readings.shape[0]
    T = np.empty((_N_MAT, 3, 3))
    V = np.empty((_N_VEC, 3))
    X = exc.X
    delta = excitation_delta(X)
    k3_used = g.k3
    for k in range(n):
        gyro = readings[k, :3]
        delta = excitation_update(X, exc.P, exc.F, exc.Q, exc.r, gyro, started)
        started = True
        k3_used = k3_schedule(delta, g.k3, g.k3_slope, g.k3_threshold) if g.variable_k3 else g.k3
        last = k == n - 1
        has_meas = vi_update(st, g, k3_used, has_meas, frame, has_frame and last, gyro, readings[k, 3:], dt, T, V)
    return has_meas, started, delta, k3_used


@njit(cache=True)
def theta_u_deg(R: np.ndarray, out: np.ndarray) -> None:
    """The theta-u vector (3,) of a (3, 3) rotation R, in degrees, into ``out`` (angle in [0, 180])."""
    so3_log_into(R, out)
    for i in range(3):
        out[i] = math.degrees(out[i])
