"""Input checks shared by the feature modules (all raise ``ValueError`` naming the argument)."""

from __future__ import annotations

import numpy as np

from vsenvs._checks import as_array


def scalar_or_vector(name: str, value: object) -> np.ndarray:
    """``value`` as a finite float64 array of shape () or (N,)."""
    arr = as_array(name, value)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be a scalar or have shape (N,), got shape {arr.shape}")
    return arr


def same_shape(names: tuple[str, ...], arrays: tuple[np.ndarray, ...]) -> None:
    """Check that all arrays have the shape of the first one."""
    first = arrays[0].shape
    for name, arr in zip(names[1:], arrays[1:]):
        if arr.shape != first:
            raise ValueError(
                f"{name} must have the same shape as {names[0]} {first}, got shape {arr.shape} "
                f"(one entry per feature: mismatched lengths)"
            )


def positive_depth(name: str, Z: np.ndarray) -> np.ndarray:
    """Check that every depth is > 0 (the point is in front of the camera)."""
    if np.any(Z <= 0.0):
        bad = Z[Z <= 0.0] if Z.ndim else Z
        raise ValueError(f"{name} must be > 0 (points in front of the camera), got {np.atleast_1d(bad).tolist()}")
    return Z


def nonzero_vector(name: str, value: object, tol: float = 1e-12) -> np.ndarray:
    """A (3,) finite vector with norm > ``tol``, returned unit-normalised."""
    v = as_array(name, value, (3,))
    n = float(np.linalg.norm(v))
    if n <= tol:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {v.tolist()}")
    return v / n


def inverse_depth_plane_abc(name: str, value: object) -> np.ndarray:
    """(3,) coefficients (A, B, C) of the plane 1/Z = A x + B y + C."""
    return as_array(name, value, (3,))


def plane_abcd(name: str, value: object) -> np.ndarray:
    """(4,) coefficients (A, B, C, D) of the plane AX + BY + CZ + D = 0 with D != 0 (camera centre not on it)."""
    p = as_array(name, value, (4,))
    if abs(p[3]) <= 1e-12 * max(1.0, float(np.linalg.norm(p[:3]))):
        raise ValueError(
            f"{name} must be (A, B, C, D) of a plane AX + BY + CZ + D = 0 that does not contain the camera centre "
            f"(D != 0), got {p.tolist()}"
        )
    return p
