"""Finite differences of the true feature motion, shared by the feature tests.

The camera moves by the twist ``u dt`` (SE(3) exponential): its new pose in the current camera frame is
``cMc' = exp_se3(u dt)`` and a static point ``cP`` becomes ``c'P = inverse(cMc') cP``. A test gives a function
``feature(cMc')`` that recomputes the feature from the moved geometry; the numerical interaction matrix is the
central difference ``(s(+dt) - s(-dt)) / (2 dt)`` for each of the six twist components.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from vsenvs.geometry import exp_se3, exp_so3, inverse

DT = 1e-5
FD_TOL = 1e-6


class FiniteDifferences:
    """Helpers to move geometry with the camera and to compare an analytic matrix with central differences."""

    dt = DT
    tol = FD_TOL

    @staticmethod
    def move_points(cP: np.ndarray, cMc2: np.ndarray) -> np.ndarray:
        """(N, 3) or (3,) camera-frame points expressed in the moved camera frame c'."""
        c2Mc = inverse(cMc2)
        return cP @ c2Mc[:3, :3].T + c2Mc[:3, 3]

    @staticmethod
    def move_direction(d: np.ndarray, cMc2: np.ndarray) -> np.ndarray:
        """A direction (free vector) expressed in the moved camera frame."""
        return cMc2[:3, :3].T @ d

    @staticmethod
    def numeric(feature: Callable[[np.ndarray], np.ndarray], angles: Sequence[int] = (),
                dt: float = DT) -> np.ndarray:
        """(k, 6) central-difference matrix of ``feature(cMc')``; entries in ``angles`` are wrapped."""
        cols = []
        for k in range(6):
            e = np.zeros(6)
            e[k] = dt
            d = np.atleast_1d(np.asarray(feature(exp_se3(e)), dtype=float) - feature(exp_se3(-e)))
            idx = list(angles)
            d[idx] = (d[idx] + np.pi) % (2.0 * np.pi) - np.pi
            cols.append(d / (2.0 * dt))
        return np.column_stack(cols)

    @staticmethod
    def column_errors(L_num: np.ndarray, L: np.ndarray) -> np.ndarray:
        """(6,) relative error of each twist column, ``|dL_k| / max(|L_k|, 1e-3 |L|)``."""
        L_num, L = np.atleast_2d(L_num), np.atleast_2d(L)
        assert L_num.shape == L.shape
        floor = 1e-3 * np.linalg.norm(L)
        return np.linalg.norm(L_num - L, axis=0) / np.maximum(np.linalg.norm(L, axis=0), floor)

    def assert_matches(self, feature: Callable[[np.ndarray], np.ndarray], L: np.ndarray,
                       angles: Sequence[int] = (), tol: float | None = None) -> float:
        """Assert every column of ``L`` matches the finite differences; return the largest relative error."""
        err = self.column_errors(self.numeric(feature, angles), L)
        limit = self.tol if tol is None else tol
        assert np.all(err < limit), f"finite-difference mismatch per twist component: {err}"
        return float(err.max())


@pytest.fixture
def fd() -> FiniteDifferences:
    return FiniteDifferences()


@pytest.fixture
def random_rotation() -> Callable[[np.random.Generator], np.ndarray]:
    def make(rng: np.random.Generator) -> np.ndarray:
        return exp_so3(rng.uniform(-np.pi, np.pi, 3) / np.sqrt(3.0))

    return make
