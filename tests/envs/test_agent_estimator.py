"""The agent-estimation mode (``estimator="agent"``): the prediction is scored with the observer mode's error measure,
the observer still runs beside it, and bad predictions raise.

The consistency check: an episode of the environment's first default law in the observer mode, then the same seed and
the same motions in the agent mode with the prediction of step k set to the observer's estimate at the end of step
k - 1 (``info["observer_estimate"]``; at step 1 the reset's). Each step's prediction is scored against the truth at
the start of the step, so the agent mode's estimation terms of steps 2, 3, ... equal the observer mode's of steps
1, 2, ... bit for bit, and the observer itself runs unchanged (its error in the agent mode's info equals the observer
mode's estimation error at every step).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vsenvs  # noqa: F401  (registers the ids)
from baselines import make_baseline
from vsenvs.registry import ENVS, env_spec
from vsenvs.wrappers import FlatPrediction, flat_if_agent

#: the v0 ids with an estimated quantity the agent can predict
AGENT_IDS = tuple(s.id for s in ENVS if s.version == 0 and s.predicts)
STEPS = 30


def _observer_episode(env_id: str, seed: int) -> tuple[list, list, list, list]:
    """Actions, infos and observations of an observer-mode episode under the first default law (at most STEPS)."""
    env = gym.make(env_id, robot="free") if "free" in env_spec(env_id).robots else gym.make(env_id)
    law = make_baseline(env_spec(env_id).baselines[0], env)
    obs, info = env.reset(seed=seed)
    law.reset(seed=seed)
    actions, infos, observations = [], [info], [obs]
    for _ in range(STEPS):
        a = law.predict(obs, info=info)[0]
        obs, _, terminated, truncated, info = env.step(a)
        actions.append(a)
        infos.append(info)
        observations.append(obs)
        if terminated or truncated:
            break
    columns = env.unwrapped._estimate_columns()
    env.close()
    return actions, infos, observations, columns


@pytest.mark.parametrize("env_id", AGENT_IDS)
def test_agent_predicting_the_observer_earns_the_observer_terms(env_id: str) -> None:
    actions, ref, ref_obs, columns = _observer_episode(env_id, seed=3)
    kwargs = {"robot": "free"} if "free" in env_spec(env_id).robots else {}
    env = gym.make(env_id, estimator="agent", **kwargs)
    obs, info = env.reset(seed=3)
    keep = np.setdiff1d(np.arange(ref_obs[0].shape[0]), columns)
    extra = env.unwrapped._agent_extra_space.shape[0]  # measurements the observer mode states no column of
    np.testing.assert_array_equal(obs[:obs.shape[0] - extra], ref_obs[0][keep])
    assert np.isnan(info["estimation_error"]) and np.all(np.isnan(info["estimate"]))
    np.testing.assert_array_equal(info["prediction"]["target"], np.float32(ref[0]["true_value"]))
    names = env.unwrapped.estimation_term_names  # the terms that score the estimate; the others do not depend on it
    exact = type(env.unwrapped).__name__ != "VisualInertialCalibEnv"  # VI: the theta-u round trip of the rotation
    dense = type(env.unwrapped).__name__ == "DenseDepthEnv"
    for k, a in enumerate(actions, start=1):
        prediction = info["observer_estimate"]
        obs, _, terminated, truncated, info = env.step({"action": a, "prediction": prediction})
        # the observer is the observer mode's, the observation its measured columns
        assert info["observer_error"] == ref[k]["estimation_error"]
        np.testing.assert_array_equal(info["observer_estimate"], ref[k]["estimate"])
        np.testing.assert_array_equal(obs[:obs.shape[0] - extra], ref_obs[k][keep])
        # the prediction of step k (the observer's estimate after step k - 1) scores the observer's step k - 1
        if k >= 2:
            want = env.unwrapped._estimate_error(ref[k - 1]["estimate"], ref[k - 1]["true_value"])
            assert info["estimation_error"] == want if exact else info["estimation_error"] == pytest.approx(want)
            if dense:  # a grid: the observer's grid under the grid measure, beside the observer's own error
                assert ref[k - 1]["estimation_error"] != want
                w = env.unwrapped.reward_weights["estimation"]
                assert info["reward_terms"]["estimation"] == -w * min(want, 2.0)
            else:
                assert want == ref[k - 1]["estimation_error"] if exact else pytest.approx(
                    ref[k - 1]["estimation_error"], rel=1e-9) == want
                for name in names:
                    got, expected = info["reward_terms"][name], ref[k - 1]["reward_terms"][name]
                    assert got == expected if exact else got == pytest.approx(expected, rel=1e-9, abs=1e-12), k
        for name, value in info["reward_terms"].items():
            if name not in names and name != "success":
                assert value == ref[k]["reward_terms"][name], (k, name)
        loss = sum(-info["reward_terms"][n] for n in names)
        assert float(info["prediction"]["loss"]) == pytest.approx(loss, rel=1e-6, abs=1e-7)
        assert info["base_reward"] == pytest.approx(sum(info["reward_terms"].values()) + loss, abs=1e-6)
        if terminated or truncated or k == len(actions):
            break
    env.close()


def test_loss_fn_is_the_estimation_cost() -> None:
    env = gym.make("vsenvs/PointDepth-v0", estimator="agent", robot="free", n_points=3)
    _, info = env.reset(seed=0)
    u = env.unwrapped
    target = info["prediction"]["target"].astype(np.float64)
    pred = target * np.array([1.1, 0.8, 1.0])
    # mean relative error (0.1 + 0.2 + 0) / 3, weight 1
    assert float(u.loss_fn(pred, target)) == pytest.approx(0.1, rel=1e-6)
    batch = np.stack([pred, target, 4 * target])
    np.testing.assert_allclose(u.loss_fn(batch, np.stack([target] * 3), batch_shape=(3,)), [0.1, 0.0, 2.0],
                               rtol=1e-6)
    assert u.prediction_space.shape == (3,) and u.prediction_target_space.shape == (3,)
    env.close()


def test_success_is_decided_by_the_prediction() -> None:
    """The true value predicted from the first step on: the estimation error is 0 and the episode succeeds after the
    hold time (0.2 s = 5 steps) although the observer has not converged."""
    env = gym.make("vsenvs/PointDepth-v0", estimator="agent", robot="free")
    _, info = env.reset(seed=1)
    steps = 0
    while steps < 20:
        a = {"action": np.zeros(6, np.float32), "prediction": info["prediction"]["target"]}
        _, _, terminated, _, info = env.step(a)
        steps += 1
        assert info["estimation_error"] < 1e-6
        if terminated:
            break
    assert info["is_success"] and steps == 5
    assert info["observer_error"] > 0.02  # a camera at rest does not excite the observer
    env.close()


# ---------------------------------------------------------------------- bad input
def test_bad_predictions_raise_naming_the_prediction_space() -> None:
    env = gym.make("vsenvs/SphereRadius-v0", estimator="agent", robot="free")
    env.reset(seed=0)
    motion = np.zeros(6, np.float32)
    for bad in (np.zeros(2), np.array([np.nan]), np.array([np.inf]), "x"):
        with pytest.raises(ValueError, match="prediction"):
            env.step({"action": motion, "prediction": bad})
    with pytest.raises(ValueError, match="'action'.*'prediction'"):
        env.step(motion)
    with pytest.raises(ValueError, match="'action'.*'prediction'"):
        env.step({"action": motion})
    env.close()


def test_unknown_estimator_lists_the_accepted() -> None:
    with pytest.raises(ValueError, match="estimator must be one of 'observer', 'agent'"):
        gym.make("vsenvs/PointDepth-v0", estimator="network")


def test_agent_without_an_estimated_quantity_names_those_with_one() -> None:
    with pytest.raises(ValueError, match="PointDepth-v0.*SphereRadius-v0") as err:
        gym.make("vsenvs/PhotometricServo-v0", estimator="agent", robot="free")
    assert "PhotometricServo" in str(err.value) and "estimator must be 'observer'" in str(err.value)


def test_agent_mode_refuses_the_goal_observation_and_the_batched_env() -> None:
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make("vsenvs/IBVSReach-v0", estimator="agent", obs_mode="goal")
    with pytest.raises(ValueError, match="estimator must be one of 'observer'"):
        vsenvs.make_vec("vsenvs/PointDepth-v0", 2, estimator="agent")


# ---------------------------------------------------------------------- the flat action
def test_flat_prediction_maps_onto_the_prediction_space_and_back() -> None:
    env = FlatPrediction(gym.make("vsenvs/PointDepth-v0", estimator="agent", robot="free", n_points=2))
    assert env.action_space.shape == (8,) and env.action_space.low.min() == -1.0
    low, high = env.env.action_space["prediction"].low, env.env.action_space["prediction"].high
    flat = env.flatten(np.full(6, 0.5), np.array([2.5, 7.5]))
    d = env.action(flat)
    np.testing.assert_allclose(d["prediction"], [2.5, 7.5], rtol=1e-6)
    np.testing.assert_array_equal(d["action"], np.full(6, 0.5, np.float32))
    np.testing.assert_allclose(env.action(np.concatenate([np.zeros(6), [-1.0, 1.0]]))["prediction"],
                               [low[0], high[1]])
    with pytest.raises(ValueError, match="finite"):
        env.action(np.full(8, np.nan))
    with pytest.raises(ValueError, match="FlatPrediction needs"):
        FlatPrediction(gym.make("vsenvs/PointDepth-v0", robot="free"))
    plain = gym.make("vsenvs/PointDepth-v0", robot="free")
    assert flat_if_agent(plain) is plain
    env.close()


def test_a_law_with_the_observer_prediction_through_the_flat_action() -> None:
    """The active law in the agent mode, predicting the observer's estimate through the flat Box: the estimation
    error of step k is the observer's of step k - 1 within the float32 rounding of the flat action."""
    env = flat_if_agent(gym.make("vsenvs/PointDepth-v0", estimator="agent", robot="free"))
    law = make_baseline("active-sfm", env)
    obs, info = env.reset(seed=5)
    law.reset(seed=5)
    previous = None
    for _ in range(40):
        a = law.predict(obs, info=info)[0]
        assert a.shape == (7,) and a.dtype == np.float32
        obs, _, terminated, truncated, info = env.step(a)
        if previous is not None:
            assert info["estimation_error"] == pytest.approx(previous, rel=1e-4, abs=1e-6)
        previous = info["observer_error"]
        if terminated or truncated:
            break
    env.close()


def test_an_off_policy_learner_trains_with_prediction(tmp_path) -> None:
    """SAC on estimator=agent through train.py (FlatPrediction around each copy): a real tiny run, its model acting
    in the flat Box of the motion and the prediction."""
    from agents.train import TrainArgs, train

    result = train(TrainArgs(env="vsenvs/SphereRadius-v0", algo="sac", timesteps=200, seed=0,
                             env_kwargs={"robot": "free", "estimator": "agent"},
                             hyperparams={"learning_starts": 50, "batch_size": 32, "buffer_size": 1000},
                             out=str(tmp_path / "run"), eval_episodes=1, baselines=[], progress_bar=False))
    assert result.model.num_timesteps == 200
    assert result.model.action_space.shape == (7,)  # the twist (6) then 1/R (1)


# ---------------------------------------------------------------------- property

_PROPERTY_ENVS = {}


def _property_env(env_id: str) -> gym.Env:
    if env_id not in _PROPERTY_ENVS:
        kwargs = {"robot": "free"} if "free" in env_spec(env_id).robots else {}
        _PROPERTY_ENVS[env_id] = gym.make(env_id, estimator="agent", **kwargs)
    return _PROPERTY_ENVS[env_id]


@settings(deadline=None)
@given(env_id=st.sampled_from([i for i in AGENT_IDS if i != "vsenvs/DenseDepth-v0"]),
       seed=st.integers(0, 2**16), steps=st.integers(1, 6), data=st.data())
def test_any_prediction_is_scored_by_the_loss_and_the_reward_is_base_minus_loss(env_id, seed, steps, data) -> None:
    """Random motions and predictions anywhere in the prediction space: the step's loss is loss_fn of its prediction
    and target, the reward is base_reward - loss, and the estimation error is the loss's metric."""
    env = _property_env(env_id)
    space = env.unwrapped.action_space
    _, info = env.reset(seed=seed)
    for _ in range(steps):
        motion = np.asarray(data.draw(st.lists(st.floats(-1, 1), min_size=space["action"].shape[0],
                                               max_size=space["action"].shape[0])), dtype=np.float32)
        low, high = space["prediction"].low, space["prediction"].high
        z = np.asarray(data.draw(st.lists(st.floats(0, 1), min_size=low.size, max_size=low.size)))
        prediction = (low + z * (high - low)).astype(np.float32)
        _, reward, terminated, truncated, info = env.step({"action": motion, "prediction": prediction})
        target = info["prediction"]["target"]
        loss = float(env.unwrapped.loss_fn(prediction, target))
        assert float(info["prediction"]["loss"]) == pytest.approx(loss, rel=1e-5, abs=1e-6)
        assert reward == pytest.approx(info["base_reward"] - float(info["prediction"]["loss"]), abs=1e-5)
        assert float(info["prediction"]["metrics"]["estimation_error"]) == pytest.approx(
            info["estimation_error"], rel=1e-6)
        np.testing.assert_array_equal(info["estimate"], prediction.astype(np.float64))
        if terminated or truncated:
            break
