"""Shadow maps of opaque meshes: the light's projection, a numpy rasteriser, the lookup.

A shadow map stores, per texel, the linear depth (metres along the light's view axis) of
the nearest opaque triangle covering the texel's centre, +inf where none does. The GPU
builds the same map by rasterising the meshes (gpu_shaders/shadow_map_raster.py, depth
test LESS, the linear depth carried to an R32F colour attachment); this module is the
numpy core with the same projection and the same texel centres:

- Projections (OpenGL clip space, window (x, y) = (ndc + 1) / 2 * size, texel (i, j)
  centred at (i + 0.5, j + 0.5), row j = 0 at the bottom):
  sun: orthographic along the light's direction, fitted to the bounds of the media and of
  the meshes (a 0.5% margin); spot: perspective from the light along its axis, square,
  full angle = the cone's (at most 170 degrees), depth range fitted to the same bounds.
  Point lights get no map (their light is not shadowed; the methods warn).
- Rasterisation: window corners snapped to 1/2^SUBPIXEL_BITS texel (llvmpipe's 8-bit
  sub-pixel precision, tests/test_raster.py), a texel is covered when its centre is inside
  the triangle (edge functions; a centre exactly on an edge counts for top and left edges
  only, y up), depth interpolated perspective-correctly d = sum(l_i d_i / w_i) /
  sum(l_i / w_i), the minimum kept; triangles are clipped to the near and far planes.
- Lookup of a point x at linear depth z(x) with bias b (texels; b * texel size in metres,
  times the depth for a spot): lit when z(x) <= map + b. ``pcf`` = 0 reads the texel
  holding x; pcf = k >= 1 averages k x k bilinear-weighted 2x2 comparisons one texel apart
  (k = 1 is hardware percentage-closer filtering). Outside the map: lit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import scene_triangles
from ..model.lights import SpotLight, SunLight

SUBPIXEL_BITS = 8
MAX_SPOT_ANGLE = np.radians(170.0)
MIN_SIZE, MAX_SIZE = 16, 4096


@dataclass(frozen=True)
class LightProjection:
    """One light's shadow-map projection.

    kind: "ortho" (sun) or "perspective" (spot). view: 4x4 world -> light view (looking
    down -z). proj: 4x4 OpenGL projection. size: texels per side. texel: world size of a
    texel (ortho: metres; perspective: metres per metre of depth)."""

    kind: str
    view: np.ndarray
    proj: np.ndarray
    size: int
    texel: float
    near: float
    far: float

    @property
    def view_proj(self) -> np.ndarray:
        return self.proj @ self.view

    def depth_row(self) -> np.ndarray:
        """(4,) r with linear depth z(x) = r . (x, 1) (metres along the view axis)."""
        return -self.view[2]

    def depth(self, x: np.ndarray) -> np.ndarray:
        r = self.depth_row()
        return x[..., 0] * r[0] + x[..., 1] * r[1] + x[..., 2] * r[2] + r[3]

    def clip(self, x: np.ndarray) -> np.ndarray:
        m = self.view_proj
        return x[..., 0:1] * m[:, 0] + x[..., 1:2] * m[:, 1] + x[..., 2:3] * m[:, 2] + m[:, 3]

    def window(self, x: np.ndarray) -> np.ndarray:
        """Window (x, y) in texels (..., 2) of world points x (..., 3)."""
        c = self.clip(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            return (c[..., :2] / c[..., 3:4] * 0.5 + 0.5) * self.size

    def bias_metres(self, bias_texels: float, x: np.ndarray) -> np.ndarray:
        if self.kind == "ortho":
            return np.full(x.shape[:-1], bias_texels * self.texel)
        return bias_texels * self.texel * np.maximum(self.depth(x), 0.0)


def _basis(forward: np.ndarray) -> np.ndarray:
    """Rows right, up, -forward: a rotation whose view looks down -z along ``forward``."""
    f = forward / np.linalg.norm(forward)
    helper = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(f, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    return np.stack([right, up, -f])


def _view(rot: np.ndarray, eye: np.ndarray) -> np.ndarray:
    v = np.eye(4)
    v[:3, :3] = rot
    v[:3, 3] = -rot @ eye
    return v


def _corners(scene) -> np.ndarray:
    boxes = [m.bounds() for m in scene.media] + [(mesh.vertices.min(axis=0), mesh.vertices.max(axis=0))
                                                for mesh in scene.meshes if len(mesh.vertices)]
    out = []
    for lo, hi in boxes:
        out.append(np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T)
    return np.concatenate(out)


def light_projection(scene, light, size: int) -> LightProjection | None:
    """The shadow-map projection of ``light`` (None for a point light)."""
    size = int(size)
    if not (MIN_SIZE <= size <= MAX_SIZE):
        raise InputError(f"shadow map size must be in [{MIN_SIZE}, {MAX_SIZE}] texels, got {size}")
    corners = _corners(scene)
    if isinstance(light, SunLight):
        rot = _basis(light.direction)
        centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
        reach = float(np.linalg.norm(corners - centre, axis=1).max()) + 1.0
        view = _view(rot, centre - reach * light.direction)
        vc = corners @ view[:3, :3].T + view[:3, 3]
        lo, hi = vc.min(axis=0), vc.max(axis=0)
        pad = 0.005 * (hi - lo).max()
        (l, b), (r, t) = lo[:2] - pad, hi[:2] + pad
        near, far = -hi[2] - pad, -lo[2] + pad
        p = np.eye(4)
        p[0, 0], p[1, 1], p[2, 2] = 2 / (r - l), 2 / (t - b), -2 / (far - near)
        p[0, 3], p[1, 3], p[2, 3] = -(r + l) / (r - l), -(t + b) / (t - b), -(far + near) / (far - near)
        return LightProjection("ortho", view, p, size, float(max(r - l, t - b)) / size, float(near), float(far))
    if isinstance(light, SpotLight):
        return _perspective(corners, light.position, light.direction, 0.5 * min(light.spot_size, MAX_SPOT_ANGLE), size)
    return None


def _perspective(corners, position, forward, half: float, size: int) -> LightProjection:
    """A square perspective projection from ``position`` along ``forward``, full angle
    2 half, its depth range fitted to the corners."""
    rot = _basis(np.asarray(forward, float))
    view = _view(rot, np.asarray(position, float))
    vc = corners @ view[:3, :3].T + view[:3, 3]
    far = float(max(-vc[:, 2].min(), 1e-3)) * 1.01
    near = 1e-3 * far
    f = 1.0 / np.tan(half)
    p = np.zeros((4, 4))
    p[0, 0] = p[1, 1] = f
    p[2, 2], p[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    p[3, 2] = -1.0
    return LightProjection("perspective", view, p, size, 2.0 * np.tan(half) / size, near, far)


#: the cube faces' axes, in face order +x, -x, +y, -y, +z, -z
CUBE_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def cube_projections(scene, light, size: int) -> tuple:
    """A point light's six 90-degree perspective faces along CUBE_AXES (each face's right
    and up axes are world axes, so a direction lies in the face of its dominant axis)."""
    if not (MIN_SIZE <= int(size) <= MAX_SIZE):
        raise InputError(f"shadow map size must be in [{MIN_SIZE}, {MAX_SIZE}] texels, got {size}")
    corners = _corners(scene)
    return tuple(_perspective(corners, light.position, axis, np.pi / 4, int(size)) for axis in CUBE_AXES)


def cube_face(rel: np.ndarray) -> np.ndarray:
    """Face index (K,) of directions rel (K, 3) from the light: the dominant axis (x before
    y before z on ties), + before - (a zero component counts as +)."""
    a = np.abs(rel)
    axis = np.where((a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2]), 0, np.where(a[:, 1] >= a[:, 2], 1, 2))
    neg = rel[np.arange(len(rel)), axis] < 0
    return 2 * axis + neg


# --------------------------------------------------------------------------- rasteriser


def _clip_polygon(poly: np.ndarray, sign: float) -> np.ndarray:
    """Clip a polygon (k, 5) = (clip x y z w, depth) to sign * z <= w (near: -1, far: +1)."""
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        da, db = a[3] - sign * a[2], b[3] - sign * b[2]
        if da >= 0:
            out.append(a)
        if (da >= 0) != (db >= 0):
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out).reshape(-1, 5)


def _clipped_triangles(tris: np.ndarray, lp: LightProjection) -> np.ndarray:
    """(F', 3, 5) triangles (clip xyzw, linear depth) inside the near and far planes."""
    if len(tris) == 0:
        return np.zeros((0, 3, 5))
    c = lp.clip(tris)
    v = np.concatenate([c, lp.depth(tris)[..., None]], axis=-1)
    inside = (c[..., 3] + c[..., 2] >= 0) & (c[..., 3] - c[..., 2] >= 0)
    full = inside.all(axis=1)
    out = [v[full]]
    for tri in v[~full & inside.any(axis=1)]:
        poly = _clip_polygon(_clip_polygon(tri, -1.0), 1.0)
        for k in range(1, len(poly) - 1):
            out.append(np.stack([poly[0], poly[k], poly[k + 1]])[None])
    return np.concatenate(out)


def _owns_edge(ex: float, ey: float) -> bool:
    """Top-left rule for an edge vector (ex, ey) of a counter-clockwise triangle, y up:
    a left edge goes down (ey < 0), a top edge is horizontal going left (ey == 0, ex < 0)."""
    return ey < 0 or (ey == 0 and ex < 0)


def rasterise(tris: np.ndarray, lp: LightProjection) -> np.ndarray:
    """The shadow map (size, size) float32 of triangles (F, 3, 3): linear depth of the
    nearest covering triangle at each texel centre, +inf where none; row 0 at the bottom."""
    n = lp.size
    depth = np.full((n, n), np.inf)
    snap = 2.0**SUBPIXEL_BITS
    for tri in _clipped_triangles(np.asarray(tris, float), lp):
        w = tri[:, 3]
        xy = np.round((tri[:, :2] / w[:, None] * 0.5 + 0.5) * n * snap) / snap
        area = (xy[1, 0] - xy[0, 0]) * (xy[2, 1] - xy[0, 1]) - (xy[1, 1] - xy[0, 1]) * (xy[2, 0] - xy[0, 0])
        if area == 0:
            continue
        if area < 0:  # make it counter-clockwise
            xy, tri, w = xy[[0, 2, 1]], tri[[0, 2, 1]], w[[0, 2, 1]]
            area = -area
        i0, j0 = np.maximum(np.floor(xy.min(axis=0) - 0.5).astype(int), 0)
        i1, j1 = np.minimum(np.ceil(xy.max(axis=0) - 0.5).astype(int), n - 1)
        if i1 < i0 or j1 < j0:
            continue
        px, py = np.meshgrid(np.arange(i0, i1 + 1) + 0.5, np.arange(j0, j1 + 1) + 0.5)
        lam = []
        covered = np.ones(px.shape, bool)
        for k in range(3):
            a, b = xy[(k + 1) % 3], xy[(k + 2) % 3]  # the edge opposite corner k
            e = (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
            covered &= (e > 0) | ((e == 0) & _owns_edge(b[0] - a[0], b[1] - a[1]))
            lam.append(e / area)
        if not covered.any():
            continue
        inv_w = sum(lam[k] / w[k] for k in range(3))
        d = sum(lam[k] * tri[k, 4] / w[k] for k in range(3)) / inv_w
        block = depth[j0:j1 + 1, i0:i1 + 1]
        np.minimum(block, np.where(covered, d, np.inf), out=block)
    return depth.astype(np.float32)


# --------------------------------------------------------------------------- maps of a scene


@dataclass(frozen=True)
class ShadowMaps:
    """Per light of a scene: its projection and map (None for point lights)."""

    projections: tuple
    maps: tuple

    def unshadowed(self) -> list[int]:
        return [k for k, p in enumerate(self.projections) if p is None]


def build(scene, size: int, raster=None) -> ShadowMaps:
    """The scene's shadow maps. raster: (triangles, LightProjection) -> map; default the
    numpy ``rasterise`` (the GPU family passes its own)."""
    tris, _ = scene_triangles(scene.meshes)
    projs = tuple(light_projection(scene, light, size) for light in scene.lights)
    draw = raster or rasterise
    maps = tuple(None if p is None else (np.full((p.size, p.size), np.inf, np.float32) if len(tris) == 0
                                         else np.asarray(draw(tris, p), np.float32)) for p in projs)
    return ShadowMaps(projs, maps)


def lookup(depth_map: np.ndarray, lp: LightProjection, x: np.ndarray, bias: float, pcf: int) -> np.ndarray:
    """Visibility in [0, 1] (...,) of world points x (..., 3) (see the module docstring)."""
    n = lp.size
    win = lp.window(x)
    z = lp.depth(x) - lp.bias_metres(bias, x)
    flat = depth_map.ravel()

    def lit(i, j):
        inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        stored = flat[np.clip(j, 0, n - 1) * n + np.clip(i, 0, n - 1)]
        return np.where(inside, z <= stored, True)

    if pcf <= 0:
        with np.errstate(invalid="ignore"):
            i, j = np.floor(win[..., 0]).astype(np.int64), np.floor(win[..., 1]).astype(np.int64)
        return lit(i, j).astype(float)
    out = np.zeros(x.shape[:-1])
    taps = np.arange(pcf) - 0.5 * (pcf - 1)
    for dy in taps:
        for dx in taps:
            p = win - 0.5 + np.array([dx, dy])
            base = np.floor(p)
            f = p - base
            i, j = base[..., 0].astype(np.int64), base[..., 1].astype(np.int64)
            fx, fy = f[..., 0], f[..., 1]
            out += ((1 - fx) * (1 - fy) * lit(i, j) + fx * (1 - fy) * lit(i + 1, j)
                    + (1 - fx) * fy * lit(i, j + 1) + fx * fy * lit(i + 1, j + 1))
    return out / (pcf * pcf)


def texel_filter(at, win_xy: np.ndarray, bilinear: bool) -> np.ndarray:
    """A per-texel function ``at(i, j)`` (integer texel columns and rows) read at the
    continuous window positions win_xy (N, 2) (texel centres at integer + 0.5): the texel
    under each point, or the bilinear blend of the four nearest (as GL LINEAR)."""
    if not bilinear:
        return at(np.floor(win_xy[:, 0]).astype(np.int64), np.floor(win_xy[:, 1]).astype(np.int64))
    p = win_xy - 0.5
    base = np.floor(p)
    f = p - base
    i, j = base[:, 0].astype(np.int64), base[:, 1].astype(np.int64)
    fx, fy = f[:, 0], f[:, 1]
    return ((1 - fx) * (1 - fy) * at(i, j) + fx * (1 - fy) * at(i + 1, j)
            + (1 - fx) * fy * at(i, j + 1) + fx * fy * at(i + 1, j + 1))
