"""GPU family of ``billboards``: the numpy core's billboards (its prepared state, built
once for both devices) drawn by the instanced billboard pass (billboard_pass.py), over the
opaque meshes' rasterised linear depth; the radiance behind them is the core's backdrop."""

from __future__ import annotations

from ..core.methods import billboards as core
from ..core.numerics import billboards as splatting
from . import billboard_pass
from .family import GPUImplementation


def prepare(scene, params, progress=None, core_state=None):
    return core_state, {}


def render(scene, params, progress=None, state=None):
    bb = core.billboards_for_view(scene, state)
    premult = billboard_pass.render(scene.camera, bb, core.SPRITE, scene.meshes, **core.draw_settings(params))
    _, behind = core.backdrop(scene)
    return splatting.composite(premult, behind), {"billboards": len(bb)}


GPU = GPUImplementation("billboards", render=render, prepare=prepare, uses_core_state=True)
