"""ap_gym sees the agent-estimation mode as an active-perception environment (its own loss and target space), and its
regression log wrapper and vector wrappers run over it with the environment's own figures."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

ap_gym = pytest.importorskip("ap_gym")
vsenvs_ap = pytest.importorskip("vsenvs.ap")


@pytest.mark.parametrize("env_id", ["vsenvs-ap/PointDepth-v0", "vsenvs-ap/SphereRadius-v0"])
def test_recognised_with_its_own_loss_and_target_space(env_id: str) -> None:
    env = ap_gym.make(env_id, robot="free")
    assert not isinstance(env, ap_gym.PseudoActivePerceptionWrapper)
    assert isinstance(env.loss_fn, vsenvs_ap.EstimationLoss)
    base = env.unwrapped
    assert base.estimator == "agent"
    assert env.prediction_target_space == base.prediction_target_space
    assert isinstance(env.action_space, ap_gym.ActivePerceptionActionSpace)
    assert env.action_space["prediction"] == base.action_space["prediction"]
    env.close()


@pytest.mark.parametrize("env_id", ["vsenvs-ap/PointDepth-v0", "vsenvs-ap/SphereRadius-v0"])
def test_regression_log_wrapper_metrics_equal_ours(env_id: str) -> None:
    """An episode of a constant motion predicting the observer's estimate: ap_gym's episode metrics (the loss's
    estimation error, the Euclidean distance and the MSE of target - prediction) recomputed from our infos."""
    env = ap_gym.ActiveRegressionLogWrapper(ap_gym.make(env_id, robot="free"))
    _, info = env.reset(seed=4)
    errors, distances, squares, rewards = [], [], [], []
    while True:  # to the episode's end (success or the time limit), where the wrapper reports
        prediction = info["observer_estimate"].astype(np.float32)
        action = {"action": np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32), "prediction": prediction}
        _, reward, terminated, truncated, info = env.step(action)
        residual = info["prediction"]["target"] - prediction
        errors.append(info["estimation_error"])
        distances.append(np.linalg.norm(residual))
        squares.append(np.mean(residual ** 2))
        rewards.append((reward, info["base_reward"] - float(info["prediction"]["loss"])))
        if terminated or truncated:
            break
    env.close()
    scalar = info["stats"]["scalar"]
    assert scalar["avg_estimation_error"] == pytest.approx(np.mean(errors), rel=1e-6)
    assert scalar["final_estimation_error"] == pytest.approx(errors[-1], rel=1e-6)
    assert scalar["avg_euclidean_distance"] == pytest.approx(np.mean(distances), rel=1e-5)
    assert scalar["avg_mse"] == pytest.approx(np.mean(squares), rel=1e-5)
    for reward, rebuilt in rewards:  # ap_gym's reward = base_reward - loss is our reward
        assert reward == pytest.approx(rebuilt, abs=1e-5)


def test_vector_wrappers_run_and_keep_the_loss() -> None:
    vec = ap_gym.make_vec("vsenvs-ap/SphereRadius-v0", num_envs=2, vectorization_mode="sync", robot="free")
    assert isinstance(vec.loss_fn, vsenvs_ap.EstimationLoss)
    env = ap_gym.ActiveRegressionVectorLogWrapper(vec)
    _, info = env.reset(seed=0)
    action = env.action_space.sample()
    action["prediction"] = info["prediction"]["target"].astype(np.float32)  # the truth: loss 0
    _, reward, _, _, info = env.step(action)
    np.testing.assert_allclose(info["prediction"]["loss"], 0.0, atol=1e-6)
    np.testing.assert_allclose(reward, info["base_reward"], atol=1e-6)
    env.close()


def test_ap_ids_refuse_the_observer_mode() -> None:
    with pytest.raises(ValueError, match="estimator='agent'"):
        gym.make("vsenvs-ap/PointDepth-v0", estimator="observer")
