"""EKF-SLAM of a planar differential-drive robot with bearing-only landmark observations.

The classical EKF-SLAM (Durrant-Whyte & Bailey, "Simultaneous localization and mapping: part I", IEEE Robotics &
Automation Magazine 13(2), 2006; Bailey, Nieto, Guivant, Stevens & Nebot, "Consistency of the EKF-SLAM algorithm",
IROS 2006) with the landmarks in the inverse-depth parametrisation of Civera, Davison & Montiel ("Inverse depth
parametrization for monocular SLAM", IEEE T-RO 24(5), 2008), written here for the plane.

State (internal, world frame ``w``: x, y on the floor, z up; angles counter-clockwise about z, rad)::

    X = (x, y, theta,  x0_1, y0_1, phi_1, rho_1,  ...,  x0_N, y0_N, phi_N, rho_N)      size 3 + 4 N

``(x, y, theta)`` is the robot's pose (the axle middle and its heading). Landmark ``i`` (marker id ``i``) is the
point ``m_i = (x0_i, y0_i) + (cos phi_i, sin phi_i) / rho_i``: ``(x0, y0)`` is the camera's position when the
landmark was first seen, ``phi`` the azimuth of the ray and ``rho`` the inverse distance along it (1/m). Its block
stays zero (and is ignored) until the landmark is first observed; :meth:`EKFSLAM.euclidean` returns the usual
Euclidean state ``(x, y, theta, m_1x, m_1y, ...)`` and its covariance through the Jacobian of ``m_i``.

Motion model (odometry as the control input): the wheel encoders report the arc lengths ``u = (ds_r, ds_l)`` (m)
rolled by the right and left wheels over the step; with half axle ``b``::

    ds = (ds_r + ds_l) / 2,  dth = (ds_r - ds_l) / (2 b),  c = ds sinc(dth / 2),  a = theta + dth / 2
    x' = x + c cos a,  y' = y + c sin a,  theta' = theta + dth

the exact integration of the unicycle at constant speeds (a circular arc of chord ``c``; the straight segment when
``dth = 0``). Odometry noise: the true increments are the reported ones plus independent zero-mean Gaussian errors
of standard deviation ``sigma_i = sqrt(sigma0^2 + (k ds_i)^2)`` (``k``: the relative error of each wheel's
increment, slip and encoder quantisation; ``sigma0``: a floor, m), so ``Q = diag(sigma_r^2, sigma_l^2)`` and
``P <- F_x P F_x^T + F_u Q F_u^T`` on the pose block (``F_x``, ``F_u``: :func:`motion`).

Measurement: the bearing of landmark ``i`` seen from the camera's centre ``c = (x, y) + R(theta) d`` (``d``: the
camera's horizontal offset in the base frame, x forward, y left), relative to the robot's heading::

    beta = atan2(m_y - c_y, m_x - c_x) - theta        (wrapped to (-pi, pi])

computed in the inverse-depth form ``atan2(D_y, D_x) - theta`` with ``D = rho ((x0, y0) - c) + (cos phi, sin phi)``
(the same angle for rho > 0, and defined for a landmark at infinity, rho = 0). A bearing rather than a normalized
image coordinate is chosen so that the model does not depend on the camera's tilt or on the marker's height: the
environment turns the marker's (noisy) pixel into a bearing through the known camera mounting, and hands the
filter the bearing variance propagated from the pixel noise.

Update: innovation ``nu = wrap(z - h(X))``, ``S = H P H^T + r``; the association is known from the marker id but is
validated by the Mahalanobis gate ``nu^2 / S <= g^2`` (a wrong association is rejected and leaves the filter
untouched); ``K = P H^T / S``, ``X <- X + K nu`` and ``P <- P - K p^T - p K^T + S K K^T`` with ``p = P H^T``,
in ``O(n^2)`` (``H`` has 7 non-zero entries) in a compiled kernel, each entry written once for both triangles so
that ``P`` stays exactly symmetric. That expression is the exact expansion, for a scalar measurement, of the
Joseph form ``(I - K H) P (I - K H)^T + K r K^T`` (an identity for any gain K); with the optimal gain used here it
also equals ``P - p p^T / S``, the standard form ``(I - K H) P``. Evaluated expanded, it keeps the Joseph form's
insensitivity to an error in K (the error in P is second order in it) but, being a difference, not the structural
protection of positive semi-definiteness under rounding that the factored form (a sum of two positive
semi-definite terms) has (docs/maths.md#ekf-slam).

Consistency (``observability_constrained=True``, the OC-EKF). Planar SLAM cannot observe a global translation or a
global rotation of the whole scene (the bearings do not change), a 3-dimensional unobservable subspace spanned at a
state ``X`` by the columns of ``N(X)``: ``(1, 0)`` and ``(0, 1)`` on every position (the pose's and each anchor's),
and the rotation about the world origin, ``J (x, y) = (-y, x)`` on every position, 1 on the heading and on every
azimuth ``phi``, 0 on every ``rho``. The standard EKF evaluates its Jacobians at successive estimates, which makes
the rotation direction spuriously observable in its linearised model: the filter gains information it cannot
have and becomes overconfident (Julier & Uhlmann, "A counter example to the theory of simultaneous localization
and map building", ICRA 2001; Bailey et al. 2006; Huang, Mourikis & Roumeliotis, "Observability-based rules for
designing consistent EKF SLAM estimators", IJRR 29(5), 2010). The OC-EKF (Huang et al. 2010; in the projection
form of Hesch, Kottas, Bowman & Roumeliotis, "Consistency analysis and improvement of vision-aided inertial
navigation", IEEE T-RO 30(1), 2014) keeps ``N`` unobservable in the linearised model: the pose's rotation column is
taken at the position ``l`` of the last prediction, the heading column of ``F_x`` becomes ``J (p' - l)`` (``p'``: the
predicted position; then ``l <- p'``), so that ``F_x N_k = N_k+1``; a new landmark's rotation column is ``J_init``
applied to the pose's (fixed from then on, landmarks being static); and each bearing's Jacobian row ``H`` (7
non-zero entries) is replaced by ``H - (H N) (N^T N)^-1 N^T`` (N restricted to those 7 rows), the smallest change
that makes ``H N = 0``. The predicted bearing, the innovation and the noise Jacobian ``F_u`` stay at the latest
estimates. Consequence, tested: adding any covariance ``N C N^T`` along the unobservable directions to the prior
adds exactly ``N C N^T`` to every later covariance and changes no estimate.

Linearisation error (``divided_difference=True``, the DD2 update). A bearing of a landmark whose inverse depth is
still poorly known is far from linear over the covariance (``D`` is bilinear in ``rho`` and the camera position,
and the bearing of a close landmark curves with the position), while the bearing noise is small (1 px at f = 416 px:
2.4 mrad): the second-order terms exceed the noise, which the EKF ignores. The second-order divided-difference filter
of Nørgaard, Poulsen & Ravn ("New developments in state estimation for nonlinear systems", Automatica 36(11), 2000)
replaces the Taylor expansion by Stirling's interpolation over the covariance: with ``P7 = V diag(lambda) V^T`` the
covariance of the 7 entries the bearing depends on and ``z_+-j`` the bearings at ``X +- h sqrt(lambda_j) v_j``
(``h^2 = 3``, the Gaussian's kurtosis), the Jacobian row is ``sum_j v_j^T (z_+j - z_-j) / (2 h sqrt(lambda_j))``,
the prediction ``h(X) + sum_j (z_+j + z_-j - 2 h(X)) / (2 h^2)`` and ``S = H P H^T + r +
(h^2 - 1) / (4 h^4) sum_j (z_+j + z_-j - 2 h(X))^2``; the gain and the (Joseph-expanded) covariance update are the
EKF's with that row and S. For a linear bearing it is the EKF exactly.

Initialisation (undelayed, from one bearing, Civera et al. 2008): ``(x0, y0) = c``, ``phi = theta + beta``,
``rho = rho_0`` with std ``sigma_rho``; by default ``rho_0 = sigma_rho = 1 / (3 min_range)``, so that the prior's
two-sigma interval spans from ``min_range`` to infinity (rho = 0 one sigma below the mean), as Civera et al. choose
their prior to include points at infinity. The new block's covariance and its cross-covariance with the
rest of the state follow from the Jacobian of the initialisation function with respect to the pose and the
bearing.

Log inverse depth (``log_inverse_depth=True``, with ``max_range``). The fourth entry of each landmark is
``s = ln rho`` instead of ``rho``: the depth can never be negative, and infinity (rho = 0) is ``s = -inf``, the
limit that bearings can approach only as their evidence for it grows (``dh/ds = rho dh/drho`` vanishes with rho).
The prior ``s ~ N(s_0, sigma_s^2)`` has its two-sigma interval ``[ln(1 / max_range), ln(1 / min_range)]`` (the
camera's range: a landmark is first seen within it). The bearing, its Jacobian, the DD2 points and the Euclidean
conversion use ``rho = exp(s)``; everything else is unchanged.

Gaussian sum over the depth (``depth_hypotheses = K > 0``, with ``max_range``): a delayed use of each landmark in
the spirit of Kwok & Dissanayake ("An efficient multiple hypothesis filter for bearing-only SLAM", IROS 2004) and
Sola, Monin, Devy & Lemaire ("Undelayed initialization in bearing only SLAM", IROS 2005). The prior of the inverse
depth is a sum of K Gaussians of equal weight, means ``rho_k`` in geometric progression of ratio ``alpha`` from
``1 / max_range`` to ``1 / min_range`` and stds ``rho_k (alpha - 1) / 2`` (neighbours two sigma apart): each is
narrow enough (9.7 % of its mean for K = 13 over 0.6-5 m) for the bearing to be nearly linear over it. The anchor
``(x0, y0, phi)`` enters the state at the first bearing as usual, correlated with the pose; ``rho`` stays
uncorrelated with everything, so each term is the state with ``(rho_k, sigma_k^2)`` in that entry, and the terms
share all else. Each later bearing multiplies term k's weight by its likelihood ``N(nu_k; 0, S_k)`` (the EKF's
innovation and its variance at ``rho_k``, with ``sigma_k^2`` on rho) and updates nothing else: the bearings of an
unconfirmed landmark are not used for the pose or the map (no information is counted twice; some is discarded).
Meanwhile the state holds the moment-matched sum in the rho entry (for the Euclidean map). Once one term holds
``depth_confidence`` of the weight, that term's Gaussian, its std multiplied by ``depth_inflation``, replaces the
sum and the landmark is *confirmed*: its bearings are processed by the usual update from then on. The inflation
stands for what the sum does not model: the term was chosen by bearings taken from the estimated poses, so its
error is correlated with the pose error, while it enters the state uncorrelated (measured in
docs/maths.md#ekf-slam-consistency: with the true depth drawn from the term's Gaussian instead, the pose NEES is
consistent; with the chosen term, not). A bearing that no term admits through the gate is
rejected.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_nonnegative, check_positive

__all__ = ["EKFSLAM", "motion", "bearing", "wrap_angle", "landmark_point", "chi2_gate", "POSE_DIM", "LANDMARK_DIM"]

POSE_DIM = 3
LANDMARK_DIM = 4


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2.0 * np.pi) if np.ndim(a) else _wrap(float(a))


@njit(cache=True)
def _wrap(a: float) -> float:
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit(cache=True)
def _sinc(a: float) -> tuple[float, float]:
    """``sin(a) / a`` and its derivative, by their series near 0."""
    if abs(a) < 1e-4:
        a2 = a * a
        return 1.0 - a2 / 6.0, -a / 3.0 + a * a2 / 30.0
    s, c = math.sin(a), math.cos(a)
    return s / a, (a * c - s) / (a * a)


@njit(cache=True)
def _motion(pose: np.ndarray, ds_r: float, ds_l: float, b: float, out: np.ndarray, fx: np.ndarray,
            fu: np.ndarray) -> None:
    ds = 0.5 * (ds_r + ds_l)
    dth = (ds_r - ds_l) / (2.0 * b)
    sc, dsc = _sinc(0.5 * dth)
    chord = ds * sc
    a = pose[2] + 0.5 * dth
    ca, sa = math.cos(a), math.sin(a)
    out[0] = pose[0] + chord * ca
    out[1] = pose[1] + chord * sa
    out[2] = pose[2] + dth
    fx[:, :] = 0.0
    fx[0, 0] = 1.0
    fx[1, 1] = 1.0
    fx[2, 2] = 1.0
    fx[0, 2] = -chord * sa
    fx[1, 2] = chord * ca
    # d(chord, a, theta')/d(ds, dth), then d(ds, dth)/d(ds_r, ds_l) = [[1/2, 1/2], [1/(2b), -1/(2b)]]
    dx_dds, dy_dds = sc * ca, sc * sa
    dchord_ddth = ds * dsc * 0.5
    dx_ddth = dchord_ddth * ca - chord * sa * 0.5
    dy_ddth = dchord_ddth * sa + chord * ca * 0.5
    ib = 1.0 / (2.0 * b)
    fu[0, 0] = 0.5 * dx_dds + ib * dx_ddth
    fu[0, 1] = 0.5 * dx_dds - ib * dx_ddth
    fu[1, 0] = 0.5 * dy_dds + ib * dy_ddth
    fu[1, 1] = 0.5 * dy_dds - ib * dy_ddth
    fu[2, 0] = ib
    fu[2, 1] = -ib


def motion(pose: np.ndarray, u: np.ndarray, half_axle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact unicycle step from wheel arc increments, with its Jacobians.

    Args:
        pose: (3,) ``(x, y, theta)`` in the world frame (m, m, rad).
        u: (2,) ``(ds_r, ds_l)``, the arc lengths rolled by the right and left wheels (m).
        half_axle: ``b``, the distance from the axle middle to each wheel (m).

    Returns:
        ``(pose', F_x, F_u)``: the new pose (3,) (theta not wrapped), ``d pose'/d pose`` (3, 3) and
        ``d pose'/d u`` (3, 2).
    """
    p = as_array("pose", pose, (3,))
    uu = as_array("u", u, (2,))
    out, fx, fu = np.empty(3), np.empty((3, 3)), np.empty((3, 2))
    _motion(p, float(uu[0]), float(uu[1]), check_positive("half_axle", half_axle), out, fx, fu)
    return out, fx, fu


@njit(cache=True)
def _bearing(x: np.ndarray, i0: int, dx: float, dy: float, hp: np.ndarray, hl: np.ndarray,
             lg: bool = False) -> float:
    """Predicted bearing of the landmark whose block starts at ``x[i0]``; fills ``hp`` (3,) = dh/dpose and
    ``hl`` (4,) = dh/d(x0, y0, phi, rho). With ``lg`` the fourth entry is ``s = ln rho`` (then ``hl[3]`` is
    dh/ds = rho dh/drho)."""
    th = x[2]
    ct, st = math.cos(th), math.sin(th)
    cx = x[0] + dx * ct - dy * st
    cy = x[1] + dx * st + dy * ct
    x0, y0, phi, rho = x[i0], x[i0 + 1], x[i0 + 2], x[i0 + 3]
    if lg:
        rho = math.exp(rho)
    cp, sp = math.cos(phi), math.sin(phi)
    ex, ey = x0 - cx, y0 - cy
    ddx = rho * ex + cp
    ddy = rho * ey + sp
    q = ddx * ddx + ddy * ddy
    # d beta / d D = (-D_y, D_x) / q
    gx, gy = -ddy / q, ddx / q
    # D depends on c through -rho c; c on (x, y, theta)
    dcx_dth = -dx * st - dy * ct
    dcy_dth = dx * ct - dy * st
    hp[0] = -rho * gx
    hp[1] = -rho * gy
    hp[2] = -rho * (gx * dcx_dth + gy * dcy_dth) - 1.0
    hl[0] = rho * gx
    hl[1] = rho * gy
    hl[2] = gx * (-sp) + gy * cp
    hl[3] = gx * ex + gy * ey
    if lg:
        hl[3] *= rho
    return _wrap(math.atan2(ddy, ddx) - th)


def _as_landmark(landmark: np.ndarray, log_inverse_depth: bool) -> np.ndarray:
    """``landmark`` (4,) checked finite, except a fourth entry of ``-inf`` with ``log_inverse_depth`` (rho = 0)."""
    if not isinstance(log_inverse_depth, (bool, np.bool_)):
        raise ValueError(f"log_inverse_depth must be True or False, got {log_inverse_depth!r}")
    if log_inverse_depth and np.shape(landmark) == (4,) and np.asarray(landmark)[3] == -np.inf:
        return np.concatenate([as_array("landmark", np.asarray(landmark)[:3], (3,)), [-np.inf]])
    return as_array("landmark", landmark, (4,))


def bearing(pose: np.ndarray, landmark: np.ndarray, camera_offset: tuple[float, float] = (0.0, 0.0),
            log_inverse_depth: bool = False) -> tuple[float, np.ndarray, np.ndarray]:
    """Bearing of an inverse-depth landmark from the camera on the robot, with its Jacobians.

    Args:
        pose: (3,) robot pose ``(x, y, theta)`` (world frame; m, rad).
        landmark: (4,) ``(x0, y0, phi, rho)`` (m, m, rad, 1/m), or ``(x0, y0, phi, ln rho)`` with
            ``log_inverse_depth`` (``ln rho = -inf``: a landmark at infinity).
        camera_offset: the camera centre's horizontal position ``(d_x, d_y)`` in the base frame (m).
        log_inverse_depth: the fourth entry is ``ln rho`` (module docstring); ``H_landmark[3]`` is then the
            derivative with respect to it.

    Returns:
        ``(beta, H_pose (3,), H_landmark (4,))``; beta in (-pi, pi].
    """
    x = np.concatenate([as_array("pose", pose, (3,)), _as_landmark(landmark, log_inverse_depth)])
    hp, hl = np.empty(3), np.empty(4)
    beta = _bearing(x, 3, float(camera_offset[0]), float(camera_offset[1]), hp, hl, bool(log_inverse_depth))
    return beta, hp, hl


def landmark_point(landmark: np.ndarray, log_inverse_depth: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The Euclidean point ``m = (x0, y0) + (cos phi, sin phi) / rho`` (2,) of an inverse-depth landmark (4,) and its
    Jacobian (2, 4) (rho clamped to >= 1e-6 1/m: a landmark at infinity maps 1,000 km away). With
    ``log_inverse_depth`` the fourth entry is ``ln rho`` and the Jacobian's last column is ``d m / d ln rho``."""
    x0, y0, phi, q = _as_landmark(landmark, log_inverse_depth)
    rho = max(math.exp(q) if log_inverse_depth else q, 1e-6)
    dr = rho if log_inverse_depth else 1.0
    c, s = math.cos(phi), math.sin(phi)
    m = np.array([x0 + c / rho, y0 + s / rho])
    j = np.array([[1.0, 0.0, -s / rho, -c * dr / rho**2], [0.0, 1.0, c / rho, -s * dr / rho**2]])
    return m, j


def chi2_gate(probability: float, dof: int = 1) -> float:
    """The gate ``g^2``: the ``probability`` quantile of the chi-square distribution with ``dof`` degrees of freedom."""
    from scipy.stats import chi2

    return float(chi2.ppf(probability, dof))


@njit(cache=True)
def _predict(x: np.ndarray, p: np.ndarray, n: int, ds_r: float, ds_l: float, b: float, q_r: float,
             q_l: float, oc: bool, lin: np.ndarray) -> None:
    """In place: pose mean, pose block ``F P F^T + G Q G^T`` and pose-map rows ``F P_pm`` of the first n entries.
    With ``oc`` the heading column of ``F`` is ``J (p' - lin)`` instead of ``J (p' - p)`` (``lin``: the position of
    the previous prediction, the observability-constrained rule, module docstring) and ``lin`` becomes ``p'``."""
    pose = x[:3].copy()
    new = np.empty(3)
    fx = np.empty((3, 3))
    fu = np.empty((3, 2))
    _motion(pose, ds_r, ds_l, b, new, fx, fu)
    if oc:
        fx[0, 2] = -(new[1] - lin[1])
        fx[1, 2] = new[0] - lin[0]
        lin[0], lin[1] = new[0], new[1]
    x[0], x[1], x[2] = new[0], new[1], _wrap(new[2])
    # rows 0..2 of F P (F acts on the pose rows only)
    rows = np.zeros((3, n))
    for r in range(3):
        for k in range(3):
            f = fx[r, k]
            if f != 0.0:
                for c in range(n):
                    rows[r, c] += f * p[k, c]
    for r in range(3):
        for c in range(3, n):
            p[r, c] = rows[r, c]
            p[c, r] = rows[r, c]
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += rows[r, k] * fx[c, k]
            acc += fu[r, 0] * q_r * fu[c, 0] + fu[r, 1] * q_l * fu[c, 1]
            p[r, c] = acc
    for r in range(3):
        for c in range(r + 1, 3):
            s = 0.5 * (p[r, c] + p[c, r])
            p[r, c] = s
            p[c, r] = s


@njit(cache=True)
def _project_out(hv: np.ndarray, lin: np.ndarray, nl: np.ndarray) -> None:
    """In place: ``h <- h - (h N) (N^T N)^-1 N^T``, the smallest change of the 7 non-zero entries of a bearing's
    Jacobian row that makes it annihilate the unobservable directions ``N`` (7, 3) of the pose and of this landmark
    (columns: world x, world y, rotation about the world origin; module docstring)."""
    nn = np.zeros((7, 3))
    nn[0, 0] = 1.0
    nn[1, 1] = 1.0
    nn[0, 2] = -lin[1]
    nn[1, 2] = lin[0]
    nn[2, 2] = 1.0
    nn[3, 0] = 1.0
    nn[4, 1] = 1.0
    nn[3, 2] = nl[0]
    nn[4, 2] = nl[1]
    nn[5, 2] = 1.0
    hn = nn.T @ hv
    coef = np.linalg.solve(nn.T @ nn, hn)
    hv -= nn @ coef


@njit(cache=True)
def _divided_difference(x: np.ndarray, p: np.ndarray, i0: int, dx: float, dy: float, z0: float,
                        hv: np.ndarray, lg: bool = False) -> tuple[float, float]:
    """The second-order divided-difference (DD2) quantities of a bearing (Nørgaard, Poulsen & Ravn 2000; module
    docstring). ``z0``: the bearing at the estimate. Fills ``hv`` (7,) with the Jacobian by central differences
    along the eigenvectors ``v_j`` of the covariance ``P7`` of the 7 entries the bearing depends on, with steps
    ``h sqrt(lambda_j)``, ``h^2 = 3`` (``sum_j v_j (z_+j - z_-j) / (2 h sqrt(lambda_j))``; zero eigenvalues skipped);
    returns the predicted bearing ``z0 + sum_j (z_+j + z_-j - 2 z0) / (2 h^2)`` and the variance of the second-order
    term ``(h^2 - 1) / (4 h^4) sum_j (z_+j + z_-j - 2 z0)^2`` (>= 0), added to ``r``. The bearings of the points
    are unwrapped around ``z0``."""
    idx = np.array([0, 1, 2, i0, i0 + 1, i0 + 2, i0 + 3])
    p7 = np.empty((7, 7))
    for a in range(7):
        for b in range(7):
            p7[a, b] = p[idx[a], idx[b]]
    lam, vec = np.linalg.eigh(p7)
    h = math.sqrt(3.0)
    loc = np.empty(7)
    mean = np.empty(7)
    for a in range(7):
        mean[a] = x[idx[a]]
    hp = np.empty(3)
    hl = np.empty(4)
    hv[:] = 0.0
    first = 0.0
    second = 0.0
    zsum = 0.0
    for j in range(7):
        if lam[j] <= 1e-14 * max(lam[6], 1e-300):
            continue
        step = h * math.sqrt(lam[j])
        for a in range(7):
            loc[a] = mean[a] + step * vec[a, j]
        zp = z0 + _wrap(_bearing(loc, 3, dx, dy, hp, hl, lg) - z0)
        for a in range(7):
            loc[a] = mean[a] - step * vec[a, j]
        zm = z0 + _wrap(_bearing(loc, 3, dx, dy, hp, hl, lg) - z0)
        dz = (zp - zm) / (2.0 * step)
        for a in range(7):
            hv[a] += vec[a, j] * dz
        first += (zp - zm) ** 2
        second += (zp + zm - 2.0 * z0) ** 2
        zsum += zp + zm - 2.0 * z0
    zhat = z0 + zsum / (2.0 * h * h)
    return zhat, (h * h - 1.0) / (4.0 * h**4) * second


@njit(cache=True)
def _update(x: np.ndarray, p: np.ndarray, n: int, i0: int, z: float, r: float, dx: float, dy: float,
            gate2: float, out: np.ndarray, oc: bool, lin: np.ndarray, nl: np.ndarray, dd: bool,
            lg: bool = False) -> bool:
    """Gated scalar bearing update in place (the Joseph form's scalar expansion, see the module docstring).
    ``out`` = (innovation, S, NIS). False when rejected. With ``oc`` the Jacobian row is first projected
    (:func:`_project_out`; ``lin`` the pose's linearisation position, ``nl`` (2,) this landmark's rotation column);
    with ``dd`` the row, the prediction and an added variance come from :func:`_divided_difference`."""
    hp = np.empty(3)
    hl = np.empty(4)
    zhat = _bearing(x, i0, dx, dy, hp, hl, lg)
    idx = np.array([0, 1, 2, i0, i0 + 1, i0 + 2, i0 + 3])
    hv = np.concatenate((hp, hl))
    if dd:
        zhat, var = _divided_difference(x, p, i0, dx, dy, zhat, hv, lg)
    if oc:
        _project_out(hv, lin, nl)
    # ph = P H^T (n,)
    ph = np.zeros(n)
    for j in range(7):
        c = idx[j]
        h = hv[j]
        for k in range(n):
            ph[k] += p[k, c] * h
    s = r
    for j in range(7):
        s += hv[j] * ph[idx[j]]
    if dd:
        s += var
    nu = _wrap(z - zhat)
    out[0] = nu
    out[1] = s
    out[2] = nu * nu / s
    if not (s > 0.0) or nu * nu / s > gate2:
        return False
    kk = ph / s
    for k in range(n):
        x[k] += kk[k] * nu
    x[2] = _wrap(x[2])
    # Joseph form for a scalar measurement, expanded exactly (valid for any gain K; with K = ph / s it equals
    # P - ph ph^T / s):
    # (I - K H) P (I - K H)^T + K r K^T = P - K ph^T - ph K^T + K K^T (H P H^T + r)
    for a in range(n):
        ka, pa = kk[a], ph[a]
        for c in range(a, n):
            v = p[a, c] - ka * ph[c] - pa * kk[c] + ka * kk[c] * s
            p[a, c] = v
            p[c, a] = v
    return True


@njit(cache=True)
def _initialise(x: np.ndarray, p: np.ndarray, n: int, i0: int, z: float, r: float, dx: float, dy: float,
                rho0: float, var_rho: float) -> None:
    """Add the landmark block at ``i0`` from bearing ``z`` (variance ``r``) with prior inverse depth ``rho0``."""
    th = x[2]
    ct, st = math.cos(th), math.sin(th)
    x[i0] = x[0] + dx * ct - dy * st
    x[i0 + 1] = x[1] + dx * st + dy * ct
    x[i0 + 2] = _wrap(th + z)
    x[i0 + 3] = rho0
    # Jacobian of (x0, y0, phi) with respect to the pose (rho does not depend on it)
    jp = np.zeros((4, 3))
    jp[0, 0] = 1.0
    jp[0, 2] = -dx * st - dy * ct
    jp[1, 1] = 1.0
    jp[1, 2] = dx * ct - dy * st
    jp[2, 2] = 1.0
    # cross-covariance with everything: J_p P[pose, :]
    for a in range(4):
        for c in range(n):
            acc = 0.0
            for k in range(3):
                acc += jp[a, k] * p[k, c]
            p[i0 + a, c] = acc
            p[c, i0 + a] = acc
    for a in range(4):
        for c in range(4):
            acc = 0.0
            for k in range(3):
                for m in range(3):
                    acc += jp[a, k] * p[k, m] * jp[c, m]
            p[i0 + a, i0 + c] = acc
    p[i0 + 2, i0 + 2] += r
    p[i0 + 3, i0 + 3] += var_rho


@njit(cache=True)
def _initial_rotation_column(x: np.ndarray, dx: float, dy: float, lin: np.ndarray, nl: np.ndarray) -> None:
    """``nl`` (2,): the anchor rows of the rotation column of a landmark initialised now, ``J_init`` applied to the
    pose's rotation column ``(-lin_y, lin_x, 1)`` (the phi row is 1, the rho row 0)."""
    ct, st = math.cos(x[2]), math.sin(x[2])
    nl[0] = -lin[1] - dx * st - dy * ct
    nl[1] = lin[0] + dx * ct - dy * st


@njit(cache=True)
def _update_many(x: np.ndarray, p: np.ndarray, seen: np.ndarray, visible: np.ndarray, z: np.ndarray, r: np.ndarray,
                 dx: float, dy: float, gate2: float, rho0: float, var_rho: float, out: np.ndarray, oc: bool,
                 lin: np.ndarray, nls: np.ndarray, dd: bool, lg: bool = False) -> int:
    """Process the bearings ``z`` (variances ``r``) of the landmarks flagged ``visible``, in id order: initialise the
    unseen ones, gate and update the others. Returns the number rejected by the gate. ``oc``, ``lin`` and ``nls``
    (N, 2) (the landmarks' rotation columns): the observability-constrained variant (:func:`_update`)."""
    n = x.shape[0]
    rejected = 0
    for i in range(seen.shape[0]):
        if not visible[i]:
            continue
        i0 = 3 + 4 * i
        if not seen[i]:
            if oc:
                _initial_rotation_column(x, dx, dy, lin, nls[i])
            _initialise(x, p, n, i0, z[i], r[i], dx, dy, rho0, var_rho)
            seen[i] = True
        elif not _update(x, p, n, i0, z[i], r[i], dx, dy, gate2, out, oc, lin, nls[i], dd, lg):
            rejected += 1
    return rejected


@njit(cache=True)
def _euclidean(x: np.ndarray, p: np.ndarray, seen: np.ndarray, est: np.ndarray, cov: np.ndarray,
               unseen_variance: float = np.nan, lg: bool = False) -> None:
    """``est = g(x)``, ``cov = J P J^T`` of the Euclidean state (EKFSLAM.euclidean), J block-diagonal: I_3 on the
    pose, the (2, 4) Jacobian of ``landmark_point`` on each seen landmark. Landmarks not seen: NaN, or, when
    ``unseen_variance`` is a number, estimate 0 and that variance on the diagonal, uncorrelated."""
    fill = not math.isnan(unseen_variance)
    n_lm = seen.shape[0]
    n = x.shape[0]
    m = 3 + 2 * n_lm
    # jt: the non-zero entries of J by output row: (column start, 4 coefficients); pose rows are unit rows
    jc = np.zeros((m, 4))
    start = np.zeros(m, dtype=np.int64)
    for r in range(3):
        est[r] = x[r]
        start[r] = r
        jc[r, 0] = 1.0
    for i in range(n_lm):
        i0 = 3 + 4 * i
        r = 3 + 2 * i
        start[r] = i0
        start[r + 1] = i0
        if not seen[i]:
            est[r] = 0.0 if fill else np.nan
            est[r + 1] = est[r]
            continue
        rho = max(math.exp(x[i0 + 3]) if lg else x[i0 + 3], 1e-6)
        # d rho / d (the fourth entry): 1, or rho for s = ln rho
        dr = rho if lg else 1.0
        c, s = math.cos(x[i0 + 2]), math.sin(x[i0 + 2])
        est[r] = x[i0] + c / rho
        est[r + 1] = x[i0 + 1] + s / rho
        jc[r, 0], jc[r, 1], jc[r, 2], jc[r, 3] = 1.0, 0.0, -s / rho, -c * dr / (rho * rho)
        jc[r + 1, 0], jc[r + 1, 1], jc[r + 1, 2], jc[r + 1, 3] = 0.0, 1.0, c / rho, -s * dr / (rho * rho)
    width = np.empty(m, dtype=np.int64)
    for r in range(m):
        width[r] = 1 if r < 3 else 4
    # jp = J P (m, n)
    jp = np.zeros((m, n))
    for r in range(m):
        if r >= 3 and not seen[(r - 3) // 2]:
            continue
        for k in range(width[r]):
            cf = jc[r, k]
            if cf != 0.0:
                row = start[r] + k
                for c2 in range(n):
                    jp[r, c2] += cf * p[row, c2]
    for r in range(m):
        for c2 in range(r, m):
            if (r >= 3 and not seen[(r - 3) // 2]) or (c2 >= 3 and not seen[(c2 - 3) // 2]):
                v = (unseen_variance if r == c2 else 0.0) if fill else np.nan
            else:
                v = 0.0
                for k in range(width[c2]):
                    v += jp[r, start[c2] + k] * jc[c2, k]
            cov[r, c2] = v
            cov[c2, r] = v


class EKFSLAM:
    """EKF-SLAM of a differential-drive robot observing the bearings of N distinct landmarks (module docstring).

    Args:
        n_landmarks: N, the number of distinct markers (their ids are 0..N-1).
        half_axle: ``b``, distance from the axle middle to each wheel (m).
        wheel_noise: ``k``, the relative std of each wheel's arc increment (dimensionless, >= 0).
        wheel_noise_floor: ``sigma0``, the std floor of each wheel's increment per step (m, >= 0; ``k`` and
            ``sigma0`` must not both be 0).
        camera_offset: the camera centre's horizontal position ``(d_x, d_y)`` in the base frame (m).
        gate_probability: the gate ``g^2`` is the chi-square(1) quantile of this probability (0.99: g = 2.58).
        min_range: the closest distance (m) at which a landmark is expected when first seen: the prior is
            ``rho_0 = sigma_rho = 1 / (3 min_range)`` (``rho_0 + 2 sigma_rho = 1 / min_range``).
        observability_constrained: False (default): the standard EKF, its Jacobians at the latest estimates;
            True: the observability-constrained EKF (OC-EKF, module docstring), whose linearised model keeps the
            three unobservable directions of SLAM unobservable.
        divided_difference: False (default): the bearing update linearised at the estimate; True: the
            second-order divided-difference update (DD2, module docstring), which accounts for the curvature of the
            bearing over the covariance (the linearisation error of the poorly known inverse depths).
        log_inverse_depth: True: each landmark's fourth entry is ``ln rho`` (module docstring); needs
            ``max_range``.
        max_range: the farthest distance (m) at which a landmark can be first seen (the camera's range), for
            ``log_inverse_depth`` and ``depth_hypotheses``; ignored otherwise.
        depth_hypotheses: 0 (default): the single Gaussian prior on rho; K >= 2: the Gaussian sum of K terms over
            ``[min_range, max_range]`` and the delayed use of each landmark until one term is confirmed (module
            docstring); needs ``max_range``, not with ``log_inverse_depth``.
        depth_confidence: the weight at which a term of the Gaussian sum is confirmed (in (0.5, 1)).
        depth_inflation: the confirmed term's std is multiplied by this (>= 1; module docstring).

    Attributes:
        state: (3 + 4N,) internal state (module docstring); covariance: (3 + 4N, 3 + 4N).
        initialised: (N,) bool, which landmarks have a block; confirmed: (N,) bool, with ``depth_hypotheses``,
            which of them have a confirmed depth term (always False without).
        depth_means, depth_stds: (K,) the Gaussian sum's terms (only with ``depth_hypotheses``).
        last_innovation: ``(nu, S, NIS)`` of the last :meth:`update` (accepted or not).
    """

    def __init__(self, n_landmarks: int, half_axle: float, wheel_noise: float = 0.02,
                 wheel_noise_floor: float = 1e-4, camera_offset: tuple[float, float] = (0.0, 0.0),
                 gate_probability: float = 0.99, min_range: float = 0.6,
                 observability_constrained: bool = False, divided_difference: bool = False,
                 log_inverse_depth: bool = False, max_range: float | None = None, depth_hypotheses: int = 0,
                 depth_confidence: float = 0.95, depth_inflation: float = 1.0) -> None:
        if isinstance(n_landmarks, bool) or not isinstance(n_landmarks, (int, np.integer)) or n_landmarks < 1:
            raise ValueError(f"n_landmarks must be a positive integer, got {n_landmarks!r}")
        self.n_landmarks = int(n_landmarks)
        self.half_axle = check_positive("half_axle", half_axle)
        self.wheel_noise = check_nonnegative("wheel_noise", wheel_noise)
        self.wheel_noise_floor = check_nonnegative("wheel_noise_floor", wheel_noise_floor)
        if self.wheel_noise == 0.0 and self.wheel_noise_floor == 0.0:
            raise ValueError("wheel_noise and wheel_noise_floor must not both be 0 (the motion noise Q would be 0)")
        off = as_array("camera_offset", camera_offset, (2,))
        self.camera_offset = (float(off[0]), float(off[1]))
        prob = float(gate_probability)
        if not 0.0 < prob < 1.0:
            raise ValueError(f"gate_probability must be in (0, 1), got {gate_probability!r}")
        self.gate2 = chi2_gate(prob, 1)
        self.min_range = check_positive("min_range", min_range)
        self.rho0 = 1.0 / (3.0 * self.min_range)
        self.sigma_rho = self.rho0
        if not isinstance(observability_constrained, (bool, np.bool_)):
            raise ValueError(f"observability_constrained must be True or False, got {observability_constrained!r}")
        self.observability_constrained = bool(observability_constrained)
        if not isinstance(divided_difference, (bool, np.bool_)):
            raise ValueError(f"divided_difference must be True or False, got {divided_difference!r}")
        self.divided_difference = bool(divided_difference)
        if not isinstance(log_inverse_depth, (bool, np.bool_)):
            raise ValueError(f"log_inverse_depth must be True or False, got {log_inverse_depth!r}")
        self.log_inverse_depth = bool(log_inverse_depth)
        self.max_range = None if max_range is None else check_positive("max_range", max_range)
        if self.log_inverse_depth:
            if self.max_range is None or self.max_range <= self.min_range:
                raise ValueError(f"log_inverse_depth=True needs max_range > min_range ({self.min_range!r}), got "
                                 f"max_range={max_range!r}")
            # the prior of s = ln rho: its two-sigma interval is [ln(1 / max_range), ln(1 / min_range)]
            self.log_rho0 = -0.5 * math.log(self.min_range * self.max_range)
            self.sigma_log_rho = 0.25 * math.log(self.max_range / self.min_range)
        if isinstance(depth_hypotheses, bool) or not isinstance(depth_hypotheses, (int, np.integer)) or (
                depth_hypotheses < 0 or depth_hypotheses == 1):
            raise ValueError(f"depth_hypotheses must be 0 or an integer >= 2, got {depth_hypotheses!r}")
        self.depth_hypotheses = int(depth_hypotheses)
        conf = float(depth_confidence)
        if not 0.5 < conf < 1.0:
            raise ValueError(f"depth_confidence must be in (0.5, 1), got {depth_confidence!r}")
        self.depth_confidence = conf
        if not float(depth_inflation) >= 1.0:
            raise ValueError(f"depth_inflation must be >= 1, got {depth_inflation!r}")
        self.depth_inflation = float(depth_inflation)
        if self.depth_hypotheses:
            if self.log_inverse_depth or self.max_range is None or self.max_range <= self.min_range:
                raise ValueError(f"depth_hypotheses > 0 needs max_range > min_range ({self.min_range!r}) and "
                                 f"log_inverse_depth=False, got max_range={max_range!r}, "
                                 f"log_inverse_depth={log_inverse_depth!r}")
            # the Gaussian sum over the inverse depth: means in geometric progression from 1 / max_range to
            # 1 / min_range, of ratio alpha, each of std rho_k (alpha - 1) / 2 (neighbours two sigma apart)
            alpha = (self.max_range / self.min_range) ** (1.0 / (self.depth_hypotheses - 1))
            self.depth_means = np.geomspace(1.0 / self.max_range, 1.0 / self.min_range, self.depth_hypotheses)
            self.depth_stds = self.depth_means * (alpha - 1.0) / 2.0
        #: log-weights of each landmark's depth hypotheses; ``confirmed``: the landmarks updated as usual (all of
        #: them without hypotheses)
        self._logw = np.zeros((self.n_landmarks, max(self.depth_hypotheses, 1)))
        self.confirmed = np.zeros(self.n_landmarks, dtype=bool)
        # OC-EKF: the position at which the pose's rotation column of the unobservable subspace is taken (the last
        # prediction's), and each landmark's anchor rows of that column (fixed when the landmark is initialised)
        self._lin = np.zeros(2)
        self._nl = np.zeros((n_landmarks, 2))
        n = POSE_DIM + LANDMARK_DIM * self.n_landmarks
        self.dim = n
        self._x = np.zeros(n)
        self._p = np.zeros((n, n))
        self.initialised = np.zeros(self.n_landmarks, dtype=bool)
        self._out = np.zeros(3)
        self.last_innovation = (float("nan"), float("nan"), float("nan"))

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._p.copy()

    @property
    def pose(self) -> np.ndarray:
        """(3,) estimated ``(x, y, theta)``."""
        return self._x[:3].copy()

    @property
    def pose_covariance(self) -> np.ndarray:
        return self._p[:3, :3].copy()

    def motion_covariance(self, u: np.ndarray) -> np.ndarray:
        """``Q`` (2, 2) of the wheel increments ``u = (ds_r, ds_l)`` (m^2)."""
        uu = np.asarray(u, dtype=np.float64)
        return np.diag(self.wheel_noise_floor**2 + (self.wheel_noise * uu) ** 2)

    def reset(self, pose: np.ndarray, pose_covariance: np.ndarray | None = None) -> None:
        """Start at ``pose`` (3,) with covariance (3, 3) (default 0: the map frame is the start pose's) and no
        landmarks."""
        self._x[:] = 0.0
        self._p[:] = 0.0
        self._x[:3] = as_array("pose", pose, (3,))
        if pose_covariance is not None:
            self._p[:3, :3] = as_array("pose_covariance", pose_covariance, (3, 3))
        self._lin[:] = self._x[:2]
        self._nl[:] = 0.0
        self.initialised[:] = False
        self.confirmed[:] = False
        self._logw[:] = 0.0
        self.last_innovation = (float("nan"), float("nan"), float("nan"))

    def predict(self, u: np.ndarray) -> None:
        """Propagate with the odometry ``u = (ds_r, ds_l)`` (m): wheel arc increments over the step."""
        uu = as_array("u", u, (2,))
        self._predict(float(uu[0]), float(uu[1]))

    def _predict(self, ds_r: float, ds_l: float) -> None:
        k, s0 = self.wheel_noise, self.wheel_noise_floor
        _predict(self._x, self._p, self.dim, ds_r, ds_l, self.half_axle, s0 * s0 + (k * ds_r) ** 2,
                 s0 * s0 + (k * ds_l) ** 2, self.observability_constrained, self._lin)

    def update(self, landmark: int, z: float, variance: float) -> str:
        """Process the bearing ``z`` (rad) of marker ``landmark`` with variance ``variance`` (rad^2).

        Returns:
            ``"initialised"`` (first sighting: the landmark's block is added), ``"updated"`` (passed the gate) or
            ``"rejected"`` (failed the gate: a wrong association or an outlier; the filter is unchanged).
        """
        i = int(landmark)
        if not 0 <= i < self.n_landmarks:
            raise ValueError(f"landmark must be in 0..{self.n_landmarks - 1}, got {landmark!r}")
        zz, r = float(z), check_positive("variance", variance)
        if not math.isfinite(zz):
            raise ValueError(f"z must be finite, got {z!r}")
        return self._update(i, zz, r)

    def _update(self, i: int, z: float, r: float) -> str:
        i0 = POSE_DIM + LANDMARK_DIM * i
        dx, dy = self.camera_offset
        if self.depth_hypotheses and self.initialised[i] and not self.confirmed[i]:
            return self._weigh_depths(i, z, r)
        if not self.initialised[i]:
            if self.observability_constrained:
                _initial_rotation_column(self._x, dx, dy, self._lin, self._nl[i])
            _initialise(self._x, self._p, self.dim, i0, z, r, dx, dy, *self._prior())
            self.initialised[i] = True
            self.last_innovation = (0.0, r, 0.0)
            if self.depth_hypotheses:
                self._logw[i] = 0.0
                self._set_depth(i)
            return "initialised"
        ok = _update(self._x, self._p, self.dim, i0, z, r, dx, dy, self.gate2, self._out,
                     self.observability_constrained, self._lin, self._nl[i], self.divided_difference,
                     self.log_inverse_depth)
        self.last_innovation = (float(self._out[0]), float(self._out[1]), float(self._out[2]))
        return "updated" if ok else "rejected"

    def update_many(self, visible: np.ndarray, z: np.ndarray, variances: np.ndarray) -> int:
        """:meth:`update` of every landmark flagged in ``visible`` (N,) bool with its bearing ``z`` (N,) and variance
        (N,), in id order, in one compiled call (the inputs are not checked: the environment's own). Returns the
        number of bearings the gate rejected."""
        dx, dy = self.camera_offset
        if self.depth_hypotheses:
            return sum(self._update(i, float(z[i]), float(variances[i])) == "rejected"
                       for i in np.flatnonzero(visible))
        return int(_update_many(self._x, self._p, self.initialised, visible, z, variances, dx, dy, self.gate2,
                                *self._prior(), self._out, self.observability_constrained, self._lin,
                                self._nl, self.divided_difference, self.log_inverse_depth))

    def _set_depth(self, i: int) -> None:
        """Landmark ``i``'s inverse depth from its hypotheses (uncorrelated with the rest of the state): the
        moments of the Gaussian sum; once one hypothesis holds ``depth_confidence`` of the weight, that hypothesis
        (its mean, its std times ``depth_inflation``), and the landmark is confirmed."""
        k = POSE_DIM + LANDMARK_DIM * i + 3
        w = np.exp(self._logw[i] - self._logw[i].max())
        w /= w.sum()
        best = int(np.argmax(w))
        if w[best] >= self.depth_confidence:
            mean, var = float(self.depth_means[best]), float((self.depth_inflation * self.depth_stds[best]) ** 2)
            self.confirmed[i] = True
        else:
            mean = float(w @ self.depth_means)
            var = float(w @ (self.depth_stds**2 + (self.depth_means - mean) ** 2))
        self._x[k] = mean
        self._p[k, :] = 0.0
        self._p[:, k] = 0.0
        self._p[k, k] = var

    def _weigh_depths(self, i: int, z: float, r: float) -> str:
        """A bearing of a landmark whose depth is not yet confirmed: each hypothesis' weight is multiplied by the
        bearing's likelihood under it, ``N(wrap(z - h_k); 0, H_k P_k H_k^T + r)`` (``h_k``, ``H_k``: the bearing and
        its row at the hypothesis' mean; ``P_k``: the landmark's covariance with the hypothesis' variance on rho);
        the state is not updated (module docstring). Rejected (weights unchanged) when no hypothesis passes the
        gate."""
        i0 = POSE_DIM + LANDMARK_DIM * i
        x, p = self._x, self._p
        th = x[2]
        ct, st = math.cos(th), math.sin(th)
        dx, dy = self.camera_offset
        cx, cy = x[0] + dx * ct - dy * st, x[1] + dx * st + dy * ct
        ex, ey = x[i0] - cx, x[i0 + 1] - cy
        cp, sp = math.cos(x[i0 + 2]), math.sin(x[i0 + 2])
        rho = self.depth_means
        ddx, ddy = rho * ex + cp, rho * ey + sp
        q = ddx * ddx + ddy * ddy
        gx, gy = -ddy / q, ddx / q
        h = np.stack([-rho * gx, -rho * gy, -rho * (gx * (-dx * st - dy * ct) + gy * (dx * ct - dy * st)) - 1.0,
                      rho * gx, rho * gy, gx * (-sp) + gy * cp], axis=1)
        idx = np.array([0, 1, 2, i0, i0 + 1, i0 + 2])
        s = np.einsum("ka,ab,kb->k", h, p[np.ix_(idx, idx)], h) + r + (gx * ex + gy * ey) ** 2 * self.depth_stds**2
        nu = np.asarray(wrap_angle(z - (np.arctan2(ddy, ddx) - th)))
        nis = nu * nu / s
        best = int(np.argmin(nis))
        self.last_innovation = (float(nu[best]), float(s[best]), float(nis[best]))
        if nis[best] > self.gate2:
            return "rejected"
        self._logw[i] += -0.5 * (nis + np.log(s))
        self._set_depth(i)
        return "updated"

    def _prior(self) -> tuple[float, float]:
        """The mean and variance of a new landmark's fourth entry (rho, or ln rho with ``log_inverse_depth``)."""
        if self.log_inverse_depth:
            return self.log_rho0, self.sigma_log_rho**2
        return self.rho0, self.sigma_rho**2

    def predicted_bearing(self, landmark: int) -> tuple[float, np.ndarray]:
        """The predicted bearing of an initialised landmark and the row H (3 + 4N,) of its measurement Jacobian."""
        i0 = POSE_DIM + LANDMARK_DIM * int(landmark)
        hp, hl = np.empty(3), np.empty(4)
        beta = _bearing(self._x, i0, self.camera_offset[0], self.camera_offset[1], hp, hl, self.log_inverse_depth)
        h = np.zeros(self.dim)
        h[:3] = hp
        h[i0:i0 + 4] = hl
        return beta, h

    def unobservable_directions(self) -> np.ndarray:
        """``N`` (3 + 4N, 3): the unobservable directions (world x, world y, rotation about the world origin) of the
        linearised model (module docstring). OC-EKF: the rotation column at the last prediction's position and at
        each landmark's initialisation (the directions its Jacobians keep unobservable); standard EKF: at the
        current estimate (pose and anchors). Rows of landmarks not yet seen are 0."""
        n = np.zeros((self.dim, 3))
        oc = self.observability_constrained
        lx, ly = (self._lin if oc else self._x[:2])
        n[0, 0] = n[1, 1] = n[2, 2] = 1.0
        n[0, 2], n[1, 2] = -ly, lx
        for i in np.flatnonzero(self.initialised):
            i0 = POSE_DIM + LANDMARK_DIM * i
            n[i0, 0] = n[i0 + 1, 1] = n[i0 + 2, 2] = 1.0
            n[i0, 2], n[i0 + 1, 2] = self._nl[i] if oc else (-self._x[i0 + 1], self._x[i0])
        return n

    def landmark_points(self) -> np.ndarray:
        """(N, 2) Euclidean landmark estimates (NaN for landmarks not yet seen)."""
        return self.euclidean()[0][3:].reshape(-1, 2)

    def euclidean(self, unseen_std: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The Euclidean state ``(x, y, theta, m_1x, m_1y, ..., m_Nx, m_Ny)`` (3 + 2N,) and its covariance, ``J P J^T``
        with ``J`` the Jacobian of :func:`landmark_point` per landmark. Landmarks not yet seen are NaN (their rows
        and columns of the covariance too), or, with ``unseen_std`` (m), at 0 with variance ``unseen_std^2`` on the
        diagonal, uncorrelated with the rest."""
        m = POSE_DIM + 2 * self.n_landmarks
        est, cov = np.empty(m), np.empty((m, m))
        _euclidean(self._x, self._p, self.initialised, est, cov,
                   np.nan if unseen_std is None else float(unseen_std) ** 2, self.log_inverse_depth)
        return est, cov
