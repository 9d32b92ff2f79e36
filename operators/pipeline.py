"""Run a method on a scene: choose the device, fall back honestly, guard the output.

This is the one entry the operators, the CLI and the benchmark call. It imports Blender's
gpu module only through gpu_shaders/, and only when the GPU path is taken.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from ..core import methods
from ..core.errors import InputError, MethodRangeError
from ..core.methods import RenderResult

DEVICES = ("auto", "gpu", "cpu")

#: Methods that live on the Blender side (they need bpy); each module defines METHOD.
BLENDER_METHOD_MODULES: list[str] = ["cycles_reference"]

_blender_methods_loaded = False


def load_blender_methods() -> None:
    global _blender_methods_loaded
    if not _blender_methods_loaded:
        for mod in BLENDER_METHOD_MODULES:
            methods.register(importlib.import_module(f"{__package__}.{mod}").METHOD)
        _blender_methods_loaded = True


def gpu_status():
    from ..gpu_shaders import runtime

    return runtime.ensure_context()


def _gpu_render(spec, scene, params):
    from ..gpu_shaders import runtime

    family = importlib.import_module(f"{__package__.rsplit('.', 1)[0]}.gpu_shaders.{spec.gpu_family}")
    before = runtime.compiled_shader_count()
    t = time.perf_counter()
    image = family.render(scene, params)
    seconds = time.perf_counter() - t
    compiled = runtime.compiled_shader_count() - before
    return np.ascontiguousarray(image, np.float32), seconds, compiled


def guard_image(image: np.ndarray, warnings: list[str]) -> np.ndarray:
    """Every written pixel is finite and non-negative; say how many were not."""
    bad = ~np.isfinite(image)
    neg = image < 0
    if bad.any() or neg.any():
        warnings.append(f"output guard: {int(bad.sum())} non-finite and {int(neg.sum())} negative values set to 0")
        image = np.where(bad | neg, 0.0, image).astype(np.float32)
    return image


def render(scene, method: str, device: str = "auto", params: dict | None = None,
           progress=None, _fallback_from: str | None = None, raw_out: list | None = None) -> RenderResult:
    """Render ``scene`` with ``method`` on ``device`` ('auto', 'gpu' or 'cpu').

    raw_out: a list; when given, the method's raw image (before guard_image) is appended to
    it (the stability sweeps count the NaN / negative values the guard then removes)."""
    if device not in DEVICES:
        raise InputError(f"unknown device '{device}'; use one of {', '.join(DEVICES)}")
    load_blender_methods()
    spec = methods.get(method)
    p = spec.params(params)
    if spec.kind != "sky":  # sky methods take no scene (scene is None)
        scene.validate(need_lights=spec.needs_lights)
    warnings: list[str] = []
    try:
        if spec.check is not None:
            warnings += list(spec.check(scene, p))
    except MethodRangeError as exc:
        if spec.fallback is None:
            raise
        fb = methods.get(spec.fallback)
        shared = {k: v for k, v in (params or {}).items() if k in fb.defaults}
        result = render(scene, spec.fallback, device, shared, progress, _fallback_from=method, raw_out=raw_out)
        result.warnings.insert(0, f"{method} is outside its valid range ({exc}); rendered with {spec.fallback} instead")
        return result

    used = "cpu"
    info: dict = {}
    image = None
    if device in ("auto", "gpu") and spec.gpu_family:
        status = gpu_status()
        if status.available:
            try:
                image, seconds, compiled = _gpu_render(spec, scene, p)
                used = "gpu"
                if compiled:
                    info["shaders_compiled"] = compiled
            except InputError as exc:
                warnings.append(f"GPU path refused the scene ({exc}); used the numpy core")
            except Exception as exc:  # a driver or shader failure must not cost the user the image
                warnings.append(f"GPU path failed ({type(exc).__name__}: {exc}); used the numpy core")
        else:
            warnings.append(f"{status.describe()}; used the numpy core")
    elif device == "gpu":
        warnings.append(f"{method} has no GPU implementation; used the numpy core")
    if image is None:
        t = time.perf_counter()
        image, info_cpu = methods.run_numpy(spec, scene, p, progress)
        seconds = time.perf_counter() - t
        info.update(info_cpu)
    if raw_out is not None:
        raw_out.append(np.array(image, copy=True))
    image = guard_image(image, warnings)
    if _fallback_from:
        info["requested_method"] = _fallback_from
    return RenderResult(image, method, used, seconds, p, warnings, info)
