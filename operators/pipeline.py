"""Run a method on a scene: choose the device, fall back honestly, prepare once, guard the
output.

This is the one entry the operators, the CLI, the benchmark and the viewport preview call,
and the only place where the device is decided:
- ``device="cpu"``: the numpy core;
- ``device="gpu"``: the method's GPU family, or a DeviceError saying why it cannot run
  (no family, no GPU, the family refused the scene or failed): never a silent fallback;
- ``device="auto"``: the GPU family when there is one and a GPU, else the numpy core,
  with the reason in the warnings when a family existed.

Each device's per-scene state (``prepare``: uploads, tables, macro grids) is kept in
``STATES`` by the scene's content without the camera and the method's ``state_params``, so
a moving view or an animation reuses it; what preparing cost is the result's ``one_time``.
Blender's gpu module is imported only through gpu_shaders/, and only on the GPU path.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from ..core import methods
from ..core.errors import InputError, MethodRangeError
from ..core.methods import RenderResult, split_output
from ..core.methods.contract import unmodelled_features

DEVICES = ("auto", "gpu", "cpu")


class DeviceError(InputError):
    """``device="gpu"`` was asked for and the GPU path cannot run; the message says why."""


_blender_methods_loaded = False


def load_blender_methods() -> None:
    """Register the methods that live on the Blender side (they need bpy)."""
    global _blender_methods_loaded
    if not _blender_methods_loaded:
        from .cycles_reference import METHOD as cycles

        methods.register(cycles)
        _blender_methods_loaded = True


def gpu_status():
    from ..gpu_shaders import runtime

    return runtime.ensure_context()


# --------------------------------------------------------------------------- method choice


def resolve(scene, method: str, params: dict | None = None, device: str = "auto"):
    """The method that renders ``scene``: ``method`` when its check() passes, else its
    fallback (and the fallback's, ...) with the reason. Returns (spec, params, warnings,
    requested method name or None when ``method`` itself renders). A chooser (auto) gets
    ``probe_renderer(device)`` to measure candidates on the scene with."""
    load_blender_methods()
    spec = methods.get(method)
    p = spec.params(params)
    if spec.kind != "sky":  # sky methods take no scene (scene is None)
        scene.validate(need_lights=spec.needs_lights)
    if spec.choose is not None:  # auto: the chosen method renders, with its own range and fallback
        choice = spec.choose(scene, p, render=probe_renderer(device))
        c_spec, c_p, c_warnings, _ = resolve(scene, choice.method, choice.params)
        own = list(spec.check(scene, p)) if spec.check is not None else []
        return c_spec, c_p, own + c_warnings, method
    try:
        warnings = list(spec.check(scene, p)) if spec.check is not None else []
        if spec.kind == "image":
            warnings += unmodelled_features(spec, scene)
        return spec, p, warnings, None
    except MethodRangeError as exc:
        if spec.fallback is None:
            raise
        fb_spec, fb_p, fb_warnings, _ = resolve(scene, spec.fallback, methods.get(spec.fallback).shared_params(params))
        note = f"{method} is outside its valid range ({exc}); rendered with {fb_spec.name} instead"
        return fb_spec, fb_p, [note] + fb_warnings, method


def probe_renderer(device: str = "auto"):
    """render(scene, method, params) -> (image, device used), or None when a fallback drew
    it: how auto's probe (core/analysis/own_probe.py) renders a candidate, on ``device``."""

    def render_candidate(scene, method, params):
        try:
            r = render(scene, method, device, params)
        except InputError:  # not for this scene, or not on this device (DeviceError): left predicted
            return None
        return (r.image, r.device) if r.method == method else None

    return render_candidate


def has_gpu_family(spec) -> bool:
    """Whether ``spec`` has a GPU family (whether or not a GPU is here)."""
    try:
        from .. import gpu_shaders

        return gpu_shaders.implementation(spec.name) is not None
    except ImportError:
        return False


def gpu_implementation(spec):
    """(the method's GPU family, None) when it can run on the GPU here, else (None, why);
    ``why`` is None too when the method simply has no family."""
    try:
        from .. import gpu_shaders

        impl = gpu_shaders.implementation(spec.name)
    except ImportError as exc:
        return None, f"Blender's gpu module is not importable ({exc})"
    if impl is None:
        return None, None
    status = gpu_status()
    if not status.available:
        return None, status.describe()
    return impl, None


# --------------------------------------------------------------------------- prepared state


class StateCache:
    """The prepared states of the last few (device, method, scene content, parameters);
    least recently used first out, so GPU textures of old scenes are freed."""

    def __init__(self, capacity: int = 3):
        self.capacity = capacity
        self._entries: OrderedDict = OrderedDict()

    @staticmethod
    def key(device: str, spec, scene, params: dict) -> tuple:
        content = scene.fingerprint(camera=False) if scene is not None else None
        return device, spec.name, content, tuple((k, params[k]) for k in spec.state_params)

    def get(self, device: str, spec, prepare, scene, params: dict, progress=None):
        """(state, one_time): the cached state, or ``prepare``'s, timed."""
        key = self.key(device, spec, scene, params)
        if key in self._entries:
            self._entries.move_to_end(key)
            return self._entries[key], {"state_reused": True}
        t = time.perf_counter()
        state, info = prepare(scene, params, progress)
        one_time = {"prepare_seconds": time.perf_counter() - t, "state_reused": False, **(info or {})}
        self._entries[key] = state
        while len(self._entries) > self.capacity:
            self._entries.popitem(last=False)
        return state, one_time

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


STATES = StateCache()


def _prepare_for(device: str, spec, impl):
    """The prepare function the state cache runs for ``impl`` on ``device``: a GPU family
    that builds on the numpy core's state gets it from the cache (prepared once)."""
    if device == "gpu" and getattr(impl, "uses_core_state", False):
        def prepare(scene, params, progress=None):
            core_state, core_cost = STATES.get("cpu", spec, spec.prepare, scene, params, progress)
            state, info = impl.prepare(scene, params, progress, core_state)
            return state, {**{f"core_{k}": v for k, v in core_cost.items()}, **(info or {})}

        return prepare
    return impl.prepare


def _run(device: str, spec, impl, scene, params: dict, progress):
    """(image, info, one_time, frame seconds) of ``impl`` (a MethodSpec or a GPU family)."""
    one_time: dict = {}
    if impl.prepare is not None:
        state, one_time = STATES.get(device, spec, _prepare_for(device, spec, impl), scene, params, progress)
        t = time.perf_counter()
        out = impl.render(scene, params, progress, state)
    else:
        t = time.perf_counter()
        out = impl.render(scene, params, progress)
    seconds = time.perf_counter() - t
    image, info = split_output(out)
    return image, info, one_time, seconds


def _gpu_run(spec, impl, scene, params, progress):
    """(image, info, one_time, seconds, warnings) on the GPU; grids beyond the GPU budget
    are rendered from their coarsest level that fits (gpu_shaders/grid_budget.py)."""
    from ..gpu_shaders import grid_budget, runtime

    scene, warnings = grid_budget.fit_scene(scene)
    before = runtime.compiled_shader_count()
    image, info, one_time, seconds = _run("gpu", spec, impl, scene, params, progress)
    compiled = runtime.compiled_shader_count() - before
    if compiled:
        one_time["shaders_compiled"] = compiled
    return image, info, one_time, seconds, warnings


# --------------------------------------------------------------------------- rendering


def guard_image(image: np.ndarray, warnings: list[str]) -> np.ndarray:
    """Every written pixel is finite and non-negative; say how many were not."""
    bad = ~np.isfinite(image)
    neg = image < 0
    if bad.any() or neg.any():
        warnings.append(f"output guard: {int(bad.sum())} non-finite and {int(neg.sum())} negative values set to 0")
        image = np.where(bad | neg, 0.0, image).astype(np.float32)
    return image


def render(scene, method: str, device: str = "auto", params: dict | None = None,
           progress=None, raw_out: list | None = None) -> RenderResult:
    """Render ``scene`` with ``method`` on ``device`` ('auto', 'gpu' or 'cpu').

    raw_out: a list; when given, the method's raw image (before guard_image) is appended to
    it (the stability sweeps count the NaN / negative values the guard then removes)."""
    if device not in DEVICES:
        raise InputError(f"unknown device '{device}'; use one of {', '.join(DEVICES)}")
    spec, p, warnings, requested = resolve(scene, method, params, device)
    image = None
    used = "cpu"
    if device in ("auto", "gpu"):
        impl, why = gpu_implementation(spec)
        if impl is None:
            if device == "gpu":
                raise DeviceError(f"{spec.name} cannot run on the GPU: {why or 'it has no GPU implementation'}")
            if why:
                warnings.append(f"{why}; used the numpy core")
        else:
            try:
                image, info, one_time, seconds, coarsened = _gpu_run(spec, impl, scene, p, progress)
                warnings += coarsened
                used = "gpu"
            except Exception as exc:  # a driver or shader failure must not cost the user the image
                what = (f"the GPU path refused the scene ({exc})" if isinstance(exc, InputError)
                        else f"the GPU path failed ({type(exc).__name__}: {exc})")
                if device == "gpu":
                    raise DeviceError(f"{spec.name}: {what}") from exc
                warnings.append(f"{what}; used the numpy core")
    if image is None:
        image, info, one_time, seconds = _run("cpu", spec, spec, scene, p, progress)
    one_time.update(info.pop("one_time", {}))
    if raw_out is not None:
        raw_out.append(np.array(image, copy=True))
    image = guard_image(image, warnings)
    if requested:
        info["requested_method"] = requested
        chooser = methods.get(requested)
        if chooser.choose is not None:
            info.update(chooser.choose(scene, chooser.params(params), render=probe_renderer(device)).info())
    return RenderResult(image, spec.name, used, seconds, p, warnings, info, one_time)


def dispatch_preview(scene, method: str, params: dict, out):
    """For the viewport preview: the method's (or its fallback's) GPU image of ``scene`` as
    an RGBA32F texture in GL orientation, reusing the prepared state. A family with
    ``dispatch`` draws into ``out`` without a readback; any other GPU family renders its
    image as the Render operator does and the image is uploaded (one readback and one
    upload of a viewport-sized image, a few ms). Returns (texture, objects to keep alive
    until it is drawn, note on a fallback or "")."""
    spec, p, warnings, requested = resolve(scene, method, params)
    impl, why = gpu_implementation(spec)
    if impl is None:
        raise DeviceError(f"the viewport preview needs {spec.name} on the GPU ({why or 'it has no GPU implementation'})")
    from ..gpu_shaders import grid_budget, runtime

    note = warnings[0] if requested else ""
    if impl.dispatch is None:
        image, _, _, _, _ = _gpu_run(spec, impl, scene, p, None)
        image = guard_image(image, [])
        return runtime.image_texture(image), None, note
    scene, _ = grid_budget.fit_scene(scene)  # the preview draws the coarser level of a grid too large
    state = STATES.get("gpu", spec, _prepare_for("gpu", spec, impl), scene, p)[0] if impl.prepare is not None else None
    keep = impl.dispatch(scene, p, out, state)
    return out, (keep, state), note
