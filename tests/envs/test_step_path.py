"""What an environment step does on the Panda: the features step makes no PyBullet call at all (kinematics, observer
and projection are computed outside the simulator), the pixels step exactly one render; and the compiled point
projection agrees with :meth:`PinholeCamera.project`."""

from __future__ import annotations

import sys
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.camera import PinholeCamera
from vsenvs.envs.measure import measure_world_points, project_world_points
from vsenvs.geometry import exp_se3


def _pybullet_calls(fn: Callable[[], None]) -> list[str]:
    """Names of the PyBullet functions called while ``fn`` runs (a profile hook on C calls; nothing is replaced)."""
    calls: list[str] = []

    def hook(frame, event, arg) -> None:
        if event == "c_call" and getattr(arg, "__module__", None) == "pybullet":
            calls.append(arg.__name__)

    sys.setprofile(hook)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return calls


def _steps(env: gym.Env, n: int) -> Callable[[], None]:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(n, 6)).astype(np.float32)

    def run() -> None:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            assert not (terminated or truncated)

    return run


@pytest.mark.parametrize("env_id", ["vsenvs/PointDepth-v0", "vsenvs/IBVSReach-v0", "vsenvs/ActiveIBVS-v0"])
def test_features_step_on_the_panda_makes_no_pybullet_call(env_id: str) -> None:
    env = gym.make(env_id, robot="panda")
    env.reset(seed=3)
    env.step(np.zeros(6, dtype=np.float32))
    assert _pybullet_calls(_steps(env, 10)) == []
    env.close()


@pytest.mark.parametrize("env_id", ["vsenvs/PointDepth-v0", "vsenvs/IBVSReach-v0"])
def test_pixels_step_on_the_panda_makes_one_render(env_id: str) -> None:
    env = gym.make(env_id, robot="panda", obs_mode="rgb")
    env.reset(seed=3)
    env.step(np.zeros(6, dtype=np.float32))  # the first render builds the targets
    assert _pybullet_calls(_steps(env, 10)) == ["getCameraImage"] * 10
    env.close()


def test_the_hook_sees_pybullet_calls() -> None:
    """The check above can fail: a reset (which restores the arm's state and builds targets) is seen."""
    env = gym.make("vsenvs/PointDepth-v0", robot="panda", obs_mode="rgb")
    env.reset(seed=0)
    calls = _pybullet_calls(lambda: (env.reset(seed=1), env.step(np.zeros(6, dtype=np.float32))))
    assert "restoreState" in calls and "getCameraImage" in calls
    env.close()


def test_compiled_projection_agrees_with_the_camera_model() -> None:
    rng = np.random.default_rng(2)
    camera = PinholeCamera.default().scaled(width=160, height=120)
    for _ in range(20):
        wMc = exp_se3(rng.normal(0.0, 0.5, 6))
        cP = np.column_stack([rng.uniform(-0.6, 0.6, (8, 2)), rng.uniform(-0.2, 1.5, 8)])
        wP = cP @ wMc[:3, :3].T + wMc[:3, 3]
        cP_k, xy, uv, visible = project_world_points(camera, np.ascontiguousarray(wP), wMc, 0.0, rng, 2.0)
        proj = camera.project(cP)
        np.testing.assert_allclose(cP_k, cP, atol=1e-12)
        np.testing.assert_allclose(xy, proj.normalized, atol=1e-12)  # NaN where Z <= 0, on both sides
        np.testing.assert_allclose(uv, proj.pixels, atol=1e-9)
        expected = bool(np.all(cP[:, 2] > 0.0) and np.all(camera.in_image(proj.pixels, margin=2.0)))
        assert visible == expected
        centroid = measure_world_points(camera, np.ascontiguousarray(wP), wMc, 0.0, rng, 2.0)[4]
        if visible:
            np.testing.assert_array_equal(centroid, np.add.reduce(xy, axis=0) / len(xy))  # the same sums
        else:
            assert np.all(np.isnan(centroid))
    # the same draws as a noisy projection by hand
    cP = np.array([[0.01, -0.02, 0.6], [0.05, 0.03, 0.7]])
    _, xy, uv, _ = project_world_points(camera, cP, np.eye(4), 0.5, np.random.default_rng(9), 2.0)
    noisy = camera.project(cP).pixels + np.random.default_rng(9).normal(0.0, 0.5, size=(2, 2))
    np.testing.assert_allclose(uv, noisy, atol=1e-12)
    np.testing.assert_allclose(xy, camera.pixel_to_normalized(noisy), atol=1e-12)
