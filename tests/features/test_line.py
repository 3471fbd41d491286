import numpy as np
import pytest

from vsenvs.features import (
    FeatureLines,
    line_interaction,
    project_line,
    project_line_through,
    wrap_angle,
)

SEEDS = range(6)


def random_line(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    P = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.8, 2.0)])
    d = rng.normal(size=3)
    return P, d / np.linalg.norm(d)


def on_line(rho, theta, x, y):
    return x * np.cos(theta) + y * np.sin(theta) - rho


def test_image_of_a_3d_line_holds_the_images_of_its_points():
    rng = np.random.default_rng(0)
    for _ in range(5):
        P, d = random_line(rng)
        line = project_line(P, d)
        for t in (-0.3, 0.0, 0.4):
            X = P + t * d
            assert abs(on_line(line.rho, line.theta, X[0] / X[2], X[1] / X[2])) < 1e-12
        A, B, C, D = line.plane
        for t in (-1.0, 2.0):
            X = P + t * d
            assert abs(A * X[0] + B * X[1] + C * X[2] + D) < 1e-12
        assert abs(D) > 1e-3


def test_known_vertical_line():
    # The 3-D line X = 0.5, Z = 2 (parallel to the y axis) images as x = 0.25.
    line = project_line([0.5, 0.0, 2.0], [0.0, 1.0, 0.0])
    assert np.isclose(abs(line.rho), 0.25)
    assert np.isclose(np.cos(line.theta) * np.sign(line.rho), 1.0)
    np.testing.assert_allclose(line.plane, [0.5 / np.hypot(0.5, 2), 0, 2 / np.hypot(0.5, 2), -np.hypot(0.5, 2)])


def test_two_point_form_and_reversed_direction():
    P1, P2 = np.array([0.1, -0.2, 1.0]), np.array([-0.3, 0.4, 1.5])
    a = project_line(P1, P2 - P1)
    b = project_line_through(P1, P2)
    assert np.isclose(a.rho, b.rho) and np.isclose(a.theta, b.theta)
    c = project_line_through(P2, P1)
    assert np.isclose(c.rho, -a.rho)
    assert np.isclose(wrap_angle(c.theta - a.theta - np.pi), 0.0)


def test_interaction_matrix_does_not_depend_on_the_chosen_plane():
    rng = np.random.default_rng(5)
    P, d = random_line(rng)
    base = project_line(P, d)
    L = line_interaction(base.rho, base.theta, base.plane)
    for _ in range(4):
        other = project_line(P, d, normal=rng.normal(size=3))
        np.testing.assert_allclose(line_interaction(other.rho, other.theta, 3.0 * other.plane), L, atol=1e-10)


def test_interaction_matrix_is_consistent_with_the_opposite_representation():
    rng = np.random.default_rng(2)
    P, d = random_line(rng)
    line = project_line(P, d)
    L = line_interaction(line.rho, line.theta, line.plane)
    Lopp = line_interaction(-line.rho, line.theta + np.pi, line.plane)
    np.testing.assert_allclose(Lopp[0], -L[0], atol=1e-12)
    np.testing.assert_allclose(Lopp[1], L[1], atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_line_interaction_matches_finite_differences(fd, seed):
    rng = np.random.default_rng(seed)
    P, d = random_line(rng)

    def feature(M):
        line = project_line(fd.move_points(P, M), fd.move_direction(d, M))
        return np.array([line.rho, line.theta])

    line = project_line(P, d)
    fd.assert_matches(feature, line_interaction(line.rho, line.theta, line.plane), angles=(1,))


def test_several_lines_stack_and_match_finite_differences(fd):
    rng = np.random.default_rng(9)
    lines3d = [random_line(rng) for _ in range(3)]

    def feature(M):
        out = []
        for P, d in lines3d:
            line = project_line(fd.move_points(P, M), fd.move_direction(d, M))
            out += [line.rho, line.theta]
        return np.array(out)

    imgs = [project_line(P, d) for P, d in lines3d]
    L = line_interaction([i.rho for i in imgs], [i.theta for i in imgs], np.array([i.plane for i in imgs]))
    assert L.shape == (6, 6)
    for k, i in enumerate(imgs):
        np.testing.assert_array_equal(L[2 * k:2 * k + 2], line_interaction(i.rho, i.theta, i.plane))
    fd.assert_matches(feature, L, angles=(1, 3, 5))


def test_theta_is_wrapped_and_wrap_angle():
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi / 2, 0.1, 7.0]),
                               [-np.pi, -np.pi, -np.pi / 2, 0.1, 7.0 - 2 * np.pi])
    rng = np.random.default_rng(1)
    for _ in range(20):
        line = project_line(*random_line(rng))
        assert -np.pi <= line.theta <= np.pi


def test_feature_lines_error_wraps_theta():
    f = FeatureLines(np.array([[0.1, np.pi - 0.01], [0.2, 0.0]]))
    e = f.error(np.array([0.1, -np.pi + 0.01, 0.25, 0.1]))
    np.testing.assert_allclose(e, [0.0, -0.02, -0.05, -0.1], atol=1e-12)
    P, d = np.array([0.2, 0.1, 1.0]), np.array([0.0, 1.0, 0.2])
    line = project_line(P, d)
    g = FeatureLines(np.array([[line.rho, line.theta]]))
    np.testing.assert_array_equal(g.interaction(line.plane[None]), line_interaction(line.rho, line.theta, line.plane))
    with pytest.raises(ValueError, match="planes"):
        g.interaction(line.plane)
    with pytest.raises(ValueError, match="s_star"):
        f.error(np.zeros(3))


def test_bad_input_raises_naming_the_argument():
    with pytest.raises(ValueError, match="plane"):
        line_interaction(0.1, 0.2, [0.0, 0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="plane"):
        line_interaction(0.1, 0.2, [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="rho"):
        line_interaction(np.nan, 0.2, [0.0, 0.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="theta"):
        line_interaction(np.zeros(2), np.zeros(3), np.ones((2, 4)))
    with pytest.raises(ValueError, match="plane"):
        line_interaction(np.zeros(2), np.zeros(2), np.ones((3, 4)))
    with pytest.raises(ValueError, match=r"plane\[1\]"):
        line_interaction(np.zeros(2), np.zeros(2), np.array([[0, 0, 1, -1], [0, 0, 1, 0.0]]))
    with pytest.raises(ValueError, match="camera centre"):
        project_line([0.1, 0.2, 1.0], [0.1, 0.2, 1.0])
    with pytest.raises(ValueError, match="infinity"):
        project_line([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="direction"):
        project_line([0.1, 0.2, 1.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="normal"):
        project_line([0.1, 0.2, 1.0], [1.0, 0.0, 0.0], normal=[2.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="normal"):
        project_line([0.0, 0.2, 1.0], [1.0, 0.0, 0.0], normal=[0.0, 1.0, -0.2])
    with pytest.raises(ValueError, match="P2"):
        project_line_through([0.1, 0.2, 1.0], [0.1, 0.2, 1.0])
    with pytest.raises(ValueError, match="point"):
        project_line([0.1, 0.2], [1.0, 0.0, 0.0])
