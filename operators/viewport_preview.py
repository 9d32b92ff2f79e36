"""Live preview of the selected volumes in the 3D viewport (every method marked
``previewable``, on the GPU).

A POST_PIXEL draw handler, toggled by PM_OT_viewport_preview, renders the volume with the
viewport's own view and projection matrices (core Camera.from_view_projection) into a
GPU texture with the method's compute shader and draws it over the viewport with Blender's
builtin image shader, premultiplied ("ALPHA_PREMULT": the image holds the in-scattered
radiance with a black background and alpha = 1 - T, so the scene behind shows through).
While the view moves the preview renders at ``moving_scale`` of the region's size with its
own lighter step counts (``moving_steps``, ``moving_light_steps``: defaults ``MOVING``,
chosen by ``cli.py bench --latency``'s study of frames per second against the error of the
still view), drawn bilinearly filtered up to the region; a timer redraws it at ``scale``
with ``steps`` and ``light_steps`` once the view has been still for ``SETTLE_SECONDS``.

The two halves are plain functions, ``preview_texture`` (scene + matrices -> texture) and
``draw_preview`` (texture -> the bound framebuffer), so tests run them offscreen with given
matrices (gpu.types.GPUOffScreen) and compare with the Render path's image.

The viewport's framebuffer is display-referred (Rec.709 sRGB): ``draw_preview`` converts the
scene-linear radiance with the IMAGE_SCENE_LINEAR_TO_REC709_SRGB builtin shader there, and
draws the linear values unchanged with ``display_srgb=False`` (float offscreen buffers).
"""

from __future__ import annotations

import time
from dataclasses import replace

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..core import methods
from ..core.errors import InputError
from ..core.model.camera import Camera

SETTLE_SECONDS = 0.3
#: the moving view's settings (the panel's defaults; ``cli.py bench --latency`` measures them)
MOVING = {"scale": 0.25, "steps": 32, "light_steps": 8}
#: the still view's
STILL = {"scale": 0.5, "steps": 64, "light_steps": 8}

_state: dict = {"handle": None, "scene": None, "scene_warnings": [], "dirty": True, "view_key": None,
                "last_move": 0.0, "texture": None, "texture_key": None, "keep": None, "message": "",
                "timer": False}


# --------------------------------------------------------------------------- render + draw


def preview_scene(scene, view_matrix, window_matrix, width: int, height: int):
    """The scene seen through a viewport: its camera replaced by the view's, background
    black (the viewport itself is the background)."""
    cam = Camera.from_view_projection(np.asarray(view_matrix, float), np.asarray(window_matrix, float), width, height)
    return replace(scene, camera=cam, background=np.zeros(3))


def preview_texture(scene, view_matrix, window_matrix, width: int, height: int, method: str = "raymarch",
                    params: dict | None = None):
    """Render ``scene`` from the given 4x4 matrices into a new RGBA32F texture of
    width x height (GL orientation), through the pipeline (its fallback rule, its cached
    per-scene state). Returns (texture, keep-alive objects, note)."""
    from ..gpu_shaders import runtime
    from . import pipeline

    status = runtime.ensure_context()
    if not status.available:
        raise InputError(f"the viewport preview needs the GPU ({status.describe()})")
    s = preview_scene(scene, view_matrix, window_matrix, width, height)
    out = runtime.output_image(width, height)
    return pipeline.dispatch_preview(s, method, dict(params or {}), out)


def draw_preview(texture, width: int, height: int, display_srgb: bool = True) -> None:
    """Draw ``texture`` over the bound framebuffer's [0, width] x [0, height] pixels,
    premultiplied, bilinearly filtered (a reduced-resolution render is upsampled smoothly, not
    in blocks). In a POST_PIXEL handler Blender has set the pixel projection; elsewhere
    (offscreen) call ``draw_offscreen``."""
    import gpu
    from gpu_extras.presets import draw_texture_2d

    texture.filter_mode(True)
    gpu.state.blend_set("ALPHA_PREMULT")
    draw_texture_2d(texture, (0, 0), width, height, is_scene_linear_with_rec709_srgb_target=display_srgb)
    gpu.state.blend_set("NONE")


def draw_offscreen(scene, view_matrix, window_matrix, width: int, height: int, method: str = "raymarch",
                   params: dict | None = None, render_scale: float = 1.0, display_srgb: bool = False):
    """The viewport's draw path into a float offscreen buffer cleared to 0: returns the
    (height, width, 4) pixels with row 0 at the top (the project's image convention)."""
    import gpu
    from mathutils import Matrix

    off = gpu.types.GPUOffScreen(width, height, format="RGBA32F")
    rw, rh = max(1, round(width * render_scale)), max(1, round(height * render_scale))
    with off.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=(0.0, 0.0, 0.0, 0.0))
        tex, keep, _ = preview_texture(scene, view_matrix, window_matrix, rw, rh, method, params)
        with gpu.matrix.push_pop():
            gpu.matrix.load_matrix(Matrix.Identity(4))
            gpu.matrix.load_projection_matrix(Matrix(((2.0 / width, 0, 0, -1.0), (0, 2.0 / height, 0, -1.0),
                                                      (0, 0, 1.0, 0), (0, 0, 0, 1.0))))
            draw_preview(tex, width, height, display_srgb)
        pixels = np.asarray(fb.read_color(0, 0, width, height, 4, 0, "FLOAT"), np.float32).reshape(height, width, 4)
    off.free()
    del keep
    return pixels[::-1].copy()


# --------------------------------------------------------------------------- Blender side


def _scene_from_context(context):
    """The model of the context's scene at a small size (the view matrices set the real one),
    volumes limited to the selection when it holds any."""
    from .scene_from_blender import scene_from_context

    return scene_from_context(context, 64, 64)


def _settings(context):
    return context.window_manager.pm_viewport_preview


def _params(context, settings, moving: bool = False) -> dict:
    """The method's parameters as the panel sets them, with the preview's own (lighter)
    step counts for the methods that march: ``moving_steps`` and ``moving_light_steps``
    while the view moves."""
    from .properties import panel_params

    spec = methods.get(settings.method)
    params = panel_params(context.scene, spec.name)
    for k in ("steps", "light_steps"):
        if k in spec.defaults:
            params[k] = getattr(settings, f"moving_{k}" if moving else k)
    return params


def _tag_redraw():
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _settle_timer():
    _state["timer"] = False
    if _state["handle"] is not None:
        _tag_redraw()


@persistent  # kept across File > Open, like the draw handler itself
def _on_depsgraph_update(scene, depsgraph):
    _state["dirty"] = True


@persistent
def _on_load_post(*_args):
    """Another .blend was opened: the cached scene and texture belong to the old one."""
    _state.update(dirty=True, scene=None, texture=None, keep=None, texture_key=None)


def _draw_callback():
    context = bpy.context
    region, rv3d = context.region, context.region_data
    if rv3d is None or region is None:
        return
    settings = _settings(context)
    if not rv3d.is_perspective:
        _state["message"] = "the preview needs a perspective view"
        return
    try:
        if _state["dirty"] or _state["scene"] is None:
            _state["scene"], _state["scene_warnings"] = _scene_from_context(context)
            _state["dirty"] = False
            _state["texture_key"] = None
        view, win = np.array(rv3d.view_matrix), np.array(rv3d.window_matrix)
        view_key = (view.tobytes(), win.tobytes(), region.width, region.height)
        now = time.monotonic()
        if view_key != _state["view_key"]:
            _state["view_key"], _state["last_move"] = view_key, now
            if not _state["timer"]:
                _state["timer"] = True
                bpy.app.timers.register(_settle_timer, first_interval=SETTLE_SECONDS)
        moving = now - _state["last_move"] < SETTLE_SECONDS
        scale = settings.moving_scale if moving else settings.scale
        w, h = max(1, int(region.width * scale)), max(1, int(region.height * scale))
        params = _params(context, settings, moving)
        key = (view_key, w, h, settings.method, tuple(sorted(params.items())))
        if key != _state["texture_key"]:
            tex, keep, note = preview_texture(_state["scene"], view, win, w, h, settings.method, params)
            _state.update(texture=tex, keep=keep, texture_key=key, message=note)
        draw_preview(_state["texture"], region.width, region.height, display_srgb=True)
    except InputError as exc:
        _state["message"] = f"error: {exc}"
        _state["texture"] = None
    except Exception as exc:  # noqa: BLE001 (a draw handler must not raise on every redraw)
        _state["message"] = f"error: {type(exc).__name__}: {exc}"
        _state["texture"] = None


def enable() -> None:
    if _state["handle"] is None:
        _state["handle"] = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), "WINDOW", "POST_PIXEL")
        _state["dirty"] = True
        if _on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
            bpy.app.handlers.depsgraph_update_post.append(_on_depsgraph_update)
        if _on_load_post not in bpy.app.handlers.load_post:
            bpy.app.handlers.load_post.append(_on_load_post)


def disable() -> None:
    if _state["handle"] is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_state["handle"], "WINDOW")
        _state["handle"] = None
    if _on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(_on_depsgraph_update)
    if _on_load_post in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_on_load_post)
    _state.update(texture=None, keep=None, texture_key=None, scene=None, message="")


def is_enabled() -> bool:
    return _state["handle"] is not None


_PREVIEW_ITEMS: list = []  # Blender needs the enum item strings to stay referenced


def previewable_items(self, context):
    """The methods fast enough for the viewport (MethodSpec.previewable), raymarch first (a
    dynamic enum's default is its first item)."""
    offered = [(n, n, s.summary) for n, s in methods.all_methods().items() if s.previewable]
    _PREVIEW_ITEMS[:] = sorted(offered, key=lambda item: item[0] != "raymarch")
    return _PREVIEW_ITEMS


class PM_PreviewSettings(bpy.types.PropertyGroup):
    method: bpy.props.EnumProperty(name="Method", items=previewable_items,
                                   description="method the preview draws with (its fallback where it does not apply)")
    steps: bpy.props.IntProperty(name="Steps", default=STILL["steps"], min=1, max=1024,
                                 description="camera-ray steps when the view is still")
    light_steps: bpy.props.IntProperty(name="Light Steps", default=STILL["light_steps"], min=1, max=256,
                                       description="light-ray steps when the view is still")
    scale: bpy.props.FloatProperty(name="Resolution", default=STILL["scale"], min=0.05, max=1.0,
                                   description="fraction of the viewport's pixels when the view is still")
    moving_scale: bpy.props.FloatProperty(name="While Moving", default=MOVING["scale"], min=0.02, max=1.0,
                                          description="fraction of the viewport's pixels while the view moves")
    moving_steps: bpy.props.IntProperty(name="Moving Steps", default=MOVING["steps"], min=1, max=1024,
                                        description="camera-ray steps while the view moves")
    moving_light_steps: bpy.props.IntProperty(name="Moving Light Steps", default=MOVING["light_steps"], min=1,
                                              max=256, description="light-ray steps while the view moves")


class PM_OT_viewport_preview(bpy.types.Operator):
    """Show or hide the live volume preview in the 3D viewport"""

    bl_idname = "participating_media.viewport_preview"
    bl_label = "Viewport Preview"
    bl_options = {"REGISTER"}  # noqa: RUF012 (Blender reads a set)

    def execute(self, context):
        if is_enabled():
            disable()
        else:
            enable()
        _tag_redraw()
        return {"FINISHED"}


def draw_panel_section(layout, context) -> None:
    """The preview's part of the main panel."""
    settings = getattr(context.window_manager, "pm_viewport_preview", None)
    if settings is None:
        return
    box = layout.box()
    box.label(text="Viewport Preview")
    box.operator(PM_OT_viewport_preview.bl_idname, text="Stop Preview" if is_enabled() else "Start Preview",
                 depress=is_enabled())
    col = box.column(align=True)
    col.prop(settings, "method")
    col.prop(settings, "steps")
    col.prop(settings, "light_steps")
    col.prop(settings, "scale")
    col.prop(settings, "moving_scale")
    col.prop(settings, "moving_steps")
    col.prop(settings, "moving_light_steps")
    if _state["message"]:
        row = box.row()
        row.alert = _state["message"].startswith("error")
        row.label(text=_state["message"])


CLASSES = (PM_PreviewSettings, PM_OT_viewport_preview)


def register_extra():
    bpy.types.WindowManager.pm_viewport_preview = bpy.props.PointerProperty(type=PM_PreviewSettings)


def unregister_extra():
    disable()
    del bpy.types.WindowManager.pm_viewport_preview
