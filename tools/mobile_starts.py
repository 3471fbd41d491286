"""Success of a MobileServo baseline against the start: the camera's distance to the post and the post's bearing.

    python tools/mobile_starts.py mobile-ibvs 200 1000      # spec, episodes, first seed

Prints the success rate per bin of the starting distance D (camera to the post's axis, m), of the bearing |beta|
(deg, from the optical axis) and of the lateral offset D |sin beta| (m), and the failures (seed, D, beta, the
initial depth estimate over the true depth, final task error).
"""

from __future__ import annotations

import math
import sys

import gymnasium as gym
import numpy as np

import vsenvs  # noqa: F401  (registers the ids)
from baselines import finish_episode, make_baseline
from vsenvs.sim.diffdrive import CAMERA_FORWARD


def run(spec: str, episodes: int, first_seed: int) -> list[dict]:
    env = gym.make("vsenvs/MobileServo-v0")
    policy = make_baseline(spec, env)
    rows = []
    for seed in range(first_seed, first_seed + episodes):
        obs, info = env.reset(seed=seed)
        x, y, th = info["base_pose"]
        d = info["target_position"] - (np.array([x, y]) + CAMERA_FORWARD * np.array([math.cos(th), math.sin(th)]))
        beta = math.degrees(float(np.angle(np.exp(1j * (math.atan2(d[1], d[0]) - th)))))
        factor = float(info["depth_estimates"][0] / info["depths"][0])
        policy.reset(seed=seed)
        info, _ = finish_episode(env, policy, obs, info)
        outcome = "success" if info["is_success"] else ("lost" if not info["visible"] else "timeout")
        rows.append({"seed": seed, "D": float(np.linalg.norm(d)), "beta": beta, "factor": factor,
                     "outcome": outcome, "task_error": float(info["task_error"])})
    env.close()
    return rows


def summary(rows: list[dict]) -> str:
    D = np.array([r["D"] for r in rows])
    beta = np.abs([r["beta"] for r in rows])
    lateral = D * np.sin(np.radians(beta))
    ok = np.array([r["outcome"] == "success" for r in rows])
    lines = [f"success {ok.mean():.1%} over {len(rows)} episodes; outcomes: "
             + ", ".join(f"{o} {sum(r['outcome'] == o for r in rows)}" for o in ("success", "lost", "timeout"))]
    for name, values, edges in (("D (m)", D, (0.6, 1.0, 1.4, 2.0, 3.0)), ("|beta| (deg)", beta, (0, 10, 20, 35)),
                                ("lateral offset (m)", lateral, (0.0, 0.1, 0.3, 2.0))):
        cells = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (values >= lo) & (values < hi + (1e-9 if hi == edges[-1] else 0.0))
            cells.append(f"[{lo}, {hi}): {ok[sel].mean():.0%} of {int(sel.sum())}" if sel.any() else f"[{lo}, {hi}): -")
        lines.append(f"{name}: " + "; ".join(cells))
    fails = [r for r in rows if r["outcome"] != "success"]
    lines.append("failures (seed, D, beta, Z-hat0/Z, final task error): " + ", ".join(
        f"({r['seed']}, {r['D']:.2f}, {r['beta']:+.1f}, {r['factor']:.2f}, {r['task_error']:.3f})" for r in fails))
    return "\n".join(lines)


if __name__ == "__main__":
    args = sys.argv[1:]
    spec = args[0] if args else "mobile-ibvs"
    n = int(args[1]) if len(args) > 1 else 200
    first = int(args[2]) if len(args) > 2 else 1000
    print(summary(run(spec, n, first)))
