"""A compiled ray caster of the suite's analytic targets: the ``renderer="raycast"`` of :class:`~vsenvs.sim.Simulation`.

Every scene the environments build is made of a few analytic surfaces: spheres (point markers and the sphere
target), closed cylinders (the cylinder target, posts, the discs of a planar target), boxes (the plate of a planar
target), flat polygons, and textured rectangles (textured planes, the faces of textured boxes). Each pixel's ray,
through the pixel centre of the pinhole model of :mod:`vsenvs.camera` (direction ``((u - cx)/fx, (v - cy)/fy, 1)``
in the camera frame), is intersected with every surface whose image bounding box holds the pixel; the nearest hit
between the clipping planes gives the pixel's colour and its depth. Because the direction's z component is 1, the
ray parameter of a hit *is* its depth Z along the optical axis, in metres.

Colours follow TinyRenderer under the suite's flat lighting (ambient 1, no diffuse or specular term): a surface
of RGBA colour ``c`` draws ``int(float32(c) * 255)`` in each channel (measured for every k/40 and the suite's
colours), a textured surface its nearest texel's grey level (the lookup of
:meth:`~vsenvs.sim.textures.TexturedRect.luminance`), the background white at depth ``far``.

Scenes are packed once into flat arrays (:func:`pack_scene`, :func:`concat_scenes`) and several scenes are rendered
from one camera each in one compiled call (:func:`render_scenes`): ``(N, H, W, 3)`` uint8 and ``(N, H, W)``
float64 depth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from vsenvs.sim.targets import CylinderTarget, PlaneTarget, PointsTarget, SphereTarget, Target
from vsenvs.sim.textures import TexturedBoxTarget, TexturedPlaneTarget, TexturedRect

__all__ = ["PackedScene", "pack_scene", "concat_scenes", "render_scenes", "flat_colour", "luminance", "EMPTY_SCENE",
           "SPHERE", "CYLINDER", "BOX", "RECT", "POLYGON"]

SPHERE, CYLINDER, BOX, RECT, POLYGON = 0, 1, 2, 3, 4
"""Primitive kinds of a :class:`PackedScene` (each in its own frame o): a sphere of radius ``p0`` centred on o; a
closed cylinder of radius ``p0`` along z_o from ``-p1`` to ``p1``; a box of half extents ``(p0, p1, p2)``; a
rectangle ``|x| <= p0, |y| <= p1`` in z_o = 0, seen from both sides when ``p2 > 0`` (else from +z_o only); a
two-sided polygon in z_o = 0 with vertices ``poly[p0 : p0 + p1]``."""


class PackedScene(NamedTuple):
    """The flat arrays of one or more scenes (P primitives), as :func:`render_scenes` reads them.

    Attributes:
        kind: (P,) int64 primitive kinds (:data:`SPHERE` ... :data:`POLYGON`).
        oMw: (P, 4, 4) pose of the world in each primitive's frame.
        params: (P, 3) the kind's parameters, m (see :data:`SPHERE`).
        bound: (P, 4) world centre (m) and radius (m) of a sphere enclosing the primitive.
        colour: (P, 3) uint8 colour of flat primitives.
        texture: (P, 3) int64 ``(offset, rows, cols)`` of a rectangle's texture in ``texels``; offset -1 if flat.
        texels: (T,) uint8 grey levels of every texture, row-major, concatenated.
        poly: (Q, 2) float64 polygon vertices, o-frame metres, concatenated.
        start: (S + 1,) int64: the primitives of scene s are ``start[s] : start[s + 1]``.
    """

    kind: np.ndarray
    oMw: np.ndarray
    params: np.ndarray
    bound: np.ndarray
    colour: np.ndarray
    texture: np.ndarray
    texels: np.ndarray
    poly: np.ndarray
    start: np.ndarray


def flat_colour(rgba: Sequence[float]) -> np.ndarray:
    """(3,) uint8 colour TinyRenderer draws for an RGBA colour under flat lighting: ``int(float32(c) * 255)``."""
    c = np.asarray(rgba[:3], dtype=np.float32) * np.float32(255.0)
    return c.astype(np.uint8)


def _inv(M: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    R = M[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ M[:3, 3]
    return out


class _Builder:
    def __init__(self) -> None:
        self.kind: list[int] = []
        self.oMw: list[np.ndarray] = []
        self.params: list[tuple[float, float, float]] = []
        self.bound: list[np.ndarray] = []
        self.colour: list[np.ndarray] = []
        self.texture: list[tuple[int, int, int]] = []
        self.texels: list[np.ndarray] = []
        self.n_texels = 0
        self.poly: list[np.ndarray] = []
        self.n_poly = 0

    def add(self, kind: int, wMo: np.ndarray, params: tuple[float, float, float], radius: float, centre: np.ndarray,
            colour: np.ndarray, texture: tuple[int, int, int] = (-1, 0, 0)) -> None:
        self.kind.append(kind)
        self.oMw.append(_inv(wMo))
        self.params.append(params)
        self.bound.append(np.array([*centre, radius], dtype=np.float64))
        self.colour.append(colour)
        self.texture.append(texture)

    def add_texture(self, tex: np.ndarray) -> tuple[int, int, int]:
        rows, cols = tex.shape
        off = self.n_texels
        self.texels.append(np.ascontiguousarray(tex, dtype=np.uint8).reshape(-1))
        self.n_texels += rows * cols
        return off, rows, cols

    def rect(self, rect: TexturedRect) -> None:
        w, h = (float(s) for s in rect.size)
        self.add(RECT, np.asarray(rect.wMf), (0.5 * w, 0.5 * h, 1.0 if rect.two_sided else 0.0),
                 0.5 * math.hypot(w, h), rect.wMf[:3, 3], np.full(3, 255, np.uint8), self.add_texture(rect.texture))

    def target(self, t: Target) -> None:
        if isinstance(t, PointsTarget):
            col = flat_colour(t.rgba)
            for P in t.points:
                M = np.eye(4)
                M[:3, 3] = P
                self.add(SPHERE, M, (t.radius, 0.0, 0.0), t.radius, P, col)
        elif isinstance(t, SphereTarget):
            M = np.eye(4)
            M[:3, 3] = t.center
            self.add(SPHERE, M, (t.radius, 0.0, 0.0), t.radius, t.center, flat_colour(t.rgba))
        elif isinstance(t, CylinderTarget):
            M = np.eye(4)
            M[:3, :3] = t.wRo
            M[:3, 3] = t.center
            h = 0.5 * t.length
            self.add(CYLINDER, M, (t.radius, h, 0.0), math.hypot(t.radius, h), t.center, flat_colour(t.rgba))
        elif isinstance(t, PlaneTarget):
            self._plane(t)
        elif isinstance(t, (TexturedPlaneTarget, TexturedBoxTarget)):
            for rect in t.rects:
                self.rect(rect)
        else:  # pragma: no cover - every Target kind is handled above
            raise TypeError(f"no ray-cast model for targets of kind {type(t).__name__}")

    def _plane(self, t: PlaneTarget) -> None:
        """The layers of :class:`~vsenvs.sim.targets.PlaneTarget`: plate, polygon, discs."""
        M = np.asarray(t.wMo)
        n = M[:3, 2]
        half = (0.5 * float(t.size[0]), 0.5 * float(t.size[1]), 0.5 * PlaneTarget.PLATE_THICKNESS)
        plate = M.copy()
        plate[:3, 3] = M[:3, 3] - (PlaneTarget.PLATE_GAP + half[2]) * n
        self.add(BOX, plate, half, math.sqrt(sum(h * h for h in half)), plate[:3, 3], flat_colour(t.rgba))
        if t.polygon is not None:
            poly = np.ascontiguousarray(t.polygon, dtype=np.float64)
            self.add(POLYGON, M, (float(self.n_poly), float(len(poly)), 0.0),
                     float(np.max(np.linalg.norm(poly, axis=1))), M[:3, 3], flat_colour(t.shape_rgba))
            self.poly.append(poly)
            self.n_poly += len(poly)
        if t.points is not None:
            col = flat_colour(t.point_rgba)
            hd = 0.5 * PlaneTarget.DISC_THICKNESS
            for c in t.world_points:
                D = M.copy()
                D[:3, 3] = c
                self.add(CYLINDER, D, (t.point_radius, hd, 0.0), math.hypot(t.point_radius, hd), c, col)

    def _texels(self) -> np.ndarray:
        """Every texture's texels, concatenated; one texture is read in place (like the target record that holds
        it): a reset that redraws a scene of one large texture (PhotometricServo's 12 megatexels) copies nothing."""
        if len(self.texels) == 1:
            return self.texels[0]
        return np.concatenate(self.texels) if self.texels else np.zeros(0, np.uint8)

    def packed(self) -> PackedScene:
        P = len(self.kind)
        return PackedScene(
            np.array(self.kind, dtype=np.int64),
            np.array(self.oMw, dtype=np.float64).reshape(P, 4, 4),
            np.array(self.params, dtype=np.float64).reshape(P, 3),
            np.array(self.bound, dtype=np.float64).reshape(P, 4),
            np.array(self.colour, dtype=np.uint8).reshape(P, 3),
            np.array(self.texture, dtype=np.int64).reshape(P, 3),
            self._texels(),
            np.concatenate(self.poly).reshape(-1, 2) if self.poly else np.zeros((0, 2)),
            np.array([0, P], dtype=np.int64),
        )


def pack_scene(targets: Sequence[Target]) -> PackedScene:
    """The :class:`PackedScene` of one scene made of the given target records."""
    b = _Builder()
    for t in targets:
        b.target(t)
    return b.packed()


EMPTY_SCENE = pack_scene(())
"""A scene without targets (renders the white background)."""


def concat_scenes(scenes: Sequence[PackedScene]) -> PackedScene:
    """One :class:`PackedScene` holding the given one-scene packs as its scenes, in order (texture and polygon
    offsets shifted)."""
    if len(scenes) == 1:
        return scenes[0]
    tex = [s.texture.copy() for s in scenes]
    params = [s.params.copy() for s in scenes]
    toff = poff = 0
    for k, s in enumerate(scenes):
        flat = tex[k][:, 0] >= 0
        tex[k][flat, 0] += toff
        is_poly = s.kind == POLYGON
        params[k][is_poly, 0] += poff
        toff += len(s.texels)
        poff += len(s.poly)
    counts = np.array([len(s.kind) for s in scenes], dtype=np.int64)
    return PackedScene(
        np.concatenate([s.kind for s in scenes]),
        np.concatenate([s.oMw for s in scenes]),
        np.concatenate(params),
        np.concatenate([s.bound for s in scenes]),
        np.concatenate([s.colour for s in scenes]),
        np.concatenate(tex),
        np.concatenate([s.texels for s in scenes]),
        np.concatenate([s.poly for s in scenes]),
        np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
    )


# ---------------------------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _nearer_root(a: float, b: float, c: float, tmin: float) -> float:
    """The smallest root >= tmin of ``a t^2 + 2 b t + c`` (inf if none)."""
    disc = b * b - a * c
    if disc < 0.0 or a <= 0.0:
        return math.inf
    s = math.sqrt(disc)
    t = (-b - s) / a
    if t >= tmin:
        return t
    t = (-b + s) / a
    return t if t >= tmin else math.inf


@njit(cache=True)
def _hit(kind: int, o0: float, o1: float, o2: float, d0: float, d1: float, d2: float, p0: float, p1: float,
         p2: float, tmin: float) -> tuple[float, float, float]:
    """``(t, x, y)``: the nearest ray parameter >= tmin where ``o + t d`` (object frame) meets the primitive (inf if
    it misses) and the hit point's x_o, y_o (the texture coordinates of a rectangle). For a polygon, the hit of its
    plane (the caller tests the polygon). Scalars only: a call that passes arrays costs reference counting."""
    inf = math.inf
    if kind == SPHERE:
        t = _nearer_root(d0 * d0 + d1 * d1 + d2 * d2, o0 * d0 + o1 * d1 + o2 * d2,
                         o0 * o0 + o1 * o1 + o2 * o2 - p0 * p0, tmin)
        return t, 0.0, 0.0
    if kind == CYLINDER:
        best = inf
        a = d0 * d0 + d1 * d1
        b = o0 * d0 + o1 * d1
        c = o0 * o0 + o1 * o1 - p0 * p0
        disc = b * b - a * c
        if a > 0.0 and disc >= 0.0:
            s = math.sqrt(disc)
            for t in ((-b - s) / a, (-b + s) / a):  # the side, nearer crossing first
                if t >= tmin and abs(o2 + t * d2) <= p1:
                    best = t
                    break
        if d2 != 0.0:
            for zc in (p1, -p1):
                t = (zc - o2) / d2
                if tmin <= t < best:
                    x = o0 + t * d0
                    y = o1 + t * d1
                    if x * x + y * y <= p0 * p0:
                        best = t
        return best, 0.0, 0.0
    if kind == BOX:
        t0 = -inf
        t1 = inf
        for k in range(3):
            h = p0 if k == 0 else (p1 if k == 1 else p2)
            ok = o0 if k == 0 else (o1 if k == 1 else o2)
            dk = d0 if k == 0 else (d1 if k == 1 else d2)
            if dk == 0.0:
                if abs(ok) > h:
                    return inf, 0.0, 0.0
            else:
                a = (-h - ok) / dk
                b = (h - ok) / dk
                if a > b:
                    a, b = b, a
                t0 = max(t0, a)
                t1 = min(t1, b)
        if t0 > t1:
            return inf, 0.0, 0.0
        if t0 >= tmin:
            return t0, 0.0, 0.0
        return (t1, 0.0, 0.0) if t1 >= tmin else (inf, 0.0, 0.0)
    # planar kinds: the plane z_o = 0
    if d2 == 0.0:
        return inf, 0.0, 0.0
    if kind == RECT and p2 <= 0.0 and o2 <= 0.0:
        return inf, 0.0, 0.0  # a one-sided rectangle seen from behind
    t = -o2 / d2
    if t < tmin:
        return inf, 0.0, 0.0
    x = o0 + t * d0
    y = o1 + t * d1
    if kind == RECT and (abs(x) > p0 or abs(y) > p1):
        return inf, 0.0, 0.0
    return t, x, y


@njit(cache=True)
def _render(kind: np.ndarray, oMw: np.ndarray, params: np.ndarray, bound: np.ndarray, colour: np.ndarray,
            texture: np.ndarray, texels: np.ndarray, poly: np.ndarray, start: np.ndarray, wMc: np.ndarray,
            fx: float, fy: float, cx: float, cy: float, near: float, far: float, rgb: np.ndarray,
            depth: np.ndarray) -> None:
    N, H, W = rgb.shape[:3]
    shared = depth.shape[0] == 1  # one z-buffer reused for every image (their depths are not wanted)
    o = np.empty(3)
    oRc = np.empty((3, 3))
    C = np.empty(3)
    for n in range(N):
        zb = depth[0] if shared else depth[n]
        zb[:, :] = far
        rgb[n] = 255
        cam = wMc[n]
        for i in range(start[n], start[n + 1]):
            M = oMw[i]
            # the camera in the primitive's frame: oMc = oMw wMc
            for r in range(3):
                for c in range(3):
                    oRc[r, c] = M[r, 0] * cam[0, c] + M[r, 1] * cam[1, c] + M[r, 2] * cam[2, c]
                o[r] = M[r, 0] * cam[0, 3] + M[r, 1] * cam[1, 3] + M[r, 2] * cam[2, 3] + M[r, 3]
            # image bounding box of the enclosing sphere (camera frame centre C, radius R)
            for r in range(3):
                C[r] = (cam[0, r] * (bound[i, 0] - cam[0, 3]) + cam[1, r] * (bound[i, 1] - cam[1, 3])
                        + cam[2, r] * (bound[i, 2] - cam[2, 3]))
            R = bound[i, 3]
            if C[2] + R < near or C[2] - R > far:
                continue
            u0, u1, v0, v1 = 0, W - 1, 0, H - 1
            if C[2] - R > near:
                zlo = C[2] - R
                xmin = min((C[0] - R) / zlo, (C[0] - R) / (C[2] + R))
                xmax = max((C[0] + R) / zlo, (C[0] + R) / (C[2] + R))
                ymin = min((C[1] - R) / zlo, (C[1] - R) / (C[2] + R))
                ymax = max((C[1] + R) / zlo, (C[1] + R) / (C[2] + R))
                u0 = max(u0, int(math.floor(cx + fx * xmin)) - 1)
                u1 = min(u1, int(math.ceil(cx + fx * xmax)) + 1)
                v0 = max(v0, int(math.floor(cy + fy * ymin)) - 1)
                v1 = min(v1, int(math.ceil(cy + fy * ymax)) + 1)
            k = kind[i]
            p0, p1, p2 = params[i, 0], params[i, 1], params[i, 2]
            first, m = int(p0), int(p1)  # a polygon's vertices
            o0, o1, o2 = o[0], o[1], o[2]
            if k == CYLINDER or k == BOX or k == RECT:
                # tighter: the image bounding box of the primitive's box in its frame (half extents e), when all
                # of its corners are ahead of the near plane; corner c in the camera frame is oRc^T (c - o)
                e0, e1 = p0, (p0 if k == CYLINDER else p1)
                e2 = p1 if k == CYLINDER else (p2 if k == BOX else 0.0)
                ahead = True
                xmin = ymin = math.inf
                xmax = ymax = -math.inf
                for corner in range(8):
                    q0 = (e0 if corner & 1 else -e0) - o0
                    q1 = (e1 if corner & 2 else -e1) - o1
                    q2 = (e2 if corner & 4 else -e2) - o2
                    zc = oRc[0, 2] * q0 + oRc[1, 2] * q1 + oRc[2, 2] * q2
                    if zc <= near:
                        ahead = False
                        break
                    xc = (oRc[0, 0] * q0 + oRc[1, 0] * q1 + oRc[2, 0] * q2) / zc
                    yc = (oRc[0, 1] * q0 + oRc[1, 1] * q1 + oRc[2, 1] * q2) / zc
                    xmin, xmax = min(xmin, xc), max(xmax, xc)
                    ymin, ymax = min(ymin, yc), max(ymax, yc)
                if ahead:
                    u0 = max(u0, int(math.floor(cx + fx * xmin)) - 1)
                    u1 = min(u1, int(math.ceil(cx + fx * xmax)) + 1)
                    v0 = max(v0, int(math.floor(cy + fy * ymin)) - 1)
                    v1 = min(v1, int(math.ceil(cy + fy * ymax)) + 1)
            toff, trows, tcols = texture[i, 0], texture[i, 1], texture[i, 2]
            for v in range(v0, v1 + 1):
                yn = (v - cy) / fy
                for u in range(u0, u1 + 1):
                    xn = (u - cx) / fx
                    t, x, y = _hit(k, o0, o1, o2, oRc[0, 0] * xn + oRc[0, 1] * yn + oRc[0, 2],
                                   oRc[1, 0] * xn + oRc[1, 1] * yn + oRc[1, 2],
                                   oRc[2, 0] * xn + oRc[2, 1] * yn + oRc[2, 2], p0, p1, p2, near)
                    if t < zb[v, u] and k == POLYGON:  # even-odd crossing test of the polygon's vertices
                        inside = False
                        j = first + m - 1
                        for q in range(first, first + m):
                            xi, yi = poly[q, 0], poly[q, 1]
                            xj, yj = poly[j, 0], poly[j, 1]
                            if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
                                inside = not inside
                            j = q
                        if not inside:
                            t = math.inf
                    if t < zb[v, u]:
                        zb[v, u] = t
                        if toff >= 0:
                            col = int(math.floor((x + p0) * (tcols / (2.0 * p0))))
                            row = int(math.floor((y + p1) * (trows / (2.0 * p1))))
                            col = min(max(col, 0), tcols - 1)
                            row = min(max(row, 0), trows - 1)
                            g = texels[toff + row * tcols + col]
                            rgb[n, v, u, 0] = g
                            rgb[n, v, u, 1] = g
                            rgb[n, v, u, 2] = g
                        else:
                            rgb[n, v, u, 0] = colour[i, 0]
                            rgb[n, v, u, 1] = colour[i, 1]
                            rgb[n, v, u, 2] = colour[i, 2]


def render_scenes(scene: PackedScene, wMc: np.ndarray, fx: float, fy: float, cx: float, cy: float, width: int,
                  height: int, near: float, far: float, depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Images and depths of the S scenes of ``scene``, scene s seen from camera pose ``wMc[s]``.

    Args:
        scene: packed scenes (:func:`pack_scene`, :func:`concat_scenes`).
        wMc: (S, 4, 4) camera poses in the world (camera frame: z forward, x right, y down); checked by the caller.
        fx, fy, cx, cy: intrinsics, pixels (centre of the top-left pixel at (0, 0)).
        width, height: image size, pixels.
        near, far: clipping distances along the optical axis, m.
        depth: return the depths (else one z-buffer serves every image, and None is returned for them).

    Returns:
        ``(rgb, Z)``: (S, H, W, 3) uint8 and (S, H, W) float64 depth along the optical axis (m; ``far`` where no
        surface nearer than ``far`` and at least ``near`` ahead is seen, the pixel white there).
    """
    S = len(scene.start) - 1
    rgb = np.empty((S, height, width, 3), dtype=np.uint8)
    Z = np.empty((S if depth else 1, height, width), dtype=np.float64)
    _render(scene.kind, scene.oMw, scene.params, scene.bound, scene.colour, scene.texture, scene.texels, scene.poly,
            scene.start, np.ascontiguousarray(wMc, dtype=np.float64).reshape(S, 4, 4), float(fx), float(fy),
            float(cx), float(cy), float(near), float(far), rgb, Z)
    return rgb, (Z if depth else None)


@njit(cache=True)
def _luminance(rgb: np.ndarray, w_r: float, w_b: float, out: np.ndarray) -> None:
    H, W = out.shape
    for i in range(H):
        for j in range(W):
            g = float(rgb[i, j, 1])
            # the operations of numpy's ``g + w_r (r - g) + w_b (b - g)`` on float64, in the same order
            out[i, j] = g + w_r * (float(rgb[i, j, 0]) - g) + w_b * (float(rgb[i, j, 2]) - g)


def luminance(rgb: np.ndarray, weights: Sequence[float]) -> np.ndarray:
    """(H, W) float64 luminance ``G + w_R (R - G) + w_B (B - G)`` of an (H, W, 3) uint8 image, with ``weights`` =
    (w_R, w_G, w_B) summing to 1 (so exact, G, where R = G = B), in one compiled pass: the same operations, in the
    same order, as that expression on float64 arrays (hence the same bits), without its five temporary images."""
    out = np.empty(rgb.shape[:2])
    _luminance(np.ascontiguousarray(rgb), float(weights[0]), float(weights[2]), out)
    return out
