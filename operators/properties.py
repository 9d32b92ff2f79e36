"""Per-scene settings of the panel and the Render operator (Scene.participating_media)."""

import bpy

from ..core import methods


def _image_methods(self, context):
    return [(name, name, spec.summary) for name, spec in methods.all_methods().items() if spec.kind == "image"]


class PM_Settings(bpy.types.PropertyGroup):
    method: bpy.props.EnumProperty(name="Method", items=_image_methods, description="Rendering method")
    device: bpy.props.EnumProperty(name="Device", default="auto", items=[
        ("auto", "Auto", "GPU when available, else the numpy core"),
        ("gpu", "GPU", "Blender's gpu module (falls back to numpy, saying why)"),
        ("cpu", "CPU", "the numpy core")])
    steps: bpy.props.IntProperty(name="Steps", default=128, min=1, max=4096,
                                 description="samples between the medium's entry and exit per camera ray")
    light_steps: bpy.props.IntProperty(name="Light Steps", default=16, min=1, max=1024,
                                       description="samples along each light ray")
    use_render_size: bpy.props.BoolProperty(name="Scene Resolution", default=False,
                                            description="render at the scene's output resolution")
    width: bpy.props.IntProperty(name="Width", default=256, min=1, max=8192)
    height: bpy.props.IntProperty(name="Height", default=256, min=1, max=8192)
    only_selected: bpy.props.BoolProperty(name="Selected Volumes Only", default=True)
    output_path: bpy.props.StringProperty(name="EXR", subtype="FILE_PATH", default="",
                                          description="also write the image here (scene-linear EXR)")
    compare: bpy.props.BoolProperty(name="Compare with Reference", default=False,
                                    description="measure the error against the method's reference (slow the first time)")
    budget_mib: bpy.props.FloatProperty(name="Grid Budget (MiB)", default=512, min=1,
                                        description="dense grids above this are downsampled")
    last_report: bpy.props.StringProperty(name="Last Result", default="")


CLASSES = (PM_Settings,)


def register_extra():
    bpy.types.Scene.participating_media = bpy.props.PointerProperty(type=PM_Settings)


def unregister_extra():
    del bpy.types.Scene.participating_media
