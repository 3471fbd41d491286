"""Infinite circular cylinder: unit axis direction a, a point X0 of the axis, radius R (camera frame).

``p0_perp = (I - a a^T) X0`` is the point of the axis closest to the camera centre. The image is two straight lines
(the limbs), the images of the two generatrices where the rays are tangent to the cylinder; both lie on the limb
plane ``p0_perp . X - (|p0_perp|^2 - R^2) = 0`` (ViSP ``vpCylinder``, ``vpFeatureBuilderLine``), which gives
their interaction matrices through :func:`vsenvs.features.line.line_interaction`.

The feature ``s = p0_perp / R`` (Spica et al., T-RO 2014) moves as ``ds/dt = -(I - a a^T) v / R + [s]x w`` while
``da/dt = -w x a``, so its interaction matrix is ``[-(I - a a^T)/R, [s]x]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_positive
from vsenvs.features._validate import nonzero_vector
from vsenvs.features.line import line_interaction
from vsenvs.geometry import skew

__all__ = [
    "cylinder_limb_lines",
    "limb_lines",
    "cylinder_limb_plane",
    "cylinder_lines_interaction",
    "cylinder_feature",
    "cylinder_interaction",
]


def _cylinder(point: object, direction: object, radius: object) -> tuple[np.ndarray, np.ndarray, float]:
    X0 = as_array("point", point, (3,))
    a = nonzero_vector("direction", direction)
    R = check_positive("radius", radius)
    p = X0 - (a @ X0) * a
    if float(p @ p) <= R * R:
        raise ValueError(f"the camera centre must be outside the cylinder: distance to the axis "
                         f"{np.linalg.norm(p):.6g} must exceed radius = {R}")
    return p, a, R


def cylinder_limb_lines(point: np.ndarray, direction: np.ndarray, radius: float) -> np.ndarray:
    """(4,) image lines ``(rho1, theta1, rho2, theta2)`` of the two limbs of a cylinder.

    The planes through the camera centre tangent to the cylinder have normals
    ``n_{1,2} = R p0_perp / sqrt(|p0_perp|^2 - R^2) -/+ X0 x a`` (ViSP ``vpCylinder::projection`` ordering); each
    line is read as ``theta = atan2(n_y, n_x)``, ``rho = -n_z / |(n_x, n_y)|``.

    Args:
        point: (3,) a point of the axis, metres, camera frame.
        direction: (3,) axis direction (normalised here).
        radius: R in metres (> 0).

    Raises:
        ValueError: the camera is inside the cylinder, or a limb plane is the plane Z = 0 (that limb projects
            to the line at infinity).
    """
    _, a, R = _cylinder(point, direction, radius)
    bad, out = limb_lines(as_array("point", point, (3,)), a, R)
    if bad:
        raise ValueError(f"limb {bad} of the cylinder lies in the plane Z = 0 of the camera centre: its image "
                         f"is the line at infinity")
    return out


@njit(cache=True)
def limb_lines(X0: np.ndarray, a: np.ndarray, R: float) -> tuple[int, np.ndarray]:
    """The core of :func:`cylinder_limb_lines` for a point X0 (3,) of the axis, a unit direction a (3,) and a radius
    R with the camera centre outside the cylinder (unchecked): ``(bad, lines (4,))``, ``bad`` the number (1 or 2)
    of a limb at infinity, 0 when both lines exist."""
    ax = a[0] * X0[0] + a[1] * X0[1] + a[2] * X0[2]
    p = np.empty(3)
    for i in range(3):
        p[i] = X0[i] - ax * a[i]
    root = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] - R * R)
    w = (X0[1] * a[2] - X0[2] * a[1], X0[2] * a[0] - X0[0] * a[2], X0[0] * a[1] - X0[1] * a[0])
    out = np.empty(4)
    for k in range(2):
        sign = -1.0 if k == 0 else 1.0
        n0, n1, n2 = R * p[0] / root + sign * w[0], R * p[1] / root + sign * w[1], R * p[2] / root + sign * w[2]
        nxy = math.hypot(n0, n1)
        if nxy <= 1e-12 * math.sqrt(n0 * n0 + n1 * n1 + n2 * n2):
            return k + 1, out
        out[2 * k] = -n2 / nxy
        out[2 * k + 1] = math.atan2(n1, n0)
    return 0, out


def cylinder_limb_plane(point: np.ndarray, direction: np.ndarray, radius: float) -> np.ndarray:
    """(4,) plane ``(A, B, C, D) = (p0_perp, -(|X0|^2 - R^2 - (a . X0)^2))`` holding both limb generatrices."""
    p, _, R = _cylinder(point, direction, radius)
    return np.concatenate([p, [-(p @ p - R * R)]])


def cylinder_lines_interaction(lines: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """(4, 6) interaction matrix of the limb lines ``(rho1, theta1, rho2, theta2)`` with the limb plane (4,)."""
    lines = as_array("lines", lines, (4,))
    plane = as_array("plane", plane, (4,))
    return line_interaction(lines[0::2], lines[1::2], np.vstack([plane, plane]))


def cylinder_feature(point: np.ndarray, direction: np.ndarray, radius: float) -> np.ndarray:
    """(3,) feature ``s = p0_perp / R`` (dimensionless)."""
    p, _, R = _cylinder(point, direction, radius)
    return p / R


def cylinder_interaction(s: np.ndarray, direction: np.ndarray, radius: float) -> np.ndarray:
    """(3, 6) interaction matrix ``[-(I - a a^T)/R, [s]x]`` of ``s = p0_perp / R``.

    Args:
        s: (3,) current feature value.
        direction: (3,) axis direction a (normalised here).
        radius: R in metres (> 0) (true or estimated).
    """
    s = as_array("s", s, (3,))
    a = nonzero_vector("direction", direction)
    R = check_positive("radius", radius)
    return np.hstack([-(np.eye(3) - np.outer(a, a)) / R, skew(s)])
