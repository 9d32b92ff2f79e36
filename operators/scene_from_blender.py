"""A Blender scene to the core's scene model (camera, lights, volumes, occluders, world).

Read, never written: nothing here changes the user's data. What is read is what Cycles
renders: render visibility and instances (operators/volume_objects.py), volume node graphs
(operators/volume_material.py), Object-space density scaling. What the model cannot
express (area lights, soft shadows, orthographic cameras, lens shift, world
light scattered into the medium ...) is skipped or refused with a message, never silently
approximated.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import SceneError
from ..core.model.camera import Camera
from ..core.model.geometry import Mesh
from ..core.model.lights import PointLight, SpotLight, SunLight
from ..core.model.media import BoxDensity, Medium
from ..core.model.scene import Scene
from . import blender_units
from .vdb_io import DEFAULT_BUDGET_BYTES


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], float)


def render_size(bl_scene) -> tuple[int, int]:
    r = bl_scene.render
    scale = r.resolution_percentage / 100.0
    return max(1, round(r.resolution_x * scale)), max(1, round(r.resolution_y * scale))


def horizontal_fov(cam_data, width: int, height: int) -> float:
    """Full horizontal angle (radians) of a perspective camera, honouring sensor fit
    (AUTO fits the sensor width to the larger image side)."""
    fit = cam_data.sensor_fit
    if fit == "AUTO":  # the sensor width spans the larger image side
        half = math.atan(0.5 * cam_data.sensor_width / cam_data.lens)
        vertical = height > width
    elif fit == "HORIZONTAL":
        half, vertical = math.atan(0.5 * cam_data.sensor_width / cam_data.lens), False
    else:
        half, vertical = math.atan(0.5 * cam_data.sensor_height / cam_data.lens), True
    if vertical:
        return 2.0 * math.atan(math.tan(half) * width / height)
    return 2.0 * half


def camera_from_blender(obj, width: int, height: int, warnings: list[str]) -> Camera:
    data = obj.data
    if data.type != "PERSP":
        raise SceneError(f"camera '{obj.name}' is {data.type.lower()}; only perspective cameras are supported")
    fov = horizontal_fov(data, width, height)
    if abs(data.shift_x) > 1e-9 or abs(data.shift_y) > 1e-9:
        from ..core.model.shifted_camera import ShiftedCamera

        # Blender shifts by shift x the fitted side (core/model/shifted_camera.py)
        fit = data.sensor_fit
        side = (max(width, height)) if fit == "AUTO" else (width if fit == "HORIZONTAL" else height)
        offset = (data.shift_x * side / width, data.shift_y * side / height)
        return ShiftedCamera(_matrix(obj.matrix_world), fov, width, height, clip_start=data.clip_start,
                             clip_end=data.clip_end, offset=offset)
    return Camera(_matrix(obj.matrix_world), fov, width, height, clip_start=data.clip_start, clip_end=data.clip_end)


def light_from_blender(obj, warnings: list[str], matrix=None):
    data = obj.data
    m = _matrix(obj.matrix_world) if matrix is None else np.asarray(matrix, float)
    forward = -m[:3, 2] / np.linalg.norm(m[:3, 2])  # Blender lights shine along local -Z
    from .light_nodes import light_factor

    color = np.array(data.color, float) * light_factor(obj.name, data, warnings)
    if data.type == "SUN":
        if getattr(data, "angle", 0.0) > 1e-6:
            warnings.append(f"sun '{obj.name}': angle {math.degrees(data.angle):.2f} deg treated as 0 (hard sun)")
        return SunLight(forward, color * data.energy * blender_units.SUN_IRRADIANCE_PER_STRENGTH)
    if data.type in ("POINT", "SPOT"):
        if getattr(data, "shadow_soft_size", 0.0) > 1e-6:
            warnings.append(f"light '{obj.name}': radius {data.shadow_soft_size:.3g} m treated as 0 (point source)")
        intensity = color * blender_units.point_power_to_intensity(data.energy)
        if data.type == "SPOT":
            return SpotLight(m[:3, 3], intensity, forward, float(data.spot_size), float(data.spot_blend))
        return PointLight(m[:3, 3], intensity)
    if data.type == "AREA":
        from .area_lights import area_light_from_blender

        return area_light_from_blender(obj.name, data, m, color, warnings)
    warnings.append(f"light '{obj.name}': {data.type.lower()} lights are not supported; skipped")
    return None


def scene_from_blender(bl_scene, depsgraph, width: int | None = None, height: int | None = None,
                       budget_bytes: int = DEFAULT_BUDGET_BYTES, grid_name: str = "density",
                       only_objects=None, world_lighting: bool = False) -> tuple[Scene, list[str]]:
    """The model of a Blender scene and the warnings made while reading it.

    What is read is what Cycles renders (operators/volume_objects.py): render visibility
    (hide_render, collections, the view layer), Geometry Nodes instances, every volume's
    node graph (operators/volume_material.py) and render space. grid_name is kept for
    callers; the material's own graph says which grids are read.
    only_objects: restrict the volumes to these objects (e.g. the selection).
    world_lighting: the world lights the medium through directional samples
    (operators/world_light.py) as it does in Cycles. Off by default: GPU families draw at
    most 8 sun, point and spot lights, so the samples send every render to the numpy core
    (and device='gpu' fails); off, the world is a background only, with a warning."""
    from .volume_objects import render_visible

    warnings: list[str] = []
    if bl_scene.camera is None:
        raise SceneError(f"scene '{bl_scene.name}' has no camera")
    w, h = render_size(bl_scene)
    if width and height:
        w, h = int(width), int(height)
    camera = camera_from_blender(bl_scene.camera, w, h, warnings)
    # Visibility is per view layer: ask the depsgraph's when it belongs to this scene (not
    # the window's, so a scene that is not shown converts too).
    same = depsgraph.scene.original == bl_scene
    layer = bl_scene.view_layers[depsgraph.view_layer.name] if same else bl_scene.view_layers[0]
    if not same:
        depsgraph = bl_scene.view_layers[0].depsgraph
    visible = {}
    for obj in bl_scene.objects:
        ok, why = render_visible(obj, layer)
        visible[obj.name] = ok
        if not ok and obj.type in ("LIGHT", "VOLUME"):
            warnings.append(f"'{obj.name}' is not rendered: {why}")
    only = None if only_objects is None else {o.name for o in only_objects}
    reader = _Reader(depsgraph, budget_bytes, only, warnings)
    seen = set()
    for inst in depsgraph.object_instances:
        owner = (inst.parent if inst.is_instance else inst.object).original
        if not visible.get(owner.name, False):
            continue
        seen.add(owner.name)
        reader.add(inst.object, owner, _matrix(inst.matrix_world), inst.is_instance)
    for obj in bl_scene.objects:  # render-visible but hidden in the viewport: not evaluated
        if visible[obj.name] and obj.name not in seen and obj.type in ("LIGHT", "VOLUME", "MESH"):
            if obj.modifiers:
                warnings.append(f"'{obj.name}' is hidden in the viewport, so its modifiers are not evaluated here; "
                                "its original data is read")
            reader.add(obj, obj, _unevaluated_matrix(obj, warnings), False)
    from .world_light import read_world

    max_g = max((abs(float(m.g)) for m in reader.media), default=0.0)
    background, world_lights, environment = read_world(bl_scene, max_g, warnings, world_lighting)
    reader.lights += world_lights
    if not reader.media and reader.skipped:
        raise SceneError("the scene has no volume the extension can render: " + "; ".join(reader.skipped))
    scene = Scene(camera, tuple(reader.lights), tuple(reader.media), tuple(reader.meshes), background,
                  name=bl_scene.name, environment=environment)
    return scene, warnings


def _unevaluated_matrix(obj, warnings) -> np.ndarray:
    """The world matrix of an object the depsgraph did not evaluate (its matrix_world is
    stale): parent's world x parent inverse x its own location/rotation/scale."""
    m = _matrix(obj.matrix_basis)
    if obj.parent is not None:
        m = _unevaluated_matrix(obj.parent, warnings) @ _matrix(obj.matrix_parent_inverse) @ m
    if obj.constraints:
        warnings.append(f"'{obj.name}' is hidden in the viewport: its constraints are not evaluated")
    return m


class _Reader:
    """Collects lights, media and opaque meshes from evaluated objects (or instances)."""

    def __init__(self, depsgraph, budget_bytes, only, warnings):
        self.depsgraph, self.budget, self.only, self.warnings = depsgraph, budget_bytes, only, warnings
        self.lights, self.media, self.meshes, self.skipped = [], [], [], []

    def add(self, obj, owner, matrix, is_instance: bool):
        from .volume_objects import volume_media

        kind = obj.type
        if kind == "LIGHT":
            if not getattr(owner, "visible_volume_scatter", True):
                self.warnings.append(f"light '{owner.name}': its volume-scatter ray visibility is off, so it lights "
                                     "no medium; skipped")
                return
            light = light_from_blender(obj, self.warnings, matrix)
            if isinstance(light, list):  # an area light: its stratified point set
                self.lights += light
            elif light is not None:
                self.lights.append(light)
            return
        if kind not in ("VOLUME", "MESH"):
            return
        material = _object_material(obj, owner)
        if kind == "VOLUME":
            if self.only is not None and owner.name not in self.only:
                return
            _ray_visibility_warnings(owner, self.warnings)
            before = len(self.warnings)
            name = owner.name if not is_instance else f"{owner.name}/{obj.name}"
            if material is None and is_instance and getattr(owner, "active_material", None) is not None:
                self.warnings.append(f"volume '{name}' (made by Geometry Nodes) carries no material, so Cycles gives it "
                                     f"its default volume, not the material of '{owner.name}' (add a Set Material "
                                     "node to use it)")
            media = volume_media(obj.data, material, matrix, name, self.budget, self.warnings)
            if not media:
                self.skipped += self.warnings[before:]
            self.media += media
            return
        if kind == "MESH" and len(obj.data.vertices) == 0:
            return  # e.g. the empty mesh of an object whose Geometry Nodes output only a volume
        if _volume_socket_linked(material):
            if self.only is not None and owner.name not in self.only:
                return
            _ray_visibility_warnings(owner, self.warnings)
            before = len(self.warnings)
            media = _mesh_volume(obj, material, matrix, owner.name, self.warnings)
            if not media:
                self.skipped += self.warnings[before:]
            self.media += media
            return
        mesh = mesh_from_evaluated(obj, matrix)
        if mesh is not None:
            self.meshes.append(mesh)


def _object_material(obj, owner):
    """The material Cycles gives an evaluated object or instance: its own first slot.
    Measured (bpy 5.2.3): a Geometry Nodes volume on a mesh object does NOT take the mesh
    object's material; without a Set Material node Cycles renders its default volume
    (operators/volume_objects.py default_volume)."""
    mat = getattr(obj, "active_material", None)
    if mat is None and getattr(obj, "material_slots", None):
        mat = obj.material_slots[0].material
    return mat


def _volume_socket_linked(material) -> bool:
    from .volume_material import volume_output_socket

    socket = volume_output_socket(material)
    return socket is not None and socket.is_linked


def _ray_visibility_warnings(owner, warnings):
    off = [flag for flag in ("visible_camera", "visible_shadow", "visible_volume_scatter")
           if not getattr(owner, flag, True)]
    if off:
        warnings.append(f"volume '{owner.name}': ray visibility {', '.join(off)} is off; the methods cannot hide a "
                        "medium from some rays only, it is read as fully visible")
    if getattr(owner, "is_holdout", False):
        warnings.append(f"volume '{owner.name}' is a holdout; read as an ordinary medium")


def _mesh_volume(obj, material, matrix, name, warnings):
    """A mesh whose material has a volume: a constant medium in its world bounding box
    (exact for an axis-aligned box; a note otherwise)."""
    from .volume_material import volume_coefficients

    where = f"volume mesh '{name}'"
    coeff = volume_coefficients(material, {}, (), f"{where} material '{material.name}'", warnings)
    if coeff is None:
        return []
    if material.node_tree is not None:
        out = next((n for n in material.node_tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
        if out is not None and out.inputs["Surface"].is_linked:
            warnings.append(f"{where}: its material's Surface is ignored (only the volume is read)")
    corners = np.array([matrix @ np.array([*c, 1.0]) for c in obj.bound_box])[:, :3]
    lin = matrix[:3, :3]
    if len(obj.data.vertices) != 8 or np.abs(lin - np.diag(np.diag(lin))).max() > 1e-9:
        warnings.append(f"{where} is not an axis-aligned box; its bounding box is used")
    if not np.any(coeff.sigma_s + coeff.sigma_a + coeff.emission > 0):
        warnings.append(f"{where}: its material gives no scattering, absorption or emission; skipped")
        return []
    return [Medium(BoxDensity(corners.min(0), corners.max(0)), coeff.sigma_s, coeff.sigma_a, coeff.g, name,
                   emission=coeff.emission, phase_function=coeff.phase_function)]


def scene_from_context(context, width: int | None = None, height: int | None = None, only_selected: bool = True,
                       budget_bytes: int = DEFAULT_BUDGET_BYTES, world_lighting: bool = False) -> tuple[Scene, list[str]]:
    """The context's scene; with only_selected, its volumes are limited to the selected
    ones when the selection holds any volume or mesh (else every volume is used)."""
    selected = [o for o in context.selected_objects if o.type in ("VOLUME", "MESH")] if only_selected else []
    return scene_from_blender(context.scene, context.evaluated_depsgraph_get(), width, height, budget_bytes,
                              only_objects=selected or None, world_lighting=world_lighting)


def mesh_from_evaluated(evaluated, matrix) -> Mesh | None:
    """An evaluated mesh object (or instance) placed by ``matrix``; None when it has no
    triangles (e.g. a mesh object whose Geometry Nodes output only a volume)."""
    try:
        mesh = evaluated.to_mesh()
    except RuntimeError:
        return None
    try:
        mesh.calc_loop_triangles()
        n_v, n_t = len(mesh.vertices), len(mesh.loop_triangles)
        if n_t == 0:
            return None
        co = np.empty(n_v * 3)
        mesh.vertices.foreach_get("co", co)
        tris = np.empty(n_t * 3, np.int64)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        evaluated.to_mesh_clear()
    world = co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
    return Mesh(world, tris.reshape(-1, 3), _surface_albedo(evaluated.active_material), evaluated.name)


def _surface_albedo(material) -> np.ndarray:
    if material is None:
        return np.full(3, 0.8)
    if material.node_tree is not None:
        for node in material.node_tree.nodes:
            if node.type in ("BSDF_PRINCIPLED", "BSDF_DIFFUSE") and not node.inputs[0].is_linked:
                return np.array(node.inputs[0].default_value[:3], float)
    return np.array(material.diffuse_color[:3], float)
