"""Simulation layer: the only package of vsenvs that imports pybullet.

* :class:`Simulation`: one physics client (robot) and one render-only client (targets), bodies by name, targets
  (points, sphere, cylinder, planar plate with polygon and discs, textured plane, textured box), eye-in-hand
  rendering (RGB, or luminance and depth under flat lighting) by TinyRenderer or by the compiled ray caster of
  :mod:`vsenvs.sim.raycast` (``renderer=``, :data:`RENDERERS`; :func:`render_batch` for many simulations in one
  call), and external rendering.
* :mod:`vsenvs.sim.textures`: procedural textures and the textured-target records with their analytic images.
* :func:`make_robot`: :class:`PandaRobot` (Franka Panda, camera on the hand, twist -> joint velocities by damped
  least squares within joint and velocity limits) or :class:`FreeCamera` (exact SE(3) integration).
* :class:`DiffDriveRobot`: a differential-drive base (the Husky) carrying the camera, exact unicycle integration,
  wheel-speed limits, optional wheel slip so that dead reckoning drifts.
* :class:`Imu` and :func:`body_motion`: an IMU rigidly attached to the camera rig.
"""

from vsenvs.sim.diffdrive import (
    CAMERA_FORWARD,
    CAMERA_HEIGHT,
    CAMERA_TILT,
    DEFAULT_WHEEL_SPEED_LIMIT,
    DIFFDRIVE_EJE,
    DIFFDRIVE_EMC,
    HUSKY_HALF_AXLE,
    HUSKY_WHEEL_RADIUS,
    BaseStep,
    DiffDriveRobot,
    unicycle_step,
    velocity_from_wheel_speeds,
    wheel_speeds_from_velocity,
)
from vsenvs.sim.imu import DEFAULT_BPC, DEFAULT_BRC, GRAVITY, Imu, ImuReading, body_motion
from vsenvs.sim.robots import (
    CONTROL_MODES,
    DEFAULT_CAMERA_POSE,
    PANDA_EMC,
    PANDA_HOME_Q,
    PANDA_JOINT_LOWER,
    PANDA_JOINT_UPPER,
    PANDA_VELOCITY_LIMITS,
    ROBOTS,
    FreeCamera,
    PandaRobot,
    TwistResult,
    make_robot,
)
from vsenvs.sim.simulation import (
    LUMA_WEIGHTS,
    RENDERERS,
    BatchRenderer,
    Simulation,
    look_at,
    matrix_to_quaternion,
    open_clients,
    quaternion_to_matrix,
    render_batch,
)
from vsenvs.sim.targets import CylinderTarget, PlaneTarget, PointsTarget, SphereTarget, Target
from vsenvs.sim.textures import TexturedBoxTarget, TexturedPlaneTarget, TexturedRect, procedural_texture

__all__ = [
    "Simulation",
    "look_at",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "open_clients",
    "PandaRobot",
    "FreeCamera",
    "make_robot",
    "TwistResult",
    "ROBOTS",
    "CONTROL_MODES",
    "PANDA_HOME_Q",
    "PANDA_JOINT_LOWER",
    "PANDA_JOINT_UPPER",
    "PANDA_VELOCITY_LIMITS",
    "PANDA_EMC",
    "DEFAULT_CAMERA_POSE",
    "DiffDriveRobot",
    "BaseStep",
    "unicycle_step",
    "wheel_speeds_from_velocity",
    "velocity_from_wheel_speeds",
    "HUSKY_WHEEL_RADIUS",
    "HUSKY_HALF_AXLE",
    "DEFAULT_WHEEL_SPEED_LIMIT",
    "CAMERA_HEIGHT",
    "CAMERA_FORWARD",
    "CAMERA_TILT",
    "DIFFDRIVE_EMC",
    "DIFFDRIVE_EJE",
    "Imu",
    "ImuReading",
    "body_motion",
    "GRAVITY",
    "DEFAULT_BRC",
    "DEFAULT_BPC",
    "PointsTarget",
    "SphereTarget",
    "CylinderTarget",
    "PlaneTarget",
    "Target",
    "TexturedPlaneTarget",
    "TexturedBoxTarget",
    "TexturedRect",
    "procedural_texture",
    "LUMA_WEIGHTS",
    "RENDERERS",
    "render_batch",
    "BatchRenderer",
]
