"""The compiled ray caster (``renderer="raycast"``): exact against the analytic geometry, in agreement with
TinyRenderer (the reference) per primitive on seeded poses and per environment, batched, and bad input."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
import pytest

import vsenvs
from vsenvs.camera import PinholeCamera
from vsenvs.geometry import homogeneous, rotation_about
from vsenvs.sim import RENDERERS, Simulation, look_at, render_batch
from vsenvs.sim.raycast import flat_colour
from vsenvs.sim.textures import render_rects

CAM = PinholeCamera.from_fov(160, 120, 60.0)
OFF_CENTRE = PinholeCamera(150.0, 155.0, 70.3, 50.8, 160, 120)
TEX_CAM = PinholeCamera(420.0, 430.0, 95.3, 50.8, 160, 120)
SUITE_COLOURS = [(1.0, 0.0, 0.0), (0.1, 0.3, 0.9), (0.1, 0.6, 0.2), (0.85, 0.85, 0.85), (0.1, 0.1, 0.1),
                 (0.55, 0.55, 0.55), (0.8, 0.8, 0.78), (1 / 3, 2 / 3, 0.5 / 255)]


def both(sim_fn, camera: PinholeCamera, wMc: np.ndarray, luminance: bool = False):
    """(image, depth) of the scene ``sim_fn(sim)`` builds, rendered by TinyRenderer and by the ray caster."""
    out = []
    for renderer in ("pybullet", "raycast"):
        with Simulation(ground=False, renderer=renderer) as sim:
            sim_fn(sim)
            out.append(sim.render_luminance(camera, wMc) if luminance else sim.render(camera, wMc, depth=True))
    return out


def mask_of(rgb: np.ndarray, colour: np.ndarray) -> np.ndarray:
    return np.all(rgb == colour, axis=-1)


def mean_boundary_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Area of the symmetric difference of two masks over the mean of their outline lengths: the mean distance
    between the two outlines, px."""
    lengths = []
    for m in (a, b):
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        lengths.append(sum(cv2.arcLength(c, True) for c in contours))
    return float((a ^ b).sum() / max(np.mean(lengths), 1.0))


def assert_silhouettes_agree(ref: np.ndarray, ray: np.ndarray, colour: np.ndarray) -> None:
    """Same silhouette: IoU >= 0.98, or outlines within 0.5 px on average (small or coarse-hull objects)."""
    a, b = mask_of(ref, colour), mask_of(ray, colour)
    assert a.sum() > 0 and b.sum() > 0
    iou = (a & b).sum() / (a | b).sum()
    assert iou >= 0.98 or mean_boundary_distance(a, b) <= 0.5, (iou, mean_boundary_distance(a, b))


def test_flat_colours_equal_tinyrenderer():
    colours = SUITE_COLOURS + [(k / 40, 1 - k / 40, 0.5) for k in range(41)]
    cam = PinholeCamera.from_fov(36, 36, 60.0)
    wMc = look_at((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    for c in colours:
        (ref, _), (ray, _) = both(lambda s, c=c: s.add_plane("p", np.eye(4), size=(1.0, 1.0), rgba=(*c, 1.0)),
                                  cam, wMc)
        np.testing.assert_array_equal(ref, ray)
        np.testing.assert_array_equal(ray[18, 18], flat_colour(c))


def test_exact_against_the_analytic_geometry():
    # Sphere of radius r at distance D on the optical axis: depth D - r at the centre pixel, outline radius
    # f r / sqrt(D^2 - r^2) (the tangent cone); cylinder seen across: limbs at f R / sqrt(D^2 - R^2).
    cam = PinholeCamera(400.0, 400.0, 100.0, 80.0, 201, 161)
    D, r = 0.8, 0.05
    with Simulation(ground=False, renderer="raycast") as sim:
        sim.add_sphere("s", [0.0, 0.0, D], r)
        rgb, Z = sim.render(cam, np.eye(4), depth=True)
    assert Z[80, 100] == pytest.approx(D - r, abs=1e-12)
    u = np.arange(cam.width) - cam.cx
    rho = 400.0 * r / np.sqrt(D * D - r * r)
    on = mask_of(rgb, flat_colour((0.1, 0.3, 0.9)))[80]
    np.testing.assert_array_equal(on, np.abs(u) <= rho)
    with Simulation(ground=False, renderer="raycast") as sim:
        sim.add_cylinder("c", [0.0, 0.0, D], [0.0, 1.0, 0.0], r, 2.0)
        rgb = sim.render(cam, np.eye(4))
    np.testing.assert_array_equal(mask_of(rgb, flat_colour((0.1, 0.6, 0.2)))[40], np.abs(u) <= rho)
    # A textured plane: exactly the nearest-texel re-projection of the texture through K.
    with Simulation(ground=False, renderer="raycast") as sim:
        plane = sim.add_textured_plane("plane", np.eye(4), seed=2)
        cMo = homogeneous(rotation_about(np.array([1.0, 0.3, 0.0]), np.radians(30.0)), [0.01, -0.02, 0.9])
        I, Z = sim.render_luminance(TEX_CAM, np.linalg.inv(cMo))
    I_true, Z_true, m = plane.render(TEX_CAM, cMo, "nearest")
    assert m.mean() > 0.9
    assert np.mean(I[m] != I_true[m]) < 1e-3  # texel-boundary ties of floating point only
    np.testing.assert_allclose(Z[m], Z_true[m], rtol=1e-12)
    assert np.all(Z[~m] == 10.0) and np.all(I[~m] == 255.0)


def random_pose(rng: np.random.Generator, centre: np.ndarray, distance: float,
                normal: np.ndarray | None = None) -> np.ndarray:
    """A camera at ``distance`` from ``centre`` looking at it from a random direction (within 60 degrees of
    ``normal`` when given)."""
    d = rng.normal(size=3)
    if normal is not None:
        d = d / np.linalg.norm(d) * 0.8 + 1.5 * normal
    eye = centre + distance * d / np.linalg.norm(d)
    up = (0.0, 0.0, 1.0) if abs(d[2]) / np.linalg.norm(d) < 0.95 else (0.0, 1.0, 0.0)
    return look_at(eye, centre + rng.uniform(-0.02, 0.02, 3), up=up)


PLANE_NORMAL = rotation_about("x", 0.4)[:, 2]
PRIMITIVES = {
    "sphere": (lambda s: s.add_sphere("t", [0.0, 0.0, 0.0], 0.05), [(0.1, 0.3, 0.9)]),
    "cylinder": (lambda s: s.add_cylinder("t", [0.0, 0.0, 0.0], [0.3, 0.2, 1.0], 0.03, 0.2), [(0.1, 0.6, 0.2)]),
    "post": (lambda s: s.add_cylinder("t", [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.03, 0.2, rgba=(0.55, 0.55, 0.55, 1),
                                      exact=False), [(0.55, 0.55, 0.55)]),
    "markers": (lambda s: s.add_points("t", [[0.0, 0.0, 0.0], [0.08, 0.0, 0.02]], radius=0.02), [(1.0, 0.0, 0.0)]),
    "plane": (lambda s: s.add_plane("t", homogeneous(rotation_about("x", 0.4), [0.0, 0.0, 0.0]), size=(0.2, 0.15),
                                    polygon=[[-0.05, -0.04], [0.05, -0.04], [0.06, 0.03], [0.0, 0.06], [-0.04, 0.03]],
                                    points=[[0.08, 0.06], [-0.08, -0.06]], point_radius=0.012),
              [(0.85, 0.85, 0.85), (0.1, 0.1, 0.1), (1.0, 0.0, 0.0)]),
}


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_primitive_silhouettes_and_depth_agree_with_tinyrenderer(name):
    build, colours = PRIMITIVES[name]
    rng = np.random.default_rng(7)
    for k in range(4):
        wMc = random_pose(rng, np.zeros(3), rng.uniform(0.3, 0.5), PLANE_NORMAL if name == "plane" else None)
        (ref, Zr), (ray, Zy) = both(build, CAM if k % 2 else OFF_CENTRE, wMc)
        seen = [c for c in colours if mask_of(ref, flat_colour(c)).sum() > 10]
        assert len(seen) == len(colours)
        for c in seen:
            assert_silhouettes_agree(ref, ray, flat_colour(c))
        agree = np.all(ref == ray, axis=-1) & (Zr < 10.0)
        inner = cv2.erode(agree.astype(np.uint8), np.ones((3, 3))) > 0
        if name == "plane":  # plate and polygon (the discs are PyBullet's hulls, with their margin): planar
            flat = inner & ~mask_of(ref, flat_colour((1.0, 0.0, 0.0)))
            np.testing.assert_allclose(Zy[flat], Zr[flat], atol=1e-4)
        elif name in ("sphere", "cylinder"):  # the fine meshes lie within 0.1 % of R of the true surface
            assert np.median(np.abs(Zy - Zr)[inner]) < 1e-4


@pytest.mark.parametrize("cam", [CAM, OFF_CENTRE], ids=["centred", "off-centre"])
def test_textured_plane_and_box_agree_with_tinyrenderer(cam):
    def build(sim):
        sim.add_textured_plane("plane", np.eye(4), size=(0.4, 0.3), seed=1, texel=0.001)
        sim.add_textured_box("box", homogeneous(rotation_about("z", 0.3), [0.03, 0.0, 0.06]), (0.12, 0.1, 0.1),
                             seed=2, texel=0.001)

    wMc = np.linalg.inv(homogeneous(rotation_about(np.array([1.0, 0.2, 0.0]), np.pi - 0.35), [0.0, 0.0, 0.5]))
    (Ir, Zr), (Iy, Zy) = both(build, cam, wMc, luminance=True)
    with Simulation(ground=False) as sim:
        build(sim)
        rects = sim.target("plane").rects + sim.target("box").rects
    I_true, Z_true = render_rects(cam, wMc, rects, far=10.0)
    inner = cv2.erode((np.abs(cv2.Laplacian(Z_true, cv2.CV_64F)) < 1e-3).astype(np.uint8), np.ones((5, 5))) > 0
    assert inner.mean() > 0.7 and (Z_true < 0.45).mean() > 0.05  # the box covers part of the view
    assert np.abs(Iy - Ir)[inner].mean() < 0.2  # the tolerance of TinyRenderer against the analytic model
    assert np.mean(Iy[inner] != I_true[inner]) < 1e-3
    np.testing.assert_allclose(Zy[inner], Zr[inner], atol=1e-4)


V0_IDS = [i for i in vsenvs.ENV_IDS if i.endswith("-v0")]


@pytest.mark.parametrize("env_id", V0_IDS)
def test_environment_images_agree_with_tinyrenderer(env_id):
    """The rgb observations of a seeded episode with both renderers: every colour's silhouette agrees."""
    frames = {}
    for renderer in RENDERERS:
        env = gym.make(env_id, obs_mode="rgb", renderer=renderer)
        obs, _ = env.reset(seed=3)
        seq = [obs]
        for _ in range(3):
            obs, *_ = env.step(np.full(env.action_space.shape, 0.3, dtype=np.float32))
            seq.append(obs)
        env.close()
        frames[renderer] = seq
    for ref, ray in zip(frames["pybullet"], frames["raycast"]):
        assert ref.shape == ray.shape and ray.dtype == np.uint8
        assert np.mean(np.any(ref != ray, axis=-1)) < 0.01
        colours = np.unique(ref.reshape(-1, 3), axis=0)
        if len(colours) > 20:  # textured scenes: grey levels, compared pixel by pixel above
            continue
        for c in colours:
            if mask_of(ref, c).sum() > 10:
                assert_silhouettes_agree(ref, ray, c)


def test_render_batch_equals_one_render_each():
    sims = [Simulation(ground=False, renderer=r) for r in ("raycast", "raycast", "raycast")]
    try:
        sims[0].add_sphere("s", [0.0, 0.0, 0.6], 0.05)
        sims[1].add_textured_plane("p", homogeneous(np.eye(3), [0.0, 0.0, 0.8]), seed=3)
        sims[2].add_plane("q", homogeneous(np.eye(3), [0.0, 0.0, 0.5]), polygon=[[0, 0], [0.05, 0], [0, 0.05]])
        poses = np.stack([homogeneous(rotation_about("y", 0.05 * i), [0.01 * i, 0.0, 0.0]) for i in range(3)])
        rgb, Z = render_batch(sims, CAM, poses, depth=True)
        assert rgb.shape == (3, CAM.height, CAM.width, 3) and Z.shape == (3, CAM.height, CAM.width)
        for i, sim in enumerate(sims):
            one, Zi = sim.render(CAM, poses[i], depth=True)
            np.testing.assert_array_equal(rgb[i], one)
            np.testing.assert_array_equal(Z[i], Zi)
    finally:
        for sim in sims:
            sim.close()


def test_bad_renderer_and_unlit_only():
    with pytest.raises(ValueError, match="renderer.*pybullet.*raycast"):
        Simulation(renderer="opengl")
    with pytest.raises(ValueError, match="flat lighting"):
        Simulation(renderer="raycast", ambient=0.6, diffuse=0.4)
    for env_id in ("vsenvs/PointDepth-v0", "vsenvs/ActiveSLAM-v0"):
        with pytest.raises(ValueError, match="renderer"):
            gym.make(env_id, renderer="tiny")
    with Simulation(renderer="raycast") as sim:
        with pytest.raises(ValueError, match="wMc"):
            sim.render(CAM, np.ones((4, 4)))
        with pytest.raises(ValueError, match="camera"):
            sim.render("cam", np.eye(4))
        # a scene behind the camera renders the background
        sim.add_sphere("s", [0.0, 0.0, -0.5], 0.05)
        rgb, Z = sim.render(CAM, np.eye(4), depth=True)
        assert np.all(rgb == 255) and np.all(Z == sim.render_far)


def test_luminance_kernel_equals_the_float64_expression_bit_for_bit():
    from vsenvs.sim.raycast import luminance
    from vsenvs.sim.simulation import LUMA_WEIGHTS

    rng = np.random.default_rng(7)
    for shape in [(120, 160, 3), (84, 84, 3), (1, 1, 3)]:
        rgb = rng.integers(0, 256, shape, dtype=np.uint8)
        c = rgb.astype(np.float64)
        g = c[..., 1]
        expected = g + LUMA_WEIGHTS[0] * (c[..., 0] - g) + LUMA_WEIGHTS[2] * (c[..., 2] - g)
        assert np.array_equal(luminance(rgb, LUMA_WEIGHTS), expected)
        grey = np.repeat(rgb[..., :1], 3, axis=2)
        assert np.array_equal(luminance(grey, LUMA_WEIGHTS), grey[..., 0].astype(np.float64))  # exact grey
