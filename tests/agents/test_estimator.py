"""``vsenvs fit-estimator`` and the ``learned-estimator`` baseline: a real (tiny) fit writes its run folder, resuming
it ends with the weights of an uninterrupted run, equal seeds give equal weights, the baseline moves exactly as its
law does, the comparison's observer row is the observer mode's own error, and bad arguments raise before anything
is written."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import vsenvs  # noqa: F401  (registers the ids)
from baselines import make_baseline, play_episode
from baselines.learned import load_estimator, motion_part

torch = pytest.importorskip("torch")

from agents.envs import make_env  # noqa: E402
from agents.estimator import CURVE_FILE, DATA_FILE, FitArgs, fit_estimator, main  # noqa: E402

ENV = "vsenvs/PointDepth-v0"
TINY = {"env": ENV, "episodes": 4, "env_kwargs": {"robot": "free"}, "hidden": 8, "batch_size": 2,
        "val_fraction": 0.25, "progress_bar": False, "tensorboard": False}


def _weights(run: Path) -> dict[str, np.ndarray]:
    saved = torch.load(run / "model.pt", weights_only=True)
    return {k: v.numpy() for k, v in saved["state_dict"].items()}


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> Path:
    """A run of 2 epochs (with TensorBoard)."""
    out = tmp_path_factory.mktemp("fit") / "run"
    fit_estimator(FitArgs(**{**TINY, "tensorboard": True}, epochs=2, out=str(out)), command="test")
    return out


def test_a_fit_writes_its_run_folder(fitted: Path) -> None:
    names = {p.name for p in fitted.iterdir()}
    assert {"args.yml", "config.yml", "command.txt", DATA_FILE, "data.yml", "normalisation.yml", "model.pt",
            CURVE_FILE, "checkpoints", "tb"} <= names
    spec = yaml.safe_load((fitted / "data.yml").read_text())
    assert spec["env"] == ENV and spec["env_kwargs"] == {"robot": "free", "estimator": "agent"}
    assert spec["episodes_per_motion"] == {"active-sfm": 2, "constant-velocity": 1, "random": 1}
    with np.load(fitted / DATA_FILE) as z:
        assert z["obs"].shape[2] == spec["observation_size"] == 8
        assert list(z["seed"]) == [100_000, 100_001, 100_002, 100_003]
        # step k's target is the truth at the start of step k: recompute episode 1 (constant-velocity) by hand
        env = make_env(ENV, {"robot": "free", "estimator": "agent"})
        law = make_baseline("constant-velocity", env)
        obs, info = env.reset(seed=100_001)
        observer_mode = gym.make(ENV, robot="free")
        truth = [observer_mode.reset(seed=100_001)[1]["true_value"]]  # after the reset, then after each step
        for k in range(5):
            np.testing.assert_array_equal(z["obs"][1, k], obs)
            action = law.predict(obs, info=info)[0]
            obs, *_, info = env.step(action)
            np.testing.assert_array_equal(z["target"][1, k], info["prediction"]["target"])
            truth.append(observer_mode.step(action[:6])[-1]["true_value"])
            np.testing.assert_allclose(z["target"][1, k], truth[k], rtol=1e-6)  # the truth at the step's start
        observer_mode.close()
        env.close()
    lines = (fitted / CURVE_FILE).read_text().splitlines()
    assert lines[0].startswith("epoch,train_loss,val_loss") and len(lines) == 3
    assert sorted(p.name for p in (fitted / "checkpoints").iterdir()) == ["epoch_0001.pt", "epoch_0002.pt"]
    assert any((fitted / "tb").rglob("events.out.tfevents.*"))


def test_resume_ends_with_the_weights_of_an_uninterrupted_run_and_seeds_decide(fitted: Path, tmp_path) -> None:
    out = tmp_path / "run"
    fit_estimator(FitArgs(**TINY, epochs=1, out=str(out)), command="test")
    fit_estimator(FitArgs(**TINY, epochs=2, out=str(out), resume=True), command="test")
    a, b = _weights(fitted), _weights(out)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert (out / "command.txt").read_text().count("test") == 2
    other = tmp_path / "other"
    fit_estimator(FitArgs(**TINY, epochs=1, out=str(other), seed=1), command="test")
    assert not np.array_equal(_weights(other)["head.weight"], a["head.weight"])


def test_step_by_step_equals_the_whole_sequence(fitted: Path) -> None:
    est = load_estimator(fitted)
    with np.load(fitted / DATA_FILE) as z:
        obs = z["obs"][0, :z["length"][0]]
    whole = est.sequence(obs)
    est.reset()
    steps = np.stack([est.step(o) for o in obs])
    np.testing.assert_allclose(steps, whole, rtol=1e-5)


@pytest.mark.parametrize("motion", ["active-sfm", "constant-velocity", "random"])
def test_the_learned_estimator_moves_as_its_law(fitted: Path, motion: str) -> None:
    """The motion of learned-estimator:motion=M is that of M itself in the agent mode, step for step, bit for bit;
    its prediction is the network's, step by step."""
    motions = {}
    for name in ("law", "learned"):
        env = make_env(ENV, {"robot": "free", "estimator": "agent"})
        policy = make_baseline(motion if name == "law" else f"learned-estimator:model={fitted},motion={motion}", env)
        obs, info = env.reset(seed=7)
        policy.reset(seed=7)
        seq, preds, observations = [], [], []
        for _ in range(25):
            a = policy.predict(obs, info=info)[0]
            seq.append(motion_part(a, env))
            preds.append(env.action(a)["prediction"])
            observations.append(obs)
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
        motions[name] = np.stack(seq)
        env.close()
    np.testing.assert_array_equal(motions["law"], motions["learned"])
    est = load_estimator(fitted)
    want = np.stack([est.step(o) for o in observations])
    np.testing.assert_allclose(np.stack(preds), np.clip(want, 0.0, 10.0), rtol=1e-5)


def test_the_learned_estimator_needs_the_agent_mode_and_a_run_folder(fitted: Path, tmp_path) -> None:
    env = gym.make(ENV, robot="free")
    with pytest.raises(ValueError, match="estimator='agent'"):
        make_baseline(f"learned-estimator:model={fitted}", env)
    agent = make_env(ENV, {"robot": "free", "estimator": "agent"})
    with pytest.raises(ValueError, match=r"^model must be a finished .* has no model.pt"):
        make_baseline(f"learned-estimator:model={tmp_path}", agent)
    with pytest.raises(ValueError, match="^model must be the run folder"):
        make_baseline("learned-estimator", agent)
    with pytest.raises(ValueError, match="^motion must be the spec of an analytic baseline"):
        make_baseline("learned-estimator", agent, model=str(fitted), motion="learned-estimator")
    sphere = make_env("vsenvs/SphereRadius-v0", {"robot": "free", "estimator": "agent"})
    with pytest.raises(ValueError, match="was fitted on vsenvs/PointDepth-v0"):
        make_baseline(f"learned-estimator:model={fitted}", sphere)
    for e in (env, agent, sphere):
        e.close()


def test_without_torch_the_error_names_the_extra(fitted: Path) -> None:
    script = textwrap.dedent(f"""
        import importlib.abc, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name.split('.')[0] == 'torch':
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        import gymnasium as gym, vsenvs
        from baselines import make_baseline
        env = gym.make("{ENV}", robot="free", estimator="agent")
        try:
            make_baseline("learned-estimator", env, model={str(fitted)!r})
        except ValueError as exc:
            print(exc)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert "needs torch" in out.stdout and "vsenvs[train]" in out.stdout, out.stderr[-2000:]


def test_the_comparison_scores_the_observer_as_the_observer_mode(fitted: Path) -> None:
    """The observer's series of eval-estimator at step k is the observer mode's estimation error after step k - 1
    (the reset's at k = 0), under the same law and seed."""
    from agents.estimator_eval import compare_estimators, summarise

    cond = compare_estimators(fitted, "active-sfm", episodes=1, seed=1000)
    env = gym.make(ENV, robot="free")
    law = make_baseline("active-sfm", env)
    obs, info = env.reset(seed=1000)
    want = [info["estimation_error"]]
    for _ in range(len(cond["episodes"][0]["observer"]) - 1):
        obs, _, _, _, info = env.step(law.predict(obs, info=info)[0])
        want.append(info["estimation_error"])
    env.close()
    # to the float32 rounding of info["prediction"]["target"] (ap_gym's dtype): errors below 1e-6 are not resolved
    np.testing.assert_allclose(cond["episodes"][0]["observer"], want, rtol=1e-5, atol=1e-6)
    summary = summarise(cond)
    assert summary["observer"]["success_rate"] == 1.0  # active-sfm converges in about 1.4 s (docs/baselines.md)
    # the success time is the end of the agent-mode episode of active-sfm predicting the observer (vsenvs bench's)
    agent = make_env(ENV, {"robot": "free", "estimator": "agent"})
    last, _ = play_episode(agent, make_baseline("active-sfm", agent), seed=1000)
    agent.close()
    assert last["is_success"] and cond["episodes"][0]["observer_success_time"] == last["time"]


BAD = [
    ({"env": "vsenvs/Nope-v0"}, "Nope"),
    ({"env": "vsenvs/PhotometricServo-v0", "env_kwargs": {}}, "no estimated quantity"),
    ({"motions": "active-sfm,wiggle"}, "unknown motion 'wiggle'"),
    ({"motions": "ibvs"}, "motions: 'ibvs'"),
    ({"episodes": 0}, "^episodes must be an integer >= 1"),
    ({"epochs": 0}, "^epochs must be an integer >= 1"),
    ({"hidden": -3}, "^hidden must be an integer >= 1"),
    ({"batch_size": 0}, "^batch_size must be"),
    ({"learning_rate": 0.0}, "^learning_rate must be"),
    ({"val_fraction": 1.0}, r"^val_fraction must be in \[0, 1\)"),
    ({"episodes": 1, "val_fraction": 0.5}, "^episodes must leave at least one training episode"),
    ({"env_kwargs": {"robot": "free", "estimator": "observer"}}, "estimator must be 'agent'"),
    ({"env_kwargs": {"robot": "free", "obs_mode": "rgb"}}, "obs_mode must be 'features'"),
    ({"env_kwargs": {"robot": "free", "speeed": 1}}, "speeed"),
    ({"resume": True}, "resume needs --out"),
]


@pytest.mark.parametrize(("change", "match"), BAD, ids=[m for _, m in BAD])
def test_bad_arguments_raise_before_anything_is_written(tmp_path, change: dict, match: str) -> None:
    out = tmp_path / "run"
    kwargs = {**TINY, "epochs": 1, "out": None if change.get("resume") else str(out), **change}
    with pytest.raises(ValueError, match=match):
        fit_estimator(FitArgs(**kwargs))
    assert not out.exists()


def test_an_existing_out_needs_resume_and_resume_the_same_arguments(fitted: Path, capsys) -> None:
    before = sorted(p.name for p in fitted.rglob("*"))
    with pytest.raises(ValueError, match="exists and is not empty; use --resume"):
        fit_estimator(FitArgs(**TINY, epochs=2, out=str(fitted)))
    with pytest.raises(ValueError, match=r"resume: the run in .* was made with other arguments \(hidden=8"):
        fit_estimator(FitArgs(**{**TINY, "hidden": 16}, epochs=2, out=str(fitted), resume=True))
    with pytest.raises(SystemExit) as exc:
        main(["--env", "vsenvs/PhotometricServo-v0", "--out", str(fitted / "x")])
    assert exc.value.code == 2 and "no estimated quantity" in capsys.readouterr().err
    assert sorted(p.name for p in fitted.rglob("*")) == before


def test_vsenvs_bench_runs_the_learned_estimator_beside_the_observer(fitted: Path) -> None:
    """The spec of the command line, through the evaluator of ``vsenvs bench``: same seeds, the learned estimator's
    per-step errors are its predictions' (recomputed here from its own step-by-step run)."""
    from agents.evaluate import evaluate

    spec = f"learned-estimator:model={fitted},motion=active-sfm"
    results = evaluate(ENV, ["active-sfm", spec], episodes=1, seed=1000,
                       env_kwargs={"estimator": "agent", "robot": "free"}, progress=False, command="test")
    from agents.estimator_eval import compare_estimators

    rows = {ep["policy"]: ep for ep in results["episodes"]}
    assert set(rows) == {"active-sfm", spec} and rows["active-sfm"]["seed"] == rows[spec]["seed"] == 1000
    assert rows["active-sfm"]["metrics"]["success"]
    # the environment's own score of each step's prediction (the bench's series, after the reset's NaN) is the
    # learned series of eval-estimator on the same seed and motion, for as long as the bench's episode runs
    scored = np.asarray(results["series"][spec]["episodes"][0]["estimation_error"][1:], dtype=np.float64)
    learned = compare_estimators(fitted, "active-sfm", episodes=1, seed=1000)["episodes"][0]["learned"]
    assert len(scored) == rows[spec]["metrics"]["length"] and len(scored) > 20
    np.testing.assert_allclose(scored, learned[:len(scored)], rtol=1e-5, atol=1e-6)


def test_eval_estimator_refuses_bad_arguments_before_writing(fitted: Path, tmp_path, capsys) -> None:
    from agents.estimator_eval import compare_estimators
    from agents.estimator_eval import main as eval_main

    with pytest.raises(ValueError, match="^model must be a finished"):
        compare_estimators(tmp_path)
    with pytest.raises(ValueError, match="^episodes must be an integer >= 1"):
        compare_estimators(fitted, episodes=0)
    with pytest.raises(ValueError, match="^pixel_noise must be"):
        compare_estimators(fitted, pixel_noise=-1.0)
    with pytest.raises(ValueError, match="unknown baseline 'wiggle'"):
        compare_estimators(fitted, motion="wiggle")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x").write_text("")
    with pytest.raises(SystemExit):
        eval_main(["--model", str(fitted), "--out", str(busy)])
    assert "exists and is not empty" in capsys.readouterr().err and sorted(busy.iterdir()) == [busy / "x"]
