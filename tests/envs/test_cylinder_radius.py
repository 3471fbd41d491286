"""CylinderRadius-v0: checkers, determinism, limb-line recovery, and the physics of the radius observer."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.camera import PinholeCamera
from vsenvs.envs import observers
from vsenvs.envs.cylinder_radius import cylinder_from_limb_lines, perturb_lines
from vsenvs.envs.measure import fit_image_line, line_chord, mask_edge_points
from vsenvs.features import cylinder_feature, cylinder_limb_lines
from vsenvs.sim import RENDERERS

ENV_ID = "vsenvs/CylinderRadius-v0"
POINT = [0.02, 0.01, 0.6]
AXIS = np.array([1.0, 0.2, 0.05]) / np.linalg.norm([1.0, 0.2, 0.05])
RADIUS = 0.03
OPTIONS = {"point": POINT, "axis": AXIS, "radius": RADIUS}


def _action(env, u) -> np.ndarray:
    return env.unwrapped.twist_to_action(np.asarray(u, dtype=np.float64))


def _perpendicular(a: np.ndarray, speed: float) -> np.ndarray:
    v = np.cross(a, [0.0, 0.0, 1.0])
    return speed * v / np.linalg.norm(v)


def _line_distance_px(cam: PinholeCamera, line: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    xy = cam.pixel_to_normalized(points_px)
    return np.abs(xy @ np.array([np.cos(line[1]), np.sin(line[1])]) - line[0]) * cam.fx


def test_limb_lines_give_back_the_feature_and_the_axis() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        X0 = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.4, 1.5)])
        R = rng.uniform(0.01, 0.05)
        if np.linalg.norm(X0 - a * (a @ X0)) < 2.0 * R:
            continue
        lines = cylinder_limb_lines(X0, a, R)
        s, a_hat = cylinder_from_limb_lines(lines, X0, a)
        np.testing.assert_allclose(s, cylinder_feature(X0, a, R), atol=1e-9 * np.linalg.norm(s))
        np.testing.assert_allclose(a_hat, a, atol=1e-10)
        # The same lines written (-rho, theta + pi), in the other order, and the axis hint reversed.
        other = np.array([-lines[2], lines[3] + np.pi, -lines[0], lines[1] - np.pi])
        s2, a2 = cylinder_from_limb_lines(other, X0, -a)
        np.testing.assert_allclose(s2, s, atol=1e-9 * np.linalg.norm(s))
        np.testing.assert_allclose(a2, -a, atol=1e-10)


def _limbs_in_view_reference(lines, X, a, R, cam, margin, min_length, half, n_cap=24) -> bool:
    """The visibility rule of the env written with numpy and the camera's own conversions."""
    for k in range(2):
        chord = line_chord(lines[2 * k], lines[2 * k + 1], cam, margin)
        if chord is None or np.hypot(*(chord[1] - chord[0])) < min_length:
            return False
        rays = np.column_stack([cam.pixel_to_normalized(chord), np.ones(2)])
        for r in rays:
            # closest approach of the ray lambda r and the axis X + t a
            lam, t = np.linalg.solve(np.array([[r @ r, -(r @ a)], [-(r @ a), 1.0]]), np.array([r @ X, -(a @ X)]))
            if lam <= 0.0 or abs(t) >= half:
                return False
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    phi = np.linspace(0.0, 2.0 * np.pi, n_cap, endpoint=False)
    circle = R * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), np.cross(a, e1)))
    for sign in (-1.0, 1.0):
        P = X + sign * half * a + circle
        P = P[P[:, 2] > 0.0]
        if P.size and np.any(cam.in_image(cam.project(P).pixels)):
            return False
    return True


def test_compiled_limb_visibility_and_feature_equal_the_numpy_references() -> None:
    from vsenvs.envs.cylinder_radius import _CAP_COS, _CAP_SIN, CYLINDER_LENGTH, _feature_from_lines, _limbs_in_view

    rng = np.random.default_rng(3)
    cam = PinholeCamera.default().scaled(width=160, height=120)
    counts = [0, 0]
    for _ in range(400):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        X = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(0.2, 1.5)])
        R = rng.uniform(0.01, 0.08)
        if np.linalg.norm(X - a * (a @ X)) < 1.5 * R:
            continue
        lines = cylinder_limb_lines(X, a, R)
        half = rng.choice([0.5 * CYLINDER_LENGTH, 0.3])  # short cylinders bring the caps into view
        got = _limbs_in_view(lines, X, a, R, cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, 2.0, 40.0,
                             half, _CAP_COS, _CAP_SIN)
        assert got == _limbs_in_view_reference(lines, X, a, R, cam, 2.0, 40.0, half)
        counts[got] += 1
        status, s, a_hat = _feature_from_lines(lines, X, a)
        n = [np.array([np.cos(th), np.sin(th), -rho]) for rho, th in (lines[:2], lines[2:])]
        n = [m / np.linalg.norm(m) * (1.0 if m @ X >= 0.0 else -1.0) for m in n]
        assert status == 0
        np.testing.assert_allclose(s, np.linalg.solve(np.vstack([n[0], n[1], a_hat]), [1.0, 1.0, 0.0]), rtol=1e-12)
    assert min(counts) > 20  # both outcomes exercised
    same = np.array([0.1, 0.3, 0.1, 0.3])
    assert _feature_from_lines(same, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))[0] == 1
    with pytest.raises(ValueError, match="distinct"):
        cylinder_from_limb_lines(same, [0.0, 0.0, 1.0])


def test_reset_geometry_and_info() -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={**OPTIONS, "initial_estimate": 1.0 / RADIUS})
    s_true = cylinder_feature(np.array(POINT), AXIS, RADIUS)
    np.testing.assert_allclose(info["features"][:3], s_true, rtol=1e-9)
    np.testing.assert_allclose(info["features"][3:], AXIS, atol=1e-12)
    np.testing.assert_allclose(info["axis"], AXIS, atol=1e-12)
    assert info["estimation_error"] == pytest.approx(0.0, abs=1e-12)
    p0 = s_true * RADIUS
    assert info["depths"] == pytest.approx([p0[2]])
    assert info["centroid_depth"] == pytest.approx(p0[2], rel=1e-9)
    np.testing.assert_allclose(info["centroid"], p0[:2] / p0[2], rtol=1e-9)
    np.testing.assert_allclose(info["lines"], cylinder_limb_lines(np.array(POINT), AXIS, RADIUS), atol=1e-12)
    env.close()


def test_pure_rotation_leaves_the_error_unchanged_and_sigma_zero() -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={**OPTIONS, "initial_estimate": 0.5 / RADIUS})
    e0 = info["estimation_error"]
    assert e0 == pytest.approx(0.5)
    for _ in range(25):
        _, _, term, _, info = env.step(_action(env, [0, 0, 0, 0.05, -0.08, 0.2]))
        assert not term
        assert info["sigma_min"] == pytest.approx(0.0, abs=1e-15)
    assert info["estimation_error"] == pytest.approx(e0, rel=1e-12)
    assert np.degrees(np.arccos(info["axis"] @ AXIS)) > 10.0  # the camera did turn
    env.close()


def test_translation_along_the_axis_is_unobservable() -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={**OPTIONS, "initial_estimate": 1.6 / RADIUS})
    e0 = info["estimation_error"]
    for _ in range(25):
        _, _, term, _, info = env.step(_action(env, [*(0.1 * AXIS), 0, 0, 0]))
        assert not term
        assert info["sigma_min"] == pytest.approx(0.0, abs=1e-14)
    assert info["estimation_error"] == pytest.approx(e0, rel=1e-9)
    env.close()


def test_perpendicular_translation_decays_the_error_at_the_assigned_rate() -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={**OPTIONS, "initial_estimate": 0.6 / RADIUS})
    e0 = info["estimation_error"]
    v = _perpendicular(AXIS, 0.1)
    wn = np.sqrt(observers.DEFAULT_CYLINDER_ALPHA) * 0.1
    for _ in range(80):
        _, _, term, _, info = env.step(_action(env, [*v, 0, 0, 0]))
        t = info["time"]
        assert info["sigma_min"] == pytest.approx(0.01, rel=1e-9)
        # chi_tilde(t) = chi_tilde(0) (1 + w_n t) exp(-w_n t): Omega = -v^T (I - a a^T) is constant.
        assert info["estimation_error"] == pytest.approx(e0 * (1.0 + wn * t) * np.exp(-wn * t), rel=0.01, abs=1e-6)
        if term:
            break
    assert info["is_success"] and info["estimation_error"] < env.unwrapped.estimation_tolerance
    assert info["time"] < 1.4
    env.close()


def test_observability_is_the_perpendicular_speed() -> None:
    env = gym.make(ENV_ID, robot="free")
    env.reset(seed=0, options=OPTIONS)
    v = np.array([0.03, -0.04, 0.05])
    sigma, grad = env.unwrapped.observability(v)
    P = np.eye(3) - np.outer(AXIS, AXIS)
    assert sigma == pytest.approx(float(v @ P @ v), rel=1e-9)
    np.testing.assert_allclose(grad, 2.0 * P @ v, rtol=1e-9, atol=1e-15)
    env.close()


@pytest.mark.parametrize("options", [
    {"point": [0.12, 0.0, 1.6], "axis": [0.0, 0.0, 1.0], "radius": 0.03},  # looking along it: a cap in view
    {"point": [1.6, 0.0, 0.6], "axis": [1.0, 0.0, 0.0], "radius": 0.03},  # its lines cross the image, not it
    {"point": [0.0, 2.0, 0.6], "axis": [1.0, 0.0, 0.0], "radius": 0.03},  # out of the image
])
def test_cylinders_out_of_view_are_not_visible(options: dict) -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options=options)
    assert not info["visible"] and info["sigma_min"] == 0.0
    _, _, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert term and not info["is_success"]
    env.close()


def test_edge_midpoints_locate_straight_edges_without_bias() -> None:
    """Midpoints of inside/outside pixel pairs are centred on the edge for every direction (on average over
    sub-pixel offsets for an axis-aligned edge, on each edge otherwise); the boundary pixel centres (a plain
    contour) sit max(|cos|, |sin|)/2 px inside it."""
    cam = PinholeCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=160, height=160)
    v, u = np.mgrid[0:160, 0:160]
    for angle_deg in (0.0, 7.0, 23.0, 38.0, 61.0, 90.0, 133.0):
        n = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
        errors, inside = [], []
        for offset in (np.arange(12) + 0.5) / 12.0:  # sub-pixel positions of the edge, evenly spread
            rho = 80.0 * (n[0] + n[1]) + offset
            mask = ((u * n[0] + v * n[1]) <= rho).astype(np.uint8) * 255
            r, th = fit_image_line(mask_edge_points(mask, margin=3.0), cam)
            sign = np.sign(np.cos(th - np.radians(angle_deg)))
            np.testing.assert_allclose(sign * np.array([np.cos(th), np.sin(th)]), n, atol=1e-3)
            errors.append(sign * r - rho)
            contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            c = np.vstack([k.reshape(-1, 2) for k in contours]).astype(np.float64)
            c = c[(c.min(axis=1) > 3) & (c.max(axis=1) < 156)]
            inside.append(np.mean(rho - c @ n))
        errors = np.array(errors)
        assert abs(errors.mean()) < 0.02
        assert np.max(np.abs(errors)) <= 0.5 + 1e-9
        if angle_deg % 90.0:
            assert np.max(np.abs(errors)) < 0.03
        assert np.mean(inside) == pytest.approx(max(abs(n[0]), abs(n[1])) / 2.0, abs=0.03)


def test_perturbed_lines_move_their_end_points_by_the_pixel_noise() -> None:
    cam = PinholeCamera.default()
    lines = cylinder_limb_lines(np.array(POINT), AXIS, RADIUS)
    rng = np.random.default_rng(1)
    sigma = 0.7
    dist = {0: [], 1: []}
    for _ in range(3000):
        noisy = perturb_lines(lines, cam, sigma, rng)
        for k in range(2):
            chord = line_chord(lines[2 * k], lines[2 * k + 1], cam)
            n = np.array([np.cos(noisy[2 * k + 1]), np.sin(noisy[2 * k + 1])])
            dist[k].append((cam.pixel_to_normalized(chord) @ n - noisy[2 * k]) * cam.fx)
    for k in range(2):
        d = np.array(dist[k])
        # The perpendicular component of the 2-D end-point noise: std sigma, zero mean, at both ends.
        np.testing.assert_allclose(np.sqrt(np.mean(d * d, axis=0)), sigma, rtol=0.04)
        np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=0.05)


@pytest.mark.parametrize("renderer", RENDERERS)
def test_image_and_projection_limb_lines_agree_within_a_pixel(renderer: str) -> None:
    env_p = gym.make(ENV_ID, robot="free", measurement="projection")
    env_i = gym.make(ENV_ID, robot="free", measurement="image", renderer=renderer)
    cam = env_p.unwrapped.camera
    for seed in range(3):
        _, ip = env_p.reset(seed=seed)
        _, ii = env_i.reset(seed=seed)
        a = np.array([0.3, -0.2, 0.1, 0.05, -0.05, 0.1], dtype=np.float32)
        _, _, _, _, ip = env_p.step(a)
        _, _, _, _, ii = env_i.step(a)
        assert ii["visible"] and ip["visible"]
        for k in range(2):
            chord = line_chord(ip["lines"][2 * k], ip["lines"][2 * k + 1], cam)
            gaps = [np.max(_line_distance_px(cam, ii["lines"][2 * j: 2 * j + 2], chord)) for j in range(2)]
            # The cylinder is drawn as a 58-sided prism whose limbs are within 0.1 % of R from the axis.
            assert min(gaps) < 0.2
        assert np.degrees(np.arccos(min(1.0, ii["features"][3:] @ ip["features"][3:]))) < 0.2
    env_p.close()
    env_i.close()


def test_panda_smoke_run() -> None:
    env = gym.make(ENV_ID, robot="panda")
    _, info = env.reset(seed=3, options=OPTIONS)
    v = _perpendicular(AXIS, 0.05)
    for _ in range(15):
        obs, _, term, _, info = env.step(_action(env, [*v, 0, 0, 0]))
        assert env.observation_space.contains(obs)
        assert not term
    np.testing.assert_allclose(info["camera_velocity"][:3], v, atol=2e-3)
    assert info["visible"] and info["sigma_min"] == pytest.approx(0.0025, rel=0.05)
    env.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"robot": "ur5"}, "'panda', 'free'"),
    ({"control_mode": "torque"}, "'kinematic', 'dynamic'"),
    ({"observer_gain": 0.0}, "observer_gain"),
])
def test_bad_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **{"robot": "free", **kwargs})


@pytest.mark.parametrize("options, match", [
    ({"radius": 0.0}, r"options\['radius'\]"),
    ({"axis": [0.0, 0.0, 0.0]}, r"options\['axis'\]"),
    ({"axis": [1.0, 0.0]}, r"options\['axis'\]"),
    ({"point": [0.01, 0.0, 0.5], "axis": [0.0, 0.0, 1.0], "radius": 0.03}, r"options\['point'\]"),
    ({"point": [np.nan, 0.0, 0.5]}, r"options\['point'\]"),
    ({"initial_estimate": 0.0}, r"options\['initial_estimate'\]"),
    ({"length": 1.0}, "'length'.*accepted: 'point', 'axis', 'radius', 'initial_estimate'"),
])
def test_bad_options_name_the_option(options: dict, match: str) -> None:
    env = gym.make(ENV_ID, robot="free")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    env.close()
