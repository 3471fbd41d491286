"""``vsenvs eval-estimator``: the learned estimator of a ``fit-estimator`` run beside the analytic observer, on the same
episodes, the same measurements and the same motions.

```
vsenvs eval-estimator --model runs/pd-estimator --episodes 20 --seed 1000 \\
    --motions "active-sfm;constant-velocity;random;active-sfm:speed=0.05" --pixel-noise 1.0 --out runs/pd-eval
```

Each condition is a motion (a baseline spec) and the environment of the model's data spec (``estimator="agent"``,
its ``env_kwargs``), with the pixel noise replaced where a ``--pixel-noise`` value is given: every motion at the
training noise, then the first motion at each ``--pixel-noise``. Episode i of a condition resets with seed
``seed + i`` and the motion's law. At every step k both estimators are scored against the same target
(``info["prediction"]["target"]`` of step k, the true value at the start of step k) with the environment's error measure
(``loss_fn.errors``): the network's prediction from the observations up to step k, and the observer's estimate of
that instant (``info["observer_estimate"]`` of the step before, the reset's initial estimate at k = 0), the
prediction of a baseline in the agent mode. The prediction slot of the actions holds the bound farthest from the
target (:func:`agents.estimator.far_prediction`), so that the episode is not cut by either estimator's success and
both error series run to the time limit (or the loss of the target, which ends both). The success of each estimator
is the environment's own rule applied to its series (:func:`vsenvs.envs.base.end_row`: the error under
``estimation_tolerance`` for ``success_hold_time`` while the target is in view); its time is the episode time at the
step the rule first holds, the time ``vsenvs bench`` reports for an episode the estimator's prediction ends.

Writes ``results.json`` (every episode's two error series), ``report.md`` (the table: the error at fixed times,
median [first quartile, third quartile] over the episodes still running, the success rate and the time to success)
and ``error_vs_time.png`` (median and interquartile band of both estimators, per condition).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.envs import make_env
from vsenvs._checks import check_int, check_nonnegative

__all__ = ["compare_estimators", "summarise", "markdown_table", "plot_error_vs_time", "main", "TIMES"]

#: the times (s) of the table's error columns.
TIMES: tuple[float, ...] = (0.2, 0.5, 1.0, 2.0, 4.0)


def compare_estimators(model: str | Path, motion: str = "active-sfm", episodes: int = 20, seed: int = 1000,
                       pixel_noise: float | None = None, progress: bool = False) -> dict[str, Any]:
    """The two error series of every episode of one condition (module docstring).

    Returns:
        ``{"motion", "pixel_noise", "env", "env_kwargs", "dt", "tolerance", "episodes": [{"seed", "time" (T,),
        "learned" (T,), "observer" (T,), "learned_success_time", "observer_success_time"}]}`` (times in s, None
        without success).
    """
    import baselines
    from agents.estimator import far_prediction
    from baselines.learned import load_estimator, motion_part
    from vsenvs.envs.base import end_row

    check_int("episodes", episodes, minimum=1)
    check_int("seed", seed, minimum=0)
    est = load_estimator(model)
    env_id = str(est.data_spec["env"])
    env_kwargs = dict(est.data_spec["env_kwargs"])
    if pixel_noise is not None:
        env_kwargs["pixel_noise"] = check_nonnegative("pixel_noise", pixel_noise)
    env = make_env(env_id, env_kwargs)
    base = env.unwrapped
    law = baselines.make_baseline(motion, env)
    loss_fn, space = base.loss_fn, base.prediction_space
    tol, hold_time, dt = float(base.estimation_tolerance), float(base.success_hold_time), float(base.dt)
    out: list[dict[str, Any]] = []
    try:
        for i in range(episodes):
            s = seed + i
            obs, info = env.reset(seed=s)
            law.reset(seed=s)
            est.reset()
            times, learned, observer = [], [], []
            hold = {"learned": 0.0, "observer": 0.0}
            success: dict[str, float | None] = {"learned": None, "observer": None}
            while True:
                times.append(float(info.get("time", len(times) * dt)))
                learned_k = est.step(obs)
                observer_k = np.asarray(info["observer_estimate"], dtype=np.float64)
                motion_a = motion_part(law.predict(obs, info=info)[0], env)
                far = far_prediction(info["prediction"]["target"], space)
                obs, _, terminated, truncated, info = env.step(env.flatten(motion_a, far))
                target = np.asarray(info["prediction"]["target"], dtype=np.float64)  # the truth at the step's start
                e_l = float(loss_fn.errors(learned_k, target))
                e_o = float(loss_fn.errors(observer_k, target))
                learned.append(e_l)
                observer.append(e_o)
                for key, err in (("learned", e_l), ("observer", e_o)):
                    hold[key], ok, _ = end_row(hold[key], dt, bool(info["visible"]), err < tol, hold_time)
                    if ok and success[key] is None:
                        success[key] = float(info["time"])
                if terminated or truncated:
                    break
            out.append({"seed": s, "time": times, "learned": learned, "observer": observer,
                        "learned_success_time": success["learned"], "observer_success_time": success["observer"]})
            if progress:
                print(f"  {motion} noise={env_kwargs.get('pixel_noise', 0.0)} episode {i + 1}/{episodes}",
                      file=sys.stderr)
    finally:
        env.close()
    return {"motion": motion, "pixel_noise": env_kwargs.get("pixel_noise", 0.0), "env": env_id,
            "env_kwargs": env_kwargs, "dt": dt, "tolerance": tol, "model": str(model), "episodes": out}


def _quartiles(values: Sequence[float]) -> tuple[float, float, float, int]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan, math.nan, 0
    q1, q2, q3 = np.percentile(v, [25, 50, 75])
    return float(q2), float(q1), float(q3), int(v.size)


def summarise(condition: dict[str, Any], times: Sequence[float] = TIMES) -> dict[str, dict[str, Any]]:
    """Per estimator ("observer", "learned"): the error at each of ``times`` (median, q1, q3, episodes still
    running), the success rate and the time to success (median, q1, q3 over the successes)."""
    dt = float(condition["dt"])
    out: dict[str, dict[str, Any]] = {}
    for key in ("observer", "learned"):
        row: dict[str, Any] = {"errors": {}}
        for t in times:
            k = int(round(t / dt))
            row["errors"][t] = _quartiles([ep[key][k] if k < len(ep[key]) else None for ep in condition["episodes"]])
        successes = [ep[f"{key}_success_time"] for ep in condition["episodes"]]
        row["success_rate"] = float(np.mean([s is not None for s in successes]))
        row["success_time"] = _quartiles(successes)
        out[key] = row
    return out


def _cell(q: tuple[float, float, float, int], digits: int = 3) -> str:
    median, q1, q3, _ = q
    if not math.isfinite(median):
        return "-"
    return f"{median:.{digits}g} [{q1:.{digits}g}, {q3:.{digits}g}]"


def markdown_table(conditions: Sequence[dict[str, Any]], times: Sequence[float] = TIMES) -> str:
    """The report's table: one row per condition and estimator."""
    header = ["estimator", "motion", "pixel noise (px)", *(f"error at {t:g} s" for t in times), "success",
              "time to success (s)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for cond in conditions:
        summary = summarise(cond, times)
        for key, label in (("observer", "observer"), ("learned", "learned")):
            row = summary[key]
            cells = [label, f"`{cond['motion']}`", f"{cond['pixel_noise']:g}",
                     *(_cell(row["errors"][t]) for t in times),
                     f"{100 * row['success_rate']:.0f} %", _cell(row["success_time"])]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_error_vs_time(conditions: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Median error vs time with the interquartile band, observer and learned side by side, one panel per
    condition (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(conditions)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), sharey=True, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, cond in zip(axes.flat, conditions):
        T = max(len(ep["time"]) for ep in cond["episodes"])
        t = np.arange(T) * float(cond["dt"])
        for key, colour in (("observer", "tab:blue"), ("learned", "tab:orange")):
            m = np.full((len(cond["episodes"]), T), np.nan)
            for i, ep in enumerate(cond["episodes"]):
                m[i, :len(ep[key])] = ep[key]
            with np.errstate(all="ignore"):
                q1, q2, q3 = np.nanpercentile(m, [25, 50, 75], axis=0)
            ax.plot(t, q2, color=colour, label=key)
            ax.fill_between(t, q1, q3, color=colour, alpha=0.25, linewidth=0)
        ax.axhline(float(cond["tolerance"]), color="grey", linestyle=":", linewidth=1)
        ax.set_yscale("log")
        ax.set_xlabel("time (s)")
        ax.set_title(f"{cond['motion']}, noise {cond['pixel_noise']:g} px", fontsize=8)
    for row in axes:
        row[0].set_ylabel("estimation error")
    axes[0][0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def build_parser(prog: str = "vsenvs eval-estimator") -> argparse.ArgumentParser:
    from agents.cli import _plain_text

    summary = " ".join((__doc__ or "").split("\n\n")[0].split())
    parser = argparse.ArgumentParser(prog=prog, description=_plain_text(summary))
    parser.add_argument("--model", required=True, help="the run folder of vsenvs fit-estimator")
    parser.add_argument("--motions", default="active-sfm",
                        help="motion specs separated by ';' (or ',': a key=value piece continues the spec before it)")
    parser.add_argument("--pixel-noise", type=float, nargs="*", default=[], metavar="PX",
                        help="pixel noise values (px) under which the first motion is evaluated too")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per condition (default: 20)")
    parser.add_argument("--seed", type=int, default=1000, help="seed of episode 0 (default: 1000)")
    parser.add_argument("--out", required=True, help="report folder")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "vsenvs eval-estimator") -> int:
    """Entry point of ``vsenvs eval-estimator``."""
    from agents.policies import split_policy_list

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(prog)
    ns = parser.parse_args(argv)
    started = time.time()
    try:
        motions = split_policy_list(ns.motions)
        if not motions:
            raise ValueError(f"motions must name at least one baseline, got {ns.motions!r}")
        out = Path(ns.out)
        if out.exists() and any(out.iterdir()):
            raise ValueError(f"out folder {str(out)!r} exists and is not empty; choose another --out")
        plan = [(m, None) for m in motions] + [(motions[0], float(p)) for p in ns.pixel_noise]
        conditions = [compare_estimators(ns.model, m, ns.episodes, ns.seed, p, progress=True) for m, p in plan]
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    out.mkdir(parents=True, exist_ok=True)
    wall = time.time() - started
    table = markdown_table(conditions)
    env_id = conditions[0]["env"]
    command = shlex.join([*prog.split(), *argv])
    (out / "results.json").write_text(json.dumps({"command": command, "wall_time_s": wall,
                                                  "conditions": conditions}), encoding="utf-8")
    plot_error_vs_time(conditions, out / "error_vs_time.png", title=env_id)
    (out / "report.md").write_text(f"# {env_id}: learned estimator vs observer\n\n`{command}`\n\n{table}\n\n"
                                   f"wall time {wall:.0f} s\n", encoding="utf-8")
    print(table)
    print(f"report: {out / 'report.md'}, {out / 'error_vs_time.png'}; wall time {wall:.0f} s")
    return 0
