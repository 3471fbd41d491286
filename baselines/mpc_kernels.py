"""Compiled predicted dynamics and horizon costs of the ``active-mpc`` planner (numba, ``cache=True``).

The planner predicts, for a candidate sequence of H unit directions ``d_t`` of the linear velocity
(``v_t = speed d_t``), the motion of the measured features and of the estimated structure under the models of
:mod:`vsenvs.estimators.sfm_models` (docs/maths.md#active-sfm), with the centring rotation of
:func:`baselines.laws.centring_rotation` applied at every step as the policy applies it, and accumulates the
information of the observer over the horizon (docs/maths.md#receding-horizon):

    G = sum_{t < H} Omega(s_t, v_t) Omega(s_t, v_t)^T dt        (p, p)

For the models planned here G is diagonal (points: Omega is block diagonal with one row ``r_k = (x_k vz - vx,
y_k vz - vy)`` per point; sphere and cylinder: p = 1), so its eigenvalues are its diagonal ``g_k``.

Predicted state (camera frame), integrated with classical RK4 over each control period dt with the twist held
constant (as the environment holds it):

==========  =====================================  ==============================================
kind        state                                  dynamics
==========  =====================================  ==============================================
points      (x_k, y_k) (N, 2), chi_k = 1/Z_k (N,)  ``s_dot = L(x, y, 1/chi) u``,
                                                   ``chi_dot = vz chi^2 + (y wx - x wy) chi``
sphere      s = p0/R (3,), chi = 1/R               ``s_dot = -v chi + s x w``, ``chi_dot = 0``
cylinder    s = p0_perp/R (3,), axis a (3,)        ``s_dot = -(I - a a^T) v chi + s x w``,
                                                   ``a_dot = a x w``, ``chi_dot = 0``
all         centring point C (3,), m               ``C_dot = -v + C x w`` (a static point)
==========  =====================================  ==============================================

The packed state is ``(x_1, y_1, chi_1, ..., x_N, y_N, chi_N, C)`` for points and ``(s, chi, a, C)`` (10,) for the
sphere (a = 0) and the cylinder.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["KIND_POINTS", "KIND_SPHERE", "KIND_CYLINDER", "OBJECTIVE_MIN_EIG", "OBJECTIVE_LOG_DET",
           "point_rates", "radius_rates", "centring_omega", "predict_step", "rollout", "plan_costs", "cem_search"]

KIND_POINTS, KIND_SPHERE, KIND_CYLINDER = 0, 1, 2
OBJECTIVE_MIN_EIG, OBJECTIVE_LOG_DET = 0, 1
#: g_k / (speed^2 H dt) below this counts as this in the log-determinant (a direction without information).
_LOG_FLOOR = 1e-12


@njit(cache=True)
def point_rates(x: float, y: float, chi: float, u: np.ndarray) -> tuple[float, float, float]:
    """``(x_dot, y_dot, chi_dot)`` of a static point at normalized (x, y), inverse depth chi (1/m), under the twist
    u (6,) (m/s, rad/s, camera frame): ``f_s + Omega^T chi`` and ``f_chi`` of the points model."""
    vx, vy, vz, wx, wy, wz = u[0], u[1], u[2], u[3], u[4], u[5]
    xd = (x * vz - vx) * chi + x * y * wx - (1.0 + x * x) * wy + y * wz
    yd = (y * vz - vy) * chi + (1.0 + y * y) * wx - x * y * wy - x * wz
    chid = vz * chi * chi + (y * wx - x * wy) * chi
    return xd, yd, chid


@njit(cache=True)
def radius_rates(s: np.ndarray, chi: float, a: np.ndarray, cylinder: bool, u: np.ndarray,
                 out: np.ndarray) -> None:
    """Rates of the sphere / cylinder feature into ``out`` (6,): ``(s_dot (3,), a_dot (3,))`` for s (3,) = p0/R,
    chi = 1/R (1/m), the axis a (3,) (unit; ignored for the sphere, whose a_dot is 0) and the twist u (6,)."""
    vx, vy, vz, wx, wy, wz = u[0], u[1], u[2], u[3], u[4], u[5]
    px, py, pz = vx, vy, vz
    if cylinder:
        av = a[0] * vx + a[1] * vy + a[2] * vz
        px, py, pz = vx - a[0] * av, vy - a[1] * av, vz - a[2] * av
        out[3] = a[1] * wz - a[2] * wy
        out[4] = a[2] * wx - a[0] * wz
        out[5] = a[0] * wy - a[1] * wx
    else:
        out[3] = out[4] = out[5] = 0.0
    out[0] = -px * chi + s[1] * wz - s[2] * wy
    out[1] = -py * chi + s[2] * wx - s[0] * wz
    out[2] = -pz * chi + s[0] * wy - s[1] * wx


@njit(cache=True)
def centring_omega(C: np.ndarray, v: np.ndarray, gain: float, w: np.ndarray) -> bool:
    """The centring rotation ``w = L_w^+ (-gain (x, y) - L_v v)`` of the point C (3,) (camera frame, m) at
    ``(x, y) = (Cx/Cz, Cy/Cz)``, depth Cz, for the linear velocity v (3,), written into w (3,); L_w (2, 3) has rank
    2, so ``L_w^+ = L_w^T (L_w L_w^T)^-1`` (:func:`baselines.laws.centring_rotation`). False (w = 0) when C is
    not in front of the camera."""
    if not C[2] > 1e-9:
        w[0] = w[1] = w[2] = 0.0
        return False
    x, y, iz = C[0] / C[2], C[1] / C[2], 1.0 / C[2]
    # b = -gain e - L_v v, L_v = [[-1/Z, 0, x/Z], [0, -1/Z, y/Z]]
    b0 = -gain * x - (-iz * v[0] + x * iz * v[2])
    b1 = -gain * y - (-iz * v[1] + y * iz * v[2])
    l00, l01, l02 = x * y, -(1.0 + x * x), y
    l10, l11, l12 = 1.0 + y * y, -x * y, -x
    m00 = l00 * l00 + l01 * l01 + l02 * l02
    m01 = l00 * l10 + l01 * l11 + l02 * l12
    m11 = l10 * l10 + l11 * l11 + l12 * l12
    det = m00 * m11 - m01 * m01
    c0 = (m11 * b0 - m01 * b1) / det
    c1 = (-m01 * b0 + m00 * b1) / det
    w[0] = l00 * c0 + l10 * c1
    w[1] = l01 * c0 + l11 * c1
    w[2] = l02 * c0 + l12 * c1
    return True


@njit(cache=True)
def _rates(kind: int, y: np.ndarray, n: int, u: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> None:
    """Rates of the packed state y: points ``(x_k, y_k, chi_k) * N, C``; sphere / cylinder ``s, chi, a, C``."""
    if kind == KIND_POINTS:
        for k in range(n):
            out[3 * k], out[3 * k + 1], out[3 * k + 2] = point_rates(y[3 * k], y[3 * k + 1], y[3 * k + 2], u)
        c = 3 * n
    else:
        radius_rates(y[0:3], y[3], y[4:7], kind == KIND_CYLINDER, u, tmp)
        out[0], out[1], out[2] = tmp[0], tmp[1], tmp[2]
        out[3] = 0.0
        out[4], out[5], out[6] = tmp[3], tmp[4], tmp[5]
        c = 7
    cx, cy, cz = y[c], y[c + 1], y[c + 2]
    out[c] = -u[0] + cy * u[5] - cz * u[4]
    out[c + 1] = -u[1] + cz * u[3] - cx * u[5]
    out[c + 2] = -u[2] + cx * u[4] - cy * u[3]


@njit(cache=True)
def predict_step(kind: int, y: np.ndarray, n: int, u: np.ndarray, dt: float, work: np.ndarray) -> None:
    """Advance the packed state y in place by dt seconds under the constant twist u (6,) (classical RK4).
    ``work`` is scratch space of shape (6 len(y),)."""
    m = y.shape[0]
    k1, k2, k3, k4, ya, tmp = work[0:m], work[m:2 * m], work[2 * m:3 * m], work[3 * m:4 * m], work[4 * m:5 * m], \
        work[5 * m:6 * m]
    _rates(kind, y, n, u, k1, tmp)
    for i in range(m):
        ya[i] = y[i] + 0.5 * dt * k1[i]
    _rates(kind, ya, n, u, k2, tmp)
    for i in range(m):
        ya[i] = y[i] + 0.5 * dt * k2[i]
    _rates(kind, ya, n, u, k3, tmp)
    for i in range(m):
        ya[i] = y[i] + dt * k3[i]
    _rates(kind, ya, n, u, k4, tmp)
    for i in range(m):
        y[i] += (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def _information(kind: int, y: np.ndarray, n: int, v: np.ndarray, g: np.ndarray, dt: float) -> None:
    """Add ``diag(Omega Omega^T) dt`` at the state y and the linear velocity v (3,) to g (p,)."""
    if kind == KIND_POINTS:
        for k in range(n):
            r0 = y[3 * k] * v[2] - v[0]
            r1 = y[3 * k + 1] * v[2] - v[1]
            g[k] += (r0 * r0 + r1 * r1) * dt
    elif kind == KIND_SPHERE:
        g[0] += (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) * dt
    else:
        av = y[4] * v[0] + y[5] * v[1] + y[6] * v[2]
        g[0] += (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] - av * av) * dt


@njit(cache=True)
def _violation(kind: int, y: np.ndarray, n: int, bounds: np.ndarray, min_distance: float) -> bool:
    """Whether the predicted target leaves the view: a point (or the centring point) outside ``bounds = (xmin,
    xmax, ymin, ymax)`` (normalized) or behind the camera; a sphere / cylinder nearer than ``min_distance`` radii
    (``|s| = d / R``: its image would overflow the view)."""
    if kind == KIND_POINTS:
        for k in range(n):
            x, yy, chi = y[3 * k], y[3 * k + 1], y[3 * k + 2]
            if not (chi > 0.0 and bounds[0] <= x <= bounds[1] and bounds[2] <= yy <= bounds[3]):
                return True
        c = 3 * n
    else:
        if y[0] * y[0] + y[1] * y[1] + y[2] * y[2] < min_distance * min_distance:
            return True
        c = 7
    if not y[c + 2] > 1e-9:
        return True
    x, yy = y[c] / y[c + 2], y[c + 1] / y[c + 2]
    return not (bounds[0] <= x <= bounds[1] and bounds[2] <= yy <= bounds[3])


@njit(cache=True)
def rollout(kind: int, y0: np.ndarray, n: int, directions: np.ndarray, speed: float, dt: float, gain: float,
            bounds: np.ndarray, min_distance: float, states: np.ndarray, g: np.ndarray) -> int:
    """Predict one plan: from the packed state y0 apply ``v_t = speed d_t`` (directions (H, 3), normalised here)
    with the centring rotation of the predicted centring point for dt seconds each.

    Args:
        kind: :data:`KIND_POINTS`, :data:`KIND_SPHERE` or :data:`KIND_CYLINDER`.
        y0: packed state (module docstring; points: 3N + 3, sphere / cylinder: 10).
        n: number of points (1 for the sphere and the cylinder).
        directions: (H, 3) directions of the linear velocity (any length; a zero row counts as no motion).
        speed: |v| in m/s; dt: control period in s; gain: centring gain in 1/s (0: no rotation).
        bounds: (4,) normalized view bounds (xmin, xmax, ymin, ymax); min_distance: in radii (sphere / cylinder).
        states: (H + 1, len(y0)) output: the predicted states, row 0 = y0.
        g: (p,) output: the diagonal of the information G (the units of |Omega|^2 times s).

    Returns:
        the number of steps whose end state leaves the view (:func:`_violation`).
    """
    m = y0.shape[0]
    return _rollout_into(kind, y0, n, directions, speed, dt, gain, bounds, min_distance, states, g,
                         np.empty(6 * m), np.empty(m), np.zeros(6), np.zeros(3), np.zeros(3))


@njit(cache=True)
def _rollout_into(kind: int, y0: np.ndarray, n: int, directions: np.ndarray, speed: float, dt: float, gain: float,
                  bounds: np.ndarray, min_distance: float, states: np.ndarray, g: np.ndarray, work: np.ndarray,
                  y: np.ndarray, u: np.ndarray, v: np.ndarray, w: np.ndarray) -> int:
    """:func:`rollout` with its scratch arrays given: work (6 m,), y (m,), u (6,), v (3,), w (3,)."""
    H, m = directions.shape[0], y0.shape[0]
    # element loops, not slice assignments (see vsenvs.sim.resolved_rate.kinematic_step_into: compile time)
    for i in range(m):
        y[i] = y0[i]
        states[0, i] = y0[i]
    for k in range(g.shape[0]):
        g[k] = 0.0
    c = 3 * n if kind == KIND_POINTS else 7
    bad = 0
    for t in range(H):
        d0, d1, d2 = directions[t, 0], directions[t, 1], directions[t, 2]
        nd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        scale = speed / nd if nd > 0.0 else 0.0
        v[0], v[1], v[2] = d0 * scale, d1 * scale, d2 * scale
        if gain > 0.0:  # as the policy's rotation: a gain of 0 disables it
            centring_omega(y[c:c + 3], v, gain, w)
        else:
            w[0] = w[1] = w[2] = 0.0
        u[0], u[1], u[2], u[3], u[4], u[5] = v[0], v[1], v[2], w[0], w[1], w[2]
        _information(kind, y, n, v, g, dt)
        predict_step(kind, y, n, u, dt, work)
        if _violation(kind, y, n, bounds, min_distance):
            bad += 1
        for i in range(m):
            states[t + 1, i] = y[i]
    return bad


@njit(cache=True)
def plan_costs(kind: int, y0: np.ndarray, n: int, plans: np.ndarray, previous: np.ndarray, speed: float, dt: float,
               gain: float, bounds: np.ndarray, min_distance: float, objective: int, view_weight: float,
               smoothness: float) -> tuple[np.ndarray, np.ndarray]:
    """Costs of K plans (K, H, 3) from the packed state y0: ``-J + view_weight b / H + smoothness S / H``.

    ``J`` is the objective on the normalised information ``g_k / (speed^2 H dt)`` (1 for a centred point moved
    across its ray for the whole horizon): its smallest value (:data:`OBJECTIVE_MIN_EIG`) or the mean of its
    logarithms (:data:`OBJECTIVE_LOG_DET`, ``log det G / p`` shifted); ``b`` the steps that leave the view;
    ``S = sum_t |d_t - d_{t-1}|^2`` of the unit directions, ``d_{-1} = previous`` (3,) (the direction applied last).

    Returns:
        ``(costs (K,), objective J (K,))``.
    """
    K, H = plans.shape[0], plans.shape[1]
    p = n if kind == KIND_POINTS else 1
    states = np.empty((H + 1, y0.shape[0]))
    g = np.empty(p)
    costs = np.empty(K)
    values = np.empty(K)
    norm = 1.0 / (speed * speed * H * dt)
    m = y0.shape[0]
    work, y, u, v, w = np.empty(6 * m), np.empty(m), np.zeros(6), np.zeros(3), np.zeros(3)
    for i in range(K):
        bad = _rollout_into(kind, y0, n, plans[i], speed, dt, gain, bounds, min_distance, states, g, work, y, u, v, w)
        if objective == OBJECTIVE_MIN_EIG:
            J = np.inf
            for k in range(p):
                J = min(J, g[k] * norm)
        else:
            J = 0.0
            for k in range(p):
                J += math.log(max(g[k] * norm, _LOG_FLOOR))
            J /= p
        smooth = 0.0
        q0, q1, q2 = previous[0], previous[1], previous[2]
        for t in range(H):
            d0, d1, d2 = plans[i, t, 0], plans[i, t, 1], plans[i, t, 2]
            nd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if nd > 0.0:
                d0, d1, d2 = d0 / nd, d1 / nd, d2 / nd
            smooth += (d0 - q0) ** 2 + (d1 - q1) ** 2 + (d2 - q2) ** 2
            q0, q1, q2 = d0, d1, d2
        values[i] = J
        costs[i] = -J + (view_weight * bad + smoothness * smooth) / H
    return costs, values


@njit(cache=True)
def _unit_into(a: np.ndarray, out: np.ndarray, fallback: np.ndarray) -> None:
    """Rows of a (R, 3) scaled to unit length into out; a zero row takes fallback's row."""
    for r in range(a.shape[0]):
        nr = math.sqrt(a[r, 0] ** 2 + a[r, 1] ** 2 + a[r, 2] ** 2)
        for j in range(3):
            out[r, j] = a[r, j] / nr if nr > 0.0 else fallback[r, j]


@njit(cache=True)
def cem_search(kind: int, y0: np.ndarray, n: int, mean0: np.ndarray, noise: np.ndarray, block_of_step: np.ndarray,
               sample_std: float, min_std: float, elites: int, previous: np.ndarray, speed: float, dt: float,
               gain: float, bounds: np.ndarray, min_distance: float, objective: int, view_weight: float,
               smoothness: float) -> tuple[np.ndarray, float, float]:
    """The cross-entropy search of one step (Rubinstein 1999) over plans of B blocks of directions.

    Args:
        mean0: (B, 3) initial mean (unit rows).
        noise: (I, K, B, 3) standard normal draws: I iterations of K candidates (candidate 0 is the mean itself).
        block_of_step: (H,) the block of each step of the horizon.
        sample_std: initial standard deviation; min_std: its floor; elites: candidates the distribution is
            refitted to (mean of their unit rows, renormalised, and their standard deviation).
        the rest: as :func:`plan_costs`.

    Returns:
        ``(best (B, 3) unit rows, its objective J, its cost)``: the lowest-cost candidate over all iterations.
    """
    I, K, B = noise.shape[0], noise.shape[1], noise.shape[2]
    H = block_of_step.shape[0]
    mean = mean0.copy()
    std = np.full((B, 3), sample_std)
    candidates = np.empty((K, B, 3))
    plans = np.empty((K, H, 3))
    best = mean0.copy()
    best_cost, best_value = np.inf, np.nan
    unit = np.empty((B, 3))
    for it in range(I):
        for k in range(K):
            for b in range(B):
                for j in range(3):
                    candidates[k, b, j] = mean[b, j] if k == 0 else mean[b, j] + std[b, j] * noise[it, k, b, j]
            for t in range(H):
                for j in range(3):
                    plans[k, t, j] = candidates[k, block_of_step[t], j]
        costs, values = plan_costs(kind, y0, n, plans, previous, speed, dt, gain, bounds, min_distance, objective,
                                   view_weight, smoothness)
        order = np.argsort(costs, kind="mergesort")
        if costs[order[0]] < best_cost:
            best_cost, best_value = costs[order[0]], values[order[0]]
            _unit_into(candidates[order[0]], best, mean)
        acc = np.zeros((B, 3))
        acc2 = np.zeros((B, 3))
        for e in range(elites):
            _unit_into(candidates[order[e]], unit, mean)
            for b in range(B):
                for j in range(3):
                    acc[b, j] += unit[b, j]
                    acc2[b, j] += unit[b, j] * unit[b, j]
        for b in range(B):
            for j in range(3):
                m = acc[b, j] / elites
                std[b, j] = max(math.sqrt(max(acc2[b, j] / elites - m * m, 0.0)), min_std)
                acc[b, j] = m
        _unit_into(acc, mean, mean)
    return best, best_value, best_cost
