"""Print the speed tables of docs/speed.md from the JSON of ``vsenvs speed`` (``make bench``: ``runs/speed.json``).

    python tools/speed_table.py runs/speed.json
"""

from __future__ import annotations

import json
import sys


def _rate(results: dict, key: str) -> str:
    return f"{results[key]['median']:,.0f}" if key in results else "-"


def _call(results: dict, key: str) -> str:
    row = results.get(key, {})
    return f"{row['call_us_median']:,.0f}" if "call_us_median" in row else "-"


def tables(report: dict) -> str:
    results, ratios = report["results"], report["ratios"]
    env_ids = sorted({row["env_id"] for row in results.values() if row["kind"] == "env"},
                     key=lambda e: list(results).index(next(k for k in results if k.startswith(e + " "))))
    robots = {e: {row["robot"] for row in results.values() if row["kind"] == "env" and row["env_id"] == e}
              for e in env_ids}
    mobile = [e for e in env_ids if robots[e] == {"diffdrive"}]
    env_ids = [e for e in env_ids if e not in mobile]
    lines = ["| environment | panda, features | free, features | panda, rgb | free, rgb "
             "| panda, features: us per step |", "|---|---:|---:|---:|---:|---:|"]
    for env_id in env_ids:
        k = {(r, m): f"{env_id} robot={r} obs_mode={m}" for r in ("panda", "free") for m in ("features", "rgb")}
        lines.append(f"| `{env_id}` | {_rate(results, k['panda', 'features'])}"
                     f" | {_rate(results, k['free', 'features'])} | {_rate(results, k['panda', 'rgb'])}"
                     f" | {_rate(results, k['free', 'rgb'])} | {_call(results, k['panda', 'features'])} |")
    if mobile:
        lines += ["", "| environment (wheeled base) | diffdrive, features | diffdrive, rgb "
                  "| diffdrive, features: us per step | features / PandaReach-v3 (same run) |",
                  "|---|---:|---:|---:|---:|"]
        for env_id in mobile:
            features, rgb = f"{env_id} robot=diffdrive obs_mode=features", f"{env_id} robot=diffdrive obs_mode=rgb"
            ratio = ratios.get(f"{features} / PandaReach-v3")
            lines.append(f"| `{env_id}` | {_rate(results, features)} | {_rate(results, rgb)} | "
                         f"{_call(results, features)} | {'-' if ratio is None else f'{ratio:.2f}'} |")
    lines += ["", "| reference or operation | per second | us per call (median) |", "|---|---:|---:|"]
    for key, row in results.items():
        if row["kind"] in ("reference", "primitive"):
            lines.append(f"| {key} | {row['median']:,.0f} | {_call(results, key)} |")
        elif row["kind"] == "vector":
            lines.append(f"| {key} | {row['median']:,.0f} env-steps | - |")
    lines += ["", "| ratio (same run), robot=panda | features / PandaReach-v3 | rgb step / bare render, per call "
              "| rgb step / bare render, throughput |", "|---|---:|---:|---:|"]
    for env_id in env_ids:
        features, rgb = f"{env_id} robot=panda obs_mode=features", f"{env_id} robot=panda obs_mode=rgb"
        cells = [ratios.get(f"{features} / PandaReach-v3"), ratios.get(f"step / bare render, median per call: {rgb}"),
                 ratios.get(f"step / bare render, throughput: {rgb}")]
        lines.append(f"| `{env_id}` | " + " | ".join("-" if c is None else f"{c:.2f}" for c in cells) + " |")
    for key, value in ratios.items():
        if "make_vec" in key:
            lines += ["", f"{key}: {value:.2f}"]
    train = [(k, row) for k, row in results.items() if row["kind"] == "train" and row["vec_env"] == "batched"]
    if train:
        lines += ["", "| PPO training, robot=free | copies | DummyVecEnv, env-steps/s | batched, env-steps/s "
                  "| batched / DummyVecEnv (same rounds) |", "|---|---:|---:|---:|---:|"]
        for key, row in train:
            dummy = key.replace(" batched ", " DummyVecEnv ")
            ratio = ratios.get(f"{key} / DummyVecEnv")
            lines.append(f"| `{row['env_id']}` | {row['num_envs']} | {_rate(results, dummy)} | {row['median']:,.0f} "
                         f"| {'-' if ratio is None else f'{ratio:.2f}'} |")
    learners = [(k, row) for k, row in results.items() if row["kind"] == "learner" and row["backend"] == "torch"]
    if learners:
        lines += ["", "| learner training, robot=free | algorithm | torch, env-steps/s | jax, env-steps/s "
                  "| jax / torch (same rounds) |", "|---|---|---:|---:|---:|"]
        for key, row in learners:
            jax = key.replace(" backend=torch ", " backend=jax ")
            ratio = ratios.get(f"{key.replace(' backend=torch', '')}: jax / torch")
            lines.append(f"| `{row['env_id']}` | {row['algo']} | {row['median']:,.0f} | {_rate(results, jax)} "
                         f"| {'-' if ratio is None else f'{ratio:.2f}'} |")
    return "\n".join(lines)


if __name__ == "__main__":
    with open(sys.argv[1] if len(sys.argv) > 1 else "runs/speed.json") as fh:
        print(tables(json.load(fh)))
