"""Compiled kernel of one IMU sample of :class:`~vsenvs.estimators.attitude.VisualInertialObserver` (numba,
``cache=True``): the same prediction, camera-pose propagation and innovation terms, in place on the state arrays.
3 x 3 products are written out (no BLAS)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["vi_update"]


@njit(cache=True)
def _mul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@njit(cache=True)
def _mul_tn(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^T B."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]
    return C


@njit(cache=True)
def _mul_nt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B^T."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]
    return C


@njit(cache=True)
def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.array([A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2],
                     A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
                     A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2]])


@njit(cache=True)
def _mtv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A^T x."""
    return np.array([A[0, 0] * x[0] + A[1, 0] * x[1] + A[2, 0] * x[2],
                     A[0, 1] * x[0] + A[1, 1] * x[1] + A[2, 1] * x[2],
                     A[0, 2] * x[0] + A[1, 2] * x[1] + A[2, 2] * x[2]])


@njit(cache=True)
def _exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula (``attitude._exp``: second order below 1e-6 rad)."""
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    W2 = _mul(W, W)
    theta2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if theta2 < 1e-12:
        a, b = 1.0, 0.5
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = (1.0 if i == j else 0.0) + a * W[i, j] + b * W2[i, j]
    return R


@njit(cache=True)
def _reorthonormalise(R: np.ndarray) -> np.ndarray:
    """One Newton step of the polar decomposition ``1.5 R - 0.5 R (R^T R)``."""
    S = _mul(R, _mul_tn(R, R))
    return 1.5 * R - 0.5 * S


@njit(cache=True)
def vi_update(RB: np.ndarray, RBC: np.ndarray, p: np.ndarray, v: np.ndarray, bw: np.ndarray, ba: np.ndarray,
              RC_meas: np.ndarray, pC_meas: np.ndarray, has_meas: bool, frame: np.ndarray, has_frame: bool,
              gyro: np.ndarray, accel: np.ndarray, dt: float, k1: float, k2: float, k3: float, k4: float,
              k5: float, k6: float, bpc: np.ndarray, gravity: np.ndarray) -> bool:
    """One IMU sample of the observer, overwriting its state.

    Args:
        RB, RBC: (3, 3) wRb_hat and bRc_hat; p, v, bw, ba: (3,) position, velocity, gyro and accelerometer biases.
        RC_meas, pC_meas: (3, 3) and (3,) the last camera pose measurement, propagated with the IMU (valid when
            ``has_meas``).
        frame: (4, 4) a new camera pose wMc taken at this sample (when ``has_frame``).
        gyro, accel: (3,) IMU readings (rad/s, m/s^2); dt: IMU period (s); k1..k6: the gains (k3 already
            scheduled); bpc: (3,) camera position in the body frame (m); gravity: (3,) g0 (m/s^2).

    Returns:
        whether a camera measurement is held after the sample.
    """
    w = gyro - bw
    # (1) prediction with the IMU.
    E_half = _exp(0.5 * dt * w)
    E = _mul(E_half, E_half)
    a_w = _mv(_mul(RB, E_half), accel - ba) + gravity
    cam_before = p + _mv(RB, bpc)
    p1 = p + v * dt + (0.5 * dt * dt) * a_w
    v1 = v + a_w * dt
    RB1 = _reorthonormalise(_mul(RB, E))
    RBC1 = RBC.copy()
    bw1 = bw.copy()
    ba1 = ba.copy()
    # (2) predicted or new camera measurement.
    if has_meas:
        RC_meas[:, :] = _reorthonormalise(_mul(RC_meas, _mul(_mul_tn(RBC1, E), RBC1)))
        pC_meas[:] = pC_meas + (p1 + _mv(RB1, bpc) - cam_before)
    if has_frame:
        RC_meas[:, :] = frame[:3, :3]
        pC_meas[:] = frame[:3, 3]
        has_meas = True
    # (3) innovations.
    if has_meas:
        RC_err = _mul_nt(RC_meas, _mul(RB1, RBC1))
        Pa = 0.5 * (RC_err - RC_err.T)
        c = np.array([Pa[2, 1], Pa[0, 2], Pa[1, 0]])
        RBt_c = _mtv(RB1, c)
        alpha_C = k3 * _mv(_mul_tn(RBC1, _mul(_mul_tn(RB1, Pa), RB1)), w)
        alpha_R = k1 * RBt_c - _mv(RBC1, alpha_C)
        alpha_w = -k2 * RBt_c
        p_err = pC_meas - _mv(RB1, bpc) - p1
        pb_err = _mtv(RB1, p_err)
        wxp = np.array([w[1] * pb_err[2] - w[2] * pb_err[1], w[2] * pb_err[0] - w[0] * pb_err[2],
                        w[0] * pb_err[1] - w[1] * pb_err[0]])
        alpha_a = -k6 * (pb_err + wxp / k4)
        RB1 = _mul(RB1, _exp(alpha_R * dt))
        RBC1 = _reorthonormalise(_mul(RBC1, _exp(alpha_C * dt)))
        bw1 = bw1 + alpha_w * dt
        p1 = p1 + (k4 * dt) * p_err
        v1 = v1 + (k5 * dt) * p_err
        ba1 = ba1 + alpha_a * dt
    RB[:, :] = RB1
    RBC[:, :] = RBC1
    p[:] = p1
    v[:] = v1
    bw[:] = bw1
    ba[:] = ba1
    return has_meas
