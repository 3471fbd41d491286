"""``vsenvs tune``: bad input refused before anything is written, a 2-trial serial search through the benchmark's
trial runner (real PPO training), a search killed after its first trial and resumed equal to an uninterrupted one,
and 2 workers on a local Ray (in a loopback-only network namespace) equal to the serial search."""

from __future__ import annotations

import csv
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml
from netns import ROOT, requires_netns, run_isolated

from agents.tune import SPACE_DIR, TuneArgs, load_space, plan_tune, run_tune

pytest.importorskip("optuna")

#: A space small enough for the default run (every point trains in a few seconds).
SPACE = {"default": {"learning_rate": {"type": "float", "low": 1.0e-4, "high": 1.0e-3, "log": True},
                     "gamma": {"type": "categorical", "choices": [0.9, 0.99]},
                     "policy_kwargs.net_arch": {"type": "categorical", "choices": {"tiny": [16], "small": [32, 32]}}}}
HP = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2}
HP_ARGS = ["--hyperparams", *[f"{k}={v}" for k, v in HP.items()]]


def _space(folder: Path, data: object = None) -> Path:
    path = folder / "space.yml"
    path.write_text(yaml.safe_dump(SPACE if data is None else data, sort_keys=False), encoding="utf-8")
    return path


def _args(out: Path, space_file: Path, **change) -> TuneArgs:
    kw = {"env": "vsenvs/PointDepth-v0", "algo": "ppo", "trials": 2, "timesteps": 256, "episodes": 2,
          "space": str(space_file), "hyperparams": dict(HP), "out": str(out), "progress": False}
    kw.update(change)
    return TuneArgs(**kw)


def _cli_args(out: Path, space: Path, trials: int = 2) -> list[str]:
    return ["tune", "--env", "vsenvs/PointDepth-v0", "--algo", "ppo", "--trials", str(trials), "--timesteps", "256",
            "--episodes", "2", "--space", str(space), *HP_ARGS, "--out", str(out), "--no-progress"]


def _table(out: Path) -> list[list[str]]:
    with open(out / "trials.csv", encoding="utf-8") as fh:
        return list(csv.reader(fh))


@pytest.fixture(scope="module")
def serial_two(tmp_path_factory):
    """The 2-trial serial search, once for the module."""
    folder = tmp_path_factory.mktemp("tune")
    out = folder / "serial"
    run_tune(_args(out, _space(folder)), command="test")
    return out


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(("change", "space", "needle"), [
    ({"algo": "a2c"}, None, "algo must be one of"),
    ({"env": "vsenvs/Nope-v0"}, None, "env must be one of"),
    ({"env": None}, None, "--env is required"),
    ({"timesteps": None}, None, "--timesteps is required"),
    ({"trials": 0}, None, "--trials must be an integer >= 1"),
    ({"timesteps": 0}, None, "--timesteps must be an integer >= 1"),
    ({"workers": 0}, None, "--workers must be an integer >= 1"),
    ({"episodes": 0}, None, "--episodes must be an integer >= 1"),
    ({"trials": 2.5}, None, "--trials must be an integer >= 1"),
    ({"address": f"127.0.0.1:{_closed_port()}"}, None, "no Ray cluster reachable"),
    ({}, "default: {learning_rate: {type: float, low: 1e-4", "is not valid YAML"),
    ({}, {"default": {"n_stepz": {"type": "categorical", "choices": [64]}}}, "no argument 'n_stepz'"),
    ({}, {"default": {"learning_rate": {"type": "uniform", "low": 0.1, "high": 0.2}}}, "type: float, int or"),
    ({}, {"default": {"learning_rate": {"type": "float", "low": 0.1, "high": 0.1}}}, "bounds low < high"),
    ({}, {"default": {"learning_rate": {"type": "float", "low": 0.0, "high": 0.1, "log": True}}}, "log needs low > 0"),
    ({}, {"default": {"n_steps": {"type": "int", "low": 32, "high": 64.5}}}, "needs int bounds"),
    ({}, {"default": {"gamma": {"type": "categorical", "choices": []}}}, "at least one"),
    ({}, {"default": {"policy_kwargs.net_arch": {"type": "categorical", "choices": [[16], [32]]}}},
     "choices: {name: value}"),
    ({}, {"default": {"gamma": {"type": "categorical", "choices": [0.9], "low": 1}}}, "takes choices, type"),
    ({}, {"default": {"policy_kwargs.activation_fn": {"type": "categorical", "choices": ["tanh", "swish"]}}},
     "activation_fn must be one of"),
    ({}, {"vsenvs/PointDepth-v0": {}}, "has no parameters"),
    ({}, {"default": {"policy_kwargs": {"type": "categorical", "choices": {"a": {"net_arch": [16]}}},
                      "policy_kwargs.net_arch": {"type": "categorical", "choices": {"b": [8]}}}}, "overlap"),
    ({}, ["learning_rate"], "must map 'default'"),
    ({"space": "/nonexistent/space.yml"}, None, "does not exist"),
])
def test_bad_input_fails_before_anything_is_written(tmp_path, change, space, needle):
    if isinstance(space, str):
        path = tmp_path / "space.yml"
        path.write_text(space, encoding="utf-8")
    else:
        path = _space(tmp_path, space)
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=None) as err:
        run_tune(_args(out, path, **change), command="test")
    assert needle in str(err.value)
    assert not out.exists()


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    from agents.cli import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--env", "vsenvs/PointDepth-v0", "--algo", "nope", "--timesteps", "256", "--out", str(out)])
    assert exc.value.code == 2
    assert "algo must be one of" in capsys.readouterr().err
    assert not out.exists()


def test_every_default_space_parses_and_is_accepted_by_its_algorithm(tmp_path):
    """Each agents/hyperparams/tune/<algo>.yml: every choice and both bounds of every range resolve with the
    algorithm's hyperparameter file (plan_tune checks them), nothing written."""
    algos = sorted(p.stem for p in SPACE_DIR.glob("*.yml"))
    assert {"ppo", "sac", "td3"} <= set(algos)
    for algo in algos:
        space = load_space(SPACE_DIR / f"{algo}.yml", "vsenvs/PointDepth-v0")
        assert space and all(p.name for p in space)
        plan = plan_tune(TuneArgs(env="vsenvs/PointDepth-v0", algo=algo, timesteps=256, out=str(tmp_path / algo)))
        assert [p.name for p in plan.space] == [p.name for p in space]
        assert not (tmp_path / algo).exists()


def test_two_trial_serial_search_writes_the_table_and_the_best_entry(serial_two):
    header, *rows = _table(serial_two)
    assert header == ["number", "state", "value", "learning_rate", "gamma", "policy_kwargs.net_arch"]
    assert [r[:2] for r in rows] == [["0", "COMPLETE"], ["1", "COMPLETE"]]
    markers = [json.loads((serial_two / f"trials/trial_{n:04d}/trial.json").read_text()) for n in (0, 1)]
    for row, marker in zip(rows, markers):
        assert float(row[2]) == marker["mean_return"]  # the objective is the trial's mean evaluation return
        assert len(marker["returns"]) == 2 and marker["trained_timesteps"] >= 256
        assert 1e-4 <= float(row[3]) <= 1e-3 and float(row[4]) in (0.9, 0.99) and row[5] in ("tiny", "small")
        # the trial trained with the sample (its run folder's resolved configuration)
        config = yaml.safe_load((serial_two / f"trials/trial_{int(row[0]):04d}/config.yml").read_text())
        assert config["algo_kwargs"]["learning_rate"] == float(row[3])
        assert config["algo_kwargs"]["gamma"] == float(row[4])
        assert config["policy_kwargs"]["net_arch"] == {"tiny": [16], "small": [32, 32]}[row[5]]
        assert config["algo_kwargs"]["n_steps"] == 64 and config["n_envs"] == 2  # the fixed --hyperparams
    best_row = max(rows, key=lambda r: float(r[2]))
    best = yaml.safe_load((serial_two / "best.yml").read_text())
    entry = best["vsenvs/PointDepth-v0"]
    assert entry["learning_rate"] == float(best_row[3]) and entry["gamma"] == float(best_row[4])
    assert entry["policy_kwargs"]["net_arch"] == {"tiny": [16], "small": [32, 32]}[best_row[5]]
    assert entry["n_timesteps"] == 256 and entry["n_steps"] == 64
    md = (serial_two / "trials.md").read_text()
    assert all(f"| {r[0]} | {r[1]} | {r[2]} |" in md for r in rows)


def test_a_search_folder_without_resume_or_with_other_settings_is_refused(tmp_path, serial_two):
    before = (serial_two / "trials.csv").read_bytes()
    space = _space(tmp_path)
    with pytest.raises(ValueError, match="continue it with --resume"):
        plan_tune(_args(serial_two, space))
    with pytest.raises(ValueError, match="other settings"):
        plan_tune(_args(serial_two, space, resume=True, seed=1))
    assert (serial_two / "trials.csv").read_bytes() == before


def _kill_after_first_trial(argv: list[str], out: Path, env: dict | None = None, timeout: float = 300) -> None:
    """Start ``argv`` in a session of its own, SIGKILL the whole session as soon as the table shows one finished
    trial."""
    proc = subprocess.Popen(argv, cwd=str(ROOT), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.time() + timeout
    try:
        while time.time() < deadline and proc.poll() is None:
            path = out / "trials.csv"
            if path.is_file() and "COMPLETE" in path.read_text(encoding="utf-8"):
                break
            time.sleep(0.05)
        assert proc.poll() is None, f"the search ended before it was killed: {proc.stderr.read()[-2000:]}"
    finally:
        with_pg = proc.poll() is None
        if with_pg:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)


def test_killed_after_its_first_trial_and_resumed_equals_an_uninterrupted_search(tmp_path, serial_two):
    out = tmp_path / "killed"
    space = _space(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    _kill_after_first_trial([sys.executable, "-m", "agents.cli", *_cli_args(out, space)], out, env=env)
    killed = _table(out)
    assert [r[1] for r in killed[1:]].count("COMPLETE") == 1  # killed after the first trial, before the second
    run_tune(_args(out, space, resume=True), command="test")
    assert _table(out) == _table(serial_two)
    assert (out / "best.yml").read_text() == (serial_two / "best.yml").read_text()


@pytest.mark.parametrize("stage", ["enqueued", "asked", "suggested"])
def test_a_trial_asked_but_not_run_is_rerun_with_its_sample(tmp_path, serial_two, stage):
    """The states a kill during the second trial's start leaves in the storage (trial 1 enqueued; or asked, before
    or after its parameters were set; nothing trained): --resume runs it with its sample, the serial table."""
    import optuna

    from agents.tune import STUDY_NAME, _draw

    out = tmp_path / "out"
    space = _space(tmp_path)
    run_tune(_args(out, space, trials=1), command="test")
    plan = plan_tune(_args(out, space, resume=True))
    study = optuna.load_study(study_name=STUDY_NAME, storage=plan.storage)
    study.enqueue_trial(_draw(plan, study, 1))
    if stage != "enqueued":
        trial = study.ask()
        assert trial.number == 1
        if stage == "suggested":
            for p in plan.space:
                p.suggest(trial)
    assert _table(out)[1:] == _table(serial_two)[1:2]
    run_tune(_args(out, space, resume=True), command="test")
    assert _table(out) == _table(serial_two)


@requires_netns
def test_two_workers_on_a_local_ray_equal_the_serial_search(tmp_path, serial_two):
    """2 workers on a local Ray inside a loopback-only namespace write the serial search's table (the trials before
    the N_STARTUP_TRIALS-th are drawn at random, whatever the order in which trials finish), each trial in a Ray
    worker of its own."""
    out = tmp_path / "ray"
    done = run_isolated(["python", "-m", "agents.cli", *_cli_args(out, _space(tmp_path)), "--workers", "2"],
                        home=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert _table(out) == _table(serial_two)
    assert (out / "best.yml").read_text() == (serial_two / "best.yml").read_text()
    nodes = [json.loads((out / f"trials/trial_{n:04d}/trial.json").read_text())["node"] for n in (0, 1)]
    assert len({n["pid"] for n in nodes}) == 2 and "local" not in {n["node_id"] for n in nodes}


@pytest.mark.slow
@requires_netns
def test_two_workers_on_a_local_ray_killed_and_resumed_equal_the_serial_search(tmp_path, serial_two):
    """2 workers on a local Ray inside a loopback-only namespace, killed (the whole session: driver and Ray) after
    its first finished trial and resumed on Ray: the table of the serial search."""
    space = _space(tmp_path)
    killed = tmp_path / "ray_killed"
    ray_tmp = tempfile.mkdtemp(prefix="ray")  # short: Ray's socket paths must stay under 107 characters
    env = {**os.environ, "HOME": str(tmp_path), "RAY_TMPDIR": ray_tmp, "PYTHONPATH": str(ROOT),
           "RAY_USAGE_STATS_ENABLED": "0"}
    cmd = shlex.join([sys.executable, "-m", "agents.cli", *_cli_args(killed, space, trials=3), "--workers", "2"])
    try:
        _kill_after_first_trial(["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {cmd}"], killed, env=env)
    finally:
        shutil.rmtree(ray_tmp, ignore_errors=True)
    # killed at the first finished trial (the other worker's trial may have finished within the same poll interval)
    assert 1 <= [r[1] for r in _table(killed)[1:]].count("COMPLETE") < 3
    done = run_isolated(["python", "-m", "agents.cli", *_cli_args(killed, space, trials=2), "--workers", "2",
                         "--resume"], home=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    table = _table(killed)
    # with --trials 3 the killed run may have asked a third trial; the first two equal the serial search's
    assert table[:3] == _table(serial_two)


@pytest.mark.slow
def test_median_pruner_decisions_recomputed_by_hand(tmp_path):
    """8 serial trials of 1024 steps, 5 reports each: a trial is PRUNED exactly when, at a report k past the warm-up,
    with at least N_STARTUP_TRIALS complete trials before it, its best report so far is below the median of the
    complete earlier trials' reports at k (Optuna's median pruner), and it stops at that report."""
    import numpy as np
    import optuna

    from agents.tune import N_STARTUP_TRIALS, STUDY_NAME, _warmup

    out = tmp_path / "prune"
    run_tune(_args(out, _space(tmp_path), trials=8, timesteps=1024), command="test")
    trials = sorted(optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{out / 'study.db'}").trials,
                    key=lambda t: t.number)
    assert any(t.intermediate_values for t in trials)
    for t in trials:
        complete = [u for u in trials if u.number < t.number and u.state.name == "COMPLETE"]
        expected, best = None, -np.inf
        for k in sorted(t.intermediate_values):
            best = max(best, t.intermediate_values[k])
            others = [u.intermediate_values[k] for u in complete if k in u.intermediate_values]
            if len(complete) >= N_STARTUP_TRIALS and k >= _warmup(5) and others and best < np.percentile(others, 50):
                expected = k
                break
        assert t.state.name == ("PRUNED" if expected is not None else "COMPLETE"), t.number
        if expected is not None:
            assert max(t.intermediate_values) == expected  # it stopped at the report that pruned it
            marker = json.loads((out / f"trials/trial_{t.number:04d}/trial.json").read_text())
            assert marker["trained_timesteps"] < 1024 and t.user_attrs["objective"] == marker["mean_return"]
