"""Compiled kernel of the active-SfM observer for the sphere and the cylinder (numba, ``cache=True``).

Both models of :mod:`vsenvs.estimators.sfm_models` have ``s = p0/R`` (3,), ``chi = 1/R``, ``f_s = s x w``,
``f_chi = 0`` and the single row ``Omega = -(I - a a^T) v`` (a = 0 for the sphere, the measured axis direction,
renormalised, for the cylinder), so that with the assigned gain ``H = d2 I + (d1 - d2) r r^T / |r|^2``,
``d1 = max(2 zeta sqrt(alpha) |r|, d1_min)``. :func:`radius_update_one` is the whole
:meth:`~vsenvs.estimators.active_sfm.ActiveSfMObserver.update` of either (sub-step count, linear interpolation of
the measurement, RK4), in place.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs.estimators.point_kernels import TINY2, mode_rate, substep_count

__all__ = ["radius_update_one"]

@njit(cache=True)
def _row(m: np.ndarray, v: np.ndarray, has_axis: bool) -> tuple[float, float, float]:
    """Omega's row at the measurement m: ``-(v - a (a . v))`` with a = m[3:] / |m[3:]| (the cylinder), or -v."""
    if not has_axis:
        return -v[0], -v[1], -v[2]
    n = math.sqrt(m[3] * m[3] + m[4] * m[4] + m[5] * m[5])
    a0, a1, a2 = m[3] / n, m[4] / n, m[5] / n
    av = a0 * v[0] + a1 * v[1] + a2 * v[2]
    return a0 * av - v[0], a1 * av - v[1], a2 * av - v[2]


@njit(cache=True)
def _rhs(m: np.ndarray, u: np.ndarray, sh: np.ndarray, chi: float, has_axis: bool, alpha: float, damping: float,
         d2: float, d1_min: float) -> tuple[np.ndarray, float]:
    r0, r1, r2 = _row(m, u, has_axis)
    w0, w1, w2 = u[3], u[4], u[5]
    st0, st1, st2 = sh[0] - m[0], sh[1] - m[1], sh[2] - m[2]
    proj = r0 * st0 + r1 * st1 + r2 * st2
    sig2 = r0 * r0 + r1 * r1 + r2 * r2
    coef = 0.0
    if sig2 > TINY2:
        d1 = max(2.0 * damping * math.sqrt(alpha * sig2), d1_min)
        coef = (d1 - d2) * proj / sig2
    ds = np.empty(3)
    ds[0] = (m[1] * w2 - m[2] * w1) + r0 * chi - (d2 * st0 + coef * r0)
    ds[1] = (m[2] * w0 - m[0] * w2) + r1 * chi - (d2 * st1 + coef * r1)
    ds[2] = (m[0] * w1 - m[1] * w0) + r2 * chi - (d2 * st2 + coef * r2)
    return ds, -alpha * proj


@njit(cache=True)
def _fast_rate(m: np.ndarray, u: np.ndarray, chi: float, has_axis: bool, sqrt_alpha: float, damping: float,
               d2: float, d1_min: float) -> float:
    r0, r1, r2 = _row(m, u, has_axis)
    return mode_rate(sqrt_alpha * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2), u, abs(chi), damping, d2, d1_min)


@njit(cache=True)
def radius_update_one(m0: np.ndarray, m1: np.ndarray, u: np.ndarray, s_hat: np.ndarray, chi: np.ndarray,
                      has_axis: bool, alpha: float, damping: float, d2: float, d1_min: float, dt: float,
                      max_step: float, max_substeps: int, rate_step: float) -> tuple[int, float]:
    """One observer update over dt seconds, in place.

    Args:
        m0, m1: measurements at the start and the end of the interval: (3,) ``p0/R`` (sphere), or (6,) ``(p0/R, a)``
            with ``has_axis`` (cylinder).
        u: (6,) camera twist (m/s, rad/s), camera frame.
        s_hat: (3,) and chi: (1,): the observer state, overwritten (unchanged on FloatingPointError).

    Returns:
        ``(substeps, sigma_min)`` with sigma_min = |Omega|^2 at m1.
    """
    sqrt_alpha = math.sqrt(alpha)
    fast = max(_fast_rate(m0, u, chi[0], has_axis, sqrt_alpha, damping, d2, d1_min),
               _fast_rate(m1, u, chi[0], has_axis, sqrt_alpha, damping, d2, d1_min))
    n = substep_count(dt, fast, max_step, max_substeps, rate_step)
    h = dt / n
    dm = m1 - m0
    sh = s_hat.copy()
    c = chi[0]
    for i in range(n):
        ma = m0 + (i / n) * dm
        mm = m0 + (i / n + 0.5 / n) * dm
        mb = m0 + (i / n + 1.0 / n) * dm
        k1s, k1c = _rhs(ma, u, sh, c, has_axis, alpha, damping, d2, d1_min)
        k2s, k2c = _rhs(mm, u, sh + 0.5 * h * k1s, c + 0.5 * h * k1c, has_axis, alpha, damping, d2, d1_min)
        k3s, k3c = _rhs(mm, u, sh + 0.5 * h * k2s, c + 0.5 * h * k2c, has_axis, alpha, damping, d2, d1_min)
        k4s, k4c = _rhs(mb, u, sh + h * k3s, c + h * k3c, has_axis, alpha, damping, d2, d1_min)
        sh = sh + (h / 6.0) * (k1s + 2.0 * k2s + 2.0 * k3s + k4s)
        c = c + (h / 6.0) * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
    if not (math.isfinite(c) and math.isfinite(sh[0]) and math.isfinite(sh[1]) and math.isfinite(sh[2])):
        raise FloatingPointError("observer state became non-finite; reduce alpha or the velocity")
    for k in range(s_hat.shape[0]):  # element copies, not a slice assignment (see resolved_rate.kinematic_step_into)
        s_hat[k] = sh[k]
    chi[0] = c
    r0, r1, r2 = _row(m1, u, has_axis)
    return n, r0 * r0 + r1 * r1 + r2 * r2
