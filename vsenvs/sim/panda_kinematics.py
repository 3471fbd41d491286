"""Forward kinematics and Jacobian of the Franka Panda in double precision, without PyBullet (the compiled chain of
:mod:`vsenvs.sim.resolved_rate`).

The joint origins are those of ``franka_panda/panda.urdf`` in ``pybullet_data`` (fixed base at the world origin),
copied here digit for digit, so that the result agrees with PyBullet's link poses (which are single precision, to
about 3e-8) and is exact to double precision otherwise. Every arm joint is revolute about its own z axis.
"""

from __future__ import annotations

import math

import numpy as np

from vsenvs.sim.resolved_rate import panda_pose, panda_pose_jacobian

__all__ = ["PandaKinematics", "URDF_JOINT_ORIGINS", "URDF_FLANGE"]

#: (xyz, rpy) of panda_joint1 .. panda_joint7 in the URDF.
URDF_JOINT_ORIGINS: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    ((0.0, 0.0, 0.333), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (-1.57079632679, 0.0, 0.0)),
    ((0.0, -0.316, 0.0), (1.57079632679, 0.0, 0.0)),
    ((0.0825, 0.0, 0.0), (1.57079632679, 0.0, 0.0)),
    ((-0.0825, 0.384, 0.0), (-1.57079632679, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (1.57079632679, 0.0, 0.0)),
    ((0.088, 0.0, 0.0), (1.57079632679, 0.0, 0.0)),
)
#: panda_joint8 (fixed, 0.107 m along z) then panda_hand_joint (fixed, -pi/4 about z): link7 -> panda_hand.
URDF_FLANGE: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    ((0.0, 0.0, 0.107), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (0.0, 0.0, -0.785398163397)),
)


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF rotation: ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _origin(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = _rpy(*rpy)
    M[:3, 3] = xyz
    return M


class PandaKinematics:
    """Camera pose and camera Jacobian of a Panda carrying a camera at ``eMc`` on ``panda_hand``.

    The chain is evaluated by the compiled kernels of :mod:`vsenvs.sim.resolved_rate`.

    Args:
        eMc: (4, 4) pose of the camera in the hand frame.
    """

    def __init__(self, eMc: np.ndarray) -> None:
        #: (7, 4, 4) joint origins of the URDF.
        self.origins = np.ascontiguousarray(np.stack([_origin(*o) for o in URDF_JOINT_ORIGINS]))
        tail = _origin(*URDF_FLANGE[0]) @ _origin(*URDF_FLANGE[1])
        self._eMc = np.asarray(eMc, dtype=np.float64).copy()
        #: (4, 4) link7 -> camera.
        self.tail = np.ascontiguousarray(tail @ self._eMc)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) camera pose wMc at joints q (7,) rad."""
        return panda_pose(self.origins, self.tail, np.ascontiguousarray(q, dtype=np.float64))

    def hand_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) pose of ``panda_hand`` in the world at joints q."""
        wMc = self.camera_pose(q)
        cMe = np.eye(4)
        cMe[:3, :3] = self._eMc[:3, :3].T
        cMe[:3, 3] = -self._eMc[:3, :3].T @ self._eMc[:3, 3]
        return wMc @ cMe

    def camera_pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(wMc (4, 4), J (6, 7))`` with J the camera twist (v, w), camera frame, per unit joint velocity."""
        return panda_pose_jacobian(self.origins, self.tail, np.ascontiguousarray(q, dtype=np.float64))
