"""Compiled kernels of the Panda's kinematic step (numba, ``cache=True``: compiled at the first call of a process,
then loaded from the on-disk cache).

* :func:`panda_pose`, :func:`panda_pose_jacobian`: forward kinematics of a serial chain of revolute z joints given
  by its (7, 4, 4) joint origins and the link7 -> camera transform;
* :func:`factorize`, :func:`solve`: damped least squares by a Cholesky factor of ``J J^T + lambda^2 I``, or, for a
  rank-deficient Jacobian without damping, by :func:`masked_svd` (one-sided Jacobi SVD on the free joints);
* :func:`plan`: damped least squares with joint clamping and uniform velocity scaling;
* :func:`kinematic_step_into` (in place) and :func:`kinematic_step`: the planned step corrected by chord-Newton
  iterations towards the constant-twist pose.

Each function is documented in :mod:`vsenvs.sim.robots`' module docstring (the algorithm) and here (the arrays).
Nothing here calls BLAS or LAPACK: the matrices are 6 x 7 and the loops are written out.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs.se3_kernels import mul4, mul4_into, rigid_between, se3_exp, se3_log

__all__ = [
    "SV_EPS",
    "panda_pose",
    "panda_pose_jacobian",
    "masked_svd",
    "dls",
    "factorize",
    "solve",
    "manipulability",
    "damping2",
    "plan",
    "kinematic_step",
    "kinematic_step_into",
    "kinematic_steps_into",
    "reaches",
]

#: Singular values at or below this are treated as zero by the least-squares inverse.
SV_EPS = 1e-9
_MAX_SWEEPS = 40
_PIVOT_REL = 1e-12


# ===================================================================== kinematics
@njit(cache=True)
def _chain(O: np.ndarray, tail: np.ndarray, q: np.ndarray, axes: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """Camera pose (4, 4); fills the world joint axes (7, 3) and origins (7, 3)."""
    T = np.eye(4)
    T2 = np.empty((4, 4))
    L = np.empty((4, 4))
    for k in range(q.shape[0]):
        c, s = math.cos(q[k]), math.sin(q[k])
        Ok = O[k]
        # O_k Rz(q_k): the first two columns turn by q_k; the joint axis and the translation stay.
        for i in range(4):
            L[i, 0] = c * Ok[i, 0] + s * Ok[i, 1]
            L[i, 1] = c * Ok[i, 1] - s * Ok[i, 0]
            L[i, 2] = Ok[i, 2]
            L[i, 3] = Ok[i, 3]
        mul4_into(T, L, T2)
        T, T2 = T2, T
        for i in range(3):
            axes[k, i] = T[i, 2]
            origins[k, i] = T[i, 3]
    M = np.empty((4, 4))
    mul4_into(T, tail, M)
    return M


@njit(cache=True)
def panda_pose(O: np.ndarray, tail: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(4, 4) camera pose wMc at joints q (n,) rad, for joint origins O (n, 4, 4) and link_n -> camera ``tail``."""
    n = q.shape[0]
    return _chain(O, tail, q, np.empty((n, 3)), np.empty((n, 3)))


@njit(cache=True)
def panda_pose_jacobian(O: np.ndarray, tail: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(wMc (4, 4), J (6, n))``: J maps joint velocities to the camera twist (v, w) in the camera frame."""
    n = q.shape[0]
    axes, origins = np.empty((n, 3)), np.empty((n, 3))
    M = _chain(O, tail, q, axes, origins)
    J = np.empty((6, n))
    for k in range(n):
        z0, z1, z2 = axes[k, 0], axes[k, 1], axes[k, 2]
        d0, d1, d2 = M[0, 3] - origins[k, 0], M[1, 3] - origins[k, 1], M[2, 3] - origins[k, 2]
        v0, v1, v2 = z1 * d2 - z2 * d1, z2 * d0 - z0 * d2, z0 * d1 - z1 * d0  # z_k x (p_c - p_k), world frame
        for i in range(3):
            J[i, k] = M[0, i] * v0 + M[1, i] * v1 + M[2, i] * v2
            J[3 + i, k] = M[0, i] * z0 + M[1, i] * z1 + M[2, i] * z2
    return M, J


# ===================================================================== least squares
@njit(cache=True)
def masked_svd(J: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SVD of ``J[:, active]`` (J (6, n)) by one-sided Jacobi rotations on the columns of its transpose.

    Returns ``(U (6, 6), s (6,), W (n, 6))`` with ``J[:, active] = sum_i U[:, i] W[active, i]^T``,
    ``s_i = |W[:, i]|`` and the rows of W of the fixed joints zero: ``W[:, i] / s_i`` is the i-th right singular
    vector. The singular values are not sorted; zero ones come out at round-off (~1e-16 |J|).
    """
    n = J.shape[1]
    A = np.zeros((n, 6))
    for r in range(n):
        if active[r]:
            for i in range(6):
                A[r, i] = J[i, r]
    U = np.eye(6)
    for _ in range(_MAX_SWEEPS):
        rotated = False
        for i in range(5):
            for j in range(i + 1, 6):
                alpha = beta = gamma = 0.0
                for r in range(n):
                    alpha += A[r, i] * A[r, i]
                    beta += A[r, j] * A[r, j]
                    gamma += A[r, i] * A[r, j]
                if gamma == 0.0 or abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for r in range(n):
                    ai, aj = A[r, i], A[r, j]
                    A[r, i], A[r, j] = c * ai - s * aj, s * ai + c * aj
                for r in range(6):
                    ui, uj = U[r, i], U[r, j]
                    U[r, i], U[r, j] = c * ui - s * uj, s * ui + c * uj
        if not rotated:
            break
    sv = np.empty(6)
    for i in range(6):
        acc = 0.0
        for r in range(n):
            acc += A[r, i] * A[r, i]
        sv[i] = math.sqrt(acc)
    return U, sv, A


@njit(cache=True)
def dls(U: np.ndarray, sv: np.ndarray, W: np.ndarray, r: np.ndarray, lam2: float) -> np.ndarray:
    """Damped least squares ``sum_i s_i / (s_i^2 + lam2) v_i (u_i . r)`` (n,) from :func:`masked_svd`."""
    n = W.shape[0]
    dq = np.zeros(n)
    for i in range(6):
        if sv[i] <= SV_EPS:
            continue
        ur = U[0, i] * r[0] + U[1, i] * r[1] + U[2, i] * r[2] + U[3, i] * r[3] + U[4, i] * r[4] + U[5, i] * r[5]
        g = ur / (sv[i] * sv[i] + lam2)
        for k in range(n):
            dq[k] += g * W[k, i]
    return dq


@njit(cache=True)
def _cholesky(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """Lower Cholesky factor of a symmetric 6 x 6 matrix; False when a pivot is below ``1e-12 trace(A)``."""
    L = np.zeros((6, 6))
    tiny = _PIVOT_REL * (A[0, 0] + A[1, 1] + A[2, 2] + A[3, 3] + A[4, 4] + A[5, 5])
    for j in range(6):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > tiny:
            return L, False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, 6):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    return L, True


@njit(cache=True)
def factorize(J: np.ndarray, active: np.ndarray, lam2: float
              ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Factorization of the damped least-squares inverse of ``J[:, active]``: ``(cholesky, L, U, s, W)``.

    When ``J_a J_a^T + lam2 I`` is well conditioned (always when lam2 > 0), its Cholesky factor L (6, 6), and
    ``dq = J_a^T (J_a J_a^T + lam2 I)^-1 r``, which equals the SVD form ``sum_i s_i / (s_i^2 + lam2) v_i u_i^T r``;
    otherwise (rank-deficient J_a without damping) the SVD ``(U, s, W)`` of :func:`masked_svd`, singular values
    below :data:`SV_EPS` dropped.
    """
    n = J.shape[1]
    A = np.zeros((6, 6))
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                if active[k]:
                    acc += J[i, k] * J[j, k]
            A[i, j] = A[j, i] = acc
        A[i, i] += lam2
    L, ok = _cholesky(A)
    if ok:
        return True, L, np.empty((0, 0)), np.empty(0), np.empty((0, 0))
    U, sv, W = masked_svd(J, active)
    return False, L, U, sv, W


@njit(cache=True)
def solve(J: np.ndarray, active: np.ndarray, lam2: float, cholesky: bool, L: np.ndarray, U: np.ndarray,
          sv: np.ndarray, W: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The damped least-squares joint step (n,) for r (6,) from a :func:`factorize` result (zero on fixed joints)."""
    if not cholesky:
        return dls(U, sv, W, r, lam2)
    y = np.empty(6)
    for i in range(6):  # L z = r
        acc = r[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    for i in range(5, -1, -1):  # L^T y = z
        acc = y[i]
        for k in range(i + 1, 6):
            acc -= L[k, i] * y[k]
        y[i] = acc / L[i, i]
    n = J.shape[1]
    dq = np.zeros(n)
    for k in range(n):
        if active[k]:
            dq[k] = J[0, k] * y[0] + J[1, k] * y[1] + J[2, k] * y[2] + J[3, k] * y[3] + J[4, k] * y[4] + J[5, k] * y[5]
    return dq


@njit(cache=True)
def damping2(m: float, damping: float, threshold: float) -> float:
    """Squared damping ``lambda^2 = damping^2 (1 - m / m0)^2`` below the manipulability ``m0``, else 0."""
    if m >= threshold:
        return 0.0
    f = damping * (1.0 - m / threshold)
    return f * f


@njit(cache=True)
def manipulability(cholesky: bool, L: np.ndarray, sv: np.ndarray) -> float:
    """``sqrt(det(J J^T))`` (the product of the singular values) from an undamped :func:`factorize` result."""
    m = 1.0
    for i in range(6):
        m *= L[i, i] if cholesky else sv[i]
    return m


@njit(cache=True)
def plan(q0: np.ndarray, J: np.ndarray, r: np.ndarray, vmax_step: np.ndarray, lower: np.ndarray,
         upper: np.ndarray, damping: float, threshold: float
         ) -> tuple[np.ndarray, np.ndarray, float, tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Joint step dq (n,) for the camera displacement r (6,) (m, rad): damping, clamping and uniform scaling.

    Args:
        vmax_step: (n,) largest joint displacement of the step (rad); an empty array disables the scaling.

    Returns:
        ``(dq, active, lam2, factorization)``: ``active`` marks the joints left free, the factorization
        (:func:`factorize`) is that of the Jacobian restricted to them, for the corrections of the same step.
    """
    n = q0.shape[0]
    active = np.ones(n, dtype=np.bool_)
    fixed = np.zeros(n)
    fac = factorize(J, active, 0.0)
    lam2 = damping2(manipulability(fac[0], fac[1], fac[3]), damping, threshold)
    if lam2 > 0.0:
        fac = factorize(J, active, lam2)
    dq = fixed.copy()
    ra = np.empty(6)
    for _ in range(8):
        if not active.any():
            dq = fixed.copy()
            break
        for i in range(6):
            acc = r[i]
            for k in range(n):
                if not active[k]:
                    acc -= J[i, k] * fixed[k]
            ra[i] = acc
        dq = fixed + solve(J, active, lam2, fac[0], fac[1], fac[2], fac[3], fac[4], ra)
        hit = False
        for k in range(n):
            q1 = q0[k] + dq[k]
            if active[k] and (q1 > upper[k] or q1 < lower[k]):
                fixed[k] = min(max(q1, lower[k]), upper[k]) - q0[k]
                active[k] = False
                hit = True
        if not hit:
            break
        fac = factorize(J, active, lam2)
    if vmax_step.shape[0] == n:
        peak = 0.0
        for k in range(n):
            peak = max(peak, abs(dq[k]) / vmax_step[k])
        if peak > 1.0:
            dq = dq / peak
    return dq, active, lam2, fac


@njit(cache=True)
def kinematic_step_into(O: np.ndarray, tail: np.ndarray, q: np.ndarray, M: np.ndarray, J: np.ndarray,
                        qdot: np.ndarray, u: np.ndarray, dt: float, velocity_limits: np.ndarray,
                        velocity_margin: float, lower: np.ndarray, upper: np.ndarray, damping: float,
                        threshold: float, iterations: int) -> tuple[np.ndarray, bool]:
    """One kinematic-mode step of the Panda for the camera twist u (6,) held dt seconds, in place.

    Args:
        O, tail: the chain (:func:`panda_pose`); q (n,), M (4, 4), J (6, n): joints, camera pose and Jacobian,
            overwritten from the start to the end of the step; qdot (n,) receives ``(q1 - q0) / dt``.
        velocity_limits: (n,) rad/s; the plan uses ``velocity_margin`` of them, the corrected step all of them.
        iterations: chord-Newton corrections towards ``M0 exp(J0 dq)``.

    Returns:
        ``(applied (6,), limited)`` with ``applied = log(M0^-1 wMc1) / dt``. (One call from Python boxes one
        array instead of four; the environments step through it, and it holds the step's body rather than calling
        :func:`kinematic_step`: one kernel less in the chain numba compiles one after the other on first use.)
    """
    q0, M0, J0 = q, M, J  # read until the end, then overwritten
    n = q0.shape[0]
    dq, active, lam2, fac = plan(q0, J0, u * dt, velocity_margin * velocity_limits * dt, lower, upper, damping,
                                 threshold)
    r_plan = np.zeros(6)  # J0 @ dq, written out (no BLAS)
    for i in range(6):
        acc = 0.0
        for k in range(n):
            acc += J0[i, k] * dq[k]
        r_plan[i] = acc
    err2 = 0.0
    uu = 0.0
    for i in range(6):
        d = r_plan[i] / dt - u[i]
        err2 += d * d
        uu += u[i] * u[i]
    limited = math.sqrt(err2) > 1e-9 * max(1.0, math.sqrt(uu))
    target = mul4(M0, se3_exp(r_plan))
    q1 = q0 + dq
    M1 = panda_pose(O, tail, q1)
    for _ in range(iterations):
        e = se3_log(rigid_between(M1, target))
        if np.max(np.abs(e)) < 1e-12:
            break
        step = solve(J0, active, lam2, fac[0], fac[1], fac[2], fac[3], fac[4], e)
        for k in range(n):
            q_try = q1[k] + step[k]
            q1[k] = min(max(q_try, lower[k]), upper[k])
            if q1[k] != q_try:
                limited = True
        M1 = panda_pose(O, tail, q1)
    peak = 0.0
    for k in range(n):
        peak = max(peak, abs(q1[k] - q0[k]) / (velocity_limits[k] * dt))
    if peak > 1.0:
        q1 = q0 + (q1 - q0) / peak
        limited = True
    M1, J1 = panda_pose_jacobian(O, tail, q1)
    applied = se3_log(rigid_between(M0, M1)) / dt
    for k in range(n):
        qdot[k] = (q1[k] - q[k]) / dt
        q[k] = q1[k]
    # Element loops, not M[:, :] = M1: a slice assignment compiles numba's shape-mismatch message (string
    # formatting, ~3 s of the first compilation) for a mismatch that cannot happen here.
    for i in range(4):
        for j in range(4):
            M[i, j] = M1[i, j]
    for i in range(J.shape[0]):
        for j in range(J.shape[1]):
            J[i, j] = J1[i, j]
    return applied, limited


@njit(cache=True)
def kinematic_step(O: np.ndarray, tail: np.ndarray, q0: np.ndarray, M0: np.ndarray, J0: np.ndarray,
                   u: np.ndarray, dt: float, velocity_limits: np.ndarray, velocity_margin: float,
                   lower: np.ndarray, upper: np.ndarray, damping: float, threshold: float, iterations: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """:func:`kinematic_step_into` on copies of the state: q0 (n,), M0 (4, 4) and J0 (6, n) are left unchanged.

    Returns:
        ``(q1 (n,), wMc1 (4, 4), J1 (6, n), applied (6,), limited)`` with ``applied = log(M0^-1 wMc1) / dt``.
    """
    q, M, J = q0.copy(), M0.copy(), J0.copy()
    applied, limited = kinematic_step_into(O, tail, q, M, J, np.empty(q0.shape[0]), u, dt, velocity_limits,
                                           velocity_margin, lower, upper, damping, threshold, iterations)
    return q, M, J, applied, limited


@njit(cache=True)
def kinematic_steps_into(O: np.ndarray, tail: np.ndarray, q: np.ndarray, M: np.ndarray, J: np.ndarray,
                         qdot: np.ndarray, us: np.ndarray, dt: float, velocity_limits: np.ndarray,
                         velocity_margin: float, lower: np.ndarray, upper: np.ndarray, damping: float,
                         threshold: float, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`kinematic_step_into` for n twists us (n, 6) in turn, each held dt seconds.

    Returns ``(applied (n, 6), poses (n + 1, 4, 4))``: the twist realised over each step and the camera poses at
    the start and at the end of every step.
    """
    n = us.shape[0]
    applied = np.empty((n, 6))
    poses = np.empty((n + 1, 4, 4))
    poses[0] = M
    for j in range(n):
        applied[j] = kinematic_step_into(O, tail, q, M, J, qdot, us[j], dt, velocity_limits, velocity_margin, lower,
                                         upper, damping, threshold, iterations)[0]
        poses[j + 1] = M
    return applied, poses


@njit(cache=True)
def reaches(O: np.ndarray, tail: np.ndarray, q0: np.ndarray, target: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, margin: float, damping: float, threshold: float, iterations: int) -> bool:
    """Whether damped Newton steps from q0 (n,) kept within ``[lower + margin, upper - margin]`` bring the camera
    to ``target`` (4, 4) to 1e-6 (m, rad) in at most ``iterations`` steps; each step is :func:`plan` (joint range
    ``[lower, upper]``) of the pose error capped at 0.2."""
    lo, hi = lower + margin, upper - margin
    q = np.minimum(np.maximum(q0, lo), hi)
    for _ in range(iterations):
        M, J = panda_pose_jacobian(O, tail, q)
        e = se3_log(rigid_between(M, target))
        norm = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        if norm < 1e-6:
            return True
        if norm > 0.2:
            e = e * (0.2 / norm)
        dq = plan(q, J, e, np.empty(0), lower, upper, damping, threshold)[0]
        q = np.minimum(np.maximum(q + dq, lo), hi)
    return False
