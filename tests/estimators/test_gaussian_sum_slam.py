"""The Gaussian-sum EKF-SLAM (vsenvs.estimators.gaussian_sum_slam): its parts against answers known by hand or by
Monte Carlo, and its consistency in ActiveSLAM (the full measurement is in tests/baselines/test_slam_consistency.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsenvs.estimators.ekf_slam import EKFSLAM, motion
from vsenvs.estimators.gaussian_sum_slam import GaussianSumSLAM, _moments, _predict_dd

B = 0.2854
OFFSET = (0.2, 0.0)


def _filter(**kw) -> GaussianSumSLAM:
    f = GaussianSumSLAM(4, B, wheel_noise=0.05, camera_offset=OFFSET, **kw)
    f.reset(np.array([0.0, 0.0, 0.1]), 1e-4 * np.eye(3))
    return f


def test_moments_of_a_sum_by_hand() -> None:
    """Two 2-D components: the mean is the weighted mean, the covariance the weighted covariances plus the spread;
    the second entry is an angle, unwrapped across +-pi."""
    w = np.array([0.25, 0.75])
    xs = np.array([[1.0, math.pi - 0.1], [3.0, -math.pi + 0.1]])
    ps = np.array([np.diag([1.0, 0.01]), np.diag([2.0, 0.04])])
    mean, cov = _moments(w, xs, ps, np.array([1]))
    # about the heaviest (the second) the first's angle is -pi + 0.1 - 0.2: the angles are 0.2 apart
    assert mean[0] == pytest.approx(2.5)
    assert mean[1] == pytest.approx(-math.pi + 0.1 - 0.25 * 0.2)
    d = np.array([[-1.5, -0.15], [0.5, 0.05]])
    expected = 0.25 * ps[0] + 0.75 * ps[1] + (d * w[:, None]).T @ d
    np.testing.assert_allclose(cov, expected, atol=1e-12)


def test_one_component_predicts_as_the_ekf() -> None:
    """Without landmarks the sum is one component and its prediction is EKFSLAM's, bit for bit."""
    f = _filter()
    e = EKFSLAM(4, B, wheel_noise=0.05, camera_offset=OFFSET)
    e.reset(np.array([0.0, 0.0, 0.1]), 1e-4 * np.eye(3))
    for u in ([0.05, 0.04], [0.03, 0.06], [0.05, 0.05]):
        f.predict(np.array(u))
        e.predict(np.array(u))
    assert f.components == 1
    np.testing.assert_array_equal(f.pose, e.pose)
    np.testing.assert_array_equal(f.pose_covariance, e.pose_covariance)


def test_the_first_bearing_splits_into_the_depth_terms() -> None:
    """A first bearing makes K components of weight 1/K whose inverse depths are the prior's terms; the Euclidean
    estimate is the sum's moments; a second landmark multiplies the components."""
    f = _filter()
    visible = np.array([True, False, False, False])
    f.update_many(visible, np.array([0.2, 0, 0, 0]), np.full(4, 1e-5))
    k = f.depth_means.size
    assert f.components == k and f.open[0] and f.initialised[0]
    np.testing.assert_allclose(f.weights, 1.0 / k)
    np.testing.assert_allclose(f._xs[:, 3 + 3], f.depth_means)
    np.testing.assert_allclose(f._ps[:, 6, 6], f.depth_stds**2)
    est, cov = f.euclidean()
    # the mean of the landmark's points over the terms (the points themselves: anchor + ray / rho)
    anchor = f._xs[0, 3:5]
    phi = f._xs[0, 5]
    points = anchor + np.outer(1.0 / f.depth_means, [math.cos(phi), math.sin(phi)])
    np.testing.assert_allclose(est[3:5], points.mean(axis=0), rtol=1e-12)
    assert cov[3:5, 3:5][0, 0] > np.var(points[:, 0])  # the spread plus each term's own
    f.update_many(np.array([True, True, False, False]), np.array([0.2, -0.3, 0, 0]), np.full(4, 1e-5))
    assert f.components <= k * k and f.open[1]


def test_closing_a_landmark_keeps_the_sums_two_moments() -> None:
    """Merging the components over a landmark's terms preserves the mean and covariance of the whole sum."""
    f = _filter()
    f.update_many(np.array([True, False, False, False]), np.array([0.2, 0, 0, 0]), np.full(4, 1e-5))
    for _ in range(5):
        f.predict(np.array([0.05, 0.03]))
        f.update_many(np.array([True, False, False, False]), np.array([0.25, 0, 0, 0]), np.full(4, 1e-5))
    if not f.open[0]:
        pytest.fail("the landmark closed before the test could merge it")
    angles = f._angles()
    before = _moments(f._w, f._xs, f._ps, angles)
    f._close(0)
    assert f.components == 1 and not f.open[0]
    np.testing.assert_allclose(f._xs[0], before[0], atol=1e-12)
    np.testing.assert_allclose(f._ps[0], before[1], atol=1e-12)


def test_dd_prediction_matches_the_monte_carlo_moments() -> None:
    """The DD2 prediction of the exact arc from a pose with a wide heading (0.3 rad) and the wheel noise: its mean and
    covariance agree with those of 400,000 samples (the arc of each), better than the EKF's linearisation."""
    rng = np.random.default_rng(0)
    p0 = np.diag([1e-3, 2e-3, 0.3**2])
    u = np.array([0.5, 0.3])
    q = np.diag((0.1 * u) ** 2)
    x = np.zeros(3 + 4)
    p = np.zeros((7, 7))
    p[:3, :3] = p0
    _predict_dd(x, p, 7, u[0], u[1], B, q[0, 0], q[1, 1])
    n = 400_000
    poses = rng.multivariate_normal(np.zeros(3), p0, n)
    wheels = u + rng.standard_normal((n, 2)) * np.sqrt(np.diag(q))
    ds, dth = wheels.mean(axis=1), (wheels[:, 0] - wheels[:, 1]) / (2 * B)
    chord = ds * np.sinc(dth / 2 / np.pi)
    a = poses[:, 2] + dth / 2
    out = np.stack([poses[:, 0] + chord * np.cos(a), poses[:, 1] + chord * np.sin(a), poses[:, 2] + dth], axis=1)
    mc_mean, mc_cov = out.mean(axis=0), np.cov(out.T)
    np.testing.assert_allclose(x[:3], mc_mean, atol=3e-3)
    np.testing.assert_allclose(p[:3, :3], mc_cov, atol=3e-4, rtol=0.03)
    ekf, fx, fu = motion(np.zeros(3), u, B)
    ekf_cov = fx @ p0 @ fx.T + fu @ q @ fu.T
    assert np.abs(p[:3, :3] - mc_cov).max() < 0.5 * np.abs(ekf_cov - mc_cov).max()


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="prune_weight"):
        GaussianSumSLAM(2, B, prune_weight=1.0)
    with pytest.raises(ValueError, match="merge_ratio"):
        GaussianSumSLAM(2, B, merge_ratio=0.0)
    with pytest.raises(ValueError, match="max_components"):
        GaussianSumSLAM(2, B, max_components=5)
    with pytest.raises(ValueError, match="dd_prediction"):
        GaussianSumSLAM(2, B, dd_prediction=1)
