"""Timings of the bare simulator operations an environment step is made of (for ``vsenvs speed``).

Each function returns the per-call durations in seconds of ``n`` calls after one warm-up call, measured with
``time.perf_counter``.
"""

from __future__ import annotations

import time

import numpy as np

from vsenvs.camera import PinholeCamera
from vsenvs.sim.robots import PANDA_HOME_Q, PandaRobot
from vsenvs.sim.simulation import Simulation

__all__ = ["time_step_simulation", "time_pybullet_jacobian", "time_render_targets"]


def _timed(fn, n: int) -> np.ndarray:
    fn()  # warm-up: the first call builds what later calls reuse (the targets' bodies, solver state)
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def time_step_simulation(n: int = 500) -> np.ndarray:
    """One ``stepSimulation`` of a scene holding the Panda (velocity motors on, 240 Hz)."""
    with Simulation() as sim:
        arm = PandaRobot(sim, control_mode="dynamic")
        arm.reset()
        return _timed(lambda: sim.step(1), n)


def time_pybullet_jacobian(n: int = 500) -> np.ndarray:
    """One ``calculateJacobian`` of the Panda's hand at the home pose."""
    with Simulation() as sim:
        arm = PandaRobot(sim, control_mode="dynamic")
        arm.reset()
        q_all = list(PANDA_HOME_Q) + [0.04, 0.04]
        return _timed(lambda: sim.jacobian("panda", 8, [0.0, 0.0, 0.05], q_all), n)


def time_render_targets(camera: PinholeCamera, n: int = 200, n_markers: int = 4,
                        renderer: str = "pybullet") -> np.ndarray:
    """One eye-in-hand render of ``n_markers`` point markers alone (8 mm, 0.5 m ahead, the markers of the point
    environments), at the camera's image size, by ``renderer``; ``n_markers=0``: an empty frame (the floor of a
    render's cost at that size)."""
    with Simulation(ground=False, renderer=renderer) as sim:
        wMc = np.eye(4)
        if n_markers:
            wP = np.column_stack([np.linspace(-0.05, 0.05, n_markers), np.zeros(n_markers),
                                  np.full(n_markers, 0.5)])
            sim.add_points("markers", wP, radius=0.008)
        return _timed(lambda: sim.render(camera, wMc), n)
