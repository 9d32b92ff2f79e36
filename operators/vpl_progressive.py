"""Progressive ``vpl`` (issue 14 part 4): Render Progressive accumulates more VPL batches
into the result Image while the view is still (core/methods/vpl.py ``progressive``: the
direct light once, then a fresh VPL set per batch, the indirect light averaged).

In the UI the batches run in a worker thread (operators/modal_job.Job, numpy core); the
timer on the main thread writes the newest image into the method's result Image (the same
Image a plain ``vpl`` render fills, operators/render_output.finish) after every batch, and
the run stops after N batches, on Esc or when the view (camera, lens, render size: view_key)
changes, keeping the batches done so far. In background
mode (scripts, ``blender -b``) ``execute`` runs the batches inline, updating the Image after
each. The film is the opaque one: a transparent film would need two more progressive runs
to separate the background (operators/film.py), so it is refused with a clear error.
"""

from __future__ import annotations

import threading
import time

import bpy

from ..core.errors import InputError
from ..core.methods.contract import RenderResult
from ..core.numerics.marching import Cancelled
from .modal_job import Job, scene_has_camera
from .render_output import STORAGE_ITEMS

METHOD = "vpl"
SETTING = "pm_vpl_progressive_batches"


def view_key(context) -> tuple:
    """What the progressive image depends on from the view: the scene camera's placement and
    lens, and the render size. A change stops a running accumulation (its batches no longer
    belong to the same image)."""
    cam = context.scene.camera
    r = context.scene.render
    if cam is None:
        return ()
    return (tuple(round(v, 7) for row in cam.matrix_world for v in row), cam.data.type, round(cam.data.lens, 7),
            round(cam.data.ortho_scale, 7), r.resolution_x, r.resolution_y, r.resolution_percentage)


def plan(context, width=0, height=0, only_selected=False, filepath="", storage="PACK"):
    """(core Scene, Output, vpl params, warnings), checked before any batch (InputError)."""
    from ..core import methods
    from . import render
    from .properties import panel_params

    if context.scene.render.film_transparent:
        raise InputError("progressive vpl writes the opaque film: turn off Render Properties > Film > "
                         "Transparent, or use Render Volume")
    scene, out, params = render.prepare(context, METHOD, "cpu", panel_params(context.scene, METHOD),
                                        width or None, height or None, only_selected, filepath, storage=storage)
    return scene, out, params, out.warnings + methods.get(METHOD).check(scene, params)


def store_batch(context, scene, out, params, image, info, seconds):
    """Write one accumulated image into the vpl result Image (and the EXR); returns the Image."""
    from .film import make_film
    from .render_output import finish

    result = RenderResult(image, METHOD, "cpu", seconds, dict(params), [], dict(info))
    film = make_film(scene, result, False)
    return finish(context, scene, result, out, film)[0]


def run_progressive(context, batches, width=0, height=0, only_selected=False, filepath="", storage="PACK"):
    """Synchronously: every batch into the result Image; returns (Image, last info, warnings)."""
    from ..core.methods import vpl

    scene, out, params, warnings = plan(context, width, height, only_selected, filepath, storage)
    start = time.perf_counter()
    image = info = None
    for _k, img, info in vpl.progressive(scene, params, batches):
        image = store_batch(context, scene, out, params, img, info, time.perf_counter() - start)
    return image, info, warnings


class PM_OT_render_progressive(bpy.types.Operator):
    """Render vpl progressively: more VPL batches accumulated into the result image; Esc stops"""

    bl_idname = "participating_media.render_progressive"
    bl_label = "Render Progressive (vpl)"
    bl_options = {"REGISTER"}  # noqa: RUF012 (Blender reads a set)

    batches: bpy.props.IntProperty(name="Batches", default=0, min=0, max=100_000,
                                   description="VPL batches to accumulate (0: the panel's Progressive batches)")
    width: bpy.props.IntProperty(name="Width", default=0, min=0, description="0: the scene's resolution")
    height: bpy.props.IntProperty(name="Height", default=0, min=0)
    only_selected: bpy.props.BoolProperty(name="Selected Volumes Only", default=False)
    filepath: bpy.props.StringProperty(name="EXR", subtype="FILE_PATH", default="",
                                        options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    image_storage: bpy.props.EnumProperty(name="Image", items=STORAGE_ITEMS, default="PACK")

    _job: Job | None = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return scene_has_camera(cls, context)

    def _batches(self, context) -> int:
        return self.batches or int(getattr(context.scene, SETTING, 16))

    def _finished_report(self, info, warnings, stopped=False):
        for w in warnings:
            self.report({"WARNING"}, w)
        if info is not None:
            self.report({"INFO"}, f"vpl progressive: {info['batch']} of {info['batches']} batches "
                        f"({info['vpl_count']} VPLs){' (stopped)' if stopped else ''}")

    def execute(self, context):
        try:
            _image, info, warnings = run_progressive(context, self._batches(context), self.width, self.height,
                                                     self.only_selected, self.filepath, self.image_storage)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._finished_report(info, warnings)
        return {"FINISHED"}

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        from ..core.methods import vpl

        try:
            self._plan = plan(context, self.width, self.height, self.only_selected, self.filepath,
                              self.image_storage)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        scene, _out, params, _warnings = self._plan
        batches = self._batches(context)
        self._lock = threading.Lock()
        self._latest = self._shown = None
        self._start = time.perf_counter()
        self._view = view_key(context)
        self._view_changed = False

        def work(progress):
            for k, img, info in vpl.progressive(scene, params, batches, progress):
                with self._lock:
                    self._latest = (k, img, info)

        self._job = Job(work).start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _show_latest(self, context):
        with self._lock:
            latest = self._latest
        if latest is not None and latest is not self._shown:
            scene, out, params, _w = self._plan
            store_batch(context, scene, out, params, latest[1], latest[2], time.perf_counter() - self._start)
            self._shown = latest
        return latest

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
        elif event.type == "TIMER" and not self._job.done and view_key(context) != self._view:
            self._view_changed = True  # the accumulation holds for the view it started with
            self._job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        latest = self._show_latest(context)
        if context.area:
            k = latest[0] if latest else 0
            context.area.header_text_set(f"vpl progressive: batch {k} of {self._batches(context)} (Esc stops)")
        if not self._job.done:
            return {"RUNNING_MODAL"}
        context.window_manager.event_timer_remove(self._timer)
        if context.area:
            context.area.header_text_set(None)
        job, self._job = self._job, None
        if job.error is not None and not isinstance(job.error, Cancelled):
            if isinstance(job.error, InputError):
                self.report({"ERROR"}, str(job.error))
                return {"CANCELLED"}
            raise job.error
        if self._view_changed:
            self.report({"WARNING"}, "vpl progressive: the view changed, accumulation stopped (render again)")
        self._finished_report(latest[2] if latest else None, self._plan[3], isinstance(job.error, Cancelled))
        return {"FINISHED"}


def draw_panel_section(layout, context) -> None:
    """The progressive setting and button, shown when vpl is the panel's method."""
    s = getattr(context.scene, "participating_media", None)
    if s is None or s.method != METHOD or not hasattr(context.scene, SETTING):
        return
    box = layout.box()
    box.prop(context.scene, SETTING)
    op = box.operator(PM_OT_render_progressive.bl_idname, icon="RENDER_STILL")
    op.width, op.height = (0, 0) if s.use_render_size else (s.width, s.height)
    op.only_selected, op.filepath, op.image_storage = s.only_selected, s.output_path, s.image_storage


def register_extra():
    setattr(bpy.types.Scene, SETTING, bpy.props.IntProperty(
        name="Progressive batches", default=16, min=1, max=100_000,
        description="VPL batches Render Progressive accumulates (each a fresh set of the vpl settings' VPLs)"))


def unregister_extra():
    if hasattr(bpy.types.Scene, SETTING):
        delattr(bpy.types.Scene, SETTING)


CLASSES = (PM_OT_render_progressive,)
