"""The compiled kernels of the visual-inertial observer against plain numpy references: the constant-jerk excitation
filter, the k3 schedule, a run of IMU samples with a camera frame at the last, and the per-step rotation errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_sims import EXCITING, simulate_rig

from vsenvs.estimators import ExcitationFilter, VisualInertialEstimate, VisualInertialObserver, k3_gain
from vsenvs.estimators.vi_kernels import k3_schedule, rotation_error_deg, theta_u_deg
from vsenvs.geometry import exp_so3, rotation_about, theta_u
from vsenvs.geometry import rotation_error_deg as rotation_error_deg_ref


# ----------------------------------------------------------------------------- numpy references
class NumpyExcitation:
    """The constant-jerk Kalman filter of :class:`ExcitationFilter`, written with numpy products."""

    def __init__(self, q: float, gyro_std: float, P0: np.ndarray) -> None:
        self.q, self.r, self.P, self.X, self.delta = q, gyro_std**2, P0.copy(), None, 0.0

    def update(self, z: np.ndarray, dt: float) -> float:
        if self.X is None:
            self.X = np.zeros((3, 3))
            self.X[0] = z
            return self.delta
        d2, d3, d4, d5 = dt * dt, dt**3, dt**4, dt**5
        F = np.array([[1.0, dt, 0.5 * d2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        Q = self.q * np.array([[d5 / 20.0, d4 / 8.0, d3 / 6.0], [d4 / 8.0, d3 / 3.0, d2 / 2.0],
                               [d3 / 6.0, d2 / 2.0, dt]])
        X = F @ self.X
        P = F @ self.P @ F.T + Q
        K = P[:, 0] / (P[0, 0] + self.r)
        X = X + np.outer(K, z - X[0])
        P = P - np.outer(K, P[0])
        self.X, self.P = X, 0.5 * (P + P.T)
        self.delta = float(np.linalg.norm(np.cross(X[1], X[2])))
        return self.delta


def _exp(w: np.ndarray) -> np.ndarray:
    theta2 = float(w @ w)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta2 < 1e-12:
        return np.eye(3) + W + 0.5 * W @ W
    theta = math.sqrt(theta2)
    return np.eye(3) + (math.sin(theta) / theta) * W + ((1.0 - math.cos(theta)) / theta2) * W @ W


def _reorthonormalise(R: np.ndarray) -> np.ndarray:
    return 1.5 * R - 0.5 * R @ (R.T @ R)


class NumpyObserver:
    """One IMU sample of :class:`VisualInertialObserver` at a time, the formulas of its docstring in numpy."""

    def __init__(self, obs: VisualInertialObserver, start: VisualInertialEstimate) -> None:
        self.o = obs
        self.RB, self.bw, self.RBC = start.wRb.copy(), start.gyro_bias.copy(), start.bRc.copy()
        self.p, self.v, self.ba = start.position.copy(), start.velocity.copy(), start.accel_bias.copy()
        self.RC_meas = self.pC_meas = None
        exc = obs.excitation
        self.excitation = NumpyExcitation(exc.q, exc.gyro_std, exc._P0)
        self.k3_current = 0.0

    def update(self, wMc: np.ndarray | None, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        o = self.o
        delta = self.excitation.update(gyro, dt)
        k3 = k3_gain(delta, o.k3, o.k3_slope, o.k3_threshold) if o.variable_k3 else o.k3
        self.k3_current = k3
        RB, RBC, p, v, bw, ba, bpc = self.RB, self.RBC, self.p, self.v, self.bw, self.ba, o.camera_position
        w = gyro - bw
        E_half = _exp(0.5 * dt * w)
        E = E_half @ E_half
        a_w = (RB @ E_half) @ (accel - ba) + o.gravity
        cam_before = p + RB @ bpc
        p = p + v * dt + (0.5 * dt * dt) * a_w
        v = v + a_w * dt
        RB = _reorthonormalise(RB @ E)
        if self.RC_meas is not None:
            self.RC_meas = _reorthonormalise(self.RC_meas @ (RBC.T @ E @ RBC))
            self.pC_meas = self.pC_meas + (p + RB @ bpc - cam_before)
        if wMc is not None:
            self.RC_meas, self.pC_meas = wMc[:3, :3].copy(), wMc[:3, 3].copy()
        if self.RC_meas is not None:
            RC_err = self.RC_meas @ (RB @ RBC).T
            Pa = 0.5 * (RC_err - RC_err.T)
            RBt_c = RB.T @ np.array([Pa[2, 1], Pa[0, 2], Pa[1, 0]])
            alpha_C = k3 * (RBC.T @ (RB.T @ Pa @ RB) @ w)
            alpha_R = o.k1 * RBt_c - RBC @ alpha_C
            p_err = self.pC_meas - RB @ bpc - p
            pb_err = RB.T @ p_err
            alpha_a = -o.k6 * (pb_err + np.cross(w, pb_err) / o.k4)
            RB = RB @ _exp(alpha_R * dt)
            RBC = _reorthonormalise(RBC @ _exp(alpha_C * dt))
            bw = bw + (-o.k2 * RBt_c) * dt
            p = p + (o.k4 * dt) * p_err
            v = v + (o.k5 * dt) * p_err
            ba = ba + alpha_a * dt
        self.RB, self.RBC, self.p, self.v, self.bw, self.ba = RB, RBC, p, v, bw, ba


# ----------------------------------------------------------------------------- tests
def test_excitation_kernel_matches_the_numpy_filter() -> None:
    rng = np.random.default_rng(0)
    dt = 0.005
    filt = ExcitationFilter(gyro_std=0.003)
    ref = NumpyExcitation(filt.q, filt.gyro_std, filt._P0)
    assert filt.delta == 0.0
    np.testing.assert_array_equal(filt.estimate, np.zeros((3, 3)))
    worst = 0.0
    for k in range(1500):
        z = EXCITING.omega((k + 1) * dt) + rng.normal(0.0, 0.003, 3)
        delta = filt.update(z, dt)
        delta_ref = ref.update(z, dt)
        assert delta == filt.delta
        assert delta == pytest.approx(delta_ref, rel=1e-9, abs=1e-9)
        for row in range(3):  # rows of very different scales: w, w_dot, w_ddot
            scale = max(1.0, float(np.max(np.abs(ref.X[row]))))
            worst = max(worst, float(np.max(np.abs(filt.estimate[row] - ref.X[row]))) / scale)
        np.testing.assert_allclose(filt._P, ref.P, rtol=1e-9, atol=1e-12 * float(np.max(np.abs(ref.P))))
    print(f"excitation kernel vs numpy: max relative state difference {worst:.1e}")
    assert worst < 1e-9
    assert filt.delta > 1.0  # the motion excites: the comparison is not between zeros
    filt.reset()
    assert filt.delta == 0.0
    np.testing.assert_array_equal(filt.estimate, np.zeros((3, 3)))


def test_excitation_reset_with_a_state_starts_from_it() -> None:
    X = np.array([[0.1, -0.2, 0.3], [1.0, 2.0, -1.0], [3.0, -1.0, 2.0]])
    filt = ExcitationFilter()
    assert filt.reset(X) == pytest.approx(float(np.linalg.norm(np.cross(X[1], X[2]))), rel=1e-14)
    filt.update(np.array([0.1, -0.2, 0.3]), 0.005)  # a Kalman step, not the first-sample initialisation
    assert np.all(filt.acceleration != 0.0)


def test_k3_schedule_is_k3_gain() -> None:
    for delta in (-1e6, -10.0, 0.0, 3.0, 9.9, 10.0, 10.1, 25.0, 1e6, 430.0, -410.0):
        for bar, slope, threshold in ((1.0, 5.0 / 3.0, 10.0), (2.5, 0.7, 4.0)):
            assert k3_schedule(delta, bar, slope, threshold) == pytest.approx(
                k3_gain(delta, bar, slope, threshold), rel=1e-15, abs=1e-300)
    assert k3_schedule(-1e6, 1.0, 5.0 / 3.0, 10.0) == 0.0  # the cut-off above exp(700)


@pytest.mark.parametrize("variable_k3", [True, False])
def test_a_run_of_samples_matches_the_numpy_observer(variable_k3: bool) -> None:
    """10 IMU samples per call (the camera frame at the last one, as in the env) against the numpy formulas."""
    rng = np.random.default_rng(1)
    rig = simulate_rig(EXCITING, duration=6.0, rng=rng, gyro_std=0.003, accel_std=0.03)
    start = VisualInertialEstimate(rig.wRb0 @ exp_so3(np.radians([8.0, -3.0, 2.0])), np.zeros(3),
                                   exp_so3(np.radians([0.0, 3.0, 4.0])) @ rig.bRc, rig.position0 + 0.05, np.zeros(3),
                                   np.zeros(3))
    obs = VisualInertialObserver(camera_position=rig.bpc, variable_k3=variable_k3)
    obs.reset(start)
    ref = NumpyObserver(obs, start)
    readings = np.column_stack([rig.gyro, rig.accel])
    worst = 0.0
    for k0 in range(0, len(rig.t), 10):
        frame = rig.camera[k0 + 9]
        assert frame is not None
        obs._update_samples(np.ascontiguousarray(readings[k0:k0 + 10]), rig.dt, frame)
        for k in range(k0, k0 + 10):
            ref.update(frame if k == k0 + 9 else None, rig.gyro[k], rig.accel[k], rig.dt)
        est = obs.estimate
        for a, b in ((est.wRb, ref.RB), (est.bRc, ref.RBC), (est.gyro_bias, ref.bw), (est.position, ref.p),
                     (est.velocity, ref.v), (est.accel_bias, ref.ba)):
            worst = max(worst, float(np.max(np.abs(a - b))))
        assert obs.k3_current == pytest.approx(ref.k3_current, rel=1e-8, abs=1e-12)
        assert obs.delta == pytest.approx(ref.excitation.delta, rel=1e-9, abs=1e-9)
    print(f"observer kernel vs numpy over {len(rig.t)} samples: max state difference {worst:.1e}")
    assert worst < 1e-10
    assert np.max(np.abs(est.bRc - start.bRc)) > 1e-3 or not variable_k3  # the calibration did move


def test_a_run_of_samples_is_the_same_as_sample_by_sample_updates() -> None:
    rig = simulate_rig(EXCITING, duration=1.0)
    start = VisualInertialEstimate(rig.wRb0, np.zeros(3), rig.bRc, rig.position0, np.zeros(3), np.zeros(3))
    a, b = VisualInertialObserver(camera_position=rig.bpc), VisualInertialObserver(camera_position=rig.bpc)
    a.reset(start)
    b.reset(start)
    readings = np.column_stack([rig.gyro, rig.accel])
    for k0 in range(0, len(rig.t), 10):
        a._update_samples(np.ascontiguousarray(readings[k0:k0 + 10]), rig.dt, rig.camera[k0 + 9])
        for k in range(k0, k0 + 10):
            b.update(rig.camera[k], (rig.gyro[k], rig.accel[k]), rig.dt)
    for name in ("wRb", "gyro_bias", "bRc", "position", "velocity", "accel_bias"):
        np.testing.assert_array_equal(getattr(a.estimate, name), getattr(b.estimate, name), err_msg=name)
    assert (a.delta, a.k3_current) == (b.delta, b.k3_current)


def _rotations() -> list[np.ndarray]:
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(12, 3))
    angles = [0.0, 1e-9, 1e-7, 2e-6, 0.01, 0.5, 2.0, 2.9, np.pi - 1e-3, np.pi - 1e-7, np.pi]
    out = [exp_so3(a / np.linalg.norm(a) * t) for a in axes for t in angles]
    return out + [np.eye(3), rotation_about("x", np.pi), rotation_about("z", -np.pi / 2)]


def test_theta_u_kernel_matches_geometry() -> None:
    out = np.empty(3)
    for R in _rotations():
        theta_u_deg(R, out)
        np.testing.assert_allclose(out, np.degrees(theta_u(R)), rtol=1e-12, atol=1e-11)
    theta_u_deg(exp_so3(np.array([0.1, -0.2, 0.3])), out)
    np.testing.assert_allclose(out, np.degrees([0.1, -0.2, 0.3]), rtol=1e-12)


def test_rotation_error_kernel_matches_geometry() -> None:
    rots = _rotations()
    for R1, R2 in zip(rots, rots[5:] + rots[:5]):
        assert rotation_error_deg(R1, R2) == pytest.approx(rotation_error_deg_ref(R1, R2), rel=1e-12, abs=1e-11)
        assert rotation_error_deg(R1, R1) == pytest.approx(0.0, abs=1e-9)
    assert rotation_error_deg(np.eye(3), rotation_about("y", 0.3)) == pytest.approx(np.degrees(0.3), rel=1e-13)
