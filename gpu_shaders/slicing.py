"""GPU family ``slicing``: the view slices of core/methods/slicing.py rasterised back to front.

Per frame: a full-screen pass writes the radiance behind the medium and the first opaque
hit's distance (``behind``, RGBA32F); then the slice polygons (core/numerics/slices.py,
cut from the media box grown by a small margin, one batch of triangle fans) are drawn
from the farthest to the nearest into a target with two RGBA32F attachments, radiance C
(cleared to 0) and transmittance T (cleared to 1), each slice twice: a MULTIPLY draw
(C *= 1 - a, T *= 1 - a, per channel) then an ADD draw (C += s): the per-channel "over".
The image is C + T behind (gpu_shaders/raster.py draws; slicing.glsl shades).
"""

from __future__ import annotations

import gpu
import numpy as np

from ..core.errors import InputError
from ..core.methods import slicing as core
from ..core.numerics import slices
from . import raster, runtime
from .family import GPUImplementation
from .raymarch import add_march_resources, albedo_texture, blue_texture, define_media, media_signature
from .scene_block import FIRST_FREE_SLOT, add_scene_resources, density_cost, scene_resources

#: the light provider of the view slices: a light march per sample
LIGHT_MARCH = ("vec3 light_at(int l, vec3 x, vec3 to_light, float dist)\n{\n"
               "  return light_transmittance(x, to_light, dist, light_steps, 0.5);\n}\n")


def slice_info(key: str, signature, fragment_source: str, behind: bool, extra=None):
    """The create info of a slice shader: the scene block, the march samplers, the
    ``behind`` texture, the per-slice push constants; ``extra(info)`` adds a family's own."""
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    add_march_resources(info)
    info.sampler(FIRST_FREE_SLOT, "FLOAT_2D", "behind_tex")
    info.vertex_in(0, "VEC3", "pos")
    info.push_constant("MAT4", "view_proj")
    for name in ("axis", "axis_origin", "slice"):
        info.push_constant("VEC4", name)
    info.push_constant("IVEC4", "modes")  # pass_mode, correct, shading, light_steps
    for k, name in enumerate(("pass_mode", "correct", "shading", "light_steps")):
        info.define(name, f"modes.{'xyzw'[k]}")
    if extra is not None:
        extra(info)
    info.fragment_out(0, "VEC4", "out_radiance")
    if not behind:
        info.fragment_out(1, "VEC4", "out_transmittance")
    else:
        info.define("PASS_BEHIND")
    define_media(info, signature)
    info.vertex_source("void main()\n{\n  gl_Position = view_proj * vec4(pos, 1.0);\n}\n")
    info.fragment_source(runtime.glsl("common/scene.glsl", "common/phase.glsl", "common/march.glsl")
                         + "\n" + fragment_source + "\n" + runtime.glsl("slicing.glsl"))
    return info


def camera_clip_matrix(cam, near: float, far: float) -> np.ndarray:
    """World -> clip matrix of the camera's pixels (a crop's own), from its
    pixel_to_direction M: q = M^-1 (x - eye) has q_2 = the depth along the view axis and
    (q_0, q_1) / q_2 = the full image's pixel (row from the top); clip x, y map the crop's
    pixels to NDC (y up), z the depths [near, far] to [-1, 1], w = q_2."""
    m = cam.pixel_to_direction()
    q = np.eye(4)
    q[:3, :3] = np.linalg.inv(m)
    q[:3, 3] = -q[:3, :3] @ cam.position
    x0, y0 = cam.tile_origin
    w, h = cam.width, cam.height
    c = np.zeros((4, 4))
    c[0] = (2.0 / w) * q[0] - (1.0 + 2.0 * x0 / w) * q[2]
    c[1] = -(2.0 / h) * q[1] + (1.0 + 2.0 * y0 / h) * q[2]
    c[2] = ((far + near) * q[2] - 2.0 * far * near * q[3]) / (far - near)
    c[3] = q[2]
    return c


FULL_SCREEN = np.array([(-1, -1, 0), (3, -1, 0), (-1, 3, 0)], float)


def check_loop_budget(scene, params) -> None:
    """llvmpipe ends loops after about 65535 iterations per invocation (runtime.LOOP_BUDGET)."""
    per = len(scene.lights) * int(params["light_steps"]) * (1 + density_cost(scene))
    if per > runtime.LOOP_BUDGET:
        raise InputError(f"light_steps={params['light_steps']} with {len(scene.lights)} light(s) exceeds the GPU "
                         f"loop budget of one fragment ({runtime.LOOP_BUDGET} iterations); use fewer light_steps")


def prepare(scene, params, progress=None):
    """The scene's uploads and the albedo/blue-noise textures (camera-independent)."""
    from .scene_block import upload_static

    return {"scene": upload_static(scene), "albedo": albedo_texture(scene), "blue": blue_texture()}, {}


def bind_common(sh, res, state, behind_tex=None):
    res.bind(sh)
    sh.uniform_sampler("surface_albedo", state["albedo"])
    sh.uniform_sampler("blue_tile", state["blue"])
    if behind_tex is not None:
        sh.uniform_sampler("behind_tex", behind_tex)


def behind_pass(scene, params, res, state, signature, key: str, fragment_source: str, extra_info=None,
                extra_uniforms=None):
    """The ``behind`` target: radiance behind the medium and the opaque hit distance."""
    cam = scene.camera
    shader = runtime.cached_shader((key + "_behind",) + signature,
                                   lambda: slice_info(key, signature, fragment_source, True, extra_info))
    target = raster.render_target(cam.width, cam.height, ("RGBA32F",), depth=False)
    target.clear((0.0, 0.0, 0.0, 0.0))
    batch = raster.vertex_batch(shader, {"pos": FULL_SCREEN})

    def uniforms(sh):
        bind_common(sh, res, state, state["blue"])  # behind_tex is not read in this pass
        sh.uniform_float("view_proj", raster.matrix_uniform(np.eye(4)))
        sh.uniform_int("modes", (0, 0, 0, int(params["light_steps"])))
        if extra_uniforms is not None:
            extra_uniforms(sh)

    target.draw(shader, batch, depth_test="NONE", uniforms=uniforms)
    return target


def slice_batch(shader, lo, hi, axis, origin, depths):
    """One batch of every slice's triangle fan (box grown by a margin) and the (first,
    count) vertex range of each slice."""
    glo, ghi = slices.grown_box(lo, hi)
    polys = [slices.slice_polygon(glo, ghi, axis, origin, z) for z in depths]
    ranges, first = [], 0
    for p in polys:
        n = 3 * max(0, len(p) - 2)
        ranges.append((first, n))
        first += n
    tris = slices.fan_triangles(polys)
    if not len(tris):
        return None, ranges
    return raster.vertex_batch(shader, {"pos": tris}), ranges


def render(scene, params, progress=None, state=None):
    check_loop_budget(scene, params)
    state = state or prepare(scene, params)[0]
    cam = scene.camera
    signature = media_signature(scene)
    res = scene_resources(scene, state["scene"])
    behind = behind_pass(scene, params, res, state, signature, "slicing", LIGHT_MARCH)
    shader = runtime.cached_shader(("slicing",) + signature,
                                   lambda: slice_info("slicing", signature, LIGHT_MARCH, False))
    lo, hi = scene.bounds()
    f, eye = core.forward_axis(cam), cam.position
    count = int(params["slices"])
    z, spacing = core.view_slices(scene, count)
    d0 = core.reference_spacing(scene, count)
    target = raster.render_target(cam.width, cam.height, ("RGBA32F", "RGBA32F"), depth=False)
    with target.framebuffer.bind():
        target.framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
    _clear_slot(target, 1, (1.0, 1.0, 1.0, 1.0))
    if len(z):
        near = 0.5 * core.near_depth(scene)
        clip = camera_clip_matrix(cam, near, 2.0 * (slices.depth_range(lo, hi, f, eye)[1] + near))
        batch, ranges = slice_batch(shader, lo, hi, f, eye, z)
        for n, k in enumerate(range(len(z) - 1, -1, -1)):  # back to front
            if batch is None or ranges[k][1] == 0:
                continue
            for mode, blend in ((0, "MULTIPLY"), (1, "ADD")):
                def uniforms(sh, mode=mode, k=k):
                    bind_common(sh, res, state, behind.colors[0])
                    sh.uniform_float("view_proj", raster.matrix_uniform(clip))
                    sh.uniform_float("axis", (*f, 0.0))
                    sh.uniform_float("axis_origin", (*eye, 0.0))
                    sh.uniform_float("slice", (float(z[k]), spacing, d0, 0.0))
                    sh.uniform_int("modes", (mode, 1 if params["opacity_correction"] else 0,
                                             0 if params["shading"] == "emission" else 1,
                                             int(params["light_steps"])))

                target.draw(shader, batch, blend=blend, depth_test="NONE", uniforms=uniforms, elements=ranges[k])
    return compose(target, behind, cam), {"slice_spacing": spacing, "slices_drawn": len(z)}


def _clear_slot(target, slot: int, color) -> None:
    """Clear one colour attachment of ``target`` (a framebuffer of that texture alone)."""
    fb = gpu.types.GPUFrameBuffer(color_slots=(target.colors[slot],))
    with fb.bind():
        fb.clear(color=tuple(color))


def compose(target, behind, cam) -> np.ndarray:
    """The image (row 0 at the top): C + T behind, alpha = 1 - mean T."""
    C = target.read_color(0)[..., :3]
    T = target.read_color(1)[..., :3]
    B = behind.read_color(0)[..., :3]
    img = np.empty((cam.height, cam.width, 4), np.float32)
    img[..., :3] = C + T * B
    img[..., 3] = 1.0 - T.mean(axis=-1)
    return img[::-1].copy()


GPU = GPUImplementation("slicing", render=render, prepare=prepare)
