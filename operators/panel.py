"""The sidebar panel (3D Viewport > Sidebar > Media)."""

import importlib

import bpy


def _reference_of(method: str) -> str | None:
    from ..core import methods

    try:
        reference = methods.get(method).reference
    except Exception:
        return None
    return reference if reference in methods.all_methods() else None


class PM_PT_main(bpy.types.Panel):
    bl_label = "Participating Media"
    bl_idname = "PM_PT_main"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Media"

    def draw(self, context):
        layout = self.layout
        s = context.scene.participating_media
        layout.operator("participating_media.import_vdb", icon="VOLUME_DATA")
        box = layout.box()
        box.prop(s, "method")
        box.prop(s, "device")
        row = box.row(align=True)
        row.prop(s, "steps")
        row.prop(s, "light_steps")
        box.prop(s, "use_render_size")
        if not s.use_render_size:
            row = box.row(align=True)
            row.prop(s, "width")
            row.prop(s, "height")
        box.prop(s, "only_selected")
        box.prop(s, "output_path")
        box.prop(s, "compare")
        op = box.operator("participating_media.render", icon="RENDER_STILL")
        op.method, op.device, op.steps, op.light_steps = s.method, s.device, s.steps, s.light_steps
        op.width, op.height = (0, 0) if s.use_render_size else (s.width, s.height)
        op.only_selected, op.filepath, op.compare = s.only_selected, s.output_path, s.compare
        reference = _reference_of(s.method)
        if reference:
            ref = box.operator("participating_media.render_long", text=f"Render Reference ({reference})")
            ref.method, ref.width, ref.height = reference, s.width, s.height
        if s.last_report:
            col = layout.column(align=True)
            for line in s.last_report.splitlines():
                row = col.row()
                row.alert = line.startswith(("warning", "error"))
                row.label(text=line)
        # Sections contributed by other modules (viewport preview, skies, ...).
        from . import _CLASS_MODULES

        for name in _CLASS_MODULES:
            mod = importlib.import_module(f"{__package__}.{name}")
            if hasattr(mod, "draw_panel_section"):
                mod.draw_panel_section(layout, context)


CLASSES = (PM_PT_main,)
