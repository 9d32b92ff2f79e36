"""The method registry.

Adding a method is a module, a shader family and a registry entry:
- a module ``core/<name>.py`` defining ``METHOD = MethodSpec(...)`` with its numpy
  implementation, defaults, validity check and reference;
- optionally a GPU family ``gpu_shaders/<family>.py`` with ``render(scene, params)``;
- its module name in ``_MODULES`` below.

Devices are chosen in ``operators/pipeline.py``; nothing here imports bpy or gpu.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .errors import InputError
from .marching import Progress


@dataclass
class RenderResult:
    """A rendered image and how it was made.

    image: float32 (height, width, 4), scene-linear RGB radiance W/(m^2 sr) (background
    included) and alpha = 1 - T, the opacity of the camera ray (mean over channels).
    """

    image: np.ndarray
    method: str
    device: str = "cpu"
    seconds: float = 0.0
    params: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"method": self.method, "device": self.device, "seconds": round(self.seconds, 6),
                "params": self.params, "warnings": self.warnings, **self.info}


@dataclass(frozen=True)
class MethodSpec:
    """One rendering method.

    render: numpy implementation, (scene, params, progress) -> image (H, W, 4) or
        (image, info dict).
    defaults: parameter names and default values (the CLI and the panel show these).
    check: (scene, params) -> list of warnings; raises MethodRangeError when the method is
        outside its valid regime (the pipeline then runs ``fallback`` if there is one).
    gpu_family: module name under gpu_shaders/ with ``render(scene, params)``, or None.
    reference: name of the method whose image is this method's ground truth.
    needs_lights: refuse a scene without lights.
    """

    name: str
    summary: str
    render: Callable[..., Any]
    defaults: dict = field(default_factory=dict)
    check: Callable[..., list] | None = None
    gpu_family: str | None = None
    reference: str | None = None
    fallback: str | None = None
    needs_lights: bool = False

    def params(self, overrides: dict | None = None) -> dict:
        """Defaults updated by the non-None overrides; unknown names are refused."""
        p = dict(self.defaults)
        for k, v in (overrides or {}).items():
            if v is None:
                continue
            if k not in p:
                raise InputError(f"method '{self.name}' has no parameter '{k}' (it has: {', '.join(p) or 'none'})")
            p[k] = type(p[k])(v) if p[k] is not None else v
        return p


# Method modules, in the order the UI lists them.
_MODULES = [
    "absorption",
    "absorption_reference",
]

_REGISTRY: dict[str, MethodSpec] = {}


def _load() -> dict[str, MethodSpec]:
    if not _REGISTRY:
        for mod in _MODULES:
            spec = importlib.import_module(f"{__package__}.{mod}").METHOD
            _REGISTRY[spec.name] = spec
    return _REGISTRY


def all_methods() -> dict[str, MethodSpec]:
    return dict(_load())


def get(name: str) -> MethodSpec:
    reg = _load()
    if name not in reg:
        raise InputError(f"unknown method '{name}'; known methods: {', '.join(reg)}")
    return reg[name]


def run_numpy(spec: MethodSpec, scene, params: dict, progress: Progress | None = None):
    """Run a method's numpy implementation; returns (image float32, info dict)."""
    out = spec.render(scene, params, progress)
    image, info = out if isinstance(out, tuple) else (out, {})
    return np.ascontiguousarray(image, dtype=np.float32), info
