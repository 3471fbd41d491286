"""IBVSTrack-v0: hold the visual goal of IBVSReach's four points while the target moves."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vsenvs._checks import as_array, check_choice, check_positive
from vsenvs.envs.base import Measurement, success_credit, time_limit
from vsenvs.envs.ibvs_reach import IBVSReachEnv

__all__ = ["IBVSTrackEnv", "TargetMotion", "TARGET_MOTIONS", "draw_target_motion", "SPEED_RANGE", "AMPLITUDE_RANGE",
           "FREQUENCY_RANGE"]

#: The motion models of the target (``target_motion``).
TARGET_MOTIONS: tuple[str, ...] = ("constant", "sinusoid")
#: Range of the drawn speed of the constant-velocity motion (m/s).
SPEED_RANGE: tuple[float, float] = (0.01, 0.03)
#: Range of the drawn amplitude of the sinusoidal motion (m).
AMPLITUDE_RANGE: tuple[float, float] = (0.02, 0.04)
#: Range of the drawn frequency of the sinusoidal motion (Hz).
FREQUENCY_RANGE: tuple[float, float] = (0.1, 0.2)


@dataclass(frozen=True)
class TargetMotion:
    """A lateral translation of the target in its own plane (the x-y plane of the target frame o).

    ``kind="constant"``: displacement ``p(t) = vector t`` (vector (2,) m/s); ``kind="sinusoid"``: ``p(t) = vector
    sin(2 pi frequency t)`` (vector (2,) the amplitude, m; frequency in Hz), so the target starts at rest position
    with its largest speed ``2 pi f |A|``. Both are expressed along the target frame's x and y axes.
    """

    kind: str
    vector: np.ndarray
    frequency: float = 0.0

    def offset(self, t: float) -> np.ndarray:
        """Displacement (2,) (m) at time t (s), along the target frame's x and y axes."""
        if self.kind == "constant":
            return self.vector * t
        return self.vector * math.sin(2.0 * math.pi * self.frequency * t)

    def velocity(self, t: float) -> np.ndarray:
        """Velocity (2,) (m/s) at time t (s), along the target frame's x and y axes (d offset / dt)."""
        if self.kind == "constant":
            return self.vector.copy()
        w = 2.0 * math.pi * self.frequency
        return self.vector * (w * math.cos(w * t))


def draw_target_motion(rng: np.random.Generator, kind: str) -> TargetMotion:
    """A motion of kind ``kind`` drawn from ``rng``: a direction uniform on the circle of the target plane, then for
    ``"constant"`` a speed uniform in :data:`SPEED_RANGE`, for ``"sinusoid"`` an amplitude uniform in
    :data:`AMPLITUDE_RANGE` and a frequency uniform in :data:`FREQUENCY_RANGE`."""
    kind = str(check_choice("target_motion", kind, TARGET_MOTIONS))
    angle = rng.uniform(0.0, 2.0 * math.pi)
    direction = np.array([math.cos(angle), math.sin(angle)])
    if kind == "constant":
        return TargetMotion(kind, direction * rng.uniform(*SPEED_RANGE))
    amplitude = rng.uniform(*AMPLITUDE_RANGE)
    return TargetMotion(kind, direction * amplitude, float(rng.uniform(*FREQUENCY_RANGE)))


class IBVSTrackEnv(IBVSReachEnv):
    """Hold the 4 image points of IBVSReach at their desired positions while the target translates in its plane.

    ## Description

    The scene, features, observer and rewards of :class:`IBVSReachEnv` (a square of 4 points of side 0.1 m, desired
    image ``s*`` at ``cdMo``, depths unknown and estimated on line), but the target moves: a lateral translation in
    its own plane, constant velocity or sinusoid (``target_motion``), drawn per episode from the environment's
    generator. The camera starts at the goal, so the task is tracking: ``e_dot = L_e v_c + de/dt``, and a
    proportional law lags the target by ``e = (de/dt) / lambda`` (docs/maths.md, "Moving target"). The observer
    assumes a static scene, so the target's motion biases its depth estimates. The target's true velocity is in
    ``info`` (for oracles and analysis; it is not observed).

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

    As IBVSReach: ``task = -w_t min(||s - s*||, 2)``, ``estimation = -w_e min(e, 2)`` (mean relative inverse-depth
    error), ``effort = -w_u |a|^2 / 6``, ``visibility = -w_v`` when a point is lost. Defaults: w_t = 1, w_e = 0.1,
    w_u = 0.01, w_v = 50.

    ## Starting state

    The camera at the goal: ``cMo = cdMo`` (the square facing the camera 0.5 m ahead), so ``s = s*`` at reset.
    The target's motion: ``target_motion="constant"``, a velocity of direction uniform in the target plane and speed
    uniform in [0.01, 0.03] m/s; ``"sinusoid"``, ``p(t) = A sin(2 pi f t)`` along a uniform direction of the plane,
    ``|A|`` uniform in [0.02, 0.04] m and f uniform in [0.1, 0.2] Hz (at most 0.05 m/s). Initial depth estimates as
    IBVSReach. ``reset(options=...)`` accepts IBVSReach's ``"cMo"`` (a start offset from the goal), ``"cdMo"``,
    ``"points"``, ``"initial_depths"``, and ``"target_motion"`` (the model for this episode), ``"target_velocity"``
    ((2,) m/s along the target frame's x and y: the constant velocity exactly), ``"target_amplitude"`` ((2,) m) and
    ``"target_frequency"`` (Hz) (the sinusoid exactly; both needed). A motion that, with the camera at rest, takes a
    point less than 20 px from the image border within the first second (the time constant of IBVS at lambda = 1)
    is refused with ValueError naming the option.

    ## Episode end

    Success is decided at the time limit: the image error ``||s - s*||`` (true projection) stays below 0.005 over the
    last second of the episode (25 steps at dt = 0.04 s). The episode is ``terminated`` on failure only (a point
    leaves the image); at the time limit (250 steps, 10 s) the environment itself returns ``truncated=True`` with
    ``info["is_success"]`` from the last second (False on every earlier step).

    ## Arguments

    The common arguments (``dt`` = 0.04 s), plus ``observer`` ("active-sfm" or "ekf"), ``observer_gain`` and
    ``target_motion`` ("constant" or "sinusoid", default "constant"; a reset option overrides it for one episode).

    ``info`` adds ``target_velocity`` (3,) (the target's velocity in the world frame, m/s), ``target_velocity_camera``
    (3,) (the same vector expressed in the current camera frame, m/s; not relative to the camera) and
    ``target_motion`` (the episode's model).

    ## Version history

    * v1 (``IBVSTrack-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1 rewards"),
      with the dynamics, observations and success rule of v0: c = 2 (w_e + w_t) + w_u (2.21 by default); a ``success``
      term ``B = c (T + 1)`` on the last step when the episode succeeds (T = 250 steps, the registered time limit),
      and a loss of the target charged ``-(w_v + c n)``, n the steps it skips.
    * v0: initial version.
    """

    reset_options: ClassVar[tuple[str, ...]] = (*IBVSReachEnv.reset_options, "target_motion", "target_velocity",
                                                "target_amplitude", "target_frequency")
    #: the time (s) over which the image error must stay inside the tolerance at the end of an episode.
    success_window: ClassVar[float] = 1.0
    #: the time (s) over which a motion must keep the target 20 px inside the image with the camera at rest.
    start_check_time: ClassVar[float] = 1.0

    def __init__(self, target_motion: str = "constant", **kwargs: Any) -> None:
        self.target_motion = str(check_choice("target_motion", target_motion, TARGET_MOTIONS))
        super().__init__(**kwargs)
        self._window_steps = max(1, int(round(self.success_window / self.dt)))
        self._window: deque[bool] = deque(maxlen=self._window_steps)
        self._steps = time_limit(self)
        self.motion = TargetMotion("constant", np.zeros(2))

    # ------------------------------------------------------------------ scene
    def _draw_cMo(self, cdMo: np.ndarray) -> np.ndarray:
        return cdMo.copy()  # start at the goal: the task is tracking

    def _motion_from_options(self, options: dict[str, Any]) -> tuple[TargetMotion, str]:
        """The episode's motion and the name of the option that set it (for the error message), drawn when no
        option states it."""
        kind = self.target_motion
        if "target_motion" in options:
            kind = str(check_choice("options['target_motion']", options["target_motion"], TARGET_MOTIONS))
        velocity = "target_velocity" in options
        sinus = [k for k in ("target_amplitude", "target_frequency") if k in options]
        if velocity and sinus:
            raise ValueError(f"options['target_velocity'] (constant motion) and options[{sinus[0]!r}] (sinusoid) "
                             "exclude each other")
        if velocity:
            if "target_motion" in options and kind != "constant":
                raise ValueError(f"options['target_velocity'] needs target_motion='constant', got {kind!r}")
            v = as_array("options['target_velocity']", options["target_velocity"], (2,))
            return TargetMotion("constant", v), "options['target_velocity']"
        if sinus:
            if len(sinus) != 2:
                missing = ({"target_amplitude", "target_frequency"} - set(sinus)).pop()
                raise ValueError(f"options[{sinus[0]!r}] needs options[{missing!r}] as well (the sinusoid's "
                                 "amplitude (2,) m and frequency (Hz))")
            if "target_motion" in options and kind != "sinusoid":
                raise ValueError(f"options['target_amplitude'] needs target_motion='sinusoid', got {kind!r}")
            a = as_array("options['target_amplitude']", options["target_amplitude"], (2,))
            f = check_positive("options['target_frequency']", options["target_frequency"])
            return TargetMotion("sinusoid", a, f), "options['target_amplitude'] and options['target_frequency']"
        name = "options['target_motion']" if "target_motion" in options else "target_motion"
        return draw_target_motion(self.np_random, kind), name

    def _spawn(self, options: dict[str, Any]) -> None:
        super()._spawn(options)
        self._wMo0, self._wP0 = self._wMo.copy(), self._wP.copy()
        self.motion, name = self._motion_from_options(options)
        self._window.clear()
        # with the camera at rest, every point 20 px inside the image over the first second
        wMc = self.robot.camera_pose()
        n = max(1, int(round(self.start_check_time / self.dt)))
        for k in range(n + 1):
            wP = self._points_at(k * self.dt)
            cP = (wP - wMc[:3, 3]) @ wMc[:3, :3]
            uv = self.camera.project(cP).pixels
            if not (np.all(cP[:, 2] > 0.0) and np.all(self.camera.in_image(uv, margin=20.0))):
                raise ValueError(f"{name} moves the target out of the image at the start: with the camera at rest a "
                                 f"point comes within 20 px of the border at t = {k * self.dt:.2f} s (the first "
                                 f"{self.start_check_time:g} s must keep it inside); motion {self.motion}")

    def _points_at(self, t: float) -> np.ndarray:
        """World points (N, 3) of the target at time t (s) of the episode."""
        shift = self._wMo0[:3, :2] @ self.motion.offset(t)
        return np.ascontiguousarray(self._wP0 + shift)

    def _move_target(self, t: float) -> None:
        self._wP = self._points_at(t)
        self._wMo = self._wMo0.copy()
        self._wMo[:3, 3] += self._wMo0[:3, :2] @ self.motion.offset(t)
        self.sim.remove("points")
        self.sim.add_points("points", self._wP, radius=self.marker_radius, rgba=self.marker_rgba)

    def _advance(self, twist: np.ndarray) -> tuple[np.ndarray, Measurement]:
        self._move_target(self._t + self.dt)  # the target's motion over the step, then the camera's
        return super()._advance(twist)

    def target_velocity(self) -> np.ndarray:
        """(3,) the target's velocity in the world frame (m/s) at the current time."""
        return self._wMo0[:3, :2] @ self.motion.velocity(self._t)

    # ------------------------------------------------------------------ episode end
    def _success_now(self, estimation_error: float, task_error: float) -> bool:
        return False  # success is decided at the time limit (step)

    def step(self, action: np.ndarray):
        observation, reward, terminated, truncated, info = super().step(action)
        self._window.append(bool(info["task_error"] < self.task_tolerance))
        if not terminated and int(round(self._t / self.dt)) >= self._steps:
            truncated = True
            success = len(self._window) == self._window_steps and all(self._window)
            info["is_success"] = success
            if success and self.version >= 1 and "success" in info["reward_terms"]:
                credit = success_credit(self._worst_step_cost(), self._steps)
                info["reward_terms"]["success"] = credit
                credited = float(sum(info["reward_terms"].values()))
                if "base_reward" in info:  # estimator="agent": the reward without the estimation cost
                    info["base_reward"] += credited - reward
                reward = credited
        return observation, reward, terminated, truncated, info

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        info = super()._extra_info(meas)
        v = self.target_velocity()
        info.update({"target_velocity": v, "target_velocity_camera": self.robot.camera_pose()[:3, :3].T @ v,
                     "target_motion": self.motion.kind})
        return info
