"""GPU family ``absorption`` (compute shader): see gpu_shaders/absorption.glsl."""

from __future__ import annotations

import gpu
import numpy as np

from ..core.methods.absorption import emits, image_from_transmittance
from . import runtime
from .family import GPUImplementation
from .raymarch import add_march_resources, define_media, media_signature
from .scene_block import add_scene_resources, density_cost, scene_resources, upload_static


def _create_info(signature):
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    add_march_resources(info)  # common/march.glsl declares them; absorption binds placeholders
    define_media(info, signature)
    info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
    info.image(1, "RGBA32F", "FLOAT_2D", "emitted", qualifiers={"WRITE"})
    info.push_constant("INT", "steps")
    info.push_constant("INT", "emits")
    info.push_constant("INT", "i_begin")
    info.push_constant("INT", "i_end")
    info.local_group_size(8, 8)
    info.compute_source(runtime.glsl("common/scene.glsl", "common/march.glsl", "absorption.glsl"))
    return info


def prepare(scene, params, progress=None):
    """(SceneUploads, info): the grids and triangles, uploaded once."""
    return upload_static(scene), {}


def render(scene, params, progress=None, state=None):
    """(H, W, 4) float32 image, row 0 at the top."""
    cam = scene.camera
    steps = int(params["steps"])
    per_pass = max(1, runtime.LOOP_BUDGET // (1 + density_cost(scene)))
    signature = media_signature(scene)
    shader = runtime.cached_shader(("absorption",) + signature, lambda: _create_info(signature))
    res = scene_resources(scene, state)
    out = runtime.output_image(cam.width, cam.height)
    shader.bind()
    res.bind(shader)
    placeholder = runtime.texture_1d_rows(np.zeros((1, 4), np.float32))
    shader.uniform_sampler("blue_tile", placeholder)
    shader.uniform_sampler("surface_albedo", placeholder)
    emitting = emits(scene)
    out_e = runtime.output_image(cam.width, cam.height) if emitting else out
    shader.uniform_int("steps", steps)
    shader.uniform_int("emits", int(emitting))
    shader.image("result", out)
    shader.image("emitted", out_e)
    tau = np.zeros((cam.height, cam.width, 3), np.float64)
    L = np.zeros((cam.height, cam.width, 3), np.float64)
    for begin in range(0, steps, per_pass):
        shader.uniform_int("i_begin", begin)
        shader.uniform_int("i_end", min(steps, begin + per_pass))
        runtime.dispatch(shader, cam.width, cam.height)
        if emitting:  # this pass's emission, attenuated by the passes before it
            L += np.exp(-tau) * runtime.read_image(out_e, cam.width, cam.height)[..., :3]
        tau += runtime.read_image(out, cam.width, cam.height)[..., :3]
    if not emitting:
        return image_from_transmittance(np.exp(-tau))
    T = np.exp(-tau)
    img = np.empty((cam.height, cam.width, 4), np.float32)
    img[..., :3] = L + T * scene.background_radiance(cam.rays()[1])
    img[..., 3] = 1.0 - T.mean(axis=-1)
    return img, {"transmittance": T.astype(np.float32)}


GPU = GPUImplementation("absorption", render=render, prepare=prepare, tiles=True)
