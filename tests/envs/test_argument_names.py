"""Every error names the argument as the user spelled it (docs/input-policy.md): each environment's documented
numeric arguments, fed a negative number, NaN and a string, raise a ``ValueError`` at ``gym.make`` whose message
starts with that argument's name (not the name of a part the environment passes it to)."""

from __future__ import annotations

import importlib
import inspect
import math
import re

import gymnasium as gym
import pytest

from vsenvs.envs.base import VisualServoEnv
from vsenvs.registry import env_spec, ids_of_version

#: The v0 ids: a -v1 id runs the same class with the same arguments and reset options.
V0_IDS = ids_of_version(0)

#: arguments not given numbers: render_mode is checked by gymnasium.make before the environment is built.
NOT_NUMERIC = ("robot", "render_mode")
BAD_VALUES = (-1, math.nan, "x")


def _env_class(env_id: str) -> type:
    module, name = env_spec(env_id).entry_point.split(":")
    return getattr(importlib.import_module(module), name)


def _parameters(function) -> dict[str, inspect.Parameter]:
    return {n: p for n, p in inspect.signature(function).parameters.items()
            if n != "self" and p.kind is not inspect.Parameter.VAR_KEYWORD}


def _documented(cls: type) -> set[str]:
    """The names in double backticks in the ``## Arguments`` section of the class docstring."""
    match = re.search(r"## Arguments\n(.*?)(?:\n\s*## |\Z)", cls.__doc__ or "", re.S)
    return set(re.findall(r"``(\w+)", match.group(1))) if match else set()


def env_arguments(env_id: str) -> dict[str, object]:
    """The environment's own constructor arguments and, for a VisualServoEnv, the common ones, with defaults."""
    cls = _env_class(env_id)
    params = _parameters(cls.__init__)
    if issubclass(cls, VisualServoEnv):
        params = {**_parameters(VisualServoEnv.__init__), **params}
    return {n: p.default for n, p in params.items()}


def _numeric(default: object) -> bool:
    return not isinstance(default, (str, bool, dict))


CASES = [(env_id, name) for env_id in V0_IDS for name, default in env_arguments(env_id).items()
         if name not in NOT_NUMERIC and _numeric(default)]


def _robot(env_id: str) -> str:
    robots = env_spec(env_id).robots
    return "free" if "free" in robots else robots[0]


@pytest.mark.parametrize("env_id", V0_IDS)
def test_every_own_argument_of_an_environment_is_documented(env_id):
    cls = _env_class(env_id)
    own = set(_parameters(cls.__init__))
    assert own - _documented(cls) == set(), f"{env_id}: arguments missing from the docstring's ## Arguments"


def test_the_audit_covers_every_environment_and_the_leaks_it_was_written_for():
    assert {env_id for env_id, _ in CASES} == set(V0_IDS)
    for env_id in ("vsenvs/PointDepth-v0", "vsenvs/IBVSReach-v0", "vsenvs/MobileServo-v0"):
        assert (env_id, "observer_gain") in CASES
    assert ("vsenvs/VisualInertialCalib-v0", "imu_rate") in CASES
    assert ("vsenvs/ActiveSLAM-v0", "dt") in CASES


@pytest.mark.parametrize(("env_id", "name"), CASES)
def test_a_bad_numeric_argument_raises_naming_it(env_id, name):
    for bad in BAD_VALUES:
        with pytest.raises(ValueError) as excinfo:
            gym.make(env_id, robot=_robot(env_id), **{name: bad}).close()
        assert re.match(rf"{name}\b", str(excinfo.value)), (bad, str(excinfo.value))


@pytest.mark.parametrize("env_id", ["vsenvs/PointDepth-v0", "vsenvs/ActiveSLAM-v0"])
@pytest.mark.parametrize(("field", "bad"), [("fx", -1.0), ("cy", math.nan), ("width", 64.5)])
def test_a_bad_camera_field_names_the_camera_and_the_field(env_id, field, bad):
    camera = {"fx": 300.0, "fy": 300.0, "cx": 31.5, "cy": 31.5, "width": 64, "height": 64, field: bad}
    with pytest.raises(ValueError, match=rf"^camera: {field} must be"):
        gym.make(env_id, robot=_robot(env_id), camera=camera)
