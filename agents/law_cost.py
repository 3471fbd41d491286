"""The compute cost of baselines' steps, measured side by side: ``python -m agents.law_cost --env ID --policies SPECS``.

The first policy drives the environment over ``--episodes`` episodes (``reset(seed=S + i)``); at every step every
policy computes its action from the same observation and ``info`` (in an order that rotates from step to step), each
call timed alone with ``time.perf_counter``, and the environment's ``step`` is timed too. The machine's speed drifts
(docs/speed.md), so what compares is the ratio of two calls measured within the same step: the report gives, per
policy, the median duration of one ``predict`` and the median over steps of its ratio to the first policy's (and to
the environment's step).

Output: a Markdown table on stdout (``--json PATH`` also writes the figures).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs._checks import check_int

__all__ = ["measure_step_cost", "format_table", "main"]


def measure_step_cost(env_id: str, policies: Sequence[str], episodes: int = 5, seed: int = 0,
                      env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per-step compute of each baseline of ``policies`` (specs; the first drives) on ``env_id``.

    Returns:
        ``{"env_id", "episodes", "seed", "steps", "policies": {spec: {"median_us", "ratio_to_first",
        "ratio_to_env_step"}}, "env_step_median_us"}``; ratios are medians over steps of per-step ratios.

    Raises:
        ValueError: no policy, a bad spec, ``episodes < 1`` or ``seed < 0``.
    """
    from baselines import make_baseline

    check_int("episodes", episodes, minimum=1)
    check_int("seed", seed, minimum=0)
    if not policies:
        raise ValueError("policies must name at least one baseline spec, got none")
    env = gym.make(env_id, **dict(env_kwargs or {}))
    try:
        built = [make_baseline(spec, env) for spec in policies]
        n = len(built)
        durations: list[list[float]] = [[] for _ in range(n)]
        env_steps: list[float] = []
        step = 0
        for i in range(episodes):
            obs, info = env.reset(seed=seed + i)
            for p in built:
                p.reset(seed=seed + i)
            while True:
                actions: list[Any] = [None] * n
                for j in range(n):
                    k = (j + step) % n
                    t0 = time.perf_counter()
                    actions[k] = built[k].predict(obs, info=info)[0]
                    durations[k].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                obs, _, terminated, truncated, info = env.step(actions[0])
                env_steps.append(time.perf_counter() - t0)
                step += 1
                if terminated or truncated:
                    break
    finally:
        env.close()
    d = np.asarray(durations)
    e = np.asarray(env_steps)
    return {
        "env_id": env_id, "episodes": int(episodes), "seed": int(seed), "steps": int(d.shape[1]),
        "env_step_median_us": float(np.median(e) * 1e6),
        "policies": {spec: {"median_us": float(np.median(d[j]) * 1e6),
                            "ratio_to_first": float(np.median(d[j] / d[0])),
                            "ratio_to_env_step": float(np.median(d[j] / e))} for j, spec in enumerate(policies)},
    }


def format_table(report: dict[str, Any]) -> str:
    """The Markdown table of :func:`measure_step_cost`'s report."""
    first = next(iter(report["policies"]))
    lines = [f"{report['env_id']}: {report['steps']} steps ({report['episodes']} episodes from seed {report['seed']}), "
             f"env step median {report['env_step_median_us']:.0f} us",
             "", f"| policy | predict median (us) | ratio to `{first}` | ratio to the env step |", "|---|---|---|---|"]
    for spec, row in report["policies"].items():
        lines.append(f"| `{spec}` | {row['median_us']:.0f} | {row['ratio_to_first']:.1f} | "
                     f"{row['ratio_to_env_step']:.2f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.law_cost", description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True, help="environment id, e.g. vsenvs/PointDepth-v0")
    parser.add_argument("--policies", required=True, help="baseline specs separated by ';' (the first drives)")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    specs = [s.strip() for s in args.policies.split(";") if s.strip()]
    report = measure_step_cost(args.env, specs, episodes=args.episodes, seed=args.seed)
    print(format_table(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
