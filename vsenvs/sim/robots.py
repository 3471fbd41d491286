"""Camera carriers: the Franka Panda with an eye-in-hand camera, and a free-flying kinematic camera.

Both take a camera twist ``u = (v, w)`` (m/s, rad/s, current camera frame, linear first) for ``dt`` seconds and
report what was realised as a :class:`TwistResult`.

**Panda** (``franka_panda/panda.urdf`` from ``pybullet_data``, fixed base at the world origin). The camera frame c
is rigidly attached to the hand frame e = ``panda_hand`` by :data:`PANDA_EMC`: 5 cm along the hand's z axis, optical
axis along the hand z, camera x along the hand y (so that at :data:`PANDA_HOME_Q` the camera looks straight down,
image x towards -y_w and image up towards +x_w, i.e. away from the robot).

One step of :meth:`PandaRobot.apply_camera_twist`:

1. ``J = cVe eJe`` (6 x 7) at the current joints: in kinematic mode from the double-precision kinematics of
   :mod:`vsenvs.sim.panda_kinematics`, in dynamic mode from ``p.calculateJacobian`` mapped to the camera frame.
2. Damped least squares ``dq = sum_i s_i / (s_i^2 + lambda^2) v_i u_i^T (u dt) = J^T (J J^T + lambda^2 I)^-1 u dt``,
   with ``lambda^2 = damping^2 (1 - m / m0)^2`` when the manipulability ``m = sqrt(det(J J^T))`` is below
   ``m0 = manipulability_threshold`` and 0 otherwise (Nakamura & Hanafusa 1986): no damping in the workspace,
   growing damping near singularities. It is solved by a Cholesky factor of ``J J^T + lambda^2 I`` (which also
   gives m), or, for a rank-deficient J without damping, by a Jacobi SVD dropping singular values below 1e-9.
3. Joint position limits by clamping: a joint whose step would leave its range is clamped at the limit (it moves
   only up to it) and the remaining twist is re-solved on the other joints (repeated until no joint leaves its
   range). A joint sitting at a limit and pushed further therefore stays there while the redundant arm carries
   the command on; when fewer than six useful joints remain, the damped solution is the best achievable twist.
4. Velocity limits by one uniform scale ``min(1, min_i 0.95 vmax_i dt / |dq_i|)`` of the whole step, which keeps
   its direction (never per-joint clipping) and keeps every joint inside its range (the range is convex). The 5 %
   margin leaves room for the corrector below; if a corrected step still exceeds a limit, the whole step
   ``q1 - q0`` is scaled back uniformly (then the command is reported as limited).
5. Kinematic mode (default): ``q + dq`` is corrected so that the camera pose reaches exactly
   ``wMc0 exp(J dq)`` (the constant-twist motion of the planned twist ``J dq / dt``) by chord-Newton steps
   ``dq_c = DLS(J) log(wMc(q)^-1 wMc_target)`` with the same Jacobian, damping and clamped joints, each followed
   by a clip to the joint range. Measured worst relative twist error over random twists with |v| = 0.2 m/s,
   |w| = 0.5 rad/s, dt = 0.05 s from home: 2.4e-2 with Euler alone, 8.9e-4 after one correction, 5.1e-5 after
   two (the default ``corrector_iterations``), 4.4e-6 after three. No PyBullet call is made: the whole step
   (plan, corrections, forward kinematics, Jacobian) is one compiled kernel
   (:func:`vsenvs.sim.resolved_rate.kinematic_step`, about 4 us of computing on 2 cores, 5-6 us called from
   Python, where it updates the arm's state in place; PyBullet's copy of the arm is only put in place before an
   external render).
   Dynamic mode: velocity motors (``VELOCITY_CONTROL``, the URDF effort limits as maximal forces), gravity on,
   ``ceil(240 dt)`` equal physics sub-steps of at most 1/240 s per call; before each sub-step the motor targets
   are recomputed from a fresh Jacobian so that the camera follows the constant-twist path of the planned twist
   (resolved-rate control at the physics rate; a single velocity held over dt would repeat Euler's error).
   Measured tracking error 0.1-0.3 % at dt = 0.05 s, about 1.5 ms per call (12 physics sub-steps).

``TwistResult.applied`` is always measured: ``log_se3(wMc0^-1 wMc1) / dt``.

**Free camera**: the pose is integrated exactly as ``wMc exp(u dt)``; ``applied`` equals the command, ratio 1.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from vsenvs._checks import as_array, check_choice, check_int, check_positive
from vsenvs.geometry import check_pose, homogeneous, inverse, log_se3, rotation_about
from vsenvs.registry import CONTROL_MODES, ROBOTS
from vsenvs.se3_kernels import integrate_in_turn, integrate_twists, rigid_between, se3_exp, se3_log
from vsenvs.sim import resolved_rate as rr
from vsenvs.sim.panda_kinematics import PandaKinematics
from vsenvs.sim.simulation import Simulation

__all__ = [
    "TwistResult",
    "PandaRobot",
    "FreeCamera",
    "make_robot",
    "ROBOTS",
    "CONTROL_MODES",
    "PANDA_HOME_Q",
    "PANDA_JOINT_LOWER",
    "PANDA_JOINT_UPPER",
    "PANDA_VELOCITY_LIMITS",
    "PANDA_EMC",
    "DEFAULT_CAMERA_POSE",
]


#: Home joint configuration (rad): Franka's "ready" pose; the hand points straight down above (0.31, 0, 0.59) m.
PANDA_HOME_Q = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
#: Joint position limits (rad), Franka datasheet (the URDF's safety limits; the URDF ``<limit>`` is wider).
PANDA_JOINT_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
PANDA_JOINT_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: Joint velocity limits (rad/s), Franka datasheet (equal to the URDF's).
PANDA_VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
#: Camera mount eMc on ``panda_hand``: 5 cm along the hand z, rotated +90 deg about z (camera x = hand y).
PANDA_EMC = homogeneous(rotation_about("z", math.pi / 2), np.array([0.0, 0.0, 0.05]))
#: Camera pose wMc of the Panda at :data:`PANDA_HOME_Q`, and the free camera's default: 0.54 m above the ground,
#: looking straight down, image up towards +x_w.
DEFAULT_CAMERA_POSE = np.array([
    [0.0, -1.0, 0.0, 0.306890566593],
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 0.540282052303],
    [0.0, 0.0, 0.0, 1.0],
])

_PANDA_URDF = "franka_panda/panda.urdf"
_PANDA_ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
_PANDA_FINGER_JOINTS = (9, 10)
_PANDA_HAND_LINK = 8
_PANDA_FINGER_OPENING = 0.04
_PANDA_EFFORT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
_VELOCITY_MARGIN = 0.95
_NO_SCALING = np.zeros(0)


class TwistResult(NamedTuple):
    """What one :meth:`apply_camera_twist` call realised.

    Attributes:
        applied: (6,) the camera twist actually realised over dt (camera frame at the start of the step, (v, w)),
            measured from the poses as ``log_se3(inverse(wMc0) @ wMc1) / dt``.
        ratio: in [0, 1], how much of the command was achieved: ``clip(applied . u / (u . u), 0, 1)``
            (1 for a zero command). The dot product mixes m/s and rad/s, which is fine for ratios near 1.
        limited: True when joint limits, velocity limits or singularity damping cut the command (the planned
            twist differs from the command).
    """

    applied: np.ndarray
    ratio: float
    limited: bool


def _ratio(applied: np.ndarray, u: np.ndarray) -> float:
    uu = float(u @ u)
    if uu == 0.0:
        return 1.0
    return min(1.0, max(0.0, float(applied @ u) / uu))


def _check_twist(u: object, dt: object) -> tuple[np.ndarray, float]:
    return as_array("u", u, (6,)), check_positive("dt", dt)


def _apply_in_turn(robot: FreeCamera | PandaRobot, us: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``_apply_sequence`` by one ``_apply`` call per twist."""
    n = us.shape[0]
    applied, poses = np.empty((n, 6)), np.empty((n + 1, 4, 4))
    poses[0] = robot._wMc
    for j in range(n):
        applied[j] = robot._apply(us[j], dt)[0]
        poses[j + 1] = robot._wMc
    return applied, poses


class FreeCamera:
    """A free-flying camera with no arm and no limits, integrated with the SE(3) exponential map.

    Args:
        sim: unused (accepted for a uniform :func:`make_robot` signature); may be None.
        wMc: (4, 4) initial and default reset pose; default :data:`DEFAULT_CAMERA_POSE`.

    ``camera_jacobian()`` is the (6, 6) identity: the "joint velocities" are the twist itself; ``eMc`` is the
    identity (the camera is the end effector).
    """

    n_joints = 6
    control_mode = "kinematic"

    def __init__(self, sim: Simulation | None = None, wMc: np.ndarray | None = None) -> None:
        self._default = DEFAULT_CAMERA_POSE.copy() if wMc is None else check_pose("wMc", wMc).copy()
        self._wMc = self._default.copy()
        self._qdot = np.zeros(6)

    @property
    def eMc(self) -> np.ndarray:
        """(4, 4) identity."""
        return np.eye(4)

    @property
    def joint_velocities(self) -> np.ndarray:
        """(6,) the last applied twist."""
        return self._qdot.copy()

    def reset(self, q: np.ndarray | None = None, wMc: np.ndarray | None = None) -> np.ndarray:
        """Put the camera at ``wMc`` (default: the constructor's pose) and return the pose."""
        if q is not None:
            raise ValueError("q is not accepted by the free camera (it has no joints); pass wMc")
        self._wMc = self._default.copy() if wMc is None else check_pose("wMc", wMc).copy()
        self._qdot = np.zeros(6)
        return self._wMc.copy()

    def camera_pose(self) -> np.ndarray:
        """(4, 4) current camera pose wMc."""
        return self._wMc.copy()

    def camera_jacobian(self) -> np.ndarray:
        """(6, 6) identity."""
        return np.eye(6)

    def can_reach(self, wMc: np.ndarray, margin: float = 0.15, iterations: int = 200) -> bool:
        """Always True: the free camera reaches every pose."""
        check_pose("wMc", wMc)
        return True

    def apply_camera_twist(self, u: np.ndarray, dt: float) -> TwistResult:
        """Move with the constant twist ``u`` (camera frame) for ``dt`` s exactly; applied == u, ratio 1."""
        u, dt = _check_twist(u, dt)
        applied, limited = self._apply(u, dt)
        return TwistResult(applied=applied, ratio=1.0, limited=limited)

    def _apply(self, u: np.ndarray, dt: float) -> tuple[np.ndarray, bool]:
        """The core of :meth:`apply_camera_twist` for a checked twist u (6,) float64 and dt > 0:
        ``(applied (6,), limited)``."""
        self._wMc = integrate_twists(self._wMc.reshape(1, 4, 4), u.reshape(1, 6), dt)[0]
        self._qdot = u.copy()
        return u.copy(), False

    def _apply_sequence(self, us: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_apply` of checked twists us (n, 6) float64 in turn: ``(applied (n, 6), poses (n + 1, 4, 4))``,
        the poses at the start and at the end of every step (one compiled call)."""
        poses = integrate_in_turn(self._wMc, np.ascontiguousarray(us), dt)
        self._wMc = poses[-1].copy()
        self._qdot = us[-1].copy()
        return us.copy(), poses


class PandaRobot:
    """Franka Panda with a camera on the hand, driven by camera twists (see the module docstring).

    Args:
        sim: the simulation whose physics client receives the arm.
        control_mode: ``"kinematic"`` (exact joint integration, no physics step) or ``"dynamic"``
            (velocity motors and physics sub-steps).
        eMc: (4, 4) camera pose in the hand frame; default :data:`PANDA_EMC`.
        home_q: (7,) default reset configuration (rad); default :data:`PANDA_HOME_Q`.
        damping: maximal damping factor lambda of the least-squares inverse (reached at a singularity).
        manipulability_threshold: manipulability m0 below which the damping starts (the Panda's camera Jacobian
            has m ~ 0.08 at home, > 0.025 within 0.3 rad of it; fully stretched, m ~ 4e-4).
        velocity_scale: fraction (0, 1] of the datasheet joint velocity limits that a step may use.
        physics_rate_hz: highest physics rate in dynamic mode, Hz.
        corrector_iterations: chord-Newton corrections per step in kinematic mode (0 = first-order Euler).

    A Simulation holds one robot: :meth:`reset` restores the physics snapshot taken right after loading the arm
    (the only way to make dynamic runs bit-reproducible, as PyBullet warm-starts its solver), which would also
    reset any other body. The arm is the physics body named ``"panda"``.
    """

    n_joints = 7

    def __init__(self, sim: Simulation, control_mode: str = "kinematic", eMc: np.ndarray | None = None,
                 home_q: np.ndarray | None = None, damping: float = 0.05, manipulability_threshold: float = 0.01,
                 velocity_scale: float = 1.0, physics_rate_hz: float = 240.0, corrector_iterations: int = 2) -> None:
        if not isinstance(sim, Simulation):
            raise ValueError(f"sim must be a vsenvs.sim.Simulation, got {type(sim).__name__}")
        self.control_mode = str(check_choice("control_mode", control_mode, CONTROL_MODES))
        self._sim = sim
        if "panda" in sim.body_names:
            raise ValueError("this Simulation already holds a Panda; a Simulation holds one robot, create another")
        self._name = name = "panda"
        self._eMc = PANDA_EMC.copy() if eMc is None else check_pose("eMc", eMc).copy()
        self._home = self._check_q(PANDA_HOME_Q if home_q is None else home_q, "home_q")
        self.damping = check_positive("damping", damping)
        self.manipulability_threshold = check_positive("manipulability_threshold", manipulability_threshold)
        vs = check_positive("velocity_scale", velocity_scale)
        if vs > 1.0:
            raise ValueError(f"velocity_scale must be in (0, 1], got {velocity_scale!r}")
        self.physics_rate_hz = check_positive("physics_rate_hz", physics_rate_hz)
        self.corrector_iterations = check_int("corrector_iterations", corrector_iterations, minimum=0, maximum=10)
        self.lower = PANDA_JOINT_LOWER.copy()
        self.upper = PANDA_JOINT_UPPER.copy()
        self.velocity_limits = vs * PANDA_VELOCITY_LIMITS
        sim.load_urdf(name, _PANDA_URDF, fixed_base=True)
        self._joints = list(_PANDA_ARM_JOINTS)
        sim.set_joint_positions(name, _PANDA_FINGER_JOINTS, [_PANDA_FINGER_OPENING] * 2)
        # Jacobian point: the camera origin in the hand's URDF link frame. (PyBullet's documentation says "around
        # the centre of mass", but calculateJacobian takes the point in link-frame coordinates: with the hand's
        # centre of mass 4 cm along z, only this reading matches finite differences of the camera position.)
        self._cam_in_link = self._eMc[:3, 3].tolist()
        self._kinematics = PandaKinematics(self._eMc)
        self._visuals_stale = False
        sim.add_pre_render_hook(self.sync_visuals)
        self._snapshot = sim.save_state()
        self._q = self._home.copy()
        self._qdot = np.zeros(7)
        self.reset()

    # ------------------------------------------------------------------ state
    def _check_q(self, q: object, name: str = "q") -> np.ndarray:
        q = as_array(name, q, (7,))
        bad = (q < PANDA_JOINT_LOWER - 1e-12) | (q > PANDA_JOINT_UPPER + 1e-12)
        if np.any(bad):
            j = int(np.argmax(bad))
            raise ValueError(f"{name}[{j}] = {q[j]} is outside the joint range "
                             f"[{PANDA_JOINT_LOWER[j]}, {PANDA_JOINT_UPPER[j]}] rad")
        return np.clip(q, PANDA_JOINT_LOWER, PANDA_JOINT_UPPER)

    @property
    def eMc(self) -> np.ndarray:
        """(4, 4) fixed camera pose in the hand frame ``panda_hand``."""
        return self._eMc.copy()

    @property
    def joint_positions(self) -> np.ndarray:
        """(7,) current arm joint positions, rad."""
        return self._q.copy()

    @property
    def joint_velocities(self) -> np.ndarray:
        """(7,) mean joint velocity over the last step, ``(q1 - q0) / dt`` (rad/s)."""
        return self._qdot.copy()

    @property
    def manipulability(self) -> float:
        """``sqrt(det(J J^T))`` of the camera Jacobian at the current joints."""
        return float(np.prod(np.linalg.svd(self._J, compute_uv=False)))

    def _set_joints(self, q: np.ndarray) -> np.ndarray:
        """Set the arm exactly at q and return the camera pose (forward kinematics).

        Kinematic mode computes it in numpy (:class:`~vsenvs.sim.panda_kinematics.PandaKinematics`, double
        precision) and leaves PyBullet's copy of the arm to :meth:`sync_visuals`, which runs before an external
        render; dynamic mode sets the joints in PyBullet and reads the link pose back.
        """
        if self.control_mode == "kinematic":
            self._visuals_stale = True
            return self._kinematics.camera_pose(q)
        self._sim.set_joint_positions(self._name, self._joints, q)
        return self._sim.link_pose(self._name, _PANDA_HAND_LINK) @ self._eMc

    def sync_visuals(self) -> None:
        """Put PyBullet's arm at the current joints (kinematic mode integrates them in numpy)."""
        if self._visuals_stale:
            self._sim.set_joint_positions(self._name, self._joints, self._q)
            self._visuals_stale = False

    def _jacobian(self, q: np.ndarray, wMc: np.ndarray) -> np.ndarray:
        """Camera Jacobian ``cVe eJe`` (6, 7) at q: the camera twist (v, w) in the camera frame per unit qdot."""
        if self.control_mode == "kinematic":
            return self._kinematics.camera_pose_and_jacobian(q)[1]
        q_all = list(q) + [_PANDA_FINGER_OPENING] * len(_PANDA_FINGER_JOINTS)
        wJ = self._sim.jacobian(self._name, _PANDA_HAND_LINK, self._cam_in_link, q_all)[:, :7]
        cRw = wMc[:3, :3].T
        return np.vstack([cRw @ wJ[:3], cRw @ wJ[3:]])

    def _read_state(self) -> None:
        if self.control_mode == "kinematic":
            self._wMc, self._J = self._kinematics.camera_pose_and_jacobian(self._q)
            return
        self._q, _ = self._sim.joint_states(self._name, self._joints)
        self._wMc = self._sim.link_pose(self._name, _PANDA_HAND_LINK) @ self._eMc
        self._J = self._jacobian(self._q, self._wMc)

    def reset(self, q: np.ndarray | None = None, wMc: np.ndarray | None = None) -> np.ndarray:
        """Restore the snapshot taken after loading, then set the joints; returns the camera pose wMc.

        Args:
            q: (7,) joint positions (rad) inside the joint range; default ``home_q``.
            wMc: (4, 4) camera pose to reach instead of q, by damped Newton iterations from ``home_q``
                (ValueError if it is not reached to 1e-6 m / 1e-6 rad). Give q or wMc, not both.
        """
        if q is not None and wMc is not None:
            raise ValueError("give q or wMc to reset, not both")
        self._sim.restore_state(self._snapshot)
        if wMc is not None:
            target = check_pose("wMc", wMc)
            q_goal = self._inverse_kinematics(target)
        else:
            q_goal = self._home if q is None else self._check_q(q)
        self._q = q_goal.copy()
        self._sim.set_joint_positions(self._name, self._joints, self._q)
        self._visuals_stale = False
        if self.control_mode == "dynamic":
            self._sim.set_joint_velocity_motors(self._name, self._joints, np.zeros(7), _PANDA_EFFORT)
        self._qdot = np.zeros(7)
        self._read_state()
        return self._wMc.copy()

    def camera_pose(self) -> np.ndarray:
        """(4, 4) current camera pose wMc."""
        return self._wMc.copy()

    def camera_jacobian(self) -> np.ndarray:
        """(6, 7) ``cVe eJe`` at the current joints: camera twist (camera frame, (v, w)) = J qdot."""
        return self._J.copy()

    # ------------------------------------------------------------------ motion
    def _plan(self, q0: np.ndarray, J: np.ndarray, r: np.ndarray, vmax_step: np.ndarray | None) -> np.ndarray:
        """Joint step dq (7,) for the camera displacement r (6,) with damping, clamping and uniform scaling."""
        return rr.plan(q0, J, r, _NO_SCALING if vmax_step is None else vmax_step, self.lower, self.upper,
                       self.damping, self.manipulability_threshold)[0]

    def apply_camera_twist(self, u: np.ndarray, dt: float) -> TwistResult:
        """Move the camera with twist ``u`` (6,) (camera frame, (v, w), m/s and rad/s) for ``dt`` seconds."""
        u, dt = _check_twist(u, dt)
        applied, limited = self._apply(u, dt)
        return TwistResult(applied=applied, ratio=_ratio(applied, u), limited=limited)

    def _apply(self, u: np.ndarray, dt: float) -> tuple[np.ndarray, bool]:
        """The core of :meth:`apply_camera_twist` for a checked twist u (6,) float64 and dt > 0:
        ``(applied (6,), limited)``. In kinematic mode one compiled call updates the joints, the pose, the
        Jacobian and the joint velocities in place."""
        if self.control_mode == "kinematic":
            kin = self._kinematics
            applied, cut = rr.kinematic_step_into(
                kin.origins, kin.tail, self._q, self._wMc, self._J, self._qdot, u, dt, self.velocity_limits,
                _VELOCITY_MARGIN, self.lower, self.upper, self.damping, self.manipulability_threshold,
                self.corrector_iterations)
            self._visuals_stale = True
            return applied, cut
        q0, M0 = self._q, self._wMc
        dq = self._plan(q0, self._J, u * dt, _VELOCITY_MARGIN * self.velocity_limits * dt)
        u_plan = self._J @ dq / dt
        cut = bool(np.linalg.norm(u_plan - u) > 1e-9 * max(1.0, float(np.linalg.norm(u))))
        self._dynamic_step(q0, M0, u_plan, dt)
        self._read_state()
        self._qdot = (self._q - q0) / dt
        return se3_log(rigid_between(M0, self._wMc)) / dt, cut

    def _apply_sequence(self, us: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_apply` of checked twists us (n, 6) float64 in turn: ``(applied (n, 6), poses (n + 1, 4, 4))``,
        the poses at the start and at the end of every step; in kinematic mode one compiled call for all n."""
        if self.control_mode != "kinematic":
            return _apply_in_turn(self, us, dt)
        kin = self._kinematics
        self._visuals_stale = True
        return rr.kinematic_steps_into(kin.origins, kin.tail, self._q, self._wMc, self._J, self._qdot,
                                       np.ascontiguousarray(us), dt, self.velocity_limits, _VELOCITY_MARGIN,
                                       self.lower, self.upper, self.damping, self.manipulability_threshold,
                                       self.corrector_iterations)

    def _dynamic_step(self, q0: np.ndarray, M0: np.ndarray, u_plan: np.ndarray, dt: float) -> None:
        """Resolved-rate control at the physics rate: before each sub-step, the velocity motors receive the joint
        velocities that bring the camera onto the constant-twist path ``M0 exp(u_plan t)`` at the sub-step's end
        (fresh Jacobian, same damping, clamping and velocity limits as the plan)."""
        n = max(1, math.ceil(dt * self.physics_rate_hz - 1e-9))
        h = dt / n
        self._sim.set_timestep(h)
        q, M, J = q0, M0, self._J
        for k in range(1, n + 1):
            r = se3_log(rigid_between(M, M0 @ se3_exp(u_plan * (k * h))))
            dq = self._plan(q, J, r, _VELOCITY_MARGIN * self.velocity_limits * h)
            self._sim.set_joint_velocity_motors(self._name, self._joints, dq / h, _PANDA_EFFORT)
            self._sim.step(1)
            if k < n:
                q, _ = self._sim.joint_states(self._name, self._joints)
                M = self._sim.link_pose(self._name, _PANDA_HAND_LINK) @ self._eMc
                J = self._jacobian(q, M)

    def can_reach(self, wMc: np.ndarray, margin: float = 0.15, iterations: int = 200) -> bool:
        """Whether the camera pose ``wMc`` is reachable with every joint at least ``margin`` rad inside its range.

        Damped Newton iterations from the current joints on the numpy kinematics (no change to the arm's state);
        environments use it to draw only goals the arm can reach from where it starts.
        """
        target = np.ascontiguousarray(check_pose("wMc", wMc))
        margin = float(margin)
        kin = self._kinematics
        return bool(rr.reaches(kin.origins, kin.tail, self._q, target, self.lower, self.upper, margin, self.damping,
                               self.manipulability_threshold, int(iterations)))

    def _inverse_kinematics(self, target: np.ndarray, iterations: int = 300) -> np.ndarray:
        """Joint positions whose camera pose is ``target``, by damped Newton steps from home within the limits."""
        q = self._home.copy()
        for _ in range(iterations):
            M = self._set_joints(q)
            e = log_se3(inverse(M) @ target)
            if np.linalg.norm(e[:3]) < 1e-7 and np.linalg.norm(e[3:]) < 1e-7:
                return q  # PyBullet's link poses are single precision: 1e-7 is as close as it gets
            norm = float(np.linalg.norm(e))
            if norm > 0.2:
                e = e * (0.2 / norm)
            J = self._jacobian(q, M)
            dq = self._plan(q, J, e, None)
            q = np.clip(q + dq, self.lower, self.upper)
        M = self._set_joints(q)
        e = log_se3(inverse(M) @ target)
        if np.linalg.norm(e[:3]) < 1e-6 and np.linalg.norm(e[3:]) < 1e-6:
            return q
        raise ValueError(f"wMc is not reachable by the Panda within its joint limits (residual twist {e.tolist()})")


def make_robot(robot: str, sim: Simulation | None, control_mode: str = "kinematic",
               **kwargs: object) -> PandaRobot | FreeCamera:
    """Build a camera carrier.

    Args:
        robot: ``"panda"`` (:class:`PandaRobot`, loaded into ``sim``) or ``"free"`` (:class:`FreeCamera`).
        sim: the simulation (required for the Panda; unused by the free camera).
        control_mode: ``"kinematic"`` or ``"dynamic"`` (Panda only; the free camera is kinematic).
        **kwargs: passed to the constructor.
    """
    check_choice("robot", robot, ROBOTS)
    check_choice("control_mode", control_mode, CONTROL_MODES)
    if robot == "free":
        if control_mode != "kinematic":
            raise ValueError(f"control_mode must be 'kinematic' for the free camera, got {control_mode!r}")
        return FreeCamera(sim, **kwargs)  # type: ignore[arg-type]
    if sim is None:
        raise ValueError("sim must be a Simulation for robot='panda', got None")
    return PandaRobot(sim, control_mode=control_mode, **kwargs)  # type: ignore[arg-type]
