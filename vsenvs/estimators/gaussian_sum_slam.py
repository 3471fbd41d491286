"""A Gaussian-sum EKF-SLAM: each hypothesis on the landmarks' inverse depths is a full filter of its own.

The landmarks of :class:`vsenvs.estimators.ekf_slam.EKFSLAM` start, at their first bearing, with an inverse depth
``rho`` known only to lie in the camera's range: a prior far wider than the bearing noise, over which the bearing
is strongly curved. :class:`GaussianSumSLAM` represents the posterior as a weighted sum of Gaussians over the
**whole** state (Alspach & Sorenson, "Nonlinear Bayesian estimation using Gaussian sum approximations", IEEE TAC
17(4), 1972), the bearing-only initialisation of Kwok & Dissanayake ("An efficient multiple hypothesis filter for
bearing-only SLAM", IROS 2004) and Sola, Monin, Devy & Lemaire ("Undelayed initialization in bearing only SLAM",
IROS 2005) carried out without their single-state approximations:

* **Split.** At the first bearing of landmark ``i`` every component ``c`` is replaced by ``K`` components, the
  landmark initialised as in ``EKFSLAM`` (anchor and azimuth correlated with the pose) with ``rho`` drawn from term
  ``k`` of the prior ``sum_k N(rho_k, sigma_k^2) / K`` (``EKFSLAM``'s ``depth_means``, ``depth_stds``: ``K`` terms
  in geometric progression over ``[1 / max_range, 1 / min_range]``, neighbours two sigma apart), of weight
  ``w_c / K``. Each term is narrow (7.3 % of its mean for K = 17 over 0.6-5 m), so the bearing is nearly linear over
  it. A split that would make more than ``max_components`` components waits (*pending*: the landmark's bearings
  are not used, and it is initialised at its first bearing after a merge has freed components); with the default
  ``max_components = K^2`` two landmarks are open at a time.
* **Update.** Every bearing updates **every** component by its own EKF (the DD2 update of ``EKFSLAM``,
  ``divided_difference=True``), pose and map together, and multiplies its weight by the bearing's likelihood
  ``N(nu_c; 0, S_c)`` under it. So each component's depth becomes correlated with its pose through the updates
  themselves, which the single-state Gaussian sum of ``gs-dd-ekf`` cannot represent. A bearing outside the
  Mahalanobis gate of every component is rejected (nothing changes); a component whose gate rejects a bearing
  that another admits keeps its state and takes the likelihood as its weight factor.
* **Prune.** Components of weight below ``prune_weight`` times the largest are dropped (the rest renormalised).
* **Merge.** Landmark ``i`` is *open* while its components disagree on its depth. Among the components that
  agree on the terms of the other open landmarks, the spread of ``rho_i`` between them,
  ``sum_c w_c (rho_c - rho_bar)^2``, is compared with the mean of their own variances ``sum_c w_c P_c[rho, rho]``;
  once the spread is at most ``merge_ratio`` times it in every such group, each group is replaced by its
  moment-matched Gaussian (mean and covariance of the whole state, angles unwrapped about the heaviest component:
  the first two moments of the sum exactly), and ``i`` is closed. More than ``max_components`` components force
  the open landmark of the smallest spread ratio to close.

The estimate (:meth:`GaussianSumSLAM.euclidean`) is the moment-matched Gaussian of the sum in the Euclidean
parametrisation: the components' Euclidean means and covariances (``EKFSLAM.euclidean``'s Jacobian), weighted.
``dd_prediction=True`` replaces the EKF's prediction of each component by the DD2 prediction of the pose
(:func:`_predict_dd`), which keeps the second-order effect of a wide heading on the arc (measured: no gain).
Measured in docs/maths.md#ekf-slam-consistency (``slam_filter="gsf-dd-ekf"`` of ActiveSLAM).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_positive
from vsenvs.estimators.ekf_slam import (
    EKFSLAM,
    LANDMARK_DIM,
    POSE_DIM,
    _euclidean,
    _initialise,
    _motion,
    _predict,
    _update,
    _wrap,
)

__all__ = ["GaussianSumSLAM"]


@njit(cache=True)
def _predict_dd(x: np.ndarray, p: np.ndarray, n: int, ds_r: float, ds_l: float, b: float, q_r: float,
                q_l: float) -> None:
    """The DD2 prediction (Nørgaard, Poulsen & Ravn 2000) of the pose, in place: with ``L L^T`` the Cholesky
    factor of the pose block and the wheel noise ``diag(q_r, q_l)`` the augmented square root ``S`` (5, 5) of the
    pose and the increments, and ``f`` the exact arc (:func:`~vsenvs.estimators.ekf_slam.motion`), the points
    ``f_+-j = f(a +- h s_j)`` (``h^2 = 3``) give the mean ``(h^2 - 5) / h^2 f(a) + sum_j (f_+j + f_-j) / (2 h^2)``
    and the covariance ``S1 S1^T + S2 S2^T``, ``S1_j = (f_+j - f_-j) / (2 h)``, ``S2_j = sqrt(h^2 - 1) / (2 h^2)
    (f_+j + f_-j - 2 f(a))``; the pose-map rows become ``F P_pm`` with ``F = S1_pose L^-1``, the divided-difference
    Jacobian. Exact for the first two moments of a quadratic motion."""
    h2 = 3.0
    h = math.sqrt(h2)
    lo = np.linalg.cholesky(p[:3, :3] + 1e-15 * np.eye(3))
    fx = np.empty((3, 3))
    fu = np.empty((3, 2))
    f0 = np.empty(3)
    pose = x[:3].copy()
    _motion(pose, ds_r, ds_l, b, f0, fx, fu)
    fp = np.empty(3)
    fm = np.empty(3)
    loc = np.empty(3)
    s1 = np.zeros((3, 5))
    s2 = np.zeros((3, 5))
    mean = (h2 - 5.0) / h2 * f0
    for j in range(5):
        dr = 0.0
        dl = 0.0
        for a in range(3):
            loc[a] = pose[a] + (h * lo[a, j] if j < 3 else 0.0)
        if j == 3:
            dr = h * math.sqrt(q_r)
        elif j == 4:
            dl = h * math.sqrt(q_l)
        _motion(loc, ds_r + dr, ds_l + dl, b, fp, fx, fu)
        for a in range(3):
            loc[a] = pose[a] - (h * lo[a, j] if j < 3 else 0.0)
        _motion(loc, ds_r - dr, ds_l - dl, b, fm, fx, fu)
        for a in range(3):
            mean[a] += (fp[a] + fm[a]) / (2.0 * h2)
            s1[a, j] = (fp[a] - fm[a]) / (2.0 * h)
            s2[a, j] = math.sqrt(h2 - 1.0) / (2.0 * h2) * (fp[a] + fm[a] - 2.0 * f0[a])
    # F = S1_pose L^-1: solve F L = S1[:, :3]
    f = np.linalg.solve(lo.T, s1[:, :3].T).T
    rows = np.zeros((3, n))
    for r in range(3):
        for k in range(3):
            for c in range(3, n):
                rows[r, c] += f[r, k] * p[k, c]
    for r in range(3):
        for c in range(3, n):
            p[r, c] = rows[r, c]
            p[c, r] = rows[r, c]
    pp = s1 @ s1.T + s2 @ s2.T
    for r in range(3):
        for c in range(3):
            p[r, c] = 0.5 * (pp[r, c] + pp[c, r])
    x[0], x[1], x[2] = mean[0], mean[1], _wrap(mean[2])


@njit(cache=True)
def _predict_all(xs: np.ndarray, ps: np.ndarray, ds_r: float, ds_l: float, b: float, q_r: float,
                 q_l: float, dd: bool) -> None:
    """The prediction of every component (C, n), (C, n, n) in place: ``EKFSLAM``'s, or with ``dd``
    :func:`_predict_dd`."""
    lin = np.zeros(2)
    n = xs.shape[1]
    for c in range(xs.shape[0]):
        if dd:
            _predict_dd(xs[c], ps[c], n, ds_r, ds_l, b, q_r, q_l)
        else:
            _predict(xs[c], ps[c], n, ds_r, ds_l, b, q_r, q_l, False, lin)


@njit(cache=True)
def _update_all(xs: np.ndarray, ps: np.ndarray, i0: int, z: float, r: float, dx: float, dy: float,
                gate2: float, loglik: np.ndarray, nis: np.ndarray) -> int:
    """The DD2 bearing update of every component in place; ``loglik`` (C,) the log-likelihood
    ``-(nu^2 / S + ln S) / 2`` of the bearing under each (before its update), ``nis`` (C,) ``nu^2 / S``. When
    every component's gate rejects the bearing nothing changes. Returns the number of components that admitted it."""
    n = xs.shape[1]
    out = np.zeros(3)
    lin = np.zeros(2)
    nl = np.zeros(2)
    cc = xs.shape[0]
    # the gate first, without touching any state: is the bearing admitted by some component?
    admitted = 0
    xt = np.empty(n)
    pt = np.empty((n, n))
    ok = np.zeros(cc, dtype=np.bool_)
    for c in range(cc):
        xt[:] = xs[c]
        pt[:, :] = ps[c]
        ok[c] = _update(xt, pt, n, i0, z, r, dx, dy, gate2, out, False, lin, nl, True, False)
        loglik[c] = -0.5 * (out[2] + math.log(out[1]))
        nis[c] = out[2]
        if ok[c]:
            admitted += 1
            xs[c] = xt
            ps[c] = pt
    return admitted


@njit(cache=True)
def _initialise_all(xs: np.ndarray, ps: np.ndarray, out_x: np.ndarray, out_p: np.ndarray, i0: int, z: float,
                    r: float, dx: float, dy: float, means: np.ndarray, variances: np.ndarray) -> None:
    """Component ``c K + k`` of the outputs (C K, n), (C K, n, n): component ``c`` with the landmark at ``i0``
    initialised from bearing ``z`` with the inverse depth prior ``N(means[k], variances[k])``."""
    n = xs.shape[1]
    kk = means.shape[0]
    for c in range(xs.shape[0]):
        for k in range(kk):
            j = c * kk + k
            out_x[j] = xs[c]
            out_p[j] = ps[c]
            _initialise(out_x[j], out_p[j], n, i0, z, r, dx, dy, means[k], variances[k])


@njit(cache=True)
def _euclidean_all(xs: np.ndarray, ps: np.ndarray, seen: np.ndarray, est: np.ndarray, cov: np.ndarray,
                   unseen_variance: float) -> None:
    """``EKFSLAM.euclidean`` of every component: ``est`` (C, m), ``cov`` (C, m, m)."""
    for c in range(xs.shape[0]):
        _euclidean(xs[c], ps[c], seen, est[c], cov[c], unseen_variance, False)


def _moments(w: np.ndarray, xs: np.ndarray, ps: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean (n,) and covariance (n, n) of the Gaussian sum ``sum_c w_c N(xs[c], ps[c])`` (``w`` sums to 1), the
    entries ``angles`` unwrapped about the heaviest component and the mean's wrapped to (-pi, pi]."""
    ref = xs[int(np.argmax(w))]
    d = xs - ref
    d[:, angles] = np.pi - np.mod(np.pi - d[:, angles], 2.0 * np.pi)
    md = w @ d
    e = d - md
    cov = np.einsum("c,cab->ab", w, ps) + (e * w[:, None]).T @ e
    cov = 0.5 * (cov + cov.T)
    mean = ref + md
    mean[angles] = np.pi - np.mod(np.pi - mean[angles], 2.0 * np.pi)
    return mean, cov


class GaussianSumSLAM:
    """Gaussian-sum EKF-SLAM (module docstring) with the interface of :class:`~vsenvs.estimators.ekf_slam.EKFSLAM`
    that ActiveSLAM uses: :meth:`reset`, :meth:`predict`, :meth:`update_many`, :meth:`euclidean`, ``initialised``,
    ``pose`` and ``pose_covariance`` (of the sum's moments).

    Args:
        n_landmarks, half_axle, wheel_noise, wheel_noise_floor, camera_offset, gate_probability, min_range,
            max_range, depth_hypotheses: as for ``EKFSLAM`` (``max_range`` required; ``depth_hypotheses`` = K,
            the terms of each landmark's depth prior).
        prune_weight: components of weight below it times the largest weight are dropped.
        merge_ratio: an open landmark's components are merged once the weighted spread of their inverse depths is
            at most this times the mean of their variances (module docstring).
        max_components: the most components (default ``depth_hypotheses^2``: two landmarks open at a time); a split
            beyond it waits (module docstring), and beyond it the open landmark of the smallest spread is merged.
        dd_prediction: the DD2 prediction of each component's pose instead of the EKF's (module docstring).
    """

    def __init__(self, n_landmarks: int, half_axle: float, wheel_noise: float = 0.02,
                 wheel_noise_floor: float = 1e-4, camera_offset: tuple[float, float] = (0.0, 0.0),
                 gate_probability: float = 0.99, min_range: float = 0.6, max_range: float = 5.0,
                 depth_hypotheses: int = 17, prune_weight: float = 1e-4, merge_ratio: float = 0.05,
                 max_components: int | None = None, dd_prediction: bool = False) -> None:
        self._ekf = EKFSLAM(n_landmarks, half_axle, wheel_noise=wheel_noise, wheel_noise_floor=wheel_noise_floor,
                            camera_offset=camera_offset, gate_probability=gate_probability, min_range=min_range,
                            divided_difference=True, depth_hypotheses=depth_hypotheses, max_range=max_range)
        e = self._ekf
        self.n_landmarks, self.half_axle, self.camera_offset = e.n_landmarks, e.half_axle, e.camera_offset
        self.wheel_noise, self.wheel_noise_floor, self.gate2 = e.wheel_noise, e.wheel_noise_floor, e.gate2
        self.depth_means, self.depth_stds = e.depth_means, e.depth_stds
        self.prune_weight = float(prune_weight)
        if not 0.0 <= self.prune_weight < 1.0:
            raise ValueError(f"prune_weight must be in [0, 1), got {prune_weight!r}")
        self.merge_ratio = check_positive("merge_ratio", merge_ratio)
        if max_components is None:
            max_components = depth_hypotheses**2
        if isinstance(max_components, bool) or not isinstance(max_components, (int, np.integer)) or (
                max_components < depth_hypotheses):
            raise ValueError(f"max_components must be an integer >= depth_hypotheses ({depth_hypotheses}), got "
                             f"{max_components!r}")
        self.max_components = int(max_components)
        if not isinstance(dd_prediction, (bool, np.bool_)):
            raise ValueError(f"dd_prediction must be True or False, got {dd_prediction!r}")
        self.dd_prediction = bool(dd_prediction)
        self.dim = e.dim
        self.initialised = np.zeros(self.n_landmarks, dtype=bool)
        #: the landmarks whose depth is still a sum over the components (module docstring)
        self.open = np.zeros(self.n_landmarks, dtype=bool)
        #: the landmarks seen whose initialisation waits for components to be freed (their bearings are unused)
        self.pending = np.zeros(self.n_landmarks, dtype=bool)
        self.reset(np.zeros(3))

    # ------------------------------------------------------------------ state
    @property
    def components(self) -> int:
        """The number of components of the sum."""
        return self._w.shape[0]

    @property
    def weights(self) -> np.ndarray:
        """(C,) the components' normalised weights."""
        return self._w.copy()

    @property
    def pose(self) -> np.ndarray:
        """(3,) the sum's mean pose ``(x, y, theta)``."""
        return _moments(self._w, self._xs[:, :3], self._ps[:, :3, :3], np.array([2]))[0]

    @property
    def pose_covariance(self) -> np.ndarray:
        """(3, 3) the sum's pose covariance."""
        return _moments(self._w, self._xs[:, :3], self._ps[:, :3, :3], np.array([2]))[1]

    def _angles(self) -> np.ndarray:
        return np.array([2] + [POSE_DIM + LANDMARK_DIM * i + 2 for i in np.flatnonzero(self.initialised)])

    def reset(self, pose: np.ndarray, pose_covariance: np.ndarray | None = None) -> None:
        """One component at ``pose`` (3,) with covariance (3, 3) (default 0) and no landmarks."""
        self._xs = np.zeros((1, self.dim))
        self._ps = np.zeros((1, self.dim, self.dim))
        self._xs[0, :3] = as_array("pose", pose, (3,))
        if pose_covariance is not None:
            self._ps[0, :3, :3] = as_array("pose_covariance", pose_covariance, (3, 3))
        self._w = np.ones(1)
        #: (C, N) each component's term of each open landmark's depth prior (-1 for the others)
        self._terms = np.full((1, self.n_landmarks), -1, dtype=np.int64)
        self.initialised[:] = False
        self.open[:] = False
        self.pending[:] = False

    def predict(self, u: np.ndarray) -> None:
        """Propagate every component with the odometry ``u = (ds_r, ds_l)`` (m)."""
        uu = as_array("u", u, (2,))
        self._predict(float(uu[0]), float(uu[1]))

    def _predict(self, ds_r: float, ds_l: float) -> None:
        k, s0 = self.wheel_noise, self.wheel_noise_floor
        _predict_all(self._xs, self._ps, ds_r, ds_l, self.half_axle, s0 * s0 + (k * ds_r) ** 2,
                     s0 * s0 + (k * ds_l) ** 2, self.dd_prediction)

    # ------------------------------------------------------------------ bearings
    def update_many(self, visible: np.ndarray, z: np.ndarray, variances: np.ndarray) -> int:
        """Process the bearings ``z`` (N,) (variances (N,), rad^2) of the landmarks flagged in ``visible`` (N,), in id
        order (module docstring), then prune and merge. Returns the number of bearings rejected by every
        component's gate."""
        rejected = 0
        for i in np.flatnonzero(visible):
            rejected += not self._bearing(int(i), float(z[i]), float(variances[i]))
        self._prune()
        self._merge()
        return rejected

    def _bearing(self, i: int, z: float, r: float) -> bool:
        i0 = POSE_DIM + LANDMARK_DIM * i
        dx, dy = self.camera_offset
        if not self.initialised[i]:
            kk = self.depth_means.shape[0]
            c = self._w.shape[0]
            if c * kk > self.max_components:  # delayed: the landmark waits until a merge frees components
                self.pending[i] = True
                return True
            self.pending[i] = False
            xs, ps = np.empty((c * kk, self.dim)), np.empty((c * kk, self.dim, self.dim))
            _initialise_all(self._xs, self._ps, xs, ps, i0, z, r, dx, dy, self.depth_means, self.depth_stds**2)
            self._xs, self._ps = xs, ps
            self._w = np.repeat(self._w / kk, kk)
            self._terms = np.repeat(self._terms, kk, axis=0)
            self._terms[:, i] = np.tile(np.arange(kk), c)
            self.initialised[i] = True
            self.open[i] = True
            return True
        loglik, nis = np.empty(self._w.shape[0]), np.empty(self._w.shape[0])
        if _update_all(self._xs, self._ps, i0, z, r, dx, dy, self.gate2, loglik, nis) == 0:
            return False
        lw = np.log(np.maximum(self._w, 1e-300)) + loglik
        w = np.exp(lw - lw.max())
        self._w = w / w.sum()
        return True

    def _keep(self, keep: np.ndarray) -> None:
        self._xs, self._ps, self._terms = self._xs[keep], self._ps[keep], self._terms[keep]
        w = self._w[keep]
        self._w = w / w.sum()

    def _prune(self) -> None:
        keep = self._w >= self.prune_weight * self._w.max()
        if not keep.all():
            self._keep(keep)

    def _spread(self, i: int) -> float:
        """The largest, over the groups of components agreeing on the other open landmarks' terms, ratio of the
        weighted spread of landmark i's inverse depth to the mean of its variances."""
        k = POSE_DIM + LANDMARK_DIM * i + 3
        others = self.open.copy()
        others[i] = False
        keys = self._terms[:, others]
        worst = 0.0
        groups = [np.ones(len(keys), dtype=bool)] if keys.shape[1] == 0 else [
            np.all(keys == key, axis=1) for key in np.unique(keys, axis=0)]
        for g in groups:
            w = self._w[g] / self._w[g].sum()
            rho = self._xs[g, k]
            mean = w @ rho
            worst = max(worst, float(w @ (rho - mean) ** 2) / max(float(w @ self._ps[g, k, k]), 1e-300))
        return worst

    def _close(self, i: int) -> None:
        """Merge the components over landmark i's terms (each group agreeing on the others' by its moments)."""
        self.open[i] = False
        self._terms[:, i] = -1
        keys = self._terms
        groups = [np.all(keys == key, axis=1) for key in np.unique(keys, axis=0)]
        angles = self._angles()
        xs = np.empty((len(groups), self.dim))
        ps = np.empty((len(groups), self.dim, self.dim))
        w = np.empty(len(groups))
        terms = np.empty((len(groups), self.n_landmarks), dtype=np.int64)
        for j, g in enumerate(groups):
            w[j] = self._w[g].sum()
            xs[j], ps[j] = _moments(self._w[g] / w[j], self._xs[g], self._ps[g], angles)
            terms[j] = keys[np.flatnonzero(g)[0]]
        self._xs, self._ps, self._w, self._terms = xs, ps, w / w.sum(), terms

    def _merge(self) -> None:
        for i in np.flatnonzero(self.open):
            if self._spread(int(i)) <= self.merge_ratio:
                self._close(int(i))
        while self._w.shape[0] > self.max_components:
            opened = np.flatnonzero(self.open)
            self._close(int(opened[np.argmin([self._spread(int(i)) for i in opened])]))

    # ------------------------------------------------------------------ estimate
    def euclidean(self, unseen_std: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The Euclidean state ``(x, y, theta, m_1x, m_1y, ...)`` (3 + 2N,) and covariance of the sum: the weighted
        moments of the components' ``EKFSLAM.euclidean`` (landmarks not yet seen as there)."""
        m = POSE_DIM + 2 * self.n_landmarks
        c = self._w.shape[0]
        est, cov = np.empty((c, m)), np.empty((c, m, m))
        _euclidean_all(self._xs, self._ps, self.initialised, est, cov,
                       np.nan if unseen_std is None else float(unseen_std) ** 2)
        if c == 1:
            return est[0], cov[0]
        return _moments(self._w, est, cov, np.array([2]))

