"""3-D features for position-based servoing: theta-u of a rotation and translations (ViSP ``vpFeatureThetaU``,
``vpFeatureTranslation``).

Frames: c is the current camera, c* (written ``cd``) the desired camera, o the object. The twist (v, w) is in the
current camera frame. The value of theta-u is :func:`vsenvs.geometry.theta_u` of ``cdRc`` or ``cRcd``.

For theta-u the angular block depends on the frame of w: with w in the current frame (used here)
``L_w(cdRc) = I + [theta u / 2]x + (1 - sinc(theta)/sinc^2(theta/2)) [u]x^2``; the often printed
``I - [theta u/2]x + ...`` is the same Jacobian with w expressed in c*. Both satisfy ``L_w theta u = theta u``.
"""

from __future__ import annotations

import numpy as np

from vsenvs._checks import as_array, check_choice
from vsenvs.geometry import check_rotation, skew

__all__ = ["thetau_interaction", "cdtc_interaction", "cto_interaction"]

THETAU_KINDS = ("cdRc", "cRcd")


def _sinc(x: float) -> float:
    return 1.0 if abs(x) < 1e-12 else float(np.sin(x) / x)


def _thetau_coefficient(theta: float) -> float:
    """``(1 - sinc(theta)/sinc^2(theta/2)) / theta^2``, which tends to 1/12 as theta -> 0."""
    if theta < 1e-4:
        return 1.0 / 12.0 + theta * theta / 720.0
    return (1.0 - _sinc(theta) / _sinc(theta / 2.0) ** 2) / (theta * theta)


def thetau_interaction(tu: np.ndarray, kind: str = "cdRc") -> np.ndarray:
    """(3, 6) interaction matrix ``[0, L_w]`` of a theta-u feature, w in the current camera frame.

    * ``kind="cdRc"`` (tu = theta-u of cdRc): ``L_w = I + [tu/2]x + c(theta) [tu]x^2``
    * ``kind="cRcd"`` (tu = theta-u of cRcd): ``L_w = -I + [tu/2]x - c(theta) [tu]x^2``

    with ``c(theta) = (1 - sinc(theta)/sinc^2(theta/2)) / theta^2`` and ``sinc(x) = sin(x)/x``.

    Args:
        tu: (3,) theta-u vector in radians (theta in [0, pi]).
        kind: which rotation tu describes.
    """
    tu = as_array("tu", tu, (3,))
    check_choice("kind", kind, THETAU_KINDS)
    theta = float(np.linalg.norm(tu))
    S = skew(tu)
    S2 = _thetau_coefficient(theta) * (S @ S)
    Lw = np.eye(3) + 0.5 * S + S2 if kind == "cdRc" else -np.eye(3) + 0.5 * S - S2
    return np.hstack([np.zeros((3, 3)), Lw])


def cdtc_interaction(cdRc: np.ndarray) -> np.ndarray:
    """(3, 6) interaction matrix ``[cdRc, 0]`` of the translation ``cdtc`` (position of c in c*).

    Args:
        cdRc: (3, 3) rotation of the current camera in the desired camera frame.
    """
    cdRc = check_rotation("cdRc", cdRc)
    return np.hstack([cdRc, np.zeros((3, 3))])


def cto_interaction(cto: np.ndarray) -> np.ndarray:
    """(3, 6) interaction matrix ``[-I, [cto]x]`` of the translation ``cto`` (a static point, e.g. the object
    origin or ``ctcd``, in the current camera frame).

    Args:
        cto: (3,) translation in metres.
    """
    cto = as_array("cto", cto, (3,))
    return np.hstack([-np.eye(3), skew(cto)])
