"""DenseDepth-v0: the dense observer in the rendered textured scene, the evaluation mask, the observability form,
the baselines and a tiny training run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from baselines import make_baseline, play_episode
from baselines.dense import top_direction
from vsenvs.estimators.dense import observability_map
from vsenvs.sim import RENDERERS

ENV_ID = "vsenvs/DenseDepth-v0"


@pytest.fixture(scope="module", params=RENDERERS)
def env(request):
    e = gym.make(ENV_ID, robot="free", renderer=request.param)
    yield e
    e.close()


def _act(env, u):
    return env.unwrapped.twist_to_action(np.asarray(u, dtype=np.float64))


def test_pure_rotation_has_zero_observability_and_leaves_the_estimate_to_transport(env) -> None:
    """Without translation sigma = 0 everywhere: the innovation vanishes, the error stays near its start."""
    _, info = env.reset(seed=0, options={"initial_depth": 2.0})
    inner = env.unwrapped
    np.testing.assert_allclose(inner.observer.zeta, 0.5)
    e0 = info["estimation_error"]
    for _ in range(10):
        _, _, term, _, info = env.step(_act(env, [0, 0, 0, 0.02, -0.03, 0.05]))
        assert not term
        assert info["sigma_min"] == 0.0
        assert np.all(inner.observer.sigma == 0.0)
    assert abs(info["estimation_error"] - e0) < 0.1 * e0


def test_lateral_translation_converges_to_success(env) -> None:
    """Sideways translation at the speed budget with the centring rotation: the masked error falls under 5 %."""
    obs, info = env.reset(seed=3)
    policy = make_baseline("constant-velocity", env, direction=(1.0, 0.0, 0.0))
    errors = [info["estimation_error"]]
    for _ in range(150):
        obs, _, term, trunc, info = env.step(policy.predict(obs, info=info)[0])
        errors.append(info["estimation_error"])
        if term or trunc:
            break
    assert errors[0] > 0.15
    assert info["is_success"] and info["visible"], errors[-5:]
    assert errors[-1] < 0.05


def test_mask_observation_and_info_layout(env) -> None:
    obs, info = env.reset(seed=1)
    inner = env.unwrapped
    g = inner.grid[0] * inner.grid[1]
    assert obs.shape == (3 * g + 6,) and env.observation_space.contains(obs)
    mask = inner.evaluation_mask()
    assert 0.4 < mask.mean() < 0.95 and not mask[:3].any() and not mask[:, -3:].any()
    # no evaluated pixel next to an occlusion edge (a relative depth jump of more than 5 %)
    Z = inner._Z
    jump = np.abs(np.diff(Z, axis=1)) / np.minimum(Z[:, 1:], Z[:, :-1]) > 0.05
    assert jump.any() and not (mask[:, 1:] & jump).any() and not (mask[:, :-1] & jump).any()
    zeta = 1.0 / Z
    expected = np.mean(np.abs(inner.observer.zeta[mask] - zeta[mask]) / zeta[mask])
    assert info["estimation_error"] == pytest.approx(expected)
    assert info["estimate"].shape == info["true_value"].shape == (g,)
    np.testing.assert_allclose(obs[:g], np.minimum(1.0 / info["estimate"], 5.0), rtol=1e-5)
    assert info["centroid"].shape == (2,) and info["centroid_depth"] > 0.3


def test_observability_matrix_is_the_mean_squared_sigma(env) -> None:
    env.reset(seed=2)
    inner = env.unwrapped
    M = inner.observability_matrix()
    gx, gy = inner.observer.gradient
    for v in (np.array([0.1, 0.0, 0.0]), np.array([0.03, -0.05, 0.08])):
        sigma = observability_map(gx, gy, inner.obs_camera, v)
        assert v @ M @ v == pytest.approx(np.mean(sigma**2), rel=1e-9)


def test_bad_arguments_and_options_are_rejected() -> None:
    with pytest.raises(ValueError, match="observer_gain"):
        gym.make(ENV_ID, observer_gain=-1.0)
    with pytest.raises(ValueError, match="measurement must be 'projection'"):
        gym.make(ENV_ID, measurement="image")
    with pytest.raises(ValueError, match="luminance_noise"):
        gym.make(ENV_ID, luminance_noise=-0.1)
    e = gym.make(ENV_ID, robot="free")
    with pytest.raises(ValueError, match="initial_depth"):
        e.reset(seed=0, options={"initial_depth": -1.0})
    with pytest.raises(ValueError, match="points"):
        e.reset(seed=0, options={"points": [[0, 0, 1]]})
    e.close()


def test_top_direction_keeps_its_sign() -> None:
    M = np.diag([1.0, 3.0, 0.5])
    e = top_direction(M, None)
    np.testing.assert_allclose(e, [0, 1, 0])
    np.testing.assert_allclose(top_direction(M, -e), [0, -1, 0])
    M2 = np.outer([0.0, 0.6, 0.8], [0.0, 0.6, 0.8]) + 0.01 * np.eye(3)
    assert top_direction(M2, None)[2] < 0.0  # backwards when it has an optical-axis component


@pytest.mark.parametrize("renderer", RENDERERS)
def test_active_dense_converges_faster_than_constant_velocity(renderer) -> None:
    """On the same seed: active-dense (top eigenvector of M) reaches 5 % before constant-velocity (the suite's
    default passive direction, mostly along the optical axis)."""
    e = gym.make(ENV_ID, robot="free", renderer=renderer)
    times = {}
    for name in ("active-dense", "constant-velocity"):
        policy = make_baseline(name, e)
        info, _ = play_episode(e, policy, 1001)  # to its end: success or the 150-step limit
        times[name] = info["time"] if info["is_success"] else np.inf
    e.close()
    assert np.isfinite(times["active-dense"]) and times["active-dense"] < times["constant-velocity"], times
    with pytest.raises(ValueError, match="does not support"):
        make_baseline("active-dense", gym.make("vsenvs/PointDepth-v0", robot="free"))


def test_trains_with_train_py(tmp_path) -> None:
    from agents.train import TrainArgs, train

    result = train(TrainArgs(env=ENV_ID, timesteps=128, n_envs=1, env_kwargs={"robot": "free"},
                             hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, eval_episodes=1,
                             baselines=["active-dense"], out=str(tmp_path / "run"), progress_bar=False,
                             checkpoint_freq=64))
    assert result.model.num_timesteps == 128
    assert (tmp_path / "run" / "report" / "report.md").is_file()


def test_jump_mask_kernel_equals_differences_and_dilation() -> None:
    # the evaluation mask's depth-jump part, compiled, against the whole-image differences and OpenCV's 5 x 5
    # dilation it replaced (including depths that sit at the 5 % threshold's neighbourhood)
    import cv2

    from vsenvs.envs.dense_depth import _JUMP, _away_from_jumps

    def reference(Z, on, border):
        jump = np.zeros_like(on)
        rel_x = np.abs(np.diff(Z, axis=1)) / np.minimum(Z[:, 1:], Z[:, :-1])
        rel_y = np.abs(np.diff(Z, axis=0)) / np.minimum(Z[1:, :], Z[:-1, :])
        jump[:, 1:] |= rel_x > _JUMP
        jump[:, :-1] |= rel_x > _JUMP
        jump[1:, :] |= rel_y > _JUMP
        jump[:-1, :] |= rel_y > _JUMP
        return border & on & ~(cv2.dilate(jump.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)

    rng = np.random.default_rng(0)
    for k in range(100):
        H, W = (int(n) for n in rng.integers(3, 40, 2))
        Z = 1.0 + rng.random((H, W)) * (0.2 if k % 2 else 0.02)
        Z[rng.random((H, W)) < 0.05] = 10.0
        on, border = rng.random((H, W)) < 0.9, rng.random((H, W)) < 0.9
        out = np.empty_like(on)
        _away_from_jumps(Z, on, border, _JUMP, out)
        assert np.array_equal(out, reference(Z, on, border))
