"""The benchmark's statistics: the baseline-normalised score, rliable's IQM with stratified-bootstrap intervals,
the probability of improvement, and :func:`aggregate`, which turns the task markers into results.json's content.

Statistics (``rliable``; Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical Precipice",
NeurIPS 2021): a trial's **normalised score** is ``(R - R_random) / (R_best - R_random)`` with ``R`` the mean
evaluation return over the shared seeds, ``R_random`` the ``random`` baseline's and ``R_best`` the best analytic
baseline's: the highest mean return among the environment's baselines that are neither ``random`` nor oracles
(an oracle reads ground truth the learned policy does not see; oracles are reported, normalised, beside the others,
and when an environment has only oracles the best oracle is used and the report says so). Per environment and
algorithm: the interquartile mean (IQM) over seeds with a 95 % stratified-bootstrap confidence interval
(:func:`rliable.library.get_interval_estimates`, ``reps`` resamples, ``numpy.random.RandomState(0)``) and the
probability of improvement over the best baseline (:func:`rliable.metrics.probability_of_improvement`, the baseline a
single deterministic run of score 1); over the suite: the same over every environment an algorithm ran on, and the
performance profile (:func:`rliable.library.create_performance_profile`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.benchmark.plan import BENCHMARK_SCHEMA, BenchmarkPlan
from agents.envs import env_slug

__all__ = ["BOOTSTRAP_REPS", "normalized_score", "aggregate"]

#: Bootstrap resamples of the confidence intervals.
BOOTSTRAP_REPS = 2000


def normalized_score(mean_return: float, random_return: float, best_return: float) -> float:
    """``(R - R_random) / (R_best - R_random)``; NaN when the best baseline does no better than random."""
    span = best_return - random_return
    if not math.isfinite(span) or span < 1e-12:  # a best baseline below random would flip every score's sign
        return math.nan
    return float((mean_return - random_return) / span)


def _iqm_interval(scores: np.ndarray, reps: int = BOOTSTRAP_REPS) -> tuple[float, list[float]]:
    """rliable's IQM of a (runs, tasks) score matrix and its 95 % stratified-bootstrap interval, reproducibly.

    rliable 1.2.0's ``StratifiedBootstrap.update_indices`` draws its resamples with ``np.random.choice``, numpy's
    global generator, whatever ``random_state`` says: the global generator is seeded (0) for the call and its state
    restored afterwards. (With a single task and three runs the percentile interval is, with all but certainty,
    the range of the runs, which hid this; over several tasks two calls differed in the third decimal.)
    """
    import warnings

    from rliable import library as rly
    from rliable import metrics

    state = np.random.get_state()  # noqa: NPY002 (rliable reads it)
    try:
        np.random.seed(0)  # noqa: NPY002 (rliable reads it)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            point, interval = rly.get_interval_estimates(
                {"x": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
                random_state=np.random.RandomState(0))
    finally:
        np.random.set_state(state)  # noqa: NPY002 (rliable reads it)
    return float(point["x"][0]), [float(interval["x"][0, 0]), float(interval["x"][1, 0])]


def _best_baseline(baselines: Mapping[str, Mapping[str, Any]]) -> tuple[str | None, str | None, bool]:
    """(best label, random label, best is an oracle)."""
    random_label = next((k for k, v in baselines.items() if v["name"] == "random"), None)
    candidates = {k: v for k, v in baselines.items() if v["name"] != "random" and not v["oracle"]}
    oracle = False
    if not candidates:
        candidates = {k: v for k, v in baselines.items() if v["name"] != "random"}
        oracle = bool(candidates)
    if not candidates:
        return None, random_label, False
    best = max(candidates, key=lambda k: candidates[k]["mean_return"])  # a tie: the first in the env's list
    return best, random_label, oracle


def aggregate(plan: BenchmarkPlan, markers: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The content of results.json from the task markers (module docstring)."""
    from rliable import library as rly
    from rliable import metrics

    from agents.provenance import provenance

    baselines_out: dict[str, Any] = {}
    norm: dict[str, tuple[float, float, str | None]] = {}
    for env_id in plan.env_ids:
        b = markers[f"baselines/{env_slug(env_id)}"]["baselines"]
        best, random_label, best_is_oracle = _best_baseline(b)
        r_rand = b[random_label]["mean_return"] if random_label else math.nan
        r_best = b[best]["mean_return"] if best else math.nan
        norm[env_id] = (r_rand, r_best, best)
        baselines_out[env_id] = {
            "best": best, "best_is_oracle": best_is_oracle, "random": random_label,
            "policies": {k: {"mean_return": v["mean_return"], "success_rate": v["success_rate"], "oracle": v["oracle"],
                             "normalized_score": normalized_score(v["mean_return"], r_rand, r_best)}
                         for k, v in b.items()},
        }
    trials = []
    for t in plan.trials:
        m = markers[t.folder]
        r_rand, r_best, _ = norm[t.env_id]
        trials.append({"env_id": t.env_id, "algo": t.algo, "seed": t.seed, "timesteps": t.timesteps,
                       "trained_timesteps": m["trained_timesteps"], "mean_return": m["mean_return"],
                       "normalized_score": normalized_score(m["mean_return"], r_rand, r_best),
                       "success_rate": m["success_rate"], "returns": m["returns"],
                       "metric_means": m["metric_means"], "eval_curve": m["eval_curve"],
                       "learning_curve": m["learning_curve"],
                       "folder": t.folder, "node": m["node"], "wall_time_s": m["wall_time_s"],
                       "eval_curve_wall_time_s": m.get("eval_curve_wall_time_s")})
    aggregates = []
    matrices: dict[str, dict[str, np.ndarray]] = {}
    for env_id in plan.env_ids:
        for algo in plan.algos:
            rows = [t for t in trials if t["env_id"] == env_id and t["algo"] == algo]
            if not rows:
                continue
            scores = np.asarray([[t["normalized_score"]] for t in sorted(rows, key=lambda t: t["seed"])])
            entry: dict[str, Any] = {"env_id": env_id, "algo": algo, "n_seeds": len(rows),
                                     "mean_return": float(np.mean([t["mean_return"] for t in rows])),
                                     "success_rate": float(np.mean([t["success_rate"] for t in rows])),
                                     "best_baseline": norm[env_id][2]}
            if np.all(np.isfinite(scores)):
                entry["iqm"], entry["ci"] = _iqm_interval(scores)
                entry["prob_improvement"] = float(metrics.probability_of_improvement(scores, np.ones((1, 1))))
                matrices.setdefault(algo, {})[env_id] = scores[:, 0]
            else:
                entry["iqm"], entry["ci"], entry["prob_improvement"] = math.nan, [math.nan, math.nan], math.nan
            aggregates.append(entry)
    suite = []
    score_dict: dict[str, np.ndarray] = {}
    for algo, per_env in matrices.items():
        n = {len(v) for v in per_env.values()}
        if len(n) != 1:
            continue
        mat = np.stack([per_env[e] for e in plan.env_ids if e in per_env], axis=1)
        score_dict[algo] = mat
        iqm, ci = _iqm_interval(mat)
        suite.append({"algo": algo, "envs": [e for e in plan.env_ids if e in per_env], "iqm": iqm, "ci": ci,
                      "prob_improvement": float(metrics.probability_of_improvement(mat, np.ones((1, mat.shape[1]))))})
    profile: dict[str, Any] = {}
    if score_dict:
        finite = np.concatenate([m.reshape(-1) for m in score_dict.values()])
        hi = max(1.5, float(np.max(finite)) + 0.1)
        lo = min(0.0, float(np.min(finite)) - 0.1)
        taus = np.linspace(lo, hi, 81)
        # The point estimates are exact fractions of runs; only the (unused) intervals are bootstrapped.
        point, _ = rly.create_performance_profile(score_dict, taus, reps=100)
        profile = {"tau": taus.tolist(), "profiles": {k: np.asarray(v).tolist() for k, v in point.items()}}
    meta = {"schema": BENCHMARK_SCHEMA, "command": plan.command, "out": str(plan.out),
            "envs": plan.env_ids, "algos": plan.algos, "seeds": sorted({t.seed for t in plan.trials}),
            "episodes": plan.episodes, "eval_seeds": [plan.eval_seed + i for i in range(plan.episodes)],
            "curve_points": plan.curve_points, "curve_episodes": plan.curve_episodes,
            "env_kwargs": plan.env_kwargs, "hyperparams": plan.hyperparams, "workers": plan.workers,
            "address": plan.address, "bootstrap_reps": BOOTSTRAP_REPS,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **provenance()}
    return {"schema": BENCHMARK_SCHEMA, "metadata": meta, "trials": trials, "aggregates": aggregates,
            "suite": suite, "baselines": baselines_out, "performance_profile": profile}
