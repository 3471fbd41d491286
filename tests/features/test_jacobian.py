import numpy as np
import pytest

from vsenvs.features import feature_jacobian, point_features, point_interaction, thetau_interaction
from vsenvs.geometry import exp_se3, exp_so3, homogeneous, inverse, theta_u, twist_transform


def random_arm(rng: np.random.Generator, n_joints: int = 7):
    eMc = homogeneous(exp_so3(rng.uniform(-2, 2, 3)), rng.uniform(-0.2, 0.2, 3))
    cVe = twist_transform(inverse(eMc))
    eJe = rng.normal(size=(6, n_joints))
    return eMc, cVe, eJe


def joint_fd(feature, eMc: np.ndarray, eJe: np.ndarray, dt: float = 1e-5) -> np.ndarray:
    """(k, n) central differences: joint k at unit speed moves the end effector by the twist eJe[:, k] (frame e),
    which displaces the camera by cMc' = cMe exp(eJe[:, k] dt) eMc."""
    cMe = inverse(eMc)
    cols = []
    for k in range(eJe.shape[1]):
        ue = eJe[:, k] * dt
        plus = feature(cMe @ exp_se3(ue) @ eMc)
        minus = feature(cMe @ exp_se3(-ue) @ eMc)
        cols.append((plus - minus) / (2 * dt))
    return np.column_stack(cols)


@pytest.mark.parametrize("seed", range(5))
def test_feature_jacobian_of_points_matches_joint_finite_differences(fd, seed):
    rng = np.random.default_rng(seed)
    eMc, cVe, eJe = random_arm(rng)
    P = np.column_stack([rng.uniform(-0.4, 0.4, 4), rng.uniform(-0.4, 0.4, 4), rng.uniform(0.5, 1.5, 4)])
    s = point_features(P)
    J = feature_jacobian(point_interaction(s[0::2], s[1::2], P[:, 2]), cVe, eJe)
    assert J.shape == (8, 7)
    J_num = joint_fd(lambda M: point_features(fd.move_points(P, M)), eMc, eJe)
    err = fd.column_errors(J_num, J)
    assert np.all(err < fd.tol), err
    q_dot = rng.normal(size=7)
    np.testing.assert_allclose(J @ q_dot, J_num @ q_dot, rtol=1e-6, atol=1e-8)


def test_feature_jacobian_of_thetau_matches_joint_finite_differences(fd):
    rng = np.random.default_rng(12)
    eMc, cVe, eJe = random_arm(rng, 6)
    cdRc = exp_so3([0.4, -0.9, 0.3])
    J = feature_jacobian(thetau_interaction(theta_u(cdRc), "cdRc"), cVe, eJe)
    J_num = joint_fd(lambda M: theta_u(cdRc @ M[:3, :3]), eMc, eJe)
    assert np.all(fd.column_errors(J_num, J) < fd.tol)


def test_feature_jacobian_is_the_product_and_checks_shapes():
    rng = np.random.default_rng(0)
    L, cVe, eJe = rng.normal(size=(4, 6)), rng.normal(size=(6, 6)), rng.normal(size=(6, 3))
    np.testing.assert_allclose(feature_jacobian(L, cVe, eJe), L @ cVe @ eJe)
    with pytest.raises(ValueError, match="L"):
        feature_jacobian(np.ones((4, 5)), cVe, eJe)
    with pytest.raises(ValueError, match="cVe"):
        feature_jacobian(L, np.ones((6, 5)), eJe)
    with pytest.raises(ValueError, match="eJe"):
        feature_jacobian(L, cVe, np.ones((5, 3)))
    with pytest.raises(ValueError, match="eJe"):
        feature_jacobian(L, cVe, np.full((6, 3), np.nan))
