"""Long work in the UI: a modal operator with a progress bar and cancel (Esc).

The core is synchronous and reports progress through a callback (core/marching.py
``Progress``); here that callback runs in a worker thread on the numpy path (gpu calls must
stay on the main thread, so the worker always uses the CPU core), stores the fraction for
the timer to show, and raises ``Cancelled`` once the user pressed Esc. In background mode
(scripts, ``blender -b``) timers never fire, so operators run the same work inline
(``execute``). The Render Volume operator uses the same mixin for long CPU renders.
"""

from __future__ import annotations

import threading

from ..core.errors import InputError
from ..core.numerics.marching import Cancelled


class Job:
    """One computation in a worker thread, with progress and cancellation."""

    def __init__(self, work):
        self.fraction = 0.0
        self.result = None
        self.error: BaseException | None = None
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(work,), daemon=True)

    def progress(self, fraction: float) -> None:
        self.fraction = fraction
        if self._cancel.is_set():
            raise Cancelled()

    def _run(self, work):
        try:
            self.result = work(self.progress)
        except BaseException as exc:  # noqa: BLE001 (handed to the main thread, which reports it)
            self.error = exc

    def start(self):
        self._thread.start()
        return self

    def cancel(self):
        self._cancel.set()

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()


class ModalJob:
    """Mixin for an operator that runs ``work(progress)`` in a Job with a progress bar and
    Esc, then calls ``self.job_finished(context, result)`` on the main thread. The
    operator's ``execute`` stays synchronous (scripts, ``bpy.app.background``)."""

    _job: Job | None = None
    _timer = None
    job_label = "working"

    def start_job(self, context, work):
        self._job = Job(work).start()
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        wm = context.window_manager
        if event.type == "ESC":
            self._job.cancel()
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        wm.progress_update(int(100 * self._job.fraction))
        if context.area:
            context.area.header_text_set(f"{self.job_label}: {100 * self._job.fraction:.0f}% (Esc cancels)")
        if not self._job.done:
            return {"RUNNING_MODAL"}
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.area:
            context.area.header_text_set(None)
        job, self._job = self._job, None
        if isinstance(job.error, Cancelled):
            self.report({"WARNING"}, f"{self.job_label} cancelled; nothing was changed")
            return {"CANCELLED"}
        if isinstance(job.error, InputError):
            self.report({"ERROR"}, str(job.error))
            return {"CANCELLED"}
        if job.error is not None:
            raise job.error
        try:
            return self.job_finished(context, job.result)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


def scene_has_camera(cls, context) -> bool:
    scene = getattr(context, "scene", None)
    if scene is None or scene.camera is None:
        cls.poll_message_set("the scene has no camera: add one (and make it the scene camera) to render")
        return False
    return True
