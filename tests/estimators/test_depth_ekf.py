"""The EKF depth estimator: its Jacobian, convergence on the active-SfM trajectories, and the consistency of its
innovations with the noise it is told."""

from __future__ import annotations

import numpy as np
import pytest
from estimator_sims import WORLD_POINTS, points_measure, run_observer

from vsenvs.estimators import PerspectivePointsModel, PointDepthEKF

TWIST = np.array([0.12, -0.06, 0.03, 0.03, -0.04, 0.05])


class _Recorder:
    """Runs the EKF through ``run_observer`` and keeps the NIS of every update."""

    def __init__(self, ekf: PointDepthEKF) -> None:
        self.ekf = ekf
        self.nis: list[np.ndarray] = []

    def reset(self, chi0: np.ndarray, measurement: np.ndarray) -> np.ndarray:
        return self.ekf.reset(chi0, measurement)

    def update(self, measurement: np.ndarray, velocity: np.ndarray, dt: float) -> np.ndarray:
        est = self.ekf.update(measurement, velocity, dt)
        self.nis.append(self.ekf.nis.copy())
        return est

    @property
    def sigma_min(self) -> float:
        return self.ekf.sigma_min


def test_jacobian_matches_finite_differences_of_the_model() -> None:
    rng = np.random.default_rng(2)
    X = np.column_stack([rng.uniform(-0.4, 0.4, 6), rng.uniform(-0.4, 0.4, 6), rng.uniform(0.5, 2.0, 6)])
    u = rng.normal(0.0, 0.3, 6)
    F, J = PointDepthEKF._dynamics(X, u)
    h = 1e-6
    for j in range(3):
        dX = np.zeros(3)
        dX[j] = h
        Fp, _ = PointDepthEKF._dynamics(X + dX, u)
        Fm, _ = PointDepthEKF._dynamics(X - dX, u)
        np.testing.assert_allclose(J[:, :, j], (Fp - Fm) / (2 * h), atol=1e-8)
    # The model is the active-SfM point model: f_s + Omega^T chi and f_chi.
    model = PerspectivePointsModel(6)
    s = X[:, :2]
    np.testing.assert_allclose(F[:, :2].reshape(-1), model.f_s(s, u[3:]) + model.omega(s, u[:3]).T @ X[:, 2])
    np.testing.assert_allclose(F[:, 2], model.f_chi(s, X[:, 2], u))


def test_ekf_converges_on_the_same_trajectory() -> None:
    ekf = PointDepthEKF(4, measurement_std=1e-3)
    run = run_observer(ekf, points_measure(), TWIST, dt=0.04, duration=3.0, chi0_scale=0.5)
    rel = np.max(np.abs(run.est / run.chi - 1.0), axis=1)
    t1 = run.t[np.nonzero(rel < 0.01)[0][0]]
    print(f"EKF, 4 points from twice the depth: 1 % reached at {t1:.2f} s, final {rel[-1]:.1e}")
    assert rel[0] == pytest.approx(0.5)
    assert t1 < 1.5
    assert rel[-1] < 1e-3
    np.testing.assert_allclose(ekf.structure, 1.0 / run.chi[-1], rtol=1e-3)


@pytest.mark.parametrize(("told", "consistent"), [(1e-3, True), (3e-4, False)])
def test_normalised_innovation_squared_matches_the_measurement_noise(told: float, consistent: bool) -> None:
    """NIS of a consistent filter is chi-square with 2 dof: its mean over N samples is 2 +- 2 sqrt(1/N)."""
    true_std = 1e-3
    rng = np.random.default_rng(1)
    rec = _Recorder(PointDepthEKF(4, measurement_std=told))
    run_observer(
        rec, points_measure(), TWIST, dt=0.04, duration=8.0, noise=lambda s: s + rng.normal(0.0, true_std, s.shape)
    )
    nis = np.array(rec.nis)[50:]  # after the 2-s transient
    mean, bound = float(nis.mean()), 3.0 * 2.0 / np.sqrt(nis.size)
    print(f"EKF told std {told:g} (true {true_std:g}): mean NIS {mean:.3f} over {nis.size} samples, 2 +- {bound:.3f}")
    assert (abs(mean - 2.0) < bound) == consistent
    if consistent:
        # Fraction inside the 95 % chi-square(2) gate -2 ln(0.05) = 5.99.
        inside = float(np.mean(nis < -2.0 * np.log(0.05)))
        assert inside == pytest.approx(0.95, abs=0.03)


def test_ekf_steady_state_under_pixel_noise() -> None:
    rng = np.random.default_rng(4)
    std = 0.5 / 415.692  # 0.5 px on the default camera
    ekf = PointDepthEKF(4, measurement_std=std)
    run = run_observer(
        ekf, points_measure(), TWIST, dt=0.04, duration=6.0, noise=lambda s: s + rng.normal(0.0, std, s.shape)
    )
    rel = np.abs(run.est / run.chi - 1.0)[run.t > 3.0]
    rms = float(np.sqrt(np.mean(rel**2)))
    print(f"EKF, 4 points, 0.5 px noise: steady relative depth error rms {rms:.4f}, max {float(np.max(rel)):.4f}")
    assert rms < 0.02


def test_ekf_gains_no_depth_information_from_pure_rotation() -> None:
    ekf = PointDepthEKF(4)
    run = run_observer(ekf, points_measure(), np.array([0.0, 0.0, 0.0, 0.1, -0.15, 0.2]), 0.04, 2.0, 0.5)
    # The estimate stays at half the true inverse depth (up to the first-order Euler prediction error).
    np.testing.assert_allclose(run.est / run.chi, 0.5, rtol=1e-3)
    assert np.all(run.sigma_min[1:] == 0.0)


def test_bad_input_raises_value_error_naming_the_argument() -> None:
    for kwargs, match in [
        ({"n_points": 0}, "n_points"),
        ({"measurement_std": 0.0}, "measurement_std"),
        ({"q_s": -1.0}, "q_s"),
        ({"q_chi": np.nan}, "q_chi"),
        ({"max_step": 0.0}, "max_step"),
    ]:
        with pytest.raises(ValueError, match=match):
            PointDepthEKF(**kwargs)
    s, chi = PerspectivePointsModel.measure(WORLD_POINTS)
    ekf = PointDepthEKF(4)
    with pytest.raises(RuntimeError, match="reset"):
        ekf.update(s, TWIST, 0.04)
    with pytest.raises(ValueError, match="initial_estimate"):
        ekf.reset(chi[:3])
    with pytest.raises(ValueError, match="initial_std"):
        ekf.reset(chi, initial_std=-1.0)
    ekf.reset(chi, s)
    with pytest.raises(ValueError, match="measurement"):
        ekf.update(s[:2], TWIST, 0.04)
    with pytest.raises(ValueError, match="measurement"):
        ekf.update(np.full_like(s, np.nan), TWIST, 0.04)
    with pytest.raises(ValueError, match="velocity"):
        ekf.update(s, np.ones(5), 0.04)
    with pytest.raises(ValueError, match="dt"):
        ekf.update(s, TWIST, -0.04)
