"""The GPU billboard pass: the quads of core/numerics/billboards.py drawn by instancing
into an RGBA32F target with premultiplied-over blending, in the numpy core's draw order,
with the soft-particle fade against a linear-depth texture (billboards.glsl).

Reusable by any method that splats particles: give it a camera, ``Billboards``, a
``SpriteSheet`` and optionally the scene's linear depth (``scene_depth_texture`` rasterises
the opaque meshes into one). The result is the premultiplied (C, A) over an empty image,
as ``billboards.splat`` returns it.
"""

from __future__ import annotations

from pathlib import Path

import gpu
import numpy as np

from ..core.model.geometry import scene_triangles
from ..core.numerics import billboards as core
from . import raster, runtime, shadow_map_raster

GLSL = Path(__file__).with_name("billboards.glsl")
#: instances per row block of the instance texture (4 texel rows per block)
INSTANCE_COLUMNS = 2048
#: linear depth of "no opaque surface" in the depth texture (a gap times any scale > 0
#: saturates, as inf does in numpy)
NO_SURFACE = shadow_map_raster.NO_OCCLUDER


def _info():
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "corner")
    info.push_constant("MAT4", "view_proj")
    info.push_constant("VEC4", "cam_pos")  # xyz, w = index of the first instance drawn
    info.push_constant("VEC4", "cam_fwd")
    info.push_constant("VEC4", "settings")  # alpha mode, soft mode, scale (1/m), power
    info.push_constant("VEC4", "sheet_info")  # tiles x, tiles y, tile width, tile height
    info.define("INSTANCE_COLUMNS", str(INSTANCE_COLUMNS))
    info.sampler(0, "FLOAT_2D", "instances")
    info.sampler(1, "FLOAT_2D", "sheet")
    info.sampler(2, "FLOAT_2D", "scene_depth")
    iface = gpu.types.GPUStageInterfaceInfo("pm_billboard_iface")
    iface.smooth("VEC2", "v_uv")
    iface.smooth("FLOAT", "v_depth")
    iface.flat("VEC4", "v_color")
    iface.flat("FLOAT", "v_sprite")
    info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "frag_color")
    src = GLSL.read_text()
    info.vertex_source("#define PM_VERTEX\n" + src)
    info.fragment_source("#define PM_FRAGMENT\n" + src)
    return info


def shader():
    return runtime.cached_shader("billboard_pass", _info)


def instance_texture(bb: core.Billboards, order: np.ndarray):
    """The RGBA32F texture of the ordered billboards' per-instance data."""
    n = len(order)
    blocks = max(1, -(-n // INSTANCE_COLUMNS))
    data = np.zeros((blocks * INSTANCE_COLUMNS, 4, 4), np.float32)
    data[:n, 0, :3] = bb.position[order]
    data[:n, 1, :3] = bb.axis_u[order]
    data[:n, 2, :3] = bb.axis_v[order]
    data[:n, 2, 3] = bb.sprite[order]
    data[:n, 3, :3] = bb.color[order]
    data[:n, 3, 3] = bb.opacity[order]
    # (block, column, k) -> texel row 4 block + k, column
    tex = data.reshape(blocks, INSTANCE_COLUMNS, 4, 4).transpose(0, 2, 1, 3).reshape(blocks * 4, INSTANCE_COLUMNS, 4)
    return runtime.texture_2d(np.ascontiguousarray(tex))


def view_projection(camera) -> np.ndarray:
    """World -> clip of the camera, with the near and far planes of ``core.clip_planes``."""
    near, far = core.clip_planes(camera)
    return camera.projection_matrix(near, far * 1.01) @ camera.view_matrix()


def scene_depth_texture(camera, meshes):
    """An R32F texture (GL orientation, camera.width x height) of the opaque meshes' linear
    view depth (m), NO_SURFACE where none: the meshes rasterised with the depth test LESS
    (the shadow maps' linear-depth shader), and the render target that owns it."""
    target = raster.render_target(camera.width, camera.height, ("R32F",), depth=True)
    target.clear(color=(NO_SURFACE,) * 4, depth=1.0)
    tris, _ = scene_triangles(meshes)
    if len(tris):
        sh = shadow_map_raster.linear_depth_shader()
        batch = raster.vertex_batch(sh, {"pos": tris.reshape(-1, 3)})
        o, fwd = core.view_frame(camera)
        row = np.r_[fwd, -fwd @ o].astype(np.float32)
        vp = view_projection(camera)

        def uniforms(s):
            s.uniform_float("view_proj", raster.matrix_uniform(vp))
            s.uniform_float("depth_row", row.tolist())

        target.draw(sh, batch, depth_test="LESS", uniforms=uniforms)
    return target


def empty_depth_texture():
    return runtime.texture_2d(np.full((1, 1, 4), NO_SURFACE, np.float32))


_QUAD = np.array([[-1, -1], [1, -1], [1, 1], [-1, -1], [1, 1], [-1, 1]], np.float32)


def draw(target, camera, bb: core.Billboards, sheet: core.SpriteSheet, depth_texture=None, *,
         soft: str = "linear", scale: float = 1.0, power: float = 2.0, alpha_mode: str = "opacity",
         order=None, sheet_texture=None) -> int:
    """Draw the billboards (in ``order``, default ``core.draw_order``) over ``target``
    (an RGBA32F render target, cleared by the caller); returns how many were drawn."""
    core.check_modes(soft, alpha_mode)
    idx = core.draw_order(camera, bb) if order is None else np.asarray(order, np.int64)
    if len(idx) == 0:
        return 0
    if np.any(bb.sprite[idx] < 0) or np.any(bb.sprite[idx] >= sheet.count):
        raise core.InputError(f"billboards: sprite indices must be in [0, {sheet.count - 1}]")
    sh = shader()
    inst = instance_texture(bb, idx)
    sheet_tex = sheet_texture if sheet_texture is not None else runtime.texture_2d(sheet.pixels)
    depth_tex = depth_texture if depth_texture is not None else empty_depth_texture()
    batch = raster.vertex_batch(sh, {"corner": _QUAD})
    o, fwd = core.view_frame(camera)
    vp = view_projection(camera)
    tw, th = sheet.tile_size
    settings = [float(core.ALPHA_MODES.index(alpha_mode)), float(core.SOFT_MODES.index(soft)),
                float(scale), float(power)]

    def uniforms(s):
        s.uniform_float("view_proj", raster.matrix_uniform(vp))
        s.uniform_float("cam_pos", [*map(float, o), 0.0])
        s.uniform_float("cam_fwd", [*map(float, fwd), 0.0])
        s.uniform_float("settings", settings)
        s.uniform_float("sheet_info", [float(sheet.tiles[0]), float(sheet.tiles[1]), float(tw), float(th)])
        s.uniform_sampler("instances", inst)
        s.uniform_sampler("sheet", sheet_tex)
        s.uniform_sampler("scene_depth", depth_tex)

    target.draw(sh, batch, blend="PREMULT_OVER", depth_test="NONE", depth_write=False,
                instances=len(idx), uniforms=uniforms)
    return len(idx)


def render(camera, bb, sheet, meshes=(), **kw) -> np.ndarray:
    """The premultiplied image (H, W, 4), row 0 at the top, as ``core.splat`` returns it:
    the meshes' depth rasterised, then the billboards drawn over an empty target."""
    runtime.ensure_context()
    depth = scene_depth_texture(camera, meshes) if len(meshes) else None
    target = raster.render_target(camera.width, camera.height, ("RGBA32F",), depth=False)
    target.clear()
    draw(target, camera, bb, sheet, depth.colors[0] if depth is not None else None, **kw)
    return target.read_color(0)[::-1].copy()
