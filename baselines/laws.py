"""Analytic control laws of visual servoing and active estimation, as pure numpy functions.

Conventions (docs/conventions.md): a camera twist is ``u = (v, w)`` in the current camera frame, linear first (m/s,
rad/s); a static point moves as ``dP/dt = -v - w x P``; the task error is ``e = s - s*``. References are to the sections
of docs/maths.md:

* docs/maths.md#control-laws: IBVS ``u = -lambda L^+ e`` (:func:`ibvs_velocity`, :func:`select_interaction`), ViSP's
  adaptive gain (:class:`AdaptiveGain`), PBVS in its two forms (:func:`pbvs_velocity`), and the uniform velocity
  saturation (:func:`saturate_twist`);
* docs/maths.md#hybrid-vs: 2 1/2 D visual servoing and the (c*tc, x, theta u_z) scheme (:func:`hybrid_velocity`);
* docs/maths.md#active-law: the active structure-from-motion law (:func:`active_sfm_acceleration`) and the rotation that
  keeps a point in view whatever the translation (:func:`centring_rotation`);
* docs/maths.md#coupling: the large projection operator on the task norm and ViSP's blend with the classical projector
  (:func:`large_projection_operator`, :func:`blended_projection_operator`), the second-order law on
  ``nu = ||e||`` (:func:`norm_second_order_acceleration`), the classical second-order law it switches to near
  convergence (:func:`classical_second_order_acceleration`), and the alignment residual ``delta`` that decides the
  switch (:func:`alignment_residual`, :func:`alignment_gradient`);
* docs/maths.md#moving-target: target tracking, the PI law (:func:`integral_update`, :func:`pi_velocity`) and the
  feed-forward law (:func:`feedforward_velocity`) on the target's image velocity estimated by a constant-velocity
  Kalman filter (:func:`cv_kalman_init`, :func:`cv_kalman_predict`, :func:`cv_kalman_update`) or given by the true
  target velocity (:func:`target_image_velocity`);
* docs/maths.md#eye-to-hand: a fixed camera observing the end effector, the law's camera twist mapped to the
  end-effector twist with the eye-to-hand sign (:func:`eye_to_hand_twist`).

Every function validates its input and raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vsenvs._checks import as_array, check_choice, check_nonnegative, check_positive
from vsenvs.features import (
    HYBRID_SCHEMES,
    ctc_features,
    ctc_interaction,
    hybrid_features,
    hybrid_interaction,
    point_interaction,
)
from vsenvs.geometry import check_pose, inverse, skew, theta_u

__all__ = [
    "PINV_THRESHOLD",
    "INTERACTION_CHOICES",
    "PBVS_FORMS",
    "HYBRID_SCHEMES",
    "VISP_BLEND_E0",
    "VISP_BLEND_E1",
    "pinv",
    "AdaptiveGain",
    "make_gain",
    "select_interaction",
    "ibvs_velocity",
    "saturation_scale",
    "saturate_twist",
    "pbvs_velocity",
    "hybrid_velocity",
    "active_sfm_acceleration",
    "centring_rotation",
    "norm_jacobian",
    "large_projection_operator",
    "classical_projection_operator",
    "projection_blend_weight",
    "blended_projection_operator",
    "norm_second_order_acceleration",
    "classical_second_order_acceleration",
    "alignment_residual",
    "alignment_gradient",
    "integral_update",
    "pi_velocity",
    "feedforward_velocity",
    "target_image_velocity",
    "cv_kalman_init",
    "cv_kalman_predict",
    "cv_kalman_update",
    "eye_to_hand_twist",
]

PINV_THRESHOLD = 1e-6
"""Singular values below this fraction of the largest are dropped (ViSP ``vpServo``: ``pseudoInverse(1e-6)``)."""

INTERACTION_CHOICES: tuple[str, ...] = ("current", "desired", "mean")
"""The choices of L-hat: ViSP ``CURRENT`` L(s, Z-hat), ``DESIRED`` L(s*, Z*), ``MEAN`` (L + L*)/2."""

PBVS_FORMS: tuple[str, ...] = ("cdtc", "cto")
"""PBVS feature sets: ``"cdtc"`` is s = (c*tc, theta u), ``"cto"`` is s = (cto, theta u) (docs/maths.md#pbvs)."""

VISP_BLEND_E0 = 0.1
"""Below this task-error norm ViSP's blended projector is the classical one (``computeProjectionOperators``)."""

VISP_BLEND_E1 = 0.7
"""Above this task-error norm ViSP's blended projector is the large projection operator."""

_TINY = 1e-12


def _matrix(name: str, value: object) -> np.ndarray:
    arr = as_array(name, value)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name} must be a non-empty 2-D matrix, got shape {arr.shape}")
    return arr


def pinv(J: np.ndarray, threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """Moore-Penrose pseudo-inverse, singular values below ``threshold * sigma_max`` dropped (ViSP's convention).

    Args:
        J: (m, n) matrix.
        threshold: relative singular-value threshold (> 0).

    Returns:
        (n, m) pseudo-inverse ``J^+``.
    """
    J = _matrix("J", J)
    threshold = check_positive("threshold", threshold)
    return np.linalg.pinv(J, rcond=threshold)


# ---------------------------------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP's adaptive gain ``lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf`` (``vpAdaptiveGain``).

    ``lambda(0) = l0``, ``lambda(inf) = linf`` and ``d lambda/dx (0) = -l0'``. With ``l0 == linf`` the gain is the
    constant ``l0`` (ViSP ``initFromConstant``). In IBVS, vpServo evaluates it at ``x = ||L^+ e||_inf``.

    Attributes:
        gain_at_zero: l0 (1/s, > 0).
        gain_at_infinity: linf (1/s, > 0, <= l0).
        slope_at_zero: l0' (>= 0): the gain decreases with slope -l0' at x = 0.
    """

    gain_at_zero: float
    gain_at_infinity: float
    slope_at_zero: float = 0.0

    def __post_init__(self) -> None:
        l0 = check_positive("gain_at_zero", self.gain_at_zero)
        linf = check_positive("gain_at_infinity", self.gain_at_infinity)
        slope = check_nonnegative("slope_at_zero", self.slope_at_zero)
        if linf > l0:
            raise ValueError(f"gain_at_infinity must be <= gain_at_zero ({l0}), got {linf}")
        if l0 == linf and slope != 0.0:
            raise ValueError(f"slope_at_zero must be 0 when gain_at_zero == gain_at_infinity ({l0}), got {slope}")
        object.__setattr__(self, "gain_at_zero", l0)
        object.__setattr__(self, "gain_at_infinity", linf)
        object.__setattr__(self, "slope_at_zero", slope)

    @classmethod
    def constant(cls, gain: float) -> AdaptiveGain:
        """A constant gain ``lambda(x) = gain``."""
        g = check_positive("gain", gain)
        return cls(g, g, 0.0)

    @property
    def is_constant(self) -> bool:
        """True when the gain does not depend on x."""
        return self.gain_at_zero == self.gain_at_infinity

    def __call__(self, x: float) -> float:
        """Gain at ``x >= 0`` (for IBVS, ``x = ||L^+ e||_inf``)."""
        x = check_nonnegative("x", x)
        a = self.gain_at_zero - self.gain_at_infinity
        if a == 0.0:
            return self.gain_at_zero
        return a * math.exp(-self.slope_at_zero * x / a) + self.gain_at_infinity


def make_gain(gain: float | Sequence[float] | AdaptiveGain) -> AdaptiveGain:
    """An :class:`AdaptiveGain` from a number (constant gain) or an ``(l0, linf, slope0)`` triple.

    Raises:
        ValueError: for anything else, or values that :class:`AdaptiveGain` rejects.
    """
    if isinstance(gain, AdaptiveGain):
        return gain
    if isinstance(gain, bool):
        raise ValueError(f"gain must be a positive number or an (l0, linf, slope0) triple, got {gain!r}")
    if isinstance(gain, (int, float, np.integer, np.floating)):
        return AdaptiveGain.constant(float(gain))
    if isinstance(gain, (tuple, list, np.ndarray)) and len(gain) == 3:
        try:  # the message names the user's argument, gain, and says which of its entries is wrong
            l0, linf, slope = (float(g) for g in gain)
            return AdaptiveGain(l0, linf, slope)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gain must be a positive number or an (l0, linf, slope0) triple with l0 >= linf > 0 "
                             f"and slope0 >= 0, got {gain!r} ({exc})") from exc
    raise ValueError(f"gain must be a positive number or an (l0, linf, slope0) triple, got {gain!r}")


# ---------------------------------------------------------------------------------------------------- IBVS
def select_interaction(choice: str, L_current: np.ndarray | None, L_desired: np.ndarray | None) -> np.ndarray:
    """The interaction matrix L-hat used by IBVS.

    Args:
        choice: ``"current"`` (L(s, Z-hat)), ``"desired"`` (L(s*, Z*)) or ``"mean"`` ((L + L*)/2, ViSP ``MEAN``).
        L_current: (m, n) interaction matrix at the current features (may be None when ``choice == "desired"``).
        L_desired: (m, n) interaction matrix at the desired features (may be None when ``choice == "current"``).

    Returns:
        (m, n) matrix.
    """
    check_choice("interaction", choice, INTERACTION_CHOICES)
    if choice in ("current", "mean"):
        L_current = _matrix("L_current", L_current)
    if choice in ("desired", "mean"):
        L_desired = _matrix("L_desired", L_desired)
    if choice == "current":
        return L_current
    if choice == "desired":
        return L_desired
    if L_current.shape != L_desired.shape:
        raise ValueError(f"L_desired must have the shape of L_current {L_current.shape}, got {L_desired.shape}")
    return 0.5 * (L_current + L_desired)


def ibvs_velocity(L: np.ndarray, e: np.ndarray, gain: float | Sequence[float] | AdaptiveGain,
                  threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """IBVS twist ``u = -lambda(||L^+ e||_inf) L^+ e`` (ViSP ``vpServo::computeControlLaw``, eye-in-hand camera).

    Args:
        L: (m, n) interaction matrix L-hat (n = 6 for a camera twist).
        e: (m,) task error ``s - s*``.
        gain: constant gain (1/s), ``(l0, linf, slope0)`` or an :class:`AdaptiveGain`.
        threshold: relative pseudo-inverse threshold.

    Returns:
        (n,) twist; with ``L`` exact, ``e_dot = -lambda e`` whenever ``L`` has full row rank.
    """
    L = _matrix("L", L)
    e = as_array("e", e, (L.shape[0],))
    lam = make_gain(gain)
    e1 = pinv(L, threshold) @ e
    x = float(np.max(np.abs(e1))) if e1.size else 0.0
    return -lam(x) * e1


def eye_to_hand_twist(cVe: np.ndarray, u_c: np.ndarray) -> np.ndarray:
    """The end-effector twist ``u_e = -cVe^-1 u_c`` (frame e) that moves features attached to the end effector, seen by
    a fixed camera, as the camera twist ``u_c`` (camera frame) of an eye-in-hand law would move a static target.

    With ``ds/dt = -L cVe u_e`` (:func:`vsenvs.features.eye_to_hand_jacobian`), ``u_e = -cVe^-1 u_c`` gives
    ``ds/dt = L u_c``: the eye-in-hand law's closed loop. For IBVS with an L of full column rank it equals
    ``-lambda L_e^+ e`` with ``L_e = -L cVe`` (``(L cVe)^+ = cVe^-1 L^+``; Chaumette & Hutchinson 2007, ViSP
    ``vpServo::EYETOHAND_L_cVe_eJe``; docs/maths.md#eye-to-hand). The eye-in-hand sign, ``+cVe^-1 u_c``, turns
    ``e_dot = -lambda e`` into ``e_dot = +lambda e``: the error grows.

    Args:
        cVe: (6, 6) twist transform from the end-effector frame e to the fixed camera frame.
        u_c: (6,) the camera twist of the eye-in-hand law (m/s, rad/s; camera frame, linear first).

    Returns:
        (6,) the end-effector twist (m/s, rad/s; frame e, linear first).
    """
    cVe = as_array("cVe", cVe, (6, 6))
    u_c = as_array("u_c", u_c, (6,))
    return -np.linalg.solve(cVe, u_c)


def saturation_scale(u: np.ndarray, max_linear: float, max_angular: float) -> float:
    """The factor in (0, 1] that brings ``|v| <= max_linear`` and every ``|w_i| <= max_angular``.

    Args:
        u: (6,) twist ``(v, w)``.
        max_linear: bound on the norm of v (m/s, > 0).
        max_angular: bound on each component of w (rad/s, > 0).
    """
    u = as_array("u", u, (6,))
    vmax = check_positive("max_linear", max_linear)
    wmax = check_positive("max_angular", max_angular)
    scale = 1.0
    nv = float(np.linalg.norm(u[:3]))
    if nv > vmax:
        scale = min(scale, vmax / nv)
    nw = float(np.max(np.abs(u[3:])))
    if nw > wmax:
        scale = min(scale, wmax / nw)
    return scale


def saturate_twist(u: np.ndarray, max_linear: float, max_angular: float) -> np.ndarray:
    """Uniform saturation: the whole twist is scaled by :func:`saturation_scale`, never clipped per component, so
    its direction is preserved.

    Args:
        u: (6,) twist ``(v, w)``.
        max_linear: bound on ``|v|`` (m/s).
        max_angular: bound on each ``|w_i|`` (rad/s).

    Returns:
        (6,) scaled twist.
    """
    u = as_array("u", u, (6,))
    return saturation_scale(u, max_linear, max_angular) * u


# ---------------------------------------------------------------------------------------------------- PBVS
def pbvs_velocity(cMo: np.ndarray, cdMo: np.ndarray, gain: float | Sequence[float] | AdaptiveGain,
                  form: str = "cdtc") -> np.ndarray:
    """PBVS twist from the current and desired poses of the target (docs/maths.md#pbvs).

    With ``c*Mc = cdMo cMo^-1`` and ``theta u`` the rotation vector of ``c*Rc``:

    * ``form="cdtc"``, s = (c*tc, theta u): ``v = -lambda c*Rc^T c*tc``, ``w = -lambda theta u``. The camera centre
      moves on a straight line in the desired frame, ``c*tc(t) = c*tc(0) exp(-lambda t)``.
    * ``form="cto"``, s = (cto, theta u): ``v = -lambda [(c*to - cto) + [cto]x theta u]``, ``w = -lambda theta u``.
      The target origin moves on a straight line in the camera frame, ``cto - c*to`` decays as ``exp(-lambda t)``.

    In both, ``theta u(t) = theta u(0) exp(-lambda t)``. An adaptive gain is evaluated at the infinity norm of the
    unit-gain twist (as for IBVS).

    Args:
        cMo: (4, 4) current pose of the target frame o in the camera frame.
        cdMo: (4, 4) desired pose of o in the camera frame.
        gain: constant gain (1/s), ``(l0, linf, slope0)`` or an :class:`AdaptiveGain`.
        form: ``"cdtc"`` or ``"cto"``.

    Returns:
        (6,) camera twist ``(v, w)``.
    """
    cMo = check_pose("cMo", cMo)
    cdMo = check_pose("cdMo", cdMo)
    check_choice("form", form, PBVS_FORMS)
    lam = make_gain(gain)
    cdMc = cdMo @ inverse(cMo)
    tu = theta_u(cdMc[:3, :3])
    if form == "cdtc":
        v1 = cdMc[:3, :3].T @ cdMc[:3, 3]
    else:
        cto, cdto = cMo[:3, 3], cdMo[:3, 3]
        v1 = (cdto - cto) + skew(cto) @ tu
    e1 = np.concatenate([v1, tu])
    return -lam(float(np.max(np.abs(e1)))) * e1


# ---------------------------------------------------------------------------------------------------- hybrid
def hybrid_velocity(cMo: np.ndarray, cdMo: np.ndarray, oP: np.ndarray,
                    gain: float | Sequence[float] | AdaptiveGain, scheme: str = "2.5d",
                    depth: float | None = None) -> np.ndarray:
    """Hybrid visual-servoing twist ``u = -lambda L^-1 (s - s*)`` (docs/maths.md#hybrid-vs).

    With ``c*Mc = cdMo cMo^-1``, theta u of ``c*Rc``, ``cP`` and ``c*P`` the reference point ``oP`` in the current
    and desired camera frames (x, y its normalized image):

    * ``scheme="2.5d"`` (Malis, Chaumette & Boudet 1999): ``e = (x - x*, y - y*, log(Z/Z*), theta u)``, ``L`` of
      :func:`vsenvs.features.hybrid_interaction`. ``w = -lambda theta u``, and with the true depth the image of the
      reference point moves on a straight line to ``(x*, y*)`` while ``log(Z/Z*)`` and theta u decay as
      ``exp(-lambda t)``.
    * ``scheme="ctc"`` (Chaumette & Hutchinson 2007): ``e = (c*tc, x - x*, y - y*, theta u_z)``, ``L`` of
      :func:`vsenvs.features.ctc_interaction`. ``v = -lambda c*Rc^T c*tc`` (the camera centre moves on a straight
      line, as in PBVS) and w keeps the reference point on a straight image line.

    ``L`` is inverted by :func:`pinv` (the exact inverse where L is invertible: always for ``"2.5d"`` with Z > 0).
    An adaptive gain is evaluated at ``||L^-1 e||_inf`` (as for IBVS).

    Args:
        cMo: (4, 4) current pose of the target frame o in the camera frame.
        cdMo: (4, 4) desired pose of o in the camera frame.
        oP: (3,) reference point in the target frame (m).
        gain: constant gain (1/s), ``(l0, linf, slope0)`` or an :class:`AdaptiveGain`.
        scheme: ``"2.5d"`` or ``"ctc"``.
        depth: the depth Z (m, > 0) of the reference point used in L; default its depth in ``cMo``.

    Returns:
        (6,) camera twist ``(v, w)``.
    """
    cMo = check_pose("cMo", cMo)
    cdMo = check_pose("cdMo", cdMo)
    oP = as_array("oP", oP, (3,))
    check_choice("scheme", scheme, HYBRID_SCHEMES)
    cdMc = cdMo @ inverse(cMo)
    cP = cMo[:3, :3] @ oP + cMo[:3, 3]
    cdP = cdMo[:3, :3] @ oP + cdMo[:3, 3]
    for name, P in (("cMo", cP), ("cdMo", cdP)):
        if not P[2] > 0.0:
            raise ValueError(f"the reference point must be in front of the camera at {name} (Z > 0), got Z = {P[2]}")
    Z = float(cP[2]) if depth is None else check_positive("depth", depth)
    x, y = float(cP[0] / cP[2]), float(cP[1] / cP[2])
    cdRc = cdMc[:3, :3]
    if scheme == "2.5d":
        e = hybrid_features(cP, cdRc) - hybrid_features(cdP, np.eye(3))
        L = hybrid_interaction(x, y, Z, cdRc)
    else:
        e = ctc_features(cP, cdMc) - ctc_features(cdP, np.eye(4))
        L = ctc_interaction(x, y, Z, cdRc)
    return ibvs_velocity(L, e, gain)


# ---------------------------------------------------------------------------------------------------- active SfM
def active_sfm_acceleration(v: np.ndarray, speed: float, grad: np.ndarray, k1: float, k2: float) -> np.ndarray:
    """Active structure-from-motion law (Spica et al., IEEE T-RO 2014; docs/maths.md#active-law).

    ``v_dot = k1 v/|v|^2 (speed - |v|) + k2 (I - v v^T/|v|^2) grad``: the first term regulates the norm
    (``d|v|/dt = k1 (speed - |v|)/|v|``), the second climbs the observability ``grad`` on the sphere ``|v| = const``.

    Args:
        v: (3,) current linear velocity (m/s, non-zero).
        speed: the norm ``|v0|`` to hold (m/s, > 0).
        grad: (3,) gradient in v of the observability measure to maximise (e.g. ``grad_v sigma^2``).
        k1: speed-regulation gain (> 0).
        k2: gradient gain (>= 0).

    Returns:
        (3,) linear acceleration (m/s^2).
    """
    v = as_array("v", v, (3,))
    grad = as_array("grad", grad, (3,))
    speed = check_positive("speed", speed)
    k1 = check_positive("k1", k1)
    k2 = check_nonnegative("k2", k2)
    n2 = float(v @ v)
    if n2 < _TINY:
        raise ValueError(f"v must be non-zero (the law normalises by |v|^2), got {v.tolist()}")
    P = np.eye(3) - np.outer(v, v) / n2
    return k1 * v / n2 * (speed - math.sqrt(n2)) + k2 * (P @ grad)


def centring_rotation(x: float, y: float, Z: float, v: np.ndarray, gain: float,
                      target: Sequence[float] = (0.0, 0.0), threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """Angular velocity that drives an image point to ``target`` while the camera translates with ``v``.

    With the point interaction matrix ``L = [L_v, L_w]`` (2 x 6) at ``(x, y, Z)``: ``w = L_w^+ (-gain e - L_v v)``,
    ``e = (x, y) - target``. Since ``L_w`` (2 x 3) has rank 2, the point then moves as ``e_dot = -gain e`` exactly when
    ``Z`` is the true depth.

    Args:
        x, y: normalized image coordinates of the point.
        Z: its (estimated) depth in metres (> 0).
        v: (3,) linear velocity of the camera (m/s, camera frame).
        gain: convergence rate (1/s, >= 0).
        target: desired normalized coordinates (default the image centre).
        threshold: relative pseudo-inverse threshold.

    Returns:
        (3,) angular velocity (rad/s, camera frame).
    """
    x = float(as_array("x", x, ()))
    y = float(as_array("y", y, ()))
    Z = check_positive("Z", Z)
    v = as_array("v", v, (3,))
    gain = check_nonnegative("gain", gain)
    target = as_array("target", target, (2,))
    L = np.asarray(point_interaction(x, y, Z), dtype=np.float64).reshape(2, 6)
    e = np.array([x, y]) - target
    return pinv(L[:, 3:], threshold) @ (-gain * e - L[:, :3] @ v)


# ---------------------------------------------------------------------------------------------------- projectors
def _task(J: object, e: object) -> tuple[np.ndarray, np.ndarray]:
    J = _matrix("J", J)
    e = as_array("e", e, (J.shape[0],))
    return J, e


def norm_jacobian(J: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Jacobian of the task norm ``nu = ||e||``: ``J_nu = e^T J / ||e||`` (so ``nu_dot = J_nu q_dot``).

    Args:
        J: (m, n) task Jacobian (``e_dot = J q_dot``).
        e: (m,) task error, non-zero.

    Returns:
        (n,) row vector J_nu.
    """
    J, e = _task(J, e)
    nu = float(np.linalg.norm(e))
    if nu < _TINY:
        raise ValueError("e must be non-zero: the task norm is not differentiable at e = 0")
    return (e @ J) / nu


def large_projection_operator(J: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Large projection operator ``P_||e|| = I - J^T e e^T J / (e^T J J^T e)`` (Marey & Chaumette ICRA'10).

    It is the orthogonal projector onto the kernel of ``J_nu``: symmetric, idempotent, rank n - 1 (against
    n - rank J for the classical ``I - J^+ J``), and ``P J^T e = 0``, so a secondary motion ``P z`` leaves
    ``nu_dot`` unchanged.

    Args:
        J: (m, n) task Jacobian.
        e: (m,) task error with ``J^T e != 0``.

    Returns:
        (n, n) projector.
    """
    J, e = _task(J, e)
    g = J.T @ e
    gg = float(g @ g)
    if gg < _TINY * _TINY:
        raise ValueError("J^T e must be non-zero: the large projection operator is undefined when e^T J J^T e = 0")
    return np.eye(J.shape[1]) - np.outer(g, g) / gg


def classical_projection_operator(J: np.ndarray, threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """Classical projector ``I - J^+ J`` onto the kernel of ``J`` (ViSP ``I_WpW``).

    Args:
        J: (m, n) task Jacobian.
        threshold: relative pseudo-inverse threshold.

    Returns:
        (n, n) projector of rank n - rank J.
    """
    J = _matrix("J", J)
    return np.eye(J.shape[1]) - pinv(J, threshold) @ J


def projection_blend_weight(norm_e: float, e0: float = VISP_BLEND_E0, e1: float = VISP_BLEND_E1) -> float:
    """ViSP's weight of the large projection operator: 1 for ``||e|| > e1``, 0 for ``||e|| < e0`` and
    ``1/(1 + exp(-12 (||e|| - e0)/(e1 - e0) + 6))`` in between (``vpServo::computeProjectionOperators``).

    Args:
        norm_e: task-error norm (>= 0).
        e0, e1: thresholds, ``0 <= e0 < e1``.
    """
    norm_e = check_nonnegative("norm_e", norm_e)
    e0 = check_nonnegative("e0", e0)
    e1 = check_positive("e1", e1)
    if e1 <= e0:
        raise ValueError(f"e1 must be greater than e0 ({e0}), got {e1}")
    if norm_e > e1:
        return 1.0
    if norm_e < e0:
        return 0.0
    return 1.0 / (1.0 + math.exp(-12.0 * (norm_e - e0) / (e1 - e0) + 6.0))


def blended_projection_operator(J: np.ndarray, e: np.ndarray, e0: float = VISP_BLEND_E0,
                                e1: float = VISP_BLEND_E1, threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """ViSP's projector ``P = l P_||e|| + (1 - l)(I - J^+ J)`` with ``l = projection_blend_weight(||e||)``.

    The sum is a "+" (docs/maths.md#large-projection-operator: ViSP's header docstring drops it). Where ``l == 0`` the
    large operator is not evaluated, so ``e`` may be zero there.

    Args:
        J: (m, n) task Jacobian.
        e: (m,) task error.
        e0, e1: blend thresholds on ``||e||``.
        threshold: relative pseudo-inverse threshold of the classical projector.

    Returns:
        (n, n) matrix.
    """
    J, e = _task(J, e)
    lam = projection_blend_weight(float(np.linalg.norm(e)), e0, e1)
    P = (1.0 - lam) * classical_projection_operator(J, threshold)
    if lam > 0.0:
        P = P + lam * large_projection_operator(J, e)
    return P


# ---------------------------------------------------------------------------------------------------- second order
def _second_order_inputs(e, e_dot, J, J_dot, q_dot):
    J, e = _task(J, e)
    m, n = J.shape
    e_dot = as_array("e_dot", e_dot, (m,))
    J_dot = as_array("J_dot", J_dot, (m, n))
    q_dot = as_array("q_dot", q_dot, (n,))
    return e, e_dot, J, J_dot, q_dot


def norm_second_order_acceleration(e: np.ndarray, e_dot: np.ndarray, J: np.ndarray, J_dot: np.ndarray,
                                   q_dot: np.ndarray, q_ddot_secondary: np.ndarray | None, kp: float,
                                   kv: float) -> np.ndarray:
    """Second-order redundancy resolution on the task norm ``nu = ||e||`` (Spica et al., IJRR 2017;
    docs/maths.md#norm-second-order-law).

    ``q_ddot = J_nu^+ (-kv nu_dot - kp nu - J_nu_dot q_dot) + (I - J_nu^+ J_nu) q_ddot_w`` with
    ``J_nu = e^T J/nu``, ``J_nu^+ = nu J^T e/(e^T J J^T e)``, ``nu_dot = e^T e_dot/nu`` and
    ``J_nu_dot = (e_dot^T J + e^T J_dot)/nu - e^T J nu_dot/nu^2``. The closed loop is
    ``nu_ddot = -kv nu_dot - kp nu`` whatever ``q_ddot_w``, whose projector ``I - J_nu^+ J_nu`` is the large
    projection operator (rank n - 1, useful even when rank J = n).

    The law is singular at ``nu = 0``; switch to :func:`classical_second_order_acceleration` before.

    Args:
        e: (m,) task error (non-zero).
        e_dot: (m,) its time derivative.
        J: (m, n) task Jacobian, ``e_dot = J q_dot``.
        J_dot: (m, n) time derivative of J.
        q_dot: (n,) current joint (here camera-twist) velocity.
        q_ddot_secondary: (n,) secondary-task acceleration ``q_ddot_w``, or None for none.
        kp, kv: stiffness (1/s^2) and damping (1/s), > 0.

    Returns:
        (n,) acceleration ``q_ddot``.
    """
    e, e_dot, J, J_dot, q_dot = _second_order_inputs(e, e_dot, J, J_dot, q_dot)
    kp = check_positive("kp", kp)
    kv = check_positive("kv", kv)
    nu = float(np.linalg.norm(e))
    if nu < _TINY:
        raise ValueError("e must be non-zero: the law on nu = ||e|| is singular at nu = 0 (use the classical law)")
    g = J.T @ e  # nu * J_nu
    gg = float(g @ g)
    if gg < _TINY * _TINY:
        raise ValueError("J^T e must be non-zero: J_nu vanishes and the law on ||e|| is singular")
    J_nu = g / nu
    J_nu_pinv = nu * g / gg
    nu_dot = float(e @ e_dot) / nu
    J_nu_dot = (e_dot @ J + e @ J_dot) / nu - J_nu * (nu_dot / nu)
    q_ddot = J_nu_pinv * (-kv * nu_dot - kp * nu - float(J_nu_dot @ q_dot))
    if q_ddot_secondary is not None:
        q_w = as_array("q_ddot_secondary", q_ddot_secondary, (J.shape[1],))
        q_ddot = q_ddot + q_w - J_nu_pinv * float(J_nu @ q_w)
    return q_ddot


def classical_second_order_acceleration(e: np.ndarray, e_dot: np.ndarray, J: np.ndarray, J_dot: np.ndarray,
                                        q_dot: np.ndarray, kp: float, kv: float,
                                        threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """Classical second-order law ``q_ddot = J^+ (-kv e_dot - kp e - J_dot q_dot)`` (Spica et al., IJRR 2017;
    docs/maths.md#norm-second-order-law).

    With J of full row rank it gives ``e_ddot = -kv e_dot - kp e`` for every component of e.

    Args:
        e, e_dot: (m,) task error and its derivative.
        J, J_dot: (m, n) task Jacobian and its derivative.
        q_dot: (n,) current velocity.
        kp, kv: stiffness (1/s^2) and damping (1/s), > 0.
        threshold: relative pseudo-inverse threshold.

    Returns:
        (n,) acceleration.
    """
    e, e_dot, J, J_dot, q_dot = _second_order_inputs(e, e_dot, J, J_dot, q_dot)
    kp = check_positive("kp", kp)
    kv = check_positive("kv", kv)
    return pinv(J, threshold) @ (-kv * e_dot - kp * e - J_dot @ q_dot)


def alignment_residual(e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
    """``delta = (I - e e^T/e^T e) e_dot``: the part of ``e_dot`` not along ``e`` (the switching test of Spica et al.,
    IJRR 2017).

    ``delta = 0`` means the error moves straight towards (or away from) the goal: switching from the law on ``||e||``
    to the classical second-order law then keeps the convergence monotonic.

    Args:
        e: (m,) task error (non-zero).
        e_dot: (m,) its derivative.

    Returns:
        (m,) residual.
    """
    e = as_array("e", e)
    if e.ndim != 1:
        raise ValueError(f"e must be a vector, got shape {e.shape}")
    e_dot = as_array("e_dot", e_dot, (e.shape[0],))
    ee = float(e @ e)
    if ee < _TINY * _TINY:
        raise ValueError("e must be non-zero to split e_dot along it")
    return e_dot - e * (float(e @ e_dot) / ee)


def alignment_gradient(e: np.ndarray, e_dot: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Gradient in ``q_dot`` of ``||delta||`` with ``e_dot = J q_dot`` at fixed e: ``J^T delta/||delta||``.

    A secondary acceleration ``-k grad`` (through any positive semi-definite projector) decreases ``||delta||``: the
    sign the paper leaves implicit (docs/maths.md#norm-second-order-law). Zero when ``delta = 0``.

    Args:
        e: (m,) task error (non-zero).
        e_dot: (m,) its derivative.
        J: (m, n) task Jacobian.

    Returns:
        (n,) gradient.
    """
    J, e = _task(J, e)
    delta = alignment_residual(e, e_dot)
    nd = float(np.linalg.norm(delta))
    if nd < _TINY:
        return np.zeros(J.shape[1])
    return J.T @ delta / nd


# ---------------------------------------------------------------------------------------------- moving target
def integral_update(integral: np.ndarray, e: np.ndarray, mu: float) -> np.ndarray:
    """The PI law's integral ``I_{k+1} = I_k + mu e_k`` (docs/maths.md#moving-target).

    Args:
        integral: (m,) I_k, in the units of e per second.
        e: (m,) task error e_k.
        mu: integral gain per step (1/s; ``mu = k_i dt`` for a continuous gain k_i in 1/s^2).
    """
    integral = as_array("integral", integral)
    e = as_array("e", e, integral.shape)
    return integral + check_nonnegative("mu", mu) * e


def pi_velocity(L: np.ndarray, e: np.ndarray, integral: np.ndarray, gain: float | Sequence[float] | AdaptiveGain,
                threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """PI visual servoing ``u = -lambda L^+ e - L^+ I_k`` (Chaumette & Hutchinson 2007, target tracking): with a
    constant target image velocity ``de/dt`` the integral converges to it and the steady-state error to zero.

    Args:
        L: (m, 6) interaction matrix L-hat.
        e: (m,) task error s - s*.
        integral: (m,) I_k (:func:`integral_update`).
        gain: lambda (1/s), or the adaptive gain of :func:`make_gain`.
        threshold: relative pseudo-inverse threshold.

    Returns:
        (6,) camera twist.
    """
    L = _matrix("L", L)
    return _ibvs_with_term(L, e, as_array("integral", integral, (L.shape[0],)), gain, threshold)


def feedforward_velocity(L: np.ndarray, e: np.ndarray, de_dt: np.ndarray, gain: float | Sequence[float] | AdaptiveGain,
                         threshold: float = PINV_THRESHOLD) -> np.ndarray:
    """IBVS with the target's motion fed forward: ``u = -lambda L^+ e - L^+ de/dt-hat`` (Chaumette & Hutchinson
    2007, target tracking); with ``de/dt-hat`` exact, ``e_dot = -lambda e`` as for a static target.

    Args:
        L: (m, 6) interaction matrix L-hat.
        e: (m,) task error s - s*.
        de_dt: (m,) the error's rate due to the target's motion (1/s).
        gain: lambda (1/s), or the adaptive gain of :func:`make_gain`.
        threshold: relative pseudo-inverse threshold.

    Returns:
        (6,) camera twist.
    """
    L = _matrix("L", L)
    return _ibvs_with_term(L, e, as_array("de_dt", de_dt, (L.shape[0],)), gain, threshold)


def _ibvs_with_term(L: np.ndarray, e: np.ndarray, term: np.ndarray, gain: float | Sequence[float] | AdaptiveGain,
                    threshold: float) -> np.ndarray:
    """``-lambda L^+ e - L^+ term`` (6,): IBVS with a term of the error's rate compensated (the PI law's integral,
    the feed-forward law's target motion)."""
    return ibvs_velocity(L, e, gain, threshold) - pinv(L, threshold) @ term


def target_image_velocity(x: np.ndarray, y: np.ndarray, Z: np.ndarray, cV: np.ndarray) -> np.ndarray:
    """``de/dt`` (2N,) of N image points of a target translating with velocity cV (3,) (m/s, expressed in the camera
    frame) seen by a camera at rest: ``(x_dot, y_dot) = ((V_x - x V_z) / Z, (V_y - y V_z) / Z)``, i.e.
    ``-L_v(x, y, Z) cV`` with L_v the translational columns of the point interaction matrix (docs/maths.md#ibvs).

    Args:
        x, y: (N,) normalized coordinates.
        Z: (N,) depths (m, > 0).
        cV: (3,) the target's velocity in the camera frame (m/s).
    """
    cV = as_array("cV", cV, (3,))
    return -point_interaction(x, y, Z)[:, :3] @ cV


def cv_kalman_init(e: np.ndarray, r: float, rate_std: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial state of the constant-velocity Kalman filter of :func:`cv_kalman_predict`: ``x = (e, 0)`` (2, m) and
    the covariance ``P = diag(r, rate_std^2)`` (2, 2), shared by the m independent components.

    Args:
        e: (m,) the first measured error.
        r: measurement variance (normalized coordinates^2, > 0).
        rate_std: prior standard deviation of the target's image velocity (1/s, > 0).
    """
    e = as_array("e", e, (None,))
    x = np.vstack([e, np.zeros_like(e)])
    return x, np.diag([check_positive("r", r), check_positive("rate_std", rate_std) ** 2])


def cv_kalman_predict(x: np.ndarray, P: np.ndarray, u: np.ndarray, dt: float, q: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Prediction of the constant-velocity Kalman filter of the image error (docs/maths.md#moving-target).

    Each of the m components of the error has the state ``(e_i, b_i)``, b_i = de_i/dt due to the target; the model
    ``e_{k+1} = e_k + dt (u_k + b_k)``, ``b_{k+1} = b_k + w_k`` with u_k = (L_e v_c)_i the camera's part of the rate and
    w the continuous white-noise-acceleration process noise of spectral density q
    (``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``, Bar-Shalom, Li & Kirubarajan 2001). The components
    share F, Q and H, hence one covariance P.

    Args:
        x: (2, m) state (errors, rates).
        P: (2, 2) covariance.
        u: (m,) the camera's contribution L_e v_c to de/dt over the step (1/s).
        dt: step (s, > 0).
        q: process noise spectral density (1/s^3, >= 0).
    """
    x = as_array("x", x, (2, None))
    P = as_array("P", P, (2, 2))
    u = as_array("u", u, (x.shape[1],))
    dt = check_positive("dt", dt)
    q = check_nonnegative("q", q)
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
    x_new = F @ x
    x_new[0] += dt * u
    return x_new, F @ P @ F.T + Q


def cv_kalman_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Update of the filter of :func:`cv_kalman_predict` with the measured error z (m,) of variance r (``H = [1,
    0]``; Kalman 1960), the covariance in Joseph form.

    Returns:
        the updated (x (2, m), P (2, 2)).
    """
    x = as_array("x", x, (2, None))
    P = as_array("P", P, (2, 2))
    z = as_array("z", z, (x.shape[1],))
    r = check_positive("r", r)
    S = P[0, 0] + r
    K = P[:, 0] / S
    x_new = x + np.outer(K, z - x[0])
    IKH = np.eye(2) - np.outer(K, [1.0, 0.0])
    return x_new, IKH @ P @ IKH.T + r * np.outer(K, K)
