"""The convergence domain of the photometric law on PhotometricServo-v0, measured.

    python tools/photometric_domain.py                   # docs/results.md's table (30-60 min on 2 shared cores)
    python tools/photometric_domain.py --seeds 3 --translations 0.02 --rotations 0

For each initial displacement (a camera translation of norm t in a uniform direction, then a rotation of angle r
about a uniform axis, drawn until the plane covers 95 % of the first image), ``photometric-vs`` (ViSP's
Levenberg-Marquardt law, L at the desired image) runs for at most 300 steps on the free camera; an episode succeeds
when the camera holds within 1 mm and 0.1 degree of its desired pose for 0.2 s (the environment's criterion).
Four variants: raw or zero-mean normalised intensities, without or with a global illumination change drawn per
episode (gain uniform in [0.7, 1.3], offset in [-20, 20] grey levels). Prints a Markdown table of success rates
(with the median number of steps of the successful episodes) and the command line.
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np

import vsenvs  # noqa: F401  (registers the environments)
from baselines import make_baseline
from vsenvs.geometry import exp_so3, homogeneous, inverse

ILLUMINATION = {"gain": (0.7, 1.3), "offset": (-20.0, 20.0)}
VARIANTS = (("raw", False, False), ("raw, illumination change", False, True),
            ("normalised", True, False), ("normalised, illumination change", True, True))


def displaced_cMo(env, rng: np.random.Generator, t: float, r_deg: float) -> np.ndarray:
    """cMo of a camera displaced from its desired pose by a translation of norm t and a rotation of r degrees."""
    base = env.unwrapped
    for _ in range(1000):
        d = rng.normal(size=3)
        axis = rng.normal(size=3)
        cdMc = homogeneous(exp_so3(axis / np.linalg.norm(axis) * np.radians(r_deg)), d / np.linalg.norm(d) * t)
        cMo = inverse(cdMc) @ base.cdMo
        if base._coverage(cMo) >= 0.95:
            return cMo
    raise RuntimeError(f"no displacement of {t} m, {r_deg} deg keeps the plane in view")


def run(t: float, r_deg: float, normalized: bool, illumination: bool, seeds: int, feature_size: tuple[int, int],
        max_steps: int) -> tuple[float, float]:
    """(success rate, median steps of the successes) over ``seeds`` episodes."""
    env = gym.make("vsenvs/PhotometricServo-v0", robot="free", feature_size=feature_size,
                   illumination=ILLUMINATION if illumination else None, max_episode_steps=max_steps)
    policy = make_baseline("photometric-vs", env, normalized=normalized)
    wins, steps = 0, []
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        obs, info = env.reset(seed=1000 + seed, options={"cMo": displaced_cMo(env, rng, t, r_deg)})
        policy.reset()
        n = 0
        while n < max_steps:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs, info=info)[0])
            n += 1
            if terminated or truncated:
                break
        if info["is_success"]:
            wins += 1
            steps.append(n)
    env.close()
    return wins / seeds, float(np.median(steps)) if steps else float("nan")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="episodes per cell")
    parser.add_argument("--translations", type=float, nargs="+", default=[0.01, 0.02, 0.04, 0.06],
                        help="translation norms (m), swept with rotation 0")
    parser.add_argument("--rotations", type=float, nargs="+", default=[1.0, 2.0, 4.0],
                        help="rotation angles (deg), swept with translation 0")
    parser.add_argument("--combined", type=float, nargs=2, action="append", default=None, metavar=("T", "R"),
                        help="extra (translation m, rotation deg) cells; default (0.02, 1), (0.03, 2)")
    parser.add_argument("--feature-size", type=int, nargs=2, default=[120, 160], metavar=("H", "W"))
    parser.add_argument("--max-steps", type=int, default=300)
    args = parser.parse_args(argv)
    cells = [(t, 0.0) for t in args.translations] + [(0.0, r) for r in args.rotations if r > 0]
    cells += [tuple(c) for c in (args.combined or [(0.02, 1.0), (0.03, 2.0)])]
    header = "| translation (m) | rotation (deg) | " + " | ".join(v[0] for v in VARIANTS) + " |"
    print(f"Command: python tools/photometric_domain.py {' '.join(sys.argv[1:] if argv is None else argv)}".rstrip())
    print(f"Success rate over {args.seeds} episodes (median steps of the successes), feature image "
          f"{args.feature_size[1]} x {args.feature_size[0]}:\n")
    print(header)
    print("|" + "---|" * (2 + len(VARIANTS)))
    start = time.perf_counter()
    for t, r in cells:
        row = []
        for _, normalized, illumination in VARIANTS:
            rate, med = run(t, r, normalized, illumination, args.seeds, tuple(args.feature_size), args.max_steps)
            row.append(f"{100 * rate:.0f} %" + (f" ({med:.0f})" if np.isfinite(med) else ""))
        print(f"| {t:.2f} | {r:.0f} | " + " | ".join(row) + " |", flush=True)
    print(f"\n({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
