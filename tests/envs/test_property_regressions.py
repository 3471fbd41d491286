"""The falsifying examples of the property tests (tests/envs/test_properties.py, ``HYPOTHESIS_PROFILE=long``), as
explicit tests: each bad input raises a ValueError naming the argument as the user spelled it, each valid one steps
with finite values."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.geometry import homogeneous, rotation_about


def test_mobile_servo_refuses_a_camera_that_cannot_see_the_start_at_make():
    # 36 px wide: no pixel is 20 px inside the image (the falsifying example, seed 0); the RuntimeError after 100
    # draws named nothing
    with pytest.raises(ValueError, match=r"^camera must see the marker 20 px inside its image"):
        gym.make("vsenvs/MobileServo-v0", camera={"width": 36}, robot="diffdrive")
    with pytest.raises(ValueError, match=r"^camera must see the marker"):
        gym.make("vsenvs/MobileServo-v0", camera={"fov_y_deg": 5.0})  # the post's marker above the image


def test_mobile_servo_refuses_at_reset_a_camera_whose_starts_cannot_be_drawn():
    # 41 px wide: one pixel column 20 px inside, which the grid's central ray (bearing 0) meets; with fx = 5e4 px
    # it spans 2e-5 rad of bearing, 1.6e-5 of the start distribution: no start of seed 0's 1000 draws sees it
    camera = {"fx": 5e4, "fy": 415.692, "cx": 20.0, "cy": 239.5, "width": 41, "height": 480}
    env = gym.make("vsenvs/MobileServo-v0", camera=camera)
    with pytest.raises(ValueError, match=r"^camera sees the marker 20 px inside its image from none of 1000"):
        env.reset(seed=0)
    env.close()


def test_mobile_servo_narrow_camera_still_starts():
    env = gym.make("vsenvs/MobileServo-v0", camera={"width": 60})
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all() and env.unwrapped._meas.visible
    env.close()


@pytest.mark.parametrize("Z0", [1.631761546682554e-32, 0.05, 0.3])
def test_mobile_servo_a_diverging_observer_ends_the_episode_as_a_loss(Z0):
    """A guess far below the true depth (the falsifying example: 1.6e-32 m): driving at the marker, the estimated depth
    reaches the camera before the measurement corrects it (d chi/dt = v_z chi^2 escapes in finite time). The update
    that diverges is not committed and the episode ends as a loss, as in every other environment
    (``info["observer_diverged"]``), instead of raising FloatingPointError out of step()."""
    env = gym.make("vsenvs/MobileServo-v0")
    diverged = 0
    for seed in range(5):
        env.reset(seed=seed, options={"initial_depth": Z0})
        estimates = []
        for _ in range(300):
            obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            assert np.isfinite(obs).all() and np.isfinite(reward)
            assert all(np.isfinite(info[k]).all() for k in ("estimate", "estimation_error", "task_error"))
            estimates.append(info["estimate"])
            if terminated or truncated:
                break
        if info["observer_diverged"]:
            diverged += 1
            assert terminated and not info["visible"] and not info["is_success"]
            assert info["reward_terms"]["visibility"] == -env.unwrapped.reward_weights["visibility"]
            if len(estimates) > 1:  # the diverging update was not committed
                np.testing.assert_array_equal(estimates[-1], estimates[-2])
    assert diverged >= 1  # measured, straight ahead, seeds 0-4: 5 at 1.6e-32 m (first step), 3 at 0.05 m, 1 at 0.3 m
    env.close()


def test_mobile_servo_refuses_an_initial_depth_whose_inverse_overflows():
    env = gym.make("vsenvs/MobileServo-v0")
    env.reset(seed=0)  # gymnasium's passive checker fails on its own bookkeeping when its first reset raises
    for Z0 in (2.2250738585e-313, 0.0, -1.0):
        with pytest.raises(ValueError, match=r"^options\['initial_depth'\] must be > 0 \(m\) with a finite inverse"):
            env.reset(seed=0, options={"initial_depth": Z0})
    env.close()


def test_dense_depth_refuses_a_depth_whose_inverse_overflows():
    env = gym.make("vsenvs/DenseDepth-v0", obs_mode="rgb+features")
    env.reset(seed=0)  # gymnasium's passive checker fails on its own bookkeeping when its first reset raises
    with pytest.raises(ValueError, match=r"^options\['initial_depth'\] must be > 0 with a finite inverse depth"):
        env.reset(seed=0, options={"initial_depth": 2.2250738585e-313})  # 1/Z = inf
    obs, info = env.reset(seed=0, options={"initial_depth": 1e-300})  # tiny, but 1/Z finite: steps
    obs, reward, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert np.isfinite(reward) and all(np.isfinite(v).all() for v in obs.values())
    env.close()


def test_photometric_servo_refuses_a_camera_too_wide_for_the_plane():
    env = gym.make("vsenvs/PhotometricServo-v0", camera={"width": 36}, robot="panda")
    with pytest.raises(ValueError, match=r"^camera sees the plane over 95 % of the image from none of 1000"):
        env.reset(seed=0)
    env.close()


def test_photometric_servo_refuses_a_desired_pose_that_leaves_no_start():
    env = gym.make("vsenvs/PhotometricServo-v0", obs_mode="rgb+features")
    cdMo = homogeneous(rotation_about([0.3, -0.5, 0.8], 0.0), (0.0, 0.25, 1.0))
    with pytest.raises(ValueError, match=r"^options\['cdMo'\] leaves no initial pose"):
        env.reset(seed=0, options={"illumination": 0.0, "cdMo": cdMo})
    env.close()
