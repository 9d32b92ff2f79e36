"""Import an OpenVDB file as a Blender Volume object that Cycles and the project render.

The file is read and checked first (operators/vdb_io.py): a file that is missing, not a
VDB, has no float grid or an empty one is refused before anything in the scene changes.
If the grid needed repair (NaN, negative voxels) or downsampling, the repaired grid is
written to a copy and the Volume object points at it; the user's file is never modified.
The copy is named by a hash of the source's resolved path, its content, the grid and the
budget (``repaired_name``), so two different files that share a name never share a copy.
It is written beside the saved .blend (``//<blend>_pm_volumes/``, a relative path), or, in a
file never saved, in the cache folder with a warning that the .blend depends on it; when
such a file is saved, a save_pre handler moves the copy beside the new .blend and makes the
path relative (``relocate_cached_volumes``), so a saved .blend never depends on the cache.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
from pathlib import Path

import bpy
import numpy as np
from bpy.app.handlers import persistent
from bpy_extras.io_utils import ImportHelper

from ..core.errors import InputError
from ..core.evaluation.benchmark import cache_dir
from .vdb_io import DEFAULT_BUDGET_BYTES, read_vdb, write_vdb


def volume_material(name: str, grid_name: str = "density", density_scale: float = 1.0,
                    color=(0.5, 0.5, 0.5), anisotropy: float = 0.0, absorption_color=(0, 0, 0)):
    """A Principled Volume whose Density is Attribute(grid) x scale. Cycles rendered the
    node's own Density Attribute field black in 5.2; an Attribute node renders correctly."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 5 materials always have one; older ones need use_nodes
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    pv = nodes.new("ShaderNodeVolumePrincipled")
    attr = nodes.new("ShaderNodeAttribute")
    mul = nodes.new("ShaderNodeMath")
    attr.attribute_name = grid_name
    mul.operation = "MULTIPLY"
    mul.inputs[1].default_value = density_scale
    pv.inputs["Density Attribute"].default_value = ""
    pv.inputs["Color"].default_value = (*color, 1.0)
    pv.inputs["Absorption Color"].default_value = (*absorption_color, 1.0)
    pv.inputs["Anisotropy"].default_value = anisotropy
    links.new(attr.outputs["Fac"], mul.inputs[0])
    links.new(mul.outputs["Value"], pv.inputs["Density"])
    links.new(pv.outputs["Volume"], out.inputs["Volume"])
    attr.location, mul.location, pv.location, out.location = (-600, 0), (-400, 0), (-200, 0), (100, 0)
    return mat


def content_hash(path: Path, extra: str = "") -> str:
    """sha256 of the resolved path, the file's bytes and ``extra``, 16 hex digits."""
    h = hashlib.sha256(str(path.resolve()).encode() + b"\0" + extra.encode() + b"\0")
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def repaired_name(path: Path, grid_name: str, budget_bytes: int) -> str:
    return f"{path.stem}_{grid_name}_{content_hash(path, f'{grid_name}/{budget_bytes}')}.vdb"


def cache_volume_dir() -> Path:
    return cache_dir() / "volumes"


def blend_volume_dir(blend_path: str) -> Path:
    blend = Path(blend_path)
    return blend.parent / f"{blend.stem}_pm_volumes"


def write_repaired(loaded, folder: Path, name: str, grid_name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / name
    if not target.is_file():  # same hash: same source, grid and budget, so the same copy
        g = loaded.grid
        unpadded = g.data[1:-1, 1:-1, 1:-1]
        shift = np.eye(4)
        shift[:3, 3] = 1.0
        tmp = folder / f".{name}.tmp"
        write_vdb(tmp, unpadded, g.index_to_world @ shift, name=grid_name)
        os.replace(tmp, target)
    return target


def vdb_sequence(filepath) -> tuple[int, int]:
    """(number of frames, first frame number) of the numbered run of VDB files the file
    belongs to, as Blender's own Import OpenVDB detects it: siblings named like it with the
    digits at the end of the stem changed, consecutive around its number; (1, 0) alone."""
    path = Path(filepath)
    m = re.fullmatch(r"(.*?)(\d+)", path.stem)
    if m is None:
        return 1, 0
    head, digits = m.group(1), m.group(2)
    pattern = re.compile(re.escape(head) + r"(\d+)" + re.escape(path.suffix) + "$")
    numbers = set()
    for sibling in path.parent.iterdir():
        mm = pattern.fullmatch(sibling.name)
        if mm is not None and sibling.is_file():
            numbers.add(int(mm.group(1)))
    n = int(digits)
    lo = hi = n
    while lo - 1 in numbers:
        lo -= 1
    while hi + 1 in numbers:
        hi += 1
    return hi - lo + 1, lo


def import_vdb(context, filepath: str, grid_name: str = "density", density_scale: float = 1.0,
               budget_bytes: int = DEFAULT_BUDGET_BYTES, use_sequence: bool = True):
    """Check the file, then create the Volume object. Returns (object, warnings).

    use_sequence: a file numbered like ``smoke_0012.vdb`` with numbered siblings becomes a
    sequence following the scene's frame, set up as Blender's importer does (frame start 1,
    duration the run's length, offset first number - 1): frame 1 shows the first file."""
    if not budget_bytes > 0:
        raise InputError(f"the memory budget must be more than 0 MiB, got {budget_bytes / 2**20:g}")
    loaded = read_vdb(filepath, grid_name, budget_bytes)  # raises InputError before any change
    path = Path(filepath).resolve()
    vdb_path = str(path)
    count, first = vdb_sequence(path) if use_sequence else (1, 0)
    if count > 1 and loaded.warnings:
        loaded.warnings.append(f"the sequence's frames are read as they are on disk (the repair above is for "
                               f"'{path.name}' only)")
    elif loaded.warnings and any(k in w for w in loaded.warnings for k in ("set to 0", "clamped", "downsampled")):
        # Blender would load the raw file: point it at the repaired grid instead.
        name = repaired_name(path, grid_name, budget_bytes)
        if bpy.data.filepath:
            folder = blend_volume_dir(bpy.data.filepath)
            repaired = write_repaired(loaded, folder, name, grid_name)
            vdb_path = f"//{folder.name}/{name}"
            loaded.warnings.append(f"the Volume object reads a repaired copy beside the .blend: {repaired}")
        else:
            repaired = write_repaired(loaded, cache_volume_dir(), name, grid_name)
            vdb_path = str(repaired)
            loaded.warnings.append(f"the Volume object reads a repaired copy in the cache folder ({repaired}): "
                                   "this unsaved .blend depends on it until saved (saving moves the copy "
                                   "beside the .blend)")
    vol = bpy.data.volumes.new(path.stem)
    vol.filepath = vdb_path
    if count > 1:
        vol.is_sequence = True
        vol.frame_duration = count
        vol.frame_start = 1
        vol.frame_offset = first - 1
        loaded.warnings.append(f"'{path.name}' is one of a sequence of {count} files (from {first}); "
                               "the volume follows the scene's frame")
    obj = bpy.data.objects.new(path.stem, vol)
    obj.data.materials.append(volume_material(f"{path.stem} volume", grid_name, density_scale))
    context.collection.objects.link(obj)
    for other in context.view_layer.objects.selected:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj, loaded.warnings


def cache_dependent_volumes() -> list:
    """Volumes whose file is a repaired copy in the cache folder."""
    cache = cache_volume_dir().resolve()
    out = []
    for vol in bpy.data.volumes:
        if vol.filepath and not vol.filepath.startswith("//"):
            try:
                if Path(vol.filepath).resolve().parent == cache:
                    out.append(vol)
            except OSError:
                continue
    return out


@persistent
def relocate_cached_volumes(target_blend, *_args):
    """save_pre: copy every cache-dependent repaired VDB beside the .blend being written
    and point its Volume there by a path relative to the .blend."""
    if not target_blend:
        return
    folder = blend_volume_dir(target_blend)
    for vol in cache_dependent_volumes():
        src = Path(vol.filepath)
        if not src.is_file():
            print(f"participating_media: warning: '{vol.name}' reads {src}, which is gone from the cache",
                  file=sys.stderr)
            continue
        folder.mkdir(parents=True, exist_ok=True)
        dst = folder / src.name
        if not dst.is_file():
            shutil.copyfile(src, dst)
        # Blender rebases relative paths from the current .blend's folder to the new one.
        base = Path(bpy.data.filepath).parent if bpy.data.filepath else Path(target_blend).parent
        vol.filepath = "//" + os.path.relpath(dst, base).replace(os.sep, "/")


class PM_OT_import_vdb(bpy.types.Operator, ImportHelper):
    """Import an OpenVDB file as a Volume object with a Principled Volume material"""

    bl_idname = "participating_media.import_vdb"
    bl_label = "Import OpenVDB"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    filename_ext = ".vdb"
    filter_glob: bpy.props.StringProperty(default="*.vdb", options={"HIDDEN"})
    grid: bpy.props.StringProperty(name="Grid", default="density")
    density_scale: bpy.props.FloatProperty(name="Density", default=1.0, min=0.0,
                                           description="Principled Volume density (1/m per grid unit)")
    budget_mib: bpy.props.FloatProperty(name="Memory Budget (MiB)", default=512, min=1)
    use_sequence: bpy.props.BoolProperty(name="Detect Sequence", default=True,
                                         description="A numbered file with numbered siblings becomes a sequence")

    @classmethod
    def poll(cls, context):
        if getattr(context, "collection", None) is None:
            cls.poll_message_set("no collection to import into")
            return False
        return True

    def execute(self, context):
        try:
            obj, warnings = import_vdb(context, self.filepath, self.grid, self.density_scale,
                                       int(self.budget_mib * 2**20), self.use_sequence)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for w in warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"imported '{obj.name}'")
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(PM_OT_import_vdb.bl_idname, text="OpenVDB (Participating Media)")


CLASSES = (PM_OT_import_vdb,)


def register_extra():
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    if relocate_cached_volumes not in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.append(relocate_cached_volumes)


def unregister_extra():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    if relocate_cached_volumes in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.remove(relocate_cached_volumes)
