"""EyeToHandReach-v0: a fixed camera observes a 4-point marker on the Panda's hand; bring the marker's image points to
their desired positions by moving the end effector."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from vsenvs.camera import PinholeCamera
from vsenvs.envs.base import Measurement
from vsenvs.envs.ibvs_reach import IBVSReachEnv, draw_cMo
from vsenvs.envs.measure import measure_markers
from vsenvs.envs.point_depth import MARKER_RGBA, _depth_errors
from vsenvs.geometry import homogeneous, inverse, twist_transform
from vsenvs.registry import ROBOTS
from vsenvs.se3_kernels import rigid_between
from vsenvs.sim import make_robot
from vsenvs.sim.panda_kinematics import PandaKinematics
from vsenvs.sim.robots import PANDA_HOME_Q

__all__ = ["EyeToHandReachEnv", "HAND_M_MARKER", "MARKER_HOME_POSE"]

#: Pose of the marker frame e (the end-effector frame of the action) in the Panda's hand frame ``panda_hand``: a plate
#: 5 cm in front of the hand (along the hand's x, away from the robot at home) and 3 cm along the hand's z; its
#: normal z_e points into the hand (-x of the hand), x_e = -y of the hand, y_e = z of the hand. At the home pose z_e
#: is -x_w and y_e is -z_w, so a camera in front of the robot looking back at it (optical axis -x_w) sees the marker
#: upright.
HAND_M_MARKER = homogeneous(np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
                            np.array([0.05, 0.0, 0.03]))
#: Pose wMe of the marker frame at the Panda's home joints (also the free-flying marker's start), from the
#: double-precision kinematics: about (0.357, 0, 0.560) m.
MARKER_HOME_POSE = PandaKinematics(HAND_M_MARKER).camera_pose(PANDA_HOME_Q)


class EyeToHandReachEnv(IBVSReachEnv):
    """A fixed camera observes 4 points on the Panda's hand; move the hand to bring their images to the desired ones.

    Eye-to-hand visual servoing (the camera does not move; the end effector carries the target).

    ## Description

    The marker is IBVSReach's square of 4 points (side 0.1 m) in the plane z = 0 of the marker frame e, rigidly
    attached to the Panda's hand (:data:`HAND_M_MARKER`; with ``robot="free"`` the marker flies freely, with no
    arm). A camera, fixed in the world, looks at it; its pose ``wMc`` and intrinsics are known. The desired image
    ``s*`` is the projection of the points at the desired pose ``cdMo`` of the marker in the camera frame (default:
    facing the camera 0.5 m ahead). The depths are unknown and estimated on line by IBVSReach's observer, driven by
    the twist of the camera relative to the marker, ``-cVe u_e``. A point of the end effector moves in the image as
    ``ds/dt = -L_s cVe u_e`` (``-L_s cVe eJe q_dot`` in joint velocities; :func:`vsenvs.features.eye_to_hand_jacobian`,
    docs/maths.md#eye-to-hand): the sign is the opposite of the eye-in-hand ``L_s cVe eJe``.

    Here the target frame o of IBVSReach's names (``cMo``, ``cdMo``, ``model_points``) is the marker frame e.

    ## Action space

    ``Box(-1, 1, (6,), float32)``: the end-effector twist ``u_e = (v, w)`` expressed in the marker frame e (the
    velocity of e's origin and the angular velocity, both in e's axes), linear first; v scaled by
    ``max_linear_velocity`` (default 0.25 m/s) and limited in norm to it, w by ``max_angular_velocity`` (default
    1.0 rad/s) per component. The Panda realises it exactly as the eye-in-hand environments realise a camera twist
    (damped least squares of ``eJe``, joint limits; :mod:`vsenvs.sim.robots`) with the marker frame in the camera's
    place; ``info["camera_velocity"]`` is the end-effector twist realised (frame e), ``info["relative_velocity"]``
    the camera's twist relative to the marker, ``-cVe u_e`` (camera frame).

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 7 | measured normalized image points s = (x1, y1, ..., x4, y4) | - | [-2, 2] |
    | 8 .. 15 | error s - s* | - | [-4, 4] |
    | 16 .. 19 | estimated depths Z-hat_k | m | [0, 5] |
    | 20 .. 25 | the end-effector twist applied during the last step, divided by the action scale | - | [-1, 1] |

    ``obs_mode="rgb"``: the fixed camera's image (the marker only: the render scene holds the targets).

    ## Rewards

    As IBVSReach: ``task = -w_t min(||s - s*||, 2)``, ``estimation = -w_e min(e, 2)`` (mean relative
    inverse-depth error), ``effort = -w_u |a|^2 / 6``, ``visibility = -w_v`` when a point is lost. Defaults: w_t = 1,
    w_e = 0.1, w_u = 0.01, w_v = 50.

    ## Starting state

    The arm at its home joints (the marker at :data:`MARKER_HOME_POSE`). The camera is placed so that the marker's
    pose in it, ``cMo``, is IBVSReach's draw (``cdMo`` displaced by a translation uniform in [-0.1, 0.1]^2 x
    [-0.1, 0.25] m and a rotation of angle uniform in [0, 30] degrees about a uniform axis, every point 20 px inside
    the image), redrawn until the goal ``wMc cdMo`` of the marker is reachable by the arm with every joint 0.15 rad
    inside its range: ``wMc = wMe(0) cMo^-1``. Initial depth estimates as IBVSReach. ``reset(options=...)`` accepts
    ``"cMo"`` (the marker's initial pose in the camera frame, which places the camera), ``"cdMo"``, ``"points"``
    ((N, 3) marker-frame points) and ``"initial_depths"``.

    ## Episode end

    Success: ``||s - s*|| < 0.005`` for 0.2 s. Failure: a point leaves the image. Truncation: 250 steps (10 s).
    Measured on 100 seeded starts (Panda): ``ibvs`` with the observer's depths succeeds in 95 %, with the true depths,
    the desired L and ``pbvs`` in 100 %; against the initial rotation, IBVS with the current L and PBVS converge from
    every start up to 90 degrees (docs/baselines.md, "Eye-to-hand").

    ## Arguments

    The common arguments (``robot`` "panda" or "free", ``dt`` = 0.04 s, ...), plus ``observer`` ("active-sfm" or
    "ekf") and ``observer_gain``. ``info`` adds to IBVSReach's: ``cVe`` (6, 6) (``twist_transform(cMo)``),
    ``end_effector_pose`` wMe (4, 4) and ``relative_velocity``; ``camera_pose`` is the fixed camera's wMc.

    ## Version history

    * v1 (``EyeToHandReach-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1
      rewards") with the dynamics, observations and success rule of v0, as IBVSReach-v1 (c = 2.21 by default).
    * v0: initial version.
    """

    robots: ClassVar[tuple[str, ...]] = ROBOTS

    def __init__(self, observer: str = "active-sfm", observer_gain: float | None = None, **kwargs: Any) -> None:
        self._wMc = np.eye(4)
        self._marker_at: np.ndarray | None = None
        super().__init__(observer=observer, observer_gain=observer_gain, **kwargs)

    # -------------------------------------------------------------- the arm carries the marker
    def _make_robot(self) -> Any:
        """The Panda carrying the marker frame e in its camera's place (``eMc`` = :data:`HAND_M_MARKER`), or a
        free-flying marker starting at :data:`MARKER_HOME_POSE`."""
        if self.robot_name == "free":
            return make_robot("free", self.sim, wMc=MARKER_HOME_POSE)
        return make_robot("panda", self.sim, control_mode=self.control_mode, eMc=HAND_M_MARKER)

    def end_effector_pose(self) -> np.ndarray:
        """(4, 4) current pose wMe of the marker frame."""
        return self.robot.camera_pose()

    def camera_pose(self) -> np.ndarray:
        """(4, 4) pose wMc of the fixed camera for this episode."""
        return self._wMc.copy()

    def cMo(self) -> np.ndarray:
        """(4, 4) true current pose of the marker frame in the fixed camera's frame."""
        return rigid_between(self._wMc, self.robot.camera_pose())

    def cVe(self) -> np.ndarray:
        """(6, 6) twist transform from the marker frame e to the camera frame: ``twist_transform(cMo)``."""
        return twist_transform(self.cMo())

    def relative_twist(self, u_e: np.ndarray) -> np.ndarray:
        """The twist (6,) of the camera relative to the marker, in the camera frame, under the end-effector twist
        ``u_e`` (frame e): ``-cVe u_e``, under which a static marker would move in the image as this one does."""
        return -(self.cVe() @ u_e)

    def _camera_pose_at_start(self, cMo: np.ndarray) -> np.ndarray:
        self._wMc = self.robot.camera_pose() @ inverse(cMo)
        return self._wMc.copy()

    def _draw_cMo(self, cdMo: np.ndarray) -> np.ndarray:
        wMe = self.robot.camera_pose()
        return draw_cMo(self.np_random, self.camera, self.model_points, cdMo,
                        lambda cMo: self.robot.can_reach(wMe @ inverse(cMo) @ cdMo))

    # -------------------------------------------------------------- measurement at the fixed camera
    def points_camera(self) -> np.ndarray:
        """(N, 3) true positions of the marker points in the fixed camera's frame, metres."""
        return (self._wP - self._wMc[:3, 3]) @ self._wMc[:3, :3]

    def _measure(self) -> Measurement:
        wMe = self.robot.camera_pose()
        self._wMo = wMe
        self._wP = np.ascontiguousarray(self.model_points @ wMe[:3, :3].T + wMe[:3, 3])
        self._cP, xy, uv, visible, centroid = measure_markers(
            self.camera, self._wP, self._wMc, self.pixel_noise, self.np_random, self.border_margin,
            self._renderer(), color=MARKER_RGBA)
        return Measurement(s=xy.reshape(-1), visible=visible, centroid=centroid, pixels=uv)

    def _update_observer(self, meas: Measurement, twist: np.ndarray) -> None:
        # the observer's model is a static scene seen by a moving camera: the relative twist -cVe u_e (constant over
        # the step, since Ad(exp(u t)) u = u)
        super()._update_observer(meas, self.relative_twist(twist))

    def _estimation(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        chi_hat = self._chi_hat()
        meas = self._meas
        err, chi, self._z_hat, self._centroid_depth, sigma = _depth_errors(
            chi_hat, self._cP, meas.s, self.relative_twist(self._last_twist))
        return err, chi_hat, chi, sigma if meas.visible else 0.0

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        info = super()._extra_info(meas)
        cVe = twist_transform(info["cMo"])
        info.update({"camera_pose": self._wMc.copy(), "end_effector_pose": self.robot.camera_pose(), "cVe": cVe,
                     "relative_velocity": -(cVe @ self._last_twist)})
        return info

    # -------------------------------------------------------------- rendering from the fixed camera
    def _view(self, camera: PinholeCamera) -> np.ndarray:
        """The fixed camera's image with the marker bodies moved to the marker's current points."""
        if self._marker_at is None or not np.array_equal(self._marker_at, self._wP):
            self.sim.remove("points")
            self.sim.add_points("points", self._wP, radius=self.marker_radius, rgba=self.marker_rgba)
            self._marker_at = self._wP.copy()
        return self.sim.render(camera, self._wMc)

    def _spawn(self, options: dict[str, Any]) -> None:
        super()._spawn(options)
        self._marker_at = self._wP.copy()

    def _renderer(self) -> Callable[[], np.ndarray] | None:
        if self.measurement != "image":
            return None
        return lambda: self._view(self.camera)

    def _render_obs(self) -> np.ndarray:
        return self._view(self.obs_camera)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._view(self.camera)
