"""Final pose and map errors of the ActiveSLAM baselines on the seeds of a benchmark (``vsenvs bench`` does not
report them separately): ``python tools/slam_errors.py --episodes 20 --seed 1000`` prints a Markdown table of the
success rate, the collisions, the time to the goal and the final pose and map errors (medians [Q1, Q3])."""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import vsenvs  # noqa: F401
from baselines import make_baseline, play_episode


def run(policy: str, seeds: range) -> np.ndarray:
    """(len(seeds), 5): success, collision, episode time (s), final pose error (m), final map error (m)."""
    env = gym.make("vsenvs/ActiveSLAM-v0")
    pol = make_baseline(policy, env)
    out = []
    for seed in seeds:
        info, steps = play_episode(env, pol, seed)
        out.append((info["is_success"], info["collision"], steps * env.unwrapped.dt, info["pose_error"],
                    info["map_error"]))
    env.close()
    return np.array(out, dtype=float)


def _q(x: np.ndarray) -> str:
    q1, q2, q3 = np.percentile(x, [25, 50, 75])
    return f"{q2:.3f} [{q1:.3f}, {q3:.3f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--policies", default="go-to-goal,dwa,active-slam,random")
    args = parser.parse_args()
    seeds = range(args.seed, args.seed + args.episodes)
    print("| policy | success | collisions | time to goal (s), successful episodes | final pose error (m) "
          "| final map error (m) |")
    print("|---|---|---|---|---|---|")
    for policy in args.policies.split(","):
        r = run(policy, seeds)
        ok = r[:, 0] > 0
        time = _q(r[ok, 2]) if ok.any() else "never"
        print(f"| {policy} | {ok.mean():.0%} ({int(ok.sum())}/{len(r)}) | {int(r[:, 1].sum())} | {time} "
              f"| {_q(r[:, 3])} | {_q(r[:, 4])} |")


if __name__ == "__main__":
    main()
