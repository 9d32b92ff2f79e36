"""GPU family ``halfangle``: the half-angle slices of core/methods/halfangle.py, rasterised.

Per sun: the slices (perpendicular to the half vector, one batch of triangle fans) are
drawn from the light's side. Each slice is first drawn into the eye buffer reading the
light buffer (slicing.glsl with halfangle.glsl's light_at), back to front as slicing does
(MULTIPLY then ADD into the radiance and transmittance targets), or, flipped, front to
back (an ADD of T x source into the radiance target reading the transmittance texture,
then a MULTIPLY into the transmittance target alone); then a full-screen pass over the
light buffer writes the next buffer from the previous one (ping-pong between two RGBA32F
targets; blur and attenuation, halfangle.glsl LIGHT_PASS). The suns' radiance targets are
summed; the first sun's transmittance composites the background (as the numpy core does).
"""

from __future__ import annotations

import gpu
import numpy as np

from ..core.methods import halfangle as core
from ..core.methods import slicing as slicing_core
from ..core.model.lights import SunLight
from ..core.numerics import slices
from . import raster, runtime
from .family import GPUImplementation
from .raymarch import define_media, media_signature
from .scene_block import FIRST_FREE_SLOT, add_scene_resources, scene_resources
from .slicing import (
    FULL_SCREEN,
    LIGHT_MARCH,
    _clear_slot,
    behind_pass,
    bind_common,
    camera_clip_matrix,
    prepare,
    slice_batch,
    slice_info,
)


def _eye_extra(info):
    info.sampler(FIRST_FREE_SLOT + 3, "FLOAT_2D", "light_tex")
    info.sampler(FIRST_FREE_SLOT + 4, "FLOAT_2D", "eye_t_tex")
    info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "ha_data")
    info.define("HALFANGLE")


def _eye_info(signature):
    return slice_info("halfangle", signature, runtime.glsl("halfangle.glsl"), False, _eye_extra)


def _light_info(signature):
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    info.sampler(FIRST_FREE_SLOT, "FLOAT_2D", "prev_light")
    info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "ha_data")
    info.vertex_in(0, "VEC3", "pos")
    for name in ("axis", "axis_origin", "slice"):
        info.push_constant("VEC4", name)
    info.push_constant("INT", "blur")
    info.fragment_out(0, "VEC4", "out_light")
    info.define("LIGHT_PASS")
    define_media(info, signature)
    info.vertex_source("void main()\n{\n  gl_Position = vec4(pos, 1.0);\n}\n")
    info.fragment_source(runtime.glsl("common/scene.glsl", "halfangle.glsl"))
    return info


def ha_rows(scene, frame, params, rho: float, light_index: int) -> np.ndarray:
    """The rows of halfangle.glsl's ha_data."""
    F = core.light_extinction_scale(scene, params)
    rows = np.zeros((6, 4), np.float32)
    rows[0, :3], rows[1, :3], rows[2, :3] = frame.l, frame.u, frame.w
    rows[3] = (frame.u0, frame.w0, frame.su, frame.sw)
    rows[4] = (frame.n, rho / frame.su, rho / frame.sw, light_index)
    rows[5, : len(F)] = F
    return rows


def sun_pass(scene, params, light, light_index, res, state, behind, signature, eye_ct, c_only, t_only, clip):
    """One sun's slices into the eye targets: eye_ct (radiance and transmittance attached), c_only
    and t_only (each texture alone, for the flipped order, which reads T while adding to C)."""
    cam = scene.camera
    lo, hi = scene.bounds()
    v, eye = slicing_core.forward_axis(cam), cam.position
    to_light = -np.asarray(light.direction, float)
    h, flipped, _ = slices.half_angle_axis(v, to_light)
    z, d = slices.slice_depths(lo, hi, h, eye, int(params["slices"]))
    frame = core.light_frame(lo, hi, to_light, int(params["light_buffer"]))
    d_light = d / float(h @ frame.l)
    rho = d_light * np.tan(float(params["blur_angle"])) / np.sqrt(2.0)
    data = runtime.texture_1d_rows(ha_rows(scene, frame, params, rho, light_index))
    eye_shader = runtime.cached_shader(("halfangle_eye",) + signature, lambda: _eye_info(signature))
    light_shader = runtime.cached_shader(("halfangle_light",) + signature, lambda: _light_info(signature))
    n = frame.n
    buffers = [raster.render_target(n, n, ("RGBA32F",), depth=False) for _ in range(2)]
    buffers[0].clear((1.0, 1.0, 1.0, 1.0))
    quad = raster.vertex_batch(light_shader, {"pos": FULL_SCREEN})
    batch, ranges = slice_batch(eye_shader, lo, hi, h, eye, z)
    blur = 1 if params["blur"] and rho > 0 else 0
    for k in range(len(z) - 1, -1, -1):  # from the light's side
        cur, nxt = buffers[(len(z) - 1 - k) % 2], buffers[(len(z) - k) % 2]
        if batch is not None and ranges[k][1]:
            draws = ((2, "ADD", c_only), (0, "MULTIPLY", t_only)) if flipped else \
                ((0, "MULTIPLY", eye_ct), (1, "ADD", eye_ct))
            for mode, blend, target in draws:
                def uniforms(sh, mode=mode, k=k, cur=cur):
                    bind_common(sh, res, state, behind.colors[0])
                    sh.uniform_sampler("light_tex", cur.colors[0])
                    sh.uniform_sampler("eye_t_tex", t_only.colors[0] if mode == 2 else state["blue"])
                    sh.uniform_sampler("ha_data", data)
                    sh.uniform_float("view_proj", raster.matrix_uniform(clip))
                    sh.uniform_float("axis", (*h, 0.0))
                    sh.uniform_float("axis_origin", (*eye, 0.0))
                    sh.uniform_float("slice", (float(z[k]), d, 0.0, d_light))
                    sh.uniform_int("modes", (mode, 1, 1, int(params["light_steps"])))

                target.draw(eye_shader, batch, blend=blend, depth_test="NONE", uniforms=uniforms,
                            elements=ranges[k])

        def light_uniforms(sh, k=k, cur=cur):
            res.bind(sh)
            sh.uniform_sampler("prev_light", cur.colors[0])
            sh.uniform_sampler("ha_data", data)
            sh.uniform_float("axis", (*h, 0.0))
            sh.uniform_float("axis_origin", (*eye, 0.0))
            sh.uniform_float("slice", (float(z[k]), d, d_light, 0.0))
            sh.uniform_int("blur", blur)

        nxt.draw(light_shader, quad, depth_test="NONE", uniforms=light_uniforms)
    return {"flipped": flipped, "slice_spacing": d}, buffers, data


def render(scene, params, progress=None, state=None):
    state = state or prepare(scene, params)[0]
    cam = scene.camera
    signature = media_signature(scene)
    res = scene_resources(scene, state["scene"])
    behind = behind_pass(scene, params, res, state, signature, "slicing", LIGHT_MARCH)
    lo, hi = scene.bounds()
    v, eye = slicing_core.forward_axis(cam), cam.position
    near = 0.5 * slicing_core.near_depth(scene)
    clip = camera_clip_matrix(cam, near, 2.0 * (slices.depth_range(lo, hi, v, eye)[1] + near))
    C = np.zeros((cam.height, cam.width, 3), np.float32)
    T = None
    info = {}
    keep = []
    for i, light in enumerate(scene.lights):
        if not isinstance(light, SunLight):
            continue
        target = raster.render_target(cam.width, cam.height, ("RGBA32F", "RGBA32F"), depth=False)
        with target.framebuffer.bind():
            target.framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
        _clear_slot(target, 1, (1.0, 1.0, 1.0, 1.0))
        c_only = raster.RenderTarget(cam.width, cam.height, ("RGBA32F",), [target.colors[0]], None,
                                     gpu.types.GPUFrameBuffer(color_slots=(target.colors[0],)))
        t_only = raster.RenderTarget(cam.width, cam.height, ("RGBA32F",), [target.colors[1]], None,
                                     gpu.types.GPUFrameBuffer(color_slots=(target.colors[1],)))
        info_l, buffers, data = sun_pass(scene, params, light, i, res, state, behind, signature,
                                         target, c_only, t_only, clip)
        keep += [buffers, data, c_only, t_only]
        C += target.read_color(0)[..., :3]
        if T is None:
            T = target.read_color(1)[..., :3]
        info = info or info_l
    B = behind.read_color(0)[..., :3]
    img = np.empty((cam.height, cam.width, 4), np.float32)
    img[..., :3] = C + T * B
    img[..., 3] = 1.0 - T.mean(axis=-1)
    del keep
    return img[::-1].copy(), info


GPU = GPUImplementation("halfangle", render=render, prepare=prepare)
