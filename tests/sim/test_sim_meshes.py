"""Sphere and cylinder meshes: their geometry (closed, outward, unbiased outline) and their TinyRenderer images
against the exact projections (ellipse of a sphere, limb lines of a cylinder, ellipse of a cap)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vsenvs.camera import PinholeCamera
from vsenvs.envs.measure import ellipse_from_mask, fit_image_line, line_chord, marker_mask, mask_edge_points
from vsenvs.features import cylinder_limb_lines, project_circle, project_sphere, sphere_feature_from_ellipse
from vsenvs.geometry import exp_so3, homogeneous
from vsenvs.sim import Simulation
from vsenvs.sim.meshes import (
    CYLINDER_SIDES,
    MAX_CYLINDER_SEGMENTS,
    SPHERE_FREQUENCY,
    TriangleMesh,
    cylinder_mesh,
    cylinder_segments,
    fibonacci_directions,
    icosphere,
    limb_distance_range,
    prism_scale,
    projected_area,
    sphere_mesh,
    sphere_mesh_scale,
    sphere_outline_range,
    support_distance,
)

BLUE = (0.0, 0.0, 1.0, 1.0)
GREEN = (0.0, 1.0, 0.0, 1.0)


def _off_centre_camera() -> PinholeCamera:
    base = PinholeCamera.from_fov(320, 240, 60.0)
    return PinholeCamera(fx=base.fx, fy=1.05 * base.fy, cx=0.42 * 320, cy=0.58 * 240, width=320, height=240)


CAMERAS = {"default-640x480": PinholeCamera.default(), "off-centre-320x240": _off_centre_camera()}
# Camera poses in the world: the identity and a generic one (the meshes are then seen from other directions).
WORLD_POSES = [np.eye(4), homogeneous(exp_so3(np.array([0.4, -1.1, 2.0])), np.array([0.3, -0.7, 1.2]))]
# Camera-frame sphere centres (m) and radii (m): blobs of 24 to 110 px of semi-axis, on and off the optical axis.
SPHERES = [((0.0, 0.0, 0.45), 0.05), ((0.07, -0.05, 0.4), 0.06), ((-0.06, 0.05, 0.32), 0.04),
           ((0.05, 0.06, 0.38), 0.05), ((-0.08, -0.04, 0.42), 0.06)]
# Camera-frame cylinders (point of the axis, axis direction, radius), 2 m long: both limbs cross the image.
CYLINDERS = [((0.02, 0.01, 0.6), (1.0, 0.2, 0.05), 0.03), ((-0.03, 0.04, 0.5), (0.3, 1.0, 0.1), 0.025),
             ((0.05, -0.02, 0.7), (1.0, -0.6, 0.3), 0.04), ((0.0, 0.02, 0.45), (0.7, 0.7, -0.2), 0.02)]
CYLINDER_LENGTH = 2.0


def _to_world(wMc: np.ndarray, cP: np.ndarray) -> np.ndarray:
    return wMc[:3, :3] @ cP + wMc[:3, 3]


def _semi_axes_px(ellipse: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """Semi-axes (2,) in pixels, ascending, of an ellipse ``(xg, yg, n20, n11, n02)`` (``n = mu / a``)."""
    F = np.diag([camera.fx, camera.fy])
    N = np.array([[ellipse[2], ellipse[3]], [ellipse[3], ellipse[4]]])
    return 2.0 * np.sqrt(np.linalg.eigvalsh(F @ N @ F))


def _line_distance_px(camera: PinholeCamera, line: tuple[float, float], uv: np.ndarray) -> np.ndarray:
    """Pixel distances (K,) of pixel points (K, 2) to the normalized line ``(rho, theta)``."""
    c, s = np.cos(line[1]), np.sin(line[1])
    a = np.array([c / camera.fx, s / camera.fy])
    b = line[0] + c * camera.cx / camera.fx + s * camera.cy / camera.fy
    return np.abs(uv @ a - b) / np.linalg.norm(a)


@pytest.fixture(scope="module")
def sim():
    s = Simulation(ground=False)
    yield s
    s.close()


def _edges(mesh: TriangleMesh) -> np.ndarray:
    t = mesh.triangles
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])


def _assert_closed_and_outward(mesh: TriangleMesh) -> None:
    """Closed, consistently oriented, outward surface (on vertex indices: weld coincident vertices first)."""
    edges = _edges(mesh)
    # Every directed edge once, and its reverse once: a closed, consistently oriented surface.
    directed = {tuple(e) for e in edges.tolist()}
    assert len(directed) == len(edges)
    assert all((b, a) in directed for a, b in directed)
    # Outward: each triangle's normal points away from the body origin (both meshes are convex around it).
    n = mesh.face_normals()
    centroid = mesh.vertices[mesh.triangles].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", n, centroid) > 0.0)


def _volume(mesh: TriangleMesh) -> float:
    """Enclosed volume by the divergence theorem (positive for outward triangles)."""
    a, b, c = (mesh.vertices[mesh.triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of 2-D points (cv2.convexHull indices, shoelace in float64)."""
    idx = cv2.convexHull(points.astype(np.float32), returnPoints=False).reshape(-1)
    x, y = points[idx, 0], points[idx, 1]
    return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


# ---------------------------------------------------------------------------------------------- mesh geometry
@pytest.mark.parametrize("frequency", [1, 2, 5, SPHERE_FREQUENCY])
def test_icosphere_is_a_closed_outward_geodesic_sphere(frequency: int) -> None:
    mesh = icosphere(frequency)
    f = frequency
    assert mesh.vertices.shape == (10 * f * f + 2, 3) and mesh.triangles.shape == (20 * f * f, 3)
    np.testing.assert_allclose(np.linalg.norm(mesh.vertices, axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(mesh.normals, mesh.vertices)
    _assert_closed_and_outward(mesh)
    n_edges = len(_edges(mesh)) // 2
    assert len(mesh.vertices) - n_edges + len(mesh.triangles) == 2  # Euler characteristic of the sphere
    assert 0.0 < _volume(mesh) < 4.0 * np.pi / 3.0
    with pytest.raises(ValueError):
        mesh.vertices[0, 0] = 2.0


def test_sphere_mesh_has_the_area_of_the_sphere_and_an_unbiased_mean_outline() -> None:
    R = 0.047
    mesh = sphere_mesh(R)
    assert mesh.surface_area() == pytest.approx(4.0 * np.pi * R * R, rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(mesh.vertices, axis=1), R * sphere_mesh_scale(SPHERE_FREQUENCY),
                               rtol=1e-12)
    d = fibonacci_directions(2000)
    area = projected_area(mesh, d)
    # The outline areas against the convex hulls of the projected vertices (an independent computation).
    for k in range(0, 2000, 200):
        e1 = np.cross(d[k], [0.3, 0.5, 0.81])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d[k], e1)
        assert _hull_area(mesh.vertices @ np.column_stack([e1, e2])) == pytest.approx(area[k], rel=1e-9)
    # Cauchy: the mean outline area is a quarter of the surface area, here pi R^2; every view within 0.03 %.
    assert area.mean() == pytest.approx(np.pi * R * R, rel=2e-5)
    radius = np.sqrt(area / np.pi) / R - 1.0
    assert np.max(np.abs(radius)) < 3e-4
    # The inscribed icosphere (vertices on the sphere) would be 0.09 % small on average.
    inscribed = np.sqrt(projected_area(icosphere(SPHERE_FREQUENCY), d) / np.pi) - 1.0
    assert inscribed.max() < -5e-4


def test_sphere_outline_is_within_a_thousandth_of_the_radius_in_every_view() -> None:
    lo, hi = sphere_outline_range()
    assert -1e-3 < lo < 0.0 < hi < 1e-3
    # The range is the mesh's inradius and circumradius: the support function over many directions lies in it
    # and reaches both ends (a vertex direction; a face normal).
    mesh = sphere_mesh(1.0)
    h = support_distance(mesh, fibonacci_directions(5000)) - 1.0
    assert lo - 1e-12 <= h.min() and h.max() <= hi + 1e-12
    n = mesh.face_normals()
    normals = n / np.linalg.norm(n, axis=1, keepdims=True)
    assert support_distance(mesh, normals).min() - 1.0 == pytest.approx(lo, abs=1e-12)
    assert support_distance(mesh, mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)).max() \
        - 1.0 == pytest.approx(hi, abs=1e-12)
    # The default frequency is the coarsest that keeps the outline within 0.1 %.
    assert max(-min(sphere_outline_range(SPHERE_FREQUENCY - 1)), max(sphere_outline_range(SPHERE_FREQUENCY - 1))) \
        > 1e-3


@pytest.mark.parametrize("sides, segments", [(CYLINDER_SIDES, None), (3, 1), (7, 4)])
def test_cylinder_mesh_is_a_closed_outward_prism(sides: int, segments: int | None) -> None:
    R, L = 0.03, 0.5
    mesh = cylinder_mesh(R, L, sides, segments)
    m = cylinder_segments(R, L) if segments is None else segments
    assert mesh.vertices.shape == (sides * (m + 3), 3)
    assert mesh.triangles.shape == (2 * sides * m + 2 * sides - 4, 3)
    # The side and the caps have separate vertices (a sharp shading edge): check closedness on welded positions.
    unique, inverse = np.unique(np.round(mesh.vertices, 12), axis=0, return_inverse=True)
    welded = TriangleMesh(unique, unique, inverse.reshape(-1)[mesh.triangles])
    _assert_closed_and_outward(welded)
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-12)
    side = np.abs(mesh.normals[:, 2]) < 0.5
    np.testing.assert_allclose(mesh.normals[side], mesh.vertices[side] * [1, 1, 0] / (R * prism_scale(sides)),
                               atol=1e-12)
    np.testing.assert_allclose(mesh.normals[~side, 2], np.sign(mesh.vertices[~side, 2]), atol=0.0)
    np.testing.assert_allclose(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]), R * prism_scale(sides),
                               rtol=1e-12)
    np.testing.assert_allclose(np.sort(np.unique(np.round(mesh.vertices[:, 2], 12))), np.linspace(-L / 2, L / 2, m + 1),
                               atol=1e-12)
    # Volume of the prism: N/2 rho^2 sin(2 pi / N) L.
    rho = R * prism_scale(sides)
    assert _volume(welded) == pytest.approx(0.5 * sides * rho * rho * np.sin(2.0 * np.pi / sides) * L, rel=1e-12)


def test_cylinder_limbs_are_unbiased_and_within_a_thousandth_of_the_radius() -> None:
    R = 0.03
    mesh = cylinder_mesh(R, 0.4, segments=1)
    # 200 samples per side: the directions of the vertices and of the side normals are among them.
    phi = np.arange(200 * CYLINDER_SIDES) * np.pi / (100 * CYLINDER_SIDES)
    h = support_distance(mesh, np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])) / R - 1.0
    # Mean distance from the axis to a limb over the directions around the axis: R.
    assert abs(h.mean()) < 1e-7
    lo, hi = limb_distance_range()
    assert h.min() == pytest.approx(lo, abs=1e-9) and h.max() == pytest.approx(hi, abs=1e-9)
    assert -1e-3 < lo < 0.0 < hi < 1e-3
    # The default number of sides is the fewest that keeps the limbs within 0.1 %.
    assert -limb_distance_range(CYLINDER_SIDES - 1)[0] > 1e-3


def test_cylinder_side_is_cut_into_segments_no_longer_than_the_diameter() -> None:
    assert cylinder_segments(0.03, 2.0) == 34
    assert cylinder_segments(0.05, 0.1) == 1
    assert cylinder_segments(0.05, 0.1000001) == 2
    assert cylinder_segments(1e-4, 10.0) == MAX_CYLINDER_SEGMENTS
    mesh = cylinder_mesh(0.03, 2.0)
    z = np.unique(np.round(mesh.vertices[:, 2], 12))
    assert len(z) == 35 and np.max(np.diff(z)) <= 0.06 + 1e-12


@pytest.mark.parametrize("call, match", [
    (lambda: icosphere(0), "frequency must be an integer >= 1, got 0"),
    (lambda: icosphere(2.0), "frequency"),
    (lambda: sphere_mesh(0.0), "radius"),
    (lambda: sphere_mesh(0.1, frequency=True), "frequency"),
    (lambda: cylinder_mesh(0.1, -1.0), "length"),
    (lambda: cylinder_mesh(0.1, 1.0, sides=2), "sides must be an integer >= 3, got 2"),
    (lambda: cylinder_mesh(0.1, 1.0, segments=0), "segments"),
    (lambda: projected_area(sphere_mesh(0.1, 2), np.zeros(3)), "directions"),
])
def test_bad_mesh_arguments_raise(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


# ---------------------------------------------------------------------------------------------- rendered images
@pytest.mark.parametrize("camera_name", list(CAMERAS))
def test_rendered_sphere_matches_its_exact_image_ellipse(sim: Simulation, camera_name: str) -> None:
    camera = CAMERAS[camera_name]
    errors = []
    for wMc in WORLD_POSES:
        for cP, R in SPHERES:
            cP = np.array(cP)
            sim.clear_targets()
            sim.add_sphere("s", _to_world(wMc, cP), R, rgba=BLUE)
            rgb = sim.render(camera, wMc)
            mask = marker_mask(rgb, BLUE[:3])
            target = np.any(rgb != 255, axis=2)
            np.testing.assert_array_equal(np.unique(rgb[target], axis=0), [[0, 0, 255]])  # flat: exactly its colour
            np.testing.assert_array_equal(target, mask > 0)
            measured, exact = ellipse_from_mask(mask, camera), project_sphere(cP, R).s
            centroid = float(np.linalg.norm(camera.normalized_to_pixel(measured[:2])
                                            - camera.normalized_to_pixel(exact[:2])))
            axes = _semi_axes_px(measured, camera) - _semi_axes_px(exact, camera)
            s = sphere_feature_from_ellipse(measured)
            errors.append((centroid, *axes, np.linalg.norm(s - cP / R) / np.linalg.norm(cP / R)))
    errors = np.array(errors)
    assert errors[:, 0].max() < 0.3, errors
    assert np.abs(errors[:, 1:3]).max() < 0.5, errors
    assert errors[:, 3].max() < 5e-3, errors
    assert abs(errors[:, 1:3].mean()) < 0.1  # no bias of the outline's size


def test_sphere_image_is_unbiased_over_many_views(sim: Simulation) -> None:
    """Over 40 random poses the blob's area matches the exact ellipse's to 0.1 % on average (the inscribed
    icosphere would be 0.18 % small, PyBullet's sphere 7.5 %)."""
    camera = PinholeCamera.default()
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(40):
        R, Z = rng.uniform(0.03, 0.06), rng.uniform(0.35, 0.8)
        cP = np.array([*(Z * rng.uniform(-0.25, 0.25, 2)), Z])
        wMc = homogeneous(exp_so3(rng.normal(size=3)), rng.normal(size=3))
        sim.clear_targets()
        sim.add_sphere("s", _to_world(wMc, cP), R, rgba=BLUE)
        mask = marker_mask(sim.render(camera, wMc), BLUE[:3])
        axes = _semi_axes_px(project_sphere(cP, R).s, camera)
        ratios.append(np.count_nonzero(mask) / (np.pi * axes[0] * axes[1]) - 1.0)
    assert abs(np.mean(ratios)) < 1e-3
    assert np.max(np.abs(ratios)) < 6e-3


def _limb_errors(sim: Simulation, camera: PinholeCamera, wMc: np.ndarray, X: np.ndarray, a: np.ndarray,
                 R: float) -> list[float]:
    """Largest pixel distance, over the in-image chord, between each exact limb and the line fitted to the edge
    points of the rendered cylinder near it."""
    sim.clear_targets()
    sim.add_cylinder("c", _to_world(wMc, X), wMc[:3, :3] @ a, R, CYLINDER_LENGTH, rgba=GREEN)
    rgb = sim.render(camera, wMc)
    mask = marker_mask(rgb, GREEN[:3])
    target = np.any(rgb != 255, axis=2)
    np.testing.assert_array_equal(np.unique(rgb[target], axis=0), [[0, 255, 0]])
    np.testing.assert_array_equal(target, mask > 0)
    edges = mask_edge_points(mask, margin=4.0)
    exact = cylinder_limb_lines(X, a, R)
    out = []
    for k in range(2):
        line = (exact[2 * k], exact[2 * k + 1])
        near = edges[_line_distance_px(camera, line, edges) < 2.0]
        assert len(near) > 40
        fitted = fit_image_line(near, camera)
        chord = line_chord(*line, camera, margin=4.0)
        out.append(float(np.max(_line_distance_px(camera, fitted, chord))))
    return out


@pytest.mark.parametrize("camera_name", list(CAMERAS))
def test_rendered_cylinder_limbs_match_the_exact_limb_lines(sim: Simulation, camera_name: str) -> None:
    camera = CAMERAS[camera_name]
    errors = [_limb_errors(sim, camera, wMc, np.array(X), np.array(a) / np.linalg.norm(a), R)
              for wMc in WORLD_POSES for X, a, R in CYLINDERS]
    assert np.max(errors) < 0.5, errors


def test_cylinder_crossing_behind_the_camera_keeps_exact_limbs(sim: Simulation) -> None:
    """The 2 m cylinder passes behind the camera (near-plane clipping): its limbs meet at the vanishing point."""
    a = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    assert np.max(_limb_errors(sim, PinholeCamera.default(), np.eye(4), np.array([0.0, 0.05, 0.6]), a, 0.03)) < 0.5


@pytest.mark.parametrize("camera_name", list(CAMERAS))
def test_cylinder_cap_seen_end_on_matches_its_exact_ellipse(sim: Simulation, camera_name: str) -> None:
    """Seen from a point of its axis only the near cap shows: a flat N-gon whose image is the disc's ellipse."""
    camera = CAMERAS[camera_name]
    for direction, R in (((0.0, 0.0, 1.0), 0.05), ((0.15, -0.1, 1.0), 0.04), ((-0.2, 0.12, 1.0), 0.06)):
        a = np.array(direction) / np.linalg.norm(direction)
        length = 0.6
        X = (0.5 + 0.5 * length) * a  # the near cap's centre 0.5 m from the camera
        sim.clear_targets()
        sim.add_cylinder("c", X, a, R, length, rgba=GREEN)
        measured = ellipse_from_mask(marker_mask(sim.render(camera, np.eye(4)), GREEN[:3]), camera)
        exact = project_circle(0.5 * a, a, R).s
        gap = np.linalg.norm(camera.normalized_to_pixel(measured[:2]) - camera.normalized_to_pixel(exact[:2]))
        assert gap < 0.3
        np.testing.assert_allclose(_semi_axes_px(measured, camera), _semi_axes_px(exact, camera), atol=0.5)


def test_sphere_is_not_confused_with_a_point_marker_of_the_same_size(sim: Simulation) -> None:
    """Point markers stay PyBullet spheres; a sphere target of the same radius and colour gets its own mesh."""
    camera = PinholeCamera.default()
    cP, R = np.array([0.02, -0.01, 0.45]), 0.05
    sim.clear_targets()
    sim.add_points("markers", np.array([[0.0, 0.0, -1.0]]), radius=R, rgba=BLUE)  # behind the camera
    sim.add_sphere("s", cP, R, rgba=BLUE)
    sim.add_sphere("t", (-1.0, 0.0, -1.0), R, rgba=BLUE)  # same shape, shared; out of view
    measured = ellipse_from_mask(marker_mask(sim.render(camera, np.eye(4)), BLUE[:3]), camera)
    np.testing.assert_allclose(_semi_axes_px(measured, camera), _semi_axes_px(project_sphere(cP, R).s, camera),
                               atol=0.2)


def _headlight_prediction(rgb: np.ndarray, camera: PinholeCamera, hit) -> tuple[np.ndarray, np.ndarray]:
    """Rendered and predicted red levels of the target pixels whose ray meets the true surface: with the light
    along the optical axis, ``255 (0.6 + 0.4 max(0, -n_z))`` for the surface normal n there. ``hit(rays)`` gives
    (K,) bool and (K, 3) normals for unit rays (K, 3)."""
    v, u = np.nonzero(rgb[:, :, 1] < 100)  # the red target's pixels (the background is white)
    rays = np.column_stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(len(u))])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    ok, n = hit(rays)
    return rgb[v[ok], u[ok], 0].astype(float), 255.0 * (0.6 + 0.4 * np.clip(-n[ok, 2], 0.0, 1.0))


def test_headlight_shading_follows_the_outward_normals() -> None:
    """With ``diffuse > 0`` the interpolated vertex normals shade the meshes as the smooth surfaces would be shaded
    (within 4 grey levels): the normals are the outward surface normals."""
    camera = PinholeCamera.from_fov(320, 240, 60.0)
    c, R = np.array([0.03, -0.02, 0.5]), 0.1

    def sphere_hit(rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = rays @ c
        disc = b * b - (c @ c - R * R)
        t = b - np.sqrt(np.maximum(disc, 0.0))
        return disc > 0.0, (rays * t[:, None] - c) / R

    X, a, Rc = np.array([0.0, 0.02, 0.45]), np.array([1.0, 0.1, 0.0]) / np.linalg.norm([1.0, 0.1, 0.0]), 0.05

    def cylinder_hit(rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # |(t r - X) - ((t r - X) . a) a| = Rc: a quadratic in t; the normal is the radial part over Rc.
        rp = rays - np.outer(rays @ a, a)
        xp = X - (X @ a) * a
        A, B, C = np.sum(rp * rp, axis=1), rp @ xp, xp @ xp - Rc * Rc
        disc = B * B - A * C
        t = (B - np.sqrt(np.maximum(disc, 0.0))) / A
        P = rays * t[:, None] - X
        return disc > 0.0, (P - np.outer(P @ a, a)) / Rc

    with Simulation(ambient=0.6, diffuse=0.4, ground=False) as lit:
        lit.add_sphere("s", c, R, rgba=(1.0, 0.0, 0.0, 1.0))
        rendered, predicted = _headlight_prediction(lit.render(camera, np.eye(4)), camera, sphere_hit)
        assert len(rendered) > 4000 and np.max(np.abs(rendered - predicted)) < 4.0
        assert rendered.max() > 250 and rendered.min() < 185  # lit face-on, dark at the rim
        lit.clear_targets()
        lit.add_cylinder("c", X, a, Rc, 2.0, rgba=(1.0, 0.0, 0.0, 1.0))
        rendered, predicted = _headlight_prediction(lit.render(camera, np.eye(4)), camera, cylinder_hit)
        assert len(rendered) > 4000 and np.max(np.abs(rendered - predicted)) < 4.0
        assert rendered.max() > 250 and rendered.min() < 185
