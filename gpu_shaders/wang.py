"""GPU family of ``wang``: the numpy core's clouds (its prepared placement) drawn by the
instanced billboard pass (billboard_pass.py), one instanced draw per run of one sheet in
the merged back-to-front order; the impostor textures are rendered by the same pass. The
radiance behind the clouds is the core's backdrop."""

from __future__ import annotations

import numpy as np

from ..core.methods import billboards as billboards_core
from ..core.methods import wang as core
from ..core.numerics import billboards as splatting
from . import billboard_pass, raster, runtime
from .family import GPUImplementation


def gpu_splatter(settings=None, meshes=()):
    """draw(camera, groups) -> premultiplied image (row 0 at the top), as
    core.numpy_splatter's, on the GPU."""
    settings = dict(settings or {"soft": "none"})

    def draw(camera, groups):
        runtime.ensure_context()
        depth = billboard_pass.scene_depth_texture(camera, meshes) if len(meshes) else None
        target = raster.render_target(camera.width, camera.height, ("RGBA32F",), depth=False)
        target.clear()
        sheets = {}

        def run(cam, bb, sheet, order, over):
            key = id(sheet)
            if key not in sheets:
                sheets[key] = runtime.texture_2d(sheet.pixels)
            billboard_pass.draw(target, cam, bb, sheet, depth.colors[0] if depth is not None else None,
                                order=order, sheet_texture=sheets[key], **settings)
            return True

        core.draw_groups(camera, groups, run)
        return target.read_color(0)[::-1].copy()

    return draw


def prepare(scene, params, progress=None, core_state=None):
    # the same placement; impostors of its own (rendered by this pass)
    return core.clouds_state(core_state["clouds"], params), {}


def render(scene, params, progress=None, state=None):
    groups, info = core.frame_groups(scene, params, state, gpu_splatter())
    premult = gpu_splatter(core.draw_settings(params), scene.meshes)(scene.camera, groups)
    _, behind = billboards_core.backdrop(scene)
    return splatting.composite(np.asarray(premult), behind), info


GPU = GPUImplementation("wang", render=render, prepare=prepare, uses_core_state=True)
