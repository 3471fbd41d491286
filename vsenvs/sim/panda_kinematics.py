"""Forward kinematics and Jacobian of the Franka Panda in numpy (double precision, no PyBullet call).

The joint origins are those of ``franka_panda/panda.urdf`` in ``pybullet_data`` (fixed base at the world origin),
copied here digit for digit, so that the result agrees with PyBullet's link poses (which are single precision, to
about 3e-8) and is exact to double precision otherwise. Every arm joint is revolute about its own z axis.
"""

from __future__ import annotations

import math

import numpy as np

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

    Args:
        eMc: (4, 4) pose of the camera in the hand frame.
    """

    def __init__(self, eMc: np.ndarray) -> None:
        self._O = np.stack([_origin(*o) for o in URDF_JOINT_ORIGINS])  # (7, 4, 4) joint origins
        tail = _origin(*URDF_FLANGE[0]) @ _origin(*URDF_FLANGE[1])
        self._eMc = np.asarray(eMc, dtype=np.float64).copy()
        self._tail = tail @ self._eMc  # link7 -> camera
        self._local = self._O.copy()
        self._frames = np.empty((7, 4, 4))

    def _chain(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World rotation/position of the camera, and axes (7, 3) and origins (7, 3) of the joints."""
        c, s = np.cos(q)[:, None], np.sin(q)[:, None]
        O, L = self._O, self._local
        # O_k Rz(q_k): the first two columns turn by q_k; the third (the joint axis) and the translation stay.
        L[:, :, 0] = c * O[:, :, 0] + s * O[:, :, 1]
        L[:, :, 1] = c * O[:, :, 1] - s * O[:, :, 0]
        T = L[0]
        frames = self._frames
        frames[0] = T
        for k in range(1, 7):
            T = T @ L[k]
            frames[k] = T
        M = T @ self._tail
        return M[:3, :3], M[:3, 3], frames[:, :3, 2], frames[:, :3, 3]

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) camera pose wMc at joints q (7,) rad."""
        Rc, pc, _, _ = self._chain(q)
        M = np.eye(4)
        M[:3, :3] = Rc
        M[:3, 3] = pc
        return M

    def hand_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) pose of ``panda_hand`` in the world at joints q."""
        wMc = self.camera_pose(q)
        cMe = np.eye(4)
        cMe[:3, :3] = self._eMc[:3, :3].T
        cMe[:3, 3] = -self._eMc[:3, :3].T @ self._eMc[:3, 3]
        return wMc @ cMe

    def camera_pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(wMc (4, 4), J (6, 7))`` with J the camera twist (v, w), camera frame, per unit joint velocity."""
        Rc, pc, axes, origins = self._chain(q)
        Jv = np.cross(axes, pc - origins)  # (7, 3): z_k x (p_c - p_k), world frame
        J = np.empty((6, 7))
        J[:3] = Rc.T @ Jv.T
        J[3:] = Rc.T @ axes.T
        M = np.eye(4)
        M[:3, :3] = Rc
        M[:3, 3] = pc
        return M, J
