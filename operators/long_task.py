"""Render Reference: a slow method (a reference) on the CPU in a worker thread, with a
progress bar and Esc in the UI and synchronously in scripts (operators/modal_job.py)."""

from __future__ import annotations

import bpy

from ..core.errors import InputError
from . import pipeline
from .modal_job import Job, ModalJob, scene_has_camera  # noqa: F401 (Job: tests, scripts)
from .properties import image_method_items
from .render_output import STORAGE_ITEMS, film_in_worker, finish, guard_size, plan_output
from .scene_from_blender import scene_from_context


class PM_OT_render_long(ModalJob, bpy.types.Operator):
    """Render a slow method (a reference) on the CPU with a progress bar; Esc cancels"""

    bl_idname = "participating_media.render_long"
    bl_label = "Render Reference"
    bl_options = {"REGISTER"}  # noqa: RUF012 (Blender reads a set)

    method: bpy.props.EnumProperty(name="Method", items=image_method_items)
    width: bpy.props.IntProperty(name="Width", default=64, min=1)
    height: bpy.props.IntProperty(name="Height", default=64, min=1)
    filepath: bpy.props.StringProperty(name="EXR", subtype="FILE_PATH", default="",
                                        options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                                        description="also write the film here: // is the .blend's folder, # the frame")
    image_storage: bpy.props.EnumProperty(name="Image", items=STORAGE_ITEMS, default="PACK")

    @classmethod
    def poll(cls, context):
        return scene_has_camera(cls, context)

    def _work(self, context):
        from ..core import methods

        spec = methods.get(self.method)
        self._out = plan_output(context, self.filepath, self.image_storage)
        guard_size(self.width, self.height, spec, spec.defaults, sum(o.type == "LIGHT" for o in context.scene.objects))
        scene, warnings = scene_from_context(context, self.width, self.height, only_selected=False)
        self._scene = scene
        method = self.method

        out = self._out

        def work(progress):
            share = 1.0 / 3.0 if out.transparent else 1.0
            main = (lambda f: progress(share * f)) if progress else None
            result = pipeline.render(scene, method, "cpu", progress=main)
            result.warnings[:0] = warnings
            rest = (lambda f: progress(share + (1.0 - share) * f)) if progress else None
            return result, film_in_worker(scene, result, out, rest)

        return work

    def job_finished(self, context, done):
        result, film = done
        image, _film, more = finish(context, self._scene, result, self._out, film)
        for w in result.warnings + more:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"{result.method}: {result.seconds:.1f} s -> image '{image.name}'")
        return {"FINISHED"}

    def execute(self, context):
        try:
            return self.job_finished(context, self._work(context)(None))
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            work = self._work(context)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.job_label = self.method
        return self.start_job(context, work)


CLASSES = (PM_OT_render_long,)
