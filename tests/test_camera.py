import math

import numpy as np
import pytest

from vsenvs.camera import DEFAULT_FOV_Y_DEG, DEFAULT_HEIGHT, DEFAULT_WIDTH, PinholeCamera, gl_view_matrix
from vsenvs.geometry import exp_se3, inverse


def test_default_camera_documented_numbers():
    cam = PinholeCamera.default()
    assert (cam.width, cam.height) == (DEFAULT_WIDTH, DEFAULT_HEIGHT) == (640, 480)
    assert np.isclose(cam.fx, 415.692, atol=5e-4) and cam.fx == cam.fy
    assert np.isclose(cam.fx, 240.0 / math.tan(math.radians(30.0)))
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    assert np.isclose(math.degrees(cam.fov_y), DEFAULT_FOV_Y_DEG)
    np.testing.assert_allclose(cam.K, [[cam.fx, 0, 319.5], [0, cam.fy, 239.5], [0, 0, 1]])


def test_from_K_and_scaled():
    cam = PinholeCamera(fx=500.0, fy=480.0, cx=300.0, cy=260.0, width=640, height=480)
    assert PinholeCamera.from_K(cam.K, 640, 480) == cam
    half = cam.scaled(320, 240)
    assert np.isclose(half.fov_y, cam.fov_y)
    np.testing.assert_allclose(half.normalized_bounds(), cam.normalized_bounds())
    assert (half.fx, half.cx) == (250.0, 149.75)


def test_projection_and_pixel_conversions_round_trip():
    cam = PinholeCamera(fx=500.0, fy=480.0, cx=300.0, cy=260.0, width=640, height=480)
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20), rng.uniform(0.5, 3, 20)])
    proj = cam.project(P)
    np.testing.assert_allclose(proj.normalized, P[:, :2] / P[:, 2:])
    homog = (cam.K @ P.T).T
    np.testing.assert_allclose(proj.pixels, homog[:, :2] / homog[:, 2:])
    np.testing.assert_allclose(proj.depth, P[:, 2])
    np.testing.assert_allclose(cam.pixel_to_normalized(proj.pixels), proj.normalized, atol=1e-14)
    np.testing.assert_allclose(cam.normalized_to_pixel(proj.normalized), proj.pixels, atol=1e-10)
    np.testing.assert_array_equal(proj.in_image, cam.in_image(proj.pixels))
    single = cam.project(P[0])
    assert single.normalized.shape == (2,) and single.depth.shape == ()
    np.testing.assert_allclose(single.pixels, proj.pixels[0])


def test_points_behind_the_camera_are_not_in_the_image():
    cam = PinholeCamera.default()
    proj = cam.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    assert np.all(np.isnan(proj.normalized[:2]))
    np.testing.assert_array_equal(proj.in_image, [False, False, True])
    np.testing.assert_allclose(proj.pixels[2], [319.5, 239.5])


def test_in_image_mask_at_the_borders():
    cam = PinholeCamera.default()
    uv = np.array([[-0.5, -0.5], [639.5, 479.5], [-0.51, 100.0], [100.0, 479.51], [320.0, 240.0], [np.nan, 1.0]])
    np.testing.assert_array_equal(cam.in_image(uv), [True, True, False, False, True, False])
    np.testing.assert_array_equal(cam.in_image(uv[:2], margin=1.0), [False, False])
    x_min, x_max, y_min, y_max = cam.normalized_bounds()
    np.testing.assert_allclose(cam.normalized_to_pixel(np.array([[x_min, y_min], [x_max, y_max]])),
                               [[-0.5, -0.5], [639.5, 479.5]])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"fx": 0.0}, "fx"),
        ({"fx": -10.0}, "fx"),
        ({"fy": np.nan}, "fy"),
        ({"cx": np.inf}, "cx"),
        ({"width": 0}, "width"),
        ({"height": -1}, "height"),
        ({"width": 640.0}, "width"),
        ({"width": True}, "width"),
    ],
)
def test_invalid_camera_raises(kwargs, name):
    args = {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480} | kwargs
    with pytest.raises(ValueError, match=name):
        PinholeCamera(**args)


def test_invalid_arguments_of_methods_raise():
    cam = PinholeCamera.default()
    with pytest.raises(ValueError, match="fov_y_deg"):
        PinholeCamera.from_fov(640, 480, 180.0)
    with pytest.raises(ValueError, match="fov_y_deg"):
        PinholeCamera.from_fov(640, 480, 0.0)
    with pytest.raises(ValueError, match="cP"):
        cam.project(np.ones((3, 2)))
    with pytest.raises(ValueError, match="cP"):
        cam.project([np.nan, 0.0, 1.0])
    with pytest.raises(ValueError, match="uv"):
        cam.pixel_to_normalized(np.ones(3))
    with pytest.raises(ValueError, match="xy"):
        cam.normalized_to_pixel(np.ones((2, 3)))
    with pytest.raises(ValueError, match="far"):
        cam.opengl_projection(near=1.0, far=0.5)
    with pytest.raises(ValueError, match="wMc"):
        cam.pybullet_view_matrix(np.eye(3))


def test_opengl_matrices_map_camera_points_to_the_documented_ndc():
    # Documented rule: column u at NDC 2 u/W - 1, row v at NDC 1 - 2 (v + 1)/H, with OpenGL's eye frame = (x, -y, -z).
    cam = PinholeCamera(fx=300.0, fy=310.0, cx=150.0, cy=110.0, width=320, height=240)
    rng = np.random.default_rng(3)
    wMc = exp_se3(rng.normal(size=6))
    view = np.array(cam.pybullet_view_matrix(wMc)).reshape(4, 4).T
    proj = np.array(cam.pybullet_projection_matrix(0.1, 5.0)).reshape(4, 4).T
    cP = np.array([0.2, -0.1, 1.3])
    wP = wMc @ np.append(cP, 1.0)
    eye = view @ wP
    np.testing.assert_allclose(eye[:3], [cP[0], -cP[1], -cP[2]], atol=1e-12)
    clip = proj @ eye
    ndc = clip[:3] / clip[3]
    u, v = cam.project(cP).pixels
    assert np.isclose(ndc[0], 2 * u / cam.width - 1)
    assert np.isclose(ndc[1], 1 - 2 * (v + 1) / cam.height)
    d = (ndc[2] + 1) / 2
    assert np.isclose(cam.depth_from_buffer(d, 0.1, 5.0), cP[2])
    np.testing.assert_allclose(cam.depth_from_buffer(np.array([0.0, 1.0]), 0.1, 5.0), [0.1, 5.0])
    np.testing.assert_allclose(inverse(wMc) @ wP, np.append(cP, 1.0), atol=1e-12)


def test_gl_view_matrix_is_the_flipped_inverse_pose_column_major() -> None:
    rng = np.random.default_rng(3)
    for _ in range(10):
        wMc = exp_se3(rng.normal(0.0, 1.0, 6))
        expected = (np.diag([1.0, -1.0, -1.0, 1.0]) @ inverse(wMc)).T.reshape(-1)
        np.testing.assert_allclose(gl_view_matrix(wMc), expected, atol=1e-14)
        np.testing.assert_allclose(PinholeCamera.pybullet_view_matrix(wMc), expected, atol=1e-14)
