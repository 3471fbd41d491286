"""Baselines of the dense-depth environment: ``active-dense``, the translation that maximises the mean squared
observability over the pixels of the dense photometric observer (``constant-velocity`` and ``random`` of
:mod:`baselines.active` also apply to it)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines._base import BaselinePolicy
from baselines.active import _centring
from vsenvs._checks import check_nonnegative, check_positive

__all__ = ["ActiveDensePolicy", "top_direction"]


def top_direction(M: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """The unit top eigenvector (3,) of the symmetric (3, 3) M, its sign continuous in time: on the side of
    ``previous`` (a unit 3-vector), or, without one, backwards (``e_z < 0``) when it has a noticeable optical-axis
    component (|e_z| > 0.1) and otherwise with its larger image-plane component positive."""
    vals, vecs = np.linalg.eigh(np.asarray(M, dtype=np.float64))
    e = vecs[:, -1].copy()
    if previous is not None:
        if float(e @ previous) < 0.0:
            e = -e
    elif abs(e[2]) > 0.1:
        e = -e if e[2] > 0.0 else e
    elif e[int(np.argmax(np.abs(e[:2])))] < 0.0:
        e = -e
    return e / np.linalg.norm(e)


class ActiveDensePolicy(BaselinePolicy):
    """``active-dense``: translate along the direction that maximises the mean squared observability of the
    dense observer over the pixels, ``mean_pi (grad Y . psi(v))^2 = v^T M v`` with ``M = mean_pi a a^T``, ``a =
    (-Y_x, -Y_y, x Y_x + y Y_y)`` (normalized-coordinate gradients of the measured image, every pixel of the working
    image; the sum over the pixels would give the same direction): the top eigenvector of M at the speed budget,
    its sign kept continuous in time (:func:`top_direction`); the rotation keeps the scene centred
    (:func:`baselines.laws.centring_rotation` on the plane centre ``info["centroid"]`` at the observer's scene depth
    ``info["centroid_depth"]``). M is recomputed from every new image (``env.unwrapped.observability_matrix()``);
    reads no ground truth.

    Args:
        speed: |v| in m/s (default the env's ``max_linear_velocity``).
        centring_gain: rate (1/s) at which the plane centre is brought to the image centre (0 disables).
    """

    name = "active-dense"
    kinds = ("dense",)

    def __init__(self, env: Any, speed: float | None = None, centring_gain: float = 1.0) -> None:
        super().__init__(env, **self.non_default(locals()))
        if not callable(getattr(self.base, "observability_matrix", None)):
            raise ValueError("active-dense needs env.unwrapped.observability_matrix() (the dense-depth environment)")
        self.speed = check_positive("speed", self.max_linear_velocity if speed is None else speed)
        if self.speed > self.max_linear_velocity * (1.0 + 1e-9):
            raise ValueError(f"speed must be <= the env's max_linear_velocity ({self.max_linear_velocity}), "
                             f"got {self.speed}")
        self.centring_gain = check_nonnegative("centring_gain", centring_gain)
        self._reset_state()

    def _reset_state(self) -> None:
        self._direction: np.ndarray | None = None

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        self._direction = top_direction(self.base.observability_matrix(), self._direction)
        v = self.speed * self._direction
        return np.concatenate([v, _centring(info, v, self.centring_gain)])
