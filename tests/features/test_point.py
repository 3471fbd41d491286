import numpy as np
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.features import (
    FeaturePoints,
    pixel_point_interaction,
    point_features,
    point_interaction,
    polar_point,
    polar_point_interaction,
)

SEEDS = range(6)


def random_points(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.5, 0.5, n), rng.uniform(0.4, 2.5, n)])


def test_point_interaction_at_principal_point_has_known_structure():
    Z = 0.8
    L = point_interaction(0.0, 0.0, Z)
    expected = np.array([[-1 / Z, 0, 0, 0, -1, 0], [0, -1 / Z, 0, 1, 0, 0]])
    np.testing.assert_array_equal(L, expected)


def test_point_interaction_matches_the_closed_form_entry_by_entry():
    x, y, Z = 0.3, -0.2, 1.7
    expected = np.array([
        [-1 / Z, 0, x / Z, x * y, -(1 + x * x), y],
        [0, -1 / Z, y / Z, 1 + y * y, -x * y, -x],
    ])
    np.testing.assert_allclose(point_interaction(x, y, Z), expected, rtol=0, atol=1e-15)


def test_stacking_of_n_points_is_row_by_row():
    rng = np.random.default_rng(3)
    P = random_points(rng, 5)
    x, y, Z = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2], P[:, 2]
    L = point_interaction(x, y, Z)
    assert L.shape == (10, 6)
    for k in range(5):
        np.testing.assert_array_equal(L[2 * k:2 * k + 2], point_interaction(x[k], y[k], Z[k]))
    assert point_interaction(x[:1], y[:1], Z[:1]).shape == (2, 6)


@pytest.mark.parametrize("seed", SEEDS)
def test_point_interaction_matches_finite_differences(fd, seed):
    rng = np.random.default_rng(seed)
    P = random_points(rng, 4)
    s = point_features(P)
    L = point_interaction(s[0::2], s[1::2], P[:, 2])
    fd.assert_matches(lambda M: point_features(fd.move_points(P, M)), L)


def test_finite_difference_check_catches_one_wrong_sign_or_factor_two(fd):
    rng = np.random.default_rng(11)
    P = random_points(rng, 3)
    s = point_features(P)
    L = point_interaction(s[0::2], s[1::2], P[:, 2])
    feature = lambda M: point_features(fd.move_points(P, M))  # noqa: E731
    for r, c in [(0, 2), (3, 4), (5, 5)]:
        for wrong in (-L[r, c], 2 * L[r, c]):
            bad = L.copy()
            bad[r, c] = wrong
            assert fd.column_errors(fd.numeric(feature), bad).max() > 100 * fd.tol


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_pixel_interaction_matches_finite_differences_of_projected_pixels(fd, seed):
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(fx=500.0, fy=450.0, cx=310.0, cy=250.0, width=640, height=480)
    P = random_points(rng, 3)
    uv = cam.project(P).pixels
    L = pixel_point_interaction(uv[:, 0], uv[:, 1], P[:, 2], cam)
    xy = P[:, :2] / P[:, 2:]
    scale = np.tile([500.0, 450.0], 3)[:, None]
    np.testing.assert_allclose(L, scale * point_interaction(xy[:, 0], xy[:, 1], P[:, 2]), rtol=1e-12)
    fd.assert_matches(lambda M: cam.project(fd.move_points(P, M)).pixels.reshape(-1), L)


@pytest.mark.parametrize("seed", SEEDS)
def test_polar_point_interaction_matches_finite_differences(fd, seed):
    rng = np.random.default_rng(seed)
    P = random_points(rng, 3)

    def feature(M):
        Q = fd.move_points(P, M)
        rho, theta = polar_point(Q[:, 0] / Q[:, 2], Q[:, 1] / Q[:, 2])
        return np.column_stack([rho, theta]).reshape(-1)

    rho, theta = polar_point(P[:, 0] / P[:, 2], P[:, 1] / P[:, 2])
    L = polar_point_interaction(rho, theta, P[:, 2])
    assert L.shape == (6, 6)
    fd.assert_matches(feature, L, angles=(1, 3, 5))


def test_polar_point_values():
    rho, theta = polar_point(np.array([0.0, -1.0]), np.array([2.0, 0.0]))
    np.testing.assert_allclose(rho, [2.0, 1.0])
    np.testing.assert_allclose(theta, [np.pi / 2, np.pi])


def test_feature_points_object():
    P = np.array([[0.1, 0.2, 1.0], [-0.3, 0.1, 2.0]])
    f = FeaturePoints.from_points(P)
    np.testing.assert_allclose(f.s, [0.1, 0.2, -0.15, 0.05])
    np.testing.assert_array_equal(f.interaction([1.0, 2.0]), point_interaction(f.xy[:, 0], f.xy[:, 1], [1.0, 2.0]))
    np.testing.assert_array_equal(f.interaction(1.5), point_interaction(f.xy[:, 0], f.xy[:, 1], [1.5, 1.5]))
    target = FeaturePoints(np.zeros((2, 2)))
    np.testing.assert_allclose(f.error(target), f.s)
    np.testing.assert_allclose(f.error(np.ones(4)), f.s - 1.0)
    cam = PinholeCamera.default()
    g = FeaturePoints.from_pixels(cam.normalized_to_pixel(f.xy), cam)
    np.testing.assert_allclose(g.xy, f.xy, atol=1e-12)
    with pytest.raises(ValueError, match="depth"):
        f.interaction([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="depth"):
        f.interaction([1.0, -2.0])
    with pytest.raises(ValueError, match="s_star"):
        f.error(np.ones(3))
    with pytest.raises(ValueError, match="xy"):
        FeaturePoints(np.ones((3, 3)))
    with pytest.raises(ValueError, match="xy"):
        FeaturePoints(np.array([[np.nan, 0.0]]))


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((np.nan, 0.0, 1.0), "x"),
        ((0.0, np.inf, 1.0), "y"),
        ((0.0, 0.0, np.nan), "Z"),
        ((0.0, 0.0, 0.0), "Z"),
        ((0.0, 0.0, -1.0), "Z"),
        ((np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 1.0])), "Z"),
        ((np.zeros(3), np.zeros(2), np.ones(3)), "y"),
        ((np.zeros(3), np.zeros(3), np.ones(4)), "Z"),
        ((np.zeros((3, 2)), np.zeros(3), np.ones(3)), "x"),
        (("a", 0.0, 1.0), "x"),
    ],
)
def test_point_interaction_rejects_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        point_interaction(*args)


def test_other_point_functions_reject_bad_input():
    cam = PinholeCamera.default()
    with pytest.raises(ValueError, match="rho"):
        polar_point_interaction(0.0, 0.3, 1.0)
    with pytest.raises(ValueError, match="Z"):
        polar_point_interaction(0.1, 0.3, -1.0)
    with pytest.raises(ValueError, match="theta"):
        polar_point_interaction(np.ones(2), np.ones(3), np.ones(2))
    with pytest.raises(ValueError, match="camera"):
        pixel_point_interaction(1.0, 2.0, 1.0, camera=None)
    with pytest.raises(ValueError, match="v"):
        pixel_point_interaction(np.ones(2), np.ones(3), np.ones(2), cam)
    with pytest.raises(ValueError, match="cP"):
        point_features(np.ones((2, 2)))
    with pytest.raises(ValueError, match="Z"):
        point_features(np.array([[0.0, 0.0, -1.0]]))
