"""Feature Jacobian of a camera on the arm (eye-in-hand) or of a fixed camera observing the arm (eye-to-hand): from
joint velocities (or the end-effector twist) to feature velocities.

Eye-in-hand: ``ds/dt = L cVe eJe(q) dq/dt`` (Chaumette & Hutchinson 2006; ViSP ``vpServo``: ``J1 = L cVa aJe``),
with ``cVe = twist_transform(cMe)`` (:func:`vsenvs.geometry.twist_transform`) and ``eJe`` the arm Jacobian expressed
in the end-effector frame (twist order (v, w)).

Eye-to-hand: ``ds/dt = -L cVe eJe(q) dq/dt`` (Chaumette & Hutchinson 2007, Part II, section on eye-to-hand systems;
ViSP ``vpServo::EYETOHAND_L_cVe_eJe``), with ``cVe = twist_transform(cMe)`` from the end-effector frame to the fixed
camera: a point rigidly attached to the end effector moves relative to the camera as a static point does under the
camera twist ``-cVe u_e`` (docs/maths.md#eye-to-hand).
"""

from __future__ import annotations

import numpy as np

from vsenvs._checks import as_array

__all__ = ["feature_jacobian", "eye_to_hand_jacobian"]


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


def eye_to_hand_jacobian(L: np.ndarray, cVe: np.ndarray, eJe: np.ndarray | None = None) -> np.ndarray:
    """Feature Jacobian of a fixed camera observing features attached to the end effector: ``-L @ cVe`` (per unit
    end-effector twist, frame e) or ``-L @ cVe @ eJe`` (per unit joint velocity).

    A point P of the end effector, expressed in the fixed camera frame c, moves as ``dP/dt = v + w x P`` with
    ``(v, w) = cVe u_e`` the end-effector twist expressed in c; a static point seen by a moving camera moves as
    ``dP/dt = -v_c - w_c x P``: the two agree for ``u_c = -cVe u_e``, hence ``ds/dt = L u_c = -L cVe u_e``
    (docs/maths.md#eye-to-hand).

    Args:
        L: (k, 6) interaction matrix of the features (the eye-in-hand one, camera twist in the camera frame).
        cVe: (6, 6) twist transform from the end-effector frame e to the fixed camera frame c.
        eJe: optional (6, n) arm Jacobian in frame e (``u_e = eJe @ q_dot``).

    Returns:
        (k, 6) matrix with ``ds/dt = J @ u_e``, or (k, n) with ``ds/dt = J @ q_dot`` when ``eJe`` is given.
    """
    L = as_array("L", L, (None, 6))
    cVe = as_array("cVe", cVe, (6, 6))
    J = -(L @ cVe)
    if eJe is None:
        return J
    return J @ as_array("eJe", eJe, (6, None))
