"""The dense inverse-depth observer (vsenvs/estimators/dense.py) on images generated analytically: a band-limited
texture on a plane, re-projected exactly through K at every camera pose (no renderer), so the true inverse-depth
map and the true image motion are known."""

from __future__ import annotations

import numpy as np
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.estimators.dense import (
    DenseDepthObserver,
    _flows,
    image_gradient,
    observability_map,
    observability_matrix,
    substeps,
)
from vsenvs.features import point_interaction
from vsenvs.geometry import exp_so3, integrate_pose

CAM = PinholeCamera.from_fov(84, 84, 60.0)
DT = 0.04
INNER = (slice(4, -4), slice(4, -4))


def sinusoid_texture(seed: int = 0, n: int = 12, lmin: float = 0.12, lmax: float = 0.4):
    """T(p, q) in [0, 1]: a sum of n plane waves of wavelengths in [lmin, lmax] m (band-limited: >= 8 pixels at
    1 m with CAM) on the plane's coordinates (p, q) in metres."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0.0, np.pi, n)
    lam = np.exp(rng.uniform(np.log(lmin), np.log(lmax), n))
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    amp = rng.uniform(0.5, 1.0, n)
    kx, ky = 2.0 * np.pi * np.cos(ang) / lam, 2.0 * np.pi * np.sin(ang) / lam
    scale = 0.175 / np.sqrt(0.5 * np.sum(amp**2))

    def T(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        out = np.zeros_like(p)
        for i in range(n):
            out += amp[i] * np.sin(kx[i] * p + ky[i] * q + phase[i])
        return 0.5 + scale * out

    return T


def render_plane(wMc: np.ndarray, T, camera: PinholeCamera = CAM, d: float = 1.0):
    """(Y, zeta) (H, W) of the world plane Z = d textured with T(X, Y), seen from the camera pose wMc."""
    xs = (np.arange(camera.width) - camera.cx) / camera.fx
    ys = (np.arange(camera.height) - camera.cy) / camera.fy
    X, Yg = np.meshgrid(xs, ys)
    rays = np.stack([X, Yg, np.ones_like(X)], axis=-1) @ wMc[:3, :3].T
    lam = (d - wMc[2, 3]) / rays[..., 2]  # camera-frame depth: the ray (x, y, 1) has z = 1
    P = wMc[:3, 3] + lam[..., None] * rays
    return T(P[..., 0], P[..., 1]), 1.0 / lam


def run(observer: DenseDepthObserver, T, u: np.ndarray, steps: int, zeta0: float, wMc: np.ndarray | None = None):
    """Reset the observer at wMc (identity) with zeta0, move with the twist u for ``steps`` frames; return the
    relative error maps (one per frame), and the final pose and true inverse depth."""
    wMc = np.eye(4) if wMc is None else wMc
    Y, zeta = render_plane(wMc, T)
    observer.reset(Y, zeta0)
    errors = []
    for _ in range(steps):
        wMc = integrate_pose(wMc, u, DT)
        Y, zeta = render_plane(wMc, T)
        observer.update(Y, u, DT)
        errors.append(np.abs(observer.zeta - zeta) / zeta)
    return errors, wMc, zeta


def test_flow_and_inverse_depth_rate_match_finite_differences():
    """psi, Theta (pi_dot = zeta psi + Theta) equal the point interaction matrix, and d(1/Z)/dt =
    zeta^2 v_z + zeta (y w_x - x w_y), both checked by finite differences of a static point seen by a moving camera."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        cP = np.array([*rng.uniform(-0.4, 0.4, 2), rng.uniform(0.5, 2.0)])
        u = rng.normal(size=6)
        v, w = u[:3], u[3:]
        x, y, zeta = cP[0] / cP[2], cP[1] / cP[2], 1.0 / cP[2]
        psi_x, psi_y, th_x, th_y = _flows(x, y, v, w)
        flow = np.array([zeta * psi_x + th_x, zeta * psi_y + th_y])
        np.testing.assert_allclose(flow, point_interaction(x, y, cP[2]) @ u, atol=1e-12)
        eps = 1e-6
        cMc1 = integrate_pose(np.eye(4), u, eps)  # the camera after eps seconds, in its old frame
        P1 = cMc1[:3, :3].T @ (cP - cMc1[:3, 3])
        fd = (np.array([P1[0] / P1[2], P1[1] / P1[2], 1.0 / P1[2]]) - np.array([x, y, zeta])) / eps
        np.testing.assert_allclose(fd[:2], flow, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(fd[2], zeta * (zeta * v[2] + y * w[0] - x * w[1]), rtol=1e-4, atol=1e-5)


def test_image_gradient_matches_the_analytic_gradient():
    """A smooth image: the gradient (normalized coordinates) within 0.3 % of the analytic one inside."""
    xs = (np.arange(CAM.width) - CAM.cx) / CAM.fx
    ys = (np.arange(CAM.height) - CAM.cy) / CAM.fy
    X, Yg = np.meshgrid(xs, ys)
    Y = 0.5 + 0.2 * np.sin(6.0 * X + 1.0) * np.cos(4.0 * Yg)
    gx, gy = image_gradient(Y, CAM)
    ax = 1.2 * np.cos(6.0 * X + 1.0) * np.cos(4.0 * Yg)
    ay = -0.8 * np.sin(6.0 * X + 1.0) * np.sin(4.0 * Yg)
    scale = np.abs(ax).max()
    assert np.abs(gx - ax)[2:-2, 2:-2].max() < 3e-3 * scale
    assert np.abs(gy - ay)[2:-2, 2:-2].max() < 3e-3 * scale


def test_lateral_translation_converges_under_two_percent():
    """Fronto-parallel textured plane at 1 m, camera translating sideways at 0.1 m/s, estimate started 40 % too
    low: the mean relative inverse-depth error over the interior falls under 2 % within 2 s and stays there."""
    obs = DenseDepthObserver(CAM)
    errors, _, _ = run(obs, sinusoid_texture(0), np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), 100, 0.6)
    mean = np.array([e[INNER].mean() for e in errors])
    assert mean[0] > 0.3
    assert mean[49] < 0.02, mean[49]
    assert mean[49:].max() < 0.02, mean[49:].max()
    assert obs.last_substeps >= 1


def test_tilted_plane_with_forward_motion_converges():
    """A plane tilted by 25 degrees (zeta varies over the image), camera moving sideways and forward: the map
    converges (the inverse-depth source term zeta^2 v_z and the transport of a non-uniform map)."""
    T = sinusoid_texture(1)
    R = exp_so3(np.array([0.0, np.radians(25.0), 0.0]))
    wMc = np.eye(4)
    wMc[:3, :3] = R
    obs = DenseDepthObserver(CAM)
    errors, _, zeta = run(obs, T, np.array([0.08, 0.03, 0.05, 0.0, 0.0, 0.0]), 100, 0.7, wMc=wMc)
    assert zeta.max() / zeta.min() > 1.3
    assert errors[-1][INNER].mean() < 0.03, errors[-1][INNER].mean()


def test_pure_rotation_is_transport_only():
    """Under pure rotation sigma = 0, the innovation vanishes (the estimate does not depend on alpha), and the
    estimate (without the diffusion: k = 0) is transported exactly as the inverse depth of the virtual plane it
    describes: a constant zeta_hat(0) = 1/1.5 is the fronto-parallel plane at 1.5 m of the first camera frame."""
    T = sinusoid_texture(2)
    u = np.array([0.0, 0.0, 0.0, 0.1, 0.3, 0.2])
    a = DenseDepthObserver(CAM, alpha=200.0, k=0.0)
    b = DenseDepthObserver(CAM, alpha=0.0, k=0.0)
    _, wMc, _ = run(a, T, u, 25, 1 / 1.5)
    run(b, T, u, 25, 1 / 1.5)
    assert np.all(a.sigma == 0.0)
    np.testing.assert_array_equal(a.zeta, b.zeta)
    xs = (np.arange(CAM.width) - CAM.cx) / CAM.fx
    ys = (np.arange(CAM.height) - CAM.cy) / CAM.fy
    X, Yg = np.meshgrid(xs, ys)
    rays = np.stack([X, Yg, np.ones_like(X)], axis=-1) @ wMc[:3, :3].T
    virtual = rays[..., 2] / 1.5
    rel = np.abs(a.zeta - virtual) / virtual
    # the pixels whose scene point was inside the first image (4 pixels from its border): not inflow
    u0 = CAM.cx + CAM.fx * rays[..., 0] / rays[..., 2]
    v0 = CAM.cy + CAM.fy * rays[..., 1] / rays[..., 2]
    seen = (u0 > 4) & (u0 < CAM.width - 5) & (v0 > 4) & (v0 < CAM.height - 5)
    assert seen.sum() > 0.4 * seen.size
    assert np.abs(virtual - 1 / 1.5).max() > 0.03  # the rotation changed the map noticeably
    assert rel[seen].max() < 5e-3, rel[seen].max()


def test_untextured_region_is_filled_by_the_regularisation():
    """A disk of 0.1 m radius without texture: without regularisation (k = 0) its estimate stays wrong; with it
    the diffusion fills it from the textured neighbours."""
    base = sinusoid_texture(3)
    centre = np.array([0.1, 0.0])

    def T(p, q):
        r = np.hypot(p - centre[0], q - centre[1])
        window = np.clip((r - 0.1) / 0.03, 0.0, 1.0)
        return 0.5 + (base(p, q) - 0.5) * window

    u = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    result = {}
    for k in (0.0, 0.02):
        obs = DenseDepthObserver(CAM, k=k)
        errors, wMc, _ = run(obs, T, u, 75, 0.6)
        xs = (np.arange(CAM.width) - CAM.cx) / CAM.fx
        ys = (np.arange(CAM.height) - CAM.cy) / CAM.fy
        X, Yg = np.meshgrid(xs, ys)
        r = np.hypot(X + wMc[0, 3] - centre[0], Yg - centre[1])  # world distance to the centre (plane at 1 m)
        disk, textured = r < 0.07, r > 0.16  # well inside the untextured disk; the fully textured part
        assert disk.sum() > 50
        result[k] = (errors[-1][disk].mean(), errors[-1][INNER][textured[INNER]].mean())
    assert result[0.0][0] > 0.2, result  # nothing observable there (started at 0.4)
    assert result[0.02][0] < 0.05, result
    assert result[0.02][1] < 0.03, result


def test_error_decay_matches_the_linearised_rate():
    """A luminance ramp Y = 0.5 + b X on a fronto-parallel plane under lateral translation: s = grad Y . psi is
    the same at every pixel and the errors (e_Y, e_z) obey exactly e_Y' = -h e_Y - s e_z, e_z' = alpha s e_Y.
    The relative error follows the closed form (lambda_1 e^{lambda_2 t} - lambda_2 e^{lambda_1 t}) /
    (lambda_1 - lambda_2) with lambda the roots of lambda^2 + h lambda + alpha s^2; the slow rate is
    ~ alpha s^2 / h."""
    b, vx, h, alpha = 0.4, 0.1, 20.0, 20000.0

    def T(p, q):
        return 0.5 + b * p

    obs = DenseDepthObserver(CAM, h=h, alpha=alpha, k=0.0)
    errors, _, _ = run(obs, T, np.array([vx, 0.0, 0.0, 0.0, 0.0, 0.0]), 75, 0.8)
    s = b * 1.0 * (-vx)  # Y_x = b Z at Z = 1, psi_x = -v_x
    disc = np.sqrt(h * h - 4.0 * alpha * s * s)
    l1, l2 = (-h - disc) / 2.0, (-h + disc) / 2.0
    assert abs(l2 + alpha * s * s / h) < 0.25 * alpha * s * s / h
    measured = np.array([e[INNER].mean() for e in errors])
    # the explicit Euler sub-steps of the linear system, (e_Y, e_z) from (0, 0.2): the observer exactly
    n = obs.last_substeps
    step = np.linalg.matrix_power(np.eye(2) + DT / n * np.array([[-h, -s], [alpha * s, 0.0]]), n)
    e = np.array([0.0, 0.2])
    discrete = []
    for _ in range(75):
        e = step @ e
        discrete.append(abs(e[1]))
    np.testing.assert_allclose(measured, discrete, rtol=1e-6)
    # and the continuous-time rate: the slow root within the sub-steps' O(Delta) integration error
    rate = -np.log(measured[-1] / measured[24]) / (50 * DT)
    assert abs(rate / -l2 - 1.0) < 0.03, (rate, l2, n)  # Euler: relative rate error ~ |lambda| Delta / 2
    t = DT * np.arange(1, 76)
    continuous = 0.2 * (l1 * np.exp(l2 * t) - l2 * np.exp(l1 * t)) / (l1 - l2)
    np.testing.assert_allclose(measured, continuous, rtol=0.2)


def test_opposite_innovation_sign_diverges():
    """The innovation sign: with -alpha the error grows instead (the sign in the module docstring is right)."""
    T = sinusoid_texture(0)
    u = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    good, _, _ = run(DenseDepthObserver(CAM, alpha=200.0), T, u, 25, 0.9)
    bad, _, _ = run(DenseDepthObserver(CAM, alpha=-200.0), T, u, 25, 0.9)
    assert good[-1][INNER].mean() < 0.5 * good[0][INNER].mean()
    assert bad[-1][INNER].mean() > 2.0 * bad[0][INNER].mean()


def test_observability_matrix_is_the_quadratic_form_of_sigma():
    """mean sigma(v)^2 = v^T M v for any v; and a translation along the optical axis of a centred symmetric image
    is less informative than a lateral one."""
    Y, _ = render_plane(np.eye(4), sinusoid_texture(4))
    gx, gy = image_gradient(Y, CAM)
    M = observability_matrix(gx, gy, CAM)
    rng = np.random.default_rng(0)
    for _ in range(4):
        v = rng.normal(size=3)
        sig = observability_map(gx, gy, CAM, v)
        assert np.isclose(np.mean(sig**2), v @ M @ v, rtol=1e-10)
    assert M[2, 2] < min(M[0, 0], M[1, 1])


def test_substeps_follow_the_stability_bound():
    """The CFL part: the flow in pixels per sub-step stays under the Courant number; a faster motion or a larger
    diffusion gain needs more sub-steps."""
    Y, _ = render_plane(np.eye(4), sinusoid_texture(0))
    obs = DenseDepthObserver(CAM, k=0.0, courant=0.8)
    obs.reset(Y, 1.0)
    u = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    n = substeps(obs, u, DT)
    flow_px = 1.25 * 1.0 * 0.5 * CAM.fx * DT  # |c_u| dt at 1.25 times the estimate
    assert flow_px / n <= 0.8 + 1e-9
    assert substeps(obs, 4 * u, DT) > n
    diffusive = DenseDepthObserver(CAM, k=0.5)
    diffusive.reset(Y, 1.0)
    assert substeps(diffusive, u, DT) > n


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="camera"):
        DenseDepthObserver("cam")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="courant"):
        DenseDepthObserver(CAM, courant=1.5)
    with pytest.raises(ValueError, match="zeta_bounds"):
        DenseDepthObserver(CAM, zeta_bounds=(1.0, 0.5))
    obs = DenseDepthObserver(CAM)
    with pytest.raises(RuntimeError, match="reset"):
        obs.update(np.zeros((84, 84)), np.zeros(6), DT)
    with pytest.raises(ValueError, match="Y"):
        obs.reset(np.zeros((10, 10)), 1.0)
    with pytest.raises(ValueError, match="zeta0"):
        obs.reset(np.zeros((84, 84)), -1.0)
    obs.reset(np.zeros((84, 84)), 1.0)
    with pytest.raises(ValueError, match="twist"):
        obs.update(np.zeros((84, 84)), np.zeros(5), DT)
    with pytest.raises(ValueError, match="dt"):
        obs.update(np.zeros((84, 84)), np.zeros(6), 0.0)


def test_rendered_textured_plane_converges_under_two_percent():
    """The same on a plane rendered by the simulator (TinyRenderer, 8-bit grey levels, nearest-texel lookup; the
    texture of DenseDepth's scene): fronto-parallel at 1 m, 0.1 m/s sideways, estimate started 40 % low; the mean
    relative error 3 pixels inside the border falls under 2 % within 4 s."""
    from vsenvs.envs.dense_depth import scene_texture
    from vsenvs.geometry import homogeneous
    from vsenvs.sim import Simulation

    camera = PinholeCamera.default().scaled(84, 84)
    sim = Simulation()
    try:
        sim.add_textured_plane("plane", homogeneous(np.eye(3), np.array([0.0, 0.0, 1.0])), size=(3.0, 3.0),
                               texture=scene_texture(3.0, 0))
        wMc = np.eye(4)
        I, Z = sim.render_luminance(camera, wMc)
        obs = DenseDepthObserver(camera)
        obs.reset(I / 255.0, 0.6)
        u = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
        errors = []
        for _ in range(100):
            wMc = integrate_pose(wMc, u, DT)
            I, Z = sim.render_luminance(camera, wMc)
            obs.update(I / 255.0, u, DT)
            errors.append(np.abs(obs.zeta * Z - 1.0)[3:-3, 3:-3].mean())
    finally:
        sim.close()
    assert errors[0] > 0.3
    assert errors[-1] < 0.02, errors[-1]
    assert np.all(np.diff(errors[:60]) < 0.0)  # a monotone decay while the error is large


def _integrate_by_hand(yhat, zhat, Y0, Y1, gx0, gy0, gx1, gy1, xs, ys, fx, fy, v, w, dt, n, h, alpha, k, sigma_m,
                       zmin, zmax):
    """The observer's sub-steps written pixel by pixel in plain Python (module docstring: upwind transport, 5-point
    Laplacian, zero-gradient borders, the mid-interval gradient), the reference of the compiled kernel."""
    H, W = zhat.shape
    delta = dt / n
    ya, za = yhat.copy(), zhat.copy()
    for step in range(n):
        t0 = step / n
        yb, zb = np.empty_like(ya), np.empty_like(za)
        for i in range(H):
            for j in range(W):
                x, y = xs[j], ys[i]
                psi_x, psi_y = x * v[2] - v[0], y * v[2] - v[1]
                th_x = x * y * w[0] - (1.0 + x * x) * w[1] + y * w[2]
                th_y = (1.0 + y * y) * w[0] - x * y * w[1] - x * w[2]
                gx, gy = 0.5 * (gx0[i, j] + gx1[i, j]), 0.5 * (gy0[i, j] + gy1[i, j])
                sv = gx * psi_x + gy * psi_y
                q = k * sigma_m / (abs(sv) + sigma_m) if k > 0.0 else 0.0
                z = za[i, j]
                eY = ya[i, j] - (Y0[i, j] + t0 * (Y1[i, j] - Y0[i, j]))
                yb[i, j] = ya[i, j] + delta * (-(z * sv + (gx * th_x + gy * th_y)) - h * eY)
                fxn, fyn = z * psi_x + th_x, z * psi_y + th_y
                zl, zr = za[i, max(j - 1, 0)], za[i, min(j + 1, W - 1)]
                zu, zd = za[max(i - 1, 0), j], za[min(i + 1, H - 1), j]
                dzu = z - zl if fxn > 0.0 else zr - z
                dzv = z - zu if fyn > 0.0 else zd - z
                transport = -(fxn * fx * dzu + fyn * fy * dzv)
                source = z * (z * v[2] + (y * w[0] - x * w[1]))
                lap = fx * fx * (zl + zr - 2.0 * z) + fy * fy * (zu + zd - 2.0 * z)
                zb[i, j] = min(max(z + delta * (transport + source + alpha * sv * eY + q * lap), zmin), zmax)
        ya, za = yb, zb
    return ya, za


@pytest.mark.parametrize("n", [1, 2, 3])
def test_compiled_substeps_equal_the_pixel_by_pixel_update_bit_for_bit(n):
    # the kernel's interior columns run as a vectorised loop: every pixel must still get exactly the operations of
    # the scalar update (upwind branches both ways, clamps at both bounds, the border columns and rows)
    from vsenvs.estimators.dense import _integrate

    rng = np.random.default_rng(n)
    H, W = 9, 12
    Y0, Y1, gx0, gy0, gx1, gy1 = (rng.random((H, W)) for _ in range(6))
    yhat = rng.random((H, W))
    zhat = rng.random((H, W)) * 2.0
    zhat[0, 0], zhat[4, 5] = 0.06, 49.0  # near both bounds
    xs, ys = np.linspace(-0.4, 0.4, W), np.linspace(-0.3, 0.3, H)
    v, w = np.array([0.3, -0.2, 0.4]), np.array([0.2, -0.5, 0.3])
    args = (Y0, Y1, gx0, gy0, gx1, gy1, xs, ys, 30.0, 28.0, v, w, 0.04, n, 10.0, 200.0, 0.02, 0.02, 0.05, 50.0)
    ya, za = _integrate_by_hand(yhat, zhat, *args)
    y1, z1 = yhat.copy(), zhat.copy()
    _integrate(y1, z1, *args, np.empty((H, W)), np.empty((H, W)))
    assert np.array_equal(y1, ya) and np.array_equal(z1, za)
