"""Blender side: operators, panel, and the conversions between Blender and the core.

Modules that define bpy classes list them in CLASSES; register() walks them in order.
"""

import importlib

_CLASS_MODULES = ["properties", "import_volume", "render", "long_task", "viewport_preview", "panel", "sky", "clouds", "vpl_progressive"]


def _classes():
    for name in _CLASS_MODULES:
        yield from importlib.import_module(f"{__package__}.{name}").CLASSES


def register():
    import bpy

    for cls in _classes():
        bpy.utils.register_class(cls)
    for name in _CLASS_MODULES:
        mod = importlib.import_module(f"{__package__}.{name}")
        if hasattr(mod, "register_extra"):
            mod.register_extra()


def unregister():
    import bpy

    for name in reversed(_CLASS_MODULES):
        mod = importlib.import_module(f"{__package__}.{name}")
        if hasattr(mod, "unregister_extra"):
            mod.unregister_extra()
    for cls in reversed(list(_classes())):
        bpy.utils.unregister_class(cls)
