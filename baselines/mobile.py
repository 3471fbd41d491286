"""Baselines of the mobile base (MobileServo): IBVS through the base's Jacobian ``cVe eJe``.

``mobile-ibvs`` is a name of its own (``ibvs`` stays the camera-twist law of the reach environments): its action
is the base's (v, w), not a camera twist, so it overrides :meth:`BaselinePolicy.action`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines import laws
from baselines._base import BaselinePolicy, choice
from vsenvs._checks import as_array, check_choice
from vsenvs.envs.mobile_servo import point_depth_interaction

__all__ = ["MobileIBVSPolicy", "mobile_ibvs_velocity", "MOBILE_DEPTH_SOURCES"]

#: Where ``mobile-ibvs`` takes the depth Z of s = (x, log(Z / Z*)) and of L_s from.
MOBILE_DEPTH_SOURCES: tuple[str, ...] = ("estimated", "true")


def mobile_ibvs_velocity(L: np.ndarray, J: np.ndarray, e: np.ndarray,
                         gain: float | Sequence[float] | laws.AdaptiveGain) -> np.ndarray:
    """Base velocity ``(v, w) = -lambda (L cVe eJe)^+ e`` (ViSP ``servoPioneerPoint2DDepth``).

    Args:
        L: (m, 6) interaction matrix of the features (camera twist (v, w)).
        J: (6, 2) the base's camera Jacobian ``cVe eJe``.
        e: (m,) task error ``s - s*``.
        gain: constant gain (1/s), ``(l0, linf, slope0)`` or an :class:`~baselines.laws.AdaptiveGain`.

    Returns:
        (2,) (v, w) in m/s and rad/s; with L exact and ``L J`` invertible, ``e_dot = -lambda e``.
    """
    L = as_array("L", L, (None, 6))
    J = as_array("J", J, (6, 2))
    return laws.ibvs_velocity(L @ J, e, gain)


class MobileIBVSPolicy(BaselinePolicy):
    """``mobile-ibvs``: ``(v, w) = -lambda (L_s cVe eJe)^+ (s - s*)`` for s = (x, log(Z / Z*)) of one point.

    The 2 x 2 matrix ``L_s cVe eJe`` has the determinant ``cos(tau) X / Z^2`` (tau the camera's tilt, X the
    point's distance ahead of the axle): it is invertible whenever the point is ahead of the axle, hence for every
    point in front of a camera mounted on or ahead of the axle (docs/maths.md#mobile-servo); the law is ViSP's
    ``servoPioneerPoint2DDepth``. The action is ``env.unwrapped.base_velocity_to_action(v, w)``: scaled uniformly
    (direction kept) into the action box.

    Args:
        interaction: ``"current"`` L_s(x, y, Z), ``"desired"`` L_s(0, y*, Z*) (the goal's point, from
            ``info["desired_point"]``) or ``"mean"`` (their average).
        depth: ``"estimated"`` (default: the observer's Z-hat, in s and in L_s) or ``"true"`` (oracle).
        gain: constant gain lambda (1/s; default 1.0) or ``(l0, linf, slope0)``.
    """

    name = "mobile-ibvs"
    kinds = ("mobile-servo",)

    def __init__(self, env: Any, interaction: str = "current", depth: str = "estimated",
                 gain: float | Sequence[float] = 1.0) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.interaction = str(check_choice("interaction", interaction, laws.INTERACTION_CHOICES))
        self.depth = choice("depth", depth, MOBILE_DEPTH_SOURCES)
        self.gain = laws.make_gain(gain)
        self.oracle = self.depth == "true"

    def base_velocity(self, info: Mapping[str, Any]) -> np.ndarray:
        """(v, w) (2,) of the law at this step; zero when the point is lost or the depth is not positive."""
        x, y = (float(c) for c in np.asarray(info["image_points"], dtype=np.float64)[:2])
        Z_star = float(info["desired_depth"])
        key = "depths" if self.depth == "true" else "depth_estimates"
        Z = float(np.asarray(info[key], dtype=np.float64).reshape(-1)[0])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(Z) and Z > 0.0):
            return np.zeros(2)
        e = np.array([x, math.log(Z / Z_star)])
        L = None
        if self.interaction in ("current", "mean"):
            L = point_depth_interaction(x, y, Z)
        if self.interaction in ("desired", "mean"):
            p = np.asarray(info["desired_point"], dtype=np.float64)
            L_star = point_depth_interaction(p[0] / p[2], p[1] / p[2], p[2])
            L = L_star if L is None else 0.5 * (L + L_star)
        return mobile_ibvs_velocity(L, np.asarray(info["camera_jacobian"], dtype=np.float64), e, self.gain)

    def action(self, info: Mapping[str, Any]) -> np.ndarray:
        """The base velocity of the law mapped to the (2,) action (the base is not driven by a camera twist)."""
        vw = self.base_velocity(info)
        if vw.shape != (2,) or not np.all(np.isfinite(vw)):
            raise ValueError(f"baseline {self.spec!r}: its law returned {vw.tolist()} at t = {info.get('time')}; "
                             "a base velocity must be a finite (2,) vector (v, w)")
        return self.base.base_velocity_to_action(vw)
