"""Property-based tests (hypothesis) of every v0 environment of vsenvs.ENV_IDS: constructor arguments drawn from their
documented domains and from just outside them, random reset options, random actions (NaN, inf, huge values, wrong
shapes and dtypes).

The property: either a ValueError / TypeError / RuntimeError whose message names the argument, or a sound step:
the observation finite and inside the observation space, the reward finite and equal to the sum of
``info["reward_terms"]``, and the info values of ``FINITE_INFO_KEYS`` finite.

The examples come from the hypothesis profile of tests/conftest.py (``HYPOTHESIS_PROFILE``: ``ci`` by default,
``slow``, ``long``). Environments are expensive to build: the reset-option and action properties reuse one
environment per id (reset with a fixed seed at the start of every example); only the constructor property builds
new ones (a third of the profile's examples).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vsenvs.envs.base import MEASUREMENTS, OBS_MODES, VisualServoEnv
from vsenvs.registry import ROBOTS, env_spec, ids_of_version

#: Info values that every step reports finite (``features`` and ``centroid`` are NaN by design when lost).
FINITE_INFO_KEYS = ("task_error", "estimation_error", "estimate", "true_value", "sigma_min", "camera_pose",
                    "camera_velocity", "time")
ERRORS = (ValueError, TypeError, RuntimeError)
N = settings.default.max_examples


def _finite(value: Any) -> bool:
    arr = np.asarray(value)
    return arr.dtype.kind not in "fc" or bool(np.isfinite(arr).all())


def assert_sound(env: gym.Env, obs: Any, reward: float | None, info: dict) -> None:
    """The property of a step (``reward`` None after a reset)."""
    parts = obs.values() if isinstance(obs, dict) else [obs]
    assert all(_finite(part) for part in parts), "observation not finite"
    assert env.observation_space.contains(obs), "observation outside the observation space"
    terms = info["reward_terms"]
    assert all(math.isfinite(v) for v in terms.values()), terms
    if reward is not None:
        assert math.isfinite(reward)
        assert reward == pytest.approx(sum(terms.values()), rel=1e-12, abs=1e-12)
    for key in FINITE_INFO_KEYS:
        assert key in info, key
        assert _finite(info[key]), f"info[{key!r}] = {info[key]!r}"


def assert_names(exc: BaseException, *names: str) -> None:
    message = str(exc)
    assert any(name in message for name in names), f"{type(exc).__name__}({message!r}) does not name {names}"


# ---------------------------------------------------------------------------------------------------- strategies
_non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
_numbers = st.one_of(st.floats(-1.0, 2.0), st.floats(1e-4, 0.3), _non_finite, st.sampled_from([0.0, 1e9, -1e-9]),
                     st.integers(-2, 3), st.sampled_from(["0.1", None, True, [0.1]]))


def _camera() -> st.SearchStrategy:
    fov = st.dictionaries(st.sampled_from(["width", "height", "fov_y_deg"]),
                          st.one_of(st.integers(-10, 800), st.floats(-10.0, 200.0), _non_finite), min_size=1)
    intrinsics = st.fixed_dictionaries({"fx": st.floats(-10.0, 900.0), "fy": st.floats(1.0, 900.0),
                                        "cx": st.floats(-100.0, 400.0), "cy": st.floats(-100.0, 400.0),
                                        "width": st.integers(-1, 700), "height": st.one_of(st.integers(1, 500),
                                                                                            st.floats(1.0, 500.0))})
    return st.one_of(st.none(), fov, intrinsics, st.just({"focal": 500.0}), st.just("default"))


_size_item = st.one_of(st.integers(-1, 200), st.floats(30.0, 130.0), st.sampled_from([84.7, 84.0, True, "84"]))

#: Each constructor argument of the base class and what to draw for it (valid and just outside the domain).
ARGUMENTS: dict[str, st.SearchStrategy] = {
    "robot": st.sampled_from([*ROBOTS, "Panda", "ur5", "", None, 3]),
    "dt": _numbers,
    "obs_mode": st.sampled_from([*OBS_MODES, "pixels", "RGB", None]),
    "measurement": st.sampled_from([*MEASUREMENTS, "proj", None]),
    "pixel_noise": _numbers,
    "max_linear_velocity": _numbers,
    "max_angular_velocity": _numbers,
    "reward_weights": st.dictionaries(st.sampled_from([*VisualServoEnv.default_reward_weights, "typo", "task_error"]),
                                      _numbers, max_size=3),
    "image_size": st.one_of(st.lists(_size_item, min_size=1, max_size=3).map(tuple), st.just((84.7, 84.2))),
    "camera": _camera(),
}
#: Words a message may use to name an argument (a camera dict is checked field by field).
NAMES = {"camera": ("camera", "fx", "fy", "cx", "cy", "width", "height", "fov_y_deg"),
         "reward_weights": ("reward_weights",), "image_size": ("image_size",), "dt": ("dt",)}


def _action(n: int) -> st.SearchStrategy:
    """Actions for an environment whose actions have ``n`` entries (6: a camera twist; 2: a wheeled base)."""
    special = st.one_of(st.floats(-1.0, 1.0), _non_finite, st.sampled_from([1e300, -1e300, 1e6, 3.0, -0.0]))
    good_shape = st.builds(_cast, st.lists(special, min_size=n, max_size=n),
                           st.sampled_from([np.float64, np.float32, np.int64, np.bool_, np.float16]))
    bad_shape = hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=7).filter(
        lambda s: s != (n,)), elements=st.floats(-1.0, 1.0))
    other = st.sampled_from([None, "forward", [0.1] * n, [0.1] * (n - 1), [[0.0] * n], {"v": 1}, 0.5,
                             np.array(["a"] * n), np.array([object()] * n, dtype=object)])
    return st.one_of(good_shape, bad_shape, other)


def _cast(values: list, dtype: type) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        return np.array(values).astype(dtype)


def _option_values() -> st.SearchStrategy:
    arrays = hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=5),
                        elements=st.one_of(st.floats(-2.0, 2.0), _non_finite))
    poses = st.builds(lambda a, t: _pose(a, t), st.floats(-3.0, 3.0),
                      st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.5, 1.5)))
    return st.one_of(arrays, poses, st.floats(-1.0, 3.0), _non_finite, st.sampled_from([None, "x", [1.0, 2.0], {}]))


def _pose(angle: float, t: tuple) -> np.ndarray:
    from vsenvs.geometry import homogeneous, rotation_about

    return homogeneous(rotation_about([0.3, -0.5, 0.8], angle), t)


# ---------------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=ids_of_version(0))  # the -v1 ids share the classes
def env_id(request) -> str:
    return request.param


@pytest.fixture(scope="module")
def shared_env(env_id):
    """One environment per id for the reset and action properties: the Panda, features and image."""
    env = gym.make(env_id, obs_mode="rgb+features")
    # Gymnasium's PassiveEnvChecker checks the first reset and step only; when that first reset raises, its first
    # step fails on its own bookkeeping (TypeError). One sound reset and step first keeps it out of the property.
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    yield env
    env.close()


def _steps(env: gym.Env, rng: np.random.Generator, n: int) -> None:
    for _ in range(n):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        assert_sound(env, obs, float(reward), info)
        if terminated or truncated:
            return


# ---------------------------------------------------------------------------------------------------- properties
@given(data=st.data())
@settings(max_examples=max(3, N // 3))
def test_constructor_arguments(env_id, data):
    robots = getattr(env_spec(env_id), "robots", ROBOTS)  # the robots this environment accepts
    name = data.draw(st.sampled_from(sorted(ARGUMENTS)), label="argument")
    strategy = st.sampled_from([*robots, *ARGUMENTS["robot"].elements]) if name == "robot" else ARGUMENTS[name]
    kwargs = {name: data.draw(strategy, label=name)}
    if name != "robot":
        kwargs["robot"] = data.draw(st.sampled_from(robots), label="robot")
    if name not in ("obs_mode", "image_size", "camera") and name != "measurement":
        kwargs.setdefault("obs_mode", "features")
    try:
        env = gym.make(env_id, **kwargs)
    except ERRORS as exc:
        assert_names(exc, *NAMES.get(name, (name,)))
        return
    try:
        try:  # an argument the constructor cannot judge alone (a camera too small for the target) fails here
            obs, info = env.reset(seed=data.draw(st.integers(0, 2**16), label="seed"))
        except ERRORS as exc:
            assert_names(exc, *NAMES.get(name, (name,)))
            return
        assert_sound(env, obs, None, info)
        _steps(env, np.random.default_rng(0), 3)
    finally:
        env.close()


@given(options=st.dictionaries(st.one_of(st.sampled_from(["points", "cMo", "radius", "center", "typo"]),
                                         st.text(max_size=4)), _option_values(), max_size=3),
       use_accepted=st.booleans(), data=st.data())
def test_reset_options(shared_env, options, use_accepted, data):
    accepted = shared_env.unwrapped.reset_options
    if use_accepted and accepted:  # values drawn for the keys this environment documents
        keys = data.draw(st.lists(st.sampled_from(accepted), unique=True, max_size=len(accepted)), label="keys")
        options = {key: data.draw(_option_values(), label=key) for key in keys}
    try:
        obs, info = shared_env.reset(seed=0, options=options)
    except ERRORS as exc:
        assert_names(exc, "options")
        shared_env.reset(seed=0)  # still usable
        return
    assert all(key in accepted for key in options)
    assert_sound(shared_env, obs, None, info)
    _steps(shared_env, np.random.default_rng(1), 3)


@given(data=st.data())
def test_actions(shared_env, data):
    shape = shared_env.action_space.shape
    actions = data.draw(st.lists(_action(shape[0]), min_size=1, max_size=4), label="actions")
    shared_env.reset(seed=0)
    for action in actions:
        try:
            obs, reward, terminated, truncated, info = shared_env.step(action)
        except ERRORS as exc:
            assert_names(exc, "action")
            continue
        a = np.asarray(action, dtype=np.float64)
        assert a.shape == shape and np.isfinite(a).all(), f"accepted {action!r}"
        assert_sound(shared_env, obs, float(reward), info)
        # The speed budget: the free camera realises the twist exactly; the Panda integrates joint velocities over
        # dt, so the twist read back from its poses differs by the curvature of the step (measured up to 1.04e-4
        # relative at full speed with a full turn rate, HYPOTHESIS_PROFILE=long).
        # (A camera on a wheeled base ahead of its axle moves faster than the base when it turns: no such bound.)
        if shape == (6,):
            assert np.linalg.norm(info["camera_velocity"][:3]) <= shared_env.unwrapped.max_linear_velocity * (1 + 1e-3)
        if terminated or truncated:
            shared_env.reset(seed=0)
