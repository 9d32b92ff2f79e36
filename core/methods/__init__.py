"""The methods: the contract (``contract.py``), one module per method, and the registry.

Adding a method is a module, a shader family and a registry line:
- a module ``core/methods/<name>.py`` defining ``METHOD = MethodSpec(...)``: its numpy
  implementation, typed parameters (``Param``), validity check, traits, reference,
  benchmark sweep and stability cases;
- optionally a GPU family ``gpu_shaders/<family>.py`` defining ``GPU =
  GPUImplementation(...)`` for the same method (one line in ``gpu_shaders/__init__.py``);
- one line in ``_load()`` below.

Devices are chosen in ``operators/pipeline.py`` alone; nothing in ``core/`` imports bpy,
gpu or ``gpu_shaders``.
"""

from __future__ import annotations

from ..errors import InputError
from .contract import ROLES, MethodSpec, Param, RenderResult, StabilityCase, run_numpy, split_output

__all__ = ["ROLES", "MethodSpec", "Param", "RenderResult", "StabilityCase", "all_methods", "get", "reference_of",
           "register", "rendering_methods", "run_numpy", "split_output", "unregister"]

_REGISTRY: dict[str, MethodSpec] = {}


def _load() -> dict[str, MethodSpec]:
    """The methods, one line each, in the order the UI lists them."""
    if not _REGISTRY:
        from ..references.absorption_reference import METHOD as absorption_reference
        from ..references.path_reference import METHOD as path_reference
        from ..references.single_reference import METHOD as single_reference
        from .absorption import METHOD as absorption
        from .analytic import METHOD as analytic
        from .auto import METHOD as auto
        from .billboards import METHOD as billboards
        from .dsm import METHOD as dsm
        from .halfangle import METHOD as halfangle
        from .illumnet import METHOD as illumnet
        from .lpv import METHOD as lpv
        from .raymarch import METHOD as raymarch
        from .shadowmap import METHOD as shadowmap
        from .sky_precomputed import METHOD as sky_precomputed
        from .sky_preetham import METHOD as sky_preetham
        from .slicing import METHOD as slicing
        from .tfm import METHOD as tfm
        from .vpl import METHOD as vpl
        from .wang import METHOD as wang

        # one line per method, in the order the UI lists them
        for spec in (
            absorption,
            absorption_reference,
            single_reference,
            path_reference,
            raymarch,
            analytic,
            shadowmap,
            dsm,
            tfm,
            slicing,
            halfangle,
            billboards,
            wang,
            vpl,
            lpv,
            illumnet,
            auto,
            sky_preetham,
            sky_precomputed,
        ):
            _REGISTRY[spec.name] = spec
    return _REGISTRY


def register(spec: MethodSpec) -> None:
    """Add a method defined outside core/ (the Cycles referee in operators/, a test's)."""
    _load()[spec.name] = spec


def unregister(name: str) -> None:
    _load().pop(name, None)


def all_methods() -> dict[str, MethodSpec]:
    return dict(_load())


def get(name: str) -> MethodSpec:
    reg = _load()
    if name not in reg:
        raise InputError(f"unknown method '{name}'; known methods: {', '.join(reg)}")
    return reg[name]


def rendering_methods(kind: str = "image") -> list[str]:
    """Methods a user renders with (not references), of ``kind``."""
    return [n for n, s in _load().items() if s.kind == kind and not s.is_reference]


def reference_of(spec: MethodSpec) -> str | None:
    """The name of ``spec``'s ground truth: its ``reference``; a reference is measured
    against its own converged setting; None when it has none."""
    if spec.reference:
        return spec.reference
    if spec.is_reference:
        return spec.name
    return None
