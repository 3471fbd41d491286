"""PinholeCamera's PyBullet matrices against TinyRenderer: rendered sphere centroids and depths vs the model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.sim import Simulation

# Camera-frame sphere centres (m): on the axis, and off-centre in every quadrant, 0.7 to 1.0 m away.
POSITIONS = [(0.0, 0.0, 0.7), (0.2, 0.1, 0.9), (-0.25, 0.15, 0.8), (0.3, -0.2, 1.0), (-0.1, -0.25, 0.75)]
# Image size and a sphere radius giving a blob of a few pixels of radius at that size.
SIZES = [(84, 84, 0.04), (320, 240, 0.015), (640, 480, 0.01)]


def cameras(width: int, height: int) -> list[PinholeCamera]:
    base = PinholeCamera.from_fov(width, height, 60.0)
    off = PinholeCamera(fx=base.fx, fy=1.05 * base.fy, cx=0.42 * width, cy=0.58 * height, width=width, height=height)
    return [base, off]


def red_centroid(rgb: np.ndarray) -> tuple[np.ndarray, float]:
    mask = ((rgb[:, :, 0] > 120) & (rgb[:, :, 1] < 60) & (rgb[:, :, 2] < 60)).astype(np.uint8)
    m = cv2.moments(mask, binaryImage=True)
    assert m["m00"] > 0, "the marker is not in the image"
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]), m["m00"]


def sphere_ellipse_centre(camera: PinholeCamera, c: np.ndarray, R: float) -> np.ndarray:
    """Pixel centre of the exact image of a sphere: the conic m^T (c c^T - (|c|^2 - R^2) I) m = 0."""
    C = np.outer(c, c) - (c @ c - R * R) * np.eye(3)
    return camera.normalized_to_pixel(np.linalg.solve(C[:2, :2], -C[:2, 2]))


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    yield s
    s.close()


@pytest.mark.parametrize("width,height,radius", SIZES)
def test_sphere_centroid_matches_projection(sim: Simulation, width: int, height: int, radius: float) -> None:
    worst = 0.0
    for camera in cameras(width, height):
        for cP in POSITIONS:
            cP = np.array(cP)
            sim.clear_targets()
            sim.add_sphere("s", cP, radius, rgba=(1.0, 0.0, 0.0, 1.0))
            uv, _ = red_centroid(sim.render(camera, np.eye(4)))
            projected = camera.project(cP).pixels
            # The exact image of a sphere is an ellipse whose centre is pushed outwards by a tiny amount.
            assert np.linalg.norm(sphere_ellipse_centre(camera, cP, radius) - projected) < 0.15
            worst = max(worst, float(np.linalg.norm(uv - projected)))
    assert worst < 0.5, f"worst centroid error {worst:.3f} px"


def test_render_is_consistent_for_any_camera_pose(sim: Simulation) -> None:
    """The same camera-frame geometry seen from a generic world pose renders the same image."""
    camera = PinholeCamera.from_fov(320, 240, 60.0)
    wMc = np.eye(4)
    wMc[:3, :3] = cv2.Rodrigues(np.array([0.4, -1.1, 2.0]))[0]
    wMc[:3, 3] = (0.3, -0.7, 1.2)
    cP = np.array([0.15, -0.1, 0.8])
    sim.clear_targets()
    sim.add_sphere("s", (wMc @ np.append(cP, 1.0))[:3], 0.015, rgba=(1.0, 0.0, 0.0, 1.0))
    uv, _ = red_centroid(sim.render(camera, wMc))
    assert np.linalg.norm(uv - camera.project(cP).pixels) < 0.5


def test_metric_depth_at_marker_centre(sim: Simulation) -> None:
    camera = PinholeCamera.from_fov(320, 240, 60.0)
    R = 0.03
    for cP in POSITIONS:
        cP = np.array(cP)
        sim.clear_targets()
        sim.add_sphere("s", cP, R, rgba=(1.0, 0.0, 0.0, 1.0))
        rgb, depth = sim.render(camera, np.eye(4), depth=True)
        assert depth.shape == (240, 320) and depth.dtype == np.float64
        u, v = np.round(camera.project(cP).pixels).astype(int)
        # The ray through that pixel meets the sphere at distance |c| - R (to first order); its Z is below:
        ray = np.array([*camera.pixel_to_normalized(np.array([u, v], dtype=float)), 1.0])
        ray /= np.linalg.norm(ray)
        b = ray @ cP
        s = b - np.sqrt(b * b - (cP @ cP - R * R))
        assert abs(depth[v, u] - s * ray[2]) < 3e-3
        assert abs(depth[v, u] - cP[2]) < R + 3e-3
        # Background reads the far plane.
        assert depth[0, 0] == pytest.approx(sim.render_far)
        assert np.all(rgb[0, 0] == 255)


def test_depth_of_a_fronto_parallel_plane_is_exact(sim: Simulation) -> None:
    camera = PinholeCamera.from_fov(160, 120, 60.0)
    wMo = np.diag([1.0, -1.0, -1.0, 1.0])  # plane normal +z_o towards the camera at the origin
    wMo[2, 3] = 0.9
    sim.clear_targets()
    sim.add_plane("p", wMo, size=(1.5, 1.5))
    _, depth = sim.render(camera, np.eye(4), depth=True)
    # The plate's top face is PLATE_GAP (0.5 mm) behind the plane z_o = 0.
    np.testing.assert_allclose(depth[20:100, 20:140], 0.9005, atol=5e-4)
