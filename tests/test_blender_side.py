"""The Blender side: scene conversion, Import OpenVDB and Render operators, and that a
failed operation changes nothing in the user's scene."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from helpers import add_object as add
from participating_media.core.errors import SceneError
from participating_media.operators import blender_units
from participating_media.operators.scene_from_blender import scene_from_blender
from participating_media.operators.vdb_io import write_vdb


def make_scene(tmp_path, ctx):
    sc = ctx.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 80, 40, 50
    cam = add("Cam", bpy.data.cameras.new("Cam"))
    cam.data.lens, cam.data.sensor_width, cam.data.sensor_fit = 35.0, 36.0, "AUTO"
    cam.location, cam.rotation_euler = (0.0, -6.0, 0.5), (math.radians(90), 0.0, 0.0)
    sc.camera = cam
    sun = add("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy, sun.data.angle, sun.data.color = 3.0, 0.0, (1.0, 0.5, 0.25)
    sun.rotation_euler = (math.radians(30), 0.0, 0.0)
    point = add("Point", bpy.data.lights.new("Point", "POINT"))
    point.data.energy, point.data.shadow_soft_size = 100.0, 0.0
    point.location = (1.0, 2.0, 3.0)
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, 10),) * 3, indexing="ij")
    data = np.clip(1 - (x**2 + y**2 + z**2), 0, None).astype(np.float32)
    m = np.diag([0.2, 0.2, 0.2, 1.0])
    m[:3, 3] = -0.9
    path = write_vdb(tmp_path / "ball.vdb", data, m)
    assert bpy.ops.participating_media.import_vdb(filepath=str(path), density_scale=4.0) == {"FINISHED"}
    vol = bpy.data.objects["ball"]
    pv = next(n for n in vol.active_material.node_tree.nodes if n.type == "PRINCIPLED_VOLUME")
    pv.inputs["Color"].default_value = (0.9, 0.9, 0.9, 1.0)
    pv.inputs["Anisotropy"].default_value = 0.3
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 2.0, 0.0))
    world = bpy.data.worlds.new("W")
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.1, 0.2, 0.3, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 2.0
    sc.world = world
    return data


def test_blender_scene_to_model(blank, tmp_path):
    make_scene(tmp_path, blank)
    scene, warnings = scene_from_blender(blank.scene, blank.evaluated_depsgraph_get())
    cam = scene.camera
    assert (cam.width, cam.height) == (40, 20)
    assert np.isclose(cam.fov_x, 2 * math.atan(18 / 35))
    assert np.allclose(cam.position, (0, -6, 0.5), atol=1e-6)
    # the camera looks along +Y (rotated 90 deg about X)
    assert np.allclose(-cam.to_world[:3, 2], (0, 1, 0), atol=1e-6)
    sun = next(light for light in scene.lights if light.kind == "sun")
    assert np.allclose(sun.irradiance, [3.0, 1.5, 0.75])
    assert np.allclose(sun.direction, (0, math.sin(math.radians(30)), -math.cos(math.radians(30))), atol=1e-6)
    point = next(light for light in scene.lights if light.kind == "point")
    assert np.allclose(point.intensity, blender_units.point_power_to_intensity(100.0))
    med = scene.media[0]
    assert np.allclose(med.sigma_s, 0.9 * 4.0) and np.allclose(med.sigma_a, 0.1 * 4.0)
    assert np.isclose(med.g, 0.3)
    assert np.isclose(med.density.max_density, 1.0 - 3 * (1 / 9) ** 2, atol=0.02)
    assert len(scene.meshes) == 1 and len(scene.meshes[0].faces) == 12
    assert np.allclose(scene.background, [0.2, 0.4, 0.6])
    # the one warning: the grey world is not scattered into the medium unless asked
    assert len(warnings) == 1 and "not scattered into it" in warnings[0]
    assert not [light for light in scene.lights if light.kind == "world_sample"]


def test_vertical_sensor_fit(blank, tmp_path):
    make_scene(tmp_path, blank)
    cam = blank.scene.camera.data
    cam.sensor_fit, cam.sensor_height = "VERTICAL", 24.0
    scene, _ = scene_from_blender(blank.scene, blank.evaluated_depsgraph_get())
    fov_y = 2 * math.atan(12 / 35)
    assert np.isclose(np.tan(scene.camera.fov_x / 2), np.tan(fov_y / 2) * 2.0)


def test_geometry_nodes_volume_is_read(blank):
    vol = add("gn", bpy.data.volumes.new("gn"))
    tree = bpy.data.node_groups.new("cube", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    cube = tree.nodes.new("GeometryNodeVolumeCube")
    tree.links.new(cube.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
    vol.modifiers.new("GN", "NODES").node_group = tree
    from participating_media.operators.vdb_io import read_volume_object

    loaded = read_volume_object(vol, blank.evaluated_depsgraph_get())
    assert np.isclose(loaded.grid.max_density, 1.0)
    lo, hi = loaded.grid.bounds()
    assert np.all(lo < -0.99) and np.all(hi > 0.99)


def test_render_operator_writes_image_and_exr(blank, tmp_path):
    make_scene(tmp_path, blank)
    user_image = bpy.data.images.new("PM absorption", 4, 4)
    exr = tmp_path / "out.exr"
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=24, height=12,
                                              filepath=str(exr)) == {"FINISHED"}
    assert user_image.size[:] == (4, 4)  # the user's image of that name is untouched
    made = [im for im in bpy.data.images if im.get("participating_media_generated")]
    assert len(made) == 1 and made[0].size[:] == (24, 12)
    px = np.array(made[0].pixels[:]).reshape(12, 24, 4)
    assert px[..., 3].max() > 0.3
    from participating_media.operators.image_io import read_exr

    back = read_exr(exr)
    assert np.allclose(back, px[::-1], atol=1e-6)  # Blender rows are bottom-up
    assert "absorption on cpu" in blank.scene.participating_media.last_report


def test_failed_operations_change_nothing(blank, tmp_path):
    make_scene(tmp_path, blank)
    before = sorted(o.name for o in bpy.data.objects), len(bpy.data.images), len(bpy.data.materials)
    bad = tmp_path / "bad.vdb"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(RuntimeError, match="not a readable OpenVDB file"):
        bpy.ops.participating_media.import_vdb(filepath=str(bad))
    blank.scene.camera = None
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8)
    after = sorted(o.name for o in bpy.data.objects), len(bpy.data.images), len(bpy.data.materials)
    assert before == after
    with pytest.raises(SceneError, match="no camera"):
        scene_from_blender(blank.scene, blank.evaluated_depsgraph_get())


def test_scene_without_volume_is_refused(blank):
    sc = blank.scene
    cam = add("Cam", bpy.data.cameras.new("Cam"))
    sc.camera = cam
    with pytest.raises(RuntimeError, match="no volume"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8)


def test_imported_volume_renders_in_cycles(blank, tmp_path):
    """The material wiring of Import OpenVDB (Attribute x scale into Density) is one Cycles
    renders: the node's own Density Attribute field rendered black in 5.2."""
    make_scene(tmp_path, blank)
    sc = blank.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device, sc.cycles.samples = "CPU", 4
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 24, 24, 100
    bpy.data.objects["Cube"].hide_render = True
    sc.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.filepath = str(tmp_path / "cycles.exr")
    bpy.ops.render.render(write_still=True)
    from participating_media.operators.image_io import read_exr

    img = read_exr(tmp_path / "cycles.exr")
    assert img[..., :3].max() > 0.05, "the imported volume rendered black in Cycles"
    centre, corner = img[10:14, 10:14, :3].mean(), img[:3, :3, :3].mean()
    assert centre > 5 * corner


def test_render_operator_reports_the_error_against_the_reference(blank, tmp_path, monkeypatch):
    monkeypatch.setenv("PM_CACHE", str(tmp_path / "cache"))
    make_scene(tmp_path, blank)
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=16, height=8,
                                              params="steps=4", compare=True) == {"FINISHED"}
    report = blank.scene.participating_media.last_report
    assert "rel. RMSE" in report and "vs absorption_reference" in report
    # 4 steps through a smooth ball: a measurable, small error
    value = float(report.split("% rel. RMSE")[0].rsplit(" ", 1)[-1])
    assert 0.0 < value < 20.0
