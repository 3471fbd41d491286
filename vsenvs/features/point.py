"""Image points: Cartesian normalized coordinates (x, y) and polar coordinates (rho, theta).

A static point P = (X, Y, Z) of the camera frame moves as dP/dt = -v - w x P under the camera twist u = (v, w);
its image x = X/Z, y = Y/Z then moves as ds/dt = L u. References: Chaumette & Hutchinson, "Visual servo
control, Part I" (2006); ViSP ``vpFeaturePoint`` and ``vpFeaturePointPolar``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsenvs._checks import as_array
from vsenvs.camera import PinholeCamera
from vsenvs.features._validate import positive_depth, same_shape, scalar_or_vector

__all__ = [
    "point_features",
    "point_interaction",
    "pixel_point_interaction",
    "polar_point",
    "polar_point_interaction",
    "FeaturePoints",
]


def _points(x: object, y: object, Z: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = scalar_or_vector("x", x)
    y = scalar_or_vector("y", y)
    Z = scalar_or_vector("Z", Z)
    same_shape(("x", "y", "Z"), (x, y, Z))
    positive_depth("Z", Z)
    return x, y, Z


def point_features(cP: np.ndarray) -> np.ndarray:
    """Stacked normalized coordinates of camera-frame points.

    Args:
        cP: (N, 3) or (3,) points in the camera frame, metres, all with Z > 0.

    Returns:
        (2N,) vector ``(x1, y1, x2, y2, ...)``, the row order of :func:`point_interaction`.
    """
    cP = as_array("cP", cP)
    if cP.ndim not in (1, 2) or cP.shape[-1] != 3:
        raise ValueError(f"cP must have shape (3,) or (N, 3), got shape {cP.shape}")
    cP = cP.reshape(-1, 3)
    positive_depth("cP[:, 2] (Z)", cP[:, 2])
    return (cP[:, :2] / cP[:, 2:3]).reshape(-1)


def point_interaction(x: float | np.ndarray, y: float | np.ndarray, Z: float | np.ndarray) -> np.ndarray:
    """Interaction matrix of image points in normalized coordinates.

    ``L_x = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y], [0, -1/Z, y/Z, 1 + y^2, -x y, -x]]``, twist order (v, w) in the
    camera frame.

    Args:
        x, y: normalized coordinates, scalars or (N,) arrays.
        Z: depths in metres (> 0), same shape as x.

    Returns:
        (2, 6) for scalars; (2N, 6) for N points, stacked ``[L_x(p1); L_y(p1); L_x(p2); ...]``.

    Raises:
        ValueError: non-finite or non-1-D input, mismatched lengths, or Z <= 0.
    """
    x, y, Z = _points(x, y, Z)
    x1, y1, Z1 = np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(Z)
    iz = 1.0 / Z1
    L = np.zeros((x1.size, 2, 6))
    L[:, 0, 0] = -iz
    L[:, 0, 2] = x1 * iz
    L[:, 0, 3] = x1 * y1
    L[:, 0, 4] = -(1.0 + x1 * x1)
    L[:, 0, 5] = y1
    L[:, 1, 1] = -iz
    L[:, 1, 2] = y1 * iz
    L[:, 1, 3] = 1.0 + y1 * y1
    L[:, 1, 4] = -x1 * y1
    L[:, 1, 5] = -x1
    return L.reshape(-1, 6)


def pixel_point_interaction(
    u: float | np.ndarray, v: float | np.ndarray, Z: float | np.ndarray, camera: PinholeCamera
) -> np.ndarray:
    """Interaction matrix of image points in pixels: ``diag(fx, fy) L_x`` at ``x = (u - cx)/fx, y = (v - cy)/fy``.

    Args:
        u, v: pixel coordinates, scalars or (N,) arrays.
        Z: depths in metres (> 0), same shape as u.
        camera: the intrinsics.

    Returns:
        (2, 6) or (2N, 6) in pixels per unit twist, rows ordered as in :func:`point_interaction`.
    """
    if not isinstance(camera, PinholeCamera):
        raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
    u = scalar_or_vector("u", u)
    v = scalar_or_vector("v", v)
    same_shape(("u", "v"), (u, v))
    x = (u - camera.cx) / camera.fx
    y = (v - camera.cy) / camera.fy
    L = point_interaction(x, y, Z)
    scale = np.tile([camera.fx, camera.fy], L.shape[0] // 2)
    return L * scale[:, None]


def polar_point(x: float | np.ndarray, y: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Polar coordinates ``rho = sqrt(x^2 + y^2)``, ``theta = atan2(y, x)`` (in (-pi, pi]) of normalized points.

    Args:
        x, y: scalars or (N,) arrays.

    Returns:
        ``(rho, theta)`` with the shape of x.
    """
    x = scalar_or_vector("x", x)
    y = scalar_or_vector("y", y)
    same_shape(("x", "y"), (x, y))
    return np.hypot(x, y), np.arctan2(y, x)


def polar_point_interaction(
    rho: float | np.ndarray, theta: float | np.ndarray, Z: float | np.ndarray
) -> np.ndarray:
    """Interaction matrix of image points in polar coordinates (rho, theta) (Chaumette-Hutchinson 2006, ViSP).

    ``L_rho = [-c/Z, -s/Z, rho/Z, (1 + rho^2) s, -(1 + rho^2) c, 0]`` and
    ``L_theta = [s/(rho Z), -c/(rho Z), 0, c/rho, s/rho, -1]`` with ``c = cos theta, s = sin theta``.

    Args:
        rho: radius (> 0: theta is undefined at the principal point), scalar or (N,).
        theta: angle in radians, same shape.
        Z: depth in metres (> 0), same shape.

    Returns:
        (2, 6) or (2N, 6) stacked ``[L_rho(p1); L_theta(p1); L_rho(p2); ...]``.
    """
    rho = scalar_or_vector("rho", rho)
    theta = scalar_or_vector("theta", theta)
    Z = scalar_or_vector("Z", Z)
    same_shape(("rho", "theta", "Z"), (rho, theta, Z))
    positive_depth("Z", Z)
    if np.any(rho <= 0.0):
        raise ValueError(
            f"rho must be > 0 (theta is undefined at the principal point), got {np.atleast_1d(rho).tolist()}"
        )
    r, t, z = np.atleast_1d(rho), np.atleast_1d(theta), np.atleast_1d(Z)
    c, s = np.cos(t), np.sin(t)
    L = np.zeros((r.size, 2, 6))
    L[:, 0, 0] = -c / z
    L[:, 0, 1] = -s / z
    L[:, 0, 2] = r / z
    L[:, 0, 3] = (1.0 + r * r) * s
    L[:, 0, 4] = -(1.0 + r * r) * c
    L[:, 1, 0] = s / (r * z)
    L[:, 1, 1] = -c / (r * z)
    L[:, 1, 3] = c / r
    L[:, 1, 4] = s / r
    L[:, 1, 5] = -1.0
    return L.reshape(-1, 6)


@dataclass(frozen=True)
class FeaturePoints:
    """N image points in normalized coordinates, a visual feature ``s = (x1, y1, ..., xN, yN)``.

    Attributes:
        xy: (N, 2) normalized coordinates.
    """

    xy: np.ndarray

    def __post_init__(self) -> None:
        xy = as_array("xy", self.xy)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] == 0:
            raise ValueError(f"xy must have shape (N, 2) with N >= 1, got shape {xy.shape}")
        xy = xy.copy()
        xy.setflags(write=False)
        object.__setattr__(self, "xy", xy)

    @classmethod
    def from_points(cls, cP: np.ndarray) -> FeaturePoints:
        """The images of camera-frame points (N, 3) with Z > 0."""
        return cls(point_features(cP).reshape(-1, 2))

    @classmethod
    def from_pixels(cls, uv: np.ndarray, camera: PinholeCamera) -> FeaturePoints:
        """Points measured in pixels (N, 2), converted with the camera intrinsics."""
        return cls(np.atleast_2d(camera.pixel_to_normalized(uv)))

    @property
    def n(self) -> int:
        """Number of points."""
        return int(self.xy.shape[0])

    @property
    def s(self) -> np.ndarray:
        """(2N,) feature vector ``(x1, y1, x2, y2, ...)``."""
        return self.xy.reshape(-1).copy()

    def interaction(self, depth: float | np.ndarray) -> np.ndarray:
        """(2N, 6) interaction matrix at depths ``depth`` ((N,) or one scalar for all points, metres, > 0)."""
        Z = as_array("depth", depth)
        if Z.ndim == 0:
            Z = np.full(self.n, float(Z))
        if Z.shape != (self.n,):
            raise ValueError(f"depth must be a scalar or have shape ({self.n},), got shape {Z.shape}")
        positive_depth("depth", Z)
        return point_interaction(self.xy[:, 0], self.xy[:, 1], Z)

    def error(self, s_star: np.ndarray | FeaturePoints) -> np.ndarray:
        """(2N,) error ``s - s*`` to a desired feature (a FeaturePoints or a (2N,) vector)."""
        target = s_star.s if isinstance(s_star, FeaturePoints) else as_array("s_star", s_star, (2 * self.n,))
        if target.shape != (2 * self.n,):
            raise ValueError(f"s_star must have shape ({2 * self.n},), got shape {target.shape}")
        return self.s - target
