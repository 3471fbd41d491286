"""The PyBullet gateway: the only module of vsenvs that talks to the simulator.

A :class:`Simulation` owns two DIRECT clients:

* the **physics client** holds the robot (and a visual-only ground for the external view); robots drive it
  through the short gateway methods below (joint states, link poses, Jacobians, motors, stepping);
* the **render client** holds the targets only. The eye-in-hand camera image (:meth:`Simulation.render`) is
  rasterised there by TinyRenderer, so the arm's meshes never appear in it and never cost render time.

Every call passes ``physicsClientId``, so several simulations in one process do not interfere. Bodies and targets
are addressed by name. Targets are rebuilt at each episode: :meth:`Simulation.clear_targets` resets the render
client entirely, which also frees the visual shapes (removing bodies one by one would keep their shapes).

Rendering cost (TinyRenderer follows the triangles in the scene, hence the separate render client): see
:meth:`Simulation.render`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence

import cv2
import numpy as np
import pybullet as p
import pybullet_data

from vsenvs._checks import as_array, check_choice, check_nonnegative, check_positive
from vsenvs.camera import PinholeCamera, _gl_view
from vsenvs.geometry import check_pose
from vsenvs.sim.meshes import cylinder_mesh, cylinder_segments, sphere_mesh
from vsenvs.sim.raycast import PackedScene, concat_scenes, luminance, pack_scene, render_scenes
from vsenvs.sim.targets import (
    CylinderTarget,
    PlaneTarget,
    PointsTarget,
    SphereTarget,
    Target,
    triangulate_polygon,
)
from vsenvs.sim.textures import (
    DEFAULT_TEXEL,
    TexturedBoxTarget,
    TexturedPlaneTarget,
    TexturedRect,
    box_faces,
    procedural_texture,
)

__all__ = ["Simulation", "look_at", "quaternion_to_matrix", "matrix_to_quaternion", "open_clients",
           "LUMA_WEIGHTS", "RENDERERS", "render_batch", "BatchRenderer"]

RENDERERS = ("pybullet", "raycast")
"""The eye-in-hand renderers of :class:`Simulation`: ``"pybullet"`` (TinyRenderer, the reference) and ``"raycast"``
(:mod:`vsenvs.sim.raycast`, the analytic surfaces ray-cast exactly, compiled and batched).

The ray caster agrees with TinyRenderer (tests/sim/test_raycast.py): flat colours equal, silhouettes within the
facets of TinyRenderer's meshes, textured surfaces equal at every pixel but texel-boundary ties, depth on planar
surfaces within 1e-4 m. It draws the true surfaces where TinyRenderer draws meshes (its point markers and posts
are PyBullet's coarse hulls, its spheres and cylinders the fine meshes of :mod:`vsenvs.sim.meshes`)."""

#: PyBullet's number of client slots per process (``MAX_PHYSICS_CLIENTS`` of its C API).
_MAX_CLIENTS = 1024


@functools.cache
def _unit_mesh_arrays(kind: str, segments: int = 0) -> dict[str, list]:
    """The ``createVisualShape`` lists of the unit sphere mesh (``sphere_mesh(1)``) or of the unit cylinder mesh of
    ``segments`` rings (``cylinder_mesh(1, 2, segments=segments)``), built once per process.

    A sphere of radius R is this sphere scaled by (R, R, R), a cylinder of radius R and length L this cylinder of
    the same rings scaled by (R, R, L/2): the same vertices and normals (the images are identical to the pixel).
    PyBullet keeps a reference to every number of the lists it is given (about 1 MB per sphere), so a new list per
    target leaked memory at every episode of a changing radius; these lists are given again and again instead.
    """
    mesh = sphere_mesh(1.0) if kind == "sphere" else cylinder_mesh(1.0, 2.0, segments=segments)
    return mesh.pybullet_arrays()


def open_clients() -> int:
    """Number of PyBullet clients connected in this process (every :class:`Simulation` holds two once used, none
    after :meth:`Simulation.close`): the leak counter of long runs (``vsenvs soak``)."""
    return sum(p.getConnectionInfo(physicsClientId=i)["isConnected"] for i in range(_MAX_CLIENTS))

DEFAULT_RENDER_NEAR = 0.01
DEFAULT_RENDER_FAR = 10.0
GROUND_TOP_Z = -0.005
_EXTERNAL_EYE = (1.25, 0.95, 0.85)
_MAX_VISUAL_SHAPES = 64  # clear_targets resets the render client beyond this many shapes
_EXTERNAL_TARGET = (0.3, 0.0, 0.25)
LUMA_WEIGHTS = (0.299, 0.587, 0.114)
"""ITU-R BT.601 weights of R, G, B in the luminance of :meth:`Simulation.render_luminance` (grey textures have
R = G = B, so their luminance is exactly the texture's grey level)."""


def quaternion_to_matrix(quat: Sequence[float]) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion given as (x, y, z, w) (PyBullet's order)."""
    x, y, z, w = (float(c) for c in quat)
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0.0 else 0.0
    return np.array([
        [1.0 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1.0 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1.0 - s * (x * x + y * y)],
    ])


def matrix_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) (PyBullet's order) of a (3, 3) rotation matrix, with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (((R[2, 1] - R[1, 2]) / s), ((R[0, 2] - R[2, 0]) / s), ((R[1, 0] - R[0, 1]) / s), 0.25 * s)
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    qa = np.array(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    if qa[3] < 0.0:
        qa = -qa
    return (float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3]))


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera pose wMc at ``eye`` looking at ``target`` (camera frame: z forward, x right, y down).

    Args:
        eye: (3,) camera position in the world, m.
        target: (3,) point the optical axis passes through, m.
        up: (3,) world direction that appears upwards in the image (must not be parallel to the optical axis).

    Returns:
        (4, 4) pose of the camera in the world frame.
    """
    e = as_array("eye", eye, (3,))
    t = as_array("target", target, (3,))
    u = as_array("up", up, (3,))
    f = t - e
    if np.linalg.norm(f) < 1e-9:
        raise ValueError("target must differ from eye")
    z = f / np.linalg.norm(f)
    x = np.cross(z, u)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"up must not be parallel to the viewing direction, got up={u.tolist()}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, e
    return M


@contextlib.contextmanager
def _silenced_stdout() -> Iterator[None]:
    """The process's standard output (file descriptor 1, where PyBullet's C++ code prints) sent to the null device."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _pose_parts(wMo: np.ndarray) -> tuple[list[float], tuple[float, float, float, float]]:
    return wMo[:3, 3].tolist(), matrix_to_quaternion(wMo[:3, :3])


class Simulation:
    """Two PyBullet DIRECT clients (physics + target rendering) behind one small API.

    Args:
        timestep: physics time step in seconds used by :meth:`step` (robots in dynamic mode may change it).
        gravity: (3,) gravity in the world frame, m/s^2.
        render_near, render_far: clipping planes (m) of the eye-in-hand render; depth beyond ``render_far``
            (background) reads ``render_far``.
        ambient, diffuse: lighting of the eye-in-hand render. The default (1, 0) is flat: every target pixel has
            exactly its RGBA colour, which makes colour thresholds exact and renders bit-reproducible. With
            ``diffuse > 0`` the light comes from the camera (a headlight), shading curved surfaces.
        ground: add a visual-only grey ground (top face at z = -5 mm) to the physics client, seen only by
            :meth:`render_external`.
        renderer: the eye-in-hand renderer of :meth:`render` and :meth:`render_luminance`, one of
            :data:`RENDERERS`: ``"pybullet"`` (TinyRenderer) or ``"raycast"`` (compiled ray casting of the target
            records, flat lighting only; the targets then never become PyBullet bodies unless
            :meth:`render_external` is called).

    The object is a context manager; :meth:`close` is idempotent and also runs on garbage collection.
    """

    def __init__(self, timestep: float = 1.0 / 240.0, gravity: Sequence[float] = (0.0, 0.0, -9.81),
                 render_near: float = DEFAULT_RENDER_NEAR, render_far: float = DEFAULT_RENDER_FAR,
                 ambient: float = 1.0, diffuse: float = 0.0, ground: bool = True, renderer: str = "pybullet") -> None:
        self._closed = True
        self.renderer = check_choice("renderer", renderer, RENDERERS)
        timestep = check_positive("timestep", timestep)
        g = as_array("gravity", gravity, (3,))
        self.render_near = check_positive("render_near", render_near)
        self.render_far = check_positive("render_far", render_far)
        if self.render_far <= self.render_near:
            raise ValueError(f"render_far must be greater than render_near ({render_near}), got {render_far}")
        self.ambient = check_nonnegative("ambient", ambient)
        self.diffuse = check_nonnegative("diffuse", diffuse)
        if self.ambient + self.diffuse <= 0.0:
            raise ValueError("ambient + diffuse must be > 0, or every target renders black")
        if self.renderer == "raycast" and (self.ambient != 1.0 or self.diffuse != 0.0):
            raise ValueError(f"renderer='raycast' draws flat lighting only (ambient=1, diffuse=0), got ambient="
                             f"{self.ambient:g}, diffuse={self.diffuse:g}; use renderer='pybullet' for shading")
        self._packed: PackedScene | None = None
        self._gravity = g
        self._ground = bool(ground)
        self._physics_id: int | None = None
        self._render_id: int | None = None
        self._closed = False
        self._bodies: dict[str, int] = {}
        self._targets: dict[str, Target] = {}
        self._target_bodies: dict[str, list[int]] = {}
        self._shape_cache: dict[tuple, int] = {}
        self._texture_cache: dict[str, int] = {}  # texture digest -> PyBullet texture id (render client)
        self._body_shape: dict[int, int] = {}  # target body -> its visual shape
        self._idle: dict[int, list[int]] = {}  # visual shape -> bodies of cleared targets, kept for reuse
        self._snapshots: dict[int, int] = {}
        self._projection_cache: dict[PinholeCamera, list[float]] = {}
        self._pre_render_hooks: list[Callable[[], None]] = []
        self._pending: dict[str, Callable[[], list[int]]] = {}
        self._render_used = False
        self._timestep = timestep

    def _connect(self) -> None:
        """Connect both DIRECT clients (on first use: an environment that never renders nor loads an arm, such as
        the free camera with projected features, never pays for them)."""
        self._check_open()
        physics = p.connect(p.DIRECT)
        try:
            render = p.connect(p.DIRECT)
        except p.error:
            p.disconnect(physicsClientId=physics)
            raise
        self._physics_id, self._render_id = physics, render
        g = self._gravity
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=physics)
        p.setGravity(float(g[0]), float(g[1]), float(g[2]), physicsClientId=physics)
        p.setTimeStep(self._timestep, physicsClientId=physics)
        if self._ground:
            with self._loading(physics):
                vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[1.5, 1.5, 0.005], rgbaColor=[0.8, 0.8, 0.78, 1.0],
                                         physicsClientId=self._physics)
                self._bodies["ground"] = p.createMultiBody(0.0, -1, vs, basePosition=[0.0, 0.0, GROUND_TOP_Z - 0.005],
                                                           physicsClientId=self._physics)

    def add_pre_render_hook(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` before every :meth:`render_external` (a robot that integrates its joints outside
        PyBullet puts PyBullet's copy of the arm in place there)."""
        self._pre_render_hooks.append(hook)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect both clients. Safe to call more than once."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        for cid in (self._physics_id, self._render_id):
            if cid is not None:
                with contextlib.suppress(Exception):
                    p.disconnect(physicsClientId=cid)
        self._physics_id = self._render_id = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    @property
    def _physics(self) -> int:
        if self._physics_id is None:
            self._connect()
        return self._physics_id  # type: ignore[return-value]

    @property
    def _render(self) -> int:
        if self._render_id is None:
            self._connect()
        return self._render_id  # type: ignore[return-value]

    @property
    def connected(self) -> bool:
        """True once the PyBullet clients exist (they are connected on first use) and until :meth:`close`."""
        return self._physics_id is not None

    @property
    def physics_client(self) -> int:
        """PyBullet client id of the physics client (robot)."""
        self._check_open()
        return self._physics

    @property
    def render_client(self) -> int:
        """PyBullet client id of the render-only client (targets)."""
        self._check_open()
        return self._render

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this Simulation is closed; create a new one")

    @contextlib.contextmanager
    def _loading(self, client: int) -> Iterator[None]:
        """Scene building with the visualiser's rendering switched off (PyBullet's recommended loading mode)."""
        p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=client)
        try:
            yield
        finally:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=client)

    # ------------------------------------------------------------------ physics bodies
    def load_urdf(self, name: str, file_name: str, base_position: Sequence[float] = (0.0, 0.0, 0.0),
                  base_orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0), fixed_base: bool = True,
                  quiet: bool = False) -> int:
        """Load a URDF (path relative to ``pybullet_data`` or absolute) into the physics client under ``name``.

        Args:
            name: key of the body; must be new.
            file_name: URDF file.
            base_position: (3,) base position, m.
            base_orientation: (4,) base quaternion (x, y, z, w).
            fixed_base: fix the base to the world.
            quiet: silence what PyBullet's URDF importer prints on the standard output (warnings about links
                without inertial data, for a visual-only model).

        Returns:
            The PyBullet body id.
        """
        self._check_open()
        client = self._physics  # connects (and builds the ground) on first use
        if not isinstance(name, str) or not name or name in self._bodies:
            raise ValueError(f"name must be a new non-empty body name, got {name!r} (existing: {sorted(self._bodies)})")
        pos = as_array("base_position", base_position, (3,))
        quat = as_array("base_orientation", base_orientation, (4,))
        with self._loading(client), (_silenced_stdout() if quiet else contextlib.nullcontext()):
            body = p.loadURDF(file_name, basePosition=pos.tolist(), baseOrientation=quat.tolist(),
                              useFixedBase=bool(fixed_base), physicsClientId=client)
        self._bodies[name] = body
        return body

    @property
    def body_names(self) -> tuple[str, ...]:
        """Names of the bodies of the physics client, in loading order (connects the clients if needed)."""
        self._physics  # noqa: B018  (the ground is built on connection)
        return tuple(self._bodies)

    def body_id(self, name: str) -> int:
        """PyBullet id of the physics body ``name``."""
        self._check_open()
        if name not in self._bodies:
            raise ValueError(f"no body named {name!r}; bodies: {sorted(self._bodies)}")
        return self._bodies[name]

    def num_joints(self, name: str) -> int:
        """Number of joints (of every type) of body ``name``."""
        return p.getNumJoints(self.body_id(name), physicsClientId=self._physics)

    def joint_info(self, name: str, joint: int) -> dict[str, object]:
        """Name, type, limits (rad or m), velocity limit and child link name of one joint."""
        info = p.getJointInfo(self.body_id(name), int(joint), physicsClientId=self._physics)
        return {"name": info[1].decode(), "type": info[2], "lower": info[8], "upper": info[9],
                "max_force": info[10], "max_velocity": info[11], "link_name": info[12].decode()}

    def set_joint_positions(self, name: str, joints: Sequence[int], positions: np.ndarray) -> None:
        """Set joint positions exactly (zero velocities), without stepping the physics."""
        p.resetJointStatesMultiDof(self.body_id(name), list(joints), [[float(q)] for q in positions],
                                   targetVelocities=[[0.0]] * len(joints), physicsClientId=self._physics)

    def set_base_pose(self, name: str, position: Sequence[float], quaternion: Sequence[float]) -> None:
        """Put the base of body ``name`` at ``position`` (3,) (m) and ``quaternion`` (x, y, z, w), without stepping."""
        p.resetBasePositionAndOrientation(self.body_id(name), [float(c) for c in position],
                                          [float(c) for c in quaternion], physicsClientId=self._physics)

    def joint_states(self, name: str, joints: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities of ``joints``: two (n,) arrays (rad, rad/s)."""
        states = p.getJointStates(self.body_id(name), list(joints), physicsClientId=self._physics)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def link_pose(self, name: str, link: int) -> np.ndarray:
        """(4, 4) world pose of the URDF frame of ``link`` (forward kinematics recomputed from the joints).

        PyBullet stores link poses in single precision: entries are exact to about 3e-8 (m, or rad).
        """
        s = p.getLinkState(self.body_id(name), int(link), computeForwardKinematics=1, physicsClientId=self._physics)
        M = np.eye(4)
        M[:3, :3] = quaternion_to_matrix(s[5])
        M[:3, 3] = s[4]
        return M

    def jacobian(self, name: str, link: int, link_position: Sequence[float], q_all: Sequence[float]) -> np.ndarray:
        """Geometric Jacobian of a point of ``link`` in the world frame, at joint positions ``q_all``.

        Args:
            name: body name.
            link: link index.
            link_position: (3,) the point in the URDF frame of ``link``, m (PyBullet's documentation says the
                centre-of-mass frame, but the point is taken in link-frame coordinates: tested by finite
                differences in tests/sim).
            q_all: positions of all the body's movable joints (ndof,).

        Returns:
            (6, ndof): rows (linear velocity of the point, angular velocity), world frame.
        """
        z = [0.0] * len(q_all)
        lin, ang = p.calculateJacobian(self.body_id(name), int(link), list(link_position), list(q_all), z, z,
                                       physicsClientId=self._physics)
        return np.vstack([np.asarray(lin), np.asarray(ang)])

    def set_joint_velocity_motors(self, name: str, joints: Sequence[int], velocities: np.ndarray,
                                  forces: Sequence[float]) -> None:
        """Drive ``joints`` with velocity motors (PyBullet VELOCITY_CONTROL) of target ``velocities`` (rad/s)."""
        p.setJointMotorControlArray(self.body_id(name), list(joints), p.VELOCITY_CONTROL,
                                    targetVelocities=[float(v) for v in velocities], forces=list(forces),
                                    physicsClientId=self._physics)

    @property
    def timestep(self) -> float:
        """Physics time step, s."""
        return self._timestep

    def set_timestep(self, timestep: float) -> None:
        """Change the physics time step (s)."""
        timestep = check_positive("timestep", timestep)
        if timestep != self._timestep:
            self._check_open()
            p.setTimeStep(timestep, physicsClientId=self._physics)
            self._timestep = timestep

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` time steps."""
        self._check_open()
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self._physics)

    def save_state(self) -> int:
        """Snapshot of the physics client (in memory); returns its id for :meth:`restore_state`."""
        self._check_open()
        state = p.saveState(physicsClientId=self._physics)
        self._snapshots[state] = len(self._bodies)
        return state

    def restore_state(self, state_id: int) -> None:
        """Restore a snapshot taken by :meth:`save_state` (positions, velocities, contacts, solver warm start).

        Raises ValueError if bodies were loaded after the snapshot (PyBullet cannot restore a different scene).
        """
        self._check_open()
        if self._snapshots.get(state_id) != len(self._bodies):
            raise ValueError(f"state_id {state_id!r} is not a snapshot of the current scene "
                             f"(bodies: {list(self._bodies)})")
        p.restoreState(stateId=int(state_id), physicsClientId=self._physics)

    # ------------------------------------------------------------------ targets (render client)
    def _new_target(self, record: Target, build: Callable[[], list[int]]) -> None:
        """Register a target; its bodies are created by ``build()`` at the next render (see :meth:`_flush`)."""
        self._targets[record.name] = record
        self._pending[record.name] = build
        self._packed = None

    def _flush(self) -> None:
        """Create the bodies of the targets added since the last render.

        Targets are built lazily: an environment that only projects geometry (``obs_mode="features"``,
        ``measurement="projection"``) never pays for creating bodies, nor for resetting the render client.
        """
        for name, build in self._pending.items():
            self._target_bodies[name] = build()
            self._render_used = True
        self._pending.clear()
        for bodies in self._idle.values():  # what the new targets did not reuse
            for body in bodies:
                p.removeBody(body, physicsClientId=self._render)
                del self._body_shape[body]
        self._idle.clear()

    def _check_new_target(self, name: str) -> None:
        self._check_open()
        if name in self._targets:
            raise ValueError(f"a target named {name!r} already exists; remove it first")

    def _visual(self, key: tuple, **kwargs: object) -> int:
        """Visual shape in the render client, shared between bodies of identical geometry and colour."""
        if key not in self._shape_cache:
            self._shape_cache[key] = p.createVisualShape(physicsClientId=self._render, **kwargs)
        return self._shape_cache[key]

    def _bodies_at(self, shape: int, positions: np.ndarray,
                   orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> list[int]:
        """Bodies of ``shape`` at ``positions`` (N, 3): bodies of cleared targets with the same shape are moved
        there (a reset that redraws the same targets costs a few microseconds per body instead of a rebuild)."""
        idle = self._idle.get(shape, [])
        ids = []
        while idle and len(ids) < len(positions):
            body = idle.pop()
            p.resetBasePositionAndOrientation(body, list(map(float, positions[len(ids)])), list(orientation),
                                              physicsClientId=self._render)
            ids.append(body)
        rest = positions[len(ids):]
        if len(rest):
            new = p.createMultiBody(0.0, -1, shape, baseOrientation=list(orientation),
                                    batchPositions=[list(map(float, q)) for q in rest], physicsClientId=self._render)
            new = list(new) if isinstance(new, (tuple, list)) else [int(new)]
            self._body_shape.update(dict.fromkeys(new, shape))
            ids.extend(new)
        return ids

    def _sphere_shape(self, radius: float, rgba: tuple) -> int:
        return self._visual(("sphere", radius, rgba), shapeType=p.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba))

    def add_points(self, name: str, wP: np.ndarray, radius: float = 0.01,
                   rgba: Sequence[float] = (1.0, 0.0, 0.0, 1.0)) -> PointsTarget:
        """Point markers: one sphere of ``radius`` (m) centred on each of the (N, 3) world points ``wP``."""
        self._check_new_target(name)
        rec = PointsTarget.build(name, wP, radius, rgba)

        def build() -> list[int]:
            with self._loading(self._render):
                return self._bodies_at(self._sphere_shape(rec.radius, rec.rgba), rec.points)

        self._new_target(rec, build)
        return rec

    def _mesh_shape(self, key: tuple, unit: dict[str, list], scale: Sequence[float], rgba: tuple) -> int:
        """Cached visual shape of a unit triangle mesh (:func:`_unit_mesh_arrays`) scaled by ``scale`` (3,)."""
        if key in self._shape_cache:
            return self._shape_cache[key]
        return self._visual(key, shapeType=p.GEOM_MESH, rgbaColor=list(rgba), meshScale=[float(s) for s in scale],
                            **unit)

    def add_sphere(self, name: str, center: np.ndarray, radius: float,
                   rgba: Sequence[float] = (0.1, 0.3, 0.9, 1.0)) -> SphereTarget:
        """A sphere of ``radius`` (m) centred at the (3,) world point ``center``.

        It is drawn as :func:`~vsenvs.sim.meshes.sphere_mesh` (a geodesic icosphere of 3380 triangles with the
        sphere's surface area): its outline is within 0.1 % of R in every view and its image moments are unbiased
        over view directions (PyBullet's own sphere reaches TinyRenderer as the hull of 42 points, 3 to 4 % small).
        A sphere of 4 cm at 0.6 m renders in 0.8 ms at 84 x 84 and 10 ms at 640 x 480 (median, 2 cores; an empty
        scene 0.2 and 9 ms); building it costs about 2 ms.
        """
        self._check_new_target(name)
        rec = SphereTarget.build(name, center, radius, rgba)

        def build() -> list[int]:
            with self._loading(self._render):
                shape = self._mesh_shape(("sphere-mesh", rec.radius, rec.rgba), _unit_mesh_arrays("sphere"),
                                         (rec.radius,) * 3, rec.rgba)
                return self._bodies_at(shape, rec.center[None, :])

        self._new_target(rec, build)
        return rec

    def add_cylinder(self, name: str, center: np.ndarray, axis: np.ndarray, radius: float, length: float,
                     rgba: Sequence[float] = (0.1, 0.6, 0.2, 1.0), exact: bool = True) -> CylinderTarget:
        """A closed cylinder of ``radius`` and ``length`` (m) whose axis passes through ``center`` along ``axis``.

        It is drawn as :func:`~vsenvs.sim.meshes.cylinder_mesh` (a closed 58-sided prism, its side cut into
        segments no longer than the diameter): its limbs are within 0.1 % of R from the axis in every view and
        unbiased over the directions around the axis (PyBullet's own cylinder reaches TinyRenderer as a 32-sided
        hull with a 1 mm margin). A 2 m cylinder of 3 cm across the view at 0.6 m renders in 1.2 to 1.5 ms at
        84 x 84 and 21 to 32 ms at 640 x 480, depending on its direction (:func:`~vsenvs.sim.meshes.cylinder_segments`);
        building it costs about 3 ms.

        With ``exact=False`` it is PyBullet's own cylinder instead (a coarser hull, cheaper to render: for scenery
        whose outline is not measured, such as the post under a marker).
        """
        self._check_new_target(name)
        rec = CylinderTarget.build(name, center, axis, radius, length, rgba)

        def build() -> list[int]:
            with self._loading(self._render):
                if not exact:
                    shape = self._visual(("cylinder", rec.radius, rec.length, rec.rgba), shapeType=p.GEOM_CYLINDER,
                                         radius=rec.radius, length=rec.length, rgbaColor=list(rec.rgba))
                    return self._bodies_at(shape, rec.center[None, :], matrix_to_quaternion(rec.wRo))
                segments = cylinder_segments(rec.radius, rec.length)
                shape = self._mesh_shape(("cylinder-mesh", rec.radius, rec.length, rec.rgba),
                                         _unit_mesh_arrays("cylinder", segments),
                                         (rec.radius, rec.radius, 0.5 * rec.length), rec.rgba)
                return self._bodies_at(shape, rec.center[None, :], matrix_to_quaternion(rec.wRo))

        self._new_target(rec, build)
        return rec

    def add_plane(self, name: str, wMo: np.ndarray, size: Sequence[float] = (0.3, 0.2),
                  polygon: np.ndarray | None = None, points: np.ndarray | None = None,
                  rgba: Sequence[float] = (0.85, 0.85, 0.85, 1.0),
                  shape_rgba: Sequence[float] = (0.1, 0.1, 0.1, 1.0), point_radius: float = 0.008,
                  point_rgba: Sequence[float] = (1.0, 0.0, 0.0, 1.0)) -> PlaneTarget:
        """A planar target in the z = 0 plane of frame o (pose ``wMo``), seen from its +z_o side.

        Args:
            name: key of the target.
            wMo: (4, 4) pose of the target frame in the world.
            size: (2,) plate extent along x_o, y_o (m), centred on the o origin.
            polygon: (M, 2) simple polygon in o-frame metres, drawn as a flat dark mesh exactly in z_o = 0.
            points: (K, 2) points in o-frame metres, drawn as flat discs centred on the plane.
            rgba, shape_rgba, point_rgba: colours of the plate, the polygon and the discs.
            point_radius: disc radius, m.

        See :class:`~vsenvs.sim.targets.PlaneTarget` for the exact layers.
        """
        self._check_new_target(name)
        rec = PlaneTarget.build(name, wMo, size, polygon, points, rgba, shape_rgba, point_rgba, point_radius)
        M = rec.wMo
        pos, quat = _pose_parts(M)

        def build() -> list[int]:
            bodies: list[int] = []
            with self._loading(self._render):
                half = [0.5 * float(rec.size[0]), 0.5 * float(rec.size[1]), 0.5 * PlaneTarget.PLATE_THICKNESS]
                plate = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(rec.rgba),
                                            physicsClientId=self._render)
                plate_centre = M[:3, 3] - (PlaneTarget.PLATE_GAP + half[2]) * M[:3, 2]
                bodies += self._bodies_at(plate, plate_centre[None, :], quat)
                if rec.polygon is not None:
                    bodies += self._polygon_body(rec.polygon, rec.shape_rgba, pos, quat)
                if rec.points is not None:
                    disc = self._visual(("disc", rec.point_radius, rec.point_rgba), shapeType=p.GEOM_CYLINDER,
                                        radius=rec.point_radius, length=PlaneTarget.DISC_THICKNESS,
                                        rgbaColor=list(rec.point_rgba))
                    bodies += self._bodies_at(disc, rec.world_points, quat)
            return bodies

        self._new_target(rec, build)
        return rec

    def _polygon_body(self, polygon: np.ndarray, rgba: tuple, pos: list[float], quat: Sequence[float]) -> list[int]:
        """A two-sided flat mesh of the polygon in the z = 0 plane of the body frame."""
        tris = triangulate_polygon(polygon)
        m = len(polygon)
        top = np.column_stack([polygon, np.zeros(m)])
        vertices = np.vstack([top, top]).tolist()
        normals = [[0.0, 0.0, 1.0]] * m + [[0.0, 0.0, -1.0]] * m
        indices = np.concatenate([tris.reshape(-1), (tris[:, ::-1] + m).reshape(-1)]).tolist()
        shape = p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, normals=normals,
                                    rgbaColor=list(rgba), physicsClientId=self._render)
        return self._bodies_at(shape, np.array([pos]), quat)

    # ------------------------------------------------------------------ textured targets
    def _texture_id(self, texture: np.ndarray) -> tuple[str, int]:
        """``(digest, PyBullet texture id)`` of a grey uint8 texture, loaded once per render client.

        PyBullet loads textures from image files only: the texture is written to a temporary BMP (lossless and
        uncompressed: a 12-megatexel texture is written in 0.05 s and loaded in 0.4 s, against 0.4 and 0.9 s as a
        PNG), loaded and the file deleted at once (TinyRenderer keeps the pixels in memory)."""
        digest = hashlib.sha1(np.ascontiguousarray(texture).tobytes() + str(texture.shape).encode()).hexdigest()
        if digest not in self._texture_cache:
            ok, png = cv2.imencode(".bmp", texture)
            if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
                raise RuntimeError("could not encode the texture as BMP")
            fd, path = tempfile.mkstemp(prefix="vsenvs-texture-", suffix=".bmp")
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(png.tobytes())
                tid = p.loadTexture(path, physicsClientId=self._render)
            finally:
                with contextlib.suppress(OSError):
                    os.unlink(path)
            if tid < 0:  # pragma: no cover
                raise RuntimeError("PyBullet could not load the texture")
            self._texture_cache[digest] = tid
        return digest, self._texture_cache[digest]

    def _rect_bodies(self, rect: TexturedRect) -> list[int]:
        """One body drawing ``rect``: a quad with UV coordinates (texel layout of :mod:`vsenvs.sim.textures`:
        PyBullet's v runs from the texture's last row, v = 0, to its first, v = 1), the texture applied.

        TinyRenderer interpolates texture coordinates perspective-correctly and looks up the nearest texel, so
        one quad is exact; the back face is a second pair of triangles of opposite winding when two-sided."""
        digest, tid = self._texture_id(rect.texture)
        w, h = (float(s) for s in rect.size)
        key = ("textured-rect", w, h, rect.two_sided, digest)
        if key not in self._shape_cache:
            xy = np.array([[-0.5 * w, -0.5 * h], [0.5 * w, -0.5 * h], [0.5 * w, 0.5 * h], [-0.5 * w, 0.5 * h]])
            uvs = np.column_stack([xy[:, 0] / w + 0.5, 0.5 - xy[:, 1] / h])
            tris = [[0, 1, 2], [0, 2, 3]]
            if rect.two_sided:
                tris += [[0, 2, 1], [0, 3, 2]]
            self._visual(key, shapeType=p.GEOM_MESH, vertices=np.column_stack([xy, np.zeros(4)]).tolist(),
                         indices=np.array(tris).reshape(-1).tolist(), uvs=uvs.tolist(),
                         normals=[[0.0, 0.0, 1.0]] * 4, rgbaColor=[1.0, 1.0, 1.0, 1.0])
        shape = self._shape_cache[key]
        pos, quat = _pose_parts(rect.wMf)
        fresh = shape not in self._idle or not self._idle[shape]
        bodies = self._bodies_at(shape, np.array([pos]), quat)
        if fresh:
            for body in bodies:
                p.changeVisualShape(body, -1, textureUniqueId=tid, rgbaColor=[1.0, 1.0, 1.0, 1.0],
                                    physicsClientId=self._render)
        return bodies

    def add_textured_plane(self, name: str, wMo: np.ndarray, size: Sequence[float] = (0.6, 0.43),
                           texture: np.ndarray | None = None, seed: int | tuple[int, ...] = 0,
                           texel: float = DEFAULT_TEXEL) -> TexturedPlaneTarget:
        """A two-sided textured plane: the rectangle ``size`` (m) in the z = 0 plane of frame o, centred on its
        origin, at pose ``wMo``.

        Args:
            name: key of the target.
            wMo: (4, 4) pose of the target frame o in the world.
            size: (2,) extent along x_o, y_o, m (default 0.6 x 0.43 m, the plane of ViSP's photometric example).
            texture: (rows, cols) uint8 grey levels (layout in :mod:`vsenvs.sim.textures`); default
                ``procedural_texture(size, seed, texel)``.
            seed, texel: of the procedural texture (ignored when ``texture`` is given).

        :meth:`render_luminance` renders it under flat lighting: a surface point keeps its grey level in every
        view (the render equals the texture re-projected through K, see there for the measured accuracy).
        """
        self._check_new_target(name)
        tex = procedural_texture(size, seed=seed, texel=texel) if texture is None else texture
        rec = TexturedPlaneTarget.build(name, wMo, size, tex)

        def build() -> list[int]:
            with self._loading(self._render):
                return self._rect_bodies(rec.rect)

        self._new_target(rec, build)
        return rec

    def add_textured_box(self, name: str, wMo: np.ndarray, size: Sequence[float] = (0.1, 0.1, 0.1),
                         textures: Sequence[np.ndarray] | None = None, seed: int | tuple[int, ...] = 0,
                         texel: float = DEFAULT_TEXEL) -> TexturedBoxTarget:
        """A closed box of edge lengths ``size`` (3,) m centred on frame o (pose ``wMo``), a texture on each face.

        Args:
            name: key of the target.
            wMo: (4, 4) pose of the box frame (box centre, edges along its axes) in the world.
            size: (3,) edge lengths along x_o, y_o, z_o, m.
            textures: six (rows, cols) uint8 grey images, one per face in the order of
                :func:`~vsenvs.sim.textures.box_faces` (+x, -x, +y, -y, +z, -z); default procedural textures of
                seeds ``(seed, k)``, k the face index.
            seed, texel: of the procedural textures (ignored when ``textures`` is given).

        Each face is a one-sided textured rectangle (:class:`~vsenvs.sim.textures.TexturedRect`, normal outwards).
        """
        self._check_new_target(name)
        faces = box_faces(size)
        if textures is None:
            base = tuple(seed) if isinstance(seed, (tuple, list)) else (int(seed),)
            textures = [procedural_texture(fs, seed=(*base, k), texel=texel) for k, (_, fs) in enumerate(faces)]
        rec = TexturedBoxTarget.build(name, wMo, size, list(textures))

        def build() -> list[int]:
            bodies: list[int] = []
            with self._loading(self._render):
                for rect in rec.rects:
                    bodies += self._rect_bodies(rect)
            return bodies

        self._new_target(rec, build)
        return rec

    def target(self, name: str) -> Target:
        """The geometry record given at the creation of target ``name``."""
        if name not in self._targets:
            raise ValueError(f"no target named {name!r}; targets: {sorted(self._targets)}")
        return self._targets[name]

    @property
    def target_names(self) -> tuple[str, ...]:
        """Names of the current targets, in creation order."""
        return tuple(self._targets)

    def remove(self, name: str) -> None:
        """Remove target ``name`` (its visual shapes stay allocated until :meth:`clear_targets`)."""
        self._check_open()
        if name not in self._targets:
            raise ValueError(f"no target named {name!r}; targets: {sorted(self._targets)}")
        if self._pending.pop(name, None) is None:
            for body in self._target_bodies.pop(name):
                p.removeBody(body, physicsClientId=self._render)
                del self._body_shape[body]
        del self._targets[name]
        self._packed = None

    def clear_targets(self) -> None:
        """Remove every target.

        Their bodies are kept aside until the next render, which moves those of the same visual shape to the new
        targets and removes the others; once more than 64 visual shapes have been created (targets of changing
        geometry), the render client is reset and every shape freed.
        """
        self._check_open()
        for bodies in self._target_bodies.values():
            for body in bodies:
                self._idle.setdefault(self._body_shape[body], []).append(body)
        if self._render_used and len(self._shape_cache) > _MAX_VISUAL_SHAPES:
            p.resetSimulation(physicsClientId=self._render)
            self._render_used = False
            self._shape_cache.clear()
            self._texture_cache.clear()
            self._body_shape.clear()
            self._idle.clear()
        self._targets.clear()
        self._target_bodies.clear()
        self._pending.clear()
        self._packed = None

    # ------------------------------------------------------------------ rendering
    def _projection(self, camera: PinholeCamera) -> list[float]:
        if camera not in self._projection_cache:
            if len(self._projection_cache) > 64:
                self._projection_cache.clear()
            self._projection_cache[camera] = camera.pybullet_projection_matrix(self.render_near, self.render_far)
        return self._projection_cache[camera]

    def _raw_render(self, client: int, camera: PinholeCamera, wMc: np.ndarray, ambient: float, diffuse: float,
                    segmentation: bool) -> tuple[np.ndarray, object, np.ndarray | None]:
        """``(rgb (H, W, 3) uint8, depth buffer as PyBullet returns it (H * W values in [0, 1]), segmentation
        (H, W) or None)``; the depth buffer is converted only by the callers that use it."""
        W, H = camera.width, camera.height
        view = _gl_view(np.ascontiguousarray(wMc, dtype=np.float64)).tolist()  # wMc was checked by the caller
        light = (-wMc[:3, 2]).tolist()
        flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
        _, _, rgba, depth, seg = p.getCameraImage(
            W, H, view, self._projection(camera), lightDirection=light, shadow=0, lightAmbientCoeff=ambient,
            lightDiffuseCoeff=diffuse, lightSpecularCoeff=0.0, renderer=p.ER_TINY_RENDERER, flags=flags,
            physicsClientId=client)
        rgb = cv2.cvtColor(np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4), cv2.COLOR_RGBA2RGB)
        s = np.asarray(seg).reshape(H, W) if segmentation else None
        return rgb, depth, s

    def render(self, camera: PinholeCamera, wMc: np.ndarray,
               depth: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Eye-in-hand image of the targets seen by ``camera`` at pose ``wMc`` (TinyRenderer, render client).

        Only the targets are rasterised (never the arm), on a white background, without shadows. The matrices
        are ``camera.pybullet_view_matrix(wMc)`` and ``camera.pybullet_projection_matrix(near, far)``, so the
        image agrees with ``camera.project`` (measured to about 0.3 px on small spheres).

        Cost (median on 2 cores, four point markers): 0.12-0.26 ms at 84 x 84, 1.8 ms at 320 x 240, 6.7 ms at
        640 x 480; depth adds little. TinyRenderer's cost grows with pixels (an empty 84 x 84 frame costs
        0.11 ms) and with the triangles in the client (each point marker about 15 us at 84 x 84), which is why the
        arm lives in the other client. Building a marker costs more than rendering it, so :meth:`clear_targets`
        keeps the bodies and the next episode's targets of the same shape reuse them.

        Args:
            camera: intrinsics and image size.
            wMc: (4, 4) camera pose in the world (camera frame: z forward, x right, y down).
            depth: also return the metric depth.

        Returns:
            rgb (H, W, 3) uint8, or ``(rgb, depth_m)`` with depth_m (H, W) float64: the depth Z along the optical
            axis in metres; background pixels read ``render_far``.
        """
        wMc = self._check_render(camera, wMc)
        if self.renderer == "raycast":
            rgb, Z = self._raycast(camera, wMc, depth)
            return (rgb, Z) if depth else rgb
        self._flush()
        rgb, d, _ = self._raw_render(self._render, camera, wMc, self.ambient, self.diffuse, segmentation=False)
        if not depth:
            return rgb
        return rgb, self._metric_depth(camera, d)

    def _check_render(self, camera: PinholeCamera, wMc: np.ndarray) -> np.ndarray:
        self._check_open()
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        return check_pose("wMc", wMc)

    def _metric_depth(self, camera: PinholeCamera, d: object) -> np.ndarray:
        d = np.asarray(d, dtype=np.float64).reshape(camera.height, camera.width)
        return np.minimum(camera.depth_from_buffer(d, self.render_near, self.render_far), self.render_far)

    def packed_scene(self) -> PackedScene:
        """The current targets packed for :mod:`vsenvs.sim.raycast` (one scene; rebuilt after a target change)."""
        if self._packed is None:
            self._packed = pack_scene(list(self._targets.values()))
        return self._packed

    def _raycast(self, camera: PinholeCamera, wMc: np.ndarray,
                 depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """``(rgb (H, W, 3), Z (H, W) or None)`` of the ray caster for one checked pose (Z only when ``depth``)."""
        rgb, Z = render_scenes(self.packed_scene(), wMc[None], camera.fx, camera.fy, camera.cx, camera.cy,
                               camera.width, camera.height, self.render_near, self.render_far, depth=depth)
        return rgb[0], (Z[0] if depth else None)

    def render_luminance(self, camera: PinholeCamera, wMc: np.ndarray,
                         depth: bool = True) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Luminance image (float grey levels) and metric depth of the targets seen by ``camera`` at ``wMc``.

        Rendered like :meth:`render` but always under flat lighting (ambient 1, no diffuse or specular term,
        no shadow), whatever the simulation's ``ambient`` and ``diffuse``: a textured surface point keeps its
        texture's grey level in every view (brightness constancy, which the photometric methods assume).
        TinyRenderer maps textures perspective-correctly with a nearest-texel lookup. Measured on the default
        textured plane (tests/sim/test_sim_textures.py; 320 x 240 f = 870 px and an off-centre 160 x 120, fronto-
        parallel, tilted by 30 degrees and seen from the back): the image equals
        :meth:`~vsenvs.sim.textures.TexturedRect.render` with ``interpolation="nearest"`` at every pixel except
        texel-boundary ties (mean difference 0.000 to 0.095 grey levels), differs from the bilinear re-projection
        of the texture through K by 1.12 to 1.14 grey levels on average (texture std 40), with an image shift of
        0.02 to 0.05 px by phase correlation; depth within 2e-5 m.

        Args:
            camera: intrinsics and image size.
            wMc: (4, 4) camera pose in the world.
            depth: also return the metric depth.

        Returns:
            I (H, W) float64 grey levels in [0, 255] (BT.601 luminance of the RGB render, :data:`LUMA_WEIGHTS`;
            background pixels read 255), or ``(I, Z)`` with Z (H, W) float64 the depth along the optical axis in
            metres (background: ``render_far``).
        """
        wMc = self._check_render(camera, wMc)
        if self.renderer == "raycast":
            rgb, Z = self._raycast(camera, wMc, depth)
        else:
            self._flush()
            rgb, d, _ = self._raw_render(self._render, camera, wMc, 1.0, 0.0, segmentation=False)
        I = luminance(rgb, LUMA_WEIGHTS)  # G + w_R (R - G) + w_B (B - G): exact when R = G = B
        if not depth:
            return I
        return I, (Z if self.renderer == "raycast" else self._metric_depth(camera, d))

    def render_external(self, width: int = 640, height: int = 480, wMc_view: np.ndarray | None = None,
                        fov_y_deg: float = 45.0) -> np.ndarray:
        """A view of the arm and the targets from an external camera, for ``render_mode="rgb_array"``.

        The physics client (arm, ground) and the render client (targets) are rendered from the same camera and
        merged by depth, with headlight shading. Costs about 37 ms at 320 x 240 and 90 ms at 640 x 480 (the
        arm's meshes are large).

        Args:
            width, height: image size, pixels.
            wMc_view: (4, 4) pose of the viewing camera; default ``look_at((1.25, 0.95, 0.85), (0.3, 0, 0.25))``.
            fov_y_deg: vertical field of view of the viewing camera, degrees.

        Returns:
            (height, width, 3) uint8 image.
        """
        self._check_open()
        self._flush()
        for hook in self._pre_render_hooks:
            hook()
        camera = PinholeCamera.from_fov(width, height, fov_y_deg)
        M = look_at(_EXTERNAL_EYE, _EXTERNAL_TARGET) if wMc_view is None else check_pose("wMc_view", wMc_view)
        rgb_a, d_a, seg_a = self._raw_render(self._physics, camera, M, 0.6, 0.4, segmentation=True)
        rgb_t, d_t, seg_t = self._raw_render(self._render, camera, M, 0.6, 0.4, segmentation=True)
        d_a, d_t = (np.asarray(d, dtype=np.float64).reshape(height, width) for d in (d_a, d_t))
        use_t = (seg_t >= 0) & ((seg_a < 0) | (d_t < d_a))
        return np.where(use_t[:, :, None], rgb_t, rgb_a)



def _check_poses(name: str, M: np.ndarray, n: int) -> np.ndarray:
    """``M`` as (n, 4, 4) rigid transforms (the checks of :func:`~vsenvs.geometry.check_pose` on the whole batch;
    the first bad one raises its message, named ``name[i]``)."""
    M = as_array(name, M, (n, 4, 4))
    R = M[:, :3, :3]
    defect = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2), initial=0.0)
    row = np.abs(M[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1, initial=0.0)
    bad = (defect > 1e-6) | (row > 1e-6) | (np.linalg.det(R) <= 0.0)
    for i in np.flatnonzero(bad)[:1]:
        check_pose(f"{name}[{i}]", M[i])
        raise ValueError(f"{name}[{i}] must be a rigid transform [[R, t], [0, 1]], got {M[i].tolist()}")
    return M


class BatchRenderer:
    """Eye-in-hand images of several simulations in one call (:meth:`render`), simulation i seen from ``wMc[i]``.

    When every simulation uses ``renderer="raycast"`` their packed scenes are concatenated (again only after one
    of them changes its targets) and ray-cast in one compiled call; otherwise each renders in turn.

    Args:
        sims: N open simulations, of equal ``render_near`` and ``render_far``.
    """

    def __init__(self, sims: Sequence[Simulation]) -> None:
        self.sims = list(sims)
        if any(not isinstance(sim, Simulation) for sim in self.sims):
            raise ValueError("sims must be Simulation objects")
        if self.sims and any((s.render_near, s.render_far) != (self.sims[0].render_near, self.sims[0].render_far)
                             for s in self.sims):
            raise ValueError("the simulations of a batch must have equal render_near and render_far")
        self._packs: list[PackedScene] = []
        self._scene: PackedScene | None = None

    def _packed(self) -> PackedScene:
        packs = [sim.packed_scene() for sim in self.sims]
        if self._scene is None or any(a is not b for a, b in zip(packs, self._packs)):
            self._packs, self._scene = packs, concat_scenes(packs)
        return self._scene

    def render(self, camera: PinholeCamera, wMc: np.ndarray,
               depth: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """rgb (N, H, W, 3) uint8, or ``(rgb, Z)`` with Z (N, H, W) float64 (m; background ``render_far``): what
        :meth:`Simulation.render` of each simulation returns."""
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        N = len(self.sims)
        poses = _check_poses("wMc", wMc, N)
        for sim in self.sims:
            sim._check_open()
        if N and all(sim.renderer == "raycast" for sim in self.sims):
            sim0 = self.sims[0]
            rgb, Z = render_scenes(self._packed(), poses, camera.fx, camera.fy, camera.cx, camera.cy,
                                   camera.width, camera.height, sim0.render_near, sim0.render_far, depth=depth)
            return (rgb, Z) if depth else rgb
        out = [sim.render(camera, poses[i], depth=True) for i, sim in enumerate(self.sims)]
        rgb = np.stack([o[0] for o in out]) if out else np.zeros((0, camera.height, camera.width, 3), np.uint8)
        Z = np.stack([o[1] for o in out]) if out else np.zeros((0, camera.height, camera.width))
        return (rgb, Z) if depth else rgb


def render_batch(sims: Sequence[Simulation], camera: PinholeCamera, wMc: np.ndarray,
                 depth: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Eye-in-hand images of several simulations, simulation i seen from ``wMc[i]`` (N, 4, 4): :meth:`Simulation.render`
    of each, in one compiled call when every simulation uses ``renderer="raycast"`` (see :class:`BatchRenderer`,
    which also keeps the concatenated scenes between calls).

    Returns:
        rgb (N, H, W, 3) uint8, or ``(rgb, Z)`` with Z (N, H, W) float64 (m; background ``render_far``).
    """
    return BatchRenderer(sims).render(camera, wMc, depth)
