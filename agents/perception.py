"""The learned-perception comparison: the observer against learned estimators, from a benchmark run of the
learned-perception track (``benchmarks/agent.yml``) and, optionally, evaluations of other policies (the supervised
``learned-estimator``), on the same evaluation seeds.

:func:`collect` reads, for each environment of the run, the per-step estimation errors of:

* ``observer + <law>``: the environment's estimation law, the observer estimating (the baseline evaluation of the
  plain row);
* ``observer + PPO motion``: PPO moving the camera for the observer (the plain row's trials, every seed);
* ``PPO motion + PPO prediction``: PPO with ``estimator="agent"`` (the track's trials, every seed);

and any extra ``(label, results.json, policy label)`` given, into a summary: the estimation error at fixed times
(median and quartiles over the evaluation episodes of every seed), the time from which the error stays under the
environment's success tolerance (median and quartiles; NaN for an episode where it never does), and the success
rate. :func:`perception_table` renders it as Markdown.

Times are the instants the estimates refer to. In the agent mode the prediction of step k is scored against the
truth at the start of step k (docs/learned-perception.md), so the error its info reports at time ``k dt`` is that of
an estimate of the instant ``(k - 1) dt``, made from the measurements up to then: the agent rows are read one step
later, so that every row's error at time t is that of an estimate of the instant t made from the same measurements.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.envs import env_slug

__all__ = ["TIMES", "SUMMARY_SCHEMA", "collect", "perception_table", "episode_rows"]

#: the times (s) at which the table states the estimation error
TIMES: tuple[float, ...] = (0.2, 0.5, 1.0, 2.0)
SUMMARY_SCHEMA = "vsenvs-perception/1"


def _load(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def episode_rows(results: Mapping[str, Any], label: str, agent: bool) -> list[dict[str, Any]]:
    """The episodes of ``label`` in a results.json: ``{"time", "error", "success"}`` each, the agent mode's series
    moved one step earlier (module docstring; its reset entry, which has no prediction, dropped)."""
    series = results["series"].get(label)
    if series is None:
        raise ValueError(f"results have no policy {label!r}; they have {', '.join(results['series'])}")
    metrics = [e["metrics"] for e in results["episodes"] if e["policy"] == label]
    out = []
    for ep, m in zip(series["episodes"], metrics):
        t = np.asarray(ep["time"], dtype=np.float64)
        e = np.asarray([math.nan if v is None else v for v in ep["estimation_error"]], dtype=np.float64)
        if agent:
            t, e = t[:-1], e[1:]
        out.append({"time": t, "error": e, "success": bool(m["success"])})
    return out


def _held_at(episode: Mapping[str, Any], t: float) -> float:
    """The error at time t, an episode that ended before t holding its last value."""
    times, errors = episode["time"], episode["error"]
    k = int(np.searchsorted(times, t - 1e-9))
    return float(errors[min(k, errors.size - 1)])


def _time_below(episode: Mapping[str, Any], tolerance: float) -> float:
    """The first time from which the error stays under ``tolerance`` to the episode's end (NaN if it ends above)."""
    below = np.isfinite(episode["error"]) & (episode["error"] < tolerance)
    if not below.size or not below[-1]:
        return math.nan
    above = np.flatnonzero(~below)
    return float(episode["time"][0 if above.size == 0 else int(above[-1]) + 1])


def _quartiles(values: Sequence[float]) -> list[float]:
    """(median, Q1, Q3) as the reports compute them (:func:`agents.report.quantile`), NaN (never under the
    tolerance) counted as +inf: a row half of whose episodes never converge has the median "never"."""
    from agents.report import quantile

    v = [math.inf if math.isnan(x) else float(x) for x in values]
    return [quantile(v, q) for q in (0.5, 0.25, 0.75)]


def _row(label: str, source: str, episodes: list[dict[str, Any]], tolerance: float) -> dict[str, Any]:
    return {"label": label, "source": source, "episodes": len(episodes),
            "error_at": {f"{t:g}": _quartiles([_held_at(e, t) for e in episodes]) for t in TIMES},
            "time_to_tolerance": _quartiles([_time_below(e, tolerance) for e in episodes]),
            "success_rate": float(np.mean([e["success"] for e in episodes])) if episodes else math.nan}


def _model_label(results: Mapping[str, Any]) -> str:
    return next(p["label"] for p in results["policies"] if p["kind"] != "baseline")


def collect(benchmark: str | Path, extra: Sequence[tuple[str, str, str, str]] = ()) -> dict[str, Any]:
    """The summary of the module docstring from a benchmark folder of the learned-perception track.

    Args:
        benchmark: the folder ``vsenvs benchmark --config benchmarks/agent.yml`` wrote.
        extra: ``(env id, row label, results.json path, policy label)`` rows to add (their series are read as
            those of the agent mode when the results' env kwargs hold ``estimator: agent``).

    Raises:
        ValueError: a folder that is not such a run, or an extra row's policy missing from its results.
    """
    from agents.benchmark.plan import row_slug
    from vsenvs.registry import env_spec

    root = Path(benchmark)
    results = _load(root / "results.json")
    tracks = results["metadata"].get("tracks", {})
    out: dict[str, Any] = {"schema": SUMMARY_SCHEMA, "times": list(TIMES), "benchmark": results["metadata"]["command"],
                           "created": results["metadata"]["created"], "envs": {}}
    for row in results["metadata"]["envs"]:
        if row in tracks:
            continue
        env_id = row
        base = _load(root / "baselines" / row_slug(row) / "report" / "results.json")  # the benchmark's folder
        tolerance = float(base["metadata"]["estimation_tolerance"])
        law = env_spec(env_id).baselines[0]
        rows = [_row(f"observer + {law}", "baselines", episode_rows(base, law, agent=False), tolerance)]
        for track_row, kind, agent in ((row, "observer + PPO motion", False),
                                       (next((r for r, t in tracks.items() if r.startswith(env_id + " [")
                                              and t.get("estimator") == "agent"), None),
                                        "PPO motion + PPO prediction", True)):
            if track_row is None:
                continue
            trials = [t for t in results["trials"] if t["env_id"] == track_row]
            episodes: list[dict[str, Any]] = []
            for t in sorted(trials, key=lambda t: t["seed"]):
                res = _load(root / t["folder"] / "report" / "results.json")
                episodes += episode_rows(res, _model_label(res), agent=agent)
            rows.append(_row(f"{kind} ({len(trials)} seeds)", "trials", episodes, tolerance))
        out["envs"][env_id] = {"tolerance": tolerance, "dt": float(base["metadata"]["dt"]), "rows": rows}
    for env_id, label, path, policy in extra:
        res = _load(Path(path))
        agent = res["metadata"].get("env_kwargs", {}).get("estimator") == "agent"
        entry = out["envs"].get(env_id)
        if entry is None:
            raise ValueError(f"extra row {label!r}: {env_id} is not an environment of {root}")
        entry["rows"].append(_row(label, str(path), episode_rows(res, policy, agent=agent), entry["tolerance"]))
    return out


def _cell(q: Sequence[float], digits: int = 3, never: bool = False) -> str:
    def f(v: float) -> str:
        if math.isinf(v) and never:
            return "never"
        return "-" if not math.isfinite(v) else f"{v:.{digits}f}"
    return f"{f(q[0])} [{f(q[1])}, {f(q[2])}]"


def perception_table(summary: Mapping[str, Any]) -> str:
    """The Markdown table of a summary (:func:`collect`): one row per environment and estimator."""
    times = summary["times"]
    head = ["environment", "estimator", "episodes",
            *[f"error at {t:g} s" for t in times], "time to the tolerance (s)", "success"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for env_id, entry in summary["envs"].items():
        for r in entry["rows"]:
            cells = [f"`{env_slug(env_id)}`", r["label"], str(r["episodes"]),
                     *[_cell(r["error_at"][f"{t:g}"]) for t in times],
                     _cell(r["time_to_tolerance"], 2, never=True), f"{100 * r['success_rate']:.0f} %"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
