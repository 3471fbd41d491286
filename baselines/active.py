"""Active-estimation baselines: ``active-sfm``, its passive reference ``constant-velocity``, ``vi-excitation`` for
the visual-inertial calibration, and ``random``.

The first three keep the target in view with the rotation of :func:`baselines.laws.centring_rotation`, which centres
the target's image centroid ``info["centroid"]`` using the observer's depth of it ``info["centroid_depth"]``
(an estimate, not ground truth) and compensates the image motion caused by the translation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines import laws
from baselines._base import BaselinePolicy, env_family
from baselines.observability import GRADIENT_MODES, has_observability, observability_gradient
from vsenvs._checks import as_array, check_choice, check_int, check_nonnegative, check_positive
from vsenvs.registry import KINDS

__all__ = [
    "DEFAULT_DIRECTION",
    "DEFAULT_DIRECTIONS",
    "ActiveSfMPolicy",
    "ConstantVelocityPolicy",
    "RandomPolicy",
    "VIExcitationPolicy",
    "excitation_twist",
]

DEFAULT_DIRECTION: tuple[float, float, float] = (0.2, 0.1, -1.0)
"""Initial direction of the linear velocity of ``active-sfm`` (and the direction of ``constant-velocity``), camera
frame, normalised on use, for the point, sphere and plane environments: mostly backwards along the optical axis,
slightly sideways. Motion along the optical axis is the least informative for a centred target (see
docs/maths.md#point-observability-maximum); the active law turns it sideways, the passive reference keeps it. Backwards
keeps the camera away from the target."""

DEFAULT_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "PointDepth": DEFAULT_DIRECTION,
    "SphereRadius": DEFAULT_DIRECTION,
    "PlaneStructure": DEFAULT_DIRECTION,
    # In the image plane: moving away from a 2 m cylinder brings its caps into view (the env's failure), and for
    # an axis roughly parallel to the image plane the in-plane direction is informative only across the axis.
    "CylinderRadius": (1.0, 0.5, 0.0),
    "DenseDepth": DEFAULT_DIRECTION,
}
"""Default direction per environment family (:func:`baselines._base.env_family`)."""


def _unit(name: str, direction: Sequence[float]) -> np.ndarray:
    d = as_array(name, direction, (3,))
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {d.tolist()}")
    return d / n


def _centring(info: Mapping[str, Any], v: np.ndarray, gain: float) -> np.ndarray:
    """Angular velocity centring info["centroid"] (depth info["centroid_depth"]) given v; zero if unknown."""
    if gain == 0.0 or "centroid" not in info or "centroid_depth" not in info:
        return np.zeros(3)
    c = np.asarray(info["centroid"], dtype=np.float64).reshape(-1)
    Z = float(info["centroid_depth"])
    if c.shape != (2,) or not np.all(np.isfinite(c)) or not np.isfinite(Z) or Z <= 0.0:
        return np.zeros(3)
    return laws.centring_rotation(c[0], c[1], Z, v, gain)


class _SpeedPolicy(BaselinePolicy):
    """Shared arguments of ``active-sfm`` and ``constant-velocity``: speed, direction and centring gain."""

    kinds: tuple[str, ...] = ("estimation",)

    def _setup(self, speed: float | None, direction: Sequence[float] | None, centring_gain: float) -> None:
        self.speed = check_positive("speed", self.max_linear_velocity if speed is None else speed)
        if self.speed > self.max_linear_velocity * (1.0 + 1e-9):
            raise ValueError(f"speed must be <= the env's max_linear_velocity ({self.max_linear_velocity}), "
                             f"got {self.speed}")
        if direction is None:
            direction = DEFAULT_DIRECTIONS.get(env_family(self.env), DEFAULT_DIRECTION)
        self.direction = _unit("direction", direction)
        self.centring_gain = check_nonnegative("centring_gain", centring_gain)


class ActiveSfMPolicy(_SpeedPolicy):
    """``active-sfm``: the active structure-from-motion law of Spica et al., IEEE T-RO 2014 (docs/maths.md#active-law).

    ``v_dot = k1 v/|v|^2 (|v0| - |v|) + k2 (I - v v^T/|v|^2) g``, integrated with the env's dt (explicit Euler)
    from ``v0 = speed * direction``, where g is the observability ascent direction of
    ``env.unwrapped.observability(v)`` (:mod:`baselines.observability`). The rotation keeps the target centred
    (:func:`baselines.laws.centring_rotation`). Reads no ground truth.

    Args:
        speed: |v0| in m/s (default the env's ``max_linear_velocity``).
        direction: direction of v0 (default :data:`DEFAULT_DIRECTIONS` of the env: :data:`DEFAULT_DIRECTION`, or
            ``(1, 0.5, 0)`` for CylinderRadius).
        k1: speed-regulation gain (m/s^2; default ``2 * speed``: |v| relaxes at 2/s).
        k2: observability-ascent gain (1/s with the normalized gradient).
        gradient: ``"normalized"`` (default) or ``"raw"``.
        centring_gain: rate (1/s) at which the target centroid is brought to the image centre (0 disables).
    """

    name = "active-sfm"

    def __init__(self, env: Any, speed: float | None = None, direction: Sequence[float] | None = None,
                 k1: float | None = None, k2: float = 2.0, gradient: str = "normalized",
                 centring_gain: float = 1.0) -> None:
        super().__init__(env, **self.non_default(locals()))
        if not has_observability(env):
            raise ValueError("active-sfm needs env.unwrapped.observability(v) (an estimation environment)")
        self._setup(speed, direction, centring_gain)
        self.k1 = check_positive("k1", 2.0 * self.speed if k1 is None else k1)
        self.k2 = check_nonnegative("k2", k2)
        self.gradient = str(check_choice("gradient", gradient, GRADIENT_MODES))
        self._reset_state()

    def _reset_state(self) -> None:
        self.v = self.speed * self.direction

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        v = self.v.copy()
        u = np.concatenate([v, _centring(info, v, self.centring_gain)])
        _, g = observability_gradient(self.env, v, self.gradient)
        self.v = v + self.dt * laws.active_sfm_acceleration(v, self.speed, g, self.k1, self.k2)
        return u


class ConstantVelocityPolicy(_SpeedPolicy):
    """``constant-velocity``: the passive reference of ``active-sfm``: ``v = speed * direction`` held constant
    (the active law's initial velocity), with the same centring rotation. Reads no ground truth.

    Args:
        speed: m/s (default the env's ``max_linear_velocity``).
        direction: default :data:`DEFAULT_DIRECTIONS` of the env (the active law's initial direction).
        centring_gain: 1/s (0 disables the rotation).
    """

    name = "constant-velocity"
    kinds = ("estimation", "dense")

    def __init__(self, env: Any, speed: float | None = None, direction: Sequence[float] | None = None,
                 centring_gain: float = 1.0) -> None:
        super().__init__(env, **self.non_default(locals()))
        self._setup(speed, direction, centring_gain)

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        v = self.speed * self.direction
        return np.concatenate([v, _centring(info, v, self.centring_gain)])


class RandomPolicy(BaselinePolicy):
    """``random``: actions uniform in the env's action space, from a ``np.random.Generator`` seeded with ``seed``.

    ``reset(seed)`` re-seeds (``reset()`` without a seed keeps the stream going). Needs no ``info``.
    """

    name = "random"
    kinds = KINDS
    needs_info = False

    def __init__(self, env: Any, seed: int | None = None) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.seed = None if seed is None else check_int("seed", seed, minimum=0)
        self.rng = np.random.default_rng(seed)
        space = env.action_space
        self._low = np.asarray(space.low, dtype=np.float64)
        self._high = np.asarray(space.high, dtype=np.float64)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True,
                info: Any = None) -> tuple[np.ndarray, Any]:
        """A uniform random action (float32 (6,)); ``deterministic`` does not make it deterministic."""
        a = self.rng.uniform(self._low, self._high).astype(np.float32)
        return (a[None, :] if isinstance(info, (list, tuple)) else a), state


def excitation_twist(t: float, angular_amplitudes: Sequence[float], angular_frequencies: Sequence[float],
                     linear_amplitude: float,
                     linear_frequencies: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The open-loop excitation of ``vi-excitation`` and its first two angular derivatives at time ``t``.

    ``w_i(t) = a_i sin(f_i t + phi_i)`` on each camera axis, phases ``phi = (0, 1, 2)``, at pairwise
    incommensurate frequencies, so that ``w`` keeps changing direction in 3-D (the camera-to-IMU rotation needs
    rotations about every axis, not only a large ``|w_dot x w_ddot|``); ``v(t) = b (sin(g1 t), sin(g2 t + 1),
    sin(g3 t + 2))`` adds a translational excitation (0 by default: the orbit below already accelerates the IMU).

    Returns:
        ``(v (3,), w (3,), w_dot (3,), w_ddot (3,))`` in m/s, rad/s, rad/s^2, rad/s^3 (camera frame).
    """
    amp = np.asarray(angular_amplitudes, dtype=np.float64)
    f = np.asarray(angular_frequencies, dtype=np.float64)
    phase = f * float(t) + np.array([0.0, 1.0, 2.0])
    s, c = np.sin(phase), np.cos(phase)
    w, wd, wdd = amp * s, amp * f * c, -amp * f * f * s
    g = np.asarray(linear_frequencies, dtype=np.float64)
    v = float(linear_amplitude) * np.sin(g * float(t) + np.array([0.0, 1.0, 2.0]))
    return v, w, wd, wdd


class VIExcitationPolicy(BaselinePolicy):
    """``vi-excitation``: a rich open-loop motion for the visual-inertial observer of Scandaroli et al., IROS 2011,
    whose camera-IMU rotation is observable only while ``|w_dot x w_ddot| > delta > 0`` (docs/maths.md#k3-schedule; the
    env schedules the observer's gain k3 on delta around 10 rad^2/s^5).

    The angular velocity is ``w = w_e(t) + w_c`` with ``w_e`` of :func:`excitation_twist` at ``info["time"]``; the
    camera orbits the target's centre ``c`` (``info["centroid"]`` at depth ``info["centroid_depth"]``, camera
    frame) with ``v = v_e(t) - w_e x c``, so the target stays put in the image whatever the rotation, and
    ``w_c = centring_rotation(centroid, depth, v_e)`` removes the image motion left by ``v_e`` and any drift
    (exact for the centre itself: its image then moves as ``-centring_gain e``). Large attitude changes thus keep
    the target in view and excite the accelerometer against gravity.

    With the defaults (a = (1.0, 0.8, 0.9) rad/s, f = (2.0, 2.7, 3.3) rad/s) the open-loop ``|w_dot x w_ddot|``
    has median 19.5 rad^2/s^5 and exceeds the k3 threshold of 10 95 % of the time (over 600 s); the attitude swings
    by up to ``a_i / f_i``, about 0.5 rad. Measured on VisualInertialCalib-v0 (robot="free", seeds 0-2): the
    camera-to-IMU rotation error falls from 3-5 degrees to 0.004-0.011 degree and the episode ends in success
    within 30-39 s (``python -m pytest tests/baselines -k vi_excitation -s``).

    Args:
        angular_amplitudes: (a1, a2, a3) in rad/s, each at most the env's max_angular_velocity.
        angular_frequencies: (f1, f2, f3) in rad/s, pairwise incommensurate.
        linear_amplitude: b (m/s) of the additional translational excitation (0 disables it).
        linear_frequencies: (g1, g2, g3) in rad/s.
        centring_gain: 1/s (0 disables the feedback and the orbiting, leaving the pure open-loop twist).
    """

    name = "vi-excitation"
    kinds = ("visual-inertial",)

    def __init__(self, env: Any, angular_amplitudes: Sequence[float] = (1.0, 0.8, 0.9),
                 angular_frequencies: Sequence[float] = (2.0, 2.7, 3.3), linear_amplitude: float = 0.0,
                 linear_frequencies: Sequence[float] = (1.3, 1.9, 2.3), centring_gain: float = 1.0) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.angular_amplitudes = as_array("angular_amplitudes", angular_amplitudes, (3,))
        if np.any(self.angular_amplitudes <= 0.0):
            raise ValueError(f"angular_amplitudes must be > 0, got {self.angular_amplitudes.tolist()}")
        self.angular_frequencies = as_array("angular_frequencies", angular_frequencies, (3,))
        if np.any(self.angular_frequencies <= 0.0):
            raise ValueError(f"angular_frequencies must be > 0, got {self.angular_frequencies.tolist()}")
        self.linear_amplitude = check_nonnegative("linear_amplitude", linear_amplitude)
        self.linear_frequencies = as_array("linear_frequencies", linear_frequencies, (3,))
        if np.any(self.linear_frequencies <= 0.0):
            raise ValueError(f"linear_frequencies must be > 0, got {self.linear_frequencies.tolist()}")
        self.centring_gain = check_nonnegative("centring_gain", centring_gain)
        peak = float(np.max(self.angular_amplitudes))
        if peak > self.max_angular_velocity:
            raise ValueError(f"angular_amplitudes peak at {peak:.3g} rad/s, above the env's max_angular_velocity "
                             f"({self.max_angular_velocity}); lower them")
        if self.linear_amplitude * math.sqrt(3.0) > self.max_linear_velocity:
            raise ValueError(f"linear_amplitude * sqrt(3) exceeds the env's max_linear_velocity "
                             f"({self.max_linear_velocity}); lower linear_amplitude")

    def excitation(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(v_e, w_e, w_e_dot, w_e_ddot)`` of the open-loop part at time t (s)."""
        return excitation_twist(t, self.angular_amplitudes, self.angular_frequencies, self.linear_amplitude,
                                self.linear_frequencies)

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        t = float(info.get("time", 0.0))
        v_e, w_e, _, _ = self.excitation(t)
        centre = _target_centre(info) if self.centring_gain > 0.0 else None
        if centre is None:
            return np.concatenate([v_e, w_e])
        v = v_e - np.cross(w_e, centre)
        return np.concatenate([v, w_e + _centring(info, v_e, self.centring_gain)])


def _target_centre(info: Mapping[str, Any]) -> np.ndarray | None:
    """Camera-frame position (3,) of the target centroid from info["centroid"] and info["centroid_depth"]."""
    if "centroid" not in info or "centroid_depth" not in info:
        return None
    c = np.asarray(info["centroid"], dtype=np.float64).reshape(-1)
    Z = float(info["centroid_depth"])
    if c.shape != (2,) or not np.all(np.isfinite(c)) or not np.isfinite(Z) or Z <= 0.0:
        return None
    return Z * np.array([c[0], c[1], 1.0])
