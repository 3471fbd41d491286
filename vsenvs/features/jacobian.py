"""Feature Jacobian of an eye-in-hand camera: from joint velocities to feature velocities.

``ds/dt = L cVe eJe(q) dq/dt`` (Chaumette & Hutchinson 2006; ViSP ``vpServo``: ``J1 = L cVa aJe``), with
``cVe = twist_transform(cMe)`` (:func:`vsenvs.geometry.twist_transform`) and ``eJe`` the arm Jacobian expressed in
the end-effector frame (twist order (v, w)).
"""

from __future__ import annotations

import numpy as np

from vsenvs._checks import as_array

__all__ = ["feature_jacobian"]


def feature_jacobian(L: np.ndarray, cVe: np.ndarray, eJe: np.ndarray) -> np.ndarray:
    """Feature Jacobian ``L @ cVe @ eJe``.

    Args:
        L: (k, 6) interaction matrix of the features (camera twist in the camera frame).
        cVe: (6, 6) twist transform from the end-effector frame e to the camera frame c.
        eJe: (6, n) arm Jacobian in frame e: the end-effector twist is ``eJe @ q_dot``.

    Returns:
        (k, n) matrix with ``ds/dt = J @ q_dot``.
    """
    L = as_array("L", L, (None, 6))
    cVe = as_array("cVe", cVe, (6, 6))
    eJe = as_array("eJe", eJe, (6, None))
    return L @ cVe @ eJe
