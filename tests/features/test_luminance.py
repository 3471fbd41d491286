"""Luminance features: derivative filters against analytic gradients, the interaction row against the point
matrix and ViSP's row, and against finite differences of rendered images under small camera motions; the
normalised variant against finite differences of its definition, and its illumination invariance."""

from __future__ import annotations

import numpy as np
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.features import point_interaction
from vsenvs.features.luminance import (
    VISP_DERIVATIVE,
    LuminanceFeature,
    derivative_gain,
    image_gradient,
    luminance_interaction,
    normalize_intensities,
    normalized_interaction,
    pixel_grid,
)
from vsenvs.geometry import homogeneous, integrate_pose, rotation_about
from vsenvs.sim import RENDERERS, Simulation
from vsenvs.sim.textures import procedural_texture

CAM = PinholeCamera(870.0, 870.0, 159.5, 119.5, 320, 240)  # ViSP's photometric example camera
CAM_SMALL = PinholeCamera(435.0, 435.0, 79.5, 59.5, 160, 120)


def test_visp_filter_taps_and_exact_sinusoid_response():
    np.testing.assert_allclose(VISP_DERIVATIVE, -VISP_DERIVATIVE[::-1])
    assert np.isclose(np.sum(VISP_DERIVATIVE * np.arange(-3, 4)), 1.0)  # unit gain on a ramp
    u, v = np.meshgrid(np.arange(200.0), np.arange(150.0))
    for lam in (8.0, 16.0, 32.0, 64.0):
        w = 2 * np.pi / lam
        I = 100 + 50 * np.sin(w * u + 0.3) + 30 * np.cos(0.5 * w * v)
        gu, gv = image_gradient(I, "visp")
        inner = (slice(3, -3), slice(3, -3))
        np.testing.assert_allclose(gu[inner], (derivative_gain(lam) * 50 * w * np.cos(w * u + 0.3))[inner],
                                   atol=1e-9)
        np.testing.assert_allclose(gv[inner], (-derivative_gain(2 * lam) * 15 * w * np.sin(0.5 * w * v))[inner],
                                   atol=1e-9)
    assert abs(derivative_gain(32.0) - 1) < 0.02 and abs(derivative_gain(64.0) - 1) < 0.005


@pytest.mark.parametrize("method", ["visp", "scharr", "sobel"])
def test_gradients_of_smooth_image_and_ramp(method):
    u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
    ramp = 3.0 + 0.7 * u - 1.3 * v
    gu, gv = image_gradient(ramp, method)
    np.testing.assert_allclose(gu[3:-3, 3:-3], 0.7, atol=1e-9)
    np.testing.assert_allclose(gv[3:-3, 3:-3], -1.3, atol=1e-9)
    s = 15.0  # a smooth Gaussian blob: analytic gradient
    I = 50 + 150 * np.exp(-((u - 77.3) ** 2 + (v - 61.8) ** 2) / (2 * s * s))
    gu, gv = image_gradient(I, method)
    tu = -(u - 77.3) / s**2 * (I - 50)
    tv = -(v - 61.8) / s**2 * (I - 50)
    inner = (slice(5, -5), slice(5, -5))
    err = np.hypot(gu - tu, gv - tv)[inner].max() / np.hypot(tu, tv).max()
    assert err < 0.01, err


def test_interaction_row_is_minus_gradient_times_point_matrix_and_visp_row():
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.3, 0.3, (2, 50))
    Ix, Iy = rng.normal(0, 500, (2, 50))
    Z = rng.uniform(0.5, 2.0, 50)
    L = luminance_interaction(Ix, Iy, x, y, Z)
    Lx = point_interaction(x, y, Z).reshape(50, 2, 6)
    np.testing.assert_allclose(L, -(Ix[:, None] * Lx[:, 0] + Iy[:, None] * Lx[:, 1]), rtol=1e-12, atol=1e-9)
    # vpFeatureLuminance::interaction, written out
    visp = np.column_stack([Ix / Z, Iy / Z, -(x * Ix + y * Iy) / Z, -Ix * x * y - (1 + y * y) * Iy,
                            (1 + x * x) * Ix + Iy * x * y, Iy * x - Ix * y])
    np.testing.assert_allclose(L, visp, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(luminance_interaction(Ix, Iy, x, y, 1.3), luminance_interaction(Ix, Iy, x, y,
                                                                                               np.full(50, 1.3)))


def fd_columns(sim: Simulation, cam: PinholeCamera, wMc: np.ndarray, normalized: bool, px: float = 1.5):
    """Central differences of the feature of rendered images for each unit twist, scaled so that the image
    moves by about ``px`` pixels; returns (N, 6)."""
    # image motion per unit twist component at the image edge: v_x, v_y: fx / Z; v_z: fx |x| / Z; w_x, w_y: fx;
    # w_z: fx |x|
    reach = np.array([1.0, 1.0, 0.3, 1.0, 1.0, 0.2])
    cols = []
    for k in range(6):
        u = np.zeros(6)
        u[k] = 1.0
        dt = px / (cam.fx * reach[k])
        sp = LuminanceFeature.from_image(sim.render_luminance(cam, integrate_pose(wMc, u, dt), depth=False), cam,
                                         normalized=normalized).s
        sm = LuminanceFeature.from_image(sim.render_luminance(cam, integrate_pose(wMc, -u, dt), depth=False), cam,
                                         normalized=normalized).s
        cols.append((sp - sm) / (2 * dt))
    return np.column_stack(cols)


@pytest.fixture(scope="module", params=RENDERERS)
def plane_sim(request):
    with Simulation(ground=False, renderer=request.param) as sim:
        sim.add_textured_plane("plane", np.eye(4))
        yield sim


@pytest.mark.parametrize("normalized", [False, True], ids=["raw", "normalized"])
@pytest.mark.parametrize("view", ["fronto-constant-Z", "tilted-depth-map"])
def test_interaction_against_rendered_finite_differences(plane_sim, view, normalized):
    tilted = view.startswith("tilted")
    R = rotation_about(np.array([1.0, 0.3, 0.0]), np.radians(25.0)) if tilted else np.eye(3)
    wMc = np.linalg.inv(homogeneous(R, [0.01, -0.02, 1.0]))
    I, Z = plane_sim.render_luminance(CAM, wMc)
    feat = LuminanceFeature.from_image(I, CAM, normalized=normalized)
    L = feat.interaction(Z if tilted else 1.0)
    fd = fd_columns(plane_sim, CAM, wMc, normalized)
    # Measured at 320 x 240 for motions of 1.5 px: correlation 0.995-0.997 and relative error 0.08-0.10 for
    # v_x, v_y, w_x, w_y; 0.96-0.98 and 0.22-0.30 for v_z and w_z, whose image motion vanishes at the centre
    # (the nearest-texel render and the derivative filter's smoothing of the finest texture).
    for k in range(6):
        corr = np.corrcoef(fd[:, k], L[:, k])[0, 1]
        rel = np.linalg.norm(fd[:, k] - L[:, k]) / np.linalg.norm(fd[:, k])
        assert corr > 0.94 and rel < 0.4, (k, corr, rel)
    # a combined motion
    u = np.array([0.02, -0.01, 0.03, 0.02, -0.015, 0.05])
    dt = 0.05
    sp = LuminanceFeature.from_image(plane_sim.render_luminance(CAM, integrate_pose(wMc, u, dt), depth=False), CAM,
                                     normalized=normalized).s
    sm = LuminanceFeature.from_image(plane_sim.render_luminance(CAM, integrate_pose(wMc, -u, dt), depth=False), CAM,
                                     normalized=normalized).s
    d = (sp - sm) / (2 * dt)
    assert np.corrcoef(d, L @ u)[0, 1] > 0.97
    assert np.linalg.norm(d - L @ u) / np.linalg.norm(d) < 0.25


def test_interaction_rendered_small_camera_coarser_texture():
    """At 160 x 120 (pixels of 2.3 mm at 1 m) a texture whose finest scale is 4 mm behaves as the default one at
    320 x 240."""
    with Simulation(ground=False) as sim:
        sim.add_textured_plane("plane", np.eye(4), texture=procedural_texture(
            (0.6, 0.43), scales=(0.004, 0.008, 0.016, 0.032, 0.064)))
        wMc = np.linalg.inv(homogeneous(np.eye(3), [0.0, 0.0, 1.0]))
        L = LuminanceFeature.from_image(sim.render_luminance(CAM_SMALL, wMc, depth=False), CAM_SMALL).interaction()
        fd = fd_columns(sim, CAM_SMALL, wMc, False)
    for k in range(6):
        assert np.corrcoef(fd[:, k], L[:, k])[0, 1] > 0.94


def test_normalized_interaction_matches_finite_differences_of_its_definition():
    """If I moves exactly as I(t) = I0 + t L u, the normalised intensities move as L_n u (to O(t^2))."""
    rng = np.random.default_rng(2)
    I0 = rng.uniform(20, 230, 500)
    L = rng.normal(0, 300, (500, 6))
    u = rng.normal(0, 0.1, 6)
    n0, _, sd = normalize_intensities(I0)
    Ln = normalized_interaction(L, n0, sd)
    h = 1e-5
    fd = (normalize_intensities(I0 + h * L @ u)[0] - normalize_intensities(I0 - h * L @ u)[0]) / (2 * h)
    np.testing.assert_allclose(Ln @ u, fd, rtol=1e-6, atol=1e-8)
    # the normalised feature has zero mean and unit variance whatever the motion: its velocity is orthogonal
    # to 1 and to n
    assert abs(Ln.sum(axis=0) @ u) < 1e-9 and abs(n0 @ Ln @ u) < 1e-7


def test_normalized_feature_invariant_to_affine_illumination(plane_sim):
    I = plane_sim.render_luminance(CAM, np.linalg.inv(homogeneous(np.eye(3), [0.0, 0.0, 1.0])), depth=False)
    a = LuminanceFeature.from_image(I, CAM, normalized=True)
    b = LuminanceFeature.from_image(0.6 * I + 40.0, CAM, normalized=True)
    np.testing.assert_allclose(a.s, b.s, atol=1e-10)
    np.testing.assert_allclose(a.interaction(), b.interaction(), rtol=1e-9, atol=1e-9)
    raw = LuminanceFeature.from_image(I, CAM)
    assert np.abs(LuminanceFeature.from_image(0.6 * I + 40.0, CAM).error(raw)).mean() > 10
    assert a.size == (240 - 20) * (320 - 20) and a.shape == (220, 300)


def test_pixel_grid_and_border():
    x, y = pixel_grid(CAM, 10)
    assert x.size == 220 * 300
    assert np.isclose(x[0], (10 - 159.5) / 870) and np.isclose(y[-1], (229 - 119.5) / 870)


def test_bad_input():
    I = np.zeros((120, 160))
    with pytest.raises(ValueError, match="method"):
        image_gradient(I, "prewitt")
    with pytest.raises(ValueError, match="I must"):
        image_gradient(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="shape"):
        LuminanceFeature.from_image(I, CAM)
    with pytest.raises(ValueError, match="border"):
        LuminanceFeature.from_image(I, CAM_SMALL, border=2)
    with pytest.raises(ValueError, match="contrast"):
        LuminanceFeature.from_image(I, CAM_SMALL, normalized=True)
    with pytest.raises(ValueError, match="Z"):
        LuminanceFeature.from_image(I + np.arange(160.0), CAM_SMALL).interaction(-1.0)
    with pytest.raises(ValueError, match="Z"):
        luminance_interaction(np.ones(3), np.ones(3), np.ones(3), np.ones(3), np.ones(2))
    f = LuminanceFeature.from_image(I + np.arange(160.0), CAM_SMALL)
    with pytest.raises(ValueError, match="desired"):
        f.error(LuminanceFeature.from_image(I + np.arange(160.0), CAM_SMALL, border=12))


def _visp_gradient_by_slices(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ViSP's filter as whole-image numpy slices of the edge-padded image (the compiled filter's reference)."""
    p = np.pad(a, 3, mode="edge")
    H, W = a.shape
    gu, gv = np.zeros((H, W)), np.zeros((H, W))
    for k in (1, 2, 3):
        c = VISP_DERIVATIVE[3 + k]
        gu += c * (p[3:3 + H, 3 + k:3 + k + W] - p[3:3 + H, 3 - k:3 - k + W])
        gv += c * (p[3 + k:3 + k + H, 3:3 + W] - p[3 - k:3 - k + H, 3:3 + W])
    return gu, gv


@pytest.mark.parametrize("shape", [(120, 160), (84, 84), (7, 9)])
def test_compiled_visp_filter_equals_the_slice_expression_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    for image in (rng.random(shape) * 255.0, np.round(rng.random(shape) * 255.0), np.zeros(shape)):
        gu, gv = image_gradient(image)
        ru, rv = _visp_gradient_by_slices(image)
        assert np.array_equal(gu, ru) and np.array_equal(gv, rv)
        assert np.array_equal(np.signbit(gu), np.signbit(ru))  # the zeros too


@pytest.mark.parametrize("normalized", [False, True])
def test_feature_intensities_are_the_features_values(normalized):
    from vsenvs.features.luminance import feature_intensities

    image = np.random.default_rng(3).random((CAM_SMALL.height, CAM_SMALL.width)) * 255.0
    s = feature_intensities(image, CAM_SMALL, 5, normalized)
    assert np.array_equal(s, LuminanceFeature.from_image(image, CAM_SMALL, 5, normalized).s)
    with pytest.raises(ValueError, match="camera's shape"):
        feature_intensities(image[:-1], CAM_SMALL, 5, normalized)


@pytest.mark.parametrize("depth", ["scalar", "array"])
def test_compiled_interaction_rows_equal_the_column_expressions_bit_for_bit(depth):
    rng = np.random.default_rng(11)
    n = 2000
    Ix, Iy, x, y = (rng.normal(size=n) * 50.0 for _ in range(4))
    Ix[0], x[1] = 0.0, 0.0
    Z = 0.8 if depth == "scalar" else rng.random(n) + 0.5
    iz = 1.0 / Z
    expected = np.column_stack([Ix * iz, Iy * iz, -(x * Ix + y * Iy) * iz, -x * y * Ix - (1.0 + y * y) * Iy,
                                (1.0 + x * x) * Ix + x * y * Iy, x * Iy - y * Ix])
    L = luminance_interaction(Ix, Iy, x, y, Z)
    assert np.array_equal(L, expected) and np.array_equal(np.signbit(L), np.signbit(expected))
