"""Dense photometric structure from motion: an observer of the inverse-depth map from the luminance and the known
camera twist.

The image is treated as a fluid on the pixel grid (Eulerian). With normalized coordinates pi = (x, y, 1), the
inverse depth zeta = 1/Z of the scene point seen at pi and the camera twist (v, w) (camera frame, linear first), a
static point's image moves as ``pi_dot = zeta psi + Theta`` with

    psi   = (x v_z - v_x,  y v_z - v_y)                               (translational flow per unit inverse depth)
    Theta = (x y w_x - (1 + x^2) w_y + y w_z,  (1 + y^2) w_x - x y w_y - x w_z)          (rotational flow)

(the point interaction matrix). Brightness constancy and the motion of a static point give the two PDEs

    dY/dt    = -grad Y . (zeta psi + Theta)
    dzeta/dt = -grad zeta . (zeta psi + Theta) + zeta (zeta v_z + y w_x - x w_y)

(for a static point ``d(1/Z)/dt = zeta^2 v_z + zeta (y w_x - x w_y)``; gradients in normalized coordinates). The
observer copies them with an innovation on each state and a regularisation:

    Y_hat_dot    = -grad Y . (zeta_hat psi + Theta) - h (Y_hat - Y)
    zeta_hat_dot = -grad zeta_hat . (zeta_hat psi + Theta) + zeta_hat (zeta_hat v_z + y w_x - x w_y)
                   + alpha (grad Y . psi) (Y_hat - Y) + q Laplacian(zeta_hat),
    q = k sigma_m / (sigma + sigma_m),   sigma = |grad Y . psi|   (the observability map).

**Innovation sign.** Linearised at a material point with constant ``s = grad Y . psi``, the errors
``e_Y = Y_hat - Y`` and ``e_z = zeta_hat - zeta`` obey ``e_Y' = -h e_Y - s e_z`` and ``e_z' = alpha s e_Y``:
the characteristic polynomial ``lambda^2 + h lambda + alpha s^2`` is Hurwitz for h, alpha > 0, so the sign
``+ alpha (grad Y . psi)(Y_hat - Y)`` is the right one (tests/estimators/test_dense.py checks that it converges and
that the opposite sign diverges). When ``h^2 >= 4 alpha s^2`` the slow root is
``lambda = (-h + sqrt(h^2 - 4 alpha s^2)) / 2 ~ -alpha s^2 / h``; otherwise the error oscillates and decays at
``h / 2``. Where sigma = 0 (no translation, untextured areas, motion along the contours) the innovation vanishes and
the diffusion spreads the estimate from the observable neighbours.

**Discretisation.** Explicit Euler in time on the working pixel grid; the transport of zeta_hat with first-order
upwind differences (the side the flow comes from), the Laplacian with the 5-point stencil (both in normalized
coordinates: ``d/dx = f_x d/du``), zero-gradient borders (what flows in from outside the image takes the border
value). The measured image is known at the frame times only: within a frame interval ``Y`` and its gradient are
interpolated linearly between the previous and the new frame: each sub-step compares Y_hat with Y at its start,
and the brightness change is predicted with the gradient at the middle of the frame interval (the mean of the two
frames' gradients), which makes the predicted change over the interval second-order accurate along the flow.
The image gradient is the fourth-order central difference ``(8 (Y[+1] - Y[-1]) - (Y[+2] - Y[-2])) / 12``
(lower order near the borders): a gradient gain error g biases the estimate by 1/g, and the 3-point difference
under-estimates the gradient of a texture of 8-pixel wavelength by 10 % (ViSP's smoothing 7-tap derivative,
:func:`vsenvs.features.luminance.image_gradient`, right for the photometric servo's interaction matrix, by 26 %:
on DenseDepth's scene it predicts 1/1.25 of the measured brightness change, this difference 1/1.02).

Each frame interval ``dt`` is split into ``n`` equal sub-steps ``Delta = dt / n`` with

    Delta <= min( courant / max_pi (|c_u| + |c_v| + 2 q (f_x^2 + f_y^2)),   0.5 / h,   0.5 h / (alpha s_max^2) )

where ``(c_u, c_v)`` is the flow in pixels per second with the current estimate: the first is the positivity (CFL)
bound of upwind transport plus explicit diffusion (courant = 0.8: at most 0.8 pixel per sub-step); the other two
keep the Euler map of the linearised (e_Y, e_z) system inside the unit circle (``h Delta < 2`` and
``alpha s^2 Delta < h``), with margins of 4 (``h Delta <= 0.5``) and 2 (``alpha s^2 Delta <= h / 2``). The
estimate is kept within ``zeta_bounds``.

References: S. Zarrouati, E. Aldea, P. Rouchon, "SO(3)-invariant asymptotic observers for dense depth field
estimation based on visual data and known camera motion", American Control Conference 2012,
doi:10.1109/ACC.2012.6315038 (arXiv:1103.2539);
see docs/maths.md#dense-photometric-sfm.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_positive
from vsenvs.camera import PinholeCamera

__all__ = [
    "DenseDepthObserver",
    "image_gradient",
    "observability_map",
    "observability_matrix",
    "substeps",
]


@njit(cache=True)
def _d1(a0: float, a1: float, a2: float, a3: float, a4: float, i: int, n: int) -> float:
    """Derivative at index i of a row of n samples whose values at i-2 .. i+2 (clamped) are a0 .. a4: the 5-point
    fourth-order central difference inside, the 3-point central difference one pixel from a border, one-sided at
    the border (pixel units)."""
    if n == 1:
        return 0.0
    if i == 0:
        return a3 - a2
    if i == n - 1:
        return a2 - a1
    if i == 1 or i == n - 2:
        return 0.5 * (a3 - a1)
    return (8.0 * (a3 - a1) - (a4 - a0)) / 12.0


@njit(cache=True)
def _gradient(Y: np.ndarray, fx: float, fy: float, gx: np.ndarray, gy: np.ndarray) -> None:
    """Gradient of Y (H, W) in normalized coordinates into gx, gy (:func:`_d1` along each axis, times f_x, f_y)."""
    H, W = Y.shape
    for i in range(H):
        for j in range(W):
            gx[i, j] = fx * _d1(Y[i, max(j - 2, 0)], Y[i, max(j - 1, 0)], Y[i, j], Y[i, min(j + 1, W - 1)],
                                Y[i, min(j + 2, W - 1)], j, W)
            gy[i, j] = fy * _d1(Y[max(i - 2, 0), j], Y[max(i - 1, 0), j], Y[i, j], Y[min(i + 1, H - 1), j],
                                Y[min(i + 2, H - 1), j], i, H)


def image_gradient(Y: np.ndarray, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Gradient ``(Y_x, Y_y)`` (each (H, W)) of an image Y (H, W) in normalized coordinates (pixel gradient times
    f_x, f_y; the fourth-order 5-point central difference, lower order within two pixels of the borders), as the
    observer computes it."""
    Y = np.ascontiguousarray(as_array("Y", Y, (camera.height, camera.width)))
    gx, gy = np.empty_like(Y), np.empty_like(Y)
    _gradient(Y, camera.fx, camera.fy, gx, gy)
    return gx, gy


@njit(cache=True)
def _flows(x: float, y: float, v: np.ndarray, w: np.ndarray) -> tuple[float, float, float, float]:
    """(psi_x, psi_y, Theta_x, Theta_y) at normalized (x, y) for the twist (v, w)."""
    psi_x = x * v[2] - v[0]
    psi_y = y * v[2] - v[1]
    th_x = x * y * w[0] - (1.0 + x * x) * w[1] + y * w[2]
    th_y = (1.0 + y * y) * w[0] - x * y * w[1] - x * w[2]
    return psi_x, psi_y, th_x, th_y


@njit(cache=True)
def _sigma(gx: np.ndarray, gy: np.ndarray, xs: np.ndarray, ys: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    H, W = gx.shape
    for i in range(H):
        y = ys[i]
        for j in range(W):
            x = xs[j]
            out[i, j] = abs(gx[i, j] * (x * v[2] - v[0]) + gy[i, j] * (y * v[2] - v[1]))


@njit(cache=True)
def _obs_matrix(gx: np.ndarray, gy: np.ndarray, xs: np.ndarray, ys: np.ndarray, mask: np.ndarray) -> np.ndarray:
    M = np.zeros((3, 3))
    H, W = gx.shape
    n = 0
    for i in range(H):
        y = ys[i]
        for j in range(W):
            if not mask[i, j]:
                continue
            x = xs[j]
            a0, a1 = -gx[i, j], -gy[i, j]
            a2 = x * gx[i, j] + y * gy[i, j]
            M[0, 0] += a0 * a0
            M[0, 1] += a0 * a1
            M[0, 2] += a0 * a2
            M[1, 1] += a1 * a1
            M[1, 2] += a1 * a2
            M[2, 2] += a2 * a2
            n += 1
    M[1, 0], M[2, 0], M[2, 1] = M[0, 1], M[0, 2], M[1, 2]
    if n > 0:
        M /= n
    return M


@njit(cache=True)
def _substeps(zhat: np.ndarray, gx: np.ndarray, gy: np.ndarray, xs: np.ndarray, ys: np.ndarray, fx: float,
              fy: float, v: np.ndarray, w: np.ndarray, dt: float, h: float, alpha: float, k: float,
              courant: float, zmax: float) -> int:
    """Number of sub-steps of one frame interval (module docstring's bound; the flow at 1.25 times the current
    estimate, capped at ``zmax``, for the estimate's growth within the interval)."""
    H, W = zhat.shape
    rate = 0.0
    s2 = 0.0
    diff = 2.0 * k * (fx * fx + fy * fy)  # q <= k
    for i in range(H):
        y = ys[i]
        for j in range(W):
            psi_x, psi_y, th_x, th_y = _flows(xs[j], y, v, w)
            z = min(1.25 * zhat[i, j], zmax)
            r = fx * abs(z * psi_x + th_x) + fy * abs(z * psi_y + th_y) + diff
            if r > rate:
                rate = r
            s = gx[i, j] * psi_x + gy[i, j] * psi_y
            if s * s > s2:
                s2 = s * s
    delta = dt
    if rate > 0.0:
        delta = min(delta, courant / rate)
    if h > 0.0:
        delta = min(delta, 0.5 / h)
        if alpha * s2 > 0.0:
            delta = min(delta, 0.5 * h / (alpha * s2))
    return max(1, int(math.ceil(dt / delta - 1e-9)))


@njit(cache=True, inline="always")
def _cell(ya: float, y0: float, y1: float, t0: float, z: float, zl: float, zr: float, zu: float, zd: float,
          sv: float, gth: float, px: float, py: float, tx: float, ty: float, rs: float, q: float, delta: float,
          h: float, alpha: float, fx: float, fy: float, fx2: float, fy2: float, vz: float, zmin: float,
          zmax: float) -> tuple[float, float]:
    """One Euler sub-step of a pixel: the new (Y_hat, zeta_hat) from (ya, z), its neighbours' zeta_hat (left,
    right, up, down: zl, zr, zu, zd), the two frames' luminance y0, y1 there, the sub-step's start t0 (a fraction of
    the frame interval) and the pixel's constants of :func:`_integrate` (inlined into it: scalars only)."""
    eY = ya - (y0 + t0 * (y1 - y0))
    yn = ya + delta * (-(z * sv + gth) - h * eY)
    fxn = z * px + tx  # flow, normalized units per second
    fyn = z * py + ty
    # upwind: the difference on the side the flow comes from (zero-gradient borders)
    dzu = z - zl if fxn > 0.0 else zr - z
    dzv = z - zu if fyn > 0.0 else zd - z
    transport = -(fxn * fx * dzu + fyn * fy * dzv)
    source = z * (z * vz + rs)
    lap = fx2 * (zl + zr - 2.0 * z) + fy2 * (zu + zd - 2.0 * z)
    zn = z + delta * (transport + source + alpha * sv * eY + q * lap)
    return yn, min(max(zn, zmin), zmax)


@njit(cache=True)
def _integrate(yhat: np.ndarray, zhat: np.ndarray, Y0: np.ndarray, Y1: np.ndarray, gx0: np.ndarray,
               gy0: np.ndarray, gx1: np.ndarray, gy1: np.ndarray, xs: np.ndarray, ys: np.ndarray, fx: float,
               fy: float, v: np.ndarray, w: np.ndarray, dt: float, n: int, h: float, alpha: float, k: float,
               sigma_m: float, zmin: float, zmax: float, ybuf: np.ndarray, zbuf: np.ndarray) -> None:
    """Integrate the observer over one frame interval in ``n`` Euler sub-steps (in place on yhat, zhat).

    What does not change within the interval is computed once per pixel: the flows psi and Theta, the gradient at
    the middle of the interval (the mean of the two frames'), ``s = grad Y . psi``, ``grad Y . Theta``, the
    diffusion gain q and the rotational part of the inverse-depth source."""
    H, W = zhat.shape
    delta = dt / n
    fx2, fy2, vz = fx * fx, fy * fy, v[2]
    px, py = np.empty((H, W)), np.empty((H, W))  # psi
    tx, ty = np.empty((H, W)), np.empty((H, W))  # Theta
    sg, gth = np.empty((H, W)), np.empty((H, W))  # grad Y . psi, grad Y . Theta
    qq, rs = np.empty((H, W)), np.empty((H, W))  # diffusion gain, y w_x - x w_y
    for i in range(H):
        y = ys[i]
        for j in range(W):
            x = xs[j]
            psi_x, psi_y, th_x, th_y = _flows(x, y, v, w)
            gx = 0.5 * (gx0[i, j] + gx1[i, j])
            gy = 0.5 * (gy0[i, j] + gy1[i, j])
            px[i, j], py[i, j], tx[i, j], ty[i, j] = psi_x, psi_y, th_x, th_y
            sv = gx * psi_x + gy * psi_y
            sg[i, j] = sv
            gth[i, j] = gx * th_x + gy * th_y
            qq[i, j] = k * sigma_m / (abs(sv) + sigma_m) if k > 0.0 else 0.0
            rs[i, j] = y * w[0] - x * w[1]
    ya, yb, za, zb = yhat, ybuf, zhat, zbuf
    for step in range(n):
        t0 = step / n  # Y at the start of the sub-step: the Euler step's state
        for i in range(H):
            iu, idn = max(i - 1, 0), min(i + 1, H - 1)
            for j in (0, W - 1):  # the border columns: zero-gradient (the clamped neighbour)
                jl = j - 1 if j > 0 else 0
                jr = j + 1 if j < W - 1 else W - 1
                yn, zn = _cell(ya[i, j], Y0[i, j], Y1[i, j], t0, za[i, j], za[i, jl], za[i, jr], za[iu, j],
                               za[idn, j], sg[i, j], gth[i, j], px[i, j], py[i, j], tx[i, j], ty[i, j], rs[i, j],
                               qq[i, j], delta, h, alpha, fx, fy, fx2, fy2, vz, zmin, zmax)
                yb[i, j] = yn
                zb[i, j] = zn
            # the interior columns, their neighbours at j - 1 and j + 1: contiguous loads that LLVM vectorises
            # (element-wise, the same operations in the same order: the same bits as one pixel at a time)
            for j in range(1, W - 1):
                yn, zn = _cell(ya[i, j], Y0[i, j], Y1[i, j], t0, za[i, j], za[i, j - 1], za[i, j + 1], za[iu, j],
                               za[idn, j], sg[i, j], gth[i, j], px[i, j], py[i, j], tx[i, j], ty[i, j], rs[i, j],
                               qq[i, j], delta, h, alpha, fx, fy, fx2, fy2, vz, zmin, zmax)
                yb[i, j] = yn
                zb[i, j] = zn
        ya, yb = yb, ya
        za, zb = zb, za
    if n % 2 == 1:  # the last sub-step wrote into the buffers
        # element copies, not yhat[:, :] = ya (see vsenvs.sim.resolved_rate.kinematic_step_into)
        for i in range(yhat.shape[0]):
            for j in range(yhat.shape[1]):
                yhat[i, j] = ya[i, j]
                zhat[i, j] = za[i, j]


def substeps(observer: DenseDepthObserver, twist: np.ndarray, dt: float) -> int:
    """The number of sub-steps the observer would take for the next frame interval (its stability bound)."""
    u = as_array("twist", twist, (6,))
    o = observer
    return int(_substeps(o._zeta, o._gx, o._gy, o._xs, o._ys, o.camera.fx, o.camera.fy, u[:3].copy(),
                         u[3:].copy(), check_positive("dt", dt), o.h, o.alpha, o.k, o.courant, o.zeta_bounds[1]))


def observability_map(gx: np.ndarray, gy: np.ndarray, camera: PinholeCamera, v: np.ndarray) -> np.ndarray:
    """``sigma = |grad Y . psi(v)|`` (H, W) from the normalized-coordinate gradient (gx, gy) and the linear velocity
    v (3,) (m/s)."""
    shape = (camera.height, camera.width)
    gx = np.ascontiguousarray(as_array("gx", gx, shape))
    gy = np.ascontiguousarray(as_array("gy", gy, shape))
    xs, ys = _grid(camera)
    out = np.empty(shape)
    _sigma(gx, gy, xs, ys, as_array("v", v, (3,)), out)
    return out


def observability_matrix(gx: np.ndarray, gy: np.ndarray, camera: PinholeCamera,
                         mask: np.ndarray | None = None) -> np.ndarray:
    """The (3, 3) matrix M with ``mean_pi (grad Y . psi(v))^2 = v^T M v`` over the pixels of ``mask``:
    ``M = mean a a^T`` with ``a = (-Y_x, -Y_y, x Y_x + y Y_y)`` (normalized-coordinate gradients). Its top
    eigenvector is the most informative translation direction at a given speed."""
    shape = (camera.height, camera.width)
    gx = np.ascontiguousarray(as_array("gx", gx, shape))
    gy = np.ascontiguousarray(as_array("gy", gy, shape))
    m = np.ones(shape, dtype=np.bool_) if mask is None else np.ascontiguousarray(np.asarray(mask, dtype=np.bool_))
    if m.shape != shape:
        raise ValueError(f"mask must have shape {shape}, got {m.shape}")
    xs, ys = _grid(camera)
    return _obs_matrix(gx, gy, xs, ys, m)


def _grid(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    xs = (np.arange(camera.width, dtype=np.float64) - camera.cx) / camera.fx
    ys = (np.arange(camera.height, dtype=np.float64) - camera.cy) / camera.fy
    return xs, ys


class DenseDepthObserver:
    """The dense inverse-depth observer of the module docstring, on the pixel grid of ``camera``.

    Args:
        camera: the working camera (intrinsics and image size of the images given to :meth:`update`).
        h: gain of the luminance innovation (1/s).
        alpha: gain of the inverse-depth innovation (1/(s grey^2), luminance in grey levels of [0, 1]).
        k: the diffusion gain where sigma = 0 (normalized units^2 / s).
        sigma_m: the observability (grey level per second per unit inverse depth... i.e. grey m / s) at which the
            diffusion falls to half of k.
        courant: the CFL number of the transport and diffusion (pixels per sub-step, <= 1).
        zeta_bounds: (min, max) of the estimate (1/m).

    State after :meth:`reset`: ``zeta`` (H, W) inverse depth (1/m), ``luminance`` Y_hat (H, W), ``sigma`` (H, W)
    the observability map of the last twist, ``innovation`` Y_hat - Y (H, W), ``gradient`` (Y_x, Y_y) of the last
    image, ``last_substeps``.
    """

    def __init__(self, camera: PinholeCamera, h: float = 10.0, alpha: float = 200.0, k: float = 0.02,
                 sigma_m: float = 0.02, courant: float = 0.8, zeta_bounds: tuple[float, float] = (0.05, 50.0)):
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        self.camera = camera
        self.h = check_positive("h", h)
        self.alpha = float(alpha)
        if not math.isfinite(self.alpha):
            raise ValueError(f"alpha must be finite, got {alpha!r}")
        self.k = float(k)
        if not (math.isfinite(self.k) and self.k >= 0.0):
            raise ValueError(f"k must be >= 0, got {k!r}")
        self.sigma_m = check_positive("sigma_m", sigma_m)
        self.courant = check_positive("courant", courant)
        if self.courant > 1.0:
            raise ValueError(f"courant must be in (0, 1], got {courant!r}")
        zb = as_array("zeta_bounds", zeta_bounds, (2,))
        if not (0.0 < zb[0] < zb[1]):
            raise ValueError(f"zeta_bounds must be 0 < min < max, got {zb.tolist()}")
        self.zeta_bounds = (float(zb[0]), float(zb[1]))
        self._xs, self._ys = _grid(camera)
        shape = (camera.height, camera.width)
        self._ybuf, self._zbuf = np.empty(shape), np.empty(shape)
        self._zeta: np.ndarray | None = None
        self.last_substeps = 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.camera.height, self.camera.width

    def _image(self, Y: np.ndarray) -> np.ndarray:
        Y = as_array("Y", Y, self.shape)
        if not np.all(np.isfinite(Y)):
            raise ValueError("Y must be finite")
        return np.ascontiguousarray(Y)

    def reset(self, Y: np.ndarray, zeta0: float | np.ndarray) -> None:
        """Start from the image Y (H, W) (grey levels in [0, 1]) with the estimate zeta0 (1/m; scalar or (H, W))."""
        Y = self._image(Y)
        z0 = np.broadcast_to(as_array("zeta0", zeta0), self.shape) if np.ndim(zeta0) == 0 else \
            as_array("zeta0", zeta0, self.shape)
        if not np.all(z0 > 0.0):
            raise ValueError("zeta0 must be > 0 (inverse depth, 1/m)")
        self._zeta = np.clip(np.array(z0, dtype=np.float64), *self.zeta_bounds)
        self._Y = Y.copy()
        self._yhat = Y.copy()
        self._gx, self._gy = np.empty(self.shape), np.empty(self.shape)
        _gradient(self._Y, self.camera.fx, self.camera.fy, self._gx, self._gy)
        self._gx1, self._gy1 = np.empty(self.shape), np.empty(self.shape)
        self._sigma = np.zeros(self.shape)
        self.last_substeps = 0

    def update(self, Y: np.ndarray, twist: np.ndarray, dt: float) -> None:
        """Integrate from the previous image to the new image Y (H, W), taken ``dt`` s later, the camera having
        moved with the constant twist (6,) (camera frame, m/s and rad/s) in between."""
        if self._zeta is None:
            raise RuntimeError("call reset() before update()")
        u = as_array("twist", twist, (6,))
        self._update(self._image(Y), u, check_positive("dt", dt))

    def _update(self, Y: np.ndarray, u: np.ndarray, dt: float) -> None:
        """:meth:`update` without checks (Y contiguous float64 (H, W), u (6,), dt > 0)."""
        fx, fy = self.camera.fx, self.camera.fy
        v, w = u[:3].copy(), u[3:].copy()
        _gradient(Y, fx, fy, self._gx1, self._gy1)
        zmin, zmax = self.zeta_bounds
        n = _substeps(self._zeta, self._gx1, self._gy1, self._xs, self._ys, fx, fy, v, w, dt, self.h, self.alpha,
                      self.k, self.courant, zmax)
        _integrate(self._yhat, self._zeta, self._Y, Y, self._gx, self._gy, self._gx1, self._gy1, self._xs,
                   self._ys, fx, fy, v, w, dt, n, self.h, self.alpha, self.k, self.sigma_m, zmin, zmax, self._ybuf,
                   self._zbuf)
        self._Y[:, :] = Y
        self._gx, self._gx1 = self._gx1, self._gx
        self._gy, self._gy1 = self._gy1, self._gy
        _sigma(self._gx, self._gy, self._xs, self._ys, v, self._sigma)
        self.last_substeps = n

    # ------------------------------------------------------------------ state
    @property
    def zeta(self) -> np.ndarray:
        """(H, W) the estimated inverse depth (1/m), a copy."""
        return self._zeta.copy()

    @property
    def luminance(self) -> np.ndarray:
        """(H, W) Y_hat, a copy."""
        return self._yhat.copy()

    @property
    def innovation(self) -> np.ndarray:
        """(H, W) Y_hat - Y at the last image."""
        return self._yhat - self._Y

    @property
    def sigma(self) -> np.ndarray:
        """(H, W) the observability map |grad Y . psi| of the last update's twist (0 before the first update)."""
        return self._sigma.copy()

    @property
    def gradient(self) -> tuple[np.ndarray, np.ndarray]:
        """(Y_x, Y_y) of the last image, normalized coordinates, copies."""
        return self._gx.copy(), self._gy.copy()
