"""Simulation gateway: client lifetime, isolation, targets and their rendering, bad input."""

from __future__ import annotations

import gc

import cv2
import numpy as np
import pybullet as p
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.geometry import homogeneous, rotation_about
from vsenvs.sim import PlaneTarget, Simulation, look_at, make_robot, matrix_to_quaternion, quaternion_to_matrix
from vsenvs.sim.targets import polygon_signed_area, triangulate_polygon

CAM = PinholeCamera.from_fov(320, 240, 60.0)


@pytest.fixture()
def sim():
    s = Simulation()
    yield s
    s.close()


def mask_centroid(mask: np.ndarray) -> tuple[np.ndarray, float]:
    m = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    assert m["m00"] > 0
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]), m["m00"]


def red(rgb: np.ndarray) -> np.ndarray:
    return (rgb[:, :, 0] > 120) & (rgb[:, :, 1] < 60) & (rgb[:, :, 2] < 60)


def dark(rgb: np.ndarray) -> np.ndarray:
    return np.all(rgb < 60, axis=2)


def polygon_centroid(P: np.ndarray) -> np.ndarray:
    x, y = P[:, 0], P[:, 1]
    c = x * np.roll(y, -1) - np.roll(x, -1) * y
    a = 0.5 * c.sum()
    return np.array([((x + np.roll(x, -1)) * c).sum(), ((y + np.roll(y, -1)) * c).sum()]) / (6.0 * a)


def connected_clients(max_id: int) -> int:
    return sum(p.getConnectionInfo(i)["isConnected"] for i in range(max_id + 1))


# ---------------------------------------------------------------------------------------------- lifetime
def test_close_twice_and_use_after_close() -> None:
    s = Simulation()
    ids = (s.physics_client, s.render_client)
    assert ids[0] != ids[1]
    s.close()
    s.close()
    assert s.closed
    for cid in ids:
        assert p.getConnectionInfo(cid)["isConnected"] == 0
    with pytest.raises(RuntimeError, match="closed"):
        s.render(CAM, np.eye(4))


def test_no_client_leak_after_many_simulations() -> None:
    probe = Simulation()
    top = max(probe.physics_client, probe.render_client) + 200
    probe.close()
    before = connected_clients(top)
    for _ in range(15):
        with Simulation() as s:
            s.add_sphere("s", (0.0, 0.0, 1.0), 0.05)
    for _ in range(10):
        s = Simulation()
        del s  # closed by garbage collection
    gc.collect()
    assert connected_clients(top) == before


def test_two_simulations_do_not_interfere() -> None:
    a, b = Simulation(), Simulation()
    try:
        ra, rb = make_robot("panda", a), make_robot("panda", b)
        Mb = rb.camera_pose()
        for _ in range(10):
            ra.apply_camera_twist(np.array([0.1, 0.0, 0.0, 0.0, 0.3, 0.0]), 0.05)
        np.testing.assert_array_equal(rb.camera_pose(), Mb)
        assert not np.allclose(ra.camera_pose(), Mb)
        a.add_sphere("s", (0.0, 0.0, 0.8), 0.05, rgba=(1.0, 0.0, 0.0, 1.0))
        assert red(a.render(CAM, np.eye(4))).any()
        assert not red(b.render(CAM, np.eye(4))).any()
        assert b.target_names == ()
    finally:
        a.close()
        b.close()


def test_renders_are_bit_reproducible(sim: Simulation) -> None:
    def scene(s: Simulation) -> np.ndarray:
        s.clear_targets()
        s.add_points("pts", np.array([[0.05, 0.02, 0.8], [-0.04, 0.03, 0.7]]), radius=0.01)
        s.add_cylinder("c", (0.0, -0.05, 0.9), (1.0, 0.2, 0.0), 0.02, 0.3)
        return s.render(CAM, look_at((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), up=(0.0, -1.0, 0.0)), depth=True)

    rgb1, d1 = scene(sim)
    rgb2, d2 = scene(sim)
    with Simulation() as other:
        rgb3, d3 = scene(other)
    np.testing.assert_array_equal(rgb1, rgb2)
    np.testing.assert_array_equal(rgb1, rgb3)
    np.testing.assert_array_equal(d1, d3)


# ---------------------------------------------------------------------------------------------- targets
def test_target_records_are_exact_and_read_only(sim: Simulation) -> None:
    wP = np.array([[0.1, 0.2, 0.3], [0.0, -0.1, 0.5]])
    rec = sim.add_points("pts", wP, radius=0.007, rgba=(0.0, 1.0, 0.0, 1.0))
    assert sim.target("pts") is rec
    np.testing.assert_array_equal(rec.points, wP)
    assert rec.radius == 0.007 and rec.rgba == (0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        rec.points[0, 0] = 1.0
    cyl = sim.add_cylinder("cyl", (0.0, 0.0, 1.0), (0.0, 2.0, 0.0), 0.03, 0.2)
    np.testing.assert_allclose(cyl.axis, (0.0, 1.0, 0.0))
    np.testing.assert_allclose(cyl.wRo[:, 2], (0.0, 1.0, 0.0), atol=1e-12)
    sph = sim.add_sphere("sph", (0.1, 0.0, 1.0), 0.05)
    assert sph.kind == "sphere" and sph.radius == 0.05
    assert sim.target_names == ("pts", "cyl", "sph")
    sim.remove("cyl")
    assert sim.target_names == ("pts", "sph")
    sim.clear_targets()
    assert sim.target_names == ()
    with pytest.raises(ValueError, match="no target named 'sph'"):
        sim.target("sph")


def test_removed_and_cleared_targets_disappear(sim: Simulation) -> None:
    sim.add_sphere("a", (0.05, 0.0, 0.8), 0.03, rgba=(1.0, 0.0, 0.0, 1.0))
    sim.add_sphere("b", (-0.05, 0.0, 0.8), 0.03, rgba=(0.0, 0.0, 1.0, 1.0))
    rgb = sim.render(CAM, np.eye(4))
    assert red(rgb).any()
    sim.remove("a")
    rgb = sim.render(CAM, np.eye(4))
    assert not red(rgb).any() and (rgb[:, :, 2] > 200).any()
    sim.clear_targets()
    assert np.all(sim.render(CAM, np.eye(4)) == 255)
    sim.add_sphere("a", (0.0, 0.0, 0.8), 0.03, rgba=(1.0, 0.0, 0.0, 1.0))  # the name is free again
    assert red(sim.render(CAM, np.eye(4))).any()


def test_cleared_targets_are_reused_and_render_like_new_ones(sim: Simulation) -> None:
    """clear_targets keeps the bodies for the next targets of the same shape: the image equals that of a fresh
    simulation, the render client does not grow over many resets, and targets of changing geometry reset it."""
    rng = np.random.default_rng(0)
    ids = set()
    for _ in range(30):
        wP = np.column_stack([rng.uniform(-0.1, 0.1, (4, 2)), rng.uniform(0.5, 0.9, 4)])
        sim.clear_targets()
        sim.add_points("points", wP, radius=0.008)
        rgb = sim.render(CAM, np.eye(4))
        ids |= set(sim._target_bodies["points"])
    assert len(ids) == 4  # the same four bodies, moved
    assert p.getNumBodies(physicsClientId=sim._render) == 1  # PyBullet counts one batch-created body
    with Simulation() as fresh:
        fresh.add_points("points", wP, radius=0.008)
        np.testing.assert_array_equal(fresh.render(CAM, np.eye(4)), rgb)
    # fewer markers: the spare bodies are removed at the next render; more: new ones are made
    for n in (2, 6):
        sim.clear_targets()
        sim.add_points("points", wP[:1].repeat(n, axis=0) + np.arange(n)[:, None] * [0.02, 0.0, 0.0], radius=0.008)
        mask = red(sim.render(CAM, np.eye(4)))
        assert cv2.connectedComponents(mask.astype(np.uint8))[0] - 1 == n
    for k in range(70):  # a new sphere mesh per episode: the client is reset beyond 64 shapes
        sim.clear_targets()
        sim.add_sphere("s", (0.0, 0.0, 0.8), 0.02 + 1e-4 * k)
        sim.render(CAM, np.eye(4))
    assert len(sim._shape_cache) <= 65


def test_points_markers_project_where_expected(sim: Simulation) -> None:
    wMc = look_at((0.3, 0.1, 0.9), (0.35, 0.0, 0.0))
    wP = np.array([[0.3, 0.0, 0.0], [0.45, 0.1, 0.05], [0.25, -0.12, 0.02]])
    for i, P in enumerate(wP):
        sim.add_points(f"p{i}", P[None, :], radius=0.008)
    rgb = sim.render(CAM, wMc)
    n, labels = cv2.connectedComponents(red(rgb).astype(np.uint8))
    assert n - 1 == 3
    cP = (np.linalg.inv(wMc) @ np.c_[wP, np.ones(3)].T).T[:, :3]
    expected = CAM.project(cP).pixels
    found = np.array([mask_centroid(labels == k)[0] for k in range(1, n)])
    for uv in expected:
        assert np.min(np.linalg.norm(found - uv, axis=1)) < 0.5


def plane_facing_camera(Z: float, tilt: float = 0.0) -> np.ndarray:
    """wMo of a plane at depth Z in front of a camera at the identity pose, normal +z_o towards the camera."""
    R = np.diag([1.0, -1.0, -1.0]) @ rotation_about("x", tilt)
    return homogeneous(R, np.array([0.0, 0.0, Z]))


@pytest.mark.parametrize("tilt", [0.0, 0.5])
def test_plane_polygon_matches_projected_moments(sim: Simulation, tilt: float) -> None:
    L_shape = np.array([[-0.06, -0.05], [0.06, -0.05], [0.06, 0.0], [0.0, 0.0], [0.0, 0.06], [-0.06, 0.06]])
    wMo = plane_facing_camera(0.8, tilt)
    rec = sim.add_plane("plane", wMo, size=(0.3, 0.3), polygon=L_shape)
    assert isinstance(rec, PlaneTarget)
    rgb = sim.render(CAM, np.eye(4))
    uv, area = mask_centroid(dark(rgb))
    image_polygon = CAM.project(rec.world_polygon).pixels  # a polygon maps to a polygon
    expected_area = abs(polygon_signed_area(image_polygon))
    perimeter = np.linalg.norm(image_polygon - np.roll(image_polygon, 1, axis=0), axis=1).sum()
    assert np.linalg.norm(uv - polygon_centroid(image_polygon)) < 0.5
    assert abs(area - expected_area) < 0.5 * perimeter  # pixel quantisation along the edges


def test_plane_points_are_discs_on_the_plane(sim: Simulation) -> None:
    pts = np.array([[-0.05, -0.04], [0.05, -0.04], [0.05, 0.04], [-0.05, 0.04]])
    square = np.array([[-0.08, -0.06], [0.08, -0.06], [0.08, 0.06], [-0.08, 0.06]])
    wMo = plane_facing_camera(0.7, 0.4)
    rec = sim.add_plane("plane", wMo, polygon=square, points=pts, point_radius=0.006)
    np.testing.assert_allclose(rec.world_points[:, 2], 0.7 - pts[:, 1] * np.sin(0.4), atol=1e-12)
    rgb = sim.render(CAM, np.eye(4))
    n, labels = cv2.connectedComponents(red(rgb).astype(np.uint8))
    assert n - 1 == 4
    found = np.array([mask_centroid(labels == k)[0] for k in range(1, n)])
    for uv in CAM.project(rec.world_points).pixels:
        assert np.min(np.linalg.norm(found - uv, axis=1)) < 0.5
    # Seen from behind, the plate hides the polygon and the discs.
    behind = homogeneous(np.diag([1.0, -1.0, -1.0]) @ rotation_about("x", np.pi), np.array([0.0, 0.0, 0.7]))
    sim.clear_targets()
    sim.add_plane("plane", behind, polygon=square, points=pts)
    rgb = sim.render(CAM, np.eye(4))
    assert not red(rgb).any() and not dark(rgb).any()


def test_cylinder_orientation_in_the_image(sim: Simulation) -> None:
    axis = np.array([np.cos(0.6), np.sin(0.6), 0.0])
    sim.add_cylinder("c", (0.02, -0.03, 0.9), axis, 0.015, 0.25, rgba=(1.0, 0.0, 0.0, 1.0))
    uv, _ = mask_centroid(red(sim.render(CAM, np.eye(4))))
    m = cv2.moments(red(sim.render(CAM, np.eye(4))).astype(np.uint8), binaryImage=True)
    angle = 0.5 * np.arctan2(2 * m["mu11"], m["mu20"] - m["mu02"])
    assert angle == pytest.approx(0.6, abs=0.02)  # axis parallel to the image plane: image angle = 3-D angle
    assert np.linalg.norm(uv - CAM.project(np.array([0.02, -0.03, 0.9])).pixels) < 0.5


def test_arm_is_never_in_the_eye_in_hand_render(sim: Simulation) -> None:
    make_robot("panda", sim)
    view = look_at((1.2, 0.3, 0.6), (0.2, 0.0, 0.4))
    assert np.all(sim.render(CAM, view) == 255)
    ext = sim.render_external(160, 120, view)
    assert ext.shape == (120, 160, 3) and ext.dtype == np.uint8
    assert (ext < 200).any()  # the arm (and the ground) are in the external view
    sim.add_sphere("s", (0.8, 0.24, 0.56), 0.04, rgba=(1.0, 0.0, 0.0, 1.0))  # between the viewer and the arm
    assert red(sim.render_external(160, 120, view)).any()
    assert sim.render_external().shape == (480, 640, 3)


def test_flat_shading_gives_exact_colours_and_headlight_shades() -> None:
    with Simulation() as flat, Simulation(ambient=0.6, diffuse=0.4) as lit:
        for s in (flat, lit):
            s.add_sphere("s", (0.0, 0.0, 0.6), 0.1, rgba=(1.0, 0.0, 0.0, 1.0))
        rgb = flat.render(CAM, np.eye(4))
        target = np.any(rgb != 255, axis=2)
        assert target.sum() > 1000
        np.testing.assert_array_equal(np.unique(rgb[target], axis=0), [[255, 0, 0]])
        shaded = lit.render(CAM, np.eye(4))[:, :, 0]
        u, v = np.round(CAM.project(np.array([0.0, 0.0, 0.6])).pixels).astype(int)
        assert shaded[v, u] > 250  # facing the headlight
        assert 150 <= shaded[target].min() < 200  # grazing the limb: ambient only


# ---------------------------------------------------------------------------------------------- helpers
def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        R = rotation_about(rng.normal(size=3), rng.uniform(0.0, np.pi))
        q = matrix_to_quaternion(R)
        np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-12)
        np.testing.assert_allclose(np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3), R, atol=1e-6)


def test_look_at_convention() -> None:
    M = look_at((0.0, 0.0, 1.0), (1.0, 0.0, 1.0))
    np.testing.assert_allclose(M[:3, 2], (1.0, 0.0, 0.0))  # optical axis towards the target
    np.testing.assert_allclose(M[:3, 1], (0.0, 0.0, -1.0))  # image y down = world down
    np.testing.assert_allclose(M[:3, 0], (0.0, -1.0, 0.0))  # image x right


def test_triangulation_covers_the_polygon() -> None:
    rng = np.random.default_rng(0)
    star = np.array([[np.cos(a) * r, np.sin(a) * r] for a, r in zip(np.linspace(0, 2 * np.pi, 10, endpoint=False),
                                                                      [1.0, 0.4] * 5)])
    for poly in (star, star[::-1], np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])):
        tris = triangulate_polygon(poly)
        assert tris.shape == (len(poly) - 2, 3)
        areas = [polygon_signed_area(poly[t]) for t in tris]
        assert min(areas) > 0.0
        assert sum(areas) == pytest.approx(abs(polygon_signed_area(poly)), rel=1e-12)
    del rng


# ---------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("call,match", [
    (lambda s: s.add_sphere("x", (0, 0, 1), 0.0), "radius"),
    (lambda s: s.add_sphere("x", (0, 0, 1), -0.1), "radius"),
    (lambda s: s.add_sphere("x", (0, 0), 0.1), r"center must have shape \(3,\)"),
    (lambda s: s.add_sphere("x", (0, 0, np.nan), 0.1), "center must be finite"),
    (lambda s: s.add_sphere("x", (0, 0, 1), 0.1, rgba=(1.5, 0, 0, 1)), "rgba"),
    (lambda s: s.add_sphere("", (0, 0, 1), 0.1), "name"),
    (lambda s: s.add_points("x", np.zeros((3, 2))), r"wP must have shape \(N, 3\)"),
    (lambda s: s.add_points("x", np.zeros((2, 3)), radius=0.0), "radius"),
    (lambda s: s.add_cylinder("x", (0, 0, 1), (0, 0, 0), 0.1, 0.2), "axis"),
    (lambda s: s.add_cylinder("x", (0, 0, 1), (0, 0, 1), 0.1, 0.0), "length"),
    (lambda s: s.add_plane("x", np.eye(4), size=(0.3, -0.1)), "size"),
    (lambda s: s.add_plane("x", np.eye(3)), r"wMo must have shape \(4, 4\)"),
    (lambda s: s.add_plane("x", np.eye(4), polygon=[[0, 0], [1, 0]]), "at least 3"),
    (lambda s: s.add_plane("x", np.eye(4), polygon=[[0, 0], [2, 2], [2, 0], [0, 1]]), "simple polygon"),
    (lambda s: s.add_plane("x", np.eye(4), points=[[0, 0, 0]]), r"points must have shape \(N, 2\)"),
    (lambda s: s.add_plane("x", np.eye(4), point_radius=0.0), "point_radius"),
    (lambda s: s.render("camera", np.eye(4)), "PinholeCamera"),
    (lambda s: s.render(CAM, 2 * np.eye(4)), "rotation"),
    (lambda s: s.remove("nothing"), "no target named"),
    (lambda s: s.load_urdf("ground", "plane.urdf"), "new non-empty body name"),
])
def test_bad_input_raises(sim: Simulation, call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call(sim)


def test_duplicate_target_name_raises(sim: Simulation) -> None:
    sim.add_sphere("s", (0, 0, 1), 0.1)
    with pytest.raises(ValueError, match="already exists"):
        sim.add_points("s", np.zeros((1, 3)))


@pytest.mark.parametrize("kwargs,match", [
    ({"timestep": 0.0}, "timestep"),
    ({"render_near": 1.0, "render_far": 0.5}, "render_far"),
    ({"ambient": -1.0}, "ambient"),
    ({"ambient": 0.0, "diffuse": 0.0}, "ambient"),
    ({"gravity": (0.0, 0.0)}, "gravity"),
])
def test_bad_simulation_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Simulation(**kwargs)


def test_polygon_record_keeps_given_orientation(sim: Simulation) -> None:
    cw = np.array([[0.0, 0.0], [0.0, 0.05], [0.05, 0.05], [0.05, 0.0]])
    rec = sim.add_plane("p", plane_facing_camera(0.6), polygon=cw)
    np.testing.assert_array_equal(rec.polygon, cw)
    assert dark(sim.render(CAM, np.eye(4))).sum() > 100  # rendered whatever the vertex order
    assert PlaneTarget.PLATE_GAP > 0.0
