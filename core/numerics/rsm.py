"""Reflective shadow maps (Dachsbacher and Stamminger 2005) of suns, in numpy.

Per texel of the sun's orthographic shadow-map projection (core/numerics/shadow_maps.py
light_projection: the same fit and texel centres) a ray from the near plane along the
light's direction finds the first opaque surface; the texel is then a virtual point light
(a surfel) with

    position x, normal n (facing the sun), flux Phi = rho E A   (W per channel),

rho the diffuse albedo, E the sun's irradiance (W/m^2, normal to the beam) and A the
texel's area normal to the beam (texel^2, m^2): the beam of one texel carries E A whatever
the surface's slope. The medium between the near plane and x is not applied here (the
caller multiplies Phi by it). Texels that see no surface have zero flux.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.lights import SunLight
from .marching import surface_hit
from .shadow_maps import light_projection


@dataclass(frozen=True)
class ReflectiveShadowMap:
    """One sun's RSM, flattened over its size^2 texels (row j = 0 at the bottom).

    position, normal: (K, 3) world metres and unit normals; flux: (K, 3) W; hit: (K,)
    whether the texel saw a surface; texel_area: m^2 normal to the beam; direction: the
    direction the sun's light travels."""

    position: np.ndarray
    normal: np.ndarray
    flux: np.ndarray
    hit: np.ndarray
    texel_area: float
    direction: np.ndarray


def texel_rays(lp, size: int) -> np.ndarray:
    """Near-plane points (size^2, 3) of an orthographic projection's texel centres."""
    j, i = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    ndc = np.stack([(i + 0.5) / size * 2 - 1, (j + 0.5) / size * 2 - 1, -np.ones_like(i, float),
                    np.ones_like(i, float)], -1).reshape(-1, 4)
    world = ndc @ np.linalg.inv(lp.view_proj).T
    return world[:, :3] / world[:, 3:4]


def build(scene, light: SunLight, size: int) -> ReflectiveShadowMap:
    """The RSM of ``light`` at ``size`` x ``size`` texels (see the module docstring)."""
    lp = light_projection(scene, light, size)
    o = texel_rays(lp, size)
    d = np.broadcast_to(np.asarray(light.direction, float), o.shape).copy()
    t, normal, albedo = surface_hit(scene, o, d)
    hit = np.isfinite(t)
    pos = o + np.where(hit, t, 0.0)[:, None] * d
    area = lp.texel**2
    e = np.broadcast_to(np.asarray(light.irradiance, float), (3,))
    flux = np.where(hit[:, None], albedo * e * area, 0.0)
    return ReflectiveShadowMap(pos, normal, flux, hit, float(area), np.asarray(light.direction, float))
