"""Slice geometry shared by the slice-based methods (``slicing``, ``halfangle``).

A slice is the plane {x : n . (x - p) = z} (unit normal n, origin p, depth z in metres)
cut by the media's bounding box: a convex polygon of 3 to 6 vertices (GPU Gems 1, ch. 39).
``count`` slices sit at the midpoints of ``count`` equal intervals of the box's depth
range along n, z_k = z_min + (k + 1/2) d with spacing d = (z_max - z_min) / count.

Opacity correction (the spacing a ray actually crosses between two planes is
D = d / |cos phi|, phi the angle between the ray and n): an opacity a0 authored for a
reference spacing d0 becomes

    a' = 1 - (1 - a0)^(D / d0),

which for a0 = 1 - exp(-sigma_t d0) is exactly 1 - exp(-sigma_t D).
"""

from __future__ import annotations

import numpy as np

#: the 12 edges of a box, as pairs of corner indices (corner i has bit k set for hi in axis k)
_EDGES = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7))


def box_corners(lo, hi) -> np.ndarray:
    """The 8 corners (8, 3) of the box [lo, hi], corner i taking hi in axis k when bit k of i is set."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    idx = np.arange(8)
    bits = np.stack([(idx >> k) & 1 for k in range(3)], axis=-1).astype(bool)
    return np.where(bits, hi, lo)


def depth_range(lo, hi, normal, origin) -> tuple[float, float]:
    """(z_min, z_max): the box's extent along the unit ``normal`` measured from ``origin``."""
    z = (box_corners(lo, hi) - np.asarray(origin, float)) @ np.asarray(normal, float)
    return float(z.min()), float(z.max())


def slice_depths(lo, hi, normal, origin, count: int, near: float = -np.inf):
    """(z (count,), d): the depths of ``count`` slices at the midpoints of equal intervals of
    the box's depth range along ``normal`` (clipped below at ``near``), and their spacing d
    (metres). An empty range (the box entirely before ``near``) gives d = 0 and no slices."""
    z0, z1 = depth_range(lo, hi, normal, origin)
    z0 = max(z0, near)
    if not z1 > z0 or count < 1:
        return np.zeros(0), 0.0
    d = (z1 - z0) / count
    return z0 + (np.arange(count) + 0.5) * d, d


def slice_polygon(lo, hi, normal, origin, z: float) -> np.ndarray:
    """The vertices (m, 3), m in 3..6 (0 when the plane misses the box), of the plane
    n . (x - origin) = z cut by the box [lo, hi], in order around the polygon (counter-
    clockwise seen from the side n points to)."""
    n = np.asarray(normal, float)
    c = box_corners(lo, hi)
    s = (c - np.asarray(origin, float)) @ n - z
    pts = []
    for a, b in _EDGES:
        if (s[a] < 0) != (s[b] < 0):
            f = s[a] / (s[a] - s[b])
            pts.append(c[a] + f * (c[b] - c[a]))
    if len(pts) < 3:
        return np.zeros((0, 3))
    pts = np.array(pts)
    centre = pts.mean(axis=0)
    u = pts[0] - centre
    u /= max(np.linalg.norm(u), 1e-300)
    v = np.cross(n, u)
    ang = np.arctan2((pts - centre) @ v, (pts - centre) @ u)
    return pts[np.argsort(ang)]


def fan_triangles(polygons) -> np.ndarray:
    """Triangle vertices (3 t, 3) of a list of convex polygons, each as a fan from its
    first vertex, polygons in the order given (draw order within one batch)."""
    tris = []
    for p in polygons:
        for i in range(1, len(p) - 1):
            tris += [p[0], p[i], p[i + 1]]
    return np.array(tris, float).reshape(-1, 3)


def grown_box(lo, hi, margin: float = 1e-3):
    """The box grown by ``margin`` of its diagonal on every side: slice polygons drawn from
    it cover every pixel whose ray meets the plane inside the box itself (the density is 0
    in the margin, so the extra fragments add nothing)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pad = margin * float(np.linalg.norm(hi - lo)) + 1e-9
    return lo - pad, hi + pad


def corrected_opacity(a0, spacing, d0):
    """a' = 1 - (1 - a0)^(spacing / d0): an opacity a0 for reference spacing d0 at the
    spacing a ray actually crosses (both metres)."""
    return 1.0 - np.power(1.0 - np.asarray(a0, float), np.asarray(spacing, float) / d0)


def half_angle_axis(view_dir, to_light):
    """Kniss et al.'s slicing axis for a view direction v (from the eye into the scene) and
    the unit direction l toward the light: (h, flipped, cos_half).

    h = normalize(v + l) when v . l >= 0 (the light is behind the medium: the eye buffer
    composites back to front), else h = normalize(-v + l) (flipped: front to back);
    cos_half = h . l = cos(theta' / 2), theta' the angle between the two vectors sliced on
    (v and l, or -v and l). Slices are processed from the light's side (largest h . x first)."""
    v = np.asarray(view_dir, float) / np.linalg.norm(view_dir)
    l_ = np.asarray(to_light, float) / np.linalg.norm(to_light)
    flipped = bool(np.dot(v, l_) < 0.0)
    h = (-v if flipped else v) + l_
    norm = np.linalg.norm(h)
    if norm < 1e-9:  # unreachable: v . l >= 0 or -v . l > 0 keeps them from cancelling
        h = l_
    else:
        h = h / norm
    return h, flipped, float(np.dot(h, l_))
