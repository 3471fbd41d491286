"""The batched vector environment against gymnasium's SyncVectorEnv of the same environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from vsenvs.vector import make_vec, to_sb3

CASES = [("vsenvs/PointDepth-v0", {}), ("vsenvs/PointDepth-v0", {"pixel_noise": 0.5, "n_points": 3}),
         ("vsenvs/IBVSReach-v0", {"pixel_noise": 0.5}), ("vsenvs/ActiveIBVS-v0", {})]


@pytest.mark.parametrize("env_id, kwargs", CASES)
@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_trajectories_equal_sync_vector_env(env_id: str, kwargs: dict, mode: str) -> None:
    n = 8
    batched = make_vec(env_id, num_envs=n, autoreset_mode=mode, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(env_id, robot="free", **kwargs)] * n,
                                    autoreset_mode={"next_step": gym.vector.AutoresetMode.NEXT_STEP,
                                                    "same_step": gym.vector.AutoresetMode.SAME_STEP}[mode])
    ob, ib = batched.reset(seed=11)
    os_, is_ = sync.reset(seed=11)
    np.testing.assert_array_equal(ob, os_)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(250):
        a = rng.uniform(-1, 1, size=(n, 6)).astype(np.float32)
        a[:, 3:] *= 0.2  # keep the points in view long enough for episodes to end in success or time limit
        rb = batched.step(a)
        rs = sync.step(a)
        # The copies run the single env's kernels: equal bit for bit, but the effort term (an einsum over the
        # batch against the single env's dot product, 1e-17).
        np.testing.assert_array_equal(rb[0], rs[0])
        np.testing.assert_allclose(rb[1], rs[1], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(rb[2], rs[2])
        np.testing.assert_array_equal(rb[3], rs[3])
        for key in ("estimation_error", "sigma_min", "is_success", "visible", "task_error"):
            np.testing.assert_array_equal(rb[4][key], rs[4][key], err_msg=key)
        if mode == "same_step" and "final_obs" in rs[4]:
            done = rs[4]["_final_obs"]
            np.testing.assert_array_equal(rb[4]["_final_obs"], done)
            np.testing.assert_array_equal(rb[4]["final_obs"][done], np.stack(rs[4]["final_obs"][done]))
        ends += int(np.sum(rb[2] | rb[3]))
    assert ends > 5  # the comparison went through autoresets
    batched.close()
    sync.close()


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="vsenvs/PointDepth-v0"):
        make_vec("vsenvs/SphereRadius-v0", num_envs=2)
    with pytest.raises(ValueError, match="'free'"):
        make_vec("vsenvs/PointDepth-v0", num_envs=2, robot="panda")
    with pytest.raises(ValueError, match="num_envs"):
        make_vec("vsenvs/PointDepth-v0", num_envs=0)
    with pytest.raises(ValueError, match="obs_mode"):
        make_vec("vsenvs/PointDepth-v0", num_envs=2, obs_mode="rgb")
    venv = make_vec("vsenvs/PointDepth-v0", num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 6\)"):
        venv.step(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.full((2, 6), np.nan))


def test_sb3_adapter_trains_ppo_for_real() -> None:
    from stable_baselines3 import PPO

    venv = to_sb3(make_vec("vsenvs/PointDepth-v0", num_envs=16, autoreset_mode="same_step"))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (16, 6)
    venv.close()
