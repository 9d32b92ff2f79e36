"""GPU family ``analytic`` (compute shader): see gpu_shaders/analytic.glsl and
core/methods/analytic.py. The F table is an RGBA32F texture (F, dF/dv, v node, u node) read with
texelFetch, interpolated in the shader exactly as core/numerics/airlight_table.py lookup does."""

from __future__ import annotations

from dataclasses import dataclass

import gpu
import numpy as np

from ..core.model.geometry import scene_triangles
from ..core.numerics import airlight_table, specular_table, surface_table
from . import runtime
from .family import GPUImplementation
from .raymarch import add_march_resources, albedo_texture
from .scene_block import FIRST_FREE_SLOT, SceneUploads, add_scene_resources, scene_resources, upload_static


def _constants() -> str:
    x = ", ".join(f"{v:.17g}" for v in airlight_table.GL_NODES)
    w = ", ".join(f"{v:.17g}" for v in airlight_table.GL_WEIGHTS)
    return (f"#define AIRLIGHT_N {airlight_table.N}\n#define AIRLIGHT_U_MAX {airlight_table.U_MAX:.17g}\n"
            f"#define G0_NT {surface_table.N_T}\n#define G0_NTHETA {surface_table.N_THETA}\n"
            f"#define G0_T_MAX {surface_table.T_MAX:.17g}\n"
            f"#define GN_NT {specular_table.N_T}\n#define GN_NTHETA {specular_table.N_THETA}\n"
            f"#define GN_T_MAX {specular_table.T_MAX:.17g}\n"
            f"const float GL_X[32] = float[32]({x});\nconst float GL_W[32] = float[32]({w});\n")


def _create_info():
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    info.sampler(FIRST_FREE_SLOT, "FLOAT_2D", "airlight_table")
    add_march_resources(info)
    info.sampler(FIRST_FREE_SLOT + 3, "FLOAT_2D", "g0_table")
    info.sampler(FIRST_FREE_SLOT + 4, "FLOAT_2D", "gn_table")
    info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "surface_material")
    info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
    info.push_constant("INT", "quad_nodes")
    info.push_constant("INT", "surface_scattering")
    info.local_group_size(8, 8)
    info.compute_source(_constants() + runtime.glsl("common/scene.glsl", "common/march.glsl", "analytic.glsl"))
    return info


@dataclass
class AnalyticUploads:
    """What an analytic frame reuses: the scene's textures, the meshes' albedo, the F
    table, the G0 table (core/numerics/surface_table.py, R channel), the G_n tables of the
    scene's specular exponents (stacked, R channel) and the per-triangle specular material."""

    scene: SceneUploads
    albedo: object
    table: object
    g0: object
    gn: object
    material: object


def g0_texture():
    tab = surface_table.build()
    rgba = np.zeros(tab.shape + (4,), np.float32)
    rgba[..., 0] = tab
    return runtime.texture_2d(rgba)


def specular_textures(scene):
    """(G_n tables stacked by exponent, one N_T-row block each; per-triangle (k_s, n_exp,
    block index, 0)): the textures of analytic.glsl's specular term (one dummy block when no
    mesh is specular)."""
    keys = sorted({specular_table.table_key(specular_table.exponent(m.roughness))
                   for m in scene.meshes if m.specular > 0.0})
    blocks = [specular_table.build(k) for k in keys] or [np.zeros((specular_table.N_T, specular_table.N_THETA),
                                                                  np.float32)]
    rgba = np.zeros((len(blocks) * specular_table.N_T, specular_table.N_THETA, 4), np.float32)
    rgba[..., 0] = np.concatenate(blocks)
    tris, owner = scene_triangles(scene.meshes)
    rows = np.zeros((max(1, len(tris)), 4), np.float32)
    for k, i in enumerate(owner):
        m = scene.meshes[i]
        if m.specular > 0.0:
            n_exp = specular_table.table_key(specular_table.exponent(m.roughness))
            rows[k, :3] = (m.specular, n_exp, keys.index(n_exp))
    return runtime.texture_2d(rgba), runtime.texture_1d_rows(rows)


def prepare(scene, params, progress=None):
    """(AnalyticUploads, info): everything but the camera, uploaded once."""
    table = runtime.texture_2d(np.ascontiguousarray(airlight_table.build()))
    gn, material = specular_textures(scene)
    return AnalyticUploads(upload_static(scene), albedo_texture(scene), table, g0_texture(), gn, material), {}


def dispatch(scene, params, out, state=None):
    """Run the shader into the RGBA32F texture ``out`` (GL orientation)."""
    state = state or prepare(scene, params)[0]
    cam = scene.camera
    shader = runtime.cached_shader("analytic", _create_info)
    res = scene_resources(scene, state.scene)
    shader.bind()
    res.bind(shader)
    shader.uniform_sampler("airlight_table", state.table)
    shader.uniform_sampler("surface_albedo", state.albedo)
    shader.uniform_sampler("g0_table", state.g0)
    shader.uniform_sampler("gn_table", state.gn)
    shader.uniform_sampler("surface_material", state.material)
    shader.uniform_int("quad_nodes", len(airlight_table.GL_NODES))
    shader.uniform_int("surface_scattering", 1 if params.get("surface_scattering", True) else 0)
    shader.image("result", out)
    runtime.dispatch(shader, cam.width, cam.height)
    return (res, state)


def render(scene, params, progress=None, state=None):
    """(H, W, 4) float32 image, row 0 at the top."""
    return runtime.render_with(dispatch, scene, params, state)


GPU = GPUImplementation("analytic", render=render, prepare=prepare, dispatch=dispatch, tiles=True)
