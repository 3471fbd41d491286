"""IBVSReach-v0 and ActiveIBVS-v0: bring four image points to their desired positions (with unknown depths)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from numba import njit

from vsenvs._checks import as_array
from vsenvs.camera import PinholeCamera
from vsenvs.envs.base import Measurement
from vsenvs.envs.observers import draw_initial_factor
from vsenvs.envs.point_depth import PointDepthEnv
from vsenvs.geometry import check_pose, exp_so3, inverse
from vsenvs.se3_kernels import rigid_between

__all__ = ["IBVSReachEnv", "ActiveIBVSEnv", "SQUARE_POINTS", "DEFAULT_CDMO", "draw_cMo", "draw_common_initial_chi",
           "target_geometry"]

#: The target: a square of side 0.1 m in the plane z = 0 of the target frame o (metres).
SQUARE_POINTS = np.array([[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]])
#: Desired pose of the target in the camera frame: facing the camera, 0.5 m ahead.
DEFAULT_CDMO = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5], [0.0, 0.0, 0.0, 1.0]])


def draw_cMo(rng: np.random.Generator, camera: PinholeCamera, model_points: np.ndarray, cdMo: np.ndarray,
             reachable: Callable[[np.ndarray], bool]) -> np.ndarray:
    """Initial pose of the target: ``cdMo`` displaced by a translation uniform in [-0.1, 0.1]^2 x [-0.1, 0.25] m and
    a rotation of angle uniform in [0, 30] degrees about a uniform axis, redrawn until every point is 20 px inside
    the image (and 0.1 m ahead) and ``reachable(cMo)`` holds (the arm can reach the goal).

    Raises:
        ValueError: when ``cdMo`` is not a rigid pose (:func:`vsenvs.geometry.check_pose`) or ``model_points`` is
            not (N, 3) finite.
    """
    cdMo = check_pose("cdMo", cdMo)
    model_points = as_array("model_points", model_points, (None, 3))
    for _ in range(1000):
        t = rng.uniform([-0.1, -0.1, -0.1], [0.1, 0.1, 0.25])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.radians(rng.uniform(0.0, 30.0))
        cMo = cdMo.copy()
        cMo[:3, :3] = exp_so3(axis * angle) @ cdMo[:3, :3]
        cMo[:3, 3] = cdMo[:3, 3] + t
        cP = (cMo[:3, :3] @ model_points.T).T + cMo[:3, 3]
        proj = camera.project(cP)
        if not (np.all(cP[:, 2] > 0.1) and np.all(camera.in_image(proj.pixels, margin=20.0))):
            continue
        if reachable(cMo):
            return cMo
    raise RuntimeError(f"could not draw a visible, reachable initial pose in 1000 tries: every point 20 px inside the "
                       f"camera's {camera.width} x {camera.height} image (a camera too small for the target?)")


def draw_common_initial_chi(rng: np.random.Generator, chi: np.ndarray) -> np.ndarray:
    """One common inverse-depth guess for every point (a rough distance to the target): the true mean depth times a
    single factor of :func:`draw_initial_factor`, so the initial estimate is a fronto-parallel plane at the wrong
    distance."""
    factor = draw_initial_factor(rng, 1)[0]
    return np.full_like(chi, factor / np.mean(1.0 / chi))


def target_geometry(camera: PinholeCamera, wMc: np.ndarray, cMo: np.ndarray, cdMo: np.ndarray,
                    model_points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The scene of a reach episode: ``(wMo (4, 4), wP (N, 3) the target points in the world (m), s* (2N,) the
    desired normalized image points, their depths (N,) at cdMo)`` for the camera pose wMc, the target at cMo and
    the points model_points (N, 3) of the target frame (also the scene of the batched vector environment)."""
    wMo = wMc @ cMo
    wP = np.ascontiguousarray((wMo[:3, :3] @ model_points.T).T + wMo[:3, 3])
    cdP = (cdMo[:3, :3] @ model_points.T).T + cdMo[:3, 3]
    return wMo, wP, camera.project(cdP).normalized.reshape(-1), cdP[:, 2].copy()


@njit(cache=True)
def _image_error(cP: np.ndarray, desired: np.ndarray) -> float:
    """``||s - s*||`` of the true projection of the camera-frame points cP (N, 3) against s* (2N,); 2.0 (the cap
    of the task term) when a point is at or behind the camera."""
    total = 0.0
    for k in range(cP.shape[0]):
        Z = cP[k, 2]
        if not Z > 0.0:
            return 2.0
        ex, ey = cP[k, 0] / Z - desired[2 * k], cP[k, 1] / Z - desired[2 * k + 1]
        total += ex * ex + ey * ey
    return math.sqrt(total)


class IBVSReachEnv(PointDepthEnv):
    """Bring 4 image points to their desired image positions; the depths are unknown and estimated on line.

    ## Description

    The target is a square of 4 points (side 0.1 m). The desired image ``s*`` is the projection of the points at
    the desired pose ``cdMo`` (default: the square facing the camera 0.5 m ahead). The agent does not know the depths;
    the observation carries the observer's estimates (active-SfM observer of chi = 1/Z for each point, or the EKF).

    ## Action space

    ``Box(-1, 1, (6,), float32)``: camera twist (v, w) in the camera frame, linear first; v scaled by
    ``max_linear_velocity`` (default 0.25 m/s) and limited in norm to it, w by ``max_angular_velocity`` (default
    1.0 rad/s) per component.

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 7 | measured normalized image points s = (x1, y1, ..., x4, y4) | - | [-2, 2] |
    | 8 .. 15 | error s - s* | - | [-4, 4] |
    | 16 .. 19 | estimated depths Z-hat_k | m | [0, 5] |
    | 20 .. 25 | the twist applied during the last step, divided by the action scale | - | [-1, 1] |

    ## Rewards

    ``task = -w_t min(||s - s*||, 2)`` (stacked normalized coordinates), ``estimation = -w_e min(e, 2)`` (mean
    relative inverse-depth error), ``effort = -w_u |a|^2 / 6``, ``visibility = -w_v`` when a point is lost.
    Defaults: w_t = 1, w_e = 0.1, w_u = 0.01, w_v = 50 (losing the
    target must cost more than estimating: at w_v = 1 a policy that pushes the target out of view in a few steps
    earns more than one that estimates, and PPO learns exactly that).

    ## Starting state

    ``cMo`` is ``cdMo`` displaced by a translation uniform in [-0.1, 0.1]^2 x [-0.1, 0.25] m and a rotation of
    angle uniform in [0, 30] degrees about a uniform random axis (redrawn until all points are 20 px inside the
    image and the goal camera pose is reachable by the arm with every joint 0.15 rad inside its range).
    Initial depth estimates: one common value for the four points, the true mean depth times a factor
    log-uniform in [1/2, 1/1.25] U [1.25, 2] (a fronto-parallel guess at the wrong distance).
    ``reset(options=...)`` accepts ``"cMo"`` (initial pose of the target in the camera frame), ``"cdMo"`` (desired
    pose), ``"points"`` ((N, 3) target-frame points) and ``"initial_depths"`` ((N,) m). A pose (or points) that
    leaves a target point less than 1 cm in front of the camera is refused.

    ## Episode end

    Success: ``||s - s*|| < 0.005`` for 0.2 s. Failure: a point leaves the image. Truncation: 250 steps (10 s).

    ## Arguments

    The common arguments (``dt`` = 0.04 s), plus ``observer`` ("active-sfm" or "ekf") and ``observer_gain``.

    ``obs_mode="goal"`` (hindsight relabelling, the gymnasium-robotics convention): a Dict of ``observation`` (indices 0
    .. 7, 16 .. 25 above: s, Z-hat and the twist, without ``s - s*``, which would state the goal), ``achieved_goal``
    (the true projection of the 4 points, 8 normalized coordinates in [-2, 2]) and ``desired_goal`` (s*);
    ``compute_reward(achieved_goal, desired_goal, info)`` gives the reward for any goals, vectorised over a batch, and
    equals the step's reward for its own goals. ``reward_type="dense"`` (default): ``goal = -w_t min(||achieved -
    desired||, 2)`` plus the step's estimation, effort and visibility terms (``info["goal_free_reward"]``; a loss of the
    target charged the skipped steps); ``"sparse"``: ``goal = -1`` while ``||achieved - desired|| >= 0.005``, else 0,
    and a loss of the target ``-(1 + n)``. The episode still ends on the environment's own success rule. With
    stable-baselines3's ``HerReplayBuffer`` pass ``replay_buffer_kwargs={"copy_info_dict": True}``.

    ## Version history

    * v1 (``IBVSReach-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1 rewards"),
      with the dynamics, observations and success rule of v0: c = 2 (w_e + w_t) + w_u (2.21 by default); a ``success``
      term ``B = c (T + 1)`` on the step that ends in success (T = 250 steps, the registered time limit), and a loss
      of the target charged ``-(w_v + c n)``, n the steps it skips. Every other step returns a reward in ``[-c, 0]``,
      so a success returns at least ``B - c k >= c > 0`` and any other episode at most 0. On v0 hovering near the goal
      cost almost nothing per step, so a policy that approached fast and settled at 1.6 times the tolerance earned
      more than PBVS, which finishes (``docs/environments.md``).
    * v0: initial version.
    """

    default_reward_weights: ClassVar[dict[str, float]] = {"estimation": 0.1, "task": 1.0, "effort": 0.01,
                                                          "visibility": 50.0}
    reset_options: ClassVar[tuple[str, ...]] = ("cMo", "cdMo", "points", "initial_depths")
    default_max_linear_velocity: ClassVar[float] = 0.25
    default_max_angular_velocity: ClassVar[float] = 1.0
    success_needs_task: ClassVar[bool] = True
    #: True for ActiveIBVS: success needs the estimate converged as well.
    success_needs_estimate: ClassVar[bool] = False

    def __init__(self, observer: str = "active-sfm", observer_gain: float | None = None, **kwargs: Any) -> None:
        self.model_points = SQUARE_POINTS.copy()
        super().__init__(n_points=4, observer=observer, observer_gain=observer_gain, **kwargs)

    def _feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_points
        low = np.concatenate([np.full(2 * n, -2.0), np.full(2 * n, -4.0), np.zeros(n), -np.ones(6)])
        high = np.concatenate([np.full(2 * n, 2.0), np.full(2 * n, 4.0), np.full(n, 5.0), np.ones(6)])
        return low, high

    def _draw_cMo(self, cdMo: np.ndarray) -> np.ndarray:
        wMc = self.robot.camera_pose()
        return draw_cMo(self.np_random, self.camera, self.model_points, cdMo,
                        lambda cMo: self.robot.can_reach(wMc @ cMo @ inverse(cdMo)))

    def _check_in_front(self, key: str, M: np.ndarray, options: dict[str, Any]) -> None:
        """Refuse the pose ``M`` of option ``key`` (or of the given points) when a target point is not in front of the
        camera (Z < ``min_option_depth``): the target behind the camera, or the camera in its plane."""
        if key in options or "points" in options:
            Z = (M[:3, :3] @ self.model_points.T).T[:, 2] + M[2, 3]
            if not np.all(Z >= self.min_option_depth):
                given = " and ".join(f"options[{k!r}]" for k in (key, "points") if k in options)
                raise ValueError(f"{given} must put every target point in front of the camera (Z >= "
                                 f"{self.min_option_depth:g} m), got Z = {Z.tolist()} m for {key}")

    def _spawn(self, options: dict[str, Any]) -> None:
        if "points" in options:
            pts = as_array("options['points']", options["points"], (None, 3))
            if pts.shape[0] != self.n_points:
                raise ValueError(f"options['points'] must have shape ({self.n_points}, 3), got {pts.shape}")
            self.model_points = pts
        else:
            self.model_points = SQUARE_POINTS.copy()
        self.cdMo = check_pose("options['cdMo']", options["cdMo"]) if "cdMo" in options else DEFAULT_CDMO.copy()
        self._check_in_front("cdMo", self.cdMo, options)  # before drawing cMo from it
        if "cMo" in options:
            cMo = check_pose("options['cMo']", options["cMo"])
        else:
            try:
                cMo = self._draw_cMo(self.cdMo)
            except RuntimeError as exc:
                given = [key for key in ("points", "cdMo") if key in options]
                if not given:
                    raise
                raise ValueError(f"options {', '.join(map(repr, given))} leave no initial pose with every point 20 px "
                                 "inside the image and a reachable goal in 1000 draws") from exc
        self._check_in_front("cMo", cMo, options)
        self._wMo, self._wP, self.desired_features, self.desired_depths = target_geometry(
            self.camera, self._camera_pose_at_start(cMo), cMo, self.cdMo, self.model_points)
        self.sim.add_points("points", self._wP, radius=self.marker_radius, rgba=self.marker_rgba)
        self._options = options

    def _camera_pose_at_start(self, cMo: np.ndarray) -> np.ndarray:
        """The camera pose wMc (4, 4) of the episode's start, where the target is placed at ``cMo``: the pose of the
        camera the robot carries (an eye-to-hand environment places its fixed camera from cMo instead)."""
        return self.robot.camera_pose()

    @staticmethod
    def initial_chi(rng: np.random.Generator, chi: np.ndarray) -> np.ndarray:
        """The initial estimate of the true inverse depths chi (N,) (:func:`draw_common_initial_chi`)."""
        return draw_common_initial_chi(rng, chi)

    def cMo(self) -> np.ndarray:
        """(4, 4) true current pose of the target in the camera frame."""
        return rigid_between(self.robot.camera_pose(), self._wMo)

    def _task(self, meas: Measurement) -> tuple[float, np.ndarray]:
        # The task error is measured on the true (noise-free) projection, so that the metric is the same for
        # every measurement mode; the agent sees the measured features.
        return _image_error(self._cP, self.desired_features), self.desired_features

    def _estimate_columns(self) -> np.ndarray:
        n = self.n_points
        return np.arange(4 * n, 5 * n)  # the Z-hat columns of the class docstring's layout

    @property
    def needs_estimate(self) -> bool:
        """True for ActiveIBVS: success needs the estimate converged as well (``success_needs_estimate``)."""
        return self.success_needs_estimate

    def _feature_vector(self, meas: Measurement) -> np.ndarray:
        return self._feature_layout(meas.finite_s(), self._z_hat, self._scaled_twist(), self.desired_features)

    @staticmethod
    def _feature_layout(s: np.ndarray, z_hat: np.ndarray, scaled_twist: np.ndarray,
                        desired: np.ndarray | None) -> np.ndarray:
        """The observation layout of the class docstring over one row (s and s* (2N,), z_hat (N,), the scaled twist
        (6,)) or a batch of B rows: ``(s, s - s*, min(Z-hat, 5), twist)``."""
        return np.concatenate([s, s - desired, np.minimum(z_hat, 5.0), scaled_twist], axis=-1)

    # -------------------------------------------------------------- goal mode
    def _goal_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_points
        return np.full(2 * n, -2.0), np.full(2 * n, 2.0)

    def _goal_observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return PointDepthEnv._feature_bounds(self)

    def _goal_observation(self, meas: Measurement) -> dict[str, np.ndarray]:
        """``observation`` (s, Z-hat, twist) (the layout without s - s*, which would state the goal),
        ``achieved_goal`` the true projection of the points (2N,) (what the task error measures; a point at or
        behind the camera, which fails the episode, reads the bound 2) and ``desired_goal`` s* (2N,)."""
        cP = self._cP
        achieved = np.full(cP.shape[0] * 2, 2.0)
        if np.all(cP[:, 2] > 0.0):
            achieved = (cP[:, :2] / cP[:, 2:3]).reshape(-1)
        return {"observation": PointDepthEnv._feature_layout(meas.finite_s(), self._z_hat, self._scaled_twist(),
                                                             None),
                "achieved_goal": achieved, "desired_goal": self.desired_features}

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        info = super()._extra_info(meas)
        info.update({"desired_depths": self.desired_depths.copy(), "cMo": self.cMo(), "cdMo": self.cdMo.copy()})
        return info


class ActiveIBVSEnv(IBVSReachEnv):
    """Reach the visual goal of IBVSReach **and** finish with an accurate depth estimate.

    ## Description

    The scene of :class:`IBVSReachEnv` (4 points, desired image s* at ``cdMo``, depths unknown and estimated on
    line by the active-SfM observer or the EKF), but the goal is twofold: the camera must reach s* and, by then,
    have moved so that the observer's depths are accurate. A law that goes straight to the goal leaves the depths
    poorly excited near convergence; the task rewards trading a little path for observability (Spica, Robuffo
    Giordano, Chaumette, IJRR 2017).

    ## Action space

    ``Box(-1, 1, (6,), float32)``: camera twist (v, w) in the camera frame, linear first; v scaled by
    ``max_linear_velocity`` (default 0.25 m/s) and limited in norm to it, w by ``max_angular_velocity`` (default
    1.0 rad/s) per component.

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 7 | measured normalized image points s = (x1, y1, ..., x4, y4) | - | [-2, 2] |
    | 8 .. 15 | error s - s* | - | [-4, 4] |
    | 16 .. 19 | estimated depths Z-hat_k | m | [0, 5] |
    | 20 .. 25 | the twist applied during the last step, divided by the action scale | - | [-1, 1] |

    ## Rewards

    ``task = -w_t min(||s - s*||, 2)``, ``estimation = -w_e min(e, 2)`` (mean relative inverse-depth error),
    ``effort = -w_u |a|^2 / 6``, ``visibility = -w_v`` when a point is lost. Defaults: w_t = w_e = 1 (equal weight),
    w_u = 0.01, w_v = 50 (as in IBVSReach).

    ## Starting state

    As :class:`IBVSReachEnv` (same draws from the same seed; ``reset(options=...)`` accepts ``"cMo"``, ``"cdMo"``,
    ``"points"`` and ``"initial_depths"``).

    ## Episode end

    Success: ``||s - s*|| < 0.005`` and the relative inverse-depth error below 2 %, both held for 0.2 s.
    Failure: a point leaves the image. Truncation: 250 steps (10 s).

    ## Arguments

    The common arguments (``dt`` = 0.04 s), plus ``observer`` ("active-sfm" or "ekf") and ``observer_gain``.

    ``obs_mode="goal"`` (hindsight relabelling, the gymnasium-robotics convention): a Dict of ``observation`` (indices 0
    .. 7, 16 .. 25 above: s, Z-hat and the twist, without ``s - s*``, which would state the goal), ``achieved_goal``
    (the true projection of the 4 points, 8 normalized coordinates in [-2, 2]) and ``desired_goal`` (s*);
    ``compute_reward(achieved_goal, desired_goal, info)`` gives the reward for any goals, vectorised over a batch, and
    equals the step's reward for its own goals. ``reward_type="dense"`` (default): ``goal = -w_t min(||achieved -
    desired||, 2)`` plus the step's estimation, effort and visibility terms (``info["goal_free_reward"]``; a loss of the
    target charged the skipped steps); ``"sparse"``: ``goal = -1`` while ``||achieved - desired|| >= 0.005``, else 0,
    and a loss of the target ``-(1 + n)``. The episode still ends on the environment's own success rule (here the depth
    condition too: the goal states the image only). With stable-baselines3's ``HerReplayBuffer`` pass
    ``replay_buffer_kwargs={"copy_info_dict": True}``.

    ## Version history

    * v1 (``ActiveIBVS-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1 rewards"),
      with the dynamics, observations and success rule of v0: c = 2 (w_e + w_t) + w_u (4.01 by default); a ``success``
      term ``B = c (T + 1)`` on the step that ends in success (T = 250 steps, the registered time limit), and a loss
      of the target charged ``-(w_v + c n)``, n the steps it skips. Every other step returns a reward in ``[-c, 0]``,
      so a success returns at least ``B - c k >= c > 0`` and any other episode at most 0. On v0 a PPO policy
      out-earned every law without ever finishing.
    * v0: initial version.
    """

    default_reward_weights: ClassVar[dict[str, float]] = {"estimation": 1.0, "task": 1.0, "effort": 0.01,
                                                          "visibility": 50.0}
    success_needs_estimate: ClassVar[bool] = True
