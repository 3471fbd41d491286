"""Property-based tests (hypothesis) of the placement reset options of every v0 environment (a -v1 id shares them)
(docs/input-policy.md): a physically impossible placement (a target behind the camera, the camera inside the target,
a landmark post where the robot stands or around the goal, posts inside each other, a depth <= 0) raises a
``ValueError`` naming the option, and a valid placement resets without error.

One environment per id (``robot="free"``, or the wheeled base), reset with a fixed seed in every example; the
examples come from the hypothesis profile of tests/conftest.py (``ci`` by default: a third of its examples here, so
that the default run stays within seconds).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsenvs.envs.cylinder_radius import CYLINDER_LENGTH
from vsenvs.envs.ibvs_reach import DEFAULT_CDMO as REACH_CDMO
from vsenvs.envs.photometric_servo import DEFAULT_CDMO as PHOTOMETRIC_CDMO
from vsenvs.geometry import exp_so3, homogeneous, rotation_about
from vsenvs.registry import env_spec, ids_of_version
from vsenvs.sim.diffdrive import CAMERA_FORWARD

#: The v0 ids: a -v1 id runs the same class with the same arguments and reset options.
V0_IDS = ids_of_version(0)

N = max(5, settings.default.max_examples // 3)

#: a landmark layout of ActiveSLAM-v0 clear of the start (0, 0) and of goals in [5, 7] x [-1, 1] (m).
SLAM_LANDMARKS = np.array([[1.0, 0.0], [3.0, 2.0], [4.0, -2.0], [5.0, 2.0], [2.0, -2.0], [6.0, -2.5], [1.5, 2.5],
                           [3.5, -0.9]])
SLAM_CLEARANCE, SLAM_POST, SLAM_TOLERANCE = 0.45, 0.05, 0.3  # robot_radius + post radius, post radius, tolerance

_unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.1).map(
    lambda v: v / np.linalg.norm(v))


def _rotation(draw, max_deg: float) -> np.ndarray:
    return exp_so3(draw(_unit) * math.radians(draw(st.floats(0.0, max_deg))))


def _in_front(draw, z_lo: float, z_hi: float, spread: float = 0.1) -> np.ndarray:
    """A camera-frame point at depth Z in [z_lo, z_hi] m within ``spread`` Z of the optical axis."""
    Z = draw(st.floats(z_lo, z_hi))
    return np.array([draw(st.floats(-spread, spread)) * Z, draw(st.floats(-spread, spread)) * Z, Z])


def _behind(draw) -> np.ndarray:
    """A camera-frame position at depth Z < 0.01 m (behind the camera or in its plane)."""
    return np.array([draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)), draw(st.floats(-1.5, 0.0))])


# ------------------------------------------------------------------------------------- impossible / valid, per env
# Each maker draws (options, the option the message must name).
def point_depth(draw, valid: bool):
    if valid:
        return {"points": [_in_front(draw, 0.2, 2.0)]}, None
    return {"points": [_behind(draw)]}, "points"


def sphere(draw, valid: bool):
    R = draw(st.floats(0.02, 0.08))
    if valid:
        return {"center": _in_front(draw, R + 0.2, 1.5), "radius": R}, None
    if draw(st.booleans()):  # the centre closer than R to the camera plane: inside, or across it, or behind
        c = np.array([draw(st.floats(-0.3, 0.3)), draw(st.floats(-0.3, 0.3)), draw(st.floats(-1.0, R))])
        return {"center": c, "radius": R}, "center"
    return {"radius": draw(st.floats(1.0, 5.0))}, "radius"  # larger than any drawn centre's depth (<= 1 m)


def cylinder(draw, valid: bool):
    R = draw(st.floats(0.02, 0.04))
    if valid:
        tilt, phi = math.radians(draw(st.floats(-10.0, 10.0))), draw(st.floats(0.0, math.pi))
        axis = [math.cos(tilt) * math.cos(phi), math.cos(tilt) * math.sin(phi), math.sin(tilt)]
        return {"point": _in_front(draw, 0.4, 1.2), "axis": axis, "radius": R}, None
    a = draw(_unit)
    if draw(st.booleans()):  # the camera inside: its distance to the axis below R
        n = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
        n /= np.linalg.norm(n)
        phi = draw(st.floats(-math.pi, math.pi))
        n = math.cos(phi) * n + math.sin(phi) * np.cross(a, n)  # a unit normal of the axis
        point = draw(st.floats(0.0, 0.95)) * R * n + draw(st.floats(-0.8, 0.8)) * a
    else:  # the whole cylinder (caps at point +- a L/2) behind the camera
        reach = 0.5 * CYLINDER_LENGTH * abs(a[2]) + R * math.sqrt(max(1.0 - a[2] ** 2, 0.0))
        point = np.array([draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)),
                          -reach - draw(st.floats(0.0, 1.0))])
    return {"point": point, "axis": a, "radius": R}, "point"


def plane_structure(draw, valid: bool):
    R = rotation_about("x", math.pi) @ _rotation(draw, 25.0)  # facing the camera (z_o towards it), tilted
    if valid:
        return {"cMo": homogeneous(R, _in_front(draw, 0.4, 1.0, 0.05))}, None
    if draw(st.booleans()):
        return {"cMo": homogeneous(R, _behind(draw))}, "cMo"
    return {"cMo": homogeneous(_rotation(draw, 25.0), _in_front(draw, 0.4, 1.0, 0.05))}, "cMo"  # back to the camera


def reach(draw, valid: bool):
    if valid:
        return {"cMo": homogeneous(_rotation(draw, 20.0), _in_front(draw, 0.3, 1.0, 0.05)),
                "cdMo": homogeneous(_rotation(draw, 20.0), _in_front(draw, 0.3, 1.0, 0.05))}, None
    key = draw(st.sampled_from(["cMo", "cdMo"]))
    options = {key: homogeneous(_rotation(draw, 20.0), _behind(draw))}
    if draw(st.booleans()):  # the other pose given and valid
        other = "cdMo" if key == "cMo" else "cMo"
        options[other] = REACH_CDMO
    return options, key


def visual_inertial(draw, valid: bool):  # no placement option (asserted below)
    return {}, None


def mobile_servo(draw, valid: bool):
    theta = draw(st.floats(-math.pi, math.pi))
    heading = np.array([math.cos(theta), math.sin(theta)])
    axle = np.array([draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0))])
    camera = axle + CAMERA_FORWARD * heading
    base = np.array([*axle, theta])
    if valid:  # the post 0.8-2.5 m ahead of the camera within 20 degrees of its axis
        bearing = theta + math.radians(draw(st.floats(-20.0, 20.0)))
        target = camera + draw(st.floats(0.8, 2.5)) * np.array([math.cos(bearing), math.sin(bearing)])
        return {"base_pose": base, "target": target}, None
    # the post behind the camera, or inside the base's bumper (0.3 m ahead of the camera)
    lateral = np.array([-heading[1], heading[0]])
    target = camera + draw(st.floats(-3.0, 0.25)) * heading + draw(st.floats(-0.1, 0.1)) * lateral
    return {"base_pose": base, "target": target}, "base_pose"


def dense(draw, valid: bool):
    if valid:
        return {"initial_depth": draw(st.floats(0.2, 3.0))}, None
    return {"initial_depth": draw(st.one_of(st.floats(-3.0, 0.0), st.just(math.nan)))}, "initial_depth"


def slam(draw, valid: bool):
    posts = SLAM_LANDMARKS + np.array(draw(st.lists(st.tuples(st.floats(-0.15, 0.15), st.floats(-0.15, 0.15)),
                                                    min_size=8, max_size=8)))
    goal = np.array([draw(st.floats(5.0, 7.0)), draw(st.floats(-1.0, 1.0))])
    pose = np.array([0.0, 0.0, draw(st.floats(-math.pi, math.pi))])
    if valid:
        return {"landmarks": posts, "goal": goal, "pose": pose}, None
    i = draw(st.integers(0, 7))
    angle = draw(st.floats(-math.pi, math.pi))
    direction = np.array([math.cos(angle), math.sin(angle)])
    kind = draw(st.sampled_from(["on the robot", "around the goal", "inside another post"]))
    if kind == "on the robot":  # a post closer to the start than robot_radius + its radius
        posts[i] = pose[:2] + draw(st.floats(0.0, SLAM_CLEARANCE * 0.99)) * direction
    elif kind == "around the goal":  # no point within goal_tolerance of the goal clear of the post
        posts[i] = goal + draw(st.floats(0.0, (SLAM_CLEARANCE - SLAM_TOLERANCE) * 0.99)) * direction
    else:
        j = (i + draw(st.integers(1, 7))) % 8
        posts[i] = posts[j] + draw(st.floats(0.0, 2 * SLAM_POST * 0.99)) * direction
    return {"landmarks": posts, "goal": goal, "pose": pose}, "landmarks"


def photometric(draw, valid: bool):
    if valid:  # the camera displaced by up to 3 cm and 3 degrees from its desired pose
        cdMo = PHOTOMETRIC_CDMO.copy()
        cMo = homogeneous(_rotation(draw, 3.0), draw(_unit) * draw(st.floats(0.0, 0.03))) @ cdMo
        return {"cMo": cMo, "cdMo": cdMo}, None
    key = draw(st.sampled_from(["cMo", "cdMo"]))
    return {key: homogeneous(_rotation(draw, 10.0), _behind(draw))}, key


MAKERS: dict[str, Callable] = {
    "vsenvs/PointDepth-v0": point_depth,
    "vsenvs/SphereRadius-v0": sphere,
    "vsenvs/CylinderRadius-v0": cylinder,
    "vsenvs/PlaneStructure-v0": plane_structure,
    "vsenvs/IBVSReach-v0": reach,
    "vsenvs/ActiveIBVS-v0": reach,
    "vsenvs/IBVSTrack-v0": reach,  # its motion options: tests/envs/test_ibvs_track.py
    "vsenvs/EyeToHandReach-v0": reach,  # cMo places the fixed camera; the same checks of the marker's pose
    "vsenvs/VisualInertialCalib-v0": visual_inertial,
    "vsenvs/MobileServo-v0": mobile_servo,
    "vsenvs/DenseDepth-v0": dense,
    "vsenvs/ActiveSLAM-v0": slam,
    "vsenvs/PhotometricServo-v0": photometric,
}


@st.composite
def placements(draw, env_id: str, valid: bool):
    return MAKERS[env_id](draw, valid)


# ---------------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=V0_IDS)
def env(request):
    robots = env_spec(request.param).robots
    env = gym.make(request.param, robot="free" if "free" in robots else robots[0])
    env.reset(seed=0)
    yield env
    env.close()


def test_every_environment_has_its_placements():
    assert set(MAKERS) == set(V0_IDS)
    assert gym.spec("vsenvs/VisualInertialCalib-v0") and \
        gym.make("vsenvs/VisualInertialCalib-v0", robot="free").unwrapped.reset_options == ()


@given(data=st.data())
@settings(max_examples=N)
def test_an_impossible_placement_raises_naming_the_option(env, data):
    env_id = env.spec.id
    options, key = data.draw(placements(env_id, valid=False), label="options")
    if key is None:  # an environment without placement options
        assert env.unwrapped.reset_options == ()
        return
    with pytest.raises(ValueError) as excinfo:
        env.reset(seed=0, options=options)
    assert re.search(rf"options\['{key}'\]", str(excinfo.value)), str(excinfo.value)


@given(data=st.data())
@settings(max_examples=N)
def test_a_valid_placement_resets(env, data):
    options, _ = data.draw(placements(env.spec.id, valid=True), label="options")
    obs, info = env.reset(seed=0, options=options)
    assert env.observation_space.contains(obs)
    for key in options:
        assert key in env.unwrapped.reset_options
