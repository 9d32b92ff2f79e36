"""The Render operator: the user's scene -> core scene model -> a method -> a float Image.

Runs synchronously for scripts (``bpy.app.background``: no event loop). In the UI a render
estimated to take longer than LONG_RENDER_SECONDS runs modal with a progress bar and Esc:
on the CPU in a worker thread (operators/modal_job.py), on the GPU (whose calls must stay on
the main thread) one tile per timer tick on the main thread, each tile the one-shot's
pixels bit for bit (operators/tiled_render.py). Before rendering, the output path, the size and the memory are
checked (operators/output_paths.py, core/memory.py). The result follows the scene's film
(transparent or not, operators/film.py) into a Blender Image named "PM <method>", packed
into the .blend or saved beside it (operators/result_images.py; a user's image of that name
is never touched), and, when a path is given, into a scene-linear EXR.
"""

from __future__ import annotations

import bpy

from ..core import methods
from ..core.errors import InputError
from . import pipeline, tiled_render
from .modal_job import Job, ModalJob, scene_has_camera
from .properties import image_method_items, panel_params
from .render_output import STORAGE_ITEMS, film_in_worker, finish, guard_size, plan_output
from .scene_from_blender import scene_from_context

#: estimated seconds above which the UI renders modal (CPU: a worker thread; GPU: tiles)
LONG_RENDER_SECONDS = 3.0
#: seconds between two timer ticks of a tiled GPU render (each tick renders one tile)
TILE_TICK_SECONDS = 0.01

def operator_params(context, method: str, overrides: str = "", use_panel: bool = True) -> dict:
    """The parameters a Render call uses: the panel's settings of ``method`` (when
    ``use_panel``, else its defaults), updated by ``overrides``, "name=value" pairs
    separated by commas or spaces (as ``cli.py render --param``)."""
    params = panel_params(context.scene, method) if use_panel else {}
    params.update(parse_param_text(overrides))
    return params


def parse_param_text(text: str) -> dict:
    """'steps=64, light_steps=8' -> {"steps": "64", "light_steps": "8"} (coerced later by
    the method's schema)."""
    out = {}
    for item in text.replace(",", " ").split():
        if "=" not in item:
            raise InputError(f"parameters are NAME=VALUE pairs, got '{item}'")
        k, v = item.split("=", 1)
        out[k.strip().replace("-", "_")] = v.strip()
    return out


def render_context(context, method: str, device: str = "auto", params: dict | None = None,
                   width: int | None = None, height: int | None = None, only_selected: bool = False,
                   filepath: str = "", budget_bytes: int = 512 * 2**20, compare: bool = False,
                   storage: str = "PACK", memory_limit_mib: float | None = None):
    """Render the context's scene; returns (RenderResult, bpy Image). Raises InputError.

    params: the method's parameters (its defaults where absent).
    compare: also measure the image against its method's reference (computed once on the
    CPU, then cached); the metrics land in result.info. The output path, the size and the
    memory are checked before anything is rendered (operators/render_output.py)."""
    scene, out, params = prepare(context, method, device, params, width, height, only_selected,
                                 filepath, budget_bytes, storage, memory_limit_mib)
    result = pipeline.render(scene, method, device, params)
    return complete(context, scene, out, result, compare)


def prepare(context, method, device="auto", params=None, width=None, height=None,
            only_selected=False, filepath="", budget_bytes=512 * 2**20, storage="PACK", memory_limit_mib=None):
    """Everything checked before rendering, in this order so that a bad request costs
    nothing: the output path and image storage, the size against the memory (before any
    grid is read), the scene conversion, then the memory again with the grids. Returns
    (core Scene, render_output.Output holding the conversion's warnings, method params)."""
    from ..core import memory
    from .scene_from_blender import render_size

    pipeline.load_blender_methods()
    spec = methods.get(method)
    if budget_bytes is not None and not budget_bytes > 0:
        raise InputError(f"the grid memory budget must be more than 0 MiB, got {budget_bytes / 2**20:g}")
    out = plan_output(context, filepath, storage)
    params = spec.params(params)
    w, h = (int(width), int(height)) if width and height else render_size(context.scene)
    n_lights = sum(o.type == "LIGHT" for o in context.scene.objects)
    gpu_device = "gpu" if device != "cpu" and pipeline.has_gpu_family(spec) else "cpu"
    guard_size(w, h, spec, params, n_lights, 0, gpu_device, memory_limit_mib)  # before any grid
    scene, warnings = scene_from_context(context, width, height, only_selected, budget_bytes)
    guard_size(w, h, spec, params, len(scene.lights), memory.scene_grid_bytes(scene), gpu_device,
               memory_limit_mib)
    out.warnings[:0] = warnings
    return scene, out, params


def complete(context, scene, out, result, compare: bool = False, film_and_warnings=None):
    """After the render: compare, film, Image, EXR (operators/render_output.finish)."""
    result.warnings[:0] = out.warnings
    if compare:
        from .compare import compare_result

        result.info.update(compare_result(scene, result))
    image, _film, more = finish(context, scene, result, out, film_and_warnings)
    result.warnings += more
    return result, image


def worker_render(scene, method: str, params: dict, out):
    """work(progress) -> (RenderResult, (Film, warnings)) for a worker thread (modal_job.Job):
    the method on the CPU, then, for a transparent film, its two background passes, with
    one progress fraction over all of it."""

    def work(progress):
        share = 1.0 / 3.0 if out.transparent else 1.0
        main = (lambda f: progress(share * f)) if progress else None
        result = pipeline.render(scene, method, "cpu", params, progress=main)
        rest = (lambda f: progress(share + (1.0 - share) * f)) if progress else None
        return result, film_in_worker(scene, result, out, rest)

    return work


class PM_OT_render(ModalJob, bpy.types.Operator):
    """Render the scene's volumes with a participating-media method into a float image"""

    bl_idname = "participating_media.render"
    bl_label = "Render Volume"
    bl_options = {"REGISTER"}  # noqa: RUF012 (Blender reads a set)

    method: bpy.props.EnumProperty(name="Method", items=image_method_items)
    device: bpy.props.EnumProperty(name="Device", items=[("auto", "Auto", ""), ("gpu", "GPU", ""), ("cpu", "CPU", "")])
    params: bpy.props.StringProperty(name="Parameters", default="",
                                     description="NAME=VALUE pairs (commas or spaces between) over the panel's "
                                                 "settings of the method, e.g. 'steps=64 light_steps=8'")
    use_panel_params: bpy.props.BoolProperty(name="Panel Settings", default=True,
                                             description="start from the method's settings in the panel "
                                                         "(else from its defaults)")
    width: bpy.props.IntProperty(name="Width", default=0, min=0, description="0: the scene's resolution")
    height: bpy.props.IntProperty(name="Height", default=0, min=0)
    only_selected: bpy.props.BoolProperty(name="Selected Volumes Only", default=False)
    filepath: bpy.props.StringProperty(name="EXR", subtype="FILE_PATH", default="",
                                        options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                                        description="also write the film here: // is the .blend's folder, # the frame")
    compare: bpy.props.BoolProperty(name="Compare with Reference", default=False,
                                    description="measure the error against the method's reference (slow the first time)")
    image_storage: bpy.props.EnumProperty(name="Image", items=STORAGE_ITEMS, default="PACK",
                                          description="how the result Image is kept in the .blend")

    @classmethod
    def poll(cls, context):
        return scene_has_camera(cls, context)

    def _args(self, context):
        settings = getattr(context.scene, "participating_media", None)
        budget = int(settings.budget_mib * 2**20) if settings else 512 * 2**20
        params = operator_params(context, self.method, self.params, self.use_panel_params)
        return (context, self.method, self.device, params, self.width or None,
                self.height or None, self.only_selected, self.filepath, budget, self.image_storage)

    def _fail(self, context, exc):
        self.report({"ERROR"}, str(exc))
        settings = getattr(context.scene, "participating_media", None)
        if settings:
            settings.last_report = f"error: {exc}"
        return {"CANCELLED"}

    def execute(self, context):
        try:
            scene, out, params = prepare(*self._args(context))
            result = pipeline.render(scene, self.method, self.device, params)
            result, image = complete(context, scene, out, result, self.compare)
        except InputError as exc:
            return self._fail(context, exc)
        return self._report(context, result, image)

    def invoke(self, context, event):
        """Long renders run modal with a progress bar (Esc cancels): on the CPU in a worker
        thread, on the GPU tile by tile on the main thread; short ones as ``execute``."""
        if bpy.app.background:
            return self.execute(context)
        return self.start_modal(context)

    def start_modal(self, context):
        """invoke's UI path: what runs modal and what runs at once (tests drive it headless
        with a stand-in window manager)."""
        from ..core import memory

        try:
            scene, out, params = prepare(*self._args(context))
            spec = methods.get(self.method)
            on_cpu = self.device == "cpu" or not pipeline.has_gpu_family(spec) or not pipeline.gpu_status().available
            cam = scene.camera
            spp = memory.samples_per_pixel(spec.params(params), len(scene.lights))
            est = memory.estimate(cam.width, cam.height, memory.scene_grid_bytes(scene), spp,
                                  "cpu" if on_cpu else "gpu")
            if on_cpu and self.device != "gpu" and est.seconds >= LONG_RENDER_SECONDS:  # gpu: fails below
                self._pending = (scene, out)
                self.job_label = f"{self.method} ({est.describe()})"
                return self.start_job(context, worker_render(scene, self.method, params, out))
            tiled = None if on_cpu else tiled_render.tiled_method(scene, self.method, params, self.device)
            if tiled is not None:
                passes = tiled_render.background_passes(tiled, out.transparent)
                if est.seconds * len(passes) >= LONG_RENDER_SECONDS:
                    return self._start_tiles(context, scene, out, params, passes, est)
            result = pipeline.render(scene, self.method, self.device, params)
            result, image = complete(context, scene, out, result, self.compare)
        except InputError as exc:
            return self._fail(context, exc)
        return self._report(context, result, image)

    # ------------------------------------------------------------------ tiled GPU renders

    _tiles = None

    def _start_tiles(self, context, scene, out, params, passes, est):
        """One tile per timer tick on the main thread (operators/tiled_render.py)."""
        self._pending, self._params = (scene, out), params
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(TILE_TICK_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        try:  # resolves the method and prepares its GPU state (uploads) once
            self._tiles = tiled_render.TiledRender(scene, self.method, params, passes, device="gpu")
        except Exception as exc:  # noqa: BLE001 (handed to _gpu_failed, which falls back or reports)
            return self._gpu_failed(context, exc)
        self.job_label = f"{self.method} on the GPU ({self._tiles.describe()}, {est.describe()})"
        self._show_progress(context, 0.0)
        return {"RUNNING_MODAL"}

    def _show_progress(self, context, fraction):
        context.window_manager.progress_update(int(100 * fraction))
        if context.area:
            context.area.header_text_set(f"{self.job_label}: {100 * fraction:.0f}% (Esc cancels)")

    def _end_progress(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.area:
            context.area.header_text_set(None)

    def modal(self, context, event):
        if self._tiles is None:  # a CPU render in a worker thread
            return ModalJob.modal(self, context, event)
        try:
            state = tiled_render.handle_event(self._tiles, event.type)
        except Exception as exc:  # noqa: BLE001 (a driver or shader failure in one tile: _gpu_failed)
            return self._gpu_failed(context, exc)
        if state == "PASS_THROUGH":
            return {"PASS_THROUGH"}
        if state == "RUNNING":
            self._show_progress(context, self._tiles.fraction)
            return {"RUNNING_MODAL"}
        task, self._tiles = self._tiles, None
        self._end_progress(context)
        if state == "CANCELLED":
            self.report({"WARNING"}, f"{self.method} cancelled; the previous image and EXR are unchanged")
            return {"CANCELLED"}
        scene, out = self._pending
        try:
            results = task.results()
            film = task.film(results, out.transparent)
            result, image = complete(context, scene, out, results[0], self.compare, film)
        except InputError as exc:
            return self._fail(context, exc)
        return self._report(context, result, image)

    def _gpu_failed(self, context, exc):
        """With Device Auto the render goes on with the numpy core in a worker thread (as
        pipeline.render falls back); with Device GPU it fails with the reason."""
        task, self._tiles = self._tiles, None
        if task is not None:
            task.cancel()
        scene, out = self._pending
        if self.device == "auto":
            why = f"the GPU path failed ({type(exc).__name__}: {exc}); used the numpy core"
            out.warnings.append(why)  # reported with the result
            self.job_label = f"{self.method} (numpy core)"
            self._job = Job(worker_render(scene, self.method, self._params, out)).start()
            return {"RUNNING_MODAL"}  # the same timer now polls the worker (ModalJob.modal)
        self._end_progress(context)
        if not isinstance(exc, InputError):
            exc = pipeline.DeviceError(f"{self.method}: the GPU path failed ({type(exc).__name__}: {exc})")
        return self._fail(context, exc)

    def cancel(self, context):
        """Blender ends the operator (a file is opened, the window closes): drop the tiles."""
        if self._tiles is not None:
            self._tiles.cancel()
            self._tiles = None
            self._end_progress(context)

    def job_finished(self, context, done):
        (scene, out), (result, film) = self._pending, done
        result, image = complete(context, scene, out, result, self.compare, film)
        return self._report(context, result, image)

    def _report(self, context, result, image):
        settings = getattr(context.scene, "participating_media", None)
        for w in result.warnings:
            self.report({"WARNING"}, w)
        line = f"{result.method} on {result.device}: {result.seconds:.3f} s -> image '{image.name}'"
        if result.info.get("rel_rmse") is not None:
            line += (f", {100 * result.info['rel_rmse']:.2f}% rel. RMSE, p95 {100 * result.info['p95']:.2f}%"
                     f" vs {result.info['reference']}")
        self.report({"INFO"}, line)
        if settings:
            settings.last_report = "\n".join([line] + [f"warning: {w}" for w in result.warnings])
        return {"FINISHED"}


CLASSES = (PM_OT_render,)
