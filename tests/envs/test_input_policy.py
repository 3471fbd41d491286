"""The input policy of every environment (docs/input-policy.md): typos in reset options, counted sizes given as
floats, steps before reset or after close, and a baseline whose law breaks all raise at once."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from baselines import make_baseline
from vsenvs.registry import env_spec, ids_of_version


@pytest.fixture(scope="module", params=ids_of_version(0))  # the options do not depend on the version
def env(request):
    robots = env_spec(request.param).robots
    env = gym.make(request.param, robot="free" if "free" in robots else robots[0])
    yield env
    env.close()


def test_unknown_reset_option_keys_are_rejected_with_the_accepted_ones(env):
    accepted = env.unwrapped.reset_options
    with pytest.raises(ValueError, match="unknown key.*'initial_depht'") as excinfo:
        env.reset(seed=0, options={"initial_depht": 1.0})
    for key in accepted:
        assert repr(key) in str(excinfo.value)
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=[("cMo", np.eye(4))])
    env.reset(seed=0)  # the env is still usable


@pytest.mark.parametrize("env_id", ["vsenvs/PointDepth-v0", "vsenvs/IBVSReach-v0", "vsenvs/ActiveIBVS-v0"])
def test_the_typos_of_the_old_behaviour_are_caught(env_id):
    env = gym.make(env_id, robot="free")
    typo = {"vsenvs/PointDepth-v0": "initial_depth"}.get(env_id, "cmo")
    with pytest.raises(ValueError, match=f"unknown key.*{typo!r}"):
        env.reset(seed=0, options={typo: 1.0})
    env.close()


@pytest.mark.parametrize("size", [(84.7, 84.2), (84.0, 84.0), (84, True), (84,), (84, 84, 3), (35, 84), "84x84"])
def test_image_size_must_be_two_integers_of_at_least_36(size):
    with pytest.raises(ValueError, match=r"image_size \(height, width\) must be 2 integers >= 36"):
        gym.make("vsenvs/PointDepth-v0", robot="free", image_size=size)


def test_image_size_accepts_numpy_integers():
    env = gym.make("vsenvs/PointDepth-v0", robot="free", obs_mode="rgb", image_size=np.array([48, 64]))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (48, 64, 3)
    env.close()


def test_step_before_reset_and_after_close_raise_runtime_error():
    env = gym.make("vsenvs/PointDepth-v0", robot="free").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6))
    env.reset(seed=0)
    env.step(np.zeros(6))
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros(6))
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)
    env.close()  # closing twice is harmless


def test_a_baseline_whose_law_returns_nan_raises_naming_the_law():
    env = gym.make("vsenvs/PointDepth-v0", robot="free")
    _, info = env.reset(seed=0)
    policy = make_baseline("active-sfm", env)
    policy.twist = lambda info: np.full(6, np.nan)
    with pytest.raises(ValueError, match="baseline 'active-sfm'.*finite \\(6,\\)"):
        policy.predict(None, info=info)
    policy.twist = lambda info: np.zeros(3)
    with pytest.raises(ValueError, match="baseline 'active-sfm'"):
        policy.predict(None, info=info)
    env.close()


def test_every_environment_bounds_dt_by_one_second(env):
    """One bound of the control period for all (vsenvs.envs.base.check_dt): ActiveSLAM accepted dt = 5 s."""
    env_id, robot = env.spec.id, env.unwrapped.robot_name
    for dt in (1.5, 5.0):
        with pytest.raises(ValueError, match=rf"^dt must be a control period in \(0, 1\] s, got {dt}"):
            gym.make(env_id, robot=robot, dt=dt)
    # the bound itself is accepted (with speeds that keep a metre and a radian per step: the other bound on dt)
    gym.make(env_id, robot=robot, dt=1.0, max_linear_velocity=0.5, max_angular_velocity=0.5).close()
