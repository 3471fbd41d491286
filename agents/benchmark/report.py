"""The benchmark's report: the suite table (the README's), the per-environment and per-trial tables, the
figures (learning curves, performance profile), the Markdown and HTML reports, and :func:`write_benchmark_report`,
which swaps ``DIR/results.json``, ``DIR/report.md``, ``DIR/report.html`` and ``DIR/figures/*.png`` in atomically
(SIGINT held off while the files are swapped in).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.benchmark.plan import row_slug
from agents.benchmark.statistics import RETURN_MARGIN, with_success_scores
from agents.envs import env_slug

__all__ = ["suite_table", "score_notes", "NOT_DEFINED", "render_benchmark_markdown", "render_benchmark_html",
           "write_benchmark_report", "REPORT_FILES"]


def _f(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _pct(x: Any) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f} %"


def _best_cells(baselines: Mapping[str, Any], digits: int) -> list[str]:
    """The suite tables' cells of an environment's best baseline: its label, mean return and success rate."""
    best = baselines["best"]
    if not best:
        return ["-", "-", "-"]
    return [best + (" (oracle)" if baselines["best_is_oracle"] else ""),
            _f(baselines["policies"][best]["mean_return"], digits), _pct(baselines["policies"][best]["success_rate"])]


#: The marker of a score that is not defined (the reason is in the notes under the table).
NOT_DEFINED = "n/d"


def _scored(results: Mapping[str, Any]) -> Mapping[str, Any]:
    """``results`` with the success-based score and the score rules (results.json written before them: computed
    from what it holds, :func:`agents.benchmark.statistics.with_success_scores`)."""
    if all("scores" in b for b in results["baselines"].values()) and all(
            "success_iqm" in a for a in results["aggregates"]) and all("success_score" in t for t in results["trials"]):
        return results
    return with_success_scores(results)


def _interval(point: Any, ci: Any) -> str:
    if point is None or ci is None:
        return NOT_DEFINED
    return f"{_f(point, 2)} [{_f(ci[0], 2)}, {_f(ci[1], 2)}]"


def _score_cells(e: Mapping[str, Any], scores: Mapping[str, Any]) -> list[str]:
    """The return score [CI] and P(> best), then the success score [CI] and its P(> best), of an aggregate."""
    ret = [_interval(e["iqm"], e["ci"]), _f(e["prob_improvement"], 2)] if scores["return"]["defined"] \
        else [NOT_DEFINED, NOT_DEFINED]
    suc = [_interval(e["success_iqm"], e["success_ci"]),
           _f(e["success_prob_improvement"], 2) if e["success_iqm"] is not None else NOT_DEFINED]
    return ret + suc


def _suite_table(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    results = _scored(results)
    algos = results["metadata"]["algos"]
    header = ["environment", "best baseline", "its return", "its success", "ranked by"]
    for a in algos:
        header += [f"{a}: return score [95 % CI]", f"{a}: P(> best)", f"{a}: success",
                   f"{a}: success score [95 % CI]", f"{a}: P(> best success)"]
    rows = []
    agg = {(a["env_id"], a["algo"]): a for a in results["aggregates"]}
    for env_id in results["metadata"]["envs"]:
        scores = results["baselines"][env_id]["scores"]
        row = [env_slug(env_id), *_best_cells(results["baselines"][env_id], 2), scores["ranked_by"] or "-"]
        for a in algos:
            e = agg.get((env_id, a))
            if e is None:
                row += ["", "", "", "", ""]
                continue
            ret_ci, ret_p, suc_ci, suc_p = _score_cells(e, scores)
            row += [f"{ret_ci} (n={e['n_seeds']})", ret_p, _pct(e["success_rate"]), suc_ci, suc_p]
        rows.append(row)
    return header, rows


def score_notes(results: Mapping[str, Any]) -> list[str]:
    """One line per environment whose return score or success score is not defined, with the reason and the
    score that ranks it (:func:`agents.benchmark.statistics.env_scores`)."""
    results = _scored(results)
    notes = []
    for env_id in results["metadata"]["envs"]:
        scores = results["baselines"][env_id]["scores"]
        missing = [f"{kind} score {NOT_DEFINED} ({scores[kind]['reason']})" for kind in ("return", "success")
                   if not scores[kind]["defined"]]
        if missing:
            ranked = f"ranked by the {scores['ranked_by']} score" if scores["ranked_by"] else "not ranked"
            notes.append(f"{env_slug(env_id)}: {'; '.join(missing)}; {ranked}.")
    return notes


def suite_table(results: Mapping[str, Any]) -> str:
    """The suite table in long form, one row per environment and algorithm (the README's table): the best
    baseline with its mean return and success rate, then the algorithm's mean return over its seeds, the IQM of
    its return-normalised score [95 % CI] and the probability of improvement over that baseline, its success rate,
    the IQM of its success-based score [95 % CI] and the probability of improvement on it, and which score ranks
    the environment; then a line per environment with a score that is not defined, saying why. Markdown."""
    from agents.report import _md_table

    results = _scored(results)
    agg = {(a["env_id"], a["algo"]): a for a in results["aggregates"]}
    rows = []
    for env_id in results["metadata"]["envs"]:
        base = _best_cells(results["baselines"][env_id], 1)
        scores = results["baselines"][env_id]["scores"]
        for algo in results["metadata"]["algos"]:
            e = agg.get((env_id, algo))
            if e is None:
                continue
            ret_ci, ret_p, suc_ci, suc_p = _score_cells(e, scores)
            rows.append([env_slug(env_id), *base, f"{algo} (n={e['n_seeds']})", _f(e["mean_return"], 1), ret_ci,
                         ret_p, _pct(e["success_rate"]), suc_ci, suc_p, scores["ranked_by"] or "-"])
    header = ["environment", "best baseline", "its return", "its success", "algorithm (seeds)", "return",
              "return score [95 % CI]", "P(> best)", "success", "success score [95 % CI]", "P(> best success)",
              "ranked by"]
    notes = score_notes(results)
    return _md_table(header, rows) + ("\n\n" + "\n".join(f"- {n}" for n in notes) if notes else "")


def _ranking_rows(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    results = _scored(results)
    rows = [[env_slug(e), results["baselines"][e]["scores"]["ranked_by"] or "-",
             results["baselines"][e]["scores"]["ranked_by_reason"]] for e in results["metadata"]["envs"]]
    return ["environment", "ranked by", "why"], rows


def _env_results(results: Mapping[str, Any], out: Path, env_id: str) -> dict[str, Any] | None:
    """One evaluation result per environment: its baselines and each algorithm (the episodes of every seed pooled),
    in the form agents.report tabulates."""
    from agents.report import load_results

    folder = out / "baselines" / row_slug(env_id) / "report"
    try:
        merged = load_results(folder)
    except ValueError:
        return None
    algo_rows: list[dict[str, Any]] = []
    policies = []
    for algo in results["metadata"]["algos"]:
        trials = [t for t in results["trials"] if t["env_id"] == env_id and t["algo"] == algo]
        if not trials:
            continue
        policies.append({"label": algo, "spec": algo, "kind": "model", "oracle": False, "display": algo})
        for t in sorted(trials, key=lambda t: t["seed"]):
            try:
                r = load_results(out / t["folder"] / "report")
            except ValueError:
                continue
            for row in r["episodes"]:
                algo_rows.append({**row, "policy": algo, "episode": len([x for x in algo_rows
                                                                         if x["policy"] == algo])})
    merged["policies"] = policies + merged["policies"]
    merged["episodes"] = algo_rows + merged["episodes"]
    return merged


def _curve_figure(results: Mapping[str, Any]) -> bytes:
    """Per environment, each algorithm's evaluation curve: the mean over the seeds of the mean deterministic
    evaluation return at each curve point, the band spanning the seeds' min to max (``eval_curve`` of the trials);
    the best baseline's and random's evaluation returns as horizontal lines."""
    from agents.report import _colors, _new_figure, _png

    envs = results["metadata"]["envs"]
    cols = min(len(envs), 3)
    rows = int(math.ceil(len(envs) / cols))
    fig, _ = _new_figure(4.2 * cols, 3.2 * rows)
    for i, env_id in enumerate(envs):
        ax = fig.add_subplot(rows, cols, i + 1)
        for color, algo in zip(_colors(len(results["metadata"]["algos"])), results["metadata"]["algos"]):
            curves = [t["eval_curve"] for t in results["trials"]
                      if t["env_id"] == env_id and t["algo"] == algo and t.get("eval_curve", {}).get("steps")]
            if not curves:
                continue
            grid = sorted({s for c in curves for s in c["steps"]})
            values = np.full((len(curves), len(grid)), np.nan)
            for k, c in enumerate(curves):
                values[k] = np.interp(grid, c["steps"], c["returns"], left=np.nan, right=np.nan)
            with np.errstate(all="ignore"):
                mean = np.nanmean(values, axis=0)
                lo, hi = np.nanmin(values, axis=0), np.nanmax(values, axis=0)
            ax.plot(grid, mean, color=color, marker="o", markersize=3, label=f"{algo} (mean of {len(curves)} seeds)")
            ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
        b = results["baselines"][env_id]
        if b["best"]:
            ax.axhline(b["policies"][b["best"]]["mean_return"], color="k", linestyle="--", linewidth=1,
                       label=f"{b['best']} (best baseline)")
        if b["random"]:
            ax.axhline(b["policies"][b["random"]]["mean_return"], color="0.5", linestyle=":", linewidth=1,
                       label="random")
        ax.set_title(env_slug(env_id), fontsize=9)
        ax.set_xlabel("training steps", fontsize=8)
        ax.set_ylabel("mean evaluation return", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6)
    return _png(fig)


def _profile_figure(results: Mapping[str, Any]) -> bytes | None:
    from agents.report import _colors, _new_figure, _png

    prof = results.get("performance_profile") or {}
    if not prof:
        return None
    fig, _ = _new_figure(6.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    for color, (algo, values) in zip(_colors(len(prof["profiles"])), prof["profiles"].items()):
        ax.plot(prof["tau"], values, color=color, label=algo)
    ax.axvline(1.0, color="k", linestyle="--", linewidth=1, label="best baseline")
    ax.axvline(0.0, color="0.5", linestyle=":", linewidth=1, label="random")
    ax.set_xlabel("normalised score tau")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)


_NOTES = (
    "Normalised score of a trial: (R - R_random) / (R_best - R_random), R the mean evaluation return on the shared "
    "seeds; 0 = random, 1 = the best analytic baseline (the highest mean return among the baselines that are neither "
    "random nor oracles), > 1 = better than it. IQM: interquartile mean over the seeds with a 95 % stratified-"
    "bootstrap confidence interval (rliable); P(> best): probability of improvement over the best baseline. "
    "The return score is not defined (n/d) where the best analytic baseline's mean return does not exceed "
    f"random's by more than {100 * RETURN_MARGIN:g} % of |R_random|: the span R_best - R_random would then be "
    "noise. Success: the fraction of evaluation episodes that succeeded, over every seed. Success score of a trial: "
    "its success rate divided by the best analytic baseline's (1 = as often as it; n/d where that baseline never "
    "succeeds), IQM over the seeds with the same 95 % interval and probability of improvement. Each environment is "
    "ranked by its return score where that is defined, else by its success score (the table 'Which score ranks "
    "each environment' says why). The suite's IQM of the return score is over the environments where it is "
    "defined. Learning curves: evaluation return vs training steps; at each point (the untrained policy at step 0, "
    "the checkpoints, the final model) the policy with its own VecNormalize statistics acts deterministically on "
    "the first curve-episodes shared seeds; the line is the mean over the seeds of their mean return, the band "
    "spans the seeds' min to max; the best baseline's (dashed) and random's (dotted) mean evaluation returns as "
    "horizontal lines. The training-episode returns (stochastic policy, training seeds) are in results.json as "
    "learning_curve, not plotted."
)


def _sections(results: Mapping[str, Any], out: Path) -> list[tuple[str, list[str], list[list[str]]]]:
    from agents.report import _table_rows, summarize

    sections = []
    for env_id in results["metadata"]["envs"]:
        merged = _env_results(results, out, env_id)
        if merged is None:
            continue
        header, rows, _ = _table_rows(merged, summarize(merged))
        sections.append((env_id, header, rows))
    return sections


def _trial_rows(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    results = _scored(results)
    header = ["environment", "algo", "seed", "steps", "mean return", "normalised score", "success", "success score",
              "node", "wall time (s)"]
    rows = [[env_slug(t["env_id"]), t["algo"], str(t["seed"]), str(t["trained_timesteps"]), _f(t["mean_return"], 3),
             _f(t["normalized_score"], 3) if results["baselines"][t["env_id"]]["scores"]["return"]["defined"]
             else NOT_DEFINED, _pct(t["success_rate"]),
             _f(t["success_score"], 3) if t["success_score"] is not None else NOT_DEFINED,
             str(t["node"].get("node_id", ""))[:12], f"{t['wall_time_s']:.0f}"] for t in results["trials"]]
    return header, rows


def _baseline_rows(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    header = ["environment", "baseline", "mean return", "normalised score", "success"]
    rows = []
    for env_id, b in _scored(results)["baselines"].items():
        for label, v in b["policies"].items():
            name = label + (" (oracle)" if v["oracle"] else "") + (" **best**" if label == b["best"] else "")
            score = _f(v["normalized_score"], 3) if b["scores"]["return"]["defined"] else NOT_DEFINED
            rows.append([env_slug(env_id), name, _f(v["mean_return"], 3), score, _pct(v["success_rate"])])
    return header, rows


def _curve_text(meta: Mapping[str, Any]) -> str:
    points = int(meta.get("curve_points", 0))
    if not points:
        return "none (--curve-points 0)"
    return (f"{points} points of training (the last the final model) and step 0, {meta['curve_episodes']} "
            f"deterministic episodes each (reset seeds {meta['eval_seeds'][0]} .. "
            f"{meta['eval_seeds'][0] + meta['curve_episodes'] - 1})")


def _machine_lines(meta: Mapping[str, Any]) -> list[str]:
    """The report's lines on the machine that aggregated the run (its CPU, the library versions); each trial's own
    results.json records the node it ran on."""
    lines = []
    if meta.get("cpu"):
        cpu = meta["cpu"]
        lines.append(f"- **CPU**: {cpu['model']} ({cpu['machine']}, {len(cpu['flags'])} flags, sha256 "
                     f"{cpu['flags_sha256']})")
    if meta.get("versions"):
        lines.append(f"- **versions**: {', '.join(f'{k} {v}' for k, v in meta['versions'].items())}")
    return lines


def render_benchmark_markdown(results: Mapping[str, Any], out: Path, figures: Sequence[str]) -> str:
    """The Markdown report of a benchmark."""
    results = _scored(results)
    from agents.report import _md_table

    meta = results["metadata"]
    parts = ["# Suite benchmark", "", f"- **command**: `{meta['command']}`",
             f"- **environments**: {', '.join(meta['envs'])}", f"- **algorithms**: {', '.join(meta['algos'])}",
             f"- **seeds**: {', '.join(map(str, meta['seeds']))}",
             f"- **evaluation**: {meta['episodes']} episodes, reset seeds {meta['eval_seeds'][0]} .. "
             f"{meta['eval_seeds'][-1]}", f"- **evaluation curves**: {_curve_text(meta)}",
             f"- **env kwargs**: `{json.dumps(meta['env_kwargs'], sort_keys=True)}`",
             f"- **created**: {meta['created']}", *_machine_lines(meta), "", "## Suite", "",
             _md_table(*_suite_table(results)), "", _NOTES, "", "### Which score ranks each environment", "",
             _md_table(*_ranking_rows(results)), ""]
    if results["suite"]:
        parts += ["### Over the suite", "", _md_table(
            ["algo", "environments", "IQM return score [95 % CI]", "P(> best)"],
            [[s["algo"], str(len(s["envs"])), f"{_f(s['iqm'], 2)} [{_f(s['ci'][0], 2)}, {_f(s['ci'][1], 2)}]",
              _f(s["prob_improvement"], 2)] for s in results["suite"]]), ""]
    parts += ["## Baselines", "", _md_table(*_baseline_rows(results)), ""]
    for env_id, header, rows in _sections(results, out):
        parts += [f"## {env_id}", "", "Medians [Q1, Q3] over the evaluation episodes (the algorithms' episodes of "
                  "every seed pooled); see each trial's report for the per-metric tables.", "",
                  _md_table(header, rows), ""]
    parts += ["## Trials", "", _md_table(*_trial_rows(results)), ""]
    if figures:
        parts += ["## Figures", ""]
        titles = {"learning_curves": "Learning curves", "performance_profile": "Performance profile"}
        for name in figures:
            parts += [f"### {titles.get(name, name)}", "", f"![{name}](figures/{name}.png)", ""]
    return "\n".join(parts) + "\n"


def render_benchmark_html(results: Mapping[str, Any], out: Path, figures: Mapping[str, bytes]) -> str:
    """The self-contained HTML report (figures embedded as base64 PNG)."""
    results = _scored(results)
    import base64
    import html

    from agents.report import _CSS, _html_table

    meta = results["metadata"]
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>Suite benchmark</title>",
             f"<style>{_CSS}</style></head><body><h1>Suite benchmark</h1><ul>",
             f"<li><b>command</b>: <code>{html.escape(meta['command'])}</code></li>",
             f"<li><b>seeds</b>: {html.escape(', '.join(map(str, meta['seeds'])))}; <b>evaluation</b>: "
             f"{meta['episodes']} episodes from seed {meta['eval_seeds'][0]}; <b>evaluation curves</b>: "
             f"{html.escape(_curve_text(meta))}</li>",
             f"<li><b>created</b>: {html.escape(meta['created'])}</li></ul>",
             "<h2>Suite</h2>", _html_table(*_suite_table(results)), f"<p>{html.escape(_NOTES)}</p>",
             "<h3>Which score ranks each environment</h3>", _html_table(*_ranking_rows(results)),
             "<h2>Baselines</h2>", _html_table(*_baseline_rows(results))]
    for env_id, header, rows in _sections(results, out):
        parts += [f"<h2>{html.escape(env_id)}</h2>", _html_table(header, rows)]
    parts += ["<h2>Trials</h2>", _html_table(*_trial_rows(results))]
    for name, png in figures.items():
        parts += [f"<h2>{html.escape(name.replace('_', ' ').capitalize())}</h2>",
                  f"<img alt='{html.escape(name)}' src='data:image/png;base64,{base64.b64encode(png).decode()}'>"]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """SIGINT is blocked inside (delivered after): the swap of the report files is not cut in the middle."""
    can = hasattr(signal, "pthread_sigmask")
    if can:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if can:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


REPORT_FILES = ("results.json", "report.md", "report.html")


def write_benchmark_report(results: Mapping[str, Any], out: str | Path) -> Path:
    """Write results.json, report.md, report.html and figures/ into ``out``: everything is written into a staging
    folder first, then swapped in with ``os.replace`` while SIGINT is held off, so an interrupted run leaves the
    previous report or none."""
    from agents.report import dump_results

    out = Path(out)
    figures = {"learning_curves": _curve_figure(results)}
    prof = _profile_figure(results)
    if prof is not None:
        figures["performance_profile"] = prof
    staging = Path(tempfile.mkdtemp(prefix=".report.staging-", dir=out))
    try:
        (staging / "figures").mkdir()
        for name, png in figures.items():
            (staging / "figures" / f"{name}.png").write_bytes(png)
        texts = {"results.json": dump_results(dict(results)),
                 "report.md": render_benchmark_markdown(results, out, list(figures)),
                 "report.html": render_benchmark_html(results, out, figures)}
        for name, text in texts.items():
            with open(staging / name, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        with _sigint_held():
            old = staging / ".old-figures"
            if (out / "figures").exists():
                os.replace(out / "figures", old)
            os.replace(staging / "figures", out / "figures")
            for name in REPORT_FILES:
                os.replace(staging / name, out / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out
