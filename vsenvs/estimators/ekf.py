"""Extended Kalman filter for the depth of image points: the classical alternative to the active-SfM observer.

Each of the N points has its own state ``X_k = (x_k, y_k, chi_k)`` (normalized image coordinates and inverse
depth 1/Z in 1/m) and its own 3 x 3 covariance; the filters are independent and vectorised over the points.

Model (docs/maths.md#ekf-depth), camera twist ``u = (v, w)`` in the camera frame:

    x_dot   = x y wx - (1 + x^2) wy + y wz + (x vz - vx) chi
    y_dot   = (1 + y^2) wx - x y wy - x wz + (y vz - vy) chi
    chi_dot = vz chi^2 + (y wx - x wy) chi

Prediction over ``dt`` uses ``ceil(dt / max_step)`` explicit Euler sub-steps ``X <- X + h F(X, u)``, with the
covariance propagated by ``P <- Phi P Phi^T + Q h``, ``Phi = I + h dF/dX`` (the Jacobian rows of
docs/maths.md#ekf-depth), and ``Q = diag(q_s, q_s, q_chi)`` the power spectral density of the process noise: ``q_s`` in
1/s (normalized units^2 per second) for the image coordinates, ``q_chi`` in 1/(m^2 s) for the inverse depth. The update
uses the measurement ``z_k = (x_k, y_k) + n``, ``n ~ N(0, measurement_std^2 I)`` (normalized units: pixel std / focal
length), with the Joseph form. The normalised innovation squared ``nu^T S^-1 nu`` of each point is kept in
:attr:`PointDepthEKF.nis`: for a consistent filter it is chi-square with 2 degrees of freedom (mean 2).
"""

from __future__ import annotations

import math

import numpy as np

from vsenvs._checks import as_array, check_int, check_positive

__all__ = ["PointDepthEKF"]


class PointDepthEKF:
    """EKF estimating the inverse depths of N image points from their measured motion and the camera twist.

    Args:
        n_points: number of points N (>= 1).
        measurement_std: std of the measured normalized coordinates (> 0), e.g. pixel std / focal length.
        q_s: process-noise PSD of x and y in 1/s (> 0).
        q_chi: process-noise PSD of chi = 1/Z in 1/(m^2 s) (> 0).
        max_step: largest Euler prediction sub-step in seconds (> 0).

    Attributes:
        estimate: (N,) inverse depths 1/Z (1/m).
        state: (N, 3) states (x, y, chi); covariance: (N, 3, 3).
        innovation: (N, 2) last innovations; innovation_covariance: (N, 2, 2); nis: (N,) their NIS.
        structure: (N,) depths Z = 1/chi in metres.
    """

    def __init__(
        self,
        n_points: int = 1,
        measurement_std: float = 1e-3,
        q_s: float = 1e-6,
        q_chi: float = 1e-4,
        max_step: float = 0.005,
    ) -> None:
        self.n_points = check_int("n_points", n_points, minimum=1)
        self.measurement_std = check_positive("measurement_std", measurement_std)
        self.q_s = check_positive("q_s", q_s)
        self.q_chi = check_positive("q_chi", q_chi)
        self.max_step = check_positive("max_step", max_step)
        self._Q = np.diag([self.q_s, self.q_s, self.q_chi])
        self._R = self.measurement_std**2 * np.eye(2)
        self._X: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._chi0_var: np.ndarray | None = None
        self.innovation = np.full((self.n_points, 2), np.nan)
        self.innovation_covariance = np.full((self.n_points, 2, 2), np.nan)
        self.nis = np.full(self.n_points, np.nan)
        self._sigma_min = float("nan")

    # ----------------------------------------------------------------- validation helpers
    def _check_points(self, z: object, name: str) -> np.ndarray:
        arr = as_array(name, z)
        if arr.shape == (2 * self.n_points,):
            arr = arr.reshape(self.n_points, 2)
        if arr.shape != (self.n_points, 2):
            raise ValueError(f"{name} must have shape ({self.n_points}, 2), got shape {arr.shape}")
        return arr

    def _check_chi(self, chi: object, name: str) -> np.ndarray:
        arr = as_array(name, chi)
        if arr.ndim == 0 and self.n_points == 1:
            arr = arr.reshape(1)
        if arr.shape != (self.n_points,):
            raise ValueError(f"{name} must have shape ({self.n_points},), got shape {arr.shape}")
        return arr

    # ----------------------------------------------------------------- state
    @property
    def estimate(self) -> np.ndarray:
        if self._X is None:
            raise RuntimeError("call reset(initial_estimate) before using the filter")
        return self._X[:, 2].copy()

    @property
    def state(self) -> np.ndarray | None:
        return None if self._X is None else self._X.copy()

    @property
    def covariance(self) -> np.ndarray | None:
        return None if self._P is None else self._P.copy()

    @property
    def s_hat(self) -> np.ndarray | None:
        return None if self._X is None else self._X[:, :2].copy()

    @property
    def structure(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return 1.0 / self.estimate

    @property
    def sigma_min(self) -> float:
        """Smallest per-point ``|A_k v|^2`` at the last measurement and velocity (as the active-SfM model)."""
        return self._sigma_min

    def reset(
        self, initial_estimate: object, measurement: object | None = None, initial_std: object | None = None
    ) -> np.ndarray:
        """Start from the inverse depths ``initial_estimate`` (N,).

        Args:
            initial_estimate: (N,) initial 1/Z in 1/m.
            measurement: optional (N, 2) first measured points; otherwise the first update initialises (x, y).
            initial_std: (N,) or scalar prior std of chi (> 0); default ``|initial_estimate|`` (100 %).
        """
        chi0 = self._check_chi(initial_estimate, "initial_estimate")
        if initial_std is None:
            std = np.abs(chi0)
            if np.any(std <= 0.0):
                raise ValueError("initial_std is required when initial_estimate has zero entries")
        else:
            std = np.broadcast_to(as_array("initial_std", initial_std), chi0.shape).astype(float)
            if np.any(std <= 0.0):
                raise ValueError(f"initial_std must be > 0, got {std.tolist()}")
        self._chi0 = chi0.copy()
        self._chi0_var = std**2
        self._X = np.zeros((self.n_points, 3))
        self._X[:, 2] = chi0
        self._P = None
        self.innovation[:] = np.nan
        self.innovation_covariance[:] = np.nan
        self.nis[:] = np.nan
        self._sigma_min = float("nan")
        if measurement is not None:
            self._initialise(self._check_points(measurement, "measurement"))
        return chi0.copy()

    def _initialise(self, z: np.ndarray) -> None:
        assert self._X is not None and self._chi0_var is not None
        self._X[:, :2] = z
        P = np.zeros((self.n_points, 3, 3))
        P[:, 0, 0] = P[:, 1, 1] = self.measurement_std**2
        P[:, 2, 2] = self._chi0_var
        self._P = P

    # ----------------------------------------------------------------- filter
    @staticmethod
    def _dynamics(X: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F(X, u) (N, 3) and dF/dX (N, 3, 3)."""
        x, y, c = X[:, 0], X[:, 1], X[:, 2]
        vx, vy, vz, wx, wy, wz = u
        F = np.empty_like(X)
        F[:, 0] = x * y * wx - (1.0 + x * x) * wy + y * wz + (x * vz - vx) * c
        F[:, 1] = (1.0 + y * y) * wx - x * y * wy - x * wz + (y * vz - vy) * c
        F[:, 2] = vz * c * c + (y * wx - x * wy) * c
        J = np.empty((X.shape[0], 3, 3))
        J[:, 0, 0] = y * wx - 2.0 * x * wy + vz * c
        J[:, 0, 1] = x * wx + wz
        J[:, 0, 2] = x * vz - vx
        J[:, 1, 0] = -y * wy - wz
        J[:, 1, 1] = 2.0 * y * wx - x * wy + vz * c
        J[:, 1, 2] = y * vz - vy
        J[:, 2, 0] = -wy * c
        J[:, 2, 1] = wx * c
        J[:, 2, 2] = 2.0 * vz * c + y * wx - x * wy
        return F, J

    def predict(self, velocity: object, dt: float) -> np.ndarray:
        """Propagate the state and covariance over ``dt`` seconds under the twist ``velocity`` (6,)."""
        if self._X is None or self._P is None:
            raise RuntimeError("call reset(initial_estimate, measurement) or update() before predict()")
        u = as_array("velocity", velocity, (6,))
        dt = check_positive("dt", dt)
        n = max(1, math.ceil(dt / self.max_step))
        h = dt / n
        X, P = self._X, self._P
        eye = np.eye(3)
        for _ in range(n):
            F, J = self._dynamics(X, u)
            Phi = eye + h * J
            X = X + h * F
            P = Phi @ P @ np.transpose(Phi, (0, 2, 1)) + h * self._Q
        self._X, self._P = X, 0.5 * (P + np.transpose(P, (0, 2, 1)))
        return self._X[:, 2].copy()

    def correct(self, measurement: object) -> np.ndarray:
        """Kalman update with the measured points (N, 2); records the innovations and their NIS."""
        if self._X is None or self._P is None:
            raise RuntimeError("call reset(initial_estimate, measurement) or update() before correct()")
        z = self._check_points(measurement, "measurement")
        X, P = self._X, self._P
        nu = z - X[:, :2]
        S = P[:, :2, :2] + self._R
        S_inv = np.linalg.inv(S)
        K = P[:, :, :2] @ S_inv
        X = X + np.einsum("nij,nj->ni", K, nu)
        I_KH = np.broadcast_to(np.eye(3), P.shape).copy()
        I_KH[:, :, :2] -= K
        P = I_KH @ P @ np.transpose(I_KH, (0, 2, 1)) + K @ self._R @ np.transpose(K, (0, 2, 1))
        self._X, self._P = X, 0.5 * (P + np.transpose(P, (0, 2, 1)))
        self.innovation = nu
        self.innovation_covariance = S
        self.nis = np.einsum("ni,nij,nj->n", nu, S_inv, nu)
        return self._X[:, 2].copy()

    def update(self, measurement: object, velocity: object, dt: float) -> np.ndarray:
        """Predict over the last ``dt`` seconds with the applied twist, then correct with the new measurement.

        Args:
            measurement: (N, 2) normalized coordinates measured at the end of the interval.
            velocity: (6,) camera twist (v in m/s, w in rad/s), camera frame, applied during the interval.
            dt: interval in seconds (> 0).

        Returns:
            (N,) inverse depths 1/Z.
        """
        if self._X is None:
            raise RuntimeError("call reset(initial_estimate) before update()")
        z = self._check_points(measurement, "measurement")
        u = as_array("velocity", velocity, (6,))
        dt = check_positive("dt", dt)
        rows = z * u[2] - u[:2]
        self._sigma_min = float(np.min(np.sum(rows * rows, axis=1)))
        if self._P is None:
            self._initialise(z)
            return self._X[:, 2].copy()
        self.predict(u, dt)
        return self.correct(z)
