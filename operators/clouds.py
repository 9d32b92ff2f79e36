"""Wang's billboard clouds written into Blender: *Generate Clouds* and what ``cli.py clouds``
builds (core/methods/wang.py fills the boxes and shades the sprites).

For every cloud box (a mesh or an empty the user placed; marked ``pm_cloud_box``) one cloud
object ``<box> Cloud`` holds a mesh of points only, in world coordinates (identity
transform), with per-point attributes

    size (FLOAT, half-size m), sprite (INT, tile 0-15), shade (FLOAT, the artistic shade),
    colour (FLOAT_VECTOR, radiance W/(m^2 sr) = shade E_sun / pi + ambient x world),
    opacity (FLOAT)

and a Geometry Nodes modifier (group ``PM Cloud Sprites``) instancing a 2 x 2 m plane (UVs
stored as ``UVMap``) on every point, scaled by ``size`` and turned to face the active
camera's position (Z toward it, Y as close to world up as it can be), locked to the
camera's image plane within the lock distance as the ``wang`` method does (blended by a
smoothstep from lock to 2 lock). It follows the active camera through an animation: the
modifier reads the Active Camera node.

The material ``PM Cloud Sprite`` reads the instancer's attributes: tile k of the 4x4 sprite
sheet (column k mod 4, row floor(k / 4), row 0 at the bottom), the sheet's alpha a, and
mixes Transparent and Emission(colour, 1) by opacity x a, the premultiplied over of the
``wang`` method. The sheet is the float Image ``PM Cloud Sprites``, packed into the .blend
as EXR (operators/result_images.py). Cycles needs a transparency bounce per sprite layer
a ray crosses: ``transparent_max_bounces`` is set to the largest overlap seen from the
camera (at least 64; ``sprite_overlap``), and EEVEE draws the material blended.

Regenerating (the operator again, or ``generate`` with new settings) replaces the points of
the existing cloud object in place (same object, modifier and material) and reads each box
as it is now: the user's moves, scales and rotations of the boxes are kept.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from ..core.methods import wang
from ..core.model.sprites import sprite_sheet

BOX_TAG = "pm_cloud_box"
CLOUD_TAG = "pm_cloud_of"
GROUP_NAME = "PM Cloud Sprites"
MATERIAL_NAME = "PM Cloud Sprite"
SHEET_KEY = "participating_media_cloud_sprites"
SHEET_NAME = "PM Cloud Sprites"
SHEET_SIZE = 64
MIN_TRANSPARENT_BOUNCES = 64


# --------------------------------------------------------------------------- boxes


def box_bounds(obj) -> tuple[np.ndarray, np.ndarray]:
    """World AABB (lo, hi) of a box object: its bounding box corners (a mesh) or its cube
    display (an empty: +-empty_display_size), through its world matrix."""
    m = np.array(obj.matrix_world, float)
    if obj.type == "EMPTY":
        s = float(obj.empty_display_size)
        corners = np.array([[x, y, z] for x in (-s, s) for y in (-s, s) for z in (-s, s)])
    else:
        corners = np.array([tuple(c) for c in obj.bound_box], float)
    w = corners @ m[:3, :3].T + m[:3, 3]
    return w.min(axis=0), w.max(axis=0)


def cloud_boxes(bl_scene, selected=None) -> list:
    """The box objects: ``selected`` meshes and empties (not cloud objects), else every
    object of the scene already marked as a cloud box."""
    if selected:
        boxes = [o for o in selected if o.type in ("MESH", "EMPTY") and CLOUD_TAG not in o]
    else:
        boxes = [o for o in bl_scene.objects if o.get(BOX_TAG)]
    return sorted(boxes, key=lambda o: o.name)


# --------------------------------------------------------------------------- sheet, nodes, material


def sheet_image():
    """The packed float Image of the procedural sheet (made once per file)."""
    from .result_images import find_result_image, store_result_image

    img = find_result_image(SHEET_KEY)
    if img is None:
        sheet = sprite_sheet(SHEET_SIZE)
        img = store_result_image(sheet.pixels[::-1], SHEET_KEY, SHEET_NAME, "PACK")
    return img


def _link(tree, a, b):
    tree.links.new(a, b)


def sprite_node_group(lock_distance: float):
    """The Geometry Nodes group instancing camera-facing planes on the points."""
    import bpy

    ng = bpy.data.node_groups.get(GROUP_NAME)
    if ng is None:
        ng = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
        ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
        ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    ng.nodes.clear()
    n = ng.nodes
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    grid = n.new("GeometryNodeMeshGrid")
    grid.inputs["Size X"].default_value = grid.inputs["Size Y"].default_value = 2.0
    grid.inputs["Vertices X"].default_value = grid.inputs["Vertices Y"].default_value = 2
    uv = n.new("GeometryNodeStoreNamedAttribute")
    uv.data_type, uv.domain = "FLOAT2", "CORNER"
    uv.inputs["Name"].default_value = "UVMap"
    _link(ng, grid.outputs["Mesh"], uv.inputs["Geometry"])
    _link(ng, grid.outputs["UV Map"], uv.inputs["Value"])
    mat = n.new("GeometryNodeSetMaterial")
    mat.inputs["Material"].default_value = sprite_material()
    _link(ng, uv.outputs["Geometry"], mat.inputs["Geometry"])
    # facing: toward the camera's position, blended to its image plane near it
    cam = n.new("GeometryNodeInputActiveCamera")
    info = n.new("GeometryNodeObjectInfo")
    info.transform_space = "RELATIVE"
    _link(ng, cam.outputs[0], info.inputs["Object"])
    pos = n.new("GeometryNodeInputPosition")
    to_cam = n.new("ShaderNodeVectorMath")
    to_cam.operation = "SUBTRACT"
    _link(ng, info.outputs["Location"], to_cam.inputs[0])
    _link(ng, pos.outputs[0], to_cam.inputs[1])
    dist = n.new("ShaderNodeVectorMath")
    dist.operation = "LENGTH"
    _link(ng, to_cam.outputs[0], dist.inputs[0])
    point_n = n.new("ShaderNodeVectorMath")
    point_n.operation = "NORMALIZE"
    _link(ng, to_cam.outputs[0], point_n.inputs[0])
    back = n.new("FunctionNodeRotateVector")
    back.inputs["Vector"].default_value = (0.0, 0.0, 1.0)
    _link(ng, info.outputs["Rotation"], back.inputs["Rotation"])
    w = n.new("ShaderNodeMapRange")
    w.interpolation_type = "SMOOTHSTEP"
    lock = float(lock_distance)
    w.inputs["From Min"].default_value = lock if lock > 0 else -1.0
    w.inputs["From Max"].default_value = 2.0 * lock if lock > 0 else 0.0
    _link(ng, dist.outputs["Value"], w.inputs["Value"])
    diff = n.new("ShaderNodeVectorMath")
    diff.operation = "SUBTRACT"
    _link(ng, point_n.outputs[0], diff.inputs[0])
    _link(ng, back.outputs[0], diff.inputs[1])
    scaled = n.new("ShaderNodeVectorMath")
    scaled.operation = "SCALE"
    _link(ng, diff.outputs[0], scaled.inputs[0])
    _link(ng, w.outputs["Result"], scaled.inputs["Scale"])
    facing = n.new("ShaderNodeVectorMath")
    facing.operation = "ADD"
    _link(ng, back.outputs[0], facing.inputs[0])
    _link(ng, scaled.outputs[0], facing.inputs[1])
    align_z = n.new("FunctionNodeAlignRotationToVector")
    align_z.axis, align_z.pivot_axis = "Z", "AUTO"
    _link(ng, facing.outputs[0], align_z.inputs["Vector"])
    align_y = n.new("FunctionNodeAlignRotationToVector")
    align_y.axis, align_y.pivot_axis = "Y", "Z"
    align_y.inputs["Vector"].default_value = (0.0, 0.0, 1.0)
    _link(ng, align_z.outputs[0], align_y.inputs["Rotation"])
    size = n.new("GeometryNodeInputNamedAttribute")
    size.data_type = "FLOAT"
    size.inputs["Name"].default_value = "size"
    inst = n.new("GeometryNodeInstanceOnPoints")
    _link(ng, gin.outputs[0], inst.inputs["Points"])
    _link(ng, mat.outputs[0], inst.inputs["Instance"])
    _link(ng, align_y.outputs[0], inst.inputs["Rotation"])
    _link(ng, size.outputs["Attribute"], inst.inputs["Scale"])
    _link(ng, inst.outputs[0], gout.inputs[0])
    ng["pm_lock_distance"] = lock
    return ng


def sprite_material():
    """The sprite material (made once per file): the sheet's tile by the instancer's
    ``sprite``, Transparent and Emission(``colour``) mixed by ``opacity`` x alpha."""
    import bpy

    mat = bpy.data.materials.get(MATERIAL_NAME)
    if mat is not None and mat.get("pm_cloud_material"):
        return mat
    mat = bpy.data.materials.new(MATERIAL_NAME)
    mat["pm_cloud_material"] = True
    if mat.node_tree is None:  # 5.x makes node trees up front
        mat.use_nodes = True
    if hasattr(mat, "surface_render_method"):
        mat.surface_render_method = "BLENDED"  # EEVEE: sorted alpha blending
    if hasattr(mat, "use_transparency_overlap"):
        mat.use_transparency_overlap = True
    nt = mat.node_tree
    nt.nodes.clear()
    n = nt.nodes

    def attr(name, kind="INSTANCER"):
        a = n.new("ShaderNodeAttribute")
        a.attribute_type, a.attribute_name = kind, name
        return a

    def math(op, a=None, b=None):
        m = n.new("ShaderNodeMath")
        m.operation = op
        for i, v in enumerate((a, b)):
            if isinstance(v, (int, float)):
                m.inputs[i].default_value = float(v)
            elif v is not None:
                nt.links.new(v, m.inputs[i])
        return m

    sprite = attr("sprite")
    col = math("FLOORED_MODULO", sprite.outputs["Fac"], 4.0)
    row = math("FLOOR", math("DIVIDE", sprite.outputs["Fac"], 4.0).outputs[0])
    offset = n.new("ShaderNodeCombineXYZ")
    nt.links.new(col.outputs[0], offset.inputs["X"])
    nt.links.new(row.outputs[0], offset.inputs["Y"])
    uv = n.new("ShaderNodeUVMap")
    uv.uv_map = "UVMap"
    add = n.new("ShaderNodeVectorMath")
    add.operation = "ADD"
    nt.links.new(uv.outputs["UV"], add.inputs[0])
    nt.links.new(offset.outputs[0], add.inputs[1])
    quarter = n.new("ShaderNodeVectorMath")
    quarter.operation = "SCALE"
    quarter.inputs["Scale"].default_value = 0.25
    nt.links.new(add.outputs[0], quarter.inputs[0])
    tex = n.new("ShaderNodeTexImage")
    tex.image = sheet_image()
    tex.interpolation, tex.extension = "Linear", "EXTEND"
    nt.links.new(quarter.outputs[0], tex.inputs["Vector"])
    alpha = math("MULTIPLY", tex.outputs["Alpha"], attr("opacity").outputs["Fac"])
    emit = n.new("ShaderNodeEmission")
    nt.links.new(attr("colour").outputs["Vector"], emit.inputs["Color"])
    emit.inputs["Strength"].default_value = 1.0
    clear = n.new("ShaderNodeBsdfTransparent")
    mix = n.new("ShaderNodeMixShader")
    nt.links.new(alpha.outputs[0], mix.inputs["Fac"])
    nt.links.new(clear.outputs[0], mix.inputs[1])
    nt.links.new(emit.outputs[0], mix.inputs[2])
    out = n.new("ShaderNodeOutputMaterial")
    nt.links.new(mix.outputs[0], out.inputs["Surface"])
    return mat


# --------------------------------------------------------------------------- clouds


def scene_light(bl_scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """(unit vector toward the first sun, its irradiance (3,) W/m^2, the world's constant
    radiance (3,), warnings) of a Blender scene, as the wang method reads them."""
    from .scene_from_blender import light_from_blender

    warnings: list = []
    to_sun, e = wang.WORLD_UP.copy(), np.full(3, np.pi)
    for obj in bl_scene.objects:
        if obj.type == "LIGHT" and obj.data.type == "SUN" and not obj.hide_render:
            light = light_from_blender(obj, warnings)
            if light is not None:
                to_sun, e = -light.direction, light.irradiance
                break
    bg = np.zeros(3)
    world = bl_scene.world
    if world is not None and world.node_tree is not None:
        node = next((x for x in world.node_tree.nodes if x.bl_idname == "ShaderNodeBackground"), None)
        if node is not None and not node.inputs["Color"].is_linked:
            bg = np.array(node.inputs["Color"].default_value[:3]) * float(node.inputs["Strength"].default_value)
    return to_sun, e, bg, warnings


def cloud_points(cloud, params, to_sun, e_sun, background) -> dict:
    """The per-point attributes of one cloud (wang's shading)."""
    s = wang.shade(cloud, to_sun, float(params["dark_shade"]), float(params["base_shade"]))
    colour = s[:, None] * (np.asarray(e_sun) / np.pi) + float(params["ambient"]) * np.asarray(background)
    return {"position": cloud.centres, "size": cloud.sizes, "sprite": cloud.sprites, "shade": s,
            "colour": colour, "opacity": np.full(len(s), float(params["opacity"]))}


def _set_points(mesh, pts: dict) -> None:
    mesh.clear_geometry()
    n = len(pts["position"])
    mesh.vertices.add(n)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(pts["position"], np.float32).ravel())
    for name, kind in (("size", "FLOAT"), ("sprite", "INT"), ("shade", "FLOAT"), ("colour", "FLOAT_VECTOR"),
                       ("opacity", "FLOAT")):
        if name in mesh.attributes:
            mesh.attributes.remove(mesh.attributes[name])
        a = mesh.attributes.new(name, kind, "POINT")
        values = np.asarray(pts[name])
        key = "vector" if kind == "FLOAT_VECTOR" else "value"
        dtype = np.int32 if kind == "INT" else np.float32
        if n:
            a.data.foreach_set(key, np.ascontiguousarray(values, dtype).ravel())
    mesh.update()


def find_cloud(box):
    """The cloud object made for ``box``, or None."""
    import bpy

    return next((o for o in bpy.data.objects if o.get(CLOUD_TAG) == box.name_full), None)


def generate(bl_scene, boxes, params: dict | None = None, camera=None) -> tuple[list, list]:
    """Fill every box with a cloud (made or regenerated in place); returns (cloud objects,
    warnings). params: wang's parameters (defaults for the missing ones)."""
    import bpy
    from mathutils import Matrix

    p = wang.METHOD.params(params or {})
    if not boxes:
        raise InputError("no cloud boxes: select meshes or empties to fill with clouds")
    to_sun, e_sun, bg, warnings = scene_light(bl_scene)
    ng = sprite_node_group(float(p["lock_distance"]))
    clouds = []
    for k, box in enumerate(boxes):
        lo, hi = box_bounds(box)
        if wang.degenerate(lo, hi):
            warnings.append(f"cloud box '{box.name}' has zero volume ({np.round(hi - lo, 9).tolist()} m): no sprites")
        cloud = wang.fill(lo, hi, int(p["sprites"]), int(p["seed"]) + 7919 * k, float(p["sprite_size"]))
        pts = cloud_points(cloud, p, to_sun, e_sun, bg)
        if not box.get(BOX_TAG):
            box[BOX_TAG] = True
            box.display_type = "WIRE" if box.type == "MESH" else box.display_type
            box.hide_render = True  # the box is a placement aid; the cloud renders
        obj = find_cloud(box)
        if obj is None:
            mesh = bpy.data.meshes.new(f"{box.name} Cloud")
            obj = bpy.data.objects.new(f"{box.name} Cloud", mesh)
            obj[CLOUD_TAG] = box.name_full
            bl_scene.collection.objects.link(obj)
        elif obj.name not in bl_scene.objects:
            bl_scene.collection.objects.link(obj)
        _set_points(obj.data, pts)
        obj.matrix_world = Matrix.Identity(4)  # points are in world space
        mod = obj.modifiers.get("PM Cloud Sprites") or obj.modifiers.new("PM Cloud Sprites", "NODES")
        mod.node_group = ng
        if not obj.material_slots:
            obj.data.materials.append(sprite_material())
        obj["pm_cloud_params"] = {k2: p[k2] for k2 in ("sprites", "seed", "sprite_size", "opacity", "dark_shade",
                                                        "base_shade", "ambient", "lock_distance")}
        clouds.append(obj)
    cam = camera or bl_scene.camera
    overlap = sprite_overlap(bl_scene, clouds, cam) if cam is not None else 0
    set_render_settings(bl_scene, overlap)
    return clouds, warnings


def set_render_settings(bl_scene, overlap: int) -> int:
    """Cycles' transparency bounces for ``overlap`` sprite layers (at least 64); returns it."""
    bounces = int(max(MIN_TRANSPARENT_BOUNCES, overlap + 8))
    bl_scene.cycles.transparent_max_bounces = bounces
    bl_scene["pm_cloud_overlap"] = int(overlap)
    return bounces


def clouds_from_objects(objs) -> list:
    """wang.Cloud values of cloud objects (their points and attributes, world space)."""
    out = []
    for obj in objs:
        me = obj.data
        n = len(me.vertices)
        co = np.empty(n * 3, np.float32)
        me.vertices.foreach_get("co", co)
        m = np.array(obj.matrix_world, float)
        pos = co.reshape(-1, 3).astype(float) @ m[:3, :3].T + m[:3, 3]
        size = np.empty(n, np.float32)
        spr = np.empty(n, np.int32)
        me.attributes["size"].data.foreach_get("value", size)
        me.attributes["sprite"].data.foreach_get("value", spr)
        lo = pos.min(axis=0) if n else np.zeros(3)
        hi = pos.max(axis=0) if n else np.zeros(3)
        out.append(wang.Cloud(lo, hi, pos, size.astype(float), spr.astype(np.int64)))
    return out


def cloud_colours(objs) -> list:
    out = []
    for obj in objs:
        n = len(obj.data.vertices)
        c = np.empty(n * 3, np.float32)
        obj.data.attributes["colour"].data.foreach_get("vector", c)
        o = np.empty(n, np.float32)
        obj.data.attributes["opacity"].data.foreach_get("value", o)
        out.append((c.reshape(-1, 3).astype(float), o.astype(float)))
    return out


def sprite_billboards_of(objs, camera, lock_distance: float):
    """The billboards the ``wang`` method draws for these cloud objects from ``camera``."""
    from ..core.numerics import billboards as splatting

    parts = []
    for cloud, (colour, opacity) in zip(clouds_from_objects(objs), cloud_colours(objs)):
        if len(cloud.centres) == 0:
            continue
        right, up = wang.facing_axes(camera, cloud.centres, lock_distance)
        s = cloud.sizes[:, None]
        parts.append(splatting.Billboards(cloud.centres, right * s, up * s, colour, opacity, cloud.sprites))
    return wang.concat(parts)


def sprite_overlap(bl_scene, objs, cam_obj, width: int = 64) -> int:
    """The largest number of sprite quads one camera ray crosses (a 64 px wide count)."""
    from ..core.numerics import billboards as splatting
    from .scene_from_blender import camera_from_blender, render_size

    w, h = render_size(bl_scene)
    cam = camera_from_blender(cam_obj, width, max(1, round(width * h / w)), [])
    bb = sprite_billboards_of(objs, cam, float(objs[0]["pm_cloud_params"]["lock_distance"]) if objs else 0.0)
    if len(bb) == 0:
        return 0
    return int(splatting.overlap_count(cam, bb).max())


def render_clouds(bl_scene, objs, width: int, height: int, params: dict | None = None, device: str = "auto"):
    """The ``wang`` method's image of these cloud objects from the scene's camera: (image
    (H, W, 4) with alpha = coverage, device). No impostors (the objects are all drawn)."""
    from ..core.methods.billboards import backdrop
    from ..core.model.scene import Scene
    from ..core.numerics import billboards as splatting
    from .scene_from_blender import camera_from_blender

    p = wang.METHOD.params(params or {})
    cam = camera_from_blender(bl_scene.camera, width, height, [])
    bb = sprite_billboards_of(objs, cam, float(p["lock_distance"]))
    _, _, bg, _ = scene_light(bl_scene)
    scene = Scene(cam, (), (), background=bg)
    settings = {"soft": "none", "alpha_mode": "opacity"}
    used = "cpu"
    premult = None
    if device in ("auto", "gpu"):
        try:
            from ..gpu_shaders import billboard_pass

            premult, used = billboard_pass.render(cam, bb, wang.SHEET, **settings), "gpu"
        except Exception:
            if device == "gpu":
                raise
    if premult is None:
        premult = splatting.splat(cam, bb, wang.SHEET, **settings)
    _, behind = backdrop(scene)
    return splatting.composite(premult, behind), used


# --------------------------------------------------------------------------- operator and panel

try:
    import bpy
    from bpy.props import BoolProperty

    class PM_OT_generate_clouds(bpy.types.Operator):
        """Fill the selected boxes (meshes or empties) with Wang's billboard clouds, or
        regenerate every cloud box of the scene in place with the Wang settings"""

        bl_idname = "participating_media.generate_clouds"
        bl_label = "Generate Clouds"
        bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

        only_selected: BoolProperty(name="Selected Boxes", default=True,
                                    description="fill the selected meshes and empties (off: regenerate every "
                                                "cloud box of the scene)")

        @classmethod
        def poll(cls, context):
            return getattr(context, "scene", None) is not None

        def execute(self, context):
            from .properties import panel_params

            sel = list(context.selected_objects) if self.only_selected else None
            boxes = cloud_boxes(context.scene, sel)
            if not boxes and sel:
                boxes = cloud_boxes(context.scene, None)
            try:
                clouds, warnings = generate(context.scene, boxes, panel_params(context.scene, "wang"))
            except InputError as exc:
                self.report({"ERROR"}, str(exc))
                return {"CANCELLED"}
            for w in warnings:
                self.report({"WARNING"}, w)
            n = sum(len(o.data.vertices) for o in clouds)
            self.report({"INFO"}, f"{len(clouds)} cloud(s), {n} sprites; Cycles transparent bounces "
                                  f"{context.scene.cycles.transparent_max_bounces}")
            return {"FINISHED"}

    CLASSES = [PM_OT_generate_clouds]
except ImportError:  # core tests without bpy
    CLASSES = []


def draw_panel_section(layout, context) -> None:
    """The clouds part of the project's panel: the button (it fills boxes with the wang
    method's settings, shown in the method box when wang is the chosen method)."""
    box = layout.box()
    box.label(text="Billboard Clouds (Wang)", icon="OUTLINER_OB_POINTCLOUD")
    if context.scene.participating_media.method != "wang":
        box.label(text="settings: choose the wang method above")
    box.operator("participating_media.generate_clouds", icon="OUTLINER_OB_POINTCLOUD")
    overlap = context.scene.get("pm_cloud_overlap")
    if overlap is not None:
        box.label(text=f"sprite overlap {overlap}: Cycles transparent bounces "
                       f"{context.scene.cycles.transparent_max_bounces}")
