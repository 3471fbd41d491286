"""Convergence set of the eye-to-hand laws against the initial rotation of the marker (EyeToHandReach-v0).

    python tools/eye_to_hand_starts.py free 30 1000 "ibvs:interaction=current,depth=true;pbvs:pose=estimated"
    # robot, episodes per angle, first seed, specs separated by ";"

For each rotation angle (30 to 180 degrees) the marker's initial pose in the camera is the desired pose displaced by
the environment's own translation draw (uniform in [-0.1, 0.1]^2 x [-0.1, 0.25] m) and a rotation of that angle
about an axis uniform on the sphere (redrawn until every point is 20 px inside the image; on the Panda also until the
goal is reachable); each spec runs the same starts. Prints the success rate and the outcomes (success, lost: a point
left the image, timeout) per angle and spec.
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

import vsenvs  # noqa: F401  (registers the ids)
from baselines import finish_episode, make_baseline
from vsenvs.envs.ibvs_reach import DEFAULT_CDMO, SQUARE_POINTS
from vsenvs.geometry import exp_so3, inverse

ANGLES_DEG = (30, 60, 90, 120, 150, 180)


def draw_start(rng: np.random.Generator, env, angle_deg: float) -> np.ndarray:
    """A start cMo at rotation ``angle_deg`` from the desired pose, visible and (on the Panda) with a reachable goal."""
    base = env.unwrapped
    wMe = base.robot.camera_pose()
    for _ in range(1000):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        cMo = DEFAULT_CDMO.copy()
        cMo[:3, :3] = exp_so3(axis * np.radians(angle_deg)) @ DEFAULT_CDMO[:3, :3]
        cMo[:3, 3] += rng.uniform([-0.1, -0.1, -0.1], [0.1, 0.1, 0.25])
        cP = SQUARE_POINTS @ cMo[:3, :3].T + cMo[:3, 3]
        if not np.all(cP[:, 2] > 0.1) or not np.all(base.camera.in_image(base.camera.project(cP).pixels, 20.0)):
            continue
        if base.robot.can_reach(wMe @ inverse(cMo) @ DEFAULT_CDMO):
            return cMo
    raise RuntimeError(f"no visible, reachable start at {angle_deg} degrees in 1000 draws")


def run(robot: str, episodes: int, first_seed: int, specs: list[str]) -> dict[tuple[str, int], list[str]]:
    env = gym.make("vsenvs/EyeToHandReach-v0", robot=robot)
    policies = {spec: make_baseline(spec, env) for spec in specs}
    outcomes: dict[tuple[str, int], list[str]] = {(s, a): [] for s in specs for a in ANGLES_DEG}
    for angle in ANGLES_DEG:
        for seed in range(first_seed, first_seed + episodes):
            env.unwrapped.robot.reset()
            cMo = draw_start(np.random.default_rng(seed), env, angle)
            for spec, policy in policies.items():
                obs, info = env.reset(seed=seed, options={"cMo": cMo})
                policy.reset(seed=seed)
                info, _ = finish_episode(env, policy, obs, info)
                outcomes[(spec, angle)].append("success" if info["is_success"] else
                                               "lost" if not info["visible"] else "timeout")
    env.close()
    return outcomes


def main(argv: list[str]) -> None:
    robot, episodes, first_seed = argv[0], int(argv[1]), int(argv[2])
    specs = argv[3].split(";")
    outcomes = run(robot, episodes, first_seed, specs)
    print(f"EyeToHandReach-v0, robot={robot}, {episodes} starts per angle from seed {first_seed}")
    print("| policy | " + " | ".join(f"{a} deg" for a in ANGLES_DEG) + " |")
    print("|---|" + "---|" * len(ANGLES_DEG))
    for spec in specs:
        cells = []
        for a in ANGLES_DEG:
            o = outcomes[(spec, a)]
            cells.append(f"{o.count('success') / len(o):.0%} ({o.count('lost')} lost, {o.count('timeout')} timeout)")
        print(f"| `{spec}` | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
