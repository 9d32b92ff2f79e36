"""Shadow maps rasterised on the GPU (core/numerics/shadow_maps.py is the numpy core).

The scene's opaque triangles are drawn once per shadowed light into an atlas: one R32F
colour target (size * lights) x size, light k in the viewport [k size, (k + 1) size), with
a DEPTH_COMPONENT32F depth attachment and the depth test LESS; the fragment writes the
linear depth z = depth_row . (x, 1) (metres, interpolated perspective-correctly), so the
texel keeps the nearest triangle's linear depth. Cleared to NO_OCCLUDER (read back as +inf).
"""

from __future__ import annotations

from dataclasses import dataclass

import gpu
import numpy as np

from ..core.model.geometry import scene_triangles
from . import raster, runtime

NO_OCCLUDER = 1.0e30


def _info():
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC3", "pos")
    info.push_constant("MAT4", "view_proj")
    info.push_constant("VEC4", "depth_row")
    iface = gpu.types.GPUStageInterfaceInfo("pm_shadow_iface")
    iface.smooth("FLOAT", "v_depth")
    info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "frag_depth")
    info.vertex_source(
        "void main()\n{\n"
        "  v_depth = dot(depth_row.xyz, pos) + depth_row.w; /* linear depth, metres */\n"
        "  gl_Position = view_proj * vec4(pos, 1.0);\n}\n")
    info.fragment_source("void main()\n{\n  frag_depth = vec4(v_depth);\n}\n")
    return info


def linear_depth_shader():
    """The shader writing linear depth: vertex_in ``pos``, push constants ``view_proj``
    (world -> clip) and ``depth_row`` (depth = row.xyz . pos + row.w, metres); also the
    billboard pass's scene-depth pre-pass."""
    return runtime.cached_shader("shadow_map_raster", _info)


@dataclass
class ShadowAtlas:
    """The GPU shadow maps of a scene: ``texture`` (R32F atlas), ``slot[l]`` the atlas
    column of light l or -1 (point lights), ``projections`` per light."""

    target: object
    size: int
    slot: list
    projections: tuple

    @property
    def texture(self):
        return self.target.colors[0]

    def read(self) -> list:
        """Per light: the (size, size) float32 map (+inf where empty), or None."""
        atlas = self.target.read_color(0)[..., 0]
        atlas = np.where(atlas >= 0.5 * NO_OCCLUDER, np.inf, atlas)
        n = self.size
        return [None if s < 0 else atlas[:, s * n:(s + 1) * n].copy() for s in self.slot]


def build(scene, projections) -> ShadowAtlas:
    """Rasterise the scene's meshes into a ShadowAtlas for ``projections`` (one per light,
    None for unshadowed lights; core/numerics/shadow_maps.py light_projection)."""
    sized = [p for p in projections if p is not None]
    n = sized[0].size if sized else 16
    slots, k = [], 0
    for p in projections:
        slots.append(k if p is not None else -1)
        k += p is not None
    target = raster.render_target(n * max(1, k), n, ("R32F",), depth=True)
    target.clear(color=(NO_OCCLUDER,) * 4, depth=1.0)
    tris, _ = scene_triangles(scene.meshes)
    if len(tris) and k:
        shader = linear_depth_shader()
        batch = raster.vertex_batch(shader, {"pos": tris.reshape(-1, 3)})
        for p, s in zip(projections, slots):
            if p is None:
                continue

            def uniforms(sh, p=p):
                sh.uniform_float("view_proj", raster.matrix_uniform(p.view_proj))
                sh.uniform_float("depth_row", p.depth_row().astype(np.float32).tolist())

            target.draw(shader, batch, depth_test="LESS", viewport=(s * n, 0, n, n), uniforms=uniforms)
    return ShadowAtlas(target, n, slots, tuple(projections))
