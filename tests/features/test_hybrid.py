"""The hybrid (2 1/2 D) features against the true motion of the reference point and of the camera frame."""

import numpy as np
import pytest

from vsenvs.features import (
    ctc_features,
    ctc_interaction,
    hybrid_features,
    hybrid_interaction,
    log_depth_interaction,
    point_interaction,
    thetau_interaction,
)
from vsenvs.geometry import exp_so3, homogeneous, skew, theta_u

ANGLES = [0.0, 1e-7, 1e-3, 0.5, 1.5, 2.5, 3.0]


def scene(seed: int, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """A reference point in front of the camera and a pose cdMc whose rotation has angle theta."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    cdMc = homogeneous(exp_so3(theta * axis / np.linalg.norm(axis)), rng.uniform(-0.5, 0.5, 3))
    cP = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.3, 2.0)])
    return cP, cdMc


@pytest.mark.parametrize("seed", range(4))
def test_log_depth_matches_finite_differences(fd, seed):
    cP, _ = scene(seed, 0.0)
    x, y, Z = cP[0] / cP[2], cP[1] / cP[2], cP[2]
    fd.assert_matches(lambda M: np.log(fd.move_points(cP, M)[2]), log_depth_interaction(x, y, Z))


@pytest.mark.parametrize("theta", ANGLES)
def test_2_5d_matrix_matches_finite_differences(fd, theta):
    cP, cdMc = scene(int(theta * 100) + 10, theta)
    x, y, Z = cP[0] / cP[2], cP[1] / cP[2], cP[2]
    L = hybrid_interaction(x, y, Z, cdMc[:3, :3])
    fd.assert_matches(lambda M: hybrid_features(fd.move_points(cP, M), cdMc[:3, :3] @ M[:3, :3]), L)


@pytest.mark.parametrize("theta", ANGLES)
def test_ctc_matrix_matches_finite_differences(fd, theta):
    cP, cdMc = scene(int(theta * 100) + 20, theta)
    x, y, Z = cP[0] / cP[2], cP[1] / cP[2], cP[2]
    L = ctc_interaction(x, y, Z, cdMc[:3, :3])
    fd.assert_matches(lambda M: ctc_features(fd.move_points(cP, M), cdMc @ M), L)


def test_2_5d_matrix_is_block_upper_triangular_with_the_stated_determinant():
    cP, cdMc = scene(5, 1.2)
    x, y, Z = cP[0] / cP[2], cP[1] / cP[2], cP[2]
    L = hybrid_interaction(x, y, Z, cdMc[:3, :3])
    assert np.all(L[3:, :3] == 0.0)
    np.testing.assert_allclose(L[:2], point_interaction(x, y, Z), atol=0)
    np.testing.assert_allclose(L[3:], thetau_interaction(theta_u(cdMc[:3, :3]), "cdRc"), atol=0)
    # the same block written with theta u' of cRc* = c*Rc^T: I - [theta u'/2]x + c(theta) [theta u']x^2
    tu2 = theta_u(cdMc[:3, :3].T)
    S = skew(tu2)
    c = (1.0 - (np.sin(1.2) / 1.2) / (np.sin(0.6) / 0.6) ** 2) / 1.2**2
    np.testing.assert_allclose(L[3:, 3:], np.eye(3) - 0.5 * S + c * S @ S, atol=1e-12)
    # det L = det(upper-left 3x3) det(L_thetau) = (-1/Z^3) / sinc^2(theta/2)
    sinc_half = np.sin(0.6) / 0.6
    np.testing.assert_allclose(np.linalg.det(L), -1.0 / (Z**3 * sinc_half**2), rtol=1e-12)


def test_ctc_matrix_blocks_and_invertibility_at_zero_rotation():
    cP, _ = scene(6, 0.0)
    x, y, Z = cP[0] / cP[2], cP[1] / cP[2], cP[2]
    L = ctc_interaction(x, y, Z, np.eye(3))
    np.testing.assert_allclose(L[:3], np.hstack([np.eye(3), np.zeros((3, 3))]), atol=0)
    assert np.all(L[5, :3] == 0.0)
    # block lower triangular: det L = det(c*Rc) det(L_w') = 1 + x^2 + y^2 at theta = 0
    np.testing.assert_allclose(np.linalg.det(L), 1.0 + x * x + y * y, rtol=1e-12)


def test_errors_are_the_stated_differences():
    cP, cdMc = scene(7, 0.8)
    cdP = cdMc[:3, :3] @ cP + cdMc[:3, 3]
    e = hybrid_features(cP, cdMc[:3, :3]) - hybrid_features(cdP, np.eye(3))
    np.testing.assert_allclose(e[:2], cP[:2] / cP[2] - cdP[:2] / cdP[2], atol=1e-15)
    np.testing.assert_allclose(e[2], np.log(cP[2] / cdP[2]), atol=1e-15)
    np.testing.assert_allclose(e[3:], theta_u(cdMc[:3, :3]), atol=1e-15)
    s_star = ctc_features(cdP, np.eye(4))
    np.testing.assert_allclose(s_star[[0, 1, 2, 5]], 0.0, atol=0)


def test_hybrid_feature_bad_input():
    with pytest.raises(ValueError, match="cP"):
        hybrid_features([0.1, 0.2, -1.0], np.eye(3))
    with pytest.raises(ValueError, match="cdRc"):
        hybrid_features([0.1, 0.2, 1.0], 2 * np.eye(3))
    with pytest.raises(ValueError, match="cdMc"):
        ctc_features([0.1, 0.2, 1.0], np.eye(3))
    with pytest.raises(ValueError, match="Z"):
        hybrid_interaction(0.1, 0.2, 0.0, np.eye(3))
    with pytest.raises(ValueError, match="one reference point"):
        ctc_interaction([0.1, 0.2], [0.0, 0.0], [1.0, 1.0], np.eye(3))
    with pytest.raises(ValueError, match="Z"):
        log_depth_interaction([0.1], [0.2], [1.0, 2.0])
