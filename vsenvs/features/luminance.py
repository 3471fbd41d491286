"""Luminance features (photometric visual servoing): the grey level of every pixel is a feature.

For a static Lambertian scene under constant lighting, a surface point keeps its grey level (brightness
constancy), so the image ``I(x, t)`` at a fixed pixel x changes as ``dI/dt = -grad I^T dx/dt`` with
``dx/dt = L_x u`` the motion of the image point that the pixel sees. Hence the interaction matrix of the
luminance feature ``s = I`` is, one row per pixel,

    L_I = -(I_x L_x[0] + I_y L_x[1])
        = [I_x/Z, I_y/Z, -(x I_x + y I_y)/Z, -x y I_x - (1 + y^2) I_y, (1 + x^2) I_x + x y I_y, x I_y - y I_x],

with ``(I_x, I_y)`` the gradient in **normalized** coordinates (the pixel gradient times ``fx``, ``fy``) and Z the
depth of the point (Collewet and Marchand, "Photometric visual servoing", IEEE T-RO 27(4), 2011; ViSP
``vpFeatureLuminance``, which writes the same row and uses one constant Z for all pixels).

The **zero-mean normalised** intensities ``n = (I - m) / sigma`` (m and sigma the mean and standard deviation of
I over the N pixels used) are invariant to a global affine change of illumination ``I -> a I + b`` (a > 0).
Differentiating, ``dm/dt = mean_k(L_k) u`` and ``dsigma/dt = mean_k(n_k L_k) u``, so

    L_n = (L_I - 1 mean(L_I) - n mean(n L_I)) / sigma      (N x 6; the means over the N rows).

Gradients: ViSP's 7-tap antisymmetric derivative filter ``(2047 d1 + 913 d2 + 112 d3) / 8418`` with
``d_k = I(u + k) - I(u - k)`` (:data:`VISP_DERIVATIVE`), or OpenCV's Sobel and Scharr operators scaled to unit gain
on a ramp. ViSP's filter is exact on polynomials of degree up to 2 and smooths like a derivative of Gaussian: on a
sinusoid of wavelength lambda its gain is ``2 sum_k c_k sin(k w) / w`` (w = 2 pi / lambda), 1.9 % low at 32 px,
7.3 % at 16 px, 26 % at 8 px (a central difference: 0.6, 2.6 and 10 %), which keeps the texture's finest, aliased
detail out of the interaction matrix. The pixels within ``border`` of the image edge are dropped (ViSP drops 10).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from vsenvs._checks import check_choice, check_int
from vsenvs.camera import PinholeCamera

__all__ = [
    "VISP_DERIVATIVE",
    "GRADIENT_METHODS",
    "DEFAULT_BORDER",
    "image_gradient",
    "luminance_interaction",
    "normalized_interaction",
    "normalize_intensities",
    "LuminanceFeature",
    "feature_intensities",
    "pixel_grid",
    "derivative_gain",
]

VISP_DERIVATIVE = np.array([-112.0, -913.0, -2047.0, 0.0, 2047.0, 913.0, 112.0]) / 8418.0
"""Taps of ViSP's derivative filter at offsets -3..3: the derivative at u is ``sum_k VISP_DERIVATIVE[k + 3] I(u + k)``
(``vpImageFilter::derivativeFilterX``). The taps give a unit gain on a ramp (2 (2047 + 2 913 + 3 112) = 8418)."""

GRADIENT_METHODS = ("visp", "scharr", "sobel")
DEFAULT_BORDER = 10


def derivative_gain(wavelength: float | np.ndarray) -> np.ndarray:
    """Gain of ViSP's derivative filter on a sinusoid of ``wavelength`` px relative to the true derivative:
    ``2 sum_k c_k sin(k w) / w`` with ``w = 2 pi / wavelength`` (1 on a ramp)."""
    w = 2.0 * np.pi / np.asarray(wavelength, dtype=np.float64)
    c = VISP_DERIVATIVE[4:]
    return 2.0 * (c[0] * np.sin(w) + c[1] * np.sin(2 * w) + c[2] * np.sin(3 * w)) / w


def _check_image(name: str, I: object) -> np.ndarray:
    # Not as_array: its finiteness test is a BLAS dot product, which OpenBLAS threads for an image and which then
    # cost 20 ms for 160 x 120 pixels on a loaded 2-core machine (np.isfinite: 20 us).
    try:
        a = np.asarray(I, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric (H, W) grey image, got {type(I).__name__}") from exc
    if a.ndim != 2 or a.shape[0] < 7 or a.shape[1] < 7:
        raise ValueError(f"{name} must be a (H, W) grey image with H, W >= 7, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite (it holds NaN or infinite grey levels)")
    return a


@njit(cache=True)
def _visp_gradient(a: np.ndarray, c1: float, c2: float, c3: float, gu: np.ndarray, gv: np.ndarray) -> None:
    """ViSP's filter along u and v (replicated borders) into gu, gv: at each pixel ``0 + c1 d1 + c2 d2 + c3 d3``
    summed in that order, ``d_k = I(+k) - I(-k)`` (the sums of the whole-image expression it replaces, per pixel:
    the same bits)."""
    H, W = a.shape
    for i in range(H):
        for j in range(W):
            su = 0.0
            sv = 0.0
            for k in range(1, 4):
                c = c1 if k == 1 else (c2 if k == 2 else c3)
                su += c * (a[i, min(j + k, W - 1)] - a[i, max(j - k, 0)])
                sv += c * (a[min(i + k, H - 1), j] - a[max(i - k, 0), j])
            gu[i, j] = su
            gv[i, j] = sv


def image_gradient(I: np.ndarray, method: str = "visp") -> tuple[np.ndarray, np.ndarray]:
    """Pixel gradients ``(dI/du, dI/dv)`` of a grey image, grey levels per pixel.

    Args:
        I: (H, W) grey image (any real dtype).
        method: ``"visp"`` (the 7-tap filter :data:`VISP_DERIVATIVE` along one axis, no smoothing across),
            ``"scharr"`` (OpenCV's 3 x 3 Scharr divided by 32) or ``"sobel"`` (OpenCV's 3 x 3 Sobel divided by
            8): each has unit gain on a ramp.

    Returns:
        Two (H, W) float64 arrays. Values within 3 px (``"visp"``) or 1 px of the edge use replicated borders and
        are not derivatives: drop them (:class:`LuminanceFeature` drops a ``border``).
    """
    method = check_choice("method", method, GRADIENT_METHODS)
    a = _check_image("I", I)
    if method == "visp":
        # compiled rather than cv2.filter2D: OpenCV's thread pool made this 1000 times slower (0.1 s for a
        # 160 x 120 image) on a loaded 2-core machine
        gu, gv = np.empty(a.shape), np.empty(a.shape)
        _visp_gradient(np.ascontiguousarray(a), float(VISP_DERIVATIVE[4]), float(VISP_DERIVATIVE[5]),
                       float(VISP_DERIVATIVE[6]), gu, gv)
        return gu, gv
    if method == "scharr":
        gu = cv2.Scharr(a, cv2.CV_64F, 1, 0, scale=1.0 / 32.0, borderType=cv2.BORDER_REPLICATE)
        gv = cv2.Scharr(a, cv2.CV_64F, 0, 1, scale=1.0 / 32.0, borderType=cv2.BORDER_REPLICATE)
        return gu, gv
    gu = cv2.Sobel(a, cv2.CV_64F, 1, 0, ksize=3, scale=1.0 / 8.0, borderType=cv2.BORDER_REPLICATE)
    gv = cv2.Sobel(a, cv2.CV_64F, 0, 1, ksize=3, scale=1.0 / 8.0, borderType=cv2.BORDER_REPLICATE)
    return gu, gv


def luminance_interaction(Ix: np.ndarray, Iy: np.ndarray, x: np.ndarray, y: np.ndarray,
                          Z: float | np.ndarray) -> np.ndarray:
    """Interaction matrix of the luminance of N pixels, ``dI/dt = L u``.

    Args:
        Ix, Iy: (N,) image gradients in normalized coordinates (pixel gradient times fx, fy).
        x, y: (N,) normalized coordinates of the pixels.
        Z: depth of the points the pixels see, m: a scalar (ViSP's constant depth) or (N,).

    Returns:
        (N, 6) rows ``[I_x/Z, I_y/Z, -(x I_x + y I_y)/Z, -x y I_x - (1 + y^2) I_y, (1 + x^2) I_x + x y I_y,
        x I_y - y I_x]``, twist order (v, w) in the camera frame.
    """
    Ix, Iy, x, y = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (Ix, Iy, x, y))
    n = Ix.size
    if not (Iy.size == x.size == y.size == n):
        raise ValueError(f"Ix, Iy, x, y must have the same length, got {Ix.size}, {Iy.size}, {x.size}, {y.size}")
    Zarr = np.asarray(Z, dtype=np.float64)
    if Zarr.ndim and Zarr.size != n:
        raise ValueError(f"Z must be a scalar or have shape ({n},), got shape {Zarr.shape}")
    if not np.all(np.isfinite(Zarr)) or np.any(Zarr <= 0.0):
        raise ValueError("Z must be finite and > 0 (points in front of the camera)")
    iz = 1.0 / Zarr.reshape(-1) if Zarr.ndim else np.array([1.0 / float(Zarr)])
    L = np.empty((n, 6))
    _luminance_rows(np.ascontiguousarray(Ix), np.ascontiguousarray(Iy), np.ascontiguousarray(x),
                    np.ascontiguousarray(y), np.ascontiguousarray(iz), L)
    return L


@njit(cache=True)
def _luminance_rows(Ix: np.ndarray, Iy: np.ndarray, x: np.ndarray, y: np.ndarray, iz: np.ndarray,
                    L: np.ndarray) -> None:
    """The rows of :func:`luminance_interaction` into L (N, 6), iz the inverse depths (N,) or one for all (1,): per
    row the operations of the column expressions ``Ix iz``, ``Iy iz``, ``-(x Ix + y Iy) iz``, ``-x y Ix - (1 + y^2)
    Iy``, ``(1 + x^2) Ix + x y Iy``, ``x Iy - y Ix`` in their order (the same bits as on whole columns)."""
    one = iz.shape[0] == 1
    for k in range(L.shape[0]):
        z = iz[0] if one else iz[k]
        ix, iy, xk, yk = Ix[k], Iy[k], x[k], y[k]
        L[k, 0] = ix * z
        L[k, 1] = iy * z
        L[k, 2] = -(xk * ix + yk * iy) * z
        L[k, 3] = -xk * yk * ix - (1.0 + yk * yk) * iy
        L[k, 4] = (1.0 + xk * xk) * ix + xk * yk * iy
        L[k, 5] = xk * iy - yk * ix


def normalize_intensities(s: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Zero-mean normalised intensities ``(s - m) / sigma`` of a feature vector (N,), with m and sigma."""
    s = np.asarray(s, dtype=np.float64)
    m = float(s.mean())
    sd = float(s.std())
    if sd <= 1e-9:
        raise ValueError("the image has no contrast (standard deviation 0): normalised intensities are undefined")
    return (s - m) / sd, m, sd


def normalized_interaction(L: np.ndarray, n: np.ndarray, sigma: float) -> np.ndarray:
    """Interaction matrix (N, 6) of the normalised intensities ``n = (I - m) / sigma`` from that of I (N, 6):
    ``(L - mean(L) - n mean(n L)) / sigma`` (derivation in the module docstring)."""
    L = np.asarray(L, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64).reshape(-1, 1)
    return (L - L.mean(axis=0) - n * (n * L).mean(axis=0)) / float(sigma)


@dataclass
class LuminanceFeature:
    """The luminance of the pixels of an image, away from its border, with its interaction matrix.

    Build it from an image with :meth:`from_image`. The pixel set is fixed by the camera and ``border``: rows
    ``border .. H - border - 1`` and columns ``border .. W - border - 1``, in row-major order.

    Attributes:
        camera: the camera of the image (its size and intrinsics).
        border: pixels dropped at each edge.
        normalized: the feature is ``(I - m) / sigma`` instead of I.
        s: (N,) the feature (grey levels, or normalised intensities).
        Ix, Iy: (N,) gradients of the feature in normalized coordinates.
        x, y: (N,) normalized coordinates of the pixels.
        mean, std: m and sigma of the raw intensities over the N pixels (std = 1, mean = 0 when not normalised).
        method: gradient filter (:func:`image_gradient`).
    """

    camera: PinholeCamera
    border: int
    normalized: bool
    s: np.ndarray
    Ix: np.ndarray
    Iy: np.ndarray
    x: np.ndarray
    y: np.ndarray
    mean: float
    std: float
    method: str

    @classmethod
    def from_image(cls, I: np.ndarray, camera: PinholeCamera, border: int = DEFAULT_BORDER,
                   normalized: bool = False, method: str = "visp") -> LuminanceFeature:
        """The feature of image ``I`` (H, W) taken by ``camera`` (grey levels; size must match the camera)."""
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        a = _check_image("I", I)
        if a.shape != (camera.height, camera.width):
            raise ValueError(f"I must have the camera's shape {(camera.height, camera.width)}, got {a.shape}")
        b = _check_border(border, camera)
        gu, gv = image_gradient(a, method)
        sl = (slice(b, camera.height - b), slice(b, camera.width - b))
        s, m, sd = _intensities(a, b, normalized)
        Ix = camera.fx * gu[sl].reshape(-1)
        Iy = camera.fy * gv[sl].reshape(-1)
        x, y = pixel_grid(camera, b)
        if normalized:
            Ix, Iy = Ix / sd, Iy / sd
        return cls(camera, b, bool(normalized), s, Ix, Iy, x, y, m, sd, method)

    @property
    def size(self) -> int:
        """Number N of pixels (rows of the interaction matrix)."""
        return int(self.s.size)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the pixel set."""
        return self.camera.height - 2 * self.border, self.camera.width - 2 * self.border

    def interaction(self, Z: float | np.ndarray = 1.0) -> np.ndarray:
        """(N, 6) interaction matrix of the feature for the depth ``Z``: a scalar (ViSP's constant depth), an
        (N,) array or the camera's full (H, W) depth map (cropped to the pixel set)."""
        Zarr = np.asarray(Z, dtype=np.float64)
        if Zarr.shape == (self.camera.height, self.camera.width):
            b = self.border
            Zarr = Zarr[b:self.camera.height - b, b:self.camera.width - b].reshape(-1)
        if self.normalized:
            # Ix, Iy hold the gradients of n = (I - m)/sigma, i.e. those of I over sigma: rebuild L_I first.
            L = luminance_interaction(self.Ix * self.std, self.Iy * self.std, self.x, self.y, Zarr)
            return normalized_interaction(L, self.s, self.std)
        return luminance_interaction(self.Ix, self.Iy, self.x, self.y, Zarr)

    def error(self, desired: LuminanceFeature) -> np.ndarray:
        """(N,) ``s - s*`` against the feature of the desired image (same camera, border and normalisation)."""
        if (desired.camera != self.camera or desired.border != self.border
                or desired.normalized != self.normalized):
            raise ValueError("desired must be a LuminanceFeature of the same camera, border and normalisation")
        return self.s - desired.s


def _intensities(a: np.ndarray, border: int, normalized: bool) -> tuple[np.ndarray, float, float]:
    """``(s (N,), m, sigma)`` of a checked image: the grey levels of the pixel set, normalised when asked."""
    H, W = a.shape
    s = a[border:H - border, border:W - border].reshape(-1)
    if normalized:
        return normalize_intensities(s)
    return s, 0.0, 1.0


def feature_intensities(I: np.ndarray, camera: PinholeCamera, border: int = DEFAULT_BORDER,
                        normalized: bool = False) -> np.ndarray:
    """The feature ``s`` (N,) of :meth:`LuminanceFeature.from_image` alone (no gradients): what a law whose
    interaction matrix is computed at the desired image needs of the current one (the same values)."""
    if not isinstance(camera, PinholeCamera):
        raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
    a = _check_image("I", I)
    if a.shape != (camera.height, camera.width):
        raise ValueError(f"I must have the camera's shape {(camera.height, camera.width)}, got {a.shape}")
    return _intensities(a, _check_border(border, camera), normalized)[0]


def _check_border(border: object, camera: PinholeCamera) -> int:
    # at least the derivative filter's half width (3), and 2 border < min(width, height) - 1: pixels are left.
    return check_int("border", border, minimum=3, maximum=(min(camera.width, camera.height) - 2) // 2)


def pixel_grid(camera: PinholeCamera, border: int = DEFAULT_BORDER) -> tuple[np.ndarray, np.ndarray]:
    """Normalized coordinates (N,), (N,) of the pixels of :class:`LuminanceFeature` (row-major)."""
    b = _check_border(border, camera)
    u = (np.arange(b, camera.width - b, dtype=np.float64) - camera.cx) / camera.fx
    v = (np.arange(b, camera.height - b, dtype=np.float64) - camera.cy) / camera.fy
    X, Y = np.meshgrid(u, v)
    return X.reshape(-1), Y.reshape(-1)
