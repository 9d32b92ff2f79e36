"""Area lights as stratified sets of one-sided cosine point emitters.

A planar emitter of constant radiance L (W/(m^2 sr)) over an area A, split into N cells of
equal area A / N, is approximated by one point per cell at the cell's centre, each a
point of radiant intensity

    I(theta) = L (A / N) max(0, cos theta)      (W/sr),

theta the angle between the emission direction and the emitter's normal (one-sided:
nothing leaves the back). Far from the light (distance >> cell size) the sum converges to
the area light's exact irradiance; near it the error is the midpoint rule's over the cells.

Shapes (Blender's): SQUARE and RECTANGLE (size_x by size_y, an n x n grid of cells),
DISK and ELLIPSE (diameters size_x, size_y; n concentric rings of width R / n, ring i split
evenly in angle into 2i + 1 cells of equal area, each cell's point on the ring's
area-halving radius R sqrt((i^2 + (i+1)^2) / 2) / n, the central cell's at the centre).

The points are ``AreaPointLight``s: PointLights whose falloff is the cosine lobe, so every
numpy method that asks ``light.incident(x)`` lights with them unchanged. On the GPU the
raymarch family draws them (LIGHT_AREA_POINT in gpu_shaders/common/scene_types.glsl); the
other families refuse them and fall back to numpy (gpu_shaders/scene_block.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from .lights import PointLight, _unit

SHAPES = ("SQUARE", "RECTANGLE", "DISK", "ELLIPSE")


@dataclass(frozen=True)
class AreaPointLight(PointLight):
    """One cell of an area light: intensity (W/sr, RGB) along ``normal``, times
    max(0, cos theta) off it."""

    normal: np.ndarray = (0.0, 0.0, -1.0)

    kind = "area_point"

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "normal", _unit(self.normal, "area light normal"))

    def _falloff(self, to_light_unit: np.ndarray) -> np.ndarray:
        # the light travels along -to_light; cos theta against the emitter's normal
        return np.maximum(-(to_light_unit @ self.normal), 0.0)


def cell_centres(shape: str, size_x: float, size_y: float, n: int) -> tuple[np.ndarray, float]:
    """Cell centres (N, 2) in the light's local XY plane (metres) and the area A (m^2)."""
    if shape not in SHAPES:
        raise SceneError(f"area light shape must be one of {', '.join(SHAPES)}, got '{shape}'")
    if not (size_x > 0 and size_y > 0) or int(n) < 1:
        raise SceneError("an area light needs positive sizes and at least one cell per side")
    n = int(n)
    if shape in ("SQUARE", "RECTANGLE"):
        u = ((np.arange(n) + 0.5) / n - 0.5)
        gx, gy = np.meshgrid(u * size_x, u * size_y, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], -1), float(size_x * size_y)
    rings = n
    pts = []
    for i in range(rings):  # ring i (radii i/n to (i+1)/n) holds 2i + 1 cells of equal area
        r = 0.0 if i == 0 else np.sqrt((i * i + (i + 1) * (i + 1)) / 2.0) / rings  # halves the ring's area
        k = 2 * i + 1
        phi = 2 * np.pi * (np.arange(k) + 0.5) / k + (0.5 * np.pi if i % 2 else 0.0)
        pts.append(np.stack([r * np.cos(phi), r * np.sin(phi)], -1))
    unit = np.concatenate(pts)  # rings^2 cells on the unit disk
    return unit * [0.5 * size_x, 0.5 * size_y], float(np.pi * 0.25 * size_x * size_y)


def area_light_points(shape: str, size_x: float, size_y: float, to_world: np.ndarray, radiance,
                      n: int = 4) -> list[AreaPointLight]:
    """The stratified point set of an area light of constant RGB ``radiance`` (W/(m^2 sr))
    whose local frame ``to_world`` (4x4) places it; it shines along its local -Z (Blender's
    convention), each point carrying L A / N."""
    m = np.asarray(to_world, float)
    xy, area = cell_centres(shape, size_x, size_y, n)
    local = np.concatenate([xy, np.zeros((len(xy), 1)), np.ones((len(xy), 1))], axis=1)
    world = local @ m.T
    normal = -m[:3, 2]
    # the plane's area in world units: the local X and Y axes may be scaled
    scale = float(np.linalg.norm(np.cross(m[:3, 0], m[:3, 1])))
    intensity = np.asarray(radiance, float) * area * scale / len(xy)
    return [AreaPointLight(p[:3], intensity, normal=normal) for p in world]
