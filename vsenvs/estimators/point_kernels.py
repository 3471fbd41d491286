"""Compiled kernels of the active-SfM observer for points in planar projection (numba, ``cache=True``).

The observer of :class:`~vsenvs.estimators.active_sfm.ActiveSfMObserver` with the assigned gain is block diagonal
for :class:`~vsenvs.estimators.sfm_models.PerspectivePointsModel`: every point ``(x, y, chi = 1/Z)`` evolves on its
own, with ``H_k = d2 I + (d1_k - d2) r_k r_k^T / |r_k|^2``, ``r_k = Omega_k = (x vz - vx, y vz - vy)`` and
``d1_k = max(2 zeta sqrt(alpha) |r_k|, d1_min)``. :func:`points_rhs` evaluates that right-hand side,
:func:`points_update_one` runs one whole ``update`` (sub-step count, interpolated measurement, RK4) in place (the
single environment calls it once per step, the batched vector environment once per copy), :func:`plane_fit` fits
the plane of the plane-from-points observer.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["points_rhs", "points_update_one", "points_sigma_min", "plane_fit", "mode_rate", "fastest_root",
           "rate_bound", "substep_count", "TINY2"]

TINY2 = 1e-24  # |r_k|^2 below this: the row is not excited and its block of H is d2 I


@njit(cache=True)
def _rhs_point(x: float, y: float, sh0: float, sh1: float, chi: float, u: np.ndarray, alpha: float,
               damping: float, d2: float, d1_min: float) -> tuple[float, float, float]:
    """``(d s_hat_x, d s_hat_y, d chi_hat)`` of one point at the measured (x, y) and the estimate (sh0, sh1, chi)."""
    w0, w1, w2 = u[3], u[4], u[5]
    r0 = x * u[2] - u[0]
    r1 = y * u[2] - u[1]
    st0 = sh0 - x
    st1 = sh1 - y
    proj = r0 * st0 + r1 * st1
    sig2 = r0 * r0 + r1 * r1
    coef = 0.0
    if sig2 > TINY2:
        d1 = max(2.0 * damping * math.sqrt(alpha * sig2), d1_min)
        coef = (d1 - d2) * proj / sig2
    ds0 = x * y * w0 - (1.0 + x * x) * w1 + y * w2 + r0 * chi - d2 * st0 - coef * r0
    ds1 = (1.0 + y * y) * w0 - x * y * w1 - x * w2 + r1 * chi - d2 * st1 - coef * r1
    dchi = u[2] * chi * chi + (y * w0 - x * w1) * chi - alpha * proj
    return ds0, ds1, dchi


@njit(cache=True)
def points_rhs(s: np.ndarray, u: np.ndarray, s_hat: np.ndarray, chi: np.ndarray, alpha: float, damping: float,
               d2: float, d1_min: float) -> tuple[np.ndarray, np.ndarray]:
    """Observer right-hand side of M points: s (M, 2), u (M, 6) (one twist per point), s_hat (2M,), chi (M,).

    Returns ``(d s_hat (2M,), d chi_hat (M,))``.
    """
    m = s.shape[0]
    ds = np.empty(2 * m)
    dchi = np.empty(m)
    for k in range(m):
        ds[2 * k], ds[2 * k + 1], dchi[k] = _rhs_point(s[k, 0], s[k, 1], s_hat[2 * k], s_hat[2 * k + 1], chi[k],
                                                       u[k], alpha, damping, d2, d1_min)
    return ds, dchi


@njit(cache=True)
def points_sigma_min(s: np.ndarray, v: np.ndarray) -> float:
    """Observability ``min_k |A_k v|^2 = min_k |(x_k vz - vx, y_k vz - vy)|^2`` of points s (N, 2), v (3,) m/s."""
    low = np.inf
    for k in range(s.shape[0]):
        r0 = s[k, 0] * v[2] - v[0]
        r1 = s[k, 1] * v[2] - v[1]
        low = min(low, r0 * r0 + r1 * r1)
    return low


@njit(cache=True)
def _fast_rate(s: np.ndarray, u: np.ndarray, chi: np.ndarray, sqrt_alpha: float, damping: float, d2: float,
               d1_min: float) -> float:
    """Fastest mode (1/s) of one observer's error system (``ActiveSfMObserver._fast_rate`` for these points)."""
    big = 0.0
    for k in range(s.shape[0]):
        r0 = s[k, 0] * u[2] - u[0]
        r1 = s[k, 1] * u[2] - u[1]
        big = max(big, r0 * r0 + r1 * r1)
    return mode_rate(sqrt_alpha * math.sqrt(big), u, np.max(np.abs(chi)), damping, d2, d1_min)


@njit(cache=True)
def fastest_root(D: float, lam: float) -> float:
    """Modulus (1/s) of the fastest root of ``z^2 + D z + lam^2``."""
    disc = D * D - 4.0 * lam * lam
    return 0.5 * (D + math.sqrt(disc)) if disc >= 0.0 else lam


@njit(cache=True)
def rate_bound(linear: float, u: np.ndarray, chi_max: float) -> float:
    """The fastest rate (1/s) of the error system: ``linear`` (that of the linear part) plus the bound
    ``2 |v| max|chi| + 2 |w|`` of ``|d f_chi / d chi|`` for the twist u (6,) (every model here)."""
    v = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    w = math.sqrt(u[3] * u[3] + u[4] * u[4] + u[5] * u[5])
    return linear + 2.0 * v * chi_max + 2.0 * w


@njit(cache=True)
def mode_rate(lam: float, u: np.ndarray, chi_max: float, damping: float, d2: float, d1_min: float) -> float:
    """``ActiveSfMObserver._fast_rate`` from ``lam = sqrt(alpha) sigma_max``: the fastest root of
    ``z^2 + D1 z + lam^2`` (D1 = max(2 zeta lam, d1_min)) or d2, plus :func:`rate_bound`'s bound of f_chi."""
    return rate_bound(max(fastest_root(max(2.0 * damping * lam, d1_min), lam), d2), u, chi_max)


@njit(cache=True)
def substep_count(dt: float, fast: float, max_step: float, max_substeps: int, rate_step: float) -> int:
    """Number of RK4 sub-steps of one observer update over dt seconds: the fewest with ``fast * h <= rate_step``
    (the fastest mode, 1/s) and ``h <= max_step`` (s), at least 1, at most ``max_substeps``. The one sub-step rule
    of the observers (:class:`~vsenvs.estimators.active_sfm.ActiveSfMObserver` and the compiled updates)."""
    n = max(math.ceil(dt * fast / rate_step), math.ceil(dt / max_step), 1)
    return min(n, max_substeps)


@njit(cache=True)
def points_update_one(s0: np.ndarray, s1: np.ndarray, u: np.ndarray, s_hat: np.ndarray, chi: np.ndarray,
                      alpha: float, damping: float, d2: float, d1_min: float, dt: float, max_step: float,
                      max_substeps: int, rate_step: float) -> tuple[int, float]:
    """One observer update of N points over dt seconds, in place.

    Args:
        s0, s1: (N, 2) measurements at the start and the end of the interval (normalized coordinates).
        u: (6,) twist of the camera (m/s, rad/s), camera frame.
        s_hat: (2N,) and chi: (N,): the observer state, overwritten with the state at the end of the interval
            (left unchanged when it would become non-finite: FloatingPointError).
        rate_step: sub-steps are chosen so that ``rate * h <= rate_step`` for the fastest mode, and ``h <= max_step``.

    Returns:
        ``(substeps, sigma_min)``, sigma_min being ``min_k |r_k|^2`` at s1.
    """
    N = s0.shape[0]
    sqrt_alpha = math.sqrt(alpha)
    fast = max(_fast_rate(s0, u, chi, sqrt_alpha, damping, d2, d1_min),
               _fast_rate(s1, u, chi, sqrt_alpha, damping, d2, d1_min))
    n = substep_count(dt, fast, max_step, max_substeps, rate_step)
    h = dt / n
    new_s, new_c = np.empty(2 * N), np.empty(N)
    for k in range(N):
        x0, y0 = s0[k, 0], s0[k, 1]
        dx, dy = s1[k, 0] - x0, s1[k, 1] - y0
        a0, a1, c = s_hat[2 * k], s_hat[2 * k + 1], chi[k]
        for i in range(n):
            t0 = i / n
            tm = t0 + 0.5 / n
            t1 = t0 + 1.0 / n
            xa, ya = x0 + t0 * dx, y0 + t0 * dy
            xm, ym = x0 + tm * dx, y0 + tm * dy
            xb, yb = x0 + t1 * dx, y0 + t1 * dy
            p1, q1, c1 = _rhs_point(xa, ya, a0, a1, c, u, alpha, damping, d2, d1_min)
            p2, q2, c2 = _rhs_point(xm, ym, a0 + 0.5 * h * p1, a1 + 0.5 * h * q1, c + 0.5 * h * c1, u,
                                    alpha, damping, d2, d1_min)
            p3, q3, c3 = _rhs_point(xm, ym, a0 + 0.5 * h * p2, a1 + 0.5 * h * q2, c + 0.5 * h * c2, u,
                                    alpha, damping, d2, d1_min)
            p4, q4, c4 = _rhs_point(xb, yb, a0 + h * p3, a1 + h * q3, c + h * c3, u, alpha, damping, d2, d1_min)
            a0 = a0 + (h / 6.0) * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
            a1 = a1 + (h / 6.0) * (q1 + 2.0 * q2 + 2.0 * q3 + q4)
            c = c + (h / 6.0) * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(c)):
            raise FloatingPointError("observer state became non-finite; reduce alpha or the velocity")
        new_s[2 * k], new_s[2 * k + 1], new_c[k] = a0, a1, c
    for k in range(N):  # element copies, not slice assignments (see resolved_rate.kinematic_step_into)
        s_hat[2 * k], s_hat[2 * k + 1], chi[k] = new_s[2 * k], new_s[2 * k + 1], new_c[k]
    return n, points_sigma_min(s1, u)


@njit(cache=True)
def plane_fit(s: np.ndarray, chi: np.ndarray) -> tuple[bool, np.ndarray]:
    """Least-squares plane ``(A, B, C)`` of ``chi_k = A x_k + B y_k + C`` for points s (N, 2) and chi (N,), by
    Householder QR of ``G = [x y 1]``: ``(ok, abc (3,))``, ok False when G is rank-deficient (``|R_jj| <= 1e-12
    max |R_ii|``, e.g. collinear points), where the minimum-norm solution of ``numpy.linalg.lstsq`` is needed."""
    n = s.shape[0]
    A = np.empty((n, 3))
    b = chi.copy()
    for k in range(n):
        A[k, 0], A[k, 1], A[k, 2] = s[k, 0], s[k, 1], 1.0
    v = np.empty(n)
    for j in range(3):
        norm = 0.0
        for k in range(j, n):
            norm += A[k, j] * A[k, j]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if A[j, j] >= 0.0 else norm
        vv = 0.0
        for k in range(j, n):
            v[k] = A[k, j] - alpha if k == j else A[k, j]
            vv += v[k] * v[k]
        for c in range(j, 3):
            dot = 0.0
            for k in range(j, n):
                dot += v[k] * A[k, c]
            f = 2.0 * dot / vv
            for k in range(j, n):
                A[k, c] -= f * v[k]
        dot = 0.0
        for k in range(j, n):
            dot += v[k] * b[k]
        f = 2.0 * dot / vv
        for k in range(j, n):
            b[k] -= f * v[k]
    abc = np.zeros(3)
    big = max(abs(A[0, 0]), abs(A[1, 1]), abs(A[2, 2]))
    for j in range(3):
        if not abs(A[j, j]) > 1e-12 * big:
            return False, abc
    for j in range(2, -1, -1):
        acc = b[j]
        for c in range(j + 1, 3):
            acc -= A[j, c] * abc[c]
        abc[j] = acc / A[j, j]
    return True, abc
