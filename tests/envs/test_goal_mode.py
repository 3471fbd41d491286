"""obs_mode="goal": the Dict observation and the vectorised compute_reward of the goal environments (the
gymnasium-robotics / panda-gym convention), with stable-baselines3's HerReplayBuffer."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from vsenvs.registry import ENVS, env_spec

GOAL_IDS = [spec.id for spec in ENVS if spec.goal and spec.version == 1]


def _make(env_id: str, **kwargs):
    robots = env_spec(env_id).robots
    return gym.make(env_id, robot="free" if "free" in robots else robots[0], obs_mode="goal", **kwargs)


def test_the_goal_environments_are_the_reaching_ones():
    assert {env_spec(e).name for e in GOAL_IDS} == {"IBVSReach", "ActiveIBVS", "MobileServo"}


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_checkers_pass_in_goal_mode(env_id: str, reward_type: str) -> None:
    env = _make(env_id, reward_type=reward_type)
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)  # its goal checks: compute_reward of one step and of a batch
    env.close()


def _transitions(env, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray, list[dict], np.ndarray]:
    """(achieved (B, G), desired (B, G), infos, rewards (B,)) of real steps of a slowed-down random policy."""
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(0.3 * env.action_space.sample())
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
        if terminated or truncated:
            obs, info = env.reset()
    return np.array(achieved), np.array(desired), infos, np.array(rewards)


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_compute_reward_equals_the_reward_of_the_step_it_relabels(env_id: str, reward_type: str) -> None:
    env = _make(env_id, reward_type=reward_type)
    inner = env.unwrapped
    achieved, desired, infos, rewards = _transitions(env, 3, 40)
    batch = inner.compute_reward(achieved, desired, np.array(infos, dtype=object))
    assert batch.shape == rewards.shape
    np.testing.assert_array_equal(batch, rewards)  # bit for bit, batched over 40 transitions
    for a, d, info, r in zip(achieved[:5], desired[:5], infos, rewards):
        assert inner.compute_reward(a, d, info) == r == sum(info["reward_terms"].values())
    # relabelled: the goal achieved is the desired one -> the goal term is 0; a goal 0.3 away (by hand)
    free = np.array([i["goal_free_reward"] for i in infos])
    np.testing.assert_array_equal(inner.compute_reward(achieved, achieved, infos), free)
    shifted = achieved.astype(np.float64).copy()
    shifted[:, 0] += 0.3
    expected = free + (-1.0 if reward_type == "sparse" else -inner.reward_weights["task"] * 0.3)
    np.testing.assert_allclose(inner.compute_reward(achieved, shifted, infos), expected, rtol=0, atol=1e-7)
    env.close()


def test_the_achieved_goal_is_the_true_image_and_the_observation_does_not_state_the_goal():
    env = _make("vsenvs/IBVSReach-v1")
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs["desired_goal"], info["desired_features"], atol=1e-7)
    np.testing.assert_allclose(obs["achieved_goal"], info["features"], atol=1e-7)  # no pixel noise: s is exact
    # the observation is IBVSReach's features without s - s*: indices 0..7 and 16..25
    features = gym.make("vsenvs/IBVSReach-v1", robot="free").unwrapped
    f, _ = features.reset(seed=0)
    np.testing.assert_array_equal(obs["observation"], np.concatenate([f[:8], f[16:]]))
    features.close()
    env.close()


def test_bad_goal_arguments_raise_with_the_accepted_values():
    with pytest.raises(ValueError, match="reward_type must be one of 'sparse', 'dense'; got 'shaped'"):
        _make("vsenvs/IBVSReach-v1", reward_type="shaped")
    with pytest.raises(ValueError, match="reward_type applies to obs_mode='goal' only"):
        gym.make("vsenvs/IBVSReach-v1", robot="free", reward_type="sparse")
    with pytest.raises(ValueError, match="needs an environment whose task is a goal.*vsenvs/IBVSReach-v0.*"
                                         "vsenvs/MobileServo-v1.*PointDepthEnv has none"):
        gym.make("vsenvs/PointDepth-v1", robot="free", obs_mode="goal")
    with pytest.raises(ValueError, match="obs_mode must be one of"):
        gym.make("vsenvs/ActiveSLAM-v1", obs_mode="goal")
    env = _make("vsenvs/MobileServo-v1")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="copy_info_dict"):  # HerReplayBuffer's default passes empty infos
        env.unwrapped.compute_reward(obs["achieved_goal"][None], obs["desired_goal"][None], [{}])
    env.close()
    assert not hasattr(gym.make("vsenvs/IBVSReach-v1", robot="free").unwrapped, "compute_reward")


def test_sac_with_her_trains_on_ibvsreach_v1_in_goal_mode():
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer

    torch.set_num_threads(1)
    env = gym.make("vsenvs/IBVSReach-v1", robot="free", obs_mode="goal", reward_type="sparse", max_episode_steps=40)
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future",
                                      "copy_info_dict": True},
                learning_starts=60, batch_size=32, buffer_size=1000, policy_kwargs={"net_arch": [32, 32]}, seed=0)
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=120)
    assert model._n_updates > 0
    assert any(not torch.equal(a, b) for a, b in zip(before, model.actor.parameters()))
    # the buffer's relabelled rewards: the sparse goal term of the relabelled goal, plus 0 or a failure's charge
    samples = model.replay_buffer.sample(256, env=None)
    relabelled = samples.observations["desired_goal"].numpy().astype(np.float64)
    achieved = samples.next_observations["achieved_goal"].numpy().astype(np.float64)
    goal = -(np.linalg.norm(achieved - relabelled, axis=1) >= 0.005).astype(np.float64)
    rest = samples.rewards.numpy().reshape(-1) - goal
    assert np.all((rest == 0.0) | (rest <= -1.0))
    assert np.any(goal == 0.0)  # 'future' relabelling reaches some goals the random policy never targeted
    env.close()
