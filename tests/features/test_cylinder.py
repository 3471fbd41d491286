import numpy as np
import pytest

from vsenvs.features import (
    cylinder_feature,
    cylinder_interaction,
    cylinder_limb_lines,
    cylinder_limb_plane,
    cylinder_lines_interaction,
    line_interaction,
)

SEEDS = range(6)


def random_cylinder(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    X0 = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(1.0, 2.0)])
    a = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-0.3, 0.3)])
    return X0, a / np.linalg.norm(a), float(rng.uniform(0.05, 0.25))


def test_vertical_cylinder_in_front_of_the_camera():
    Z, R = 2.0, 0.3
    lines = cylinder_limb_lines([0.0, 5.0, Z], [0.0, 1.0, 0.0], R)
    x_edge = R / np.sqrt(Z**2 - R**2)
    xs = sorted(lines[2 * k] * np.cos(lines[2 * k + 1]) for k in range(2))  # x = rho cos(theta) on y = 0
    np.testing.assert_allclose(xs, [-x_edge, x_edge])
    for k in range(2):
        assert np.isclose(abs(np.cos(lines[2 * k + 1])), 1.0)
    np.testing.assert_allclose(cylinder_limb_plane([0.0, 5.0, Z], [0.0, 1.0, 0.0], R), [0, 0, Z, -(Z**2 - R**2)])
    np.testing.assert_allclose(cylinder_feature([0.0, 5.0, Z], [0.0, 2.0, 0.0], R), [0.0, 0.0, Z / R])


@pytest.mark.parametrize("seed", SEEDS)
def test_limb_lines_are_tangent_and_their_generatrices_lie_on_the_limb_plane(seed):
    X0, a, R = random_cylinder(np.random.default_rng(seed))
    lines = cylinder_limb_lines(X0, a, R)
    plane = cylinder_limb_plane(X0, a, R)
    p = X0 - (a @ X0) * a
    normals = []
    for k in range(2):
        rho, theta = lines[2 * k], lines[2 * k + 1]
        n = np.array([np.cos(theta), np.sin(theta), -rho])
        n /= np.linalg.norm(n)
        normals.append(n)
        assert abs(n @ a) < 1e-12  # the plane through the camera centre and the image line contains the axis direction
        assert np.isclose(abs(n @ X0), R)  # ... and is at distance R from the axis: tangent
        T = p - (n @ p) * n  # contact generatrix point closest to the camera
        assert np.isclose(np.linalg.norm(T - p), R)
        for t in (-1.0, 0.0, 2.0):
            assert abs(plane[:3] @ (T + t * a) + plane[3]) < 1e-12
    assert not np.allclose(np.abs(normals[0] @ normals[1]), 1.0)  # two distinct limbs


@pytest.mark.parametrize("seed", SEEDS)
def test_limb_line_interaction_matches_finite_differences(fd, seed):
    X0, a, R = random_cylinder(np.random.default_rng(seed))
    lines = cylinder_limb_lines(X0, a, R)
    plane = cylinder_limb_plane(X0, a, R)
    L = cylinder_lines_interaction(lines, plane)
    np.testing.assert_array_equal(L[:2], line_interaction(lines[0], lines[1], plane))
    fd.assert_matches(lambda M: cylinder_limb_lines(fd.move_points(X0, M), fd.move_direction(a, M), R), L,
                      angles=(1, 3))


@pytest.mark.parametrize("seed", SEEDS)
def test_cylinder_feature_interaction_matches_finite_differences(fd, seed):
    X0, a, R = random_cylinder(np.random.default_rng(seed))
    s = cylinder_feature(X0, a, R)
    fd.assert_matches(lambda M: cylinder_feature(fd.move_points(X0, M), fd.move_direction(a, M), R),
                      cylinder_interaction(s, a, R))
    # s does not depend on which point of the axis is given
    np.testing.assert_allclose(cylinder_feature(X0 + 0.7 * a, a, R), s, atol=1e-12)


def test_cylinder_bad_input():
    with pytest.raises(ValueError, match="outside"):
        cylinder_limb_lines([0.1, 0.0, 0.1], [0.0, 1.0, 0.0], 0.5)
    with pytest.raises(ValueError, match="direction"):
        cylinder_limb_plane([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.1)
    with pytest.raises(ValueError, match="radius"):
        cylinder_feature([0.0, 0.0, 1.0], [0.0, 1.0, 0.0], -0.1)
    with pytest.raises(ValueError, match="point"):
        cylinder_feature([0.0, np.nan, 1.0], [0.0, 1.0, 0.0], 0.1)
    with pytest.raises(ValueError, match="lines"):
        cylinder_lines_interaction([0.1, 0.2, 0.3], [0.0, 0.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="plane"):
        cylinder_lines_interaction([0.1, 0.2, 0.3, 0.4], [0.0, 0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="direction"):
        cylinder_interaction([0.0, 0.0, 3.0], [0.0, 0.0, 0.0], 0.1)
