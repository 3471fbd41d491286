"""Textured scenes: procedural textures, the texture mapping of TinyRenderer against the analytic re-projection
through K, brightness constancy, depth, boxes, texture reuse and bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.geometry import homogeneous, rotation_about
from vsenvs.sim import RENDERERS, Simulation
from vsenvs.sim.textures import (
    DEFAULT_SCALES,
    TexturedRect,
    box_faces,
    check_texture,
    procedural_texture,
    render_rects,
)

CAM = PinholeCamera(870.0, 870.0, 159.5, 119.5, 320, 240)  # the camera of ViSP's photometric example
OFF_CENTRE = PinholeCamera(420.0, 430.0, 95.3, 50.8, 160, 120)


@pytest.fixture(scope="module", params=RENDERERS)
def scene(request):
    s = Simulation(ground=False, renderer=request.param)
    plane = s.add_textured_plane("plane", np.eye(4))
    yield s, plane
    s.close()


def plane_points(cam: PinholeCamera, cMo: np.ndarray) -> np.ndarray:
    """(H, W, 2) o-frame points (x_o, y_o) where the rays of the pixel centres meet the plane z_o = 0."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1) @ cMo[:3, :3]
    o = -cMo[:3, :3].T @ cMo[:3, 3]
    return (o + (-o[2] / d[..., 2])[..., None] * d)[..., :2]


def shift_px(a: np.ndarray, b: np.ndarray) -> float:
    """Image shift between a and b by phase correlation (Hanning window), px."""
    win = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_64F)
    (dx, dy), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64), win)
    return float(np.hypot(dx, dy))


def test_procedural_texture_seeded_band_limited_statistics():
    a = procedural_texture((0.3, 0.2), seed=3)
    assert a.dtype == np.uint8 and a.shape == (400, 600)
    np.testing.assert_array_equal(a, procedural_texture((0.3, 0.2), seed=3))
    assert np.abs(a.astype(int) - procedural_texture((0.3, 0.2), seed=4)).mean() > 20
    assert abs(a.mean() - 127.5) < 3.0 and abs(a.std() - 40.0) < 2.0
    # Band-limited: the finest octave is a Gaussian of sigma = 2 mm, whose spectrum at the frequency
    # 3 / (2 pi sigma) is exp(-4.5) of its peak; the energy above it is a negligible part of the total.
    win = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_64F)  # the texture is not periodic
    F = np.abs(np.fft.fft2((a - a.mean()) * win)) ** 2
    fy = np.fft.fftfreq(a.shape[0], d=0.0005)[:, None]
    fx = np.fft.fftfreq(a.shape[1], d=0.0005)[None, :]
    high = np.hypot(fx, fy) > 3.0 / (2 * np.pi * DEFAULT_SCALES[0])
    assert F[high].sum() / F.sum() < 1e-3  # measured 1.7e-4 (the uint8 rounding and the window)


@pytest.mark.parametrize("cam", [CAM, OFF_CENTRE], ids=["visp-320x240", "off-centre-160x120"])
@pytest.mark.parametrize("view", ["fronto", "tilted", "back"])
def test_render_matches_texture_reprojected_through_K(scene, cam, view):
    sim, plane = scene
    R = {"fronto": np.eye(3), "tilted": rotation_about(np.array([1.0, 0.3, 0.0]), np.radians(30.0)),
         "back": rotation_about("y", np.pi - 0.2)}[view]
    cMo = homogeneous(R, [0.01, -0.02, 1.0 if view != "tilted" else 0.9])
    I, Z = sim.render_luminance(cam, np.linalg.inv(cMo))
    assert I.shape == Z.shape == (cam.height, cam.width) and I.dtype == np.float64
    I_near, Z_true, mask = plane.render(cam, cMo, "nearest")
    I_lin, _, _ = plane.render(cam, cMo, "linear")
    inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3))) > 0  # the outline's pixels are left out
    assert inner.mean() > 0.9
    # TinyRenderer's lookup is the nearest texel: the render equals that model except at pixels whose centre
    # falls within 0.01 texel of a texel boundary (ties, frequent in fronto-parallel views only); shifting the
    # model's principal point by 0.05 px instead breaks 10 to 23 % of the pixels. Against the continuous
    # (bilinear) texture the render differs by about 1.1 grey levels on average (texture std 40).
    err = np.abs(I - I_near)
    st = plane.rect.texture_coordinates(plane_points(cam, cMo))
    tie = np.any(np.abs(st - np.floor(st) - 0.5) < 0.01, axis=-1)
    assert not np.any((err > 0.5) & inner & ~tie)
    assert err[inner].mean() < 0.2
    assert np.abs(I - I_lin)[inner].mean() < 1.5
    assert shift_px(I_lin, I) < 0.1  # no offset of the image (measured 0.003-0.05 px)
    np.testing.assert_allclose(Z[inner], Z_true[inner], atol=5e-5)  # depth buffer of float precision


def test_brightness_constancy_surface_points_keep_their_grey_level(scene):
    sim, plane = scene
    rng = np.random.default_rng(0)
    xy = rng.uniform([-0.1, -0.07], [0.1, 0.07], size=(400, 2))
    oP = np.column_stack([xy, np.zeros(len(xy))])
    values = []
    for cMo in (homogeneous(np.eye(3), [0.0, 0.0, 1.0]),
                homogeneous(rotation_about(np.array([0.2, 1.0, 0.1]), np.radians(15.0)), [0.05, -0.03, 0.85])):
        I = sim.render_luminance(CAM, np.linalg.inv(cMo), depth=False)
        uv = CAM.project(oP @ cMo[:3, :3].T + cMo[:3, 3]).pixels.astype(np.float32)
        values.append(cv2.remap(I.astype(np.float32), uv[:, :1], uv[:, 1:], cv2.INTER_LINEAR)[:, 0])
    truth = plane.rect.luminance(xy, "linear")
    for v in values:
        assert np.abs(v - truth).mean() < 2.0
    assert np.abs(values[0] - values[1]).mean() < 2.5  # against a texture std of 40 grey levels


@pytest.mark.parametrize("renderer", RENDERERS)
def test_box_in_front_of_plane_render_and_depth_match_the_analytic_scene(renderer):
    with Simulation(ground=False, renderer=renderer) as sim:
        plane = sim.add_textured_plane("plane", np.eye(4), seed=1)
        box = sim.add_textured_box("box", homogeneous(np.eye(3), [0.05, 0.0, -0.1]), (0.1, 0.08, 0.12), seed=2)
        assert len(box.rects) == 6 and not box.rects[0].two_sided
        wMc = np.linalg.inv(homogeneous(rotation_about("x", 0.3), [0.0, 0.0, 1.0]))
        I, Z = sim.render_luminance(CAM, wMc)
        I_true, Z_true = render_rects(CAM, wMc, plane.rects + box.rects, far=sim.render_far)
    box_px = Z_true < 0.95
    assert 0.05 < box_px.mean() < 0.5  # the box covers part of the view
    inner = cv2.erode((np.abs(cv2.Laplacian(Z_true, cv2.CV_64F)) < 1e-3).astype(np.uint8), np.ones((5, 5))) > 0
    assert inner.mean() > 0.8
    assert np.abs(I - I_true)[inner].mean() < 0.05
    np.testing.assert_allclose(Z[inner], Z_true[inner], atol=1e-4)
    assert np.all(Z[box_px & inner] < 0.95) and np.all(Z[~box_px & inner] > 0.95)


def test_box_faces_are_right_handed_and_outward():
    for oMf, size in box_faces((0.1, 0.2, 0.3)):
        R = oMf[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0 and R[:, 2] @ oMf[:3, 3] > 0
        assert np.isclose(abs(R[:, 2] @ oMf[:3, 3]) * 2, [0.1, 0.2, 0.3][int(np.argmax(np.abs(R[:, 2])))])
        assert size.shape == (2,)


def test_one_sided_face_hidden_from_behind():
    rect = TexturedRect.build(np.eye(4), (0.2, 0.2), procedural_texture((0.2, 0.2)), two_sided=False)
    _, _, seen = rect.render(CAM, homogeneous(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.5]))
    _, _, hidden = rect.render(CAM, homogeneous(np.eye(3), [0.0, 0.0, 0.5]))
    assert seen.any() and not hidden.any()


def test_texture_reused_after_clear_and_background_and_colour_luminance():
    with Simulation(ground=False) as sim:
        sim.add_textured_plane("plane", np.eye(4))
        wMc = np.linalg.inv(homogeneous(np.eye(3), [0.0, 0.0, 1.0]))
        I0 = sim.render_luminance(CAM, wMc, depth=False)
        n_textures = len(sim._texture_cache)
        sim.clear_targets()
        sim.add_textured_plane("plane", np.eye(4))
        np.testing.assert_array_equal(sim.render_luminance(CAM, wMc, depth=False), I0)
        assert len(sim._texture_cache) == n_textures
        sim.clear_targets()
        sim.add_sphere("s", [0.0, 0.0, 0.0], 0.05, rgba=(1.0, 0.0, 0.0, 1.0))
        I, Z = sim.render_luminance(CAM, wMc)
        assert I[0, 0] == 255.0 and Z[0, 0] == sim.render_far
        assert abs(I[120, 160] - 0.299 * 255) < 1.0


def test_bad_input():
    with pytest.raises(ValueError, match="size"):
        procedural_texture((0.0, 0.1))
    with pytest.raises(ValueError, match="scales"):
        procedural_texture((0.1, 0.1), scales=(0.0001,))
    with pytest.raises(ValueError, match="texture"):
        check_texture("texture", np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="texture"):
        check_texture("texture", np.full((4, 4), 300.0))
    with Simulation(ground=False) as sim:
        with pytest.raises(ValueError, match="wMf"):
            sim.add_textured_plane("p", np.zeros((4, 4)))
        with pytest.raises(ValueError, match="textures"):
            sim.add_textured_box("b", np.eye(4), textures=[np.zeros((4, 4), np.uint8)])
        with pytest.raises(ValueError, match="interpolation"):
            sim.add_textured_plane("q", np.eye(4), size=(0.1, 0.1)).rect.luminance(np.zeros((1, 2)), "cubic")
