"""The README's suite table is the committed run of the default suite (benchmarks/results/suite.json), and that
file's statistics are what rliable computes from its own trials: the table cannot drift from the data, nor the data
from the statistics."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

import vsenvs
from agents.benchmark import BOOTSTRAP_REPS, normalized_score, suite_table

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results" / "suite.json"


@pytest.fixture(scope="module")
def results() -> dict:
    return json.loads(RESULTS.read_text(encoding="utf-8"))


def test_the_run_is_the_default_suite(results):
    meta = results["metadata"]
    suite = yaml.safe_load((ROOT / "benchmarks" / "suite.yml").read_text(encoding="utf-8"))
    assert meta["envs"] == list(vsenvs.ENV_IDS)
    assert meta["seeds"] == [0, 1, 2] and meta["episodes"] == suite["episodes"] == 20
    assert meta["eval_seeds"] == list(range(suite["eval_seed"], suite["eval_seed"] + 20))
    assert meta["env_kwargs"] == {} and meta["hyperparams"] == {}
    pairs = {(t["env_id"], t["algo"]) for t in results["trials"]}
    residual = {(e, a) for block in suite["grid"] if "envs" in block for e in block["envs"] for a in block["algos"]}
    assert pairs == {(e, "ppo") for e in vsenvs.ENV_IDS} | residual
    table = {e: v for e, v in yaml.safe_load((ROOT / "agents" / "hyperparams" / "ppo.yml").read_text(
        encoding="utf-8")).items() if e != "default"}
    for t in results["trials"]:  # each trial trained its environment's budget of the hyperparameter file
        assert t["timesteps"] == table.get(t["env_id"], {}).get("n_timesteps"), t["env_id"]
        assert t["trained_timesteps"] >= t["timesteps"]


def test_scores_and_intervals_are_rliables_on_the_trials(results):
    from rliable import library as rly
    from rliable import metrics

    for agg in results["aggregates"]:
        b = results["baselines"][agg["env_id"]]
        r_rand, r_best = b["policies"][b["random"]]["mean_return"], b["policies"][b["best"]]["mean_return"]
        trials = sorted((t for t in results["trials"] if t["env_id"] == agg["env_id"] and t["algo"] == agg["algo"]),
                        key=lambda t: t["seed"])
        for t in trials:
            assert t["mean_return"] == pytest.approx(float(np.mean(t["returns"])), rel=1e-12)
            assert t["normalized_score"] == normalized_score(t["mean_return"], r_rand, r_best)
        scores = np.array([[t["normalized_score"]] for t in trials])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            point, interval = rly.get_interval_estimates(
                {"x": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=BOOTSTRAP_REPS,
                random_state=np.random.RandomState(0))
        assert agg["iqm"] == float(point["x"][0])
        assert agg["ci"] == [float(interval["x"][0, 0]), float(interval["x"][1, 0])]
        assert agg["prob_improvement"] == float(metrics.probability_of_improvement(scores, np.ones((1, 1))))
        assert math.isfinite(agg["iqm"])


def test_readme_holds_the_table_of_the_committed_run(results):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert suite_table(results) in readme, "README's suite table differs: python tools/suite_table.py"
    assert "vsenvs benchmark --config benchmarks/suite.yml --workers 2 --out runs/suite" in readme
