"""The active-SfM observer on simulated camera motion: convergence to the true structure, the assigned error
response, no convergence without excitation, stability of the discretisation, noise, and input checks."""

from __future__ import annotations

import numpy as np
import pytest
from estimator_sims import (
    WORLD_POINTS,
    cylinder_measure,
    plane_moments_measure,
    plane_points_measure,
    plane_polygon,
    points_measure,
    run_observer,
    sphere_measure,
    spherical_measure,
)

from vsenvs.camera import PinholeCamera
from vsenvs.estimators import (
    ActiveSfMObserver,
    CylinderModel,
    PerspectivePointsModel,
    PlaneMomentsModel,
    PlanePointsModel,
    SphereModel,
    SphericalPointModel,
)

TWIST = np.array([0.12, -0.06, 0.03, 0.03, -0.04, 0.05])
BIG_PLANE = plane_polygon(5, size=0.3, center=(0.02, -0.01, 0.8))
# Dense moments are most observable when retreating along the optical axis, discrete ones under lateral motion.
MOMENT_TWIST = {
    "dense": np.array([0.03, -0.02, -0.12, 0.02, 0.01, 0.05]),
    "discrete": np.array([0.06, -0.13, 0.0, 0.02, 0.01, 0.05]),
}


def _rel_error(run) -> np.ndarray:
    return np.linalg.norm(run.est - run.chi, axis=1) / np.linalg.norm(run.chi, axis=1)


def _first_time_below(run, level: float) -> float:
    rel = _rel_error(run)
    below = np.nonzero(rel < level)[0]
    return float(run.t[below[0]]) if below.size else np.inf


CONVERGENCE_CASES = {
    "points": lambda: (PerspectivePointsModel(4), points_measure(), TWIST, 2000.0),
    "spherical-point": lambda: (SphericalPointModel(), spherical_measure(), TWIST, 2000.0),
    "sphere": lambda: (SphereModel(), sphere_measure(), TWIST, 2000.0),
    "cylinder": lambda: (CylinderModel(), cylinder_measure(), TWIST, 2000.0),
    "plane-points": lambda: (PlanePointsModel(5), plane_points_measure(), TWIST, 2000.0),
    "plane-moments-dense": lambda: (
        PlaneMomentsModel(5, "dense"),
        plane_moments_measure(BIG_PLANE),
        MOMENT_TWIST["dense"],
        None,
    ),
    "plane-moments-discrete": lambda: (
        PlaneMomentsModel(5, "discrete"),
        plane_moments_measure(BIG_PLANE),
        MOMENT_TWIST["discrete"],
        None,
    ),
}


@pytest.mark.parametrize("name", list(CONVERGENCE_CASES))
def test_each_model_converges_to_the_true_structure_under_excitation(name: str) -> None:
    model, measure, twist, alpha = CONVERGENCE_CASES[name]()
    if alpha is None:  # moments: choose alpha for an initial error rate of 3/s at the initial observability
        s0, _ = measure(np.eye(4))
        alpha = ActiveSfMObserver.alpha_for_rate(3.0, model.sigma_min(s0, twist[:3]))
    observer = ActiveSfMObserver(model, alpha=alpha)
    run = run_observer(observer, measure, twist, dt=0.04, duration=3.0, chi0_scale=0.5)
    rel = _rel_error(run)
    t1 = _first_time_below(run, 0.01)
    print(f"{name}: alpha {alpha:.3g}, initial error {rel[0]:.2f}, 1 % reached at {t1:.2f} s, final {rel[-1]:.1e}")
    assert rel[0] == pytest.approx(0.5)
    assert np.all(run.sigma_min[1:] > 0.0)
    assert t1 < 2.0
    assert rel[-1] < 2e-3
    # The user-facing structure at the end matches the truth.
    truth = model.structure(run.chi[-1], measure(_final_pose(twist, 3.0))[0])
    np.testing.assert_allclose(observer.structure, truth, rtol=5e-3)


def _final_pose(twist: np.ndarray, duration: float, dt: float = 0.04) -> np.ndarray:
    from vsenvs.geometry import integrate_pose

    M = np.eye(4)
    for _ in range(int(round(duration / dt))):
        M = integrate_pose(M, twist, dt)
    return M


def _fit_critically_damped(t: np.ndarray, e: np.ndarray) -> tuple[float, float, float]:
    """Fit e(t) = (a + b t) exp(-lam t), least squares weighted by 1/|e|; 1-D search over lam."""
    w = 1.0 / np.abs(e)

    def solve(lam: float) -> tuple[float, np.ndarray]:
        B = np.column_stack([np.exp(-lam * t), t * np.exp(-lam * t)]) * w[:, None]
        coef, *_ = np.linalg.lstsq(B, e * w, rcond=None)
        return float(np.sum((B @ coef - e * w) ** 2)), coef

    grid = np.geomspace(0.05, 100.0, 600)
    cost = [solve(lam)[0] for lam in grid]
    k = int(np.argmin(cost))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    phi = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        m1, m2 = hi - phi * (hi - lo), lo + phi * (hi - lo)
        if solve(m1)[0] < solve(m2)[0]:
            hi = m2
        else:
            lo = m1
    lam = 0.5 * (lo + hi)
    coef = solve(lam)[1]
    return lam, float(coef[0]), float(coef[1])


def test_sphere_error_follows_the_assigned_critically_damped_response() -> None:
    """sigma^2 = |v|^2 is constant at constant v: chi_tilde = chi_tilde0 (1 + lam t) exp(-lam t), lam = sqrt(a) |v|."""
    v = np.array([0.1, -0.08, 0.06])
    twist = np.concatenate([v, [0.05, 0.1, -0.05]])
    alpha = 500.0
    observer = ActiveSfMObserver(SphereModel(), alpha=alpha, damping=1.0)
    run = run_observer(observer, sphere_measure(), twist, dt=0.02, duration=4.0, chi0_scale=0.5)
    e = (run.est - run.chi)[:, 0]
    assigned = np.sqrt(alpha) * np.linalg.norm(v)
    keep = np.abs(e) > 1e-7 * abs(e[0])
    lam, a, b = _fit_critically_damped(run.t[keep], e[keep])
    print(f"sphere: assigned rate {assigned:.4f} 1/s, fitted {lam:.4f} 1/s ({100 * (lam / assigned - 1):+.3f} %)")
    assert lam == pytest.approx(assigned, rel=0.10)
    assert lam == pytest.approx(assigned, rel=0.01)
    # s_tilde(0) = 0 gives chi_tilde_dot(0) = 0, i.e. b = lam a.
    assert a == pytest.approx(e[0], rel=1e-3)
    assert b == pytest.approx(lam * a, rel=0.02)


def test_sphere_overdamped_assignment_sets_the_slow_pole() -> None:
    """With damping zeta = 2 the slow pole is sqrt(alpha)|v| (zeta - sqrt(zeta^2 - 1))."""
    v = np.array([0.1, -0.08, 0.06])
    alpha, zeta = 2000.0, 2.0
    observer = ActiveSfMObserver(SphereModel(), alpha=alpha, damping=zeta)
    run = run_observer(observer, sphere_measure(), np.concatenate([v, np.zeros(3)]), 0.02, 4.0, chi0_scale=0.5)
    e = np.abs((run.est - run.chi)[:, 0])
    lam = np.sqrt(alpha) * np.linalg.norm(v)
    slow, fast = lam * (zeta - np.sqrt(zeta**2 - 1)), lam * (zeta + np.sqrt(zeta**2 - 1))
    tail = run.t > 5.0 / fast
    rate = -np.polyfit(run.t[tail], np.log(e[tail]), 1)[0]
    print(f"sphere zeta=2: assigned slow pole {slow:.4f} 1/s, fitted {rate:.4f} 1/s")
    assert rate == pytest.approx(slow, rel=0.02)


NO_EXCITATION = {
    "points": (PerspectivePointsModel(4), points_measure()),
    "spherical-point": (SphericalPointModel(), spherical_measure()),
    "sphere": (SphereModel(), sphere_measure()),
    "cylinder": (CylinderModel(), cylinder_measure()),
    "plane-moments-dense": (PlaneMomentsModel(5, "dense"), plane_moments_measure(BIG_PLANE)),
}


@pytest.mark.parametrize("name", list(NO_EXCITATION))
def test_pure_rotation_leaves_the_estimation_error_unchanged(name: str) -> None:
    model, measure = NO_EXCITATION[name]
    twist = np.array([0.0, 0.0, 0.0, 0.1, -0.15, 0.2])
    observer = ActiveSfMObserver(model, alpha=2000.0 if model.p < 3 else 1e6)
    run = run_observer(observer, measure, twist, dt=0.04, duration=2.0, chi0_scale=0.5)
    assert np.all(run.sigma_min[1:] == 0.0)
    if isinstance(model, PerspectivePointsModel):
        # chi and chi_hat both follow chi_dot = (y wx - x wy) chi: the ratio, i.e. the relative depth error, stays.
        ratio = run.est / run.chi
        np.testing.assert_allclose(ratio, 0.5, atol=1e-6)
    else:
        # |chi_hat - chi| is preserved (constant for sphere, cylinder, spherical point; rotated for the plane).
        err = np.linalg.norm(run.est - run.chi, axis=1)
        np.testing.assert_allclose(err, err[0], rtol=1e-6)
    # s_hat keeps tracking s (the residual is the O(dt^2) error of interpolating the measurement).
    scale = 1.0 + np.max(np.abs(model.feature(measure(np.eye(4))[0])))
    assert np.max(run.s_err) < 1e-4 * scale


def test_translation_along_the_projection_ray_leaves_the_depth_error_unchanged() -> None:
    P = WORLD_POINTS[:1]
    ray = P[0] / np.linalg.norm(P[0])
    twist = np.concatenate([0.2 * ray, np.zeros(3)])
    observer = ActiveSfMObserver(PerspectivePointsModel(1), alpha=2000.0)
    run = run_observer(observer, points_measure(P), twist, dt=0.04, duration=2.0, chi0_scale=0.5)
    Z, Z_hat = 1.0 / run.chi[:, 0], 1.0 / run.est[:, 0]
    assert Z[-1] < Z[0] - 0.3  # the camera did approach the point
    np.testing.assert_allclose(Z_hat - Z, Z[0], atol=1e-6)  # Z_hat(0) = 2 Z(0): the error Z_hat - Z stays Z(0)
    assert np.max(np.abs(run.sigma_min[1:])) < 1e-20


def test_n_points_observer_only_stalls_on_the_point_whose_ray_is_followed() -> None:
    ray = WORLD_POINTS[0] / np.linalg.norm(WORLD_POINTS[0])
    twist = np.concatenate([0.2 * ray, np.zeros(3)])
    observer = ActiveSfMObserver(PerspectivePointsModel(4), alpha=5000.0)
    run = run_observer(observer, points_measure(), twist, dt=0.04, duration=2.5, chi0_scale=0.5)
    rel = np.abs(run.est / run.chi - 1.0)
    assert rel[-1, 0] > 0.2  # no information on point 0
    assert np.all(rel[-1, 1:] < 1e-2)  # the others are excited by the same translation
    assert np.max(np.abs(run.sigma_min[1:])) < 1e-20  # sigma_min is the stalled point's


def test_coarse_steps_with_large_gains_stay_stable_and_match_a_fine_integration() -> None:
    twist = np.array([0.25, -0.15, 0.05, 0.1, -0.1, 0.2])
    alpha = 1e5  # error rate sqrt(alpha) sigma ~ 90 1/s, 4.5 times the 0.05 s step
    coarse = ActiveSfMObserver(PerspectivePointsModel(4), alpha=alpha, d2=200.0)
    fine = ActiveSfMObserver(PerspectivePointsModel(4), alpha=alpha, d2=200.0, max_step=0.001)
    run_c = run_observer(coarse, points_measure(), twist, dt=0.05, duration=1.0)
    run_f = run_observer(fine, points_measure(), twist, dt=0.05, duration=1.0)
    dev = np.max(np.abs(run_c.est - run_f.est) / run_f.chi)
    print(f"dt 0.05 s, alpha 1e5: {coarse.substeps} RK4 sub-steps vs 50: max relative deviation {dev:.1e}")
    assert np.all(np.isfinite(run_c.est))
    assert dev < 1e-3
    assert np.max(_rel_error(run_c)[-5:]) < 1e-3
    assert coarse.substeps <= 20


def test_ill_conditioned_plane_moments_sub_step_more_and_match_a_fine_integration() -> None:
    """Dense moments under axial motion: sigma_max / sigma_min ~ 50, so the fast modes are 50 times the slow one."""
    model = PlaneMomentsModel(5, "dense")
    measure = plane_moments_measure(BIG_PLANE)
    twist = MOMENT_TWIST["dense"]
    s0, _ = measure(np.eye(4))
    alpha = ActiveSfMObserver.alpha_for_rate(8.0, model.sigma_min(s0, twist[:3]))
    coarse = ActiveSfMObserver(model, alpha=alpha)
    fine = ActiveSfMObserver(model, alpha=alpha, max_step=0.001)
    run_c = run_observer(coarse, measure, twist, dt=0.04, duration=1.0)
    run_f = run_observer(fine, measure, twist, dt=0.04, duration=1.0)
    dev = np.max(np.linalg.norm(run_c.est - run_f.est, axis=1) / np.linalg.norm(run_f.chi, axis=1))
    print(f"plane moments, alpha {alpha:.2g}: {coarse.substeps} sub-steps, max deviation from 40 sub-steps {dev:.1e}")
    assert 8 <= coarse.substeps <= 40
    assert dev < 1e-4
    assert _rel_error(run_c)[-1] < 1e-2


def test_constant_gain_observer_also_converges() -> None:
    observer = ActiveSfMObserver(PerspectivePointsModel(4), alpha=2000.0, H=8.0)
    run = run_observer(observer, points_measure(), TWIST, dt=0.04, duration=4.0)
    assert _rel_error(run)[-1] < 1e-3


def test_pixel_noise_keeps_the_estimate_bounded() -> None:
    camera = PinholeCamera.default()
    pixel_std = 0.5
    std = pixel_std / camera.fx
    rng = np.random.default_rng(42)
    observer = ActiveSfMObserver(PerspectivePointsModel(4), alpha=2000.0)

    def noisy(s: np.ndarray) -> np.ndarray:
        return s + rng.normal(0.0, std, s.shape)

    run = run_observer(observer, points_measure(), TWIST, dt=0.04, duration=6.0, noise=noisy)
    rel = np.abs(run.est / run.chi - 1.0)
    steady = rel[run.t > 3.0]
    rms = float(np.sqrt(np.mean(steady**2)))
    worst = float(np.max(steady))
    print(f"active SfM, 4 points, {pixel_std} px noise: steady relative depth error rms {rms:.4f}, max {worst:.4f}")
    assert np.all(np.isfinite(run.est))
    assert rms < 0.03
    assert worst < 0.1


def test_reset_without_measurement_initialises_on_the_first_update() -> None:
    model = PerspectivePointsModel(4)
    s, chi = points_measure()(np.eye(4))
    observer = ActiveSfMObserver(model, alpha=2000.0)
    assert observer.reset(0.5 * chi).shape == (4,)
    assert np.isnan(observer.sigma_min)
    est = observer.update(s, TWIST, 0.04)
    np.testing.assert_array_equal(est, 0.5 * chi)
    np.testing.assert_array_equal(observer.s_hat, s.reshape(-1))
    assert observer.sigma_min == pytest.approx(model.sigma_min(s, TWIST[:3]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": -1.0}, "alpha"),
        ({"damping": 0.0}, "damping"),
        ({"d2": -2.0}, "d2"),
        ({"d1_min": -1.0}, "d1_min"),
        ({"H": -1.0}, "H"),
        ({"H": np.diag([1.0] * 7 + [-1.0])}, "H must be symmetric positive definite"),
        ({"H": np.eye(3)}, "H must be"),
        ({"max_step": 0.0}, "max_step"),
        ({"max_substeps": 0}, "max_substeps"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ActiveSfMObserver(PerspectivePointsModel(4), **kwargs)


def test_bad_step_arguments_raise_value_error_naming_them() -> None:
    model = PerspectivePointsModel(4)
    s, chi = points_measure()(np.eye(4))
    observer = ActiveSfMObserver(model)
    with pytest.raises(RuntimeError, match="reset"):
        observer.update(s, TWIST, 0.04)
    with pytest.raises(ValueError, match="model"):
        ActiveSfMObserver("points")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="initial_estimate"):
        observer.reset(np.ones(3))
    with pytest.raises(ValueError, match="initial_estimate"):
        observer.reset([1.0, np.nan, 1.0, 1.0])
    observer.reset(chi, s)
    bad_s = s.copy()
    bad_s[1, 0] = np.inf
    with pytest.raises(ValueError, match="measurement"):
        observer.update(bad_s, TWIST, 0.04)
    with pytest.raises(ValueError, match="measurement"):
        observer.update(s[:3], TWIST, 0.04)
    with pytest.raises(ValueError, match="velocity"):
        observer.update(s, TWIST[:3], 0.04)
    with pytest.raises(ValueError, match="velocity"):
        observer.update(s, np.full(6, np.nan), 0.04)
    with pytest.raises(ValueError, match="dt"):
        observer.update(s, TWIST, 0.0)
    with pytest.raises(ValueError, match="dt"):
        observer.update(s, TWIST, float("nan"))
    np.testing.assert_array_equal(observer.estimate, chi)  # rejected updates leave the state alone


def _draw_case(name: str, rng: np.random.Generator, dt: float):
    """(model, s0, s1, chi) of a random but valid measurement pair for the compiled models."""
    if name == "points":
        s0 = rng.uniform(-0.4, 0.4, (4, 2))
        return PerspectivePointsModel(4), s0, s0 + dt * rng.normal(0.0, 0.3, (4, 2)), rng.uniform(0.5, 4.0, 4)
    if name == "plane-points":
        s0 = rng.uniform(-0.4, 0.4, (4, 2))
        return PlanePointsModel(4), s0, s0 + dt * rng.normal(0.0, 0.3, (4, 2)), rng.uniform(0.5, 4.0, 4)
    center = np.array([0.05, -0.03, 0.7]) + rng.normal(0.0, 0.05, 3)
    R = rng.uniform(0.02, 0.08)
    if name == "sphere":
        s0 = SphereModel.measure(center, R)[0]
        return SphereModel(), s0, s0 + dt * rng.normal(0.0, 0.5, 3), np.array([1.0 / R])
    axis = rng.normal(size=3)
    s0 = CylinderModel.measure(center, axis, R)[0]
    s1 = s0 + dt * rng.normal(0.0, 0.5, 6)
    return CylinderModel(), s0, s1, np.array([1.0 / R])


@pytest.mark.parametrize("name", ["points", "plane-points", "sphere", "cylinder"])
@pytest.mark.parametrize("alpha", [200.0, 3e4])
def test_compiled_update_equals_the_generic_rk4(name: str, alpha: float) -> None:
    """The compiled updates (closed-form gain) against the observer's generic path: sub-steps from
    ``_fast_rate``, RK4 on the generic right-hand side (full H from the SVD of Omega)."""
    from vsenvs.estimators.active_sfm import _RATE_STEP
    from vsenvs.estimators.sfm_models import SfMModel

    rng = np.random.default_rng(5)
    dt = 0.04
    substeps = set()
    for _ in range(10):
        model, s0, s1, chi = _draw_case(name, rng, dt)
        assert model.has_compiled_update
        obs = ActiveSfMObserver(model, alpha=alpha)
        gains = (obs.alpha, obs.damping, obs.d2, obs.d1_min)
        u = np.concatenate([rng.normal(0.0, 0.15, 3), rng.normal(0.0, 0.4, 3)])
        obs.reset(chi, s0)
        obs._s_hat = obs._s_hat + rng.normal(0.0, 1e-3, model.m)
        s_hat = obs._s_hat.copy()
        got = obs.update(s1, u, dt)
        fast = max(obs._fast_rate(s0, u, chi), obs._fast_rate(s1, u, chi))
        n = min(max(int(np.ceil(dt * fast / _RATE_STEP)), int(np.ceil(dt / obs.max_step)), 1), obs.max_substeps)
        assert obs.substeps == n
        substeps.add(n)
        h, c = dt / n, chi.copy()
        for i in range(n):
            sa, sm, sb = (s0 + t * (s1 - s0) for t in (i / n, (i + 0.5) / n, (i + 1) / n))
            k1 = SfMModel._observer_rhs(model, sa, u, s_hat, c, gains, None)
            k2 = SfMModel._observer_rhs(model, sm, u, s_hat + 0.5 * h * k1[0], c + 0.5 * h * k1[1], gains, None)
            k3 = SfMModel._observer_rhs(model, sm, u, s_hat + 0.5 * h * k2[0], c + 0.5 * h * k2[1], gains, None)
            k4 = SfMModel._observer_rhs(model, sb, u, s_hat + h * k3[0], c + h * k3[1], gains, None)
            s_hat = s_hat + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            c = c + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        np.testing.assert_allclose(got, c, rtol=1e-10)
        np.testing.assert_allclose(obs.s_hat, s_hat, atol=1e-12)
        assert obs.sigma_min == pytest.approx(model.sigma_min(s1, u[:3]), rel=1e-12)
    if alpha > 1e4:
        assert max(substeps) > 2  # the fast gains need more than the minimum number of sub-steps
