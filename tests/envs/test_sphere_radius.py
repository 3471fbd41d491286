"""SphereRadius-v0: checkers, determinism, and the physics of the radius observer against ground truth."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401  (registers the ids)
from vsenvs.camera import PinholeCamera
from vsenvs.envs import observers
from vsenvs.envs.measure import ellipse_from_mask
from vsenvs.envs.sphere_radius import ellipse_in_image, perturb_ellipse
from vsenvs.features import project_sphere
from vsenvs.sim import RENDERERS

ENV_ID = "vsenvs/SphereRadius-v0"
CENTER = [0.06, -0.02, 0.6]
RADIUS = 0.04


def _action(env, u) -> np.ndarray:
    return env.unwrapped.twist_to_action(np.asarray(u, dtype=np.float64))


def _critically_damped_x(ratio: float) -> float:
    """x > 0 with (1 + x) exp(-x) = ratio, for 0 < ratio < 1 (bisection; the left side decreases in x)."""
    lo, hi = 0.0, 50.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if (1.0 + mid) * np.exp(-mid) > ratio:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def test_reset_geometry_and_info() -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={"center": CENTER, "radius": RADIUS, "initial_estimate": 1.0 / RADIUS})
    # s = p0 / R exactly, chi = 1/R, and the observer's depth of the centre s_z R-hat is the true one.
    np.testing.assert_allclose(info["features"], np.array(CENTER) / RADIUS, rtol=1e-10)
    np.testing.assert_allclose(info["true_value"], [1.0 / RADIUS])
    assert info["estimation_error"] == pytest.approx(0.0, abs=1e-12)
    assert info["depths"] == pytest.approx([CENTER[2]])
    assert info["centroid_depth"] == pytest.approx(CENTER[2], rel=1e-10)
    # The measured centroid is the centre of the exact image ellipse (not the projection of the centre).
    ellipse = project_sphere(np.array(CENTER), RADIUS).s
    np.testing.assert_allclose(info["centroid"], ellipse[:2], rtol=1e-12)
    assert abs(info["centroid"][0] - CENTER[0] / CENTER[2]) > 1e-4
    env.close()


def test_initial_estimate_is_drawn_as_in_point_depth() -> None:
    env = gym.make(ENV_ID, robot="free")
    factors = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        factors.append(info["estimate"][0] / info["true_value"][0])
        assert 0.03 - 1e-12 <= 1.0 / info["true_value"][0] <= 0.06 + 1e-12
        assert 0.5 <= info["depths"][0] <= 1.0
    f = np.abs(np.log(factors))
    assert np.all(f >= np.log(1.25) - 1e-12) and np.all(f <= np.log(2.0) + 1e-12)
    assert 0 < np.sum(np.array(factors) > 1.0) < 40
    env.close()


def test_pure_rotation_leaves_the_error_unchanged_and_sigma_zero() -> None:
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={"center": CENTER, "radius": RADIUS, "initial_estimate": 0.5 / RADIUS})
    e0 = info["estimation_error"]
    assert e0 == pytest.approx(0.5)
    for _ in range(25):
        _, _, term, _, info = env.step(_action(env, [0, 0, 0, 0.05, -0.1, 0.2]))
        assert not term
        assert info["sigma_min"] == 0.0
    assert info["estimation_error"] == pytest.approx(e0, rel=1e-12)
    # The camera did rotate: the sphere moved in the image.
    assert np.linalg.norm(info["centroid"] - project_sphere(np.array(CENTER), RADIUS).s[:2]) > 0.05
    env.close()


@pytest.mark.parametrize("v", [[0.1, 0.0, 0.0], [0.0, 0.06, -0.08]])
def test_translation_decays_the_error_at_the_assigned_rate(v: list[float]) -> None:
    """chi_tilde(t) = chi_tilde(0) (1 + w_n t) exp(-w_n t), w_n = sqrt(alpha) |v| (docs/maths.md#gain-assignment; exact
    for the sphere at constant velocity since Omega = -v^T is constant)."""
    env = gym.make(ENV_ID, robot="free")
    _, info = env.reset(seed=0, options={"center": CENTER, "radius": RADIUS, "initial_estimate": 1.5 / RADIUS})
    e0 = info["estimation_error"]
    times, errors = [], []
    for _ in range(80):
        _, _, term, _, info = env.step(_action(env, [*v, 0, 0, 0]))
        times.append(info["time"])
        errors.append(info["estimation_error"])
        assert info["sigma_min"] == pytest.approx(float(np.dot(v, v)), rel=1e-12)
        if term:
            break
    assert info["is_success"] and info["estimation_error"] < env.unwrapped.estimation_tolerance
    wn_design = np.sqrt(observers.DEFAULT_SPHERE_ALPHA) * np.linalg.norm(v)
    wn = [_critically_damped_x(e / e0) / t for t, e in zip(times, errors) if 0.005 < e / e0 < 0.9]
    assert len(wn) >= 10
    assert np.median(wn) == pytest.approx(wn_design, rel=0.15)
    # It is in fact the exact response: every sample within 1 % of the design rate.
    np.testing.assert_allclose(wn, wn_design, rtol=0.01)
    env.close()


def test_observability_is_the_squared_speed() -> None:
    env = gym.make(ENV_ID, robot="free")
    env.reset(seed=3)
    v = np.array([0.03, -0.04, 0.05])
    sigma, grad = env.unwrapped.observability(v)
    assert sigma == pytest.approx(float(v @ v), rel=1e-12)
    np.testing.assert_allclose(grad, 2.0 * v, rtol=1e-12)
    env.close()


def test_ellipse_in_image_is_the_bounding_box_test() -> None:
    cam = PinholeCamera.default()
    ellipse = project_sphere(np.array([0.0, 0.0, 0.6]), 0.05).s
    assert ellipse_in_image(ellipse, cam, 2.0)
    # Move the ellipse right until its rightmost point (xg + 2 sqrt(n20)) is 1 px from the border.
    right = (cam.width - 0.5 - 1.0 - cam.cx) / cam.fx
    shifted = ellipse.copy()
    shifted[0] = right - 2.0 * np.sqrt(ellipse[2])
    assert ellipse_in_image(shifted, cam, 0.5)
    assert not ellipse_in_image(shifted, cam, 2.0)


def test_compiled_sphere_measurement_equals_the_feature_functions() -> None:
    """The step's closed-form ellipse is the conic's (project_sphere), its visibility the bounding-box test and its
    s the recovery of sphere_feature_from_ellipse, including behind-the-camera spheres and degenerate ellipses."""
    from vsenvs.envs.sphere_radius import _ellipse_measure, _sphere_view
    from vsenvs.features import sphere_feature_from_ellipse
    from vsenvs.geometry import exp_se3

    rng = np.random.default_rng(4)
    camera = PinholeCamera.default().scaled(width=160, height=120)
    bounds = (camera.focal, camera.principal_point, -0.5 + 2.0, camera.width - 2.5, camera.height - 2.5)
    seen = 0
    for _ in range(300):
        wMc = exp_se3(rng.normal(0.0, 0.4, 6))
        c = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.2, 1.2)])
        R = rng.uniform(0.02, 0.1)
        wC = wMc[:3, :3] @ c + wMc[:3, 3]
        c_k, ellipse, in_front = _sphere_view(wC, wMc, R)
        np.testing.assert_allclose(c_k, c, atol=1e-13)
        assert in_front == (c[2] > R)
        if not in_front:
            assert np.all(np.isnan(ellipse))
            continue
        np.testing.assert_allclose(ellipse, project_sphere(c, R).s, rtol=1e-11, atol=1e-14)
        visible, ok, s = _ellipse_measure(ellipse, *bounds)
        assert ok and visible == ellipse_in_image(ellipse, camera, 2.0)
        np.testing.assert_allclose(s, sphere_feature_from_ellipse(ellipse), rtol=1e-13)
        np.testing.assert_allclose(s, c / R, rtol=1e-9)
        seen += visible
    assert seen > 20
    for bad in ([0.1, 0.0, -1e-3, 0.0, 1e-3], [0.0, 0.1, 1e-3, 2e-3, 1e-3]):  # not positive definite
        with pytest.raises(ValueError):
            sphere_feature_from_ellipse(np.array(bad))
        assert not _ellipse_measure(np.array(bad), *bounds)[1]


def test_perturbed_ellipse_has_the_stated_pixel_noise() -> None:
    cam = PinholeCamera.default()
    ellipse = project_sphere(np.array([0.1, -0.05, 0.7]), 0.05).s
    rng = np.random.default_rng(0)
    sigma = 0.8

    def semi_axis_matrix(e: np.ndarray) -> np.ndarray:
        F = np.diag([cam.fx, cam.fy])
        w, V = np.linalg.eigh(4.0 * F @ np.array([[e[2], e[3]], [e[3], e[4]]]) @ F)
        return (V * np.sqrt(w)) @ V.T

    samples = np.array([perturb_ellipse(ellipse, cam, sigma, rng) for _ in range(4000)])
    centres = cam.normalized_to_pixel(samples[:, :2]) - cam.normalized_to_pixel(ellipse[:2])
    np.testing.assert_allclose(centres.std(axis=0), sigma, rtol=0.05)
    np.testing.assert_allclose(centres.mean(axis=0), 0.0, atol=0.05)
    # Along any direction e the semi-axis matrix moves by e^T W e ~ N(0, sigma^2): the contour moves by sigma px.
    S0 = semi_axis_matrix(ellipse)
    dS = np.array([semi_axis_matrix(e) for e in samples]) - S0
    for e in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 1.0]) / np.sqrt(2.0)):
        radial = np.einsum("i,kij,j->k", e, dS, e)
        assert radial.std() == pytest.approx(sigma, rel=0.05)
        assert abs(radial.mean()) < 0.05


def test_mask_moments_are_unbiased_without_the_pixel_area_term() -> None:
    """Pixel-centre sums estimate a randomly placed region's moments without bias; the 1/12 px^2 term is the
    moment of the pixel squares and adds a bias of that size."""
    cam = PinholeCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=64, height=64)
    rng = np.random.default_rng(0)
    v, u = np.mgrid[0:64, 0:64]
    errors = {False: [], True: []}
    for _ in range(300):
        a1 = rng.uniform(3.0, 12.0)
        a2 = rng.uniform(0.5, 1.0) * a1
        c, th = rng.uniform(28.0, 36.0, size=2), rng.uniform(0.0, np.pi)
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        q = np.stack([u - c[0], v - c[1]], axis=-1) @ R
        mask = ((q[..., 0] / a1) ** 2 + (q[..., 1] / a2) ** 2 <= 1.0).astype(np.uint8) * 255
        N = R @ np.diag([a1 * a1, a2 * a2]) @ R.T / 4.0
        for disc in (False, True):
            e = ellipse_from_mask(mask, cam, discretisation=disc)
            errors[disc].append([e[2] - N[0, 0], e[4] - N[1, 1]])
    plain, corrected = np.array(errors[False]), np.array(errors[True])
    stderr = plain.std(axis=0) / np.sqrt(len(plain))
    assert np.all(np.abs(plain.mean(axis=0)) < 3.0 * stderr + 0.01)
    np.testing.assert_allclose(corrected.mean(axis=0) - plain.mean(axis=0), 1.0 / 12.0, rtol=1e-9)


def _image_vs_projection(seeds: range, renderer: str = "pybullet") -> list[tuple[dict, dict]]:
    env_p = gym.make(ENV_ID, robot="free", measurement="projection")
    env_i = gym.make(ENV_ID, robot="free", measurement="image", renderer=renderer)
    pairs = []
    for seed in seeds:
        _, ip = env_p.reset(seed=seed)
        _, ii = env_i.reset(seed=seed)
        for _ in range(3):
            a = np.array([0.3, -0.2, 0.1, 0.05, -0.05, 0.1], dtype=np.float32)
            _, _, _, _, ip = env_p.step(a)
            _, _, _, _, ii = env_i.step(a)
        pairs.append((ip, ii))
    env_p.close()
    env_i.close()
    return pairs


@pytest.mark.parametrize("renderer", RENDERERS)
def test_image_and_projection_centroids_agree_within_a_pixel(renderer: str) -> None:
    cam = PinholeCamera.default()
    for ip, ii in _image_vs_projection(range(4), renderer):
        assert ii["visible"] and ip["visible"]
        gap = np.linalg.norm(cam.normalized_to_pixel(ip["centroid"]) - cam.normalized_to_pixel(ii["centroid"]))
        assert gap < 1.0
        # The direction of s (the centre's line of sight) agrees to well under a pixel's angle too.
        dp, di = ip["features"] / np.linalg.norm(ip["features"]), ii["features"] / np.linalg.norm(ii["features"])
        assert np.arccos(min(1.0, float(dp @ di))) < 1.0 / cam.fx


def test_image_size_is_within_the_renderer_tessellation() -> None:
    """The sphere is drawn as a geodesic mesh whose outline is within 0.1 % of the sphere's in every view: |s|
    measured from the image agrees with the projection to the pixel quantisation of the blob (under 1 %); the ray
    caster draws the sphere itself."""
    for ip, ii in _image_vs_projection(range(4)) + _image_vs_projection(range(4), "raycast"):
        ratio = np.linalg.norm(ii["features"]) / np.linalg.norm(ip["features"])
        assert abs(ratio - 1.0) < 0.01


@pytest.mark.parametrize("renderer", RENDERERS)
def test_image_and_projection_ellipse_axes_agree_within_a_pixel(renderer: str) -> None:
    cam = PinholeCamera.default()
    F = np.diag([cam.fx, cam.fy])
    for ip, ii in _image_vs_projection(range(4), renderer):
        axes = [2.0 * np.sqrt(np.linalg.eigvalsh(F @ np.array([[e[2], e[3]], [e[3], e[4]]]) @ F))
                for e in (ip["ellipse"], ii["ellipse"])]
        assert np.max(np.abs(axes[0] - axes[1])) < 1.0


def test_losing_the_sphere_terminates_with_failure() -> None:
    env = gym.make(ENV_ID, robot="free", max_angular_velocity=2.0)
    env.reset(seed=0)
    for _ in range(50):
        _, _, term, _, info = env.step(np.array([0, 0, 0, 0, 1.0, 0], dtype=np.float32))
        if term:
            break
    assert term and not info["visible"] and not info["is_success"]
    assert info["reward_terms"]["visibility"] == -env.unwrapped.reward_weights["visibility"] == -50.0
    assert info["sigma_min"] == 0.0
    env.close()


def test_panda_smoke_run() -> None:
    env = gym.make(ENV_ID, robot="panda", measurement="image")
    _, info = env.reset(seed=2)
    for _ in range(15):
        obs, _, term, _, info = env.step(_action(env, [0.05, 0.05, 0.0, 0.0, 0.0, 0.0]))
        assert env.observation_space.contains(obs)
        assert not term
    # The arm realises the commanded translation (to its tracking accuracy) and the error has started to fall.
    np.testing.assert_allclose(info["camera_velocity"][:3], [0.05, 0.05, 0.0], atol=2e-3)
    assert info["visible"] and info["sigma_min"] > 0.004
    env.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"obs_mode": "depth"}, "'features', 'rgb', 'rgb\\+features'"),
    ({"measurement": "lidar"}, "'projection', 'image'"),
    ({"observer_gain": -1.0}, "observer_gain"),
])
def test_bad_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, robot="free", **kwargs)


@pytest.mark.parametrize("options, match", [
    ({"radius": -0.01}, r"options\['radius'\]"),
    ({"center": [0.0, 0.0, -1.0]}, r"options\['center'\]"),
    ({"center": [0.0, 0.0, 0.03], "radius": 0.05}, r"options\['center'\]"),
    ({"center": [0.0, 0.5]}, r"options\['center'\]"),
    ({"initial_estimate": -3.0}, r"options\['initial_estimate'\]"),
    ({"initial_estimate": [1.0, 2.0]}, r"options\['initial_estimate'\]"),
    ({"centre": [0.0, 0.0, 0.5]}, "'centre'.*accepted: 'center', 'radius', 'initial_estimate'"),
])
def test_bad_options_name_the_option(options: dict, match: str) -> None:
    env = gym.make(ENV_ID, robot="free")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    env.close()
