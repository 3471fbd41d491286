"""Rigid-body geometry on SO(3) and SE(3).

Conventions (see docs/conventions.md):

* A pose ``aMb`` is the 4x4 homogeneous matrix of frame b expressed in frame a (ViSP naming), so a point
  ``bP`` (homogeneous) maps to ``aP = aMb @ bP``, and ``aMc = aMb @ bMc``.
* A twist ``u = (v, w)`` is linear velocity first (m/s), angular velocity second (rad/s), expressed in the
  moving frame. A frame moving with constant twist ``u`` for ``dt`` seconds goes from ``wMc`` to
  ``wMc @ exp_se3(u * dt)``; a static point then moves in that frame as ``dP/dt = -v - w x P``.
* ``theta_u(R)`` is the rotation vector ``theta * axis`` (ViSP's ``vpThetaUVector``), with theta in [0, pi].

Every function validates its input and raises ``ValueError`` naming the argument on a wrong shape, a
non-finite entry, or a matrix that is not a rotation, then calls the one compiled implementation of its formula in
:mod:`vsenvs.se3_kernels` (Rodrigues' formula, the logarithms, the re-orthonormalisation).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_nonnegative
from vsenvs.se3_kernels import integrate_twists, se3_exp, se3_log, so3_exp_into, so3_log_into
from vsenvs.se3_kernels import rotation_error_deg as _rotation_error_deg

__all__ = [
    "skew",
    "vex",
    "exp_so3",
    "log_so3",
    "theta_u",
    "axis_angle",
    "exp_se3",
    "log_se3",
    "homogeneous",
    "inverse",
    "compose",
    "twist_transform",
    "integrate_pose",
    "rotation_about",
    "rotation_error_deg",
    "check_rotation",
    "check_pose",
]

#: Tolerance of :func:`check_rotation` and :func:`check_pose`: every entry of ``R^T R - I`` and of the last row
#: minus ``(0, 0, 0, 1)`` within 1e-6 (a rotation integrated in float64 for a million steps stays far inside it).
_ROT_TOL = 1e-6


def skew(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``[w]x`` of a 3-vector, so that ``skew(a) @ b == cross(a, b)``.

    Args:
        w: (3,) vector.

    Returns:
        (3, 3) skew-symmetric matrix.
    """
    w = as_array("w", w, (3,))
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vex(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew`: the 3-vector of the skew-symmetric part of ``S``.

    Args:
        S: (3, 3) matrix; only its skew-symmetric part ``(S - S^T)/2`` is used.

    Returns:
        (3,) vector ``w`` with ``skew(w) == (S - S^T)/2``.
    """
    S = as_array("S", S, (3, 3))
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


@njit(cache=True)
def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` (3,) of two (3,) float arrays, without checks, compiled (callable from other kernels; from Python
    about 0.5 us, ``np.cross`` costs about twenty times more on 3-vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _rotation_defect(R: np.ndarray) -> float:
    """``max |R^T R - I|``, or infinity when ``det R < 0`` (a reflection), of the top-left (3, 3) block of R (a
    rotation (3, 3) or a pose (4, 4): passing the whole pose keeps one compiled specialisation, a C-contiguous one,
    where the slice ``M[:3, :3]`` would add a second)."""
    worst = 0.0
    for i in range(3):
        for j in range(3):
            d = R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j] - (1.0 if i == j else 0.0)
            worst = max(worst, abs(d))
    det = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]) - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
           + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
    return np.inf if det < 0.0 else worst


def check_rotation(name: str, R: object) -> np.ndarray:
    """Return ``R`` as a (3, 3) finite array after checking it is a proper rotation.

    ``R^T R = I`` entry by entry within 1e-6 and ``det R > 0`` (so ``det R = +1`` within about 2e-6: a reflection,
    a scaled or a sheared matrix is refused).

    Raises:
        ValueError: naming the argument, on a wrong shape, a non-finite entry, or a matrix that is not a rotation.
    """
    R = as_array(name, R, (3, 3))
    if _rotation_defect(R) > _ROT_TOL:
        raise ValueError(f"{name} must be a rotation matrix (orthonormal with det +1), got {R.tolist()}")
    return R


@njit(cache=True)
def _is_rigid(M: np.ndarray) -> bool:
    """Whether a (4, 4) float64 array passes every test of :func:`check_pose` (finite entries, rotation defect and
    last row within 1e-6), in one compiled call: the fast path of an array that is already a sound pose."""
    for i in range(4):
        for j in range(4):
            if not math.isfinite(M[i, j]):
                return False
    if _rotation_defect(M) > _ROT_TOL:
        return False
    return max(abs(M[3, 0]), abs(M[3, 1]), abs(M[3, 2]), abs(M[3, 3] - 1.0)) <= _ROT_TOL


def check_pose(name: str, M: object) -> np.ndarray:
    """Return ``M`` as a (4, 4) finite array after checking it is a rigid transform ``[[R, t], [0, 1]]``.

    ``R = M[:3, :3]`` is a proper rotation (:func:`check_rotation`: ``R^T R = I`` within 1e-6, ``det R = +1``) and
    the last row is ``(0, 0, 0, 1)`` within 1e-6. Every public function of the package that takes a pose checks it
    here.

    Raises:
        ValueError: naming the argument, on a wrong shape, a non-finite entry, a non-rigid rotation part or a wrong
            last row.
    """
    if type(M) is np.ndarray and M.dtype == np.float64 and M.shape == (4, 4) and _is_rigid(M):
        return M  # what as_array returns for it (the array itself), checked in one compiled call
    M = as_array(name, M, (4, 4))
    if _rotation_defect(M) > _ROT_TOL:
        check_rotation(f"{name}[:3, :3]", M[:3, :3])  # raises with the rotation's name
    if max(abs(M[3, 0]), abs(M[3, 1]), abs(M[3, 2]), abs(M[3, 3] - 1.0)) > _ROT_TOL:
        raise ValueError(f"{name} must have last row (0, 0, 0, 1), got {M[3].tolist()}")
    return M


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp([w]x)`` of a rotation vector (Rodrigues' formula).

    Args:
        w: (3,) rotation vector ``theta * axis`` in radians.

    Returns:
        (3, 3) rotation matrix.
    """
    w = as_array("w", w, (3,))
    R = np.empty((3, 3))
    so3_exp_into(w, R)
    return R


def axis_angle(R: np.ndarray) -> tuple[float, np.ndarray]:
    """Angle in [0, pi] and unit axis of a rotation matrix; the axis is (1, 0, 0) for the identity.

    Args:
        R: (3, 3) rotation matrix.

    Returns:
        ``(theta, axis)`` with ``exp_so3(theta * axis) == R``.

    Raises:
        ValueError: when ``R`` is not a rotation (the logarithm is undefined).
    """
    R = check_rotation("R", R)
    w = np.empty(3)
    theta = float(so3_log_into(R, w))
    if theta == 0.0:
        return 0.0, np.array([1.0, 0.0, 0.0])
    return theta, w / theta


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector ``theta * axis`` of a rotation matrix (inverse of :func:`exp_so3`), theta in [0, pi].

    Args:
        R: (3, 3) rotation matrix.

    Returns:
        (3,) rotation vector in radians.
    """
    w = np.empty(3)
    so3_log_into(check_rotation("R", R), w)
    return w


def theta_u(R: np.ndarray) -> np.ndarray:
    """The theta-u feature of a rotation (ViSP ``vpThetaUVector``); identical to :func:`log_so3`."""
    return log_so3(R)


def exp_se3(u: np.ndarray) -> np.ndarray:
    """Homogeneous matrix ``exp(u^)`` of a twist, linear part first.

    Args:
        u: (6,) twist ``(v, w)``: v in m, w in rad (a velocity times a duration).

    Returns:
        (4, 4) homogeneous transform: the displacement of a frame moving with constant body twist u for unit time.
    """
    return se3_exp(as_array("u", u, (6,)))


def log_se3(M: np.ndarray) -> np.ndarray:
    """Twist ``u = (v, w)`` with ``exp_se3(u) == M`` (inverse of :func:`exp_se3`), rotation angle in [0, pi].

    Args:
        M: (4, 4) homogeneous transform.

    Returns:
        (6,) twist, linear part first.
    """
    return se3_log(check_pose("M", M))


def homogeneous(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous matrix ``[[R, t], [0, 1]]`` from a (3, 3) rotation and a (3,) translation in metres."""
    R = check_rotation("R", R)
    t = as_array("t", t, (3,))
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def inverse(aMb: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous transform: ``bMa`` from ``aMb``, computed as ``[[R^T, -R^T t], [0, 1]]``."""
    aMb = check_pose("aMb", aMb)
    R, t = aMb[:3, :3], aMb[:3, 3]
    bMa = np.eye(4)
    bMa[:3, :3] = R.T
    bMa[:3, 3] = -R.T @ t
    return bMa


def compose(*poses: np.ndarray) -> np.ndarray:
    """Product of homogeneous transforms left to right: ``compose(aMb, bMc, cMd) == aMd``."""
    if not poses:
        raise ValueError("compose needs at least one pose, got none")
    out = np.eye(4)
    for i, M in enumerate(poses):
        out = out @ check_pose(f"poses[{i}]", M)
    return out


def twist_transform(aMb: np.ndarray) -> np.ndarray:
    """Velocity twist matrix ``aVb`` that maps a twist expressed in frame b to frame a.

    ``aVb = [[aRb, [atb]x aRb], [0, aRb]]`` (ViSP ``vpVelocityTwistMatrix``), twist order (v, w).

    Args:
        aMb: (4, 4) pose of frame b in frame a.

    Returns:
        (6, 6) matrix with ``u_a = aVb @ u_b``.
    """
    aMb = check_pose("aMb", aMb)
    R, t = aMb[:3, :3], aMb[:3, 3]
    V = np.zeros((6, 6))
    V[:3, :3] = R
    V[:3, 3:] = skew(t) @ R
    V[3:, 3:] = R
    return V


def integrate_pose(wMc: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Pose after moving with a constant body twist for ``dt`` seconds: ``wMc @ exp_se3(u * dt)``.

    Args:
        wMc: (4, 4) pose of the moving frame c in the world frame w.
        u: (6,) twist (v in m/s, w in rad/s) expressed in frame c.
        dt: duration in seconds (>= 0).

    Returns:
        (4, 4) new pose ``wMc'``, re-orthonormalised (one Newton step of the polar decomposition,
        :func:`vsenvs.se3_kernels.integrate_twists`) so that long integrations stay rigid.
    """
    wMc = check_pose("wMc", wMc)
    u = as_array("u", u, (6,))
    dt = check_nonnegative("dt", dt)
    return integrate_twists(wMc.reshape(1, 4, 4), u.reshape(1, 6), dt)[0]


def rotation_about(axis: str | np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` radians about ``axis`` ("x", "y", "z" or a (3,) vector, normalised here)."""
    if isinstance(axis, str):
        lookup = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
        if axis not in lookup:
            raise ValueError(f"axis must be 'x', 'y', 'z' or a 3-vector, got {axis!r}")
        a = np.array(lookup[axis])
    else:
        a = as_array("axis", axis, (3,))
        n = np.linalg.norm(a)
        if n < 1e-12:
            raise ValueError("axis must be a non-zero 3-vector")
        a = a / n
    return exp_so3(a * float(angle))


def rotation_error_deg(R_true: np.ndarray, R_est: np.ndarray) -> float:
    """Angle in degrees of ``R_true @ R_est^T`` (the geodesic distance between two rotations)."""
    R_true = check_rotation("R_true", R_true)
    R_est = check_rotation("R_est", R_est)
    return float(_rotation_error_deg(R_true, R_est))
