"""EKF-SLAM (vsenvs.estimators.ekf_slam): Jacobians by central differences, NEES consistency over seeded Monte-Carlo
runs (chi-square 95 % bounds, Bar-Shalom, Li & Kirubarajan 2001, section 5.4), the gate, landmark convergence and the
inverse-depth initialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from vsenvs.estimators.ekf_slam import EKFSLAM, bearing, landmark_point, motion, wrap_angle

B = 0.2  # half axle (m)
FOV = math.radians(35.0)  # half field of view of the bearing sensor
MAX_RANGE = 5.0
OFFSET = (0.15, 0.02)


def _num_jac(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        cols.append((np.asarray(f(x + d)) - np.asarray(f(x - d))) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("u", [(0.05, 0.03), (0.04, 0.04), (0.02, -0.02), (1e-6, 3e-6), (0.3, -0.1)])
def test_motion_jacobians_match_central_differences(u) -> None:
    pose = np.array([0.3, -0.7, 2.8])
    uu = np.array(u, dtype=float)
    _, fx, fu = motion(pose, uu, B)
    np.testing.assert_allclose(fx, _num_jac(lambda p: motion(p, uu, B)[0], pose), atol=1e-8)
    np.testing.assert_allclose(fu, _num_jac(lambda v: motion(pose, v, B)[0], uu), atol=1e-7)


def test_motion_is_the_exact_arc_and_the_straight_line() -> None:
    pose = np.array([1.0, 2.0, 0.4])
    ds_r, ds_l = 0.3, 0.1
    v_dt, w_dt = 0.5 * (ds_r + ds_l), (ds_r - ds_l) / (2 * B)
    # fine Euler integration of the unicycle over the same increments
    p = pose.copy()
    n = 20000
    for _ in range(n):
        p = p + np.array([math.cos(p[2]) * v_dt / n, math.sin(p[2]) * v_dt / n, w_dt / n])
    np.testing.assert_allclose(motion(pose, np.array([ds_r, ds_l]), B)[0], p, atol=1e-5)
    straight = motion(pose, np.array([0.2, 0.2]), B)[0]
    np.testing.assert_allclose(straight, [1.0 + 0.2 * math.cos(0.4), 2.0 + 0.2 * math.sin(0.4), 0.4], atol=1e-15)


@pytest.mark.parametrize("rho", [0.5, 2.0, 1e-3])
def test_bearing_jacobians_match_central_differences(rho: float) -> None:
    pose = np.array([0.3, -0.2, 0.6])
    lm = np.array([0.1, 0.4, 0.2, rho])
    _, hp, hl = bearing(pose, lm, OFFSET)
    np.testing.assert_allclose(hp, _num_jac(lambda p: bearing(p, lm, OFFSET)[0], pose), atol=1e-7)
    np.testing.assert_allclose(hl, _num_jac(lambda q: bearing(pose, q, OFFSET)[0], lm), atol=1e-7)


def test_bearing_is_the_angle_of_the_landmark_from_the_camera() -> None:
    pose = np.array([1.0, 1.0, 0.3])
    cam = pose[:2] + np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]]) @ OFFSET
    point = np.array([3.0, 2.5])
    # the same point in inverse depth from an anchor elsewhere
    anchor = np.array([0.5, -0.5])
    d = point - anchor
    lm = np.array([anchor[0], anchor[1], math.atan2(d[1], d[0]), 1 / np.linalg.norm(d)])
    expected = wrap_angle(math.atan2(point[1] - cam[1], point[0] - cam[0]) - 0.3)
    assert bearing(pose, lm, OFFSET)[0] == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(landmark_point(lm)[0], point, atol=1e-12)
    np.testing.assert_allclose(landmark_point(lm)[1], _num_jac(lambda q: landmark_point(q)[0], lm), atol=1e-6)


# ----------------------------------------------------------------------------- a seeded simulator of the sensor rig
LANDMARKS = np.array([[2.0, 1.0], [3.0, -1.0], [4.0, 1.5], [1.0, -1.5], [5.0, 0.0], [2.5, 2.5], [0.5, 1.8],
                      [4.5, -2.0]])


def _camera(pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[:2] + np.array([c * OFFSET[0] - s * OFFSET[1], s * OFFSET[0] + c * OFFSET[1]])


def _run(seed: int, steps: int, k_true: float, k_filter: float, floor_true: float = 2e-4,
         floor_filter: float = 2e-4, sigma_beta: float = 0.01, commands=None):
    """One run: the robot drives an arc through the landmark field; returns the filter and the true poses."""
    rng = np.random.default_rng(seed)
    ekf = EKFSLAM(len(LANDMARKS), B, wheel_noise=k_filter, wheel_noise_floor=floor_filter, camera_offset=OFFSET)
    p0 = np.diag([1e-4, 1e-4, 1e-4])  # the prior on the start pose; the truth is drawn from it
    truth = np.sqrt(np.diag(p0)) * rng.standard_normal(3)
    ekf.reset(np.zeros(3), p0)
    nees = []
    for t in range(steps):
        v, w = (0.3, 0.25 * math.sin(0.05 * t)) if commands is None else commands(t)
        dt = 0.1
        odo = np.array([(v + B * w) * dt, (v - B * w) * dt])  # the encoders' report
        std = np.sqrt(floor_true**2 + (k_true * odo) ** 2)
        truth = motion(truth, odo + std * rng.standard_normal(2), B)[0]
        truth[2] = wrap_angle(truth[2])
        ekf.predict(odo)
        cam = _camera(truth)
        for i, m in enumerate(LANDMARKS):
            d = m - cam
            beta = wrap_angle(math.atan2(d[1], d[0]) - truth[2])
            if abs(beta) <= FOV and np.linalg.norm(d) <= MAX_RANGE:
                ekf.update(i, beta + sigma_beta * rng.standard_normal(), sigma_beta**2)
        e = ekf.pose - truth
        e[2] = wrap_angle(e[2])
        nees.append(float(e @ np.linalg.solve(ekf.pose_covariance, e)))
    return ekf, truth, np.array(nees)


def _average_nees(q_scale: float, runs: int = 50, steps: int = 60, k: float = 0.05, floor: float = 2e-4
                  ) -> np.ndarray:
    """The average pose NEES over ``runs`` seeded runs at each step, the filter's Q being ``q_scale`` times the
    true one."""
    s = math.sqrt(q_scale)
    return np.mean([_run(1000 + r, steps, k, s * k, floor, s * floor)[2] for r in range(runs)], axis=0)


def test_pose_nees_is_consistent_with_the_true_noise_and_not_with_a_wrong_one() -> None:
    runs, n = 50, 3
    lo, hi = chi2.ppf(0.025, n * runs) / runs, chi2.ppf(0.975, n * runs) / runs
    good = _average_nees(1.0, runs)
    bad = _average_nees(0.1, runs)  # Q ten times too small
    big = _average_nees(10.0, runs)  # Q ten times too large
    checkpoints = [19, 39, 59]
    # with the true noise the average NEES lies inside the 95 % bounds at most times, and at every checkpoint
    assert np.mean((good >= lo) & (good <= hi)) >= 0.9, (lo, hi, good)
    assert np.all((good[checkpoints] >= lo) & (good[checkpoints] <= hi)), (lo, hi, good[checkpoints])
    assert abs(good.mean() - n) < 0.3
    # told a too small noise the filter is over-confident (NEES above the upper bound), a too large one it is
    # pessimistic (below the lower bound)
    assert np.mean(bad > hi) >= 0.9 and np.all(bad[checkpoints] > hi) and bad.mean() > 1.3 * hi, (hi, bad)
    assert np.mean(big < lo) >= 0.8 and np.all(big[checkpoints] < lo), (lo, big)


def test_gate_rejects_a_wrong_association_and_accepts_the_right_one() -> None:
    ekf, truth, _ = _run(7, 60, 0.05, 0.05)
    cam = _camera(truth)
    d = LANDMARKS - cam
    betas = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - truth[2])
    i, j = 0, 1
    assert abs(betas[i] - betas[j]) > 0.2  # distinct directions
    state, cov = ekf.state, ekf.covariance
    assert ekf.update(i, betas[j], 0.01**2) == "rejected"  # landmark j's bearing labelled as landmark i
    np.testing.assert_array_equal(ekf.state, state)
    np.testing.assert_array_equal(ekf.covariance, cov)
    assert ekf.last_innovation[2] > ekf.gate2
    assert ekf.update(i, betas[i], 0.01**2) == "updated"


def test_landmarks_converge_under_informative_motion() -> None:
    """Weaving through the field (v = 0.3 m/s, w = 0.4 sin(t) rad/s) the robot sees the landmarks it passes from
    changing directions: their errors and covariances shrink (medians over 5 seeded runs)."""
    def weave(t: int) -> tuple[float, float]:
        return 0.3, 0.4 * math.sin(0.1 * t)

    def errors_and_traces(steps: int) -> tuple[np.ndarray, np.ndarray]:
        errs, traces = [], []
        for seed in range(5):
            ekf, _, _ = _run(seed, steps, 0.02, 0.02, commands=weave)
            est, cov = ekf.euclidean()
            errs.append(np.linalg.norm(est[3:].reshape(-1, 2) - LANDMARKS, axis=1))
            traces.append([np.trace(cov[3 + 2 * i:5 + 2 * i, 3 + 2 * i:5 + 2 * i]) for i in range(len(LANDMARKS))])
        return np.median(errs, axis=0), np.median(traces, axis=0)

    passed = [0, 2, 4, 5]  # the landmarks beside the path
    err_s, tr_s = errors_and_traces(20)
    err_l, tr_l = errors_and_traces(120)
    assert np.all(err_l[passed] < 0.5 * err_s[passed]), (err_s, err_l)
    assert np.all(err_l[passed] < 0.15), err_l
    assert np.all(tr_l[passed] < 0.2 * tr_s[passed]), (tr_s, tr_l)


def test_initialisation_from_one_bearing() -> None:
    ekf = EKFSLAM(2, B, camera_offset=OFFSET, min_range=0.5)
    pose = np.array([1.0, -1.0, 0.7])
    pose_cov = np.diag([0.01, 0.02, 0.003])
    ekf.reset(pose, pose_cov)
    beta, r = 0.2, 0.01**2
    assert ekf.update(1, beta, r) == "initialised"
    assert ekf.initialised.tolist() == [False, True]
    x0, y0, phi, rho = ekf.state[7:11]
    np.testing.assert_allclose([x0, y0], _camera(pose), atol=1e-15)
    assert phi == pytest.approx(0.9)
    # rho_0 + 2 sigma_rho = 1 / min_range, rho_0 - sigma_rho = 0 (a point at infinity)
    assert rho + 2 * ekf.sigma_rho == pytest.approx(2.0) and rho - ekf.sigma_rho == pytest.approx(0.0)
    # covariance of the new block: J [P 0; 0 r] J^T with J the Jacobian of (c(pose), theta + beta) plus sigma_rho^2
    def init(v: np.ndarray) -> np.ndarray:
        c, s = math.cos(v[2]), math.sin(v[2])
        return np.array([v[0] + c * OFFSET[0] - s * OFFSET[1], v[1] + s * OFFSET[0] + c * OFFSET[1], v[2] + v[3]])

    jac = _num_jac(init, np.array([*pose, beta]))
    joint = np.zeros((4, 4))
    joint[:3, :3] = pose_cov
    joint[3, 3] = r
    cov = ekf.covariance
    np.testing.assert_allclose(cov[7:10, 7:10], jac @ joint @ jac.T, atol=1e-10)
    np.testing.assert_allclose(cov[7:10, :3], jac[:, :3] @ pose_cov, atol=1e-10)
    assert cov[10, 10] == pytest.approx(ekf.sigma_rho**2)
    np.testing.assert_array_equal(cov[3:7], 0.0)  # landmark 0 not seen yet
    assert np.all(np.linalg.eigvalsh(cov[[0, 1, 2, 7, 8, 9, 10]][:, [0, 1, 2, 7, 8, 9, 10]]) > -1e-12)
    est, ecov = ekf.euclidean()
    assert np.all(np.isnan(est[3:5])) and np.all(np.isfinite(est[5:7]))
    assert np.all(np.isnan(ecov[3:5])) and np.all(np.isfinite(ecov[5:7, 5:7]))


def test_joseph_update_keeps_the_covariance_symmetric_positive() -> None:
    ekf, _, _ = _run(3, 150, 0.05, 0.05)
    cov = ekf.covariance
    idx = [0, 1, 2] + [3 + 4 * i + k for i in np.flatnonzero(ekf.initialised) for k in range(4)]
    sub = cov[np.ix_(idx, idx)]
    np.testing.assert_array_equal(sub, sub.T)
    # positive semi-definite: the inverse-depth anchor (x0, y0, phi) of each landmark is a function of the pose it
    # was first seen from, so 4 parameters carry 2 new degrees of freedom and the covariance is singular
    eig = np.linalg.eigvalsh(sub)
    assert eig.min() > -1e-12 * eig.max()


def _twin_runs(oc: bool, steps: int = 80, seed: int = 5):
    """Two copies of the filter fed the same odometry and bearings (of a seeded true run): the second starts with
    ``N C N^T`` more prior covariance along the unobservable directions N (world translation, rotation about the
    origin). Returns both filters and C."""
    rng = np.random.default_rng(seed)
    start = np.array([0.3, -0.2, 0.4])
    n0 = np.array([[1.0, 0.0, -start[1]], [0.0, 1.0, start[0]], [0.0, 0.0, 1.0]])
    c = np.diag([0.02, 0.01, 0.004])
    filters = [EKFSLAM(len(LANDMARKS), B, wheel_noise=0.05, camera_offset=OFFSET, observability_constrained=oc)
               for _ in range(2)]
    filters[0].reset(start, 1e-4 * np.eye(3))
    filters[1].reset(start, 1e-4 * np.eye(3) + n0 @ c @ n0.T)
    truth = start.copy()
    for t in range(steps):
        odo = np.array([(0.3 + B * 0.3 * math.sin(0.1 * t)) * 0.1, (0.3 - B * 0.3 * math.sin(0.1 * t)) * 0.1])
        truth = motion(truth, odo * (1.0 + 0.05 * rng.standard_normal(2)), B)[0]
        cam = _camera(truth)
        bearings = [(i, wrap_angle(math.atan2(*(m - cam)[::-1]) - truth[2]) + 0.01 * rng.standard_normal())
                    for i, m in enumerate(LANDMARKS)
                    if abs(wrap_angle(math.atan2(*(m - cam)[::-1]) - truth[2])) <= FOV]
        for f in filters:
            f.predict(odo)
            for i, z in bearings:
                f.update(i, z, 0.01**2)
    return filters, c


def test_oc_ekf_gains_no_information_along_the_unobservable_directions() -> None:
    """The OC-EKF's linearised model keeps N unobservable: extra prior covariance N C N^T along it is carried
    unchanged (P_k + N_k C N_k^T) and changes no estimate, for the whole run; the standard EKF reduces it (gains
    information it cannot have: Huang, Mourikis & Roumeliotis, IJRR 2010)."""
    (a, b), c = _twin_runs(True)
    assert a.initialised.sum() >= 4
    n = a.unobservable_directions()
    np.testing.assert_allclose(b.covariance, a.covariance + n @ c @ n.T, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(b.state, a.state, rtol=0.0, atol=1e-12)
    (a, b), c = _twin_runs(False)
    n = a.unobservable_directions()
    extra = b.covariance - a.covariance
    # the standard EKF's Jacobians at successive estimates do not keep N unobservable: the prior along it is not
    # carried unchanged
    assert np.abs(extra - n @ c @ n.T).max() > 1e-3
    assert np.abs(b.state - a.state).max() > 1e-3


def test_oc_ekf_bearing_row_annihilates_the_unobservable_directions() -> None:
    """After an update the OC-EKF's bearing Jacobian (the projected row) has H N = 0 while the row at the estimate
    does not, and the translation directions are annihilated by both (the bearing is invariant to them)."""
    (a, _), _ = _twin_runs(True, steps=30)
    n = a.unobservable_directions()
    i = int(np.flatnonzero(a.initialised)[0])
    _, h = a.predicted_bearing(i)
    assert abs(h @ n[:, 0]) < 1e-12 and abs(h @ n[:, 1]) < 1e-12
    assert abs(h @ n[:, 2]) > 1e-6


def _after_parallax(divided_difference: bool, min_range: float = 0.6) -> EKFSLAM:
    """A filter that saw landmark 0 at the start and drove 0.6 m across its ray (its depth still poorly known)."""
    ekf = EKFSLAM(1, B, wheel_noise=0.05, camera_offset=OFFSET, min_range=min_range,
                  divided_difference=divided_difference)
    ekf.reset(np.zeros(3), 1e-6 * np.eye(3))
    ekf.update(0, 0.6, 1e-5)
    for _ in range(6):
        ekf.predict(np.array([0.1, 0.1]))
    return ekf


def test_divided_difference_update_predicts_the_bearing_spread_that_the_ekf_misses() -> None:
    """The innovation variance S - r of the DD2 update against the variance of the bearing over samples of the
    7 entries it depends on (Gaussian with the filter's mean and covariance): the EKF's H P H^T misses the curvature
    of the bearing in the poorly known inverse depth, DD2 accounts for it."""
    rng = np.random.default_rng(0)
    spread = {}
    for dd in (False, True):
        ekf = _after_parallax(dd)
        idx = [0, 1, 2, 3, 4, 5, 6]
        mean, cov = ekf.state[idx], ekf.covariance[np.ix_(idx, idx)]
        beta, _ = ekf.predicted_bearing(0)
        assert ekf.update(0, beta, 1e-5) == "updated"
        spread[dd] = ekf.last_innovation[1] - 1e-5
    samples = rng.multivariate_normal(mean, cov, size=20000, method="eigh")
    betas = np.array([bearing(q[:3], q[3:], OFFSET)[0] for q in samples])
    truth = np.var(wrap_angle(betas - beta))
    assert abs(spread[True] - truth) < 0.1 * truth, (spread, truth)
    assert spread[False] < 0.9 * truth and abs(spread[True] - truth) < 0.5 * abs(spread[False] - truth), (spread, truth)


def test_divided_difference_update_is_the_ekf_for_a_nearly_linear_bearing() -> None:
    """With a landmark at a tiny inverse depth (min_range 10 km: rho_0 = sigma_rho = 3.3e-5 1/m) the bearing is
    linear over the covariance and the DD2 update equals the EKF's."""
    a, b = _after_parallax(False, 1e4), _after_parallax(True, 1e4)
    for ekf in (a, b):
        assert ekf.update(0, ekf.predicted_bearing(0)[0] + 0.003, 1e-5) == "updated"
    assert b.last_innovation[1] == pytest.approx(a.last_innovation[1], rel=1e-6)
    np.testing.assert_allclose(b.state, a.state, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-6, atol=1e-15)


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="n_landmarks"):
        EKFSLAM(0, B)
    with pytest.raises(ValueError, match="half_axle"):
        EKFSLAM(2, -1.0)
    with pytest.raises(ValueError, match="both be 0"):
        EKFSLAM(2, B, wheel_noise=0.0, wheel_noise_floor=0.0)
    with pytest.raises(ValueError, match="min_range"):
        EKFSLAM(2, B, min_range=0.0)
    with pytest.raises(ValueError, match="observability_constrained must be True or False, got 'yes'"):
        EKFSLAM(2, B, observability_constrained="yes")
    with pytest.raises(ValueError, match="divided_difference must be True or False"):
        EKFSLAM(2, B, divided_difference=1)
    ekf = EKFSLAM(2, B)
    ekf.reset(np.zeros(3))
    with pytest.raises(ValueError, match="landmark"):
        ekf.update(2, 0.0, 1e-4)
    with pytest.raises(ValueError, match="variance"):
        ekf.update(0, 0.0, 0.0)
    with pytest.raises(ValueError, match="u must have shape"):
        ekf.predict(np.zeros(3))


# ----------------------------------------------------------------------------- the log inverse depth (log-dd-ekf)
@pytest.mark.parametrize("rho", [0.5, 2.0, 1e-3])
def test_log_inverse_depth_bearing_jacobians_match_central_differences(rho: float) -> None:
    pose = np.array([0.3, -0.2, 0.6])
    lm = np.array([0.1, 0.4, 0.2, math.log(rho)])
    beta, hp, hl = bearing(pose, lm, OFFSET, log_inverse_depth=True)
    # the same bearing as the inverse depth rho, and dh/d(ln rho) = rho dh/drho
    lin = bearing(pose, np.array([0.1, 0.4, 0.2, rho]), OFFSET)
    assert beta == pytest.approx(lin[0], abs=1e-13)
    assert hl[3] == pytest.approx(rho * lin[2][3], rel=1e-12)
    np.testing.assert_allclose(hp, _num_jac(lambda p: bearing(p, lm, OFFSET, log_inverse_depth=True)[0], pose),
                               atol=1e-7)
    np.testing.assert_allclose(hl, _num_jac(lambda q: bearing(pose, q, OFFSET, log_inverse_depth=True)[0], lm),
                               atol=1e-7)


def test_a_landmark_at_infinity_is_the_compass_of_its_ray() -> None:
    """ln rho = -inf (rho = 0): the bearing is phi - theta whatever the robot's position, in both forms."""
    for pose in (np.array([0.3, -0.2, 0.6]), np.array([-4.0, 7.0, -2.0])):
        beta, hp, hl = bearing(pose, np.array([0.1, 0.4, 0.2, -np.inf]), OFFSET, log_inverse_depth=True)
        assert beta == pytest.approx(float(wrap_angle(0.2 - pose[2])), abs=1e-15)
        np.testing.assert_array_equal(hp, [0.0, 0.0, -1.0])
        np.testing.assert_array_equal(hl, [0.0, 0.0, 1.0, 0.0])
        assert bearing(pose, np.array([0.1, 0.4, 0.2, 0.0]), OFFSET)[0] == beta
    with pytest.raises(ValueError, match="landmark must be finite"):
        bearing(np.zeros(3), np.array([0.1, 0.4, 0.2, -np.inf]), OFFSET)


def test_log_inverse_depth_to_euclidean_and_its_covariance_against_monte_carlo() -> None:
    """m = anchor + (cos phi, sin phi) exp(-s): the Jacobian by central differences, and J P J^T against the sample
    covariance of 200,000 points mapped from a small Gaussian on (x0, y0, phi, s) (5 % on rho)."""
    lm = np.array([0.5, -0.5, 0.7, math.log(0.4)])
    m, jac = landmark_point(lm, log_inverse_depth=True)
    np.testing.assert_allclose(m, [0.5 + math.cos(0.7) / 0.4, -0.5 + math.sin(0.7) / 0.4], atol=1e-12)
    np.testing.assert_allclose(jac, _num_jac(lambda q: landmark_point(q, log_inverse_depth=True)[0], lm), atol=1e-6)
    cov = np.diag([1e-4, 2e-4, 1e-5, 0.05**2])
    cov[0, 1] = cov[1, 0] = 5e-5
    rng = np.random.default_rng(3)
    q = rng.multivariate_normal(lm, cov, 200_000)
    rho = np.exp(q[:, 3])
    pts = q[:, :2] + np.stack([np.cos(q[:, 2]), np.sin(q[:, 2])], axis=1) / rho[:, None]
    np.testing.assert_allclose(np.cov(pts.T), jac @ cov @ jac.T, rtol=0.03, atol=1e-6)
    # the filter's Euclidean state is the same map of its block
    ekf = EKFSLAM(1, B, camera_offset=OFFSET, log_inverse_depth=True, max_range=MAX_RANGE)
    ekf.reset(np.zeros(3), np.diag([1e-4, 1e-4, 1e-5]))
    ekf.update(0, 0.3, 1e-5)
    est, ecov = ekf.euclidean()
    m, jac = landmark_point(ekf.state[3:7], log_inverse_depth=True)
    np.testing.assert_allclose(est[3:5], m, atol=1e-12)
    np.testing.assert_allclose(ecov[3:5, 3:5], jac @ ekf.covariance[3:7, 3:7] @ jac.T, atol=1e-12)


def test_log_inverse_depth_initialisation_is_consistent() -> None:
    """The prior of s = ln rho spans [1 / max_range, 1 / min_range] at two sigma, and the NEES of the initialisation
    alone over 4,000 Monte-Carlo draws (true pose from the prior, true depth from the prior of s, a noisy bearing)
    of (pose, phi, s), 5 degrees of freedom, has mean 5 within its 99.9 % chi-square bound."""
    ekf = EKFSLAM(1, B, camera_offset=OFFSET, min_range=0.6, log_inverse_depth=True, max_range=MAX_RANGE)
    assert ekf.log_rho0 - 2 * ekf.sigma_log_rho == pytest.approx(math.log(1 / MAX_RANGE))
    assert ekf.log_rho0 + 2 * ekf.sigma_log_rho == pytest.approx(math.log(1 / 0.6))
    rng = np.random.default_rng(11)
    pose, pose_cov, r = np.array([1.0, -1.0, 0.7]), np.diag([0.01, 0.02, 0.003]), 0.003**2
    n, total = 4000, 0.0
    keep = [0, 1, 2, 5, 6]
    for _ in range(n):
        true_pose = rng.multivariate_normal(pose, pose_cov)
        s = rng.normal(ekf.log_rho0, ekf.sigma_log_rho)
        beta = rng.uniform(-0.5, 0.5)
        true_phi = true_pose[2] + beta
        ekf.reset(pose, pose_cov)
        ekf.update(0, beta + rng.normal(0.0, math.sqrt(r)), r)
        e = ekf.state[keep] - np.array([*true_pose, true_phi, s])
        e[2], e[3] = wrap_angle(e[2]), wrap_angle(e[3])
        total += e @ np.linalg.solve(ekf.covariance[np.ix_(keep, keep)], e)
    lo, hi = chi2.ppf(0.0005, 5 * n) / n, chi2.ppf(0.9995, 5 * n) / n
    assert lo <= total / n <= hi, total / n


def test_log_inverse_depth_arguments() -> None:
    with pytest.raises(ValueError, match="log_inverse_depth=True needs max_range"):
        EKFSLAM(2, B, log_inverse_depth=True)
    with pytest.raises(ValueError, match="log_inverse_depth=True needs max_range"):
        EKFSLAM(2, B, min_range=0.6, log_inverse_depth=True, max_range=0.5)
    with pytest.raises(ValueError, match="log_inverse_depth must be True or False"):
        EKFSLAM(2, B, log_inverse_depth="yes", max_range=5.0)
    with pytest.raises(ValueError, match="max_range"):
        EKFSLAM(2, B, max_range=-1.0)


# ----------------------------------------------------------------------------- the Gaussian sum over the depth
def test_gaussian_sum_terms_and_their_moments_at_initialisation() -> None:
    """The terms span [1 / max_range, 1 / min_range] in geometric progression, neighbours two sigma apart; a new
    landmark's inverse depth is the moment-matched sum under equal weights, uncorrelated with the rest."""
    ekf = EKFSLAM(2, B, camera_offset=OFFSET, min_range=0.6, max_range=MAX_RANGE, depth_hypotheses=13)
    mu, sd = ekf.depth_means, ekf.depth_stds
    assert mu[0] == pytest.approx(1 / MAX_RANGE) and mu[-1] == pytest.approx(1 / 0.6)
    np.testing.assert_allclose(mu[1:] / mu[:-1], (MAX_RANGE / 0.6) ** (1 / 12), rtol=1e-12)
    np.testing.assert_allclose(mu[1:] - mu[:-1], 2 * sd[:-1], rtol=1e-12)
    ekf.reset(np.array([1.0, -1.0, 0.7]), np.diag([0.01, 0.02, 0.003]))
    assert ekf.update(1, 0.2, 1e-5) == "initialised" and not ekf.confirmed[1]
    x, p = ekf.state, ekf.covariance
    assert x[10] == pytest.approx(mu.mean())
    assert p[10, 10] == pytest.approx(np.mean(sd**2) + np.var(mu))
    assert np.count_nonzero(p[10]) == 1


@pytest.mark.parametrize("seed, inflation", [(0, 1.0), (1, 1.0), (2, 2.0), (3, 2.0), (4, 1.5)])
def test_gaussian_sum_moves_nothing_until_confirmed_and_confirms_the_term_holding_the_truth(seed: int,
                                                                                            inflation: float) -> None:
    """Driving straight past a landmark 2.9 m away (exact odometry, 3 mrad bearings): until one term holds the
    confirming weight the bearings change only the landmark's inverse depth entry (its moments), never the pose
    or the anchor; the confirmed term's two-sigma interval holds the true inverse depth, its variance is the term's
    with the std times ``depth_inflation``, and from then on the
    bearings update the state as usual (the gate rejecting about 1 % of them)."""
    rng = np.random.default_rng(seed)
    ekf = EKFSLAM(1, B, camera_offset=OFFSET, wheel_noise=1e-6, wheel_noise_floor=1e-7, min_range=0.6,
                  max_range=MAX_RANGE, depth_hypotheses=13, depth_confidence=0.999, depth_inflation=inflation)
    pose = np.zeros(3)
    ekf.reset(pose, np.diag([1e-6, 1e-6, 1e-7]))
    point, r = np.array([2.5, 1.5]), 0.003**2
    anchor = _camera(pose)
    true_rho = 1 / np.linalg.norm(point - anchor)
    confirmed_at, rejected = None, 0
    for k in range(60):
        if k:
            pose = motion(pose, np.array([0.05, 0.05]), B)[0]
            ekf.predict(np.array([0.05, 0.05]))
        d = point - _camera(pose)
        z = float(wrap_angle(math.atan2(d[1], d[0]) - pose[2])) + rng.normal(0.0, math.sqrt(r))
        before_x, before_p = ekf.state, ekf.covariance
        was = bool(ekf.confirmed[0])
        outcome = ekf.update(0, z, r)
        rejected += outcome == "rejected"
        if k and not was:
            keep = [0, 1, 2, 3, 4, 5]
            np.testing.assert_array_equal(ekf.state[keep], before_x[keep])
            np.testing.assert_array_equal(ekf.covariance[np.ix_(keep, keep)], before_p[np.ix_(keep, keep)])
        if ekf.confirmed[0] and confirmed_at is None:
            confirmed_at = k
            term = int(np.argmin(np.abs(ekf.depth_means - ekf.state[6])))
            assert ekf.state[6] == ekf.depth_means[term]
            assert ekf.covariance[6, 6] == pytest.approx((inflation * ekf.depth_stds[term]) ** 2, rel=1e-12)
            assert abs(true_rho - ekf.depth_means[term]) <= 2 * ekf.depth_stds[term], (true_rho, term)
        elif was and outcome == "updated":
            assert not np.array_equal(ekf.state[:3], before_x[:3])
    assert confirmed_at is not None and confirmed_at < 50
    assert rejected <= 4  # the 99 % gate: about 0.6 of the 60 expected
    assert abs(ekf.state[6] - true_rho) < 0.05 * true_rho


def test_gaussian_sum_arguments() -> None:
    with pytest.raises(ValueError, match="depth_hypotheses must be 0 or an integer >= 2, got 1"):
        EKFSLAM(2, B, max_range=5.0, depth_hypotheses=1)
    with pytest.raises(ValueError, match="depth_hypotheses > 0 needs max_range"):
        EKFSLAM(2, B, depth_hypotheses=5)
    with pytest.raises(ValueError, match="depth_hypotheses > 0 needs max_range"):
        EKFSLAM(2, B, max_range=5.0, depth_hypotheses=5, log_inverse_depth=True)
    with pytest.raises(ValueError, match="depth_confidence must be in"):
        EKFSLAM(2, B, max_range=5.0, depth_hypotheses=5, depth_confidence=1.0)
    with pytest.raises(ValueError, match="depth_inflation must be >= 1, got 0.5"):
        EKFSLAM(2, B, max_range=5.0, depth_hypotheses=5, depth_inflation=0.5)
