"""IBVSTrack: the moving target, its velocity in info, the success rule at the time limit, determinism, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from baselines import make_baseline
from vsenvs.envs.ibvs_track import AMPLITUDE_RANGE, FREQUENCY_RANGE, SPEED_RANGE, IBVSTrackEnv

ID = "vsenvs/IBVSTrack-v0"


def _run(env, policy, options=None, seed=0):
    obs, info = env.reset(seed=seed, options=options)
    policy.reset()
    infos = [info]
    while True:
        action, _ = policy.predict(obs, info=info)
        obs, reward, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return infos, terminated, truncated


@pytest.mark.parametrize("robot", ["free", "panda"])
@pytest.mark.parametrize("motion", ["constant", "sinusoid"])
def test_target_velocity_in_info_is_the_rate_of_the_target_points(robot, motion):
    env = gym.make(ID, robot=robot, target_motion=motion)
    base = env.unwrapped
    _, info = env.reset(seed=3)
    assert np.allclose(info["features"], info["desired_features"], atol=1e-12)  # the camera starts at the goal
    assert info["target_motion"] == motion
    dt = base.dt
    for _ in range(5):
        wP0 = base._wP.copy()
        v0 = info["target_velocity"]
        _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
        # the world velocity is that of the points, in the target plane; for the sinusoid the chord differs from the
        # mean of the end velocities by at most |A| w^3 dt^2 / 12 <= 1.1e-5 m/s
        rate = (base._wP - wP0) / dt
        expected = 0.5 * (v0 + info["target_velocity"])
        assert np.allclose(rate, expected[None, :], atol=1.2e-5 if motion == "sinusoid" else 1e-12)
        assert abs(float(info["target_velocity"] @ base._wMo[:3, 2])) < 1e-12
        wRc = info["camera_pose"][:3, :3]
        assert np.allclose(info["target_velocity_camera"], wRc.T @ info["target_velocity"], atol=1e-12)
    speed = np.linalg.norm(info["target_velocity"])
    if motion == "constant":
        assert SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]
    else:
        assert speed <= 2 * np.pi * FREQUENCY_RANGE[1] * AMPLITUDE_RANGE[1]
    env.close()


def test_options_set_the_motion_exactly():
    env = gym.make(ID, robot="free")
    _, info = env.reset(seed=0, options={"target_velocity": [0.02, -0.01]})
    assert np.allclose(info["target_velocity_camera"], [0.02, -0.01, 0.0], atol=1e-12)  # o aligned with c at cdMo
    _, info = env.reset(seed=0, options={"target_amplitude": [0.03, 0.0], "target_frequency": 0.2})
    assert info["target_motion"] == "sinusoid"
    assert np.allclose(info["target_velocity_camera"], [0.03 * 2 * np.pi * 0.2, 0.0, 0.0], atol=1e-12)
    _, info = env.reset(seed=0, options={"target_motion": "sinusoid"})
    assert info["target_motion"] == "sinusoid"
    env.close()


def test_success_is_decided_at_the_time_limit_from_the_last_second():
    env = gym.make(ID, robot="free")
    infos, terminated, truncated = _run(env, make_baseline("ibvs-pi:depth=true", env),
                                        options={"target_velocity": [0.02, 0.0]})
    assert truncated and not terminated and len(infos) - 1 == 250
    assert not any(i["is_success"] for i in infos[:-1])
    window = [i["task_error"] for i in infos[-25:]]
    assert infos[-1]["is_success"] == all(e < 0.005 for e in window) and infos[-1]["is_success"]
    # plain IBVS lags the target by V / (lambda Z) = 0.04 per coordinate: never inside the tolerance
    infos, terminated, truncated = _run(env, make_baseline("ibvs:depth=true", env),
                                        options={"target_velocity": [0.02, 0.0]})
    assert truncated and not terminated and not infos[-1]["is_success"]
    env.close()


def test_losing_the_target_terminates():
    env = gym.make(ID, robot="free")
    env.reset(seed=0, options={"target_velocity": [0.05, 0.0]})
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert terminated and not truncated and not info["visible"] and not info["is_success"] and steps < 250
    env.close()


def test_v1_pays_the_success_credit_on_the_last_step():
    env = gym.make("vsenvs/IBVSTrack-v1", robot="free")
    base = env.unwrapped
    infos, terminated, truncated = _run(env, make_baseline("ibvs-feedforward:depth=true,velocity=true", env),
                                        options={"target_velocity": [0.02, 0.01]})
    assert truncated and infos[-1]["is_success"]
    c = base._worst_step_cost()
    assert infos[-1]["reward_terms"]["success"] == pytest.approx(c * 251)
    assert all(i["reward_terms"]["success"] == 0.0 for i in infos[1:-1])
    env.close()


@pytest.mark.parametrize("robot", ["free", "panda"])
def test_equal_seeds_and_actions_give_identical_trajectories(robot):
    runs = []
    for _ in range(2):
        env = gym.make(ID, robot=robot, target_motion="sinusoid", pixel_noise=0.5)
        obs, info = env.reset(seed=7)
        rng = np.random.default_rng(1)
        out = [obs, info["target_velocity"]]
        for _ in range(30):
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, 6).astype(np.float32))
            out += [obs, np.array([reward]), info["camera_pose"], info["target_velocity"]]
        runs.append(out)
        env.close()
    assert all(np.array_equal(a, b) for a, b in zip(*runs))


def test_bad_input_raises_naming_the_argument():
    with pytest.raises(ValueError, match="target_motion"):
        IBVSTrackEnv(robot="free", target_motion="linear")
    env = gym.make(ID, robot="free")
    with pytest.raises(ValueError, match=r"options\['target_velocity'\] moves the target out of the image"):
        env.reset(seed=0, options={"target_velocity": [0.5, 0.0]})
    with pytest.raises(ValueError, match=r"options\['target_velocity'\]"):
        env.reset(seed=0, options={"target_velocity": [0.01, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"options\['target_velocity'\]"):
        env.reset(seed=0, options={"target_velocity": [np.nan, 0.0]})
    with pytest.raises(ValueError, match=r"needs options\['target_frequency'\]"):
        env.reset(seed=0, options={"target_amplitude": [0.03, 0.0]})
    with pytest.raises(ValueError, match=r"options\['target_frequency'\]"):
        env.reset(seed=0, options={"target_amplitude": [0.03, 0.0], "target_frequency": -1.0})
    with pytest.raises(ValueError, match=r"options\['target_amplitude'\] and options\['target_frequency'\] moves"):
        env.reset(seed=0, options={"target_amplitude": [0.4, 0.0], "target_frequency": 0.2})
    with pytest.raises(ValueError, match="target_motion='constant'"):
        env.reset(seed=0, options={"target_motion": "sinusoid", "target_velocity": [0.01, 0.0]})
    with pytest.raises(ValueError, match="exclude each other"):
        env.reset(seed=0, options={"target_velocity": [0.01, 0.0], "target_frequency": 0.2})
    with pytest.raises(ValueError, match=r"options\['target_motion'\]"):
        env.reset(seed=0, options={"target_motion": "circle"})
    env.close()


@pytest.mark.parametrize("renderer", ["pybullet", "raycast"])
def test_the_rendered_markers_follow_the_target(renderer):
    """measurement="image": the markers detected in the rendered image move with the target (0.03 m/s for 0.8 s at
    0.5 m: 0.048 in x), within the detection error of a static target."""
    env = gym.make(ID, robot="free", measurement="image", renderer=renderer)
    base = env.unwrapped
    _, info = env.reset(seed=0, options={"target_velocity": [0.03, 0.0]})
    first = info["features"].copy()
    for _ in range(20):
        _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    cMo = info["cMo"]
    cP = (cMo[:3, :3] @ base.model_points.T).T + cMo[:3, 3]
    assert np.allclose(info["features"], (cP[:, :2] / cP[:, 2:]).reshape(-1), atol=0.01)
    assert np.allclose(info["features"][0::2] - first[0::2], 0.03 * 0.8 / 0.5, atol=0.01)
    env.close()
