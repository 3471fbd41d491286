"""Residual RL over an analytic law, and the pixels track (image observations with a CNN policy)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import baselines
import vsenvs  # noqa: F401 - registers the ids
from agents.benchmark import BenchmarkArgs, run_benchmark
from agents.cli import main as cli_main
from agents.report import load_results
from agents.residual import DEFAULT_SCALE, ErrorGate, ResidualWrapper, parse_algo_spec, residual_action
from agents.train import TrainArgs, resolve_config, train

TINY = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2}
FREE = {"robot": "free"}
SPEC = "ibvs:interaction=current,depth=estimated"


def _episode(env, act, seed):
    obs, info = env.reset(seed=seed)
    observations, rewards = [np.asarray(obs).copy()], []
    while True:
        obs, reward, terminated, truncated, info = env.step(act(obs, info))
        observations.append(np.asarray(obs).copy())
        rewards.append(float(reward))
        if terminated or truncated:
            return np.array(observations), np.array(rewards), bool(info["is_success"])


@pytest.mark.parametrize("spec", [SPEC, "pbvs:pose=estimated"])
def test_zero_residual_replays_the_baseline_episode(spec):
    """With a zero policy the wrapped episode is exactly the baseline's (observations, rewards, success)."""
    plain = gym.make("vsenvs/IBVSReach-v0", **FREE)
    law = baselines.make_baseline(spec, plain)

    def baseline_act(obs, info):
        return law.predict(obs, info=info)[0]

    law.reset(seed=3)
    obs_b, rew_b, ok_b = _episode(plain, baseline_act, seed=3)
    wrapped = ResidualWrapper(gym.make("vsenvs/IBVSReach-v0", **FREE), spec)
    obs_r, rew_r, ok_r = _episode(wrapped, lambda obs, info: np.zeros(6, dtype=np.float32), seed=3)
    assert np.array_equal(obs_r, obs_b) and np.array_equal(rew_r, rew_b) and ok_r == ok_b
    assert len(rew_b) > 5
    plain.close()
    wrapped.close()


def test_residual_action_and_spec_parsing():
    assert np.array_equal(residual_action([0.9, -0.9, 0, 0, 0, 0], [1, -1, 1, 0, 0, 0], 0.25),
                          np.array([1.0, -1.0, 0.25, 0, 0, 0], dtype=np.float32))
    assert parse_algo_spec("PPO") == ("ppo", None)
    assert parse_algo_spec("ppo+ibvs:interaction=mean") == ("ppo", "ibvs:interaction=mean")
    with pytest.raises(ValueError, match="algo"):
        parse_algo_spec("ppo+")
    config = resolve_config(TrainArgs(env="vsenvs/IBVSReach-v0", algo=f"ppo+{SPEC}"))
    assert config.algo == "ppo" and config.residual == SPEC and config.residual_scale == DEFAULT_SCALE
    with pytest.raises(ValueError, match="residual_scale"):
        ResidualWrapper(gym.make("vsenvs/IBVSReach-v0", **FREE), SPEC, scale=0.0)


def test_ppo_plus_ibvs_trains_is_reported_and_evaluates_with_vsenvs_bench(tmp_path):
    """ppo+ibvs in the benchmark (tiny budget): trained through the wrapper, reported like any algorithm; its model
    is a policy spec of vsenvs bench (ppo+ibvs:<model.zip>), and as a plain ppo:<model.zip> it is refused."""
    out = tmp_path / "bench"
    results = run_benchmark(BenchmarkArgs(out=str(out), envs="vsenvs/IBVSReach-v0", algos=f"ppo+{SPEC}", seeds="0",
                                          timesteps=128, episodes=2, env_kwargs=FREE, hyperparams=TINY,
                                          progress=False), command="test")
    (trial,) = results["trials"]
    assert trial["algo"] == f"ppo+{SPEC}" and trial["trained_timesteps"] == 128
    (agg,) = results["aggregates"]
    assert agg["algo"] == f"ppo+{SPEC}" and np.isfinite(agg["iqm"])
    assert f"ppo+{SPEC}" in (out / "report.md").read_text()
    run = out / trial["folder"]
    assert (run / "residual.yml").is_file()
    model = run / "model.zip"
    report = tmp_path / "report"
    assert cli_main(["bench", "--env", "vsenvs/IBVSReach-v0", "--policy", f"ppo+ibvs:{model}", "--policy", SPEC,
                     "--episodes", "2", "--env-kwargs", "robot=free", "--out", str(report), "--no-progress"]) == 0
    rows = load_results(report)["episodes"]
    ours = [r["metrics"]["return"] for r in rows if r["policy"].startswith("ppo+ibvs")]
    assert np.allclose(ours, trial["returns"], rtol=0, atol=1e-9)  # the same episodes as the trial's evaluation
    with pytest.raises(SystemExit):
        cli_main(["bench", "--env", "vsenvs/IBVSReach-v0", "--policy", f"ppo:{model}", "--episodes", "1",
                  "--env-kwargs", "robot=free", "--out", str(tmp_path / "r2"), "--no-progress"])


def test_pixels_track_is_one_flag(tmp_path):
    """obs_mode=rgb selects the CNN policy without VecNormalize; a tiny PPO from pixels trains and evaluates."""
    config = resolve_config(TrainArgs(env_kwargs={"obs_mode": "rgb"}))
    assert config.policy == "CnnPolicy" and config.normalize is None and "net_arch" not in config.policy_kwargs
    both = resolve_config(TrainArgs(env_kwargs={"obs_mode": "both"}))
    assert both.policy == "MultiInputPolicy" and both.normalize["norm_obs_keys"] == ["features"]
    assert resolve_config(TrainArgs()).policy == "MlpPolicy"  # the features track is unchanged
    result = train(TrainArgs(timesteps=64, hyperparams={"n_envs": 1, "n_steps": 32, "batch_size": 32,
                                                        "n_epochs": 1},
                             env_kwargs={"obs_mode": "rgb", "image_size": [36, 36], "robot": "free"},
                             eval_episodes=1, baselines=[], out=str(tmp_path / "run"), progress_bar=False,
                             tensorboard=False))
    assert type(result.model.policy).__name__ == "ActorCriticCnnPolicy"
    assert result.results["policies"][0]["kind"] == "model"


# ---------------------------------------------------------------------------------------------- the gated residual
@pytest.mark.parametrize("env_id", ["vsenvs/IBVSReach-v0", "vsenvs/IBVSReach-v1"])
def test_gated_zero_residual_replays_the_law_and_the_gate_is_one_at_the_start_and_vanishes_at_the_goal(env_id):
    """With a zero policy the gated residual's episode is the law's bit for bit; the gate is 1 at the reset and, at
    the goal, the error's ratio to its start (the law's error shrinks below the tolerance: g < 0.005 / ||e_0||)."""
    spec = "pbvs:pose=estimated"
    plain = gym.make(env_id, **FREE)
    law = baselines.make_baseline(spec, plain)
    law.reset(seed=3)
    obs_b, rew_b, ok_b = _episode(plain, lambda obs, info: law.predict(obs, info=info)[0], seed=3)
    wrapped = ResidualWrapper(gym.make(env_id, **FREE), spec, gate="error", penalty=0.5)
    gates: list[float] = []

    def zero(obs, info):
        if "residual_gate" in info:
            gates.append(info["residual_gate"])
        return np.zeros(6, dtype=np.float32)

    obs_r, rew_r, ok_r = _episode(wrapped, zero, seed=3)
    assert np.array_equal(obs_r, obs_b) and np.array_equal(rew_r, rew_b) and ok_r and ok_b  # no penalty at zero
    e0 = wrapped._gate.e0
    _, info = wrapped.env.reset(seed=3)
    assert e0 == np.linalg.norm(info["features"] - info["desired_features"]) > 0.05
    assert ErrorGate().start(info) == 1.0
    assert gates[0] == 1.0  # the first step's gate is read from the reset's info
    assert gates[-1] < 2 * 0.005 / e0  # the last step started within twice the tolerance (hold of 0.2 s)
    plain.close()
    wrapped.close()


def test_the_gate_scales_the_residual_and_its_penalty():
    """a = clip(a_b + scale g a_p): the applied action and the penalty of one step recomputed by hand."""
    env = ResidualWrapper(gym.make("vsenvs/IBVSReach-v1", **FREE), "pbvs:pose=estimated", gate="error", penalty=2.0)
    obs, info = env.reset(seed=1)
    a_p = np.array([0.5, -0.5, 0.2, 0.0, 0.1, -0.1], dtype=np.float32)
    _, _, _, _, info1 = env.step(np.zeros(6, dtype=np.float32))
    g = np.linalg.norm(info1["features"] - info1["desired_features"]) / env._gate.e0
    _, reward, _, _, info2 = env.step(a_p)
    assert info2["residual_gate"] == pytest.approx(g, rel=1e-12)
    expected = np.clip(info2["baseline_action"] + np.float32(DEFAULT_SCALE * g) * a_p, -1, 1)
    assert np.array_equal(info2["applied_action"], expected)
    assert info2["residual_penalty"] == pytest.approx(-2.0 * np.mean((DEFAULT_SCALE * g * a_p) ** 2), rel=1e-6)
    assert reward == pytest.approx(sum(info2["reward_terms"].values()) + info2["residual_penalty"], rel=1e-12)
    env.close()
    with pytest.raises(ValueError, match="residual_gate must be one of none, error; got 'basin'"):
        ResidualWrapper(gym.make("vsenvs/IBVSReach-v1", **FREE), "pbvs:pose=estimated", gate="basin")
    with pytest.raises(ValueError, match="residual_penalty must be a number >= 0"):
        ResidualWrapper(gym.make("vsenvs/IBVSReach-v1", **FREE), "pbvs:pose=estimated", penalty=-1.0)
    estimation = ResidualWrapper(gym.make("vsenvs/PointDepth-v1", **FREE), "active-sfm", gate="error")
    with pytest.raises(ValueError, match="features and desired_features of one shape"):
        estimation.reset(seed=0)
    estimation.close()


def test_the_gated_residual_trains_from_a_zero_output_layer_and_evaluates_with_its_gate(tmp_path):
    """ppo+pbvs with residual_gate=error: config.yml and residual.yml record the gate, the untrained model's mean
    residual is 0, and vsenvs bench replays the run's evaluation episodes with the same gate; the default residual's
    files keep their v0 form."""
    spec = "pbvs:pose=estimated"
    hp = dict(TINY, residual_gate="error", residual_penalty=0.1)
    config = resolve_config(TrainArgs(env="vsenvs/IBVSReach-v1", algo=f"ppo+{spec}", hyperparams=hp))
    assert (config.residual_gate, config.residual_penalty) == ("error", 0.1)
    plain = resolve_config(TrainArgs(env="vsenvs/IBVSReach-v0", algo=f"ppo+{spec}")).as_yaml_data()
    assert "residual_gate" not in plain and "residual_penalty" not in plain
    with pytest.raises(ValueError, match="apply to a residual algorithm"):
        resolve_config(TrainArgs(env="vsenvs/IBVSReach-v1", algo="ppo", hyperparams={"residual_gate": "error"}))
    result = train(TrainArgs(env="vsenvs/IBVSReach-v1", algo=f"ppo+{spec}", timesteps=128, hyperparams=hp,
                             env_kwargs=FREE, eval_episodes=1, baselines=[spec], out=str(tmp_path / "run"),
                             progress_bar=False, tensorboard=False))
    assert (tmp_path / "run" / "residual.yml").read_text().splitlines()[-1] == "gate: error"
    report = tmp_path / "report"
    assert cli_main(["bench", "--env", "vsenvs/IBVSReach-v1", "--policy", f"ppo+pbvs:{result.model_path}",
                     "--episodes", "1", "--env-kwargs", "robot=free", "--out", str(report), "--no-progress"]) == 0
    ours = [r["metrics"]["return"] for r in load_results(report)["episodes"] if r["policy"].startswith("ppo+pbvs")]
    trial = [r["metrics"]["return"] for r in result.results["episodes"] if r["policy"].startswith("ppo+pbvs")]
    assert np.allclose(ours, trial, rtol=0, atol=1e-9)


def test_zero_output_layer_makes_the_mean_action_zero():
    from stable_baselines3 import PPO

    from agents.residual import zero_output_layer

    env = gym.make("vsenvs/IBVSReach-v1", **FREE)
    model = PPO("MlpPolicy", env, seed=0, n_steps=64, batch_size=64)
    zero_output_layer(model)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(action, np.zeros(6, dtype=np.float32))
    env.close()
