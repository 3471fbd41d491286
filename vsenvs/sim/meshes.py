"""Triangle meshes of the curved targets (pure numpy): a geodesic sphere and a many-sided prism.

PyBullet's own ``GEOM_SPHERE`` and ``GEOM_CYLINDER`` reach TinyRenderer as coarse convex hulls (the sphere as the
hull of 42 of its points, 3 to 4 % small in the image), so the simulation draws spheres and cylinders as these
meshes instead. A polyhedron cannot have the outline of a sphere in every view; its vertices are placed slightly
outside the true surface so that the error of the outline is zero on average and small everywhere:

* **sphere** (:func:`sphere_mesh`): a class-I geodesic icosphere whose surface area is that of the sphere,
  ``4 pi R^2``. By Cauchy's projection formula the mean over view directions of the area of a convex body's
  orthographic outline is a quarter of its surface area, so the outline's area is on average exactly the disc's
  ``pi R^2``: the size measured from image moments is unbiased over view directions;
* **cylinder** (:func:`cylinder_mesh`): a closed regular prism whose circumradius is ``R (pi/N) / sin(pi/N)``, the
  value for which the distance from the axis to a limb (the support function of the N-gon), averaged over the
  directions around the axis, is exactly R: image limb lines are unbiased.

:func:`sphere_outline_range` and :func:`limb_distance_range` give the largest residual error of each outline in any
view; :data:`SPHERE_FREQUENCY` and :data:`CYLINDER_SIDES` are the coarsest that keep it within 0.1 % of R.
Triangles are counter-clockwise seen from outside: TinyRenderer culls the others.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from vsenvs._checks import as_array, check_int, check_positive

__all__ = [
    "SPHERE_FREQUENCY",
    "CYLINDER_SIDES",
    "MAX_CYLINDER_SEGMENTS",
    "TriangleMesh",
    "icosphere",
    "sphere_mesh",
    "cylinder_mesh",
    "cylinder_segments",
    "sphere_mesh_scale",
    "prism_scale",
    "projected_area",
    "support_distance",
    "sphere_outline_range",
    "limb_distance_range",
    "fibonacci_directions",
]

SPHERE_FREQUENCY = 13
"""Subdivision frequency of the sphere mesh: 20 f^2 = 3380 triangles, 10 f^2 + 2 = 1692 vertices. The coarsest
whose outline stays within 0.1 % of R in every view (-0.081 % to +0.091 %, :func:`sphere_outline_range`)."""

CYLINDER_SIDES = 58
"""Number of sides of the cylinder prism: the fewest whose limbs stay within 0.1 % of R from the axis in every view
(-0.098 % to +0.049 %, :func:`limb_distance_range`)."""

MAX_CYLINDER_SEGMENTS = 256
"""Upper bound of :func:`cylinder_segments`: 15 000 vertices with 58 sides (PyBullet refused a mesh of 93 000)."""


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """A closed triangle mesh in its body frame.

    Attributes:
        vertices: (V, 3) vertex positions, m.
        normals: (V, 3) unit vertex normals (for shading; flat lighting ignores them).
        triangles: (F, 3) int vertex indices, counter-clockwise seen from outside (outward normals).
    """

    vertices: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray

    def face_normals(self) -> np.ndarray:
        """(F, 3) outward normals of the triangles scaled by twice their area (the cross product of two edges)."""
        a, b, c = (self.vertices[self.triangles[:, k]] for k in range(3))
        return np.cross(b - a, c - a)

    def inradius(self) -> float:
        """Smallest distance from the body origin to the plane of a triangle, m (the inradius of a convex mesh
        around the origin)."""
        n = self.face_normals()
        a = self.vertices[self.triangles[:, 0]]
        return float(np.min(np.einsum("ij,ij->i", n, a) / np.linalg.norm(n, axis=1)))

    def circumradius(self) -> float:
        """Largest distance from the body origin to a vertex, m."""
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))

    def surface_area(self) -> float:
        """Total area of the triangles, m^2."""
        return 0.5 * float(np.linalg.norm(self.face_normals(), axis=1).sum())

    def pybullet_arrays(self) -> dict[str, list]:
        """``vertices``, ``indices`` and ``normals`` keyword arguments of ``pybullet.createVisualShape``."""
        return {"vertices": self.vertices.tolist(), "indices": self.triangles.reshape(-1).astype(int).tolist(),
                "normals": self.normals.tolist()}


def _frozen(a: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


def _check_count(name: str, value: object, minimum: int) -> int:
    return check_int(name, value, minimum=minimum)


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + np.sqrt(5.0)) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
                  [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


@functools.lru_cache(maxsize=8)
def _icosphere_arrays(frequency: int) -> tuple[np.ndarray, np.ndarray]:
    corners, faces = _icosahedron()
    f = frequency
    points: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    # Barycentric grid (i, j) with i + j <= f on each face; local index of (i, j) in row-major order.
    ij = [(i, j) for i in range(f + 1) for j in range(f + 1 - i)]
    local = {key: n for n, key in enumerate(ij)}
    w = np.array([[(f - i - j) / f, i / f, j / f] for i, j in ij])
    local_tris = []
    for i in range(f):
        for j in range(f - i):
            local_tris.append((local[(i, j)], local[(i + 1, j)], local[(i, j + 1)]))
            if i + j < f - 1:
                local_tris.append((local[(i + 1, j)], local[(i + 1, j + 1)], local[(i, j + 1)]))
    local_tris_a = np.array(local_tris, dtype=np.int64)
    for k, face in enumerate(faces):
        points.append(w @ corners[face])
        tris.append(local_tris_a + k * len(ij))
    P = np.vstack(points)
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    # Merge the copies of the points on shared edges and corners.
    _, first, inverse = np.unique(np.round(P, 9), axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    V = P[first[order]]
    T = rank[inverse.reshape(-1)][np.vstack(tris)]
    return _frozen(V), _frozen(T, np.int64)


def icosphere(frequency: int) -> TriangleMesh:
    """Class-I geodesic sphere of unit circumradius: each icosahedron face cut into ``frequency^2`` triangles, the
    points pushed onto the unit sphere.

    Returns:
        A mesh of ``10 f^2 + 2`` vertices (on the unit sphere, normals radial) and ``20 f^2`` triangles.
    """
    f = _check_count("frequency", frequency, 1)
    V, T = _icosphere_arrays(f)
    return TriangleMesh(V, V, T)


@functools.lru_cache(maxsize=8)
def sphere_mesh_scale(frequency: int) -> float:
    """Circumradius of the sphere mesh of unit radius: ``sqrt(4 pi / A)``, A the area of the unit icosphere, so
    that the mesh has the area of the sphere (slightly above 1)."""
    return float(np.sqrt(4.0 * np.pi / icosphere(frequency).surface_area()))


def sphere_mesh(radius: float, frequency: int = SPHERE_FREQUENCY) -> TriangleMesh:
    """Mesh of a sphere of ``radius`` (m) centred on the body origin, with the sphere's surface area.

    Args:
        radius: R, m.
        frequency: subdivision frequency of the icosphere (20 f^2 triangles).

    Returns:
        The icosphere scaled by ``R * sphere_mesh_scale(frequency)``; its mean orthographic outline area over view
        directions is ``pi R^2``.
    """
    R = check_positive("radius", radius)
    unit = icosphere(frequency)
    return TriangleMesh(_frozen(unit.vertices * (R * sphere_mesh_scale(frequency))), unit.normals, unit.triangles)


def prism_scale(sides: int) -> float:
    """Circumradius ``(pi/N) / sin(pi/N)`` of the regular N-gon whose support function averages 1 over directions."""
    a = np.pi / _check_count("sides", sides, 3)
    return float(a / np.sin(a))


def cylinder_segments(radius: float, length: float) -> int:
    """Default number of rings of the cylinder prism: its side cut into segments no longer than the diameter
    (``ceil(length / 2 radius)``, at most :data:`MAX_CYLINDER_SEGMENTS`).

    TinyRenderer scans the bounding box of every front-facing triangle (clipped to the image), so one long side
    face seen obliquely costs a large part of the image. Measured on a 2 m cylinder of radius 3 cm at 0.6 m (median
    render, 2 cores): uncut, 0.4 to 0.8 s at 640 x 480; cut into segments of one diameter, 21 to 32 ms (PyBullet's
    own cylinder: 52 to 84 ms) and 1.2 to 1.5 ms at 84 x 84 (PyBullet's: 1.3 to 2.1 ms).
    """
    R = check_positive("radius", radius)
    L = check_positive("length", length)
    return int(min(max(np.ceil(L / (2.0 * R) - 1e-9), 1), MAX_CYLINDER_SEGMENTS))


def cylinder_mesh(radius: float, length: float, sides: int = CYLINDER_SIDES,
                  segments: int | None = None) -> TriangleMesh:
    """Closed regular prism standing for a cylinder of ``radius`` and ``length`` (m) along the body z axis.

    The prism is centred on the body origin (caps at ``z = -/+ length/2``), has ``sides`` side faces whose
    circumradius is ``R * prism_scale(sides)`` (a vertex on +x), its side cut into ``segments`` equal rings along
    the axis (default :func:`cylinder_segments`), radial normals on the side (smooth shading) and axial normals on
    the caps (flat), hence separate vertices for the side and the caps.

    Returns:
        A mesh of ``N (segments + 3)`` vertices and ``2 N segments + 2 N - 4`` triangles.
    """
    R = check_positive("radius", radius)
    h = 0.5 * check_positive("length", length)
    n = _check_count("sides", sides, 3)
    m = cylinder_segments(R, 2.0 * h) if segments is None else _check_count("segments", segments, 1)
    phi = 2.0 * np.pi * np.arange(n) / n
    ring = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
    rim = R * prism_scale(n) * ring
    z = np.array([0.0, 0.0, 1.0])
    side = (rim[None, :, :] + np.linspace(-h, h, m + 1)[:, None, None] * z).reshape(-1, 3)
    vertices = np.vstack([side, rim - h * z, rim + h * z])
    normals = np.vstack([np.tile(ring, (m + 1, 1)), np.tile(-z, (n, 1)), np.tile(z, (n, 1))])
    # Ring j holds side vertices j n .. j n + n - 1; each quad (k, k + 1) between rings j and j + 1 is two triangles.
    k = np.arange(n)
    lo = (np.arange(m)[:, None] * n + k).reshape(-1)
    lo1 = (np.arange(m)[:, None] * n + (k + 1) % n).reshape(-1)
    quads = np.stack([np.column_stack([lo, lo1, lo1 + n]), np.column_stack([lo, lo1 + n, lo + n])], axis=1)
    fan = np.arange(1, n - 1)
    first = np.zeros(n - 2, dtype=np.int64)
    cap_bottom = np.column_stack([first, fan + 1, fan]) + (m + 1) * n
    cap_top = np.column_stack([first, fan, fan + 1]) + (m + 2) * n
    triangles = np.vstack([quads.reshape(-1, 3), cap_bottom, cap_top]).astype(np.int64)
    return TriangleMesh(_frozen(vertices), _frozen(normals), _frozen(triangles, np.int64))


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (Fibonacci lattice); their mean of any smooth function
    converges to its mean over the sphere."""
    n = _check_count("n", n, 1)
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def projected_area(mesh: TriangleMesh, directions: np.ndarray) -> np.ndarray:
    """Areas (K,) of the orthographic outlines of a closed convex mesh seen along unit ``directions`` (K, 3):
    half the sum over triangles of ``|n_f . d| A_f`` (each point of the outline covers one front and one back
    triangle), m^2."""
    d = as_array("directions", directions, (None, 3))
    return 0.25 * np.abs(d @ mesh.face_normals().T).sum(axis=1)


def support_distance(mesh: TriangleMesh, directions: np.ndarray) -> np.ndarray:
    """Support function (K,) ``max_v v . u`` of the mesh vertices in unit ``directions`` (K, 3), m: the distance
    from the body origin to the tangent plane of normal u."""
    d = as_array("directions", directions, (None, 3))
    return (d @ mesh.vertices.T).max(axis=1)


def sphere_outline_range(frequency: int = SPHERE_FREQUENCY) -> tuple[float, float]:
    """Exact extremes ``(min, max)`` of the relative error of the outline of :func:`sphere_mesh`, in any view.

    The mesh holds the ball of its inradius and lies in the ball of its circumradius (both centred on the sphere's
    centre), so in every view, perspective or orthographic, its outline lies between the outlines of the spheres
    of radius ``R (1 + min)`` and ``R (1 + max)``.
    """
    mesh = sphere_mesh(1.0, frequency)
    return mesh.inradius() - 1.0, mesh.circumradius() - 1.0


def limb_distance_range(sides: int = CYLINDER_SIDES) -> tuple[float, float]:
    """Exact extremes ``(min, max)`` over view directions of the relative error ``h / R - 1`` of the distance from
    the axis to a limb plane of :func:`cylinder_mesh` (a tangent plane parallel to the axis): ``a cot(a) - 1`` when
    the plane holds a side face, ``a / sin(a) - 1`` when it touches one edge only, with ``a = pi / N``."""
    a = np.pi / _check_count("sides", sides, 3)
    return float(a / np.tan(a) - 1.0), float(a / np.sin(a) - 1.0)
