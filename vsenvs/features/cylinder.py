"""Infinite circular cylinder: unit axis direction a, a point X0 of the axis, radius R (camera frame).

``p0_perp = (I - a a^T) X0`` is the point of the axis closest to the camera centre. The image is two straight lines
(the limbs), the images of the two generatrices where the rays are tangent to the cylinder; both lie on the limb
plane ``p0_perp . X - (|p0_perp|^2 - R^2) = 0`` (ViSP ``vpCylinder``, ``vpFeatureBuilderLine``), which gives
their interaction matrices through :func:`vsenvs.features.line.line_interaction`.

The feature ``s = p0_perp / R`` (Spica et al., T-RO 2014) moves as ``ds/dt = -(I - a a^T) v / R + [s]x w`` while
``da/dt = -w x a``, so its interaction matrix is ``[-(I - a a^T)/R, [s]x]``.
"""

from __future__ import annotations

import numpy as np

from vsenvs._checks import as_array, check_positive
from vsenvs.features._validate import nonzero_vector
from vsenvs.features.line import line_interaction
from vsenvs.geometry import cross3, skew

__all__ = [
    "cylinder_limb_lines",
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
    p, a, R = _cylinder(point, direction, radius)
    X0 = as_array("point", point, (3,))
    q = R * p / np.sqrt(p @ p - R * R)
    w = cross3(X0, a)
    out = np.empty(4)
    for k, n in enumerate((q - w, q + w)):
        nxy = float(np.hypot(n[0], n[1]))
        if nxy <= 1e-12 * float(np.linalg.norm(n)):
            raise ValueError(f"limb {k + 1} of the cylinder lies in the plane Z = 0 of the camera centre: its image "
                             f"is the line at infinity")
        out[2 * k] = -n[2] / nxy
        out[2 * k + 1] = np.arctan2(n[1], n[0])
    return out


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
