"""Feature measurement shared by the environments: projection of known geometry with pixel noise, and OpenCV
detection of coloured markers and blobs in the rendered image.

Both paths return pixel positions; conversions to normalized coordinates use the environment's ``PinholeCamera``.
"""

from __future__ import annotations

import cv2
import numpy as np

from vsenvs.camera import PinholeCamera

__all__ = ["project_points", "detect_markers", "blob_moments", "marker_mask"]


def project_points(camera: PinholeCamera, cP: np.ndarray, noise_px: float, rng: np.random.Generator,
                   margin: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """Project camera-frame points and add Gaussian pixel noise.

    Args:
        camera: the measuring camera.
        cP: (N, 3) points in the camera frame, metres.
        noise_px: standard deviation of the pixel noise (applied to u and v independently).
        rng: the environment's generator (drawn from only when ``noise_px > 0``).
        margin: pixels from the border under which a point counts as not visible.

    Returns:
        ``(xy (N, 2) normalized, uv (N, 2) pixels, visible)``; visible is True when every point is in front of the
        camera and inside the image by ``margin``.
    """
    proj = camera.project(cP)
    uv = proj.pixels
    if noise_px > 0.0:
        uv = uv + rng.normal(0.0, noise_px, size=uv.shape)
    visible = bool(np.all(proj.depth > 0.0) and np.all(camera.in_image(uv, margin=margin)))
    xy = np.stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy], axis=1)
    return xy, uv, visible


def marker_mask(rgb: np.ndarray, color: tuple[float, float, float]) -> np.ndarray:
    """uint8 mask (0/255) of the pixels of a saturated marker colour.

    ``color`` is RGB in [0, 1] with each channel 0 or 1 (e.g. red (1, 0, 0)): a pixel belongs to the marker when
    its "on" channels exceed 100 and its "off" channels stay below 70, which separates the shaded markers from the
    light background and from markers of the other saturated colours.
    """
    on = np.asarray(color[:3]) > 0.5
    img = rgb[..., :3]
    mask = np.all(img[..., on] > 100, axis=-1) & np.all(img[..., ~on] < 70, axis=-1)
    return mask.astype(np.uint8) * 255


def detect_markers(rgb: np.ndarray, color: tuple[float, float, float], predicted_uv: np.ndarray,
                   min_area: int = 1) -> tuple[np.ndarray, bool]:
    """Centroids of the connected blobs of a marker colour, matched to predicted pixel positions.

    Args:
        rgb: (H, W, 3) uint8 image.
        color: marker colour, RGB in [0, 1].
        predicted_uv: (N, 2) predicted pixel positions, used only to assign each blob to a marker (nearest).
        min_area: blobs smaller than this (pixels) are ignored.

    Returns:
        ``(uv (N, 2), ok)``; ok is False when fewer than N blobs were found or two markers claim the same blob
        (then uv holds NaN for the missing ones).
    """
    mask = marker_mask(rgb, color)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    blobs = centroids[1:][stats[1:, cv2.CC_STAT_AREA] >= min_area]
    N = predicted_uv.shape[0]
    uv = np.full((N, 2), np.nan)
    if blobs.shape[0] < N:
        return uv, False
    d = np.linalg.norm(predicted_uv[:, None, :] - blobs[None, :, :], axis=2)
    choice = np.argmin(d, axis=1)
    if len(set(choice.tolist())) < N:
        return uv, False
    return blobs[choice], True


def blob_moments(rgb: np.ndarray, color: tuple[float, float, float]) -> dict[str, float] | None:
    """Raw spatial moments (pixels) of the pixels of one colour, as ``cv2.moments`` returns them; None if empty."""
    mask = marker_mask(rgb, color)
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] <= 0.0:
        return None
    return m
