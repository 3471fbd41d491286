"""``python -m vsenvs.compile``: compile and cache every numba kernel of the environments once, after installation.

The kernels are compiled on first use (``cache=True``), which makes the first ``reset`` + ``step`` of an environment
in a fresh installation take 15-30 s (the figures are in docs/speed.md#first-use). This command runs every
environment (both robots, projected and detected features, the rendered observation) and the batched vector
environment for a few steps, so that the kernels are in the cache (next to the sources, or in ``NUMBA_CACHE_DIR``;
see :mod:`vsenvs`) and later processes load them in about a second. ``make install`` (and so every ``make`` target)
runs it.

Usage: ``python -m vsenvs.compile [--envs ID ...] [--quiet]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

import vsenvs
from vsenvs.registry import ROBOTS, env_spec

__all__ = ["compile_kernels", "main"]


def compile_kernels(env_ids: Sequence[str] | None = None, steps: int = 3,
                    log: bool = False) -> dict[str, float]:
    """Run every environment of ``env_ids`` (default: all) so that its kernels compile and are cached.

    Each id is made with each robot it accepts, with projected and with detected (``measurement="image"``) features and
    ``obs_mode="rgb+features"``, reset and stepped ``steps`` times with a fixed action; ids that support it also
    run :func:`vsenvs.make_vec`. Returns the seconds spent per id.
    """
    ids = tuple(vsenvs.ENV_IDS if not env_ids else env_ids)
    for env_id in ids:
        env_spec(env_id)  # ValueError naming the registered ids
    action = np.full(6, 0.1, dtype=np.float32)  # the batched vector env's (camera twists)
    seconds: dict[str, float] = {}
    for env_id in ids:
        start = time.perf_counter()
        for robot in getattr(env_spec(env_id), "robots", ROBOTS):
            made = 0
            for measurement in ("projection", "image"):
                try:
                    env = gym.make(env_id, robot=robot, measurement=measurement, obs_mode="rgb+features")
                except ValueError as exc:
                    if "measurement" in str(exc) and (made or measurement == "projection"):
                        continue  # an environment with one measurement only (projected, or the image itself)
                    raise
                made += 1
                try:
                    env.reset(seed=0)
                    a = np.full(env.action_space.shape, 0.1, dtype=np.float32)
                    for _ in range(steps):
                        env.step(a)
                finally:
                    env.close()
        if env_spec(env_id).vector:
            venv = vsenvs.make_vec(env_id, 2)
            try:
                venv.reset(seed=0)
                for _ in range(steps):
                    venv.step(np.tile(action, (2, 1)))
            finally:
                venv.close()
        seconds[env_id] = time.perf_counter() - start
        if log:
            print(f"{env_id:<32} {seconds[env_id]:6.1f} s", flush=True)
    return seconds


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vsenvs.compile", description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="*", default=None, metavar="ID", help="environment ids (default: all)")
    parser.add_argument("--quiet", action="store_true", help="print nothing")
    ns = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        compile_kernels(ns.envs, log=not ns.quiet)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    if not ns.quiet:
        print(f"compiled and cached in {time.perf_counter() - start:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
