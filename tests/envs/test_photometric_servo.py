"""PhotometricServo-v0: the desired image, the reward terms, the illumination model, the photometric law's
convergence from a displaced start (raw and normalised intensities), the oracle, options and bad input, training."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from baselines import make_baseline
from vsenvs.envs.photometric_servo import DEFAULT_CDMO, GRID, coarse_grid, pose_error
from vsenvs.geometry import exp_so3, homogeneous, inverse
from vsenvs.sim import RENDERERS

#: The camera displaced by 2 cm sideways and 1 degree about a tilted axis from its desired pose.
DISPLACED = inverse(homogeneous(exp_so3(np.radians(1.0) * np.array([0.6, 0.8, 0.0])), [0.02, 0.0, 0.0])) @ DEFAULT_CDMO


def make(**kwargs):
    return gym.make("vsenvs/PhotometricServo-v0", robot=kwargs.pop("robot", "free"), **kwargs)


def run(env, policy, options, steps=300):
    obs, info = env.reset(seed=0, options=options)
    policy.reset()
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy.predict(obs, info=info)[0])
        if terminated or truncated:
            break
    return info


@pytest.fixture(scope="module", params=RENDERERS)
def env(request):
    e = make(renderer=request.param)
    yield e
    e.close()


def test_at_the_desired_pose_the_image_is_the_desired_image_and_the_episode_succeeds(env):
    obs, info = env.reset(seed=0, options={"cMo": DEFAULT_CDMO})
    base = env.unwrapped
    assert info["image"].shape == (120, 160) and info["desired_image"].shape == (120, 160)
    np.testing.assert_array_equal(info["image"], info["desired_image"])
    assert info["task_error"] == 0.0 and np.allclose(info["pose_error"], 0.0, atol=1e-6)
    assert obs.shape == (2 * GRID[0] * GRID[1] + 6,) and np.all(obs[:192] == 0.0)
    np.testing.assert_allclose(info["features"], coarse_grid(info["image"]).reshape(-1))
    assert 0.3 < info["desired_image"].std() / 40.0 < 1.5  # the texture is in view
    assert info["coverage"] == 1.0 and base.border == 5
    for k in range(5):
        obs, reward, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
        assert terminated == (k == 4) and info["is_success"] == (k == 4)


def test_reward_terms_are_the_documented_ones(env):
    _, info = env.reset(seed=3)
    a = np.array([0.2, -0.1, 0.0, 0.3, 0.0, -0.2], dtype=np.float32)
    _, reward, _, _, info = env.step(a)
    terms = info["reward_terms"]
    b = env.unwrapped.border
    err = np.abs(info["image"] - info["desired_image"])[b:-b, b:-b].mean() / 255.0
    t, r = pose_error(info["cMo"], info["cdMo"])
    assert terms["task"] == pytest.approx(-err) and info["task_error"] == pytest.approx(err)
    assert terms["pose"] == pytest.approx(-(t / 0.1 + r / 10.0))
    assert terms["effort"] == pytest.approx(-0.01 * float(a.astype(np.float64) @ a) / 6.0)
    assert terms["visibility"] == 0.0 and reward == sum(terms.values())
    np.testing.assert_allclose(info["pose_error"], [t, r])


def test_initial_displacement_is_within_the_documented_bounds():
    e = make(initial_displacement=(0.05, 4.0))
    for seed in range(20):
        _, info = e.reset(seed=seed)
        t, r = info["pose_error"]
        assert t <= 0.05 + 1e-9 and r <= 4.0 + 1e-9 and info["coverage"] >= 0.95
    e.close()


def test_illumination_is_an_affine_change_of_the_current_image_only(env):
    _, ref = env.reset(seed=0, options={"cMo": DISPLACED})
    _, info = env.reset(seed=0, options={"cMo": DISPLACED, "illumination": (0.7, 20.0)})
    np.testing.assert_allclose(info["image"], np.clip(0.7 * ref["image"] + 20.0, 0, 255))
    np.testing.assert_array_equal(info["desired_image"], ref["desired_image"])
    np.testing.assert_array_equal(info["illumination"], [0.7, 20.0])
    e = make(illumination={"gain": (0.5, 0.6), "offset": (10.0, 11.0)})
    _, info = e.reset(seed=1)
    a, b = info["illumination"]
    assert 0.5 <= a <= 0.6 and 10.0 <= b <= 11.0
    e.close()


def test_photometric_vs_converges_from_a_displaced_start(env):
    """ViSP's law (lambda = 30, mu = 0.01 then 1e-4 after 90 iterations, L at the desired image, Z = 1 m) from
    2 cm and 1 degree away: within 1 mm and 0.1 degree (measured: success after about 100 steps)."""
    info = run(env, make_baseline("photometric-vs", env), {"cMo": DISPLACED})
    assert info["is_success"], info["pose_error"]
    assert info["pose_error"][0] < 1e-3 and info["pose_error"][1] < 0.1


def test_normalised_law_converges_under_an_illumination_change(env):
    options = {"cMo": DISPLACED, "illumination": (0.75, 25.0)}
    info = run(env, make_baseline("photometric-vs:normalized=true", env), options)
    assert info["is_success"], info["pose_error"]
    raw = run(env, make_baseline("photometric-vs", env), options, steps=150)
    assert not raw["is_success"]


def test_photometric_vs_with_the_current_interaction_matrix_converges(env):
    info = run(env, make_baseline("photometric-vs:interaction=current", env), {"cMo": DISPLACED})
    assert info["is_success"], info["pose_error"]


def test_pbvs_oracle_converges(env):
    policy = make_baseline("pbvs:pose=true", env)
    assert policy.oracle
    info = run(env, policy, {"cMo": DISPLACED})
    assert info["is_success"]
    with pytest.raises(ValueError, match="model_points"):
        make_baseline("pbvs:pose=estimated", env)


def test_losing_the_plane_fails_the_episode(env):
    env.reset(seed=0)
    for _ in range(300):
        _, reward, terminated, _, info = env.step(np.array([1, 0, 0, 0, 0, 0], dtype=np.float32))
        if terminated:
            break
    assert terminated and not info["visible"] and info["coverage"] < 0.5
    assert info["reward_terms"]["visibility"] == -50.0 and not info["is_success"]


def test_camera_feature_size_and_panda():
    e = make(camera={"width": 200, "height": 150, "fov_y_deg": 20.0}, feature_size=None, obs_mode="rgb+features")
    obs, info = e.reset(seed=0)
    assert info["image"].shape == (150, 200) and obs["rgb"].shape == (84, 84, 3)
    assert e.unwrapped.feature_camera == e.unwrapped.camera
    e.close()
    e = make(robot="panda", feature_size=(60, 80))
    obs, info = e.reset(seed=0)
    assert info["image"].shape == (60, 80) and e.unwrapped.border == 3
    for _ in range(3):
        obs, _, _, _, info = e.step(np.zeros(6, dtype=np.float32))
    assert np.isfinite(obs).all()
    e.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"measurement": "projection"}, "measurement must be 'image'"),
    ({"feature_size": (20, 30)}, "feature_size"),
    ({"border": 2}, "border"),
    ({"border": 60}, "border"),
    ({"illumination": {"gain": (0.0, 1.0)}}, "gain"),
    ({"illumination": {"offset": (5.0, 1.0)}}, "offset"),
    ({"illumination": {"contrast": (1, 2)}}, "illumination"),
    ({"initial_displacement": (-0.01, 1.0)}, "initial_displacement"),
    ({"texture_seed": -1}, "texture_seed"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(**kwargs)


@pytest.mark.parametrize("options, match", [
    ({"illumination": (0.0, 1.0)}, "illumination"),
    ({"illumination": (1.0,)}, "illumination"),
    ({"cMo": np.zeros((4, 4))}, "cMo"),
    ({"cdMo": np.eye(3)}, "cdMo"),
    ({"points": np.zeros((4, 3))}, "points"),
])
def test_bad_options(env, options, match):
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_bad_baseline_arguments(env):
    for spec, match in (("photometric-vs:interaction=mean", "interaction"), ("photometric-vs:gain=0", "gain"),
                        ("photometric-vs:normalized=3", "normalized"), ("photometric-vs:method=canny", "method"),
                        ("photometric-vs:switch_iteration=-1", "switch_iteration")):
        with pytest.raises(ValueError, match=match):
            make_baseline(spec, env)


def test_trainable_by_train_py(tmp_path):
    from agents.train import TrainArgs, train

    run_dir = tmp_path / "run"
    result = train(TrainArgs(env="vsenvs/PhotometricServo-v0", timesteps=64, n_envs=1,
                             hyperparams={"n_steps": 32, "batch_size": 32, "n_epochs": 1}, eval_episodes=1,
                             baselines=["photometric-vs"], env_kwargs={"robot": "free", "feature_size": [60, 80]},
                             out=str(run_dir), progress_bar=False, checkpoint_freq=64, tensorboard=False),
                   command="train.py --test")
    assert result.model.num_timesteps == 64
    assert (run_dir / "report" / "report.md").is_file()
    assert "photometric-vs" in (run_dir / "report" / "report.md").read_text()


def test_record_and_bench_run_the_baselines(tmp_path):
    from agents.cli import main

    out = tmp_path / "ep.gif"
    assert main(["record", "--env", "vsenvs/PhotometricServo-v0", "--policy", "photometric-vs:normalized=true",
                 "--seed", "0", "--out", str(out), "--max-steps", "2", "--scale", "0.25",
                 "--env-kwargs", "robot=free", "feature_size=[60, 80]"]) == 0
    assert out.is_file()
    assert main(["bench", "--env", "vsenvs/PhotometricServo-v0", "--policy", "photometric-vs", "--policy",
                 "pbvs:pose=true", "--episodes", "1", "--out", str(tmp_path / "bench"), "--no-progress",
                 "--env-kwargs", "robot=free", "feature_size=[60, 80]", "initial_displacement=[0.01, 0.5]"]) == 0
    assert "photometric-vs" in (tmp_path / "bench" / "report.md").read_text()
