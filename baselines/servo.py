"""Visual-servoing baselines for the reach environments: ``ibvs``, ``ibvs-pi``, ``ibvs-feedforward``, ``pbvs``,
``hybrid-vs`` and ``ibvs-active``.

All of them read the stacked normalized image points ``s = (x1, y1, ..., xN, yN)`` and their desired values ``s*``
from ``info["features"]`` and ``info["desired_features"]`` and command a camera twist (camera frame, linear first).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from baselines import laws
from baselines._base import BaselinePolicy, choice
from baselines.observability import GRADIENT_MODES, has_observability, observability_gradient
from vsenvs._checks import as_array, check_choice, check_nonnegative, check_positive
from vsenvs.features import point_interaction
from vsenvs.geometry import check_pose, exp_so3, homogeneous, log_so3

__all__ = ["IBVSPolicy", "IBVSPIPolicy", "IBVSFeedforwardPolicy", "PBVSPolicy", "HybridVSPolicy",
           "IBVSActivePolicy", "PnPPose", "DEPTH_SOURCES", "POSE_SOURCES",
           "PointTask"]

DEPTH_SOURCES: tuple[str, ...] = ("estimated", "true", "desired", "constant")
"""Where IBVS takes the depths of L(s, Z): the observer (``info["depth_estimates"]``), ground truth
(``info["depths"]``, an oracle), the desired depths Z* (``info["desired_depths"]``) or a constant."""

POSE_SOURCES: tuple[str, ...] = ("true", "estimated")
"""Where PBVS takes cMo and cdMo: ground truth (``info["cMo"]``, ``info["cdMo"]``, an oracle) or ``cv2.solvePnP`` on
the measured and desired image points with the target model ``env.unwrapped.model_points``."""


class PointTask:
    """The IBVS task on N image points: the interaction-matrix choice and the depth source.

    ``L(s, Z)`` uses the current features with depths from ``depth``; ``L(s*, Z*)`` uses the desired features with
    the desired depths (or ``constant_depth`` when ``depth="constant"``: the classical constant-depth
    approximation then applies to both). Non-finite or non-positive depths (an observer that diverged) are
    replaced by the desired depths.
    """

    def __init__(self, interaction: str, depth: str | None, constant_depth: float | None) -> None:
        self.interaction = str(check_choice("interaction", interaction, laws.INTERACTION_CHOICES))
        if depth is None:
            depth = "desired" if self.interaction == "desired" else "estimated"
        self.depth = choice("depth", depth, DEPTH_SOURCES)
        if self.interaction == "desired" and self.depth in ("estimated", "true"):
            raise ValueError(f"depth={self.depth!r} has no effect with interaction='desired' (L(s*, Z*) uses the "
                             "desired depths); use depth='desired' or depth='constant'")
        if self.depth == "constant":
            if constant_depth is None:
                raise ValueError("constant_depth (metres, > 0) is required with depth='constant'")
            self.constant_depth: float | None = check_positive("constant_depth", constant_depth)
        elif constant_depth is not None:
            raise ValueError(f"constant_depth is used only with depth='constant', got depth={self.depth!r}")
        else:
            self.constant_depth = None

    @property
    def oracle(self) -> bool:
        """True when the current interaction matrix uses the true depths."""
        return self.depth == "true" and self.interaction != "desired"

    @staticmethod
    def read_features(info: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``(s, s*)`` from info, both (2N,)."""
        s = np.asarray(info["features"], dtype=np.float64).reshape(-1)
        s_star = np.asarray(info["desired_features"], dtype=np.float64).reshape(-1)
        if s.shape != s_star.shape or s.size == 0 or s.size % 2:
            raise ValueError(f"info['features'] and info['desired_features'] must be two (2N,) arrays of the same "
                             f"length, got {s.shape} and {s_star.shape}")
        return s, s_star

    def depths(self, info: Mapping[str, Any], n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(Z for L(s), Z* for L(s*))``, each (n,), metres."""
        if self.depth == "constant":
            Z = np.full(n, self.constant_depth)
            return Z, Z.copy()
        Z_star = np.asarray(info["desired_depths"], dtype=np.float64).reshape(-1)
        key = {"estimated": "depth_estimates", "true": "depths", "desired": "desired_depths"}[self.depth]
        Z = np.asarray(info[key], dtype=np.float64).reshape(-1)
        if Z.shape != (n,) or Z_star.shape != (n,):
            raise ValueError(f"info[{key!r}] and info['desired_depths'] must have shape ({n},), got {Z.shape} "
                             f"and {Z_star.shape}")
        bad = ~np.isfinite(Z) | (Z <= 0.0)
        return np.where(bad, Z_star, Z), Z_star

    def matrices(self, info: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(e, L-hat, s)``: the task error s - s* (2N,), the chosen (2N, 6) interaction matrix and s."""
        s, s_star = self.read_features(info)
        n = s.size // 2
        Z, Z_star = self.depths(info, n)
        L_cur = L_des = None
        if self.interaction in ("current", "mean"):
            L_cur = point_interaction(s[0::2], s[1::2], Z)
        if self.interaction in ("desired", "mean"):
            L_des = point_interaction(s_star[0::2], s_star[1::2], Z_star)
        return s - s_star, laws.select_interaction(self.interaction, L_cur, L_des), s


class IBVSPolicy(BaselinePolicy):
    """``ibvs``: ``u = -lambda L-hat^+ (s - s*)`` (docs/maths.md#ibvs), uniformly saturated to the env's bounds.

    Args:
        interaction: ``"current"`` L(s, Z), ``"desired"`` L(s*, Z*) or ``"mean"`` (L + L*)/2.
        depth: ``"estimated"`` (default; ``"desired"`` with ``interaction="desired"``), ``"true"`` (oracle),
            ``"desired"`` or ``"constant"`` (see :class:`PointTask`).
        gain: constant gain lambda (1/s; default 1.0) or ViSP's adaptive gain ``(l0, linf, slope0)``, evaluated
            at ``||L^+ e||_inf``. With lambda = 1 the default IBVSReach episode (10 s) leaves room for the
            exponential decay from ``||e|| ~ 0.3`` to the 0.005 tolerance; lambda = 0.5 (ViSP's tutorials) needs
            about 8 s and times out in 16 % of the Panda episodes.
        constant_depth: depth (m) used with ``depth="constant"``.
    """

    name = "ibvs"
    kinds = ("reach", "eye-to-hand")

    def __init__(self, env: Any, interaction: str = "current", depth: str | None = None,
                 gain: float | Sequence[float] = 1.0, constant_depth: float | None = None) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.task = PointTask(interaction, depth, constant_depth)
        self.gain = laws.make_gain(gain)
        self.oracle = self.task.oracle

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        e, L, _ = self.task.matrices(info)
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(L))):
            return np.zeros(6)
        return laws.ibvs_velocity(L, e, self.gain)


class PnPPose:
    """The target's pose from the image: ``cv2.solvePnP`` on the measured normalized points (identity intrinsics) and
    the target model ``base.model_points`` (read at each call: a reset may change it).

    IPPE for the first frame of an episode (the solution with the smaller reprojection error; SQPnP for a model that
    is not planar), then Levenberg-Marquardt from the previous pose; cdMo is the same estimate on the desired points
    s* (recomputed only when s* changes). Nothing is read from the ground truth.
    """

    def __init__(self, base: Any) -> None:
        self.base = base
        self.reset()

    @staticmethod
    def require_model(base: Any) -> None:
        """ValueError unless ``base`` has the ``model_points`` an estimate needs."""
        if getattr(base, "model_points", None) is None:
            raise ValueError("pose='estimated' needs env.unwrapped.model_points (the (N, 3) target model)")

    def reset(self) -> None:
        """Forget the previous pose and the cached desired pose (start of an episode)."""
        self._cMo_prev: np.ndarray | None = None
        self._cdMo: np.ndarray | None = None
        self._s_star: np.ndarray | None = None

    def model(self) -> np.ndarray:
        """(N, 3) target model, N >= 4 (m, target frame)."""
        pts = as_array("env.unwrapped.model_points", self.base.model_points, (None, 3))
        if pts.shape[0] < 4:
            raise ValueError(f"env.unwrapped.model_points must hold at least 4 points, got {pts.shape[0]}")
        return pts

    def estimate(self, s: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """cMo (4, 4) from stacked normalized points ``s`` (2N,) of the model points, by ``cv2.solvePnP``."""
        obj = self.model()
        img = np.asarray(s, dtype=np.float64).reshape(-1, 2)
        if img.shape[0] != obj.shape[0]:
            raise ValueError(f"s must hold {obj.shape[0]} points (2N = {2 * obj.shape[0]}), got {img.shape[0]}")
        K = np.eye(3)
        if guess is not None:
            guess = check_pose("guess", guess)
            rvec = log_so3(guess[:3, :3]).reshape(3, 1)
            tvec = guess[:3, 3].reshape(3, 1).copy()
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, rvec, tvec, useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok:
                return self.estimate(s)
        else:
            planar = np.linalg.svd(obj - obj.mean(axis=0), compute_uv=False)[-1] < 1e-9
            flags = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, None, flags=flags)
            if n == 0:
                raise ValueError("cv2.solvePnP found no pose for the measured points")
            best = int(np.argmin(np.asarray(errs).reshape(-1))) if errs is not None and len(errs) else 0
            rvec, tvec = rvecs[best], tvecs[best]
        return homogeneous(exp_so3(np.asarray(rvec, dtype=np.float64).reshape(3)),
                           np.asarray(tvec, dtype=np.float64).reshape(3))

    def poses(self, info: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``(cMo, cdMo)`` estimated from ``info["features"]`` and ``info["desired_features"]``."""
        s, s_star = PointTask.read_features(info)
        if self._cdMo is None or self._s_star is None or not np.array_equal(s_star, self._s_star):
            self._cdMo = self.estimate(s_star)
            self._s_star = s_star.copy()
        cMo = self.estimate(s, self._cMo_prev)
        self._cMo_prev = cMo
        return cMo, self._cdMo


class PoseSource:
    """What ``pbvs`` and ``hybrid-vs`` share: the poses their law reads, the true ones (``pose="true"``, an oracle)
    or :class:`PnPPose`'s estimates (``pose="estimated"``). Needs ``self.pose`` and ``self._pnp``."""

    pose: str
    _pnp: PnPPose

    def poses(self, info: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """``(cMo, cdMo)`` used by the law at this step."""
        if self.pose == "true":
            return self._read(info, "cMo", (4, 4)), self._read(info, "cdMo", (4, 4))
        return self._pnp.poses(info)

    def features_lost(self, info: Mapping[str, Any]) -> bool:
        """With estimated poses: whether a measured point is not finite (the law then commands zero)."""
        if self.pose != "estimated":
            return False
        s, _ = PointTask.read_features(info)
        return not np.all(np.isfinite(s))


class PBVSPolicy(PoseSource, BaselinePolicy):
    """``pbvs``: theta-u + translation PBVS (docs/maths.md#pbvs) from the true or a PnP-estimated pose.

    With ``pose="estimated"``, cMo and cdMo are :class:`PnPPose`'s ``cv2.solvePnP`` estimates on the measured and the
    desired points with the target model ``env.unwrapped.model_points``: IPPE for the first frame of an episode (the
    solution with the smaller reprojection error), then Levenberg-Marquardt from the previous pose; cdMo computed
    once per episode. Nothing is read from the ground truth then.

    Args:
        pose: ``"true"`` (oracle; info["cMo"], info["cdMo"]) or ``"estimated"``.
        gain: constant gain (1/s; default 1.0) or ``(l0, linf, slope0)``.
        form: ``"cdtc"`` (s = (c*tc, theta u): straight camera path) or ``"cto"`` (s = (cto, theta u): the target
            origin moves on a straight line in the image).
    """

    name = "pbvs"
    kinds = ("reach", "photometric", "eye-to-hand")

    def __init__(self, env: Any, pose: str = "true", gain: float | Sequence[float] = 1.0, form: str = "cdtc") -> None:
        super().__init__(env, **self.non_default(locals()))
        self.pose = choice("pose", pose, POSE_SOURCES)
        self.form = str(check_choice("form", form, laws.PBVS_FORMS))
        self.gain = laws.make_gain(gain)
        self.oracle = self.pose == "true"
        if self.pose == "estimated":
            PnPPose.require_model(self.base)
        self._pnp = PnPPose(self.base)

    def _reset_state(self) -> None:
        self._pnp.reset()

    def estimate_pose(self, s: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """cMo (4, 4) from stacked normalized points ``s`` (2N,) of the model points (:meth:`PnPPose.estimate`)."""
        return self._pnp.estimate(s, guess)

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        if self.features_lost(info):
            return np.zeros(6)
        cMo, cdMo = self.poses(info)
        return laws.pbvs_velocity(cMo, cdMo, self.gain, self.form)


class HybridVSPolicy(PoseSource, BaselinePolicy):
    """``hybrid-vs``: 2 1/2 D visual servoing ``u = -lambda L^-1 (s - s*)`` (Malis, Chaumette & Boudet 1999;
    docs/maths.md#hybrid-vs) on one image point, its log-depth and theta-u, or the ``(c*tc, x, theta u_z)`` scheme.

    The reference point is the centroid of the target model (``env.unwrapped.model_points``; the centre of the
    square): its depth is exactly the mean of the points' depths (depth is affine in the point), so the observer's
    four estimates give it. The rotation ``c*Rc``, the image ``(x, y)`` and ``(x*, y*)`` of the reference point and
    ``Z/Z*`` come from ``cMo`` and ``cdMo``:

    * ``pose="estimated"`` (default): :class:`PnPPose` (``cv2.solvePnP`` on the measured and desired points with the
      known target model, as ``pbvs:pose=estimated``), and the Z in L is the mean of the observer's depth estimates
      ``info["depth_estimates"]`` (a non-finite or non-positive estimate is replaced by its desired depth). Nothing
      is read from the ground truth.
    * ``pose="true"``: the true ``info["cMo"]``, ``info["cdMo"]`` and the true depth (an oracle).

    With the true depth the reference point's image moves on a straight line and theta u decays as
    ``exp(-lambda t)``; the 180-degree rotation about the optical axis, where IBVS with L(s) retreats, is a pure
    rotation.

    Args:
        scheme: ``"2.5d"`` (s = (x, y, log Z, theta u)) or ``"ctc"`` (s = (c*tc, x, y, theta u_z)).
        pose: ``"estimated"`` or ``"true"`` (oracle).
        gain: constant gain lambda (1/s; default 1.0) or ``(l0, linf, slope0)``, evaluated at ``||L^-1 e||_inf``.
    """

    name = "hybrid-vs"
    kinds = ("reach",)

    def __init__(self, env: Any, scheme: str = "2.5d", pose: str = "estimated",
                 gain: float | Sequence[float] = 1.0) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.scheme = str(check_choice("scheme", scheme, laws.HYBRID_SCHEMES))
        self.pose = choice("pose", pose, POSE_SOURCES)
        self.gain = laws.make_gain(gain)
        self.oracle = self.pose == "true"
        PnPPose.require_model(self.base)
        self._pnp = PnPPose(self.base)

    def _reset_state(self) -> None:
        self._pnp.reset()

    def reference_point(self) -> np.ndarray:
        """(3,) the reference point in the target frame: the centroid of ``env.unwrapped.model_points`` (m)."""
        return self._pnp.model().mean(axis=0)

    def depth(self, info: Mapping[str, Any], cMo: np.ndarray) -> float:
        """The depth (m) of the reference point used in L: true (from ``cMo``) or the observer's mean estimate."""
        if self.pose == "true":
            oP = self.reference_point()
            return float(cMo[2, :3] @ oP + cMo[2, 3])
        Z = self._read(info, "depth_estimates").reshape(-1)
        Z_star = self._read(info, "desired_depths", Z.shape).reshape(-1)
        return float(np.mean(np.where(np.isfinite(Z) & (Z > 0.0), Z, Z_star)))

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        if self.features_lost(info):
            return np.zeros(6)
        cMo, cdMo = self.poses(info)
        return laws.hybrid_velocity(cMo, cdMo, self.reference_point(), self.gain, self.scheme,
                                    depth=self.depth(info, cMo))


class IBVSActivePolicy(BaselinePolicy):
    """``ibvs-active``: IBVS coupled with active estimation through the large projection operator (Spica et al., IJRR
    2017; docs/maths.md#coupling), with the camera as the robot (``J_C = I``, ``q_dot`` = camera twist, ``J = L-hat``).

    Three phases, in this order within an episode:

    1. ``||e|| >= align_below``: second-order law on ``nu = ||e||``
       (:func:`baselines.laws.norm_second_order_acceleration`, so ``nu_ddot = -kv nu_dot - kp nu``) with the
       secondary task ``q_ddot_w = c x + (1 - c) a`` projected by the large projection operator (rank 5: it keeps
       room for motion although rank L = 6), where ``c = projection_blend_weight(||e||, align_below,
       active_above)`` (ViSP's sigmoid: 1 far from the goal, 0 near it) and

       * the excitation ``x = (k_speed (s(nu) - |v|) v/|v| + k2 (I - v v^T/|v|^2) g, -k_omega w)`` is the
         active-SfM law on v (:func:`baselines.laws.active_sfm_acceleration` with ``k1 = k_speed |v|``), g the
         ascent direction of the env's ``observability(v)`` (:mod:`baselines.observability`), with a damping of w;
       * the alignment ``a = -k_delta L^+ delta``, ``delta = (I - e e^T/e^T e) e_dot``, is the Gauss-Newton step on
         ``||delta||^2/2``: the paper's ``k_delta grad ||delta||`` with the sign that reduces ``||delta||``, in a
         form that vanishes smoothly with delta and whose rate (1/s) does not depend on the scale of L (the plain
         gradient of :func:`baselines.laws.alignment_gradient` has a constant magnitude and chatters in discrete
         time).

       The excitation speed is ``s(nu) = min(speed, whirl_rate nu / |L_v v/|v||)``. Every null-space motion moves e
       tangentially to the sphere ``||e|| = nu`` (no camera motion leaves 4 points still), at the angular rate
       ``|L v|/nu``: at a constant speed e would whirl around the goal ever faster as nu decreases, and the
       discrete-time loop then stalls (measured with a constant 0.1 m/s at dt = 0.04 s: nu stuck at 0.038).
    2. ``||e|| < align_below``: ``c = 0``, only the alignment remains.
    3. once ``||delta|| <= switch_tolerance ||e_dot||`` in phase 2, or ``||e|| < switch_below`` in any case, the
       classical second-order IBVS ``q_ddot = L^+ (-kv e_dot - kp e - L_dot q_dot)`` takes over for the rest of the
       episode (latched; :attr:`switched`). :attr:`phase` is ``"observability"``, ``"align"`` or ``"classical"``.

    ``e_dot = L-hat q_dot`` with ``q_dot = info["camera_velocity"]`` (the twist applied at the last step); ``L_dot``
    is the finite difference of L-hat between steps. The commanded twist is ``q_dot + dt q_ddot``.

    Args:
        interaction, depth, constant_depth: as for ``ibvs`` (:class:`PointTask`).
        kp, kv: stiffness (1/s^2) and damping (1/s) of both second-order laws (default critically damped, 1 and 2).
        speed: linear speed |v*| of the excitation (m/s; default 0.4 * max_linear_velocity).
        k_speed: rate (1/s) of the speed regulation.
        k2: observability-ascent gain (1/s with the normalized gradient).
        k_omega: damping of the angular velocity in the secondary task (1/s).
        k_delta: gain of the alignment task.
        gradient: ``"normalized"`` or ``"raw"`` observability gradient.
        whirl_rate: largest angular rate (rad/s) at which the excitation turns e around the goal.
        active_above, align_below, switch_below: thresholds on ``||e||`` (normalized units).
        switch_tolerance: relative alignment ``||delta|| / ||e_dot||`` under which the switch happens.
        direction: direction of the excitation velocity when the camera is at rest.
    """

    name = "ibvs-active"
    kinds = ("reach",)

    def __init__(self, env: Any, interaction: str = "current", depth: str | None = None,
                 constant_depth: float | None = None, kp: float = 1.0, kv: float = 2.0, speed: float | None = None,
                 k_speed: float = 2.0, k2: float = 2.0, k_omega: float = 2.0, k_delta: float = 2.0,
                 gradient: str = "normalized", whirl_rate: float = 1.0, active_above: float = 0.15,
                 align_below: float = 0.03, switch_below: float = 0.01, switch_tolerance: float = 0.2,
                 direction: Sequence[float] = (1.0, 0.0, 0.0)) -> None:
        super().__init__(env, **self.non_default(locals()))
        if not has_observability(env):
            raise ValueError("ibvs-active needs env.unwrapped.observability(v) (an environment with an observer)")
        self.task = PointTask(interaction, depth, constant_depth)
        self.oracle = self.task.oracle
        self.kp = check_positive("kp", kp)
        self.kv = check_positive("kv", kv)
        self.speed = check_positive("speed", 0.4 * self.max_linear_velocity if speed is None else speed)
        if self.speed > self.max_linear_velocity:
            raise ValueError(f"speed must be <= the env's max_linear_velocity ({self.max_linear_velocity}), "
                             f"got {self.speed}")
        self.k_speed = check_positive("k_speed", k_speed)
        self.k2 = check_nonnegative("k2", k2)
        self.k_omega = check_positive("k_omega", k_omega)
        self.k_delta = check_positive("k_delta", k_delta)
        self.gradient = str(check_choice("gradient", gradient, GRADIENT_MODES))
        self.whirl_rate = check_positive("whirl_rate", whirl_rate)
        self.active_above = check_positive("active_above", active_above)
        self.align_below = check_positive("align_below", align_below)
        self.switch_below = check_positive("switch_below", switch_below)
        if not self.switch_below <= self.align_below < self.active_above:
            raise ValueError("the thresholds must satisfy switch_below <= align_below < active_above, got "
                             f"{self.switch_below}, {self.align_below}, {self.active_above}")
        self.switch_tolerance = check_positive("switch_tolerance", switch_tolerance)
        d = as_array("direction", direction, (3,))
        if np.linalg.norm(d) < 1e-9:
            raise ValueError(f"direction must be a non-zero 3-vector, got {d.tolist()}")
        self.direction = d / np.linalg.norm(d)
        self._reset_state()

    def _reset_state(self) -> None:
        self._L_prev: np.ndarray | None = None
        self.switched = False
        self.phase = "observability"

    def excitation_weight(self, nu: float) -> float:
        """c(nu) in [0, 1]: the weight of the excitation (1 above ``active_above``, 0 below ``align_below``)."""
        return laws.projection_blend_weight(nu, self.align_below, self.active_above)

    def excitation_speed(self, e: np.ndarray, L: np.ndarray, direction: np.ndarray) -> float:
        """``min(speed, whirl_rate ||e|| / |L_v d|)``: the speed along the unit direction d at which the image error
        turns around the goal at ``whirl_rate`` rad/s."""
        image_rate = float(np.linalg.norm(L[:, :3] @ direction))
        if image_rate <= 0.0:
            return self.speed
        return min(self.speed, self.whirl_rate * float(np.linalg.norm(e)) / image_rate)

    def _secondary(self, e: np.ndarray, e_dot: np.ndarray, L: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
        c = self.excitation_weight(float(np.linalg.norm(e)))
        # Gauss-Newton step on |delta|^2/2: removes the tangential part of e_dot at the rate k_delta.
        align = -self.k_delta * (laws.pinv(L) @ laws.alignment_residual(e, e_dot))
        if c == 0.0:
            return align
        v, w = q_dot[:3], q_dot[3:]
        nv = float(np.linalg.norm(v))
        floor = 0.2 * self.speed
        v_eff = v if nv >= floor else floor * (v / nv if nv > 1e-12 else self.direction)
        u = v_eff / float(np.linalg.norm(v_eff))
        a_v = self.k_speed * (self.excitation_speed(e, L, u) - nv) * u
        if self.k2 > 0.0:
            _, g = observability_gradient(self.env, v_eff, self.gradient)
            a_v = a_v + self.k2 * (g - u * float(u @ g))
        excite = np.concatenate([a_v, -self.k_omega * w])
        return c * excite + (1.0 - c) * align

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        e, L, _ = self.task.matrices(info)
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(L))):
            return np.zeros(6)
        q_dot = self._read(info, "camera_velocity", (6,))
        L_dot = np.zeros_like(L) if self._L_prev is None else (L - self._L_prev) / self.dt
        self._L_prev = L.copy()
        e_dot = L @ q_dot
        nu = float(np.linalg.norm(e))
        if not self.switched:
            if nu < self.switch_below or float(np.linalg.norm(L.T @ e)) < 1e-9:
                self.switched = True  # near nu = 0 (or where J_nu vanishes) the law on ||e|| is singular
            elif nu >= self.align_below:
                self.phase = "observability"
            else:
                self.phase = "align"
                ned = float(np.linalg.norm(e_dot))
                if ned > 0.0 and np.linalg.norm(laws.alignment_residual(e, e_dot)) <= self.switch_tolerance * ned:
                    self.switched = True
        if self.switched:
            self.phase = "classical"
            q_ddot = laws.classical_second_order_acceleration(e, e_dot, L, L_dot, q_dot, self.kp, self.kv)
        else:
            q_w = self._secondary(e, e_dot, L, q_dot)
            q_ddot = laws.norm_second_order_acceleration(e, e_dot, L, L_dot, q_dot, q_w, self.kp, self.kv)
        return q_dot + self.dt * q_ddot


class IBVSPIPolicy(BaselinePolicy):
    """``ibvs-pi``: PI visual servoing ``u = -lambda L-hat^+ e - L-hat^+ I_k``, ``I_{k+1} = I_k + mu e_k``
    (docs/maths.md#moving-target): no steady-state error at a constant target velocity.

    Args:
        interaction, depth, constant_depth: the interaction matrix and its depths (see :class:`PointTask`).
        gain: lambda (1/s; default 1.0), or ViSP's adaptive gain ``(l0, linf, slope0)``.
        integral_gain: k_i (1/s^2; default 0.5, the damping ratio 0.71 at lambda = 1); ``mu = k_i dt`` per step.
    """

    name = "ibvs-pi"
    kinds = ("reach",)

    def __init__(self, env: Any, interaction: str = "current", depth: str | None = None,
                 gain: float | Sequence[float] = 1.0, integral_gain: float = 0.5,
                 constant_depth: float | None = None) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.task = PointTask(interaction, depth, constant_depth)
        self.gain = laws.make_gain(gain)
        self.integral_gain = check_nonnegative("integral_gain", integral_gain)
        self.oracle = self.task.oracle
        self._integral: np.ndarray | None = None

    def _reset_state(self) -> None:
        self._integral = None

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        e, L, _ = self.task.matrices(info)
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(L))):
            return np.zeros(6)
        if self._integral is None or self._integral.shape != e.shape:
            self._integral = np.zeros_like(e)
        u = laws.pi_velocity(L, e, self._integral, self.gain)
        self._integral = laws.integral_update(self._integral, e, self.integral_gain * self.dt)
        return u


class IBVSFeedforwardPolicy(BaselinePolicy):
    """``ibvs-feedforward``: IBVS with the target's image velocity fed forward, ``u = -lambda L-hat^+ e - L-hat^+
    de/dt-hat`` (docs/maths.md#moving-target); ``de/dt-hat`` from a constant-velocity Kalman filter of the error, or
    the true target velocity (``velocity=True``, an oracle).

    The filter (:func:`baselines.laws.cv_kalman_predict`) predicts each error component with the camera's part
    ``L-hat v_c`` of its rate (v_c the twist applied over the last step, ``info["camera_velocity"]``) plus the
    target's, and corrects with the measured error: the innovation is ``e_k - e_{k-1}-hat - dt (L-hat v_c +
    de/dt-hat)``, the finite difference ``(e_k - e_{k-1})/dt - L-hat v_c`` of the tutorial with a filtered previous
    error (differencing two noisy measurements would make the measurement noise of successive steps correlated).

    Args:
        interaction, depth, constant_depth: the interaction matrix and its depths (see :class:`PointTask`).
        gain: lambda (1/s; default 1.0), or ViSP's adaptive gain ``(l0, linf, slope0)``.
        velocity: True reads the target's true velocity ``info["target_velocity_camera"]`` (an oracle):
            ``de/dt = -L_v(s, Z) cV`` (:func:`baselines.laws.target_image_velocity`).
        process_noise: the filter's white-noise-acceleration spectral density q (1/s^3; default 1e-3).
        measurement_noise: the measured error's standard deviation (normalized coordinates); default the
            environment's ``pixel_noise / fx``, at least 1e-4.
        rate_std: prior standard deviation of each component of the target's image velocity (1/s; default 0.03, the
            root mean square of IBVSTrack's drawn constant velocities at 0.5 m: sqrt(E[V^2] / 2) / Z).
    """

    name = "ibvs-feedforward"
    kinds = ("reach",)

    def __init__(self, env: Any, interaction: str = "current", depth: str | None = None,
                 gain: float | Sequence[float] = 1.0, velocity: bool = False, process_noise: float = 1e-3,
                 measurement_noise: float | None = None, rate_std: float = 0.03,
                 constant_depth: float | None = None) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.task = PointTask(interaction, depth, constant_depth)
        self.gain = laws.make_gain(gain)
        if not isinstance(velocity, (bool, np.bool_)):
            raise ValueError(f"velocity must be True or False, got {velocity!r}")
        self.velocity = bool(velocity)
        self.process_noise = check_nonnegative("process_noise", process_noise)
        if measurement_noise is None:
            measurement_noise = max(float(getattr(self.base, "pixel_noise", 0.0)) / float(self.base.camera.fx), 1e-4)
        self.measurement_noise = check_positive("measurement_noise", measurement_noise)
        self.rate_std = check_positive("rate_std", rate_std)
        self.oracle = self.task.oracle or self.velocity
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._u: np.ndarray | None = None

    def _reset_state(self) -> None:
        self._x = self._P = self._u = None

    def rate(self, info: Mapping[str, Any], e: np.ndarray, L: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``de/dt-hat`` (m,): the filter's estimate after this step's measurement, or the oracle's."""
        if self.velocity:
            cV = self._read(info, "target_velocity_camera", (3,))
            Z, _ = self.task.depths(info, s.size // 2)
            return laws.target_image_velocity(s[0::2], s[1::2], Z, cV)
        r = self.measurement_noise ** 2
        if self._x is None or self._x.shape[1] != e.size:
            self._x, self._P = laws.cv_kalman_init(e, r, self.rate_std)
        else:
            v_c = self._read(info, "camera_velocity", (6,))
            self._x, self._P = laws.cv_kalman_predict(self._x, self._P, self._u @ v_c, self.dt, self.process_noise)
            self._x, self._P = laws.cv_kalman_update(self._x, self._P, e, r)
        self._u = L  # the interaction matrix of this step, for the next prediction
        return self._x[1].copy()

    @property
    def filter_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The Kalman filter's ``(x (2, m), P (2, 2))`` after the last step (None before the first, or with
        ``velocity=True``)."""
        return None if self._x is None else (self._x.copy(), self._P.copy())

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        e, L, s = self.task.matrices(info)
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(L))):
            return np.zeros(6)
        return laws.feedforward_velocity(L, e, self.rate(info, e, L, s), self.gain)
