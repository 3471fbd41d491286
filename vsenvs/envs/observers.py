"""How the environments build their observers from :mod:`vsenvs.estimators` (one place for the defaults)."""

from __future__ import annotations

import numpy as np
from numba import njit

from vsenvs._checks import as_array
from vsenvs.camera import PinholeCamera
from vsenvs.estimators.active_sfm import ActiveSfMObserver
from vsenvs.estimators.ekf import PointDepthEKF
from vsenvs.estimators.sfm_models import PerspectivePointsModel, SfMModel

__all__ = ["POINT_OBSERVERS", "DEFAULT_POINT_ALPHA", "draw_initial_factor", "point_model", "make_point_observer",
           "point_chi", "relative_error"]

POINT_OBSERVERS = ("active-sfm", "ekf")
#: alpha of the active-SfM point observer: at 0.1 m/s lateral speed (sigma^2 = 0.01 /s^2) the assigned error
#: response has natural frequency sqrt(alpha) sigma = 4.5 rad/s (settling in about 1 s).
DEFAULT_POINT_ALPHA = 2000.0


_SIGNS = np.array([-1.0, 1.0])


@njit(cache=True)
def relative_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """``mean_k |estimate_k - truth_k| / truth_k`` over (N,) arrays: the estimation error of the inverse depths of
    points and of the inverse radius (summed in index order, then divided by N)."""
    n = truth.shape[0]
    total = 0.0
    for k in range(n):
        total += abs((estimate[k] - truth[k]) / truth[k])
    return total / n


def draw_initial_factor(rng: np.random.Generator, size: int) -> np.ndarray:
    """Multiplicative error (size,) of an observer's initial estimate: log-uniform in [1/2, 1/1.25] U [1.25, 2],
    independently (the start of every estimation environment: the true value times this factor)."""
    mag = np.exp(rng.uniform(np.log(1.25), np.log(2.0), size=size))
    sign = _SIGNS[rng.integers(0, 2, size=size)]  # the draws of rng.choice(_SIGNS, size), at half its cost
    return mag**sign


def point_model(n_points: int) -> PerspectivePointsModel:
    """The structure model of N points in planar projection (chi = 1/Z)."""
    return PerspectivePointsModel(n_points)


def make_point_observer(kind: str, n_points: int, s0: np.ndarray, chi0: np.ndarray, gain: float | None,
                        pixel_noise: float, camera: PinholeCamera) -> ActiveSfMObserver | PointDepthEKF:
    """An observer of the inverse depths of N points, reset to ``chi0`` (N,) at the first measurement ``s0``.

    ``kind`` is "active-sfm" (gain = alpha, default :data:`DEFAULT_POINT_ALPHA`) or "ekf" (measurement std =
    max(pixel_noise, 0.5 px) / f in normalized units; prior std of chi 100 % of the initial estimate).
    """
    s0 = np.asarray(s0, dtype=np.float64).reshape(n_points, 2)
    if kind == "active-sfm":
        obs = ActiveSfMObserver(point_model(n_points), alpha=DEFAULT_POINT_ALPHA if gain is None else gain)
    else:
        f = 0.5 * (camera.fx + camera.fy)
        obs = PointDepthEKF(n_points, measurement_std=max(pixel_noise, 0.5) / f)
    obs.reset(chi0, measurement=s0)
    return obs


def point_chi(observer: ActiveSfMObserver | PointDepthEKF) -> np.ndarray:
    """The observer's current inverse depths (N,) in 1/m."""
    return observer.estimate

#: alpha of the sphere and cylinder radius observers (s = p0/R, chi = 1/R). The error obeys exactly
#: chi_tilde'' + 2 w_n chi_tilde' + w_n^2 chi_tilde = 0 with w_n = sqrt(alpha) sigma, sigma = |v| (sphere) or
#: |(I - a a^T) v| (cylinder), starting at rest (s_hat(0) = s(0)): chi_tilde(t) = chi_tilde(0) (1 + w_n t) e^(-w_n t).
#: At 0.1 m/s, w_n = 6 rad/s and the 2 % tolerance is reached from a 100 % initial error in 5.83 / w_n = 0.97 s.
DEFAULT_SPHERE_ALPHA = 3600.0
DEFAULT_CYLINDER_ALPHA = 3600.0
#: alpha of the plane observer from point markers (per point chi_k = 1/Z_k): w_n = 6 rad/s at 0.1 m/s lateral.
DEFAULT_PLANE_POINTS_ALPHA = 3600.0
#: alpha of the plane observer from the moments of a polygon (chi = (A, B, C)). The singular values of Omega differ
#: by two orders of magnitude: for the PlaneStructure pentagon at 0.7 m and 0.1 m/s, ~0.08 on C but ~1e-3 on the tilt
#: (A, B), whose modes then have w_n = sqrt(alpha) sigma ~ 1.7 rad/s; a larger alpha speeds them up but amplifies the
#: pixel noise (measured: 0.5 px of noise leaves a 2-13 % plane error with alpha = 3e6, 3-13 % with 1e7).
DEFAULT_PLANE_MOMENTS_ALPHA = 3.0e6


def make_radius_observer(model: SfMModel, radius: float, options: dict, rng: np.random.Generator,
                         gain: float | None, default_alpha: float, s0: np.ndarray) -> ActiveSfMObserver:
    """The active-SfM observer of one inverse radius chi = 1/R (sphere, cylinder), reset from ``options`` or drawn.

    ``options["initial_estimate"]`` (one 1/R-hat > 0, in 1/m) sets the initial estimate; otherwise it is the true
    one times :func:`draw_initial_factor`. ``s0`` is the first measurement (ignored when not finite: the target
    was not seen).
    """
    if "initial_estimate" in options:
        chi0 = np.atleast_1d(as_array("options['initial_estimate']", options["initial_estimate"]))
        if chi0.shape != (1,) or chi0[0] <= 0.0:
            raise ValueError(f"options['initial_estimate'] must be one inverse radius 1/R-hat > 0 (1/m), got "
                             f"{chi0.tolist()}")
    else:
        chi0 = (1.0 / radius) * draw_initial_factor(rng, 1)
    observer = ActiveSfMObserver(model, alpha=default_alpha if gain is None else gain)
    observer.reset(chi0, measurement=s0 if np.all(np.isfinite(s0)) else None)
    return observer


def radius_estimate(observer: ActiveSfMObserver) -> float:
    """The observer's radius estimate 1/chi-hat (m); infinity while chi-hat <= 1e-6 1/m."""
    chi_hat = float(observer.estimate[0])
    return 1.0 / chi_hat if chi_hat > 1e-6 else np.inf


def radius_estimation(observer: ActiveSfMObserver, model: SfMModel, radius: float, s: np.ndarray, visible: bool,
                      v: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, float]:
    """(relative error |chi-hat - chi| / chi, chi-hat (1,), chi (1,), sigma_min at the measured s and velocity v)."""
    chi = np.array([1.0 / radius])
    chi_hat = observer.estimate
    err = float(relative_error(chi_hat, chi))
    sigma = model._sigma_min(s, v) if visible else 0.0  # the env's own finite measurement and twist
    return err, chi_hat, chi, float(sigma)
