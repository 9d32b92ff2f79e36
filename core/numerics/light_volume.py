"""Light-transmittance volumes: a deep shadow map or a transmittance function map resampled
once per light change into a 3D grid in light space, so that the camera march of
``raymarch`` (``light_transmittance = dsm | tfm``) takes the light's transmittance at a
sample from one trilinear fetch instead of its own light march (methods.md, 7 and 8).

Grid, per sun or spot light with a shadow-map projection lp (core/numerics/shadow_maps.py):
- (point lights: six such grids, one per 90-degree face of a cube map,
  shadow_maps.cube_projections; a point is looked up in the face of its dominant axis)
- texel (i, j) of lp (window centres (i + 0.5, j + 0.5), ``size`` per side) times
  ``slices`` linear depths z_k = z0 + k (z1 - z0) / (slices - 1), [z0, z1] the depth range
  of the media and meshes from the light (near >= 0), the range the deep shadow map spans;
- value V_ijk in [0, 1]: from a deep shadow map, the compressed visibility (opaque coverage
  times volume transmittance, core/numerics/deep_shadow.py) evaluated at z_k in its texel;
  from a TFM, the reconstructed transmittance (core/numerics/transmittance_functions.py)
  times the opaque shadow map's hard test z_k <= depth_ij + bias (texel-centre test).

Lookup at a world point x with window w = lp.window(x) (texels) and depth z = lp.depth(x):
1 (lit) outside the map (w outside [0, size]^2, or behind a spot light); otherwise
trilinear interpolation of V as GL LINEAR with CLAMP_TO_EDGE does it,

    V(x) = sum over the 8 nearest grid points of (1 - |fx|)(1 - |fy|)(1 - |fz|) V_ijk,

with fx, fy from w - 0.5 and fz from (z - z0) / (z1 - z0) (slices - 1), indices clamped
to the grid: the same numbers gpu_shaders/light_volume.glsl reads from an R32F 3D texture
with hardware filtering. Surfaces look V up lifted one texel along their normal and one
slice toward the light (the opaque step is linear over a slice in depth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import scene_triangles
from . import deep_shadow, shadow_maps, transmittance_functions

PROVIDERS = ("march", "dsm", "tfm")
#: voxels of one light's grid at most (float32: 256 MiB; the GPU's 3D-texture budget is 64 Mi voxels)
MAX_VOXELS = 2**26
#: the deep shadow map's compression for the provider (the ``dsm`` method's defaults)
DSM_EPSILON, DSM_NODES, DSM_SUB = 0.01, 16, 2


@dataclass(frozen=True)
class LightVolume:
    """One light's resampled transmittance: projection (LightProjection), depth range
    [z0, z1] (metres of linear light depth) and data (slices, size, size) float32 with
    data[k, j, i] = V at texel (i, j) and depth z_k (the texture's (x, y, z) = (i, j, k))."""

    projection: object
    z0: float
    z1: float
    data: np.ndarray

    @property
    def slices(self) -> int:
        return self.data.shape[0]

    @property
    def slice_width(self) -> float:
        """Metres of depth between two slices."""
        return (self.z1 - self.z0) / max(self.slices - 1, 1)


def depth_range(scene, lp) -> tuple[float, float]:
    """(z0, z1): linear depths of the media's and meshes' bounds from the light, z0 >= 0."""
    z0, z1 = deep_shadow.media_depth_range(scene, lp)
    tris, _ = scene_triangles(scene.meshes)
    if tris.size:
        zt = lp.depth(tris.reshape(-1, 3))
        z0, z1 = min(z0, max(float(zt.min()), 0.0)), max(z1, float(zt.max()))
    return z0, max(z1, z0 + 1e-6)


def slice_depths(z0: float, z1: float, slices: int) -> np.ndarray:
    return z0 + (z1 - z0) * np.arange(slices) / max(slices - 1, 1)


def from_dsm(dsm, slices: int) -> LightVolume:
    """Resample a deep shadow map's nodes at ``slices`` depths over its depth range."""
    lp = dsm.projection
    n, k = lp.size, dsm.zn.shape[-1]
    z0, z1 = float(dsm.stats["z_near"]), float(dsm.stats["z_far"])
    z1 = max(z1, z0 + 1e-6)
    zk = slice_depths(z0, z1, slices)
    zn, vn = dsm.zn.reshape(n * n, k), dsm.vn.reshape(n * n, k)
    data = np.empty((slices, n * n), np.float32)
    for s, z in enumerate(zk):
        data[s] = deep_shadow.evaluate(zn, vn, np.full(n * n, z))
    return LightVolume(lp, z0, z1, data.reshape(slices, n, n))


def from_tfm(scene, lp, depth_map, tm, projection: str, window: str, slices: int, bias: float = 1.0) -> LightVolume:
    """Resample a TFM (its projection and window) times the opaque shadow map ``depth_map``
    (same projection lp; the test z_k <= depth + bias texels) at ``slices`` depths."""
    n = lp.size
    z0, z1 = depth_range(scene, lp)
    zk = slice_depths(z0, z1, slices)
    win = transmittance_functions.window(window)
    c = tm.coeffs[projection].reshape(n * n, -1)
    dn, df = tm.depths.reshape(n * n, 2).T
    has = df > dn
    span = np.where(has, df - dn, 1.0)
    # the texel centres' bias in metres (a spot's texel grows with depth)
    centre = lp.texel if lp.kind == "ortho" else None
    depth = np.asarray(depth_map, float).reshape(n * n)
    data = np.empty((slices, n * n), np.float32)
    for s, z in enumerate(zk):
        t = transmittance_functions.reconstruct(c, np.where(has, (z - dn) / span, 0.0), projection, win)
        t = np.where(has & (z > dn), t, 1.0)
        b = bias * (centre if centre is not None else lp.texel * max(z, 0.0))
        data[s] = t * (z <= depth + b)
    return LightVolume(lp, z0, z1, data.reshape(slices, n, n))


@dataclass(frozen=True)
class CubeVolume:
    """A point light's six LightVolumes, one per face of shadow_maps.CUBE_AXES."""

    position: np.ndarray
    faces: tuple


def build(scene, light, provider: str, size: int, slices: int, samples: int):
    """The light volume of one light for ``provider`` ("dsm" or "tfm"): a LightVolume for
    a sun or spot, a CubeVolume for a point light. size: texels per side; samples:
    extinction samples per texel ray of the map build."""
    if light.kind == "point":
        return CubeVolume(np.asarray(light.position, float),
                          tuple(_build(scene, lp, provider, slices, samples)
                                for lp in shadow_maps.cube_projections(scene, light, size)))
    return _build(scene, shadow_maps.light_projection(scene, light, size), provider, slices, samples)


def _build(scene, lp, provider: str, slices: int, samples: int) -> LightVolume:
    if provider == "dsm":
        dsm = deep_shadow.build_map(scene, lp, int(samples), DSM_SUB, DSM_EPSILON, DSM_NODES)
        return from_dsm(dsm, int(slices))
    if provider == "tfm":
        tris, _ = scene_triangles(scene.meshes)
        depth = shadow_maps.rasterise(tris, lp) if len(tris) else np.full((lp.size, lp.size), np.inf)
        tm = transmittance_functions.build_map(scene, lp, lp.size, int(samples))
        return from_tfm(scene, lp, depth, tm, "extinction", "none", int(slices))
    raise ValueError(f"unknown light-transmittance provider {provider!r}")


def transmittance(vol, x: np.ndarray, normal=None, to_light=None) -> np.ndarray:
    """V (K,) at world points x (K, 3) from a LightVolume or CubeVolume (the face of each
    point's direction from the light); surface points (with their normal and the direction
    to the light) lifted first (``lift``, in the point's face)."""
    if isinstance(vol, CubeVolume):
        face = shadow_maps.cube_face(x - vol.position)
        out = np.ones(len(x))
        for f in np.unique(face):
            m = face == f
            out[m] = transmittance(vol.faces[f], x[m], None if normal is None else normal[m],
                                   None if to_light is None else to_light[m])
        return out
    return lookup(vol, x if normal is None else lift(vol, x, normal, to_light))


def lift(vol: LightVolume, x: np.ndarray, normal: np.ndarray, to_light: np.ndarray) -> np.ndarray:
    """Surface points x (K, 3) moved one texel along their normal and one slice toward the
    light, off the opaque step the grid spreads over a slice."""
    lp = vol.projection
    return x + normal * lp.bias_metres(1.0, x)[:, None] + to_light * vol.slice_width


def lookup(vol: LightVolume, x: np.ndarray) -> np.ndarray:
    """V (K,) at world points x (K, 3) (see the module docstring)."""
    lp = vol.projection
    n, s = lp.size, vol.slices
    c = lp.clip(x)
    w = c[:, 3]
    ok = w > 1e-9
    ws = np.where(ok, w, 1.0)
    win = (c[:, :2] / ws[:, None] * 0.5 + 0.5) * n
    inside = ok & np.all((win >= 0) & (win <= n), axis=1)
    fz = np.clip((lp.depth(x) - vol.z0) / (vol.z1 - vol.z0) * (s - 1), 0.0, s - 1)
    p = np.clip(win - 0.5, -0.5, n - 0.5)
    base = np.floor(p)
    f = p - base
    i0 = base.astype(np.int64)
    k0 = np.minimum(np.floor(fz).astype(np.int64), s - 2) if s > 1 else np.zeros(len(x), np.int64)
    fk = fz - k0 if s > 1 else np.zeros(len(x))
    flat = vol.data.reshape(-1)
    out = np.zeros(len(x))
    for dk, wk in ((0, 1.0 - fk), (1, fk)):
        k = np.minimum(k0 + dk, s - 1)
        for dj, wj in ((0, 1.0 - f[:, 1]), (1, f[:, 1])):
            j = np.clip(i0[:, 1] + dj, 0, n - 1)
            for di, wi in ((0, 1.0 - f[:, 0]), (1, f[:, 0])):
                i = np.clip(i0[:, 0] + di, 0, n - 1)
                out += wk * wj * wi * flat[(k * n + j) * n + i]
    return np.where(inside, np.clip(out, 0.0, 1.0), 1.0)  # clip: the weights' rounding
