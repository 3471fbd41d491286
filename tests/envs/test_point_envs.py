"""Physics of PointDepth-v0, IBVSReach-v0 and ActiveIBVS-v0 checked against the ground truth in info."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.envs.ibvs_reach import DEFAULT_CDMO
from vsenvs.geometry import exp_so3
from vsenvs.sim import RENDERERS


def _twist_action(env, u: np.ndarray) -> np.ndarray:
    return env.unwrapped.twist_to_action(np.asarray(u, dtype=np.float64))


def test_pure_rotation_leaves_depth_error_unchanged_and_sigma_zero() -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free")
    _, info = env.reset(seed=0, options={"points": [[0.05, -0.03, 0.7]], "initial_depths": [1.4]})
    e0 = info["estimation_error"]
    assert e0 == pytest.approx(0.5)  # chi_hat = chi / 2
    for _ in range(25):
        _, _, term, _, info = env.step(_twist_action(env, [0, 0, 0, 0.05, -0.1, 0.2]))
        assert not term
        assert info["sigma_min"] == pytest.approx(0.0, abs=1e-15)
    assert info["estimation_error"] == pytest.approx(e0, rel=1e-6)
    env.close()


def test_translation_along_the_ray_is_unobservable() -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free")
    P = np.array([0.1, -0.05, 0.8])
    _, info = env.reset(seed=0, options={"points": [P], "initial_depths": [0.5]})
    gap0 = info["depth_estimates"] - info["depths"]
    v = 0.05 * P / np.linalg.norm(P)
    for _ in range(20):
        _, _, _, _, info = env.step(_twist_action(env, [*v, 0, 0, 0]))
        assert info["sigma_min"] == pytest.approx(0.0, abs=1e-12)
    # Without correction Z-hat and Z both decrease at v_z: the depth error itself is left exactly as it was
    # (the relative error grows as Z shrinks).
    np.testing.assert_allclose(info["depth_estimates"] - info["depths"], gap0, rtol=1e-6)
    assert info["depths"][0] < P[2] - 0.03
    env.close()


def test_lateral_translation_drives_depth_error_to_success() -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free")
    _, info = env.reset(seed=0, options={"points": [[0.0, 0.0, 0.7]], "initial_depths": [1.4]})
    errors = [info["estimation_error"]]
    for _ in range(100):
        _, _, term, _, info = env.step(_twist_action(env, [0.1, 0, 0, 0, 0, 0]))
        errors.append(info["estimation_error"])
        if term:
            break
    assert info["is_success"]
    assert errors[-1] < env.unwrapped.estimation_tolerance
    # The observability of a point under lateral motion: sigma^2 = |A v|^2 with A = [[-1, 0, x], [0, -1, y]].
    x, y = info["features"]
    v = info["camera_velocity"][:3]
    A = np.array([[-1.0, 0.0, x], [0.0, -1.0, y]])
    assert info["sigma_min"] == pytest.approx(float(np.sum((A @ v) ** 2)), rel=1e-9)
    env.close()


def test_ekf_observer_converges_too() -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free", observer="ekf")
    _, info = env.reset(seed=0, options={"points": [[0.05, 0.02, 0.6]], "initial_depths": [1.0]})
    for _ in range(150):
        _, _, term, _, info = env.step(_twist_action(env, [0.1, 0, 0, 0, 0, 0]))
        if term:
            break
    assert info["estimation_error"] < 0.05
    env.close()


def test_ibvs_reach_error_is_zero_at_the_desired_pose() -> None:
    env = gym.make("vsenvs/IBVSReach-v0", robot="free")
    _, info = env.reset(seed=0, options={"cMo": DEFAULT_CDMO, "cdMo": DEFAULT_CDMO})
    assert info["task_error"] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(info["features"], info["desired_features"], atol=1e-12)
    np.testing.assert_allclose(info["cMo"], DEFAULT_CDMO, atol=1e-12)
    np.testing.assert_allclose(info["depths"], 0.5, atol=1e-12)
    env.close()


def test_ibvs_reach_task_error_is_the_norm_of_the_stacked_error() -> None:
    env = gym.make("vsenvs/IBVSReach-v0", robot="free")
    _, info = env.reset(seed=4)
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([0.3, -0.2, 0.1, 0.1, 0.0, -0.2], dtype=np.float32))
    e = info["features"] - info["desired_features"]
    assert info["task_error"] == pytest.approx(float(np.linalg.norm(e)), rel=1e-12)
    env.close()


@pytest.mark.parametrize("env_id", ["vsenvs/PointDepth-v0", "vsenvs/IBVSReach-v0"])
@pytest.mark.parametrize("robot", ["free", "panda"])
@pytest.mark.parametrize("renderer", RENDERERS)
def test_image_measurement_agrees_with_projection_within_a_pixel(env_id: str, robot: str, renderer: str) -> None:
    env_p = gym.make(env_id, robot=robot, measurement="projection")
    env_i = gym.make(env_id, robot=robot, measurement="image", renderer=renderer)
    cam = env_p.unwrapped.camera
    for seed in range(3):
        _, ip = env_p.reset(seed=seed)
        _, ii = env_i.reset(seed=seed)
        for _ in range(3):
            a = np.array([0.2, 0.1, 0.0, 0.05, -0.05, 0.1], dtype=np.float32)
            _, _, _, _, ip = env_p.step(a)
            _, _, _, _, ii = env_i.step(a)
        assert ii["visible"]
        up = cam.normalized_to_pixel(ip["features"].reshape(-1, 2))
        ui = cam.normalized_to_pixel(ii["features"].reshape(-1, 2))
        assert np.max(np.linalg.norm(up - ui, axis=1)) < 1.0
    env_p.close()
    env_i.close()


def test_active_ibvs_needs_both_errors_for_success() -> None:
    env = gym.make("vsenvs/ActiveIBVS-v0", robot="free")
    _, info = env.reset(seed=0, options={"cMo": DEFAULT_CDMO, "initial_depths": [0.9] * 4})
    for _ in range(10):
        _, _, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert info["task_error"] < env.unwrapped.task_tolerance
    assert not info["is_success"] and not term  # the depths are still wrong and nothing excites them
    assert info["reward_terms"]["estimation"] < 0.0
    env.close()


def test_losing_the_point_terminates_with_failure() -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free", max_angular_velocity=2.0)
    env.reset(seed=0)
    for _ in range(50):
        _, reward, term, _, info = env.step(np.array([0, 0, 0, 0, 1.0, 0], dtype=np.float32))
        if term:
            break
    assert term and not info["visible"] and not info["is_success"]
    assert info["reward_terms"]["visibility"] == -env.unwrapped.reward_weights["visibility"]
    env.close()


@pytest.mark.parametrize("options, match", [
    ({"points": [[0.0, 0.0, -1.0]]}, "points"),
    ({"points": [[0.0, 0.0]]}, "points"),
    ({"initial_depths": [-1.0]}, "initial_depths"),
])
def test_bad_reset_options_name_the_option(options: dict, match: str) -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    env.close()


def test_bad_pose_option_raises() -> None:
    env = gym.make("vsenvs/IBVSReach-v0", robot="free")
    bad = np.eye(4)
    bad[:3, :3] = 2.0 * exp_so3(np.array([0.1, 0.0, 0.0]))
    with pytest.raises(ValueError, match="cMo"):
        env.reset(seed=0, options={"cMo": bad})
    env.close()


def test_initial_factor_is_log_uniform_on_both_sides_with_the_documented_draws() -> None:
    from vsenvs.envs import point_depth
    from vsenvs.envs.observers import draw_initial_factor

    # it lives with the observers; the public name of point_depth (in its __all__) is the same function
    assert point_depth.draw_initial_factor is draw_initial_factor and "draw_initial_factor" in point_depth.__all__
    for seed in range(50):
        rng, ref = np.random.default_rng(seed), np.random.default_rng(seed)
        f = draw_initial_factor(rng, 5)
        mag = np.exp(ref.uniform(np.log(1.25), np.log(2.0), size=5))
        np.testing.assert_array_equal(f, mag ** ref.choice(np.array([-1.0, 1.0]), size=5))
        assert rng.random() == ref.random()  # the same amount of the stream used
    f = draw_initial_factor(np.random.default_rng(0), 20000)
    logf = np.log(f)
    assert np.all((np.abs(logf) >= np.log(1.25) - 1e-12) & (np.abs(logf) <= np.log(2.0) + 1e-12))
    assert abs(np.mean(f > 1.0) - 0.5) < 0.02
