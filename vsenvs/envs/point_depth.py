"""PointDepth-v0: move the camera so that the depth of observed points is estimated fast."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_choice, check_int, check_positive
from vsenvs.envs import observers
from vsenvs.envs.base import Measurement, VisualServoEnv
from vsenvs.envs.measure import measure_markers
from vsenvs.envs.observers import relative_error
from vsenvs.estimators.point_kernels import points_sigma_min

__all__ = ["PointDepthEnv", "draw_initial_factor"]

MARKER_RGBA = (1.0, 0.0, 0.0, 1.0)


#: re-exported (public since v0): the draw lives with the observers, whose initial estimate it sets.
draw_initial_factor = observers.draw_initial_factor


@njit(cache=True)
def _depth_errors(chi_hat: np.ndarray, cP: np.ndarray, s: np.ndarray, v: np.ndarray
                  ) -> tuple[float, np.ndarray, np.ndarray, float, float]:
    """The estimation quantities of a step, with chi = 1/Z of the camera-frame points cP (N, 3) and
    Z_hat = 1/chi_hat (inf where chi_hat <= 1e-6 1/m):
    ``(mean_k |chi_hat_k - chi_k| / chi_k, chi (N,), Z_hat (N,), mean_k clip(Z_hat_k, 0.05, 10), sigma_min)``,
    sigma_min being the observability ``min_k |(x_k vz - vx, y_k vz - vy)|^2`` at the measured points s (2N,) or
    (N, 2) for the linear velocity v (3,) (docs/maths.md#sfm-point)."""
    n = chi_hat.shape[0]
    chi, z_hat = np.empty(n), np.empty(n)
    centroid = 0.0
    for k in range(n):
        chi[k] = 1.0 / cP[k, 2]
        z_hat[k] = 1.0 / chi_hat[k] if chi_hat[k] > 1e-6 else np.inf
        centroid += min(max(z_hat[k], 0.05), 10.0)
    return relative_error(chi_hat, chi), chi, z_hat, centroid / n, points_sigma_min(s.reshape(n, 2), v)


class PointDepthEnv(VisualServoEnv):
    """Estimate the depth of N observed points (default 1) as fast as possible at a bounded camera speed.

    ## Description

    The camera (on the Panda's hand, or free-flying) observes N static points, drawn per episode in front of it.
    The env's observer (active structure-from-motion nonlinear observer by default, ``observer="ekf"`` for the
    extended Kalman filter) estimates the inverse depth chi = 1/Z of each point from the measured image points and
    the known camera twist. The agent moves the camera; the depth becomes observable only under translation that is
    not along the projection rays (docs/maths.md#sfm-point): the observability is ``sigma_min = min_k |A_k v|^2``.

    ## Action space

    ``Box(-1, 1, (6,), float32)``: camera twist (v, w) in the camera frame, linear first; v is scaled by
    ``max_linear_velocity`` (m/s) and limited in norm to it, w by ``max_angular_velocity`` (rad/s) per component.

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 2N-1 | measured normalized image points (x1, y1, x2, y2, ...) | - | [-2, 2] |
    | 2N .. 3N-1 | estimated depths Z-hat_k = 1/chi-hat_k | m | [0, 5] |
    | 3N .. 3N+5 | the twist applied during the last step, divided by the action scale | - | [-1, 1] |

    ``obs_mode="rgb"``: the eye-in-hand image (84 x 84 x 3 uint8 by default); ``"rgb+features"``: a Dict of both.

    ## Rewards

    ``reward = sum(info["reward_terms"].values())`` with
    ``estimation = -w_e min(e, 2)``, e = mean_k |chi-hat_k - chi_k| / chi_k (relative inverse-depth error);
    ``effort = -w_u |a|^2 / 6``; ``visibility = -w_v`` when a point is lost. Defaults w_e = 1, w_u = 0.01,
    w_v = 50 (losing the target must cost more than estimating: at w_v = 1 a policy that pushes the target out of
    view in a few steps earns more than one that estimates, and PPO learns exactly that).

    ## Starting state

    Each point at normalized position (x, y) uniform in [-0.25, 0.25]^2 and depth Z uniform in [0.5, 1.0] m from
    the camera's starting pose (the Panda's home pose, or the free camera's default pose). The initial estimate of
    each chi is the true one times a factor log-uniform in [1/2, 1/1.25] U [1.25, 2]. ``reset(options=...)``
    accepts ``"points"`` ((N, 3) camera-frame positions, m) and ``"initial_depths"`` ((N,) Z-hat(0), m).

    ## Episode end

    Success (terminated, ``info["is_success"]``): the relative error stays below 2 % for 0.2 s. Failure
    (terminated): a point leaves the image (2-pixel margin) or goes behind the camera. Truncation: 150 steps (6 s).

    ## Arguments

    The common arguments of :class:`vsenvs.envs.base.VisualServoEnv` (``robot``, ``dt`` = 0.04 s, ``obs_mode``,
    ``measurement``, ``pixel_noise``, ``camera``, ``max_linear_velocity`` = 0.1 m/s, ``max_angular_velocity``
    = 0.5 rad/s, ``reward_weights``, ``render_mode``, ``image_size``, ``control_mode``, ``renderer``), plus
    ``n_points`` (default 1), ``observer`` ("active-sfm" or "ekf") and ``observer_gain`` (alpha of the active-SfM
    observer).

    ## Version history

    * v1 (``PointDepth-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1 rewards"),
      with the dynamics, observations and success rule of v0: c = 2 w_e + w_u (2.01 by default); a ``success`` term
      ``B = c (T + 1)`` on the step that ends in success (T = 150 steps, the registered time limit), and a loss of the
      target charged ``-(w_v + c n)``, n the steps it skips. Every other step returns a reward in ``[-c, 0]``, so a
      success returns at least ``B - c k >= c > 0`` and any other episode at most 0.
    * v0: initial version.
    """

    reset_options: ClassVar[tuple[str, ...]] = ("points", "initial_depths")
    #: radius (m) and colour of the rendered point markers.
    marker_radius: ClassVar[float] = 0.008
    marker_rgba: ClassVar[tuple[float, float, float, float]] = MARKER_RGBA

    def __init__(self, n_points: int = 1, observer: str = "active-sfm", observer_gain: float | None = None,
                 **kwargs: Any) -> None:
        self.n_points = check_int("n_points", n_points, minimum=1)
        self.observer_kind = check_choice("observer", observer, observers.POINT_OBSERVERS)
        self.observer_gain = None if observer_gain is None else check_positive("observer_gain", observer_gain)
        super().__init__(**kwargs)
        self.structure_model = observers.point_model(self.n_points)
        self._cP0 = np.zeros((self.n_points, 3))
        self.observer = None

    # -------------------------------------------------------------- geometry
    def _feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_points
        low = np.concatenate([np.full(2 * n, -2.0), np.zeros(n), -np.ones(6)])
        high = np.concatenate([np.full(2 * n, 2.0), np.full(n, 5.0), np.ones(6)])
        return low, high

    def _spawn(self, options: dict[str, Any]) -> None:
        n = self.n_points
        if "points" in options:
            cP = as_array("options['points']", options["points"], (n, 3))
            if np.any(cP[:, 2] < self.min_option_depth):
                raise ValueError(f"options['points'] must have Z >= {self.min_option_depth:g} m (in front of the "
                                 f"camera), got Z = {cP[:, 2].tolist()}")
        else:
            cP = self.draw_points(self.np_random, n)
        wMc = self.robot.camera_pose()
        self._wP = np.ascontiguousarray((wMc[:3, :3] @ cP.T).T + wMc[:3, 3])
        self.sim.add_points("points", self._wP, radius=self.marker_radius, rgba=self.marker_rgba)
        self._options = options

    @staticmethod
    def draw_points(rng: np.random.Generator, n: int) -> np.ndarray:
        """The starting state's points (n, 3) in the camera frame (m): normalized image position uniform in
        [-0.25, 0.25]^2, depth uniform in [0.5, 1.0] m (also the draws of the batched vector environment)."""
        xy = rng.uniform(-0.25, 0.25, size=(n, 2))
        Z = rng.uniform(0.5, 1.0, size=n)
        return np.column_stack([xy * Z[:, None], Z])

    def points_camera(self) -> np.ndarray:
        """(N, 3) true positions of the points in the current camera frame, metres."""
        wMc = self.robot.camera_pose()
        return (self._wP - wMc[:3, 3]) @ wMc[:3, :3]

    def _measure(self) -> Measurement:
        # the true camera-frame points are kept for the estimation and the info of this step
        self._cP, xy, uv, visible, centroid = measure_markers(
            self.camera, self._wP, self.robot.camera_pose(), self.pixel_noise, self.np_random, self.border_margin,
            self._renderer(), color=MARKER_RGBA)
        return Measurement(s=xy.reshape(-1), visible=visible, centroid=centroid, pixels=uv)

    # -------------------------------------------------------------- observer
    def _reset_observer(self) -> None:
        chi = 1.0 / self.points_camera()[:, 2]
        if "initial_depths" in self._options:
            Z0 = as_array("options['initial_depths']", self._options["initial_depths"], (self.n_points,))
            if np.any(Z0 <= 0.0):
                raise ValueError("options['initial_depths'] must be > 0")
            chi0 = 1.0 / Z0
        else:
            chi0 = self._draw_initial_chi(chi)
        self.observer = observers.make_point_observer(self.observer_kind, self.n_points, self._meas.s, chi0,
                                                      gain=self.observer_gain, pixel_noise=self.pixel_noise,
                                                      camera=self.camera)

    def _draw_initial_chi(self, chi: np.ndarray) -> np.ndarray:
        return self.initial_chi(self.np_random, chi)

    @staticmethod
    def initial_chi(rng: np.random.Generator, chi: np.ndarray) -> np.ndarray:
        """The initial estimate of the true inverse depths chi (N,): each times its own factor of
        :func:`draw_initial_factor`."""
        return chi * draw_initial_factor(rng, chi.shape[0])

    def _chi_hat(self) -> np.ndarray:
        return observers.point_chi(self.observer)

    def _estimation(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        chi_hat = self._chi_hat()
        # the depth estimates of this step are kept for the observation and the info
        meas = self._meas
        err, chi, self._z_hat, self._centroid_depth, sigma = _depth_errors(chi_hat, self._cP, meas.s,
                                                                           self._last_twist)
        return err, chi_hat, chi, sigma if meas.visible else 0.0

    # -------------------------------------------------------------- agent estimation
    #: bounds of a predicted inverse depth chi = 1/Z (1/m): points nearer than 0.1 m are not predicted.
    prediction_range: ClassVar[tuple[float, float]] = (0.0, 10.0)

    def _prediction_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The prediction: chi = 1/Z of each point (N,), 1/m, in [0, 10] (``prediction_range``)."""
        lo, hi = self.prediction_range
        return np.full(self.n_points, lo), np.full(self.n_points, hi)

    def _estimate_columns(self) -> np.ndarray:
        n = self.n_points
        return np.arange(2 * n, 3 * n)  # the Z-hat columns of the class docstring's layout

    def _estimate_error(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """The mean relative inverse-depth error (:func:`vsenvs.envs.observers.relative_error`)."""
        return float(relative_error(estimate, truth))

    def observability(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        """(sigma_min, d sigma_min / d v (3,)) of the observer model at the current measured points, for a linear
        velocity v (3,) in m/s."""
        v = as_array("v", v, (3,))
        return (float(self.structure_model.sigma_min(self._meas.s, v)),
                np.asarray(self.structure_model.sigma_min_grad(self._meas.s, v), dtype=np.float64))

    def _feature_vector(self, meas: Measurement) -> np.ndarray:
        return self._feature_layout(meas.finite_s(), self._z_hat, self._scaled_twist(), None)

    @staticmethod
    def _feature_layout(s: np.ndarray, z_hat: np.ndarray, scaled_twist: np.ndarray,
                        desired: np.ndarray | None) -> np.ndarray:
        """The observation layout of the class docstring over one row (s (2N,), z_hat (N,), the scaled twist (6,))
        or a batch of B rows ((B, 2N), (B, N), (B, 6)): ``(s, min(Z-hat, 5), twist)``; desired unused here."""
        return np.concatenate([s, np.minimum(z_hat, 5.0), scaled_twist], axis=-1)

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        z_hat = self._z_hat.copy()
        return {
            "depths": self._cP[:, 2].copy(),
            "depth_estimates": z_hat,
            "centroid_depth": self._centroid_depth,
        }
