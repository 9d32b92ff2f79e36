"""Reflective shadow maps rasterised on the GPU (core/numerics/rsm.py is the numpy core).

The scene's opaque triangles are drawn through the sun's orthographic shadow-map projection
(core/numerics/shadow_maps.py light_projection, the projection gpu_shaders/shadow_map_raster.py
draws with) into a size x size target of three RGBA32F colour attachments and a
DEPTH_COMPONENT32F depth attachment, depth test LESS (the texel keeps the nearest triangle,
as rsm.build's ray from the near plane does):

    0: world position (rgb), 1 where a triangle covers the texel centre (a; 0 cleared),
    1: the triangle's unit normal turned toward the sun (core/numerics/marching.py
       surface_hit's two-sided normal),
    2: flux albedo E texel^2 (W per channel).

Per-triangle values are vertex attributes (flat), computed in numpy from the triangles;
the position is interpolated (orthographic: affine). Read back once as an
rsm.ReflectiveShadowMap (texel order j * size + i, row j = 0 at the bottom, as rsm.build).
"""

from __future__ import annotations

import gpu
import numpy as np

from ..core.model.geometry import scene_triangles
from ..core.numerics import rsm as rsm_mod
from ..core.numerics.shadow_maps import light_projection
from . import raster, runtime


def _info():
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC3", "pos")
    info.vertex_in(1, "VEC3", "nrm")
    info.vertex_in(2, "VEC3", "flux")
    info.push_constant("MAT4", "view_proj")
    iface = gpu.types.GPUStageInterfaceInfo("pm_rsm_iface")
    iface.smooth("VEC3", "v_pos")
    iface.flat("VEC3", "v_nrm")
    iface.flat("VEC3", "v_flux")
    info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "out_pos")
    info.fragment_out(1, "VEC4", "out_nrm")
    info.fragment_out(2, "VEC4", "out_flux")
    info.vertex_source(
        "void main()\n{\n"
        "  v_pos = pos;\n  v_nrm = nrm;\n  v_flux = flux;\n"
        "  gl_Position = view_proj * vec4(pos, 1.0);\n}\n")
    info.fragment_source(
        "void main()\n{\n"
        "  out_pos = vec4(v_pos, 1.0);\n  out_nrm = vec4(v_nrm, 0.0);\n  out_flux = vec4(v_flux, 0.0);\n}\n")
    return info


def shader():
    return runtime.cached_shader("rsm_raster", _info)


def triangle_attributes(scene, toward, flux_of=None):
    """(positions (3F, 3), normals (3F, 3), flux (3F, 3)) per vertex of the scene's
    triangles: each triangle's unit normal turned toward ``toward`` (a direction the light
    travels, (3,), or a point (4,) in homogeneous form (x, 1)), and ``flux_of(albedo)`` per
    triangle (zeros when None)."""
    tris, owner = scene_triangles(scene.meshes)
    nn = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(nn, axis=-1, keepdims=True)
    nn = nn / np.where(length > 0, length, 1.0)
    toward = np.asarray(toward, float)
    # surface_hit's two-sided normal: against the ray's direction (from the point, or the sun's)
    d = tris[:, 0] - toward[:3] if len(toward) == 4 else np.broadcast_to(toward, nn.shape)
    nn *= -np.sign(np.sum(nn * d, axis=-1) + 1e-300)[:, None]
    albedo = np.stack([scene.meshes[i].albedo for i in owner]) if len(owner) else np.zeros((0, 3))
    flux = flux_of(albedo) if flux_of is not None else np.zeros_like(albedo)
    return tris.reshape(-1, 3), np.repeat(nn, 3, axis=0), np.repeat(flux, 3, axis=0)


def rasterise(attributes, view_proj, width: int, height: int):
    """(position, normal, flux, hit) per texel (width x height, row 0 at the bottom) of
    triangle_attributes drawn through ``view_proj``, the nearest triangle kept."""
    target = raster.render_target(width, height, ("RGBA32F", "RGBA32F", "RGBA32F"), depth=True)
    target.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
    pos, nrm, flux = attributes
    if len(pos):
        sh = shader()
        batch = raster.vertex_batch(sh, {"pos": pos, "nrm": nrm, "flux": flux})

        def uniforms(s):
            s.uniform_float("view_proj", raster.matrix_uniform(view_proj))

        target.draw(sh, batch, depth_test="LESS", uniforms=uniforms)
    p, n, f = (target.read_color(k).reshape(-1, 4).astype(np.float64) for k in range(3))
    return p[:, :3], n[:, :3], f[:, :3], p[:, 3] > 0.5


def build(scene, light, size: int) -> rsm_mod.ReflectiveShadowMap:
    """rsm.build's map of ``light`` (a sun) at ``size`` x ``size`` texels, rasterised."""
    lp = light_projection(scene, light, size)
    area = float(lp.texel**2)
    e = np.broadcast_to(np.asarray(light.irradiance, float), (3,))
    attributes = triangle_attributes(scene, light.direction, lambda albedo: albedo * e * area)
    p, n, f, hit = rasterise(attributes, lp.view_proj, size, size)
    position = np.where(hit[:, None], p, rsm_mod.texel_rays(lp, size))  # rsm.build: the near-plane point on a miss
    return rsm_mod.ReflectiveShadowMap(position, np.where(hit[:, None], n, 0.0), np.where(hit[:, None], f, 0.0), hit,
                                       area, np.asarray(light.direction, float))


#: the camera's near plane for its rasterised depth buffer (m): closer surfaces are clipped
DEPTH_NEAR = 0.01


def depth_surfels(scene):
    """core/methods/lpv.py depth_surfels rasterised: the camera's view at DEPTH_WIDTH pixels
    wide, the nearest triangle's point and normal (turned toward the camera) per pixel
    centre, depth test LESS (perspective, near DEPTH_NEAR, far beyond the scene)."""
    from ..core.methods import lpv as core_lpv

    cam = scene.camera
    w = core_lpv.DEPTH_WIDTH
    h = max(1, round(w * cam.full_size[1] / cam.full_size[0]))
    depth_cam = cam.with_resolution(w, h)
    far = 1.0 + 2.0 * max((float(np.linalg.norm(m.vertices - cam.position, axis=1).max())
                           for m in scene.meshes if len(m.vertices)), default=1.0)
    view_proj = depth_cam.projection_matrix(DEPTH_NEAR, far) @ depth_cam.view_matrix()
    p, n, _, hit = rasterise(triangle_attributes(scene, np.r_[cam.position, 1.0]), view_proj, w, h)
    x, nrm = p[hit], n[hit]
    return x, nrm, core_lpv.depth_areas(scene, x, nrm)
