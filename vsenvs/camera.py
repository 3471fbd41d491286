"""Pinhole camera model: intrinsics, projection, pixel <-> normalized conversion, and PyBullet matrices.

Camera frame: z along the optical axis, x right, y down (docs/conventions.md#frames). Normalized coordinates are
``x = X/Z, y = Y/Z``; pixel coordinates ``u = cx + fx x``, ``v = cy + fy y``, with the centre of the top-left
pixel at (0, 0) (OpenCV's convention: ``cv2.moments`` centroids are in these coordinates).

The PyBullet matrices are derived from ``K`` and the image size, never the other way round, so that an image
rendered with :meth:`PinholeCamera.pybullet_projection_matrix` agrees with :meth:`PinholeCamera.project`
(tested to well under a pixel against TinyRenderer, including off-centre principal points).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_int, check_positive
from vsenvs.geometry import check_pose

__all__ = ["PinholeCamera", "Projection", "gl_view_matrix", "DEFAULT_WIDTH", "DEFAULT_HEIGHT", "DEFAULT_FOV_Y_DEG"]

DEFAULT_WIDTH = 640
DEFAULT_HEIGHT = 480
DEFAULT_FOV_Y_DEG = 60.0

# Camera frame (x right, y down, z forward) to OpenGL eye frame (x right, y up, z backward).
_GL_M_C = np.diag([1.0, -1.0, -1.0, 1.0])


class Projection(NamedTuple):
    """Result of :meth:`PinholeCamera.project` for N points.

    Attributes:
        normalized: (N, 2) normalized coordinates (x, y); NaN for points with Z <= 0.
        pixels: (N, 2) pixel coordinates (u, v); NaN for points with Z <= 0.
        depth: (N,) depth Z in metres (camera frame).
        in_image: (N,) bool, True when Z > 0 and the pixel lies inside the image.
    """

    normalized: np.ndarray
    pixels: np.ndarray
    depth: np.ndarray
    in_image: np.ndarray


def gl_view_matrix(wMc: np.ndarray) -> list[float]:
    """The 16 floats of :meth:`PinholeCamera.pybullet_view_matrix` for a camera pose wMc (4, 4), checked rigid
    (:func:`vsenvs.geometry.check_pose`)."""
    return _gl_view(np.ascontiguousarray(check_pose("wMc", wMc))).tolist()


@njit(cache=True)
def _gl_view(wMc: np.ndarray) -> np.ndarray:
    """Column-major ``diag(1, -1, -1, 1) inverse(wMc)``: the OpenGL camera looks along -z with y up."""
    out = np.empty(16)
    for j in range(3):  # column j of the rotation part: row j of R^T, rows 1 and 2 negated
        out[4 * j + 0] = wMc[j, 0]
        out[4 * j + 1] = -wMc[j, 1]
        out[4 * j + 2] = -wMc[j, 2]
        out[4 * j + 3] = 0.0
    for i in range(3):
        ti = -(wMc[0, i] * wMc[0, 3] + wMc[1, i] * wMc[1, 3] + wMc[2, i] * wMc[2, 3])
        out[12 + i] = ti if i == 0 else -ti
    out[15] = 1.0
    return out


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera without distortion.

    Attributes:
        fx, fy: focal lengths in pixels (> 0).
        cx, cy: principal point in pixels (centre of the top-left pixel at (0, 0)).
        width, height: image size in pixels (> 0).

    The default, ``PinholeCamera.default()``, is 640 x 480 with a 60-degree vertical field of view, square
    pixels and the principal point at the image centre: fx = fy = 415.692 px, (cx, cy) = (319.5, 239.5).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            check_positive(name, getattr(self, name))
        for name in ("cx", "cy"):
            as_array(name, getattr(self, name), ())
        for name in ("width", "height"):
            object.__setattr__(self, name, check_int(name, getattr(self, name), minimum=1))
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))
        focal, centre = np.array([self.fx, self.fy]), np.array([self.cx, self.cy])
        focal.flags.writeable = centre.flags.writeable = False
        object.__setattr__(self, "_focal", focal)
        object.__setattr__(self, "_centre", centre)

    @property
    def focal(self) -> np.ndarray:
        """(2,) read-only ``(fx, fy)`` in pixels."""
        return self._focal  # type: ignore[attr-defined]

    @property
    def principal_point(self) -> np.ndarray:
        """(2,) read-only ``(cx, cy)`` in pixels."""
        return self._centre  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_fov(cls, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 fov_y_deg: float = DEFAULT_FOV_Y_DEG) -> PinholeCamera:
        """Square-pixel camera with the principal point at the image centre and vertical FOV ``fov_y_deg``."""
        fov = check_positive("fov_y_deg", fov_y_deg)
        if fov >= 180.0:
            raise ValueError(f"fov_y_deg must be in (0, 180), got {fov_y_deg!r}")
        check_positive("height", height)
        f = 0.5 * height / math.tan(math.radians(fov) / 2.0)
        return cls(fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0, width=width, height=height)

    @classmethod
    def default(cls) -> PinholeCamera:
        """640 x 480, 60-degree vertical field of view."""
        return cls.from_fov()

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> PinholeCamera:
        """Camera from a (3, 3) intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` and an image size."""
        K = as_array("K", K, (3, 3))
        return cls(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], width=width, height=height)

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same field of view at another image size (pixel-centre convention kept)."""
        width, height = check_int("width", width, minimum=1), check_int("height", height, minimum=1)
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(fx=self.fx * sx, fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5,
                             cy=(self.cy + 0.5) * sy - 0.5, width=width, height=height)

    # ------------------------------------------------------------------ intrinsics
    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_y(self) -> float:
        """Vertical field of view in radians."""
        return 2.0 * math.atan(0.5 * self.height / self.fy)

    def normalized_bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the image borders in normalized coordinates."""
        return (
            (-0.5 - self.cx) / self.fx,
            (self.width - 0.5 - self.cx) / self.fx,
            (-0.5 - self.cy) / self.fy,
            (self.height - 0.5 - self.cy) / self.fy,
        )

    # ------------------------------------------------------------------ conversions
    def normalized_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u, v) of normalized coordinates: (N, 2) -> (N, 2) (or (2,) -> (2,))."""
        xy = as_array("xy", xy)
        if xy.shape[-1:] != (2,):
            raise ValueError(f"xy must have shape (2,) or (N, 2), got shape {xy.shape}")
        return np.stack([self.cx + self.fx * xy[..., 0], self.cy + self.fy * xy[..., 1]], axis=-1)

    def pixel_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Normalized coordinates (x, y) of pixel coordinates: (N, 2) -> (N, 2) (or (2,) -> (2,))."""
        uv = as_array("uv", uv)
        if uv.shape[-1:] != (2,):
            raise ValueError(f"uv must have shape (2,) or (N, 2), got shape {uv.shape}")
        return np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Bool mask of pixels inside the image, at least ``margin`` pixels from the border: (N, 2) -> (N,)."""
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape[-1:] != (2,):
            raise ValueError(f"uv must have shape (2,) or (N, 2), got shape {uv.shape}")
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return ((u >= -0.5 + margin) & (u <= self.width - 0.5 - margin)
                    & (v >= -0.5 + margin) & (v <= self.height - 0.5 - margin))

    def project(self, cP: np.ndarray) -> Projection:
        """Project camera-frame points.

        Args:
            cP: (N, 3) or (3,) points in the camera frame, metres.

        Returns:
            :class:`Projection` with (N, 2) normalized and pixel coordinates, (N,) depths and (N,) in-image mask
            (a single point gives (2,), (2,), () and () entries).
        """
        cP = as_array("cP", cP)
        if cP.shape[-1:] != (3,) or cP.ndim > 2:
            raise ValueError(f"cP must have shape (3,) or (N, 3), got shape {cP.shape}")
        Z = cP[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            safe = np.where(Z > 0.0, Z, np.nan)
            xy = cP[..., :2] / safe[..., None]
        uv = np.stack([self.cx + self.fx * xy[..., 0], self.cy + self.fy * xy[..., 1]], axis=-1)
        mask = (Z > 0.0) & self.in_image(uv)
        return Projection(normalized=xy, pixels=uv, depth=Z.copy(), in_image=mask)

    # ------------------------------------------------------------------ PyBullet / OpenGL
    def opengl_projection(self, near: float = 0.01, far: float = 10.0) -> np.ndarray:
        """(4, 4) OpenGL projection matrix (row-major) consistent with ``K`` and the image size.

        With the centre of pixel (0, 0) at (0, 0), TinyRenderer samples column ``u`` at NDC ``2 u/W - 1`` but row
        ``v`` at NDC ``1 - 2 (v + 1)/H``: the textbook matrix (``P[1, 2] = 2 cy/H - 1``) renders one row too high.
        Both terms below were measured against TinyRenderer (tests/test_camera_render.py: detected centroids of
        small spheres within 0.25 px of the analytic projection, centred and off-centre principal points).
        """
        near = check_positive("near", near)
        far = check_positive("far", far)
        if far <= near:
            raise ValueError(f"far must be greater than near ({near}), got {far}")
        W, H = self.width, self.height
        P = np.zeros((4, 4))
        P[0, 0] = 2.0 * self.fx / W
        P[0, 2] = 1.0 - 2.0 * self.cx / W
        P[1, 1] = 2.0 * self.fy / H
        P[1, 2] = 2.0 * (self.cy + 1.0) / H - 1.0
        P[2, 2] = -(far + near) / (far - near)
        P[2, 3] = -2.0 * far * near / (far - near)
        P[3, 2] = -1.0
        return P

    def pybullet_projection_matrix(self, near: float = 0.01, far: float = 10.0) -> list[float]:
        """The 16 floats (column-major) of :meth:`opengl_projection`, for ``getCameraImage``."""
        return self.opengl_projection(near, far).T.reshape(-1).tolist()

    @staticmethod
    def pybullet_view_matrix(wMc: np.ndarray) -> list[float]:
        """The 16 floats (column-major) of the OpenGL view matrix of a camera at pose ``wMc`` (camera frame of
        docs/conventions.md#frames: z forward, y down), for ``getCameraImage``."""
        return gl_view_matrix(wMc)

    @staticmethod
    def depth_from_buffer(depth_buffer: np.ndarray, near: float = 0.01, far: float = 10.0) -> np.ndarray:
        """Metric depth Z (metres, along the optical axis) from PyBullet's non-linear depth buffer in [0, 1]."""
        d = np.asarray(depth_buffer, dtype=np.float64)
        return far * near / (far - (far - near) * d)

