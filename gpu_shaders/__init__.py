"""GLSL shader families (one per method) and their create-info builders; runtime.py is
the GPU layer they share. Importing a family module needs Blender's gpu module, so the
families are loaded only when the pipeline takes the GPU path.

Each family module defines ``GPU = GPUImplementation(method=..., ...)`` (family.py); the
families are listed once, in ``_load()``, one line each, as core/methods/__init__.py lists the
methods.
"""

from __future__ import annotations

_IMPLEMENTATIONS: dict = {}


def _load() -> dict:
    """The GPU families, one line each."""
    if not _IMPLEMENTATIONS:
        import bpy  # noqa: F401  (the bpy module makes Blender's gpu module importable)

        from .absorption import GPU as absorption
        from .analytic import GPU as analytic
        from .billboards import GPU as billboards
        from .dsm import GPU as dsm
        from .halfangle import GPU as halfangle
        from .illumnet import GPU as illumnet
        from .lpv import GPU as lpv
        from .raymarch import GPU as raymarch
        from .shadowmap import GPU as shadowmap
        from .sky_precomputed import GPU as sky_precomputed
        from .sky_preetham import GPU as sky_preetham
        from .slicing import GPU as slicing
        from .tfm import GPU as tfm
        from .vpl import GPU as vpl
        from .wang import GPU as wang

        # one line per family
        for impl in (
            absorption,
            analytic,
            raymarch,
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
            sky_preetham,
            sky_precomputed,
        ):
            _IMPLEMENTATIONS[impl.method] = impl
    return _IMPLEMENTATIONS


def register(impl) -> None:
    """Add a family defined elsewhere (a test's toy family)."""
    _load()[impl.method] = impl


def unregister(method: str) -> None:
    _load().pop(method, None)


def implementation(method: str):
    """The GPU implementation of ``method``, or None when it has none."""
    return _load().get(method)


def implementations() -> dict:
    return dict(_load())
