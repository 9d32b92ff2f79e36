"""GPU family ``absorption`` (compute shader): see gpu_shaders/absorption.glsl."""

from __future__ import annotations

import gpu

from . import runtime
from .scene_block import add_scene_resources, upload_scene


def _create_info():
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
    info.push_constant("INT", "steps")
    info.local_group_size(8, 8)
    info.compute_source(runtime.glsl("common/scene.glsl", "absorption.glsl"))
    return info


def render(scene, params):
    """(H, W, 4) float32 image, row 0 at the top."""
    cam = scene.camera
    shader = runtime.cached_shader("absorption", _create_info)
    res = upload_scene(scene)
    out = runtime.output_image(cam.width, cam.height)
    shader.bind()
    res.bind(shader)
    shader.uniform_int("steps", int(params["steps"]))
    shader.image("result", out)
    runtime.dispatch(shader, cam.width, cam.height)
    return runtime.read_image(out, cam.width, cam.height)
