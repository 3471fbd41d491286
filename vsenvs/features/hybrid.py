"""Hybrid (2 1/2 D) features: one image point, its log-depth and the rotation between the current and desired
camera frames.

Frames: c is the current camera, c* (written ``cd``) the desired camera. The twist (v, w) is in the current camera
frame. theta-u is that of ``cdRc`` (:func:`vsenvs.geometry.theta_u`), whose interaction matrix is
:func:`vsenvs.features.thetau_interaction` with ``kind="cdRc"``; ``P`` is a static reference point of the target,
``cP`` its coordinates in c, ``x = X/Z``, ``y = Y/Z``.

* ``s = (x, y, log Z, theta u)``: 2 1/2 D visual servoing (Malis, Chaumette & Boudet, IEEE T-RA 15(2), 1999). Its
  desired value is ``s* = (x*, y*, log Z*, 0)``, so ``s - s* = (x - x*, y - y*, log(Z/Z*), theta u)``. The
  interaction matrix is block upper triangular::

      L = [ [ (1/Z) L_v(x, y), L_xw(x, y) ],      L_v = [[-1, 0, x], [0, -1, y], [0, 0, -1]]
            [       0_3,       L_thetau   ] ],    L_xw = [[x y, -(1 + x^2), y], [1 + y^2, -x y, -x], [-y, x, 0]]

  with ``det L = -det(L_thetau) / Z^3``, non-zero wherever Z > 0 (``det L_thetau = 1/sinc^2(theta/2)``).
* ``s = (c*tc, x, y, theta u_z)``: the other hybrid scheme of Chaumette & Hutchinson, "Visual servo control, Part II:
  Advanced approaches", IEEE RAM 14(1), 2007. Desired value ``(0, x*, y*, 0)``. Block lower triangular::

      L = [ [ c*Rc, 0 ], [ (1/Z) L_v', L_w' ] ],   L_v' = [[-1, 0, x], [0, -1, y], [0, 0, 0]],
                                                   L_w' = [[x y, -(1 + x^2), y], [1 + y^2, -x y, -x], l_z]

  with ``l_z`` the third row of ``L_thetau`` (the z row of theta-u). It is invertible where ``L_w'`` is: at
  ``theta = 0``, ``det L_w' = 1 + x^2 + y^2``.

The log-depth row is ViSP's ``vpFeatureDepth``: with ``dZ/dt = -v_z - w_x Y + w_y X``,
``d log Z/dt = (0, 0, -1/Z, -y, x, 0) . (v, w)``.
"""

from __future__ import annotations

import numpy as np

from vsenvs._checks import as_array
from vsenvs.features._validate import positive_depth, same_shape, scalar_or_vector
from vsenvs.features.point import point_interaction
from vsenvs.features.pose import cdtc_interaction, thetau_interaction
from vsenvs.geometry import check_pose, check_rotation, theta_u

__all__ = ["HYBRID_SCHEMES", "log_depth_interaction", "hybrid_features", "hybrid_interaction", "ctc_features",
           "ctc_interaction"]

HYBRID_SCHEMES: tuple[str, ...] = ("2.5d", "ctc")
"""The hybrid feature sets: ``"2.5d"`` is s = (x, y, log Z, theta u), ``"ctc"`` is s = (c*tc, x, y, theta u_z)."""


def _reference_point(name: str, cP: object) -> np.ndarray:
    cP = as_array(name, cP, (3,))
    positive_depth(f"{name}[2] (Z)", cP[2:3])
    return cP


def log_depth_interaction(x: float | np.ndarray, y: float | np.ndarray, Z: float | np.ndarray) -> np.ndarray:
    """Interaction matrix of ``log Z`` of points: ``(0, 0, -1/Z, -y, x, 0)`` per point.

    Args:
        x, y: normalized coordinates, scalars or (N,) arrays.
        Z: depths in metres (> 0), same shape as x.

    Returns:
        (1, 6) for scalars; (N, 6) for N points.
    """
    x = scalar_or_vector("x", x)
    y = scalar_or_vector("y", y)
    Z = scalar_or_vector("Z", Z)
    same_shape(("x", "y", "Z"), (x, y, Z))
    positive_depth("Z", Z)
    x1, y1, Z1 = np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(Z)
    L = np.zeros((x1.size, 6))
    L[:, 2] = -1.0 / Z1
    L[:, 3] = -y1
    L[:, 4] = x1
    return L


def hybrid_features(cP: np.ndarray, cdRc: np.ndarray) -> np.ndarray:
    """``s = (x, y, log Z, theta u)`` (6,) of the reference point ``cP`` and the rotation ``cdRc``.

    The desired value is ``hybrid_features(cdP, I)`` (``cdP`` the point in the desired camera frame), so the error of
    2 1/2 D servoing is ``hybrid_features(cP, cdRc) - hybrid_features(cdP, I) = (x - x*, y - y*, log(Z/Z*),
    theta u)``.

    Args:
        cP: (3,) reference point in the current camera frame (m, Z > 0).
        cdRc: (3, 3) rotation of the current camera in the desired camera frame.
    """
    cP = _reference_point("cP", cP)
    cdRc = check_rotation("cdRc", cdRc)
    return np.concatenate([cP[:2] / cP[2], [np.log(cP[2])], theta_u(cdRc)])



def _reference_rows(x: float, y: float, Z: float) -> np.ndarray:
    """The two rows (2, 6) of :func:`vsenvs.features.point_interaction` of the one reference point."""
    L_xy = point_interaction(x, y, Z)
    if L_xy.shape != (2, 6):
        raise ValueError(f"x, y and Z must be scalars (one reference point), got {L_xy.shape[0] // 2} points")
    return L_xy

def hybrid_interaction(x: float, y: float, Z: float, cdRc: np.ndarray) -> np.ndarray:
    """(6, 6) interaction matrix of ``s = (x, y, log Z, theta u)`` (theta u of ``cdRc``), twist in the current frame.

    Rows: the two rows of :func:`vsenvs.features.point_interaction`, :func:`log_depth_interaction`, then
    ``[0_3, L_thetau]`` of :func:`vsenvs.features.thetau_interaction` (``kind="cdRc"``).

    Args:
        x, y: normalized coordinates of the reference point.
        Z: its depth in metres (> 0).
        cdRc: (3, 3) rotation of the current camera in the desired camera frame.
    """
    cdRc = check_rotation("cdRc", cdRc)
    L_xy = _reference_rows(x, y, Z)
    return np.vstack([L_xy, log_depth_interaction(x, y, Z), thetau_interaction(theta_u(cdRc), "cdRc")])


def ctc_features(cP: np.ndarray, cdMc: np.ndarray) -> np.ndarray:
    """``s = (c*tc, x, y, theta u_z)`` (6,) of the reference point ``cP`` and the pose ``cdMc``.

    The desired value is ``ctc_features(cdP, I)`` = ``(0, x*, y*, 0)``.

    Args:
        cP: (3,) reference point in the current camera frame (m, Z > 0).
        cdMc: (4, 4) pose of the current camera in the desired camera frame.
    """
    cP = _reference_point("cP", cP)
    cdMc = check_pose("cdMc", cdMc)
    return np.concatenate([cdMc[:3, 3], cP[:2] / cP[2], theta_u(cdMc[:3, :3])[2:]])


def ctc_interaction(x: float, y: float, Z: float, cdRc: np.ndarray) -> np.ndarray:
    """(6, 6) interaction matrix of ``s = (c*tc, x, y, theta u_z)``, twist in the current frame.

    Rows: :func:`vsenvs.features.cdtc_interaction` ``[c*Rc, 0]``, the two rows of
    :func:`vsenvs.features.point_interaction`, and the z row of :func:`vsenvs.features.thetau_interaction`
    (``kind="cdRc"``, translational part zero).

    Args:
        x, y: normalized coordinates of the reference point.
        Z: its depth in metres (> 0).
        cdRc: (3, 3) rotation of the current camera in the desired camera frame.
    """
    cdRc = check_rotation("cdRc", cdRc)
    L_xy = _reference_rows(x, y, Z)
    return np.vstack([cdtc_interaction(cdRc), L_xy, thetau_interaction(theta_u(cdRc), "cdRc")[2:]])
