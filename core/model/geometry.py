"""Ray intersections with boxes and opaque triangle meshes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SceneError


def intersect_aabb(o: np.ndarray, d: np.ndarray, lo, hi):
    """Slab test. Returns (t_enter, t_exit) per ray, metres along unit d; a miss has
    t_exit < t_enter. t_enter may be negative when the origin is inside."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t0 = (np.asarray(lo) - o) * inv
        t1 = (np.asarray(hi) - o) * inv
    tmin = np.nan_to_num(np.minimum(t0, t1), nan=-np.inf)
    tmax = np.nan_to_num(np.maximum(t0, t1), nan=np.inf)
    return tmin.max(axis=-1), tmax.min(axis=-1)


@dataclass(frozen=True)
class Mesh:
    """Opaque triangle mesh with a diffuse RGB albedo.

    vertices: (V, 3) world metres. faces: (F, 3) vertex indices. ``specular`` (k_s, 0..1)
    and ``roughness`` (Blender's, 0..1) add a Phong lobe that only ``analytic`` and
    ``single_reference`` shade (core/numerics/specular_table.py); the default is diffuse only.
    """

    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    albedo: np.ndarray = (0.5, 0.5, 0.5)
    name: str = "mesh"
    specular: float = field(default=0.0, metadata={"fingerprint_omit_default": True})
    roughness: float = field(default=0.5, metadata={"fingerprint_omit_default": True})

    def __post_init__(self):
        v = np.asarray(self.vertices, float)
        f = np.asarray(self.faces, np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise SceneError("a mesh needs (V, 3) vertices and (F, 3) faces")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise SceneError("mesh face indices out of range")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "albedo", np.broadcast_to(np.asarray(self.albedo, float), (3,)).copy())
        if not (0.0 <= float(self.specular) <= 1.0 and 0.0 <= float(self.roughness) <= 1.0):
            raise SceneError(f"mesh {self.name}: specular and roughness must lie in [0, 1] "
                             f"(got {self.specular}, {self.roughness})")
        object.__setattr__(self, "specular", float(self.specular))
        object.__setattr__(self, "roughness", float(self.roughness))

    @classmethod
    def box(cls, lo, hi, albedo=(0.5, 0.5, 0.5), name="box") -> Mesh:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        c = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
        v = lo + c * (hi - lo)
        quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
        f = [t for a, b, cc, d in quads for t in ((a, b, cc), (a, cc, d))]
        return cls(v, np.array(f), albedo, name)

    def triangles(self) -> np.ndarray:
        """(F, 3, 3) triangle corner positions."""
        return self.vertices[self.faces]


def intersect_triangles(o: np.ndarray, d: np.ndarray, tris: np.ndarray, t_max=None):
    """Nearest hit of rays (N, 3) with triangles (F, 3, 3), Moller-Trumbore, two-sided.
    Returns (t, index) with t = inf and index = -1 on a miss."""
    n = len(o)
    t_best = np.full(n, np.inf) if t_max is None else np.asarray(t_max, float).copy()
    idx = np.full(n, -1, np.int64)
    for k, (a, b, c) in enumerate(tris):
        e1, e2 = b - a, c - a
        p = np.cross(d, e2)
        det = p @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o - a
            u = np.sum(s * p, axis=-1) * inv
            q = np.cross(s, e1)
            v = np.sum(d * q, axis=-1) * inv
            t = (q @ e2) * inv
            hit = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-7) & (t < t_best)
        t_best = np.where(hit, t, t_best)
        idx = np.where(hit, k, idx)
    if t_max is not None:
        t_best = np.where(idx >= 0, t_best, np.inf)
    return t_best, idx


def scene_triangles(meshes) -> tuple[np.ndarray, np.ndarray]:
    """All triangles of the meshes (F, 3, 3) and each one's mesh index (F,)."""
    if not meshes:
        return np.zeros((0, 3, 3)), np.zeros(0, np.int64)
    tris = [m.triangles() for m in meshes]
    owner = [np.full(len(t), i) for i, t in enumerate(tris)]
    return np.concatenate(tris), np.concatenate(owner)
