"""ActiveSLAM-v0: a camera on a differential-drive base reaches a goal while an EKF-SLAM keeps pose and map accurate.

This environment does not derive from :class:`vsenvs.envs.base.VisualServoEnv`: that base maps a 6-dof camera
twist through a camera-carrying robot of ``vsenvs.registry.ROBOTS`` and measures one target's features, whereas
here the action is the base's ``(v, w)``, the robot is the wheeled base of :mod:`vsenvs.sim.diffdrive`, the
measurements are bearings of many landmarks of which any subset is in view, and the estimator is a map. It keeps
the base's API: the same arguments where they apply (``dt``, ``obs_mode``, ``measurement``, ``pixel_noise``,
``camera``, velocity limits, ``reward_weights``, ``render_mode``, ``image_size``), ``reset(seed, options)`` with
:data:`ActiveSLAMEnv.reset_options` checked, ``info["reward_terms"]`` summing exactly to the reward,
``terminated`` = success or failure, ``truncated`` = the time limit only (set by the registry), and ``RuntimeError``
after ``close()``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from vsenvs._checks import (
    as_array,
    check_action,
    check_choice,
    check_int,
    check_nonnegative,
    check_option_keys,
    check_positive,
    check_size,
)
from vsenvs.camera import PinholeCamera
from vsenvs.envs.base import (
    MEASUREMENTS,
    OBS_MODES,
    SimulationLifecycle,
    as_camera,
    check_dt,
    check_reward_weights,
    check_version,
    failure_charge,
    steps_left,
    time_limit,
    v1_terms,
)
from vsenvs.envs.prediction import AgentEstimation, split_action
from vsenvs.estimators.ekf_slam import EKFSLAM
from vsenvs.estimators.gaussian_sum_slam import GaussianSumSLAM
from vsenvs.registry import CONTROL_MODES, MOBILE_ROBOTS
from vsenvs.sim import Simulation
from vsenvs.sim.diffdrive import DiffDriveRobot

__all__ = ["ActiveSLAMEnv", "ROBOTS", "LANDMARK_COLOURS", "UNSEEN_STD", "SLAM_FILTERS", "DEPTH_HYPOTHESES",
           "DEPTH_CONFIDENCE", "DEPTH_INFLATION", "GSF_DEPTH_HYPOTHESES"]

#: The robot of this environment: the differential-drive base.
ROBOTS: tuple[str, ...] = MOBILE_ROBOTS

#: The EKF-SLAM variants of ``slam_filter`` (vsenvs.estimators.ekf_slam): ``"ekf"`` (v0: Jacobians at the latest
#: estimates), ``"oc-ekf"`` (the observability-constrained EKF of Huang, Mourikis & Roumeliotis 2010, Hesch et al.
#: 2014), ``"dd-ekf"`` (the bearing update by second-order divided differences, Nørgaard, Poulsen & Ravn 2000) and
#: ``"log-dd-ekf"`` (``"dd-ekf"`` with each landmark's inverse depth held as its logarithm, whose prior spans the
#: camera's range ``[min_range, max_range]``: no mass at negative or beyond-range depths) and
#: ``"gs-dd-ekf"`` (``"dd-ekf"`` with a delayed use of each landmark: a Gaussian sum over its inverse depth,
#: weighted by its bearings, until one of the sum's terms holds ``DEPTH_CONFIDENCE`` of the weight) and
#: ``"gsf-dd-ekf"`` (a Gaussian sum over the whole state, vsenvs.estimators.gaussian_sum_slam: one ``"dd-ekf"`` per
#: combination of depth terms of the landmarks not yet resolved, weighted by the bearings' likelihoods, merged once
#: a landmark's terms agree).
SLAM_FILTERS: tuple[str, ...] = ("ekf", "oc-ekf", "dd-ekf", "log-dd-ekf", "gs-dd-ekf", "gsf-dd-ekf")
#: ``"gs-dd-ekf"``: the number of terms of the Gaussian sum over [min_range, max_range] (neighbours two sigma apart,
#: each of std 9.7 % of its inverse depth for the default range 0.6-5 m), the weight that confirms one and the
#: factor on the confirmed term's std (vsenvs.estimators.ekf_slam).
DEPTH_HYPOTHESES = 13
#: ``"gsf-dd-ekf"``: the terms of each landmark's depth prior (each of std 7.3 % of its inverse depth over 0.6-5 m;
#: measured better than 13 in docs/maths.md#ekf-slam-consistency), two landmarks open at a time (17^2 components).
GSF_DEPTH_HYPOTHESES = 17
DEPTH_CONFIDENCE = 0.999
DEPTH_INFLATION = 2.0

#: Standard deviation (m) that info["estimate_covariance"] gives to a landmark not yet seen.
UNSEEN_STD = 1000.0
#: cap of the normalised goal distance d / d_0 in the task term (3: three times as far as at the start).
TASK_CAP = 3.0

#: Marker colours (RGBA), one per marker id (cycled when there are more markers).
LANDMARK_COLOURS: tuple[tuple[float, float, float, float], ...] = (
    (0.90, 0.10, 0.10, 1.0), (0.10, 0.60, 0.10, 1.0), (0.10, 0.20, 0.90, 1.0), (0.90, 0.60, 0.00, 1.0),
    (0.60, 0.10, 0.70, 1.0), (0.00, 0.65, 0.70, 1.0), (0.55, 0.35, 0.10, 1.0), (0.95, 0.30, 0.65, 1.0),
)


@njit(cache=True)
def _measure(landmarks: np.ndarray, height: float, wMc: np.ndarray, eRc: np.ndarray, k: np.ndarray,
             size: np.ndarray, margin: float, max_range: float, noise: np.ndarray, pixel_std: float,
             bearings: np.ndarray, variances: np.ndarray, pixels: np.ndarray, visible: np.ndarray,
             depths: np.ndarray) -> None:
    """Bearings of the markers (N, 2) at ``height`` seen from the camera ``wMc``: projection through the intrinsics
    ``k = (fx, fy, cx, cy)``, plus the pixel noise ``noise`` (N, 2) (px), kept when inside the image (``size`` =
    (width, height), ``margin`` px) and within ``max_range`` (horizontal, m); the bearing of the noisy pixel's ray
    ``eRc (x_n, y_n, 1)`` in the base frame is ``atan2(r_y, r_x)``, its variance ``|d beta / d(x_n, y_n)|^2``
    propagated from ``pixel_std``. Fills the outputs (NaN / False for markers not measured) and the depths Z."""
    fx, fy, cx, cy = k[0], k[1], k[2], k[3]
    sx, sy = pixel_std / fx, pixel_std / fy
    for i in range(landmarks.shape[0]):
        dx = landmarks[i, 0] - wMc[0, 3]
        dy = landmarks[i, 1] - wMc[1, 3]
        dz = height - wMc[2, 3]
        xc = wMc[0, 0] * dx + wMc[1, 0] * dy + wMc[2, 0] * dz
        yc = wMc[0, 1] * dx + wMc[1, 1] * dy + wMc[2, 1] * dz
        zc = wMc[0, 2] * dx + wMc[1, 2] * dy + wMc[2, 2] * dz
        depths[i] = zc
        bearings[i] = np.nan
        variances[i] = np.nan
        pixels[i, 0] = np.nan
        pixels[i, 1] = np.nan
        visible[i] = False
        if zc <= 0.05 or dx * dx + dy * dy > max_range * max_range:
            continue
        u = cx + fx * xc / zc + noise[i, 0]
        v = cy + fy * yc / zc + noise[i, 1]
        if not (margin <= u <= size[0] - 1.0 - margin and margin <= v <= size[1] - 1.0 - margin):
            continue
        xn, yn = (u - cx) / fx, (v - cy) / fy
        rx = eRc[0, 0] * xn + eRc[0, 1] * yn + eRc[0, 2]
        ry = eRc[1, 0] * xn + eRc[1, 1] * yn + eRc[1, 2]
        q = rx * rx + ry * ry
        gx = (rx * eRc[1, 0] - ry * eRc[0, 0]) / q
        gy = (rx * eRc[1, 1] - ry * eRc[0, 1]) / q
        bearings[i] = math.atan2(ry, rx)
        variances[i] = (gx * sx) ** 2 + (gy * sy) ** 2
        pixels[i, 0] = u
        pixels[i, 1] = v
        visible[i] = True


@njit(cache=True)
def _closest_gap2(points: np.ndarray, x: float, y: float) -> float:
    """The smallest squared distance from (x, y) to the (N, 2) points."""
    best = np.inf
    for i in range(points.shape[0]):
        d = (points[i, 0] - x) ** 2 + (points[i, 1] - y) ** 2
        best = min(best, d)
    return best


@njit(cache=True)
def _largest_eigenvalue(p: np.ndarray) -> float:
    return np.linalg.eigvalsh(p)[-1]


@njit(cache=True)
def _errors(est: np.ndarray, pose: np.ndarray, landmarks: np.ndarray, seen: np.ndarray) -> tuple[float, float, float]:
    """(pose error, |heading error|, map error) of the Euclidean estimate against the truth (Rewards)."""
    ex, ey = est[0] - pose[0], est[1] - pose[1]
    eth = math.pi - ((math.pi - (est[2] - pose[2])) % (2.0 * math.pi))
    total = 0.0
    n = landmarks.shape[0]
    for i in range(n):
        mx, my = est[3 + 2 * i], est[4 + 2 * i]
        if seen[i]:
            total += min(math.hypot(mx - landmarks[i, 0], my - landmarks[i, 1]), 1.0)
        else:
            total += 1.0
    return math.sqrt(ex * ex + ey * ey + eth * eth), abs(eth), total / n


@njit(cache=True)
def _features(est: np.ndarray, cov: np.ndarray, goal: np.ndarray, vw: np.ndarray, vmax: float, wmax: float,
              visible: np.ndarray, seen: np.ndarray, out: np.ndarray) -> None:
    """The feature observation (docstring table) from the Euclidean estimate and covariance."""
    c, s = math.cos(est[2]), math.sin(est[2])
    gx, gy = goal[0] - est[0], goal[1] - est[1]
    out[0] = c * gx + s * gy
    out[1] = -s * gx + c * gy
    for r in range(3):
        out[2 + r] = math.sqrt(max(cov[r, r], 0.0))
    out[5] = vw[0] / vmax
    out[6] = vw[1] / wmax
    for i in range(visible.shape[0]):
        k = 7 + 5 * i
        mx, my = est[3 + 2 * i], est[4 + 2 * i]
        if seen[i]:
            dx, dy = mx - est[0], my - est[1]
            out[k] = c * dx + s * dy
            out[k + 1] = -s * dx + c * dy
            out[k + 2] = math.sqrt(max(cov[3 + 2 * i, 3 + 2 * i] + cov[4 + 2 * i, 4 + 2 * i], 0.0))
            out[k + 3] = 1.0
        else:
            out[k], out[k + 1], out[k + 2], out[k + 3] = 0.0, 0.0, 10.0, 0.0
        out[k + 4] = 1.0 if visible[i] else 0.0


class ActiveSLAMEnv(SimulationLifecycle, AgentEstimation, gym.Env):
    """Reach a goal on a differential-drive base while an EKF-SLAM keeps the pose and the landmark map accurate.

    ## Description

    A wheeled base (the differential drive of ``vsenvs.sim.diffdrive``: the Husky's wheel radius and track, wheel
    speed limits, exact arc integration) carries a camera 0.20 m ahead of the axle, 0.45 m above the floor, tilted
    down by 10 deg. ``n_landmarks`` posts (radius 0.05 m, obstacles) carry distinct markers 0.45 m above the floor
    at unknown positions. The camera measures the marker of each post in view (in the image, closer than
    ``max_range``): its projection plus Gaussian pixel noise, turned into a bearing through the known camera mount.
    The wheel encoders feed the odometry, whose increments slip by a relative std ``odometry_noise`` per wheel, so
    dead reckoning drifts. The environment's EKF-SLAM (``vsenvs.estimators.ekf_slam``: pose + inverse-depth
    landmarks, undelayed initialisation, Mahalanobis-gated scalar bearing updates with the exact expansion of the
    Joseph form) runs on the odometry and the bearings.
    The agent must bring the robot to the goal while keeping the pose and the map accurate: moving straight at a
    landmark gives no parallax, weaving and looking around does.

    ## Action space

    ``Box(-1, 1, (2,), float32)``: the base's ``(v, w) = (a_0 max_linear_velocity, a_1 max_angular_velocity)``
    (m/s, rad/s), then limited by the wheel speeds (both wheels scaled by one factor, the path's curvature kept).

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 1 | goal position in the estimated base frame (x forward, y left) | m | [-20, 20] |
    | 2 .. 4 | standard deviations of the estimated pose (x, y, theta) | m, rad | [0, 10] |
    | 5 .. 6 | the base velocity (v, w) of the last step, divided by the action scale | - | [-1, 1] |
    | 7 + 5i .. 8 + 5i | landmark i's estimated position in the estimated base frame (0 until seen) | m | [-20, 20] |
    | 9 + 5i | square root of the trace of landmark i's position covariance (10 until it is seen) | m | [0, 10] |
    | 10 + 5i | 1 once landmark i has been seen, else 0 | - | [0, 1] |
    | 11 + 5i | 1 when landmark i is measured at this step, else 0 | - | [0, 1] |

    ``obs_mode="rgb"``: the camera image (84 x 84 x 3 uint8 by default); ``"rgb+features"``: a Dict of both.

    ## Rewards

    ``reward = sum(info["reward_terms"].values())`` with ``task = -w_t min(d / d_0, 3)`` (d: true distance to the
    goal, d_0 its value at the reset); ``estimation = -w_e (min(e_pose, 1 m) + e_map) / 1 m`` with
    ``e_pose = sqrt(e_x^2 + e_y^2 + (1 m * e_theta)^2)`` the pose error and ``e_map`` the mean over the landmarks
    of ``min(|m-hat_i - m_i|, 1 m)`` (a landmark not yet seen counts 1 m); ``effort = -w_u |a|^2 / 2``;
    ``collision`` when the robot (a disc of radius ``robot_radius``) touches a post (a failure, which ends
    the episode): ``-(w_c + c n)``, n the steps of the registered time limit that are left and
    c = 3 w_t + 2 w_e + w_u the largest cost of one step, so that a collision never costs less than driving on
    (with ``-w_c`` alone it pays to crash early). Defaults w_t = 1, w_e = 1, w_u = 0.01, w_c = 50.

    ## Starting state

    The robot at the origin, heading ``theta_0 ~ U(-0.3, 0.3)`` rad; the goal at ``(goal_distance, y_g)``,
    ``y_g ~ U(-1.5, 1.5)`` m; the posts uniform in ``x in [0.8, goal_distance + 0.5]``, ``|y| <= 2.5`` m, at
    least 1.2 m apart, 1.0 m from the start and the goal and 0.8 m from the straight segment joining them (a free
    corridor: driving straight to the goal does not hit a post, turning away from it may). The EKF starts at the
    true start pose (the map frame is the world frame) with covariance ``1e-6 I`` and an empty map; the landmarks
    in view are initialised at the reset. Options: ``landmarks`` ((N, 2) post positions, m), ``goal`` ((2,), m),
    ``pose`` ((3,) start pose). Given landmarks are refused (``ValueError`` naming the options) when two posts are
    inside each other, a post stands where the robot starts (closer than ``robot_radius`` + the post's radius), or
    the goal is inside a post or so close to one that no point within ``goal_tolerance`` of it is clear.

    ## Episode end

    Terminated with success when the true distance to the goal is below ``goal_tolerance`` (0.3 m), with failure
    on a collision; truncated at the time limit (300 steps of 0.1 s).

    ## Arguments

    ``robot="diffdrive"`` (the only one), ``n_landmarks=8``, ``goal_distance=6.0`` (m), ``odometry_noise=0.05``,
    ``pixel_noise=1.0`` (px), ``max_range=5.0`` (m), ``robot_radius=0.4`` (m), ``goal_tolerance=0.3`` (m),
    ``dt=0.1``, ``max_linear_velocity=0.5``, ``max_angular_velocity=1.0``, ``measurement="projection"`` (``"image"``
    is not implemented for this environment and raises), ``control_mode="kinematic"`` (the only one),
    ``slam_filter="ekf"`` (one of :data:`SLAM_FILTERS`: ``"ekf"``, the standard EKF-SLAM of v0, whose pose NEES
    grows above its chi-square band under the closed-loop baselines; ``"oc-ekf"``, the observability-constrained
    EKF; ``"dd-ekf"``, the second-order divided-difference bearing update; ``"log-dd-ekf"``, the same with the
    inverse depths held as logarithms; ``"gs-dd-ekf"``, the same with a Gaussian sum over each landmark's inverse
    depth and its delayed use until one term is confirmed; ``"gsf-dd-ekf"``, a Gaussian sum over the whole state,
    one ``"dd-ekf"`` per combination of depth terms of the landmarks not yet resolved; see
    ``vsenvs.estimators.ekf_slam``, ``vsenvs.estimators.gaussian_sum_slam`` and docs/maths.md#ekf-slam-consistency
    for what each achieves), ``run_to_time_limit=False`` (True: neither success
    nor a collision ends the episode, ``info["is_success"]``, ``info["collision"]`` and the collision term are still
    reported each step; for studies of the estimator over the whole time limit, ``tools/slam_nees.py``, not for
    training), ``version=0`` (1: the success-aligned rewards, as ``ActiveSLAM-v1`` registers it; see the version
    history), ``estimator="observer"`` (``"agent"``: the agent predicts the state, scored by the measure of the
    estimation term; docs/learned-perception.md), and the common ``obs_mode``, ``camera``, ``reward_weights``,
    ``render_mode``, ``image_size``, ``renderer``.

    ``info`` holds, besides the common keys, ``estimate`` and ``true_value`` (3 + 2N,) in the state order
    ``(x, y, theta, m_1x, m_1y, ..., m_Nx, m_Ny)`` (world frame; m, rad), ``estimate_covariance``
    (3 + 2N, 3 + 2N), ``landmarks_seen`` (N,) bool (a landmark not yet seen has estimate 0 and, in the covariance,
    variance ``UNSEEN_STD^2`` = 1e6 m^2 uncorrelated with the rest; every entry of ``info`` is finite),
    ``pose_error``, ``map_error``, ``heading_error``, ``goal`` (also ``desired_features``: the task's target),
    ``base_velocity`` (the realised (v, w)), ``landmarks_visible`` (N,) bool, ``features`` (the N measured bearings,
    rad, 0 when not measured), ``pixels`` (N, 2) (-1 when not measured), ``rejected`` (the bearings the gate
    rejected this step) and ``collision``.

    ## Version history

    * v1 (``ActiveSLAM-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1 rewards"),
      with the dynamics, observations and success rule of v0: c = 3 w_t + 2 w_e + w_u (5.01 by default); a ``success``
      term ``B = c (T + 1)`` on the step that ends in success (T = 300 steps, the registered time limit), and a
      collision charged as in v0. Every other step returns a reward in ``[-c, 0]``, so a success returns at least ``B
      - c k >= c > 0`` and any other episode at most 0. ``ActiveSLAM-v1`` is registered with
      ``slam_filter="gsf-dd-ekf"``, the filter whose pose NEES is inside its band at the most steps (at >= 80 % of
      them in 7 of the 9 settings measured, docs/maths.md#ekf-slam-consistency), and ``renderer="raycast"``.
    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    reward_term_names: ClassVar[tuple[str, ...]] = ("task", "estimation", "effort", "collision")
    default_reward_weights: ClassVar[dict[str, float]] = {"task": 1.0, "estimation": 1.0, "effort": 0.01,
                                                          "collision": 50.0}
    reset_options: ClassVar[tuple[str, ...]] = ("landmarks", "goal", "pose")
    #: task error (m) under which the task counts as done (the goal tolerance); used by the evaluator.
    task_tolerance: ClassVar[float] = 0.3
    #: estimation error (pose + map, m) under which the estimate counts as converged; used by the evaluator.
    estimation_tolerance: ClassVar[float] = 0.1
    post_radius: ClassVar[float] = 0.05
    #: no post is closer than this (m) to the straight segment from the start to the goal.
    corridor: ClassVar[float] = 0.8
    marker_height: ClassVar[float] = 0.45
    border_margin: ClassVar[float] = 2.0

    def __init__(self, robot: str = "diffdrive", n_landmarks: int = 8, goal_distance: float = 6.0,
                 odometry_noise: float = 0.05, pixel_noise: float = 1.0, max_range: float = 5.0,
                 robot_radius: float = 0.4, goal_tolerance: float = 0.3, dt: float = 0.1,
                 obs_mode: str = "features", measurement: str = "projection",
                 camera: PinholeCamera | dict | None = None, max_linear_velocity: float = 0.5,
                 max_angular_velocity: float = 1.0, reward_weights: dict[str, float] | None = None,
                 render_mode: str | None = None, image_size: tuple[int, int] = (84, 84),
                 control_mode: str = "kinematic", renderer: str = "pybullet", slam_filter: str = "ekf",
                 run_to_time_limit: bool = False, version: int = 0, estimator: str = "observer") -> None:
        super().__init__()
        #: 0: the v0 rewards; 1: the success-aligned rewards of ActiveSLAM-v1 (``vsenvs.envs.base.v1_terms``).
        self.version = check_version(version)
        #: "observer" (the EKF-SLAM estimates) or "agent" (the agent predicts the state; ``vsenvs.envs.prediction``).
        self.estimator = self._check_estimator(estimator)
        self.slam_filter = check_choice("slam_filter", slam_filter, SLAM_FILTERS)
        if not isinstance(run_to_time_limit, (bool, np.bool_)):
            raise ValueError(f"run_to_time_limit must be True or False, got {run_to_time_limit!r}")
        self.run_to_time_limit = bool(run_to_time_limit)
        self.robot_name = check_choice("robot", robot, ROBOTS)
        self.control_mode = check_choice("control_mode", control_mode, CONTROL_MODES)
        if self.control_mode != "kinematic":
            raise ValueError(f"control_mode must be 'kinematic' for robot='diffdrive', got {control_mode!r}")
        self.obs_mode = check_choice("obs_mode", obs_mode, OBS_MODES)
        self.measurement = check_choice("measurement", measurement, MEASUREMENTS)
        if self.measurement == "image":
            raise ValueError("measurement='image' is not implemented for ActiveSLAM-v0 (marker detection in the "
                             "rendered image); use measurement='projection'")
        self.render_mode = check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        self.n_landmarks = check_int("n_landmarks", n_landmarks, minimum=1, maximum=16)
        self.goal_distance = check_positive("goal_distance", goal_distance)
        self.odometry_noise = check_nonnegative("odometry_noise", odometry_noise)
        self.pixel_noise = check_nonnegative("pixel_noise", pixel_noise)
        self.max_range = check_positive("max_range", max_range)
        self.robot_radius = check_positive("robot_radius", robot_radius)
        self.goal_tolerance = check_positive("goal_tolerance", goal_tolerance)
        self.dt = check_dt(dt)
        self.max_linear_velocity = check_positive("max_linear_velocity", max_linear_velocity)
        self.max_angular_velocity = check_positive("max_angular_velocity", max_angular_velocity)
        self.camera = as_camera(camera)
        self.image_size = check_size("image_size (height, width)", image_size, 2, minimum=36)
        self.obs_camera = self.camera.scaled(width=self.image_size[1], height=self.image_size[0])
        self.reward_weights = check_reward_weights(reward_weights, self.default_reward_weights,
                                                   self.reward_term_names)
        if self.version >= 1:
            self.reward_term_names = (*type(self).reward_term_names, "success")
            self._time_limit = time_limit(self)

        self._warm_up_kernels(self.robot_name)
        self.sim = Simulation(renderer=renderer)
        self.robot = DiffDriveRobot(self.sim, odometry_noise=self.odometry_noise)
        eMc = self.robot.eMc
        self._eRc = eMc[:3, :3].copy()
        self._cMe = self.robot.cMe
        #: the camera centre's horizontal position in the base frame (m), the filter's camera offset.
        self.camera_offset = (float(eMc[0, 3]), float(eMc[1, 3]))
        #: horizontal half field of view (rad) of the camera (ignoring its tilt), for the planners.
        self.half_fov = math.atan2(self.camera.cx, self.camera.fx)
        #: a centre closer than this to a post centre is a collision (m).
        self.clearance_radius = self.robot_radius + self.post_radius
        cam = self.camera
        self._k = np.array([cam.fx, cam.fy, cam.cx, cam.cy], dtype=np.float64)
        self._size = np.array([cam.width, cam.height], dtype=np.float64)
        self._est = np.zeros(3 + 2 * self.n_landmarks)
        self._cov = np.zeros((3 + 2 * self.n_landmarks,) * 2)
        sigma = max(self.pixel_noise, 0.05) / self.camera.fx
        #: the bearing variance at the image centre (rad^2), for the planners.
        self.bearing_variance = sigma * sigma
        noise_floor = 0.0 if self.odometry_noise > 0 else 1e-5
        if self.slam_filter == "gsf-dd-ekf":
            self.ekf: EKFSLAM | GaussianSumSLAM = GaussianSumSLAM(
                self.n_landmarks, self.robot.half_axle, wheel_noise=self.odometry_noise, wheel_noise_floor=noise_floor,
                camera_offset=self.camera_offset, min_range=0.6, max_range=self.max_range,
                depth_hypotheses=GSF_DEPTH_HYPOTHESES)
        else:
            self.ekf = EKFSLAM(self.n_landmarks, self.robot.half_axle, wheel_noise=self.odometry_noise,
                               wheel_noise_floor=noise_floor,
                               camera_offset=self.camera_offset, min_range=0.6,
                               observability_constrained=self.slam_filter == "oc-ekf",
                               divided_difference=self.slam_filter in ("dd-ekf", "log-dd-ekf", "gs-dd-ekf"),
                               log_inverse_depth=self.slam_filter == "log-dd-ekf",
                               depth_hypotheses=DEPTH_HYPOTHESES if self.slam_filter == "gs-dd-ekf" else 0,
                               depth_confidence=DEPTH_CONFIDENCE, depth_inflation=DEPTH_INFLATION,
                               max_range=self.max_range if self.slam_filter in ("log-dd-ekf", "gs-dd-ekf") else None)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        n = self.n_landmarks
        low = np.concatenate([[-20, -20, 0, 0, 0, -1, -1], np.tile([-20, -20, 0, 0, 0], n)]).astype(np.float32)
        high = np.concatenate([[20, 20, 10, 10, 10, 1, 1], np.tile([20, 20, 10, 1, 1], n)]).astype(np.float32)
        self._feature_space = spaces.Box(low, high, dtype=np.float32)
        image = spaces.Box(0, 255, shape=(*self.image_size, 3), dtype=np.uint8)
        if self.obs_mode == "features":
            self.observation_space = self._feature_space
        elif self.obs_mode == "rgb":
            self.observation_space = image
        else:
            self.observation_space = spaces.Dict({"features": self._feature_space, "rgb": image})
        self._odometry = np.zeros(2)
        if self.estimator == "agent":
            self._make_prediction_spaces()
        self._landmarks = np.zeros((n, 2))
        self._goal = np.zeros(2)
        self._d0 = 1.0
        self._t = 0.0
        self._vw = np.zeros(2)
        self._twist = np.zeros(6)
        self._started = False
        self._closed = False

    # ------------------------------------------------------------------ actions
    def velocity_to_action(self, v: float, w: float) -> np.ndarray:
        """The action (2,) float32 of the base velocity ``(v, w)`` (m/s, rad/s), clipped to [-1, 1]."""
        a = np.array([v / self.max_linear_velocity, w / self.max_angular_velocity])
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def _check_action(self, action: np.ndarray) -> tuple[float, float]:
        a0, a1 = check_action(action, 2, "the base's (v, w) in [-1, 1]", finite=True).tolist()
        return min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0)

    # ------------------------------------------------------------------ episode
    def _draw_landmarks(self, options: dict[str, Any]) -> None:
        rng = self.np_random
        n = self.n_landmarks
        if "landmarks" in options:
            self._landmarks = as_array("options['landmarks']", options["landmarks"], (n, 2)).copy()
            return
        start, goal = self._start[:2], self._goal
        seg = goal - start
        length2 = max(float(seg @ seg), 1e-12)
        pts: list[np.ndarray] = []
        for _ in range(200 * n):
            q = np.array([rng.uniform(0.8, self.goal_distance + 0.5), rng.uniform(-2.5, 2.5)])
            if np.linalg.norm(q - start) < 1.0 or np.linalg.norm(q - goal) < 1.0:
                continue
            closest = start + min(max(float((q - start) @ seg) / length2, 0.0), 1.0) * seg
            if np.linalg.norm(q - closest) < self.corridor:
                continue
            if any(np.linalg.norm(q - o) < 1.2 for o in pts):
                continue
            pts.append(q)
            if len(pts) == n:
                break
        while len(pts) < n:  # an over-full field (many landmarks): the rest without the spacing rule
            pts.append(np.array([rng.uniform(0.8, self.goal_distance + 0.5), rng.uniform(-2.5, 2.5)]))
        self._landmarks = np.array(pts)

    def _check_landmarks(self, options: dict[str, Any]) -> None:
        """Refuse given posts that are physically impossible: two posts inside each other, a post where the robot
        stands at the start (an immediate collision), or a goal the robot cannot reach without touching a post
        (every point within ``goal_tolerance`` of the goal within ``clearance_radius`` of it: a goal inside a post
        among them)."""
        posts = self._landmarks
        for i in range(len(posts)):
            for j in range(i):
                d = float(np.linalg.norm(posts[i] - posts[j]))
                if d < 2.0 * self.post_radius:
                    raise ValueError(f"options['landmarks'] puts the posts of landmarks {j} and {i} inside each other "
                                     f"(centres {d:.4g} m apart < 2 post radii = {2.0 * self.post_radius:g} m)")
        start, goal = self._start[:2], self._goal
        where = " and ".join(f"options[{k!r}]" for k in ("landmarks", "pose") if k in options)
        verb = "put" if " and " in where else "puts"
        gap = np.linalg.norm(posts - start, axis=1)
        i = int(np.argmin(gap))
        if gap[i] < self.clearance_radius:
            raise ValueError(f"{where} {verb} the post of landmark {i} where the robot stands: {gap[i]:.4g} m from the "
                             f"start {start.tolist()} < robot_radius + post radius = {self.clearance_radius:g} m")
        where = " and ".join(f"options[{k!r}]" for k in ("landmarks", "goal") if k in options)
        verb = "put" if " and " in where else "puts"
        gap = np.linalg.norm(posts - goal, axis=1)
        i = int(np.argmin(gap))
        if gap[i] < self.post_radius or gap[i] + self.goal_tolerance <= self.clearance_radius:
            raise ValueError(f"{where} {verb} the goal {goal.tolist()} {gap[i]:.4g} m from the post of landmark {i}: "
                             f"{'inside the post' if gap[i] < self.post_radius else 'unreachable'} (the robot "
                             f"touches a post closer than {self.clearance_radius:g} m and succeeds within "
                             f"goal_tolerance = {self.goal_tolerance:g} m of the goal)")

    def _build_scene(self) -> None:
        self.sim.clear_targets()
        h = self.marker_height
        for i, (x, y) in enumerate(self._landmarks):
            colour = LANDMARK_COLOURS[i % len(LANDMARK_COLOURS)]
            self.sim.add_cylinder(f"post{i}", np.array([x, y, 0.5 * (h - 0.06)]), np.array([0.0, 0.0, 1.0]),
                                  self.post_radius, h - 0.06, rgba=(0.55, 0.55, 0.55, 1.0), exact=False)
            self.sim.add_points(f"marker{i}", np.array([[x, y, h]]), radius=0.06, rgba=colour)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._refuse_reset_after_close()
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        options = dict(options or {})
        check_option_keys("options", options, self.reset_options)
        super().reset(seed=seed)
        rng = self.np_random
        start = np.array([0.0, 0.0, rng.uniform(-0.3, 0.3)])
        goal = np.array([self.goal_distance, rng.uniform(-1.5, 1.5)])
        if "pose" in options:
            start = as_array("options['pose']", options["pose"], (3,)).copy()
        if "goal" in options:
            goal = as_array("options['goal']", options["goal"], (2,)).copy()
        self._start, self._goal = start, goal
        self._draw_landmarks(options)
        if "landmarks" in options:  # drawn posts keep 1 m from the start and the goal by construction
            self._check_landmarks(options)
        self._build_scene()
        self.robot.reset(start, rng=rng)
        self.ekf.reset(start, 1e-6 * np.eye(3))
        self._t = 0.0
        self._vw = np.zeros(2)
        self._twist = np.zeros(6)
        self._d0 = max(float(np.linalg.norm(goal - start[:2])), 1e-6)
        self._odometry = np.zeros(2)
        meas = self._measure_and_update()
        self._started = True
        terms = {name: 0.0 for name in self.reward_term_names}
        collision = self._collision()
        info = self._info(meas, terms, False, collision)
        if self.estimator == "agent":
            self._agent_info(info, self._reset_prediction(self._observer_tuple(info)), None)
        return self._observation(meas), info

    def step(self, action: np.ndarray):
        if not self._started:
            self._refuse_step()
        prediction = None
        if self.estimator == "agent":
            action, prediction = split_action(action, self.action_space)
        a0, a1 = self._check_action(action)
        step = self.robot._apply(a0 * self.max_linear_velocity, a1 * self.max_angular_velocity, self.dt)
        r = self.robot.wheel_radius
        self._odometry = np.array([r * float(step.encoder[0]), r * float(step.encoder[1])])
        self.ekf._predict(self._odometry[0], self._odometry[1])
        self._vw = step.applied
        self._twist = step.camera_twist
        self._t += self.dt
        meas = self._measure_and_update()
        collision = self._collision()
        dist = self._goal_distance()
        errors = self._errors()
        pose_err, map_err = errors[0], errors[2]
        scored = None
        if prediction is not None:  # the terms score the prediction against the truth at the start of the step
            truth = self.true_state()
            scored = self._score_prediction(prediction, (pose_err + map_err, self._est.copy(), truth, 0.0))
            pose_err, _, map_err = self._state_errors(prediction, scored[2])
        wts = self.reward_weights
        terms = {
            "task": -wts["task"] * min(dist / self._d0, TASK_CAP),
            "estimation": -wts["estimation"] * (min(pose_err, 1.0) + map_err),
            "effort": -wts["effort"] * (a0 * a0 + a1 * a1) / 2.0,
            "collision": failure_charge(wts["collision"], self._worst_step_cost(),
                                        steps_left(self, self._t, self.dt)) if collision else 0.0,
        }
        success = dist < self.goal_tolerance and not collision
        if self.version >= 1:  # v0 charges a collision the skipped steps already; v1 adds the success credit
            terms = v1_terms(terms, "collision", wts["collision"], self._worst_step_cost(), collision, success,
                             steps_left(self, self._t, self.dt), self._time_limit)
        reward = float(sum(terms.values()))
        info = self._info(meas, terms, success, collision, errors)
        if scored is not None:
            self._agent_info(info, scored, terms)
        terminated = bool(success or collision) and not self.run_to_time_limit
        return self._observation(meas), reward, terminated, False, info

    # ------------------------------------------------------------------ agent estimation
    def _observer_tuple(self, info: dict[str, Any]) -> tuple:
        """The filter's estimation as the agent mode keeps it: ``(error, estimate, truth, 0)``."""
        return info["estimation_error"], info["estimate"].copy(), info["true_value"].copy(), 0.0

    def _agent_info(self, info: dict[str, Any], scored: tuple, terms: dict[str, float] | None) -> None:
        """Turn the step's info into the agent mode's: the prediction's error, estimate and target, and the
        filter's beside them (:meth:`AgentEstimation._prediction_info`)."""
        error, prediction, target, _ = scored
        info.update(self._prediction_info(terms, error, target))
        info["estimation_error"] = float(error)
        info["estimate"] = np.array(prediction, dtype=np.float64)
        info["true_value"] = np.array(target, dtype=np.float64)

    def _state_errors(self, estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
        """(pose error (m), heading error (rad), map error (m)) of a state (3 + 2N,) against the true state: the
        filter's measure (Rewards) with every landmark counted (the filter's unseen ones have estimate 0 and count
        1 m, as a drawn post is at least 1 m from the start)."""
        landmarks = np.ascontiguousarray(truth[3:].reshape(-1, 2))
        return _errors(estimate, truth[:3], landmarks, np.ones(landmarks.shape[0], dtype=np.bool_))

    def _prediction_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The prediction: the state ``(x, y, theta, m_1x, m_1y, ...)`` (3 + 2N,) in the world frame (m, rad), in
        [-20, 20] m and [-pi, pi] rad."""
        high = np.concatenate([[20.0, 20.0, math.pi], np.full(2 * self.n_landmarks, 20.0)])
        return -high, high

    def _estimate_columns(self) -> np.ndarray:
        return np.arange(self._feature_space.shape[0])  # every feature is made from the filter's estimate

    def _agent_feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """What the filter reads: the goal (2,) (world frame, m), the base velocity of the last step divided by
        the action scale (2,), the wheel odometry of the last step (2,) (each wheel's distance, m), the N measured
        bearings (rad, 0 when not measured) and the N measured flags."""
        n = self.n_landmarks
        low = np.concatenate([[-20.0, -20.0, -1.0, -1.0, -1.0, -1.0], np.full(n, -math.pi), np.zeros(n)])
        high = np.concatenate([[20.0, 20.0, 1.0, 1.0, 1.0, 1.0], np.full(n, math.pi), np.ones(n)])
        return low, high

    def _agent_features(self, meas: dict[str, Any]) -> np.ndarray:
        visible = meas["visible"]
        return np.concatenate([self._goal, [self._vw[0] / self.max_linear_velocity,
                                            self._vw[1] / self.max_angular_velocity], self._odometry,
                               np.where(visible, meas["bearings"], 0.0), visible.astype(np.float64)])

    def _estimate_error(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """``e_pose + e_map`` (Rewards) of a state against the true state (:meth:`_state_errors`)."""
        pose_err, _, map_err = self._state_errors(estimate, truth)
        return float(pose_err + map_err)

    def _estimation_cost(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """The negated estimation term, ``w_e (min(e_pose, 1 m) + e_map) / 1 m``."""
        pose_err, _, map_err = self._state_errors(estimate, truth)
        return float(self.reward_weights["estimation"] * (min(pose_err, 1.0) + map_err))

    def _worst_step_cost(self) -> float:
        """The largest cost of one step without a collision: task capped at TASK_CAP, estimation at 2, effort at w_u."""
        w = self.reward_weights
        return TASK_CAP * w["task"] + 2.0 * w["estimation"] + w["effort"]

    # ------------------------------------------------------------------ measurement and filter
    def _measure_and_update(self) -> dict[str, Any]:
        """Project the markers from the true camera pose, add pixel noise, turn them into bearings (:func:`_measure`)
        and feed the EKF in marker-id order. Returns the step's measurement record."""
        n = self.n_landmarks
        bearings, variances, depths = np.empty(n), np.empty(n), np.empty(n)
        pixels, visible = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        noise = self.np_random.standard_normal((n, 2)) * self.pixel_noise
        _measure(self._landmarks, self.marker_height, self.robot._wMc, self._eRc, self._k, self._size,
                 self.border_margin, self.max_range, noise, max(self.pixel_noise, 0.05), bearings, variances,
                 pixels, visible, depths)
        rejected = self.ekf.update_many(visible, bearings, variances)
        self._est, self._cov = self.ekf.euclidean(UNSEEN_STD)
        return {"bearings": bearings, "pixels": pixels, "visible": visible, "depths": depths, "rejected": rejected}

    def _errors(self) -> tuple[float, float, float]:
        """(pose error (m), heading error (rad), map error (m)) of the filter against the truth (Rewards)."""
        return _errors(self._est, np.array(self.robot._pose), self._landmarks, self.ekf.initialised)

    def _collision(self) -> bool:
        x, y, _ = self.robot._pose
        return _closest_gap2(self._landmarks, x, y) < self.clearance_radius**2

    def _goal_distance(self) -> float:
        x, y, _ = self.robot._pose
        return math.hypot(self._goal[0] - x, self._goal[1] - y)

    # ------------------------------------------------------------------ observation and info
    def _features(self, meas: dict[str, Any]) -> np.ndarray:
        out = np.empty(7 + 5 * self.n_landmarks)
        _features(self._est, self._cov, self._goal, self._vw, self.max_linear_velocity, self.max_angular_velocity,
                  meas["visible"], self.ekf.initialised, out)
        return out

    def _observation(self, meas: dict[str, Any]):
        if self.obs_mode == "rgb":
            return self._render_obs()
        space = self._feature_space
        features = self._features(meas).astype(np.float32)
        np.minimum(np.maximum(features, space.low, out=features), space.high, out=features)
        if self.estimator == "agent":
            features = self._measured_features(features, meas)
        if self.obs_mode == "features":
            return features
        return {"features": features, "rgb": self._render_obs()}

    def _render_obs(self) -> np.ndarray:
        return self.sim.render(self.obs_camera, self.robot.camera_pose())

    def true_state(self) -> np.ndarray:
        """(3 + 2N,) the true ``(x, y, theta, m_1x, m_1y, ...)`` (world frame)."""
        return np.concatenate([self.robot.pose, self._landmarks.ravel()])

    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    #: the marker colours by id (for drawing).
    landmark_colours = LANDMARK_COLOURS

    @property
    def landmarks(self) -> np.ndarray:
        """(N, 2) true post positions (m)."""
        return self._landmarks.copy()

    def _info(self, meas: dict[str, Any], terms: dict[str, float], success: bool, collision: bool,
              errors: tuple[float, float, float] | None = None) -> dict[str, Any]:
        estimate, cov = self._est, self._cov  # fresh arrays of this step (EKFSLAM.euclidean)
        seen = self.ekf.initialised.copy()
        visible = meas["visible"]
        pose_err, head_err, map_err = self._errors() if errors is None else errors
        pose_cov = self.ekf.pose_covariance
        dist = self._goal_distance()
        return {
            "task_error": dist,
            "estimation_error": float(pose_err + map_err),
            "reward_terms": terms,
            "estimate": estimate,
            "true_value": self.true_state(),
            "estimate_covariance": cov,
            "pose_error": float(pose_err),
            "heading_error": float(head_err),
            "map_error": float(map_err),
            "features": np.where(visible, meas["bearings"], 0.0),
            "desired_features": np.array(self._goal),  # the task's target: the goal position (world frame, m)
            "depths": meas["depths"],
            "pixels": np.where(visible[:, None], meas["pixels"], -1.0),
            "landmarks_visible": visible,
            "landmarks_seen": seen,
            "rejected": int(meas["rejected"]),
            # the information of the least-known direction of the pose: 1 / largest eigenvalue of its covariance
            "sigma_min": float(1.0 / max(_largest_eigenvalue(np.ascontiguousarray(pose_cov)), 1e-12)),
            "camera_pose": self.robot.camera_pose(),
            "camera_velocity": np.array(self._twist),
            "base_velocity": np.array(self._vw),
            "goal": np.array(self._goal),
            "visible": bool(meas["visible"].any()),
            "collision": bool(collision),
            "is_success": bool(success),
            "time": float(self._t),
        }

    def _forget_episode(self) -> None:
        self._started = False
