"""Straight image lines ``x cos(theta) + y sin(theta) = rho`` and the 3-D lines they come from.

The interaction matrix of an image line needs a plane ``AX + BY + CZ + D = 0`` (camera frame) that contains the
3-D line and does not contain the camera centre (D != 0); any such plane gives the same matrix. References:
Chaumette & Hutchinson 2006; ViSP ``vpFeatureLine`` and ``vpFeatureBuilderLine``.

Sign convention of :func:`project_line`: the image line is read from the normal ``n = P x d`` of the plane
through the camera centre and the 3-D line (point P, direction d): ``theta = atan2(n_y, n_x)``,
``rho = -n_z / |(n_x, n_y)|``. Reversing d gives the same line as ``(-rho, theta + pi)``; both are valid and the
interaction matrix is consistent with either. Compare angles with :func:`wrap_angle`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vsenvs._checks import as_array
from vsenvs.features._validate import nonzero_vector, plane_abcd, same_shape, scalar_or_vector
from vsenvs.geometry import cross3

__all__ = [
    "wrap_angle",
    "line_interaction",
    "ImageLine",
    "project_line",
    "project_line_through",
    "FeatureLines",
]


def wrap_angle(angle: float | np.ndarray) -> np.ndarray:
    """Angle(s) wrapped to [-pi, pi) radians."""
    a = as_array("angle", angle)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _planes(plane: object, n: int, scalar: bool) -> np.ndarray:
    if scalar:
        return plane_abcd("plane", plane)[None, :]
    P = as_array("plane", plane)
    if P.shape != (n, 4):
        raise ValueError(f"plane must have shape ({n}, 4) (one (A, B, C, D) per line), got shape {P.shape}")
    bad = np.abs(P[:, 3]) <= 1e-12 * np.maximum(1.0, np.linalg.norm(P[:, :3], axis=1))
    if np.any(bad):
        k = int(np.argmax(bad))
        plane_abcd(f"plane[{k}]", P[k])
    return P


def line_interaction(rho: float | np.ndarray, theta: float | np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Interaction matrix of image lines (rho, theta).

    With ``lambda_rho = (C + rho (A cos + B sin))/D`` and ``lambda_theta = (A sin - B cos)/D``:
    ``L_rho = [l_r c, l_r s, -l_r rho, (1 + rho^2) s, -(1 + rho^2) c, 0]``,
    ``L_theta = [l_t c, l_t s, -l_t rho, -rho c, -rho s, -1]``.

    Args:
        rho, theta: line parameters (normalized units, radians), scalars or (N,) arrays.
        plane: (4,) ``(A, B, C, D)`` of a plane ``AX + BY + CZ + D = 0`` (camera frame, metres) containing the
            3-D line, with D != 0; (N, 4) for N lines.

    Returns:
        (2, 6) for one line, (2N, 6) for N lines stacked ``[L_rho(l1); L_theta(l1); L_rho(l2); ...]``.
    """
    rho = scalar_or_vector("rho", rho)
    theta = scalar_or_vector("theta", theta)
    same_shape(("rho", "theta"), (rho, theta))
    r, t = np.atleast_1d(rho), np.atleast_1d(theta)
    P = _planes(plane, r.size, rho.ndim == 0)
    A, B, C, D = P.T
    c, s = np.cos(t), np.sin(t)
    lr = (C + r * (A * c + B * s)) / D
    lt = (A * s - B * c) / D
    L = np.zeros((r.size, 2, 6))
    L[:, 0, 0] = lr * c
    L[:, 0, 1] = lr * s
    L[:, 0, 2] = -lr * r
    L[:, 0, 3] = (1.0 + r * r) * s
    L[:, 0, 4] = -(1.0 + r * r) * c
    L[:, 1, 0] = lt * c
    L[:, 1, 1] = lt * s
    L[:, 1, 2] = -lt * r
    L[:, 1, 3] = -r * c
    L[:, 1, 4] = -r * s
    L[:, 1, 5] = -1.0
    return L.reshape(-1, 6)


class ImageLine(NamedTuple):
    """The image of a 3-D line.

    Attributes:
        rho: signed distance of the image line to the principal point (normalized units).
        theta: angle of the line normal in (-pi, pi] radians.
        plane: (4,) ``(A, B, C, D)`` of a plane containing the 3-D line but not the camera centre, with a unit
            normal ``(A, B, C)`` and ``D = -(A, B, C) . point`` (metres).
    """

    rho: float
    theta: float
    plane: np.ndarray


def project_line(point: np.ndarray, direction: np.ndarray, normal: np.ndarray | None = None) -> ImageLine:
    """Image line of the 3-D line ``point + t direction`` (camera frame), with a plane through it.

    Args:
        point: (3,) a point of the line, metres, camera frame.
        direction: (3,) direction of the line (any non-zero length).
        normal: optional (3,) normal of the plane to return; its component along ``direction`` is removed. By
            default the plane is perpendicular to the segment from the camera centre to the closest point of the
            line (normal ``p_perp``, ``D = -|p_perp|``).

    Returns:
        :class:`ImageLine` ``(rho, theta, plane)``.

    Raises:
        ValueError: the line passes through the camera centre (it projects to a point), lies in the plane
            Z = 0 through the camera centre (it projects to the line at infinity), or ``normal`` gives a plane
            through the camera centre.
    """
    P = as_array("point", point, (3,))
    d = nonzero_vector("direction", direction)
    p_perp = P - (P @ d) * d
    dist = float(np.linalg.norm(p_perp))
    scale = max(1.0, float(np.linalg.norm(P)))
    if dist <= 1e-12 * scale:
        raise ValueError(f"the line through point {P.tolist()} with direction {d.tolist()} passes through the "
                         f"camera centre: its image is a point, not a line")
    n = cross3(P, d)
    nxy = float(np.hypot(n[0], n[1]))
    if nxy <= 1e-12 * float(np.linalg.norm(n)):
        raise ValueError(f"the line through point {P.tolist()} with direction {d.tolist()} lies in the plane Z = 0 "
                         f"of the camera centre: its image is the line at infinity")
    rho = float(-n[2] / nxy)
    theta = float(np.arctan2(n[1], n[0]))
    if normal is None:
        nvec = p_perp / dist
    else:
        nvec = as_array("normal", normal, (3,))
        nvec = nvec - (nvec @ d) * d
        nn = float(np.linalg.norm(nvec))
        if nn <= 1e-12:
            raise ValueError(f"normal must not be parallel to the line direction {d.tolist()}, got {normal!r}")
        nvec = nvec / nn
    D = float(-(nvec @ P))
    if abs(D) <= 1e-12 * scale:
        raise ValueError(f"normal {nvec.tolist()} gives a plane through the camera centre (D = 0); choose another")
    return ImageLine(rho=rho, theta=theta, plane=np.concatenate([nvec, [D]]))


def project_line_through(P1: np.ndarray, P2: np.ndarray, normal: np.ndarray | None = None) -> ImageLine:
    """Image line of the 3-D line through two distinct camera-frame points (direction ``P2 - P1``).

    See :func:`project_line` for the arguments and the sign convention.
    """
    P1 = as_array("P1", P1, (3,))
    P2 = as_array("P2", P2, (3,))
    if np.linalg.norm(P2 - P1) <= 1e-12 * max(1.0, float(np.linalg.norm(P1))):
        raise ValueError(f"P1 and P2 must be distinct points, got {P1.tolist()} and {P2.tolist()}")
    return project_line(P1, P2 - P1, normal)


@dataclass(frozen=True)
class FeatureLines:
    """N image lines, a visual feature ``s = (rho1, theta1, ..., rhoN, thetaN)``; errors wrap the angles.

    Attributes:
        rho_theta: (N, 2) line parameters (normalized units, radians).
    """

    rho_theta: np.ndarray

    def __post_init__(self) -> None:
        rt = as_array("rho_theta", self.rho_theta)
        if rt.ndim != 2 or rt.shape[1] != 2 or rt.shape[0] == 0:
            raise ValueError(f"rho_theta must have shape (N, 2) with N >= 1, got shape {rt.shape}")
        rt = rt.copy()
        rt.setflags(write=False)
        object.__setattr__(self, "rho_theta", rt)

    @property
    def n(self) -> int:
        """Number of lines."""
        return int(self.rho_theta.shape[0])

    @property
    def s(self) -> np.ndarray:
        """(2N,) feature vector ``(rho1, theta1, rho2, theta2, ...)``."""
        return self.rho_theta.reshape(-1).copy()

    def interaction(self, planes: np.ndarray) -> np.ndarray:
        """(2N, 6) interaction matrix given one (A, B, C, D) plane per line ((N, 4))."""
        planes = as_array("planes", planes)
        if planes.shape != (self.n, 4):
            raise ValueError(f"planes must have shape ({self.n}, 4), got shape {planes.shape}")
        return line_interaction(self.rho_theta[:, 0], self.rho_theta[:, 1], planes)

    def error(self, s_star: np.ndarray | FeatureLines) -> np.ndarray:
        """(2N,) error ``s - s*`` with each theta difference wrapped to [-pi, pi).

        The two representations ``(rho, theta)`` and ``(-rho, theta + pi)`` of one line are not identified: the
        desired lines must use the same orientation as the current ones.
        """
        target = s_star.s if isinstance(s_star, FeatureLines) else as_array("s_star", s_star, (2 * self.n,))
        if target.shape != (2 * self.n,):
            raise ValueError(f"s_star must have shape ({2 * self.n},), got shape {target.shape}")
        e = self.s - target
        e[1::2] = wrap_angle(e[1::2])
        return e
