"""Wang's clouds written into Blender (operators/clouds.py, cli.py clouds): the generated
objects, their attributes, modifier and material, regeneration in place, save and reload,
the camera they face, and (slow) Cycles and EEVEE renders against the ``wang`` method."""

import json
import math

import numpy as np
import pytest
from helpers import rel_rmse


def add_box(name, location, scale, empty=False):
    import bpy

    if empty:
        obj = bpy.data.objects.new(name, None)
        obj.empty_display_type = "CUBE"
        obj.empty_display_size = 0.5
    else:
        me = bpy.data.meshes.new(name)
        c = [(x, y, z) for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)]
        me.from_pydata(c, [], [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)])
        obj = bpy.data.objects.new(name, me)
    obj.location, obj.scale = location, scale
    bpy.context.scene.collection.objects.link(obj)
    return obj


def two_boxes(blank):
    import bpy

    a = add_box("BoxA", (0, 0, 4), (4, 3, 2))
    b = add_box("BoxB", (8, 2, 5), (3, 3, 1.5), empty=True)
    cam_data = bpy.data.cameras.new("Cam")
    cam = bpy.data.objects.new("Cam", cam_data)
    cam.location = (4, -20, 4)
    cam.rotation_euler = (math.radians(90), 0, 0)
    blank.scene.collection.objects.link(cam)
    blank.scene.camera = cam
    blank.view_layer.update()
    return a, b, cam


def instances(depsgraph, obj_name):
    return [(np.array(i.matrix_world), i.parent.name) for i in depsgraph.object_instances
            if i.is_instance and i.parent and i.parent.name == obj_name]


def test_generate_clouds_makes_one_object_per_box_with_attributes_modifier_and_material(blank):
    import bpy
    from participating_media.operators import clouds

    a, b, _ = two_boxes(blank)
    a.select_set(True)
    b.select_set(True)
    blank.view_layer.objects.active = a
    assert bpy.ops.participating_media.generate_clouds() == {"FINISHED"}
    objs = [clouds.find_cloud(a), clouds.find_cloud(b)]
    assert all(o is not None for o in objs)
    n = blank.scene.participating_media.params_wang.sprites
    dg = blank.evaluated_depsgraph_get()
    for o in objs:
        me = o.data
        assert len(me.vertices) == n and len(me.polygons) == 0
        kinds = {k: me.attributes[k].data_type for k in ("size", "sprite", "shade", "colour", "opacity")}
        assert kinds == {"size": "FLOAT", "sprite": "INT", "shade": "FLOAT", "colour": "FLOAT_VECTOR",
                         "opacity": "FLOAT"}
        mod = o.modifiers["PM Cloud Sprites"]
        assert mod.type == "NODES" and mod.node_group.name == clouds.GROUP_NAME
        assert o.material_slots[0].material.name == clouds.MATERIAL_NAME
        assert len(instances(dg, o.name)) == n
    # the sprites fill each box as it is placed
    lo, hi = clouds.box_bounds(a)
    pts = np.array([v.co[:] for v in objs[0].data.vertices])
    assert np.all(pts >= lo - 1e-5) and np.all(pts <= hi + 1e-5)
    assert lo == pytest.approx([-2, -1.5, 3]) and hi == pytest.approx([2, 1.5, 5])
    img = bpy.data.images[clouds.SHEET_NAME]
    assert img.packed_file is not None and tuple(img.size) == (256, 256) and img.is_float
    assert blank.scene.cycles.transparent_max_bounces >= max(64, blank.scene["pm_cloud_overlap"])
    assert a.hide_render and b.hide_render  # the boxes are placement aids


def test_regenerating_keeps_the_objects_and_follows_the_users_box_edits(blank):
    from participating_media.operators import clouds

    a, b, _ = two_boxes(blank)
    first, _ = clouds.generate(blank.scene, [a, b], {"sprites": 30, "seed": 1})
    before = np.array([v.co[:] for v in first[0].data.vertices])
    # the user moves and scales box A, then regenerates with other settings
    a.location = (-5, 0, 6)
    a.scale = (2, 2, 2)
    blank.view_layer.update()
    again, _ = clouds.generate(blank.scene, clouds.cloud_boxes(blank.scene), {"sprites": 50, "seed": 2})
    assert [o.name for o in again] == [o.name for o in first] and again[0] == first[0]
    assert len(again[0].data.vertices) == 50 and len(again[0].modifiers) == 1
    after = np.array([v.co[:] for v in again[0].data.vertices])
    assert not np.allclose(after.mean(axis=0), before.mean(axis=0))
    lo, hi = clouds.box_bounds(a)
    assert np.all(after >= lo - 1e-5) and np.all(after <= hi + 1e-5)
    assert tuple(a.location) == pytest.approx((-5, 0, 6)) and tuple(a.scale) == pytest.approx((2, 2, 2))
    import bpy

    assert len([o for o in bpy.data.objects if clouds.CLOUD_TAG in o]) == 2


def test_sprites_face_the_active_camera_through_an_animation(blank):
    from participating_media.operators import clouds

    a, _, cam = two_boxes(blank)
    clouds.generate(blank.scene, [a], {"sprites": 20})
    cam.location = (0, -20, 4)
    cam.keyframe_insert("location", frame=1)
    cam.location = (20, 0, 4)
    cam.rotation_euler = (math.radians(90), 0, math.radians(90))
    cam.keyframe_insert("location", frame=10)
    cam.keyframe_insert("rotation_euler", frame=10)
    obj = clouds.find_cloud(a)
    for frame in (1, 10):
        blank.scene.frame_set(frame)
        dg = blank.evaluated_depsgraph_get()
        eye = np.array(cam.matrix_world)[:3, 3]
        for m, _ in instances(dg, obj.name):
            z = m[:3, 2] / np.linalg.norm(m[:3, 2])
            to_cam = (eye - m[:3, 3]) / np.linalg.norm(eye - m[:3, 3])
            assert z @ to_cam > 0.999, frame
            assert abs(m[:3, 0] @ (0, 0, 1)) < 1e-4  # no roll: the right axis stays level


def test_a_zero_volume_box_gets_no_sprites_and_a_warning(blank):
    from participating_media.operators import clouds

    flat = add_box("Flat", (0, 0, 3), (2, 2, 0))
    blank.view_layer.update()
    objs, warnings = clouds.generate(blank.scene, [flat], {})
    assert len(objs[0].data.vertices) == 0 and any("zero volume" in w for w in warnings)


def test_cli_clouds_writes_the_blend_and_a_preview(tmp_path, capsys):
    from helpers import run_cli
    from participating_media.commands import main

    out, png = tmp_path / "c.blend", tmp_path / "c.png"
    proc = run_cli("clouds", "--boxes", "3", "--seed", "5", "--sprites", "40", "--width", "64", "--height", "36",
                   "--out", out, "--preview", png, "--json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout[:2000]  # the JSON line only; Blender's messages on stderr
    line = json.loads(lines[0])
    assert out.is_file() and png.is_file() and line["sprites"] == 120
    assert line["transparent_bounces"] >= max(64, line["sprite_overlap"])
    assert main(["clouds", "--boxes", "0", "--out", str(out)]) == 2
    assert "error: --boxes takes 1 to 64 boxes, got 0" in capsys.readouterr().err


def saved_clouds(tmp_path, boxes=3, seed=5, sprites=40):
    from participating_media.commands import main

    out = tmp_path / "clouds.blend"
    assert main(["clouds", "--boxes", str(boxes), "--seed", str(seed), "--sprites", str(sprites),
                 "--width", "128", "--height", "72", "--out", str(out)]) == 0
    return out


def snapshot():
    """Every cloud object's points and attributes, the sheet's pixels, the node group."""
    import bpy
    from participating_media.operators import clouds

    snap = {}
    for o in sorted((o for o in bpy.data.objects if clouds.CLOUD_TAG in o), key=lambda o: o.name):
        me = o.data
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        attrs = {}
        for a in ("size", "sprite", "shade", "colour", "opacity"):
            at = me.attributes[a]
            key = "vector" if at.data_type == "FLOAT_VECTOR" else "value"
            buf = np.empty(len(at.data) * (3 if key == "vector" else 1), np.int32 if a == "sprite" else np.float32)
            at.data.foreach_get(key, buf)
            attrs[a] = buf
        snap[o.name] = (co, attrs, o.modifiers[0].node_group.name, o.material_slots[0].material.name)
    img = bpy.data.images[clouds.SHEET_NAME]
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    return snap, px, len(bpy.data.node_groups[clouds.GROUP_NAME].nodes)


def test_saved_clouds_are_identical_after_reopening_sprite_sheet_included(tmp_path, blank):
    import bpy
    from participating_media.core.model.sprites import sprite_sheet
    from participating_media.operators import clouds

    out = saved_clouds(tmp_path)
    bpy.ops.wm.open_mainfile(filepath=str(out))
    snap, px, nodes = snapshot()
    assert len(snap) == 3 and nodes > 10
    sheet = sprite_sheet(clouds.SHEET_SIZE).pixels.ravel()  # row 0 at the bottom, as Blender's
    assert np.array_equal(px, sheet)
    assert bpy.data.images[clouds.SHEET_NAME].packed_file is not None
    again = tmp_path / "again.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(again))
    bpy.ops.wm.open_mainfile(filepath=str(again))
    snap2, px2, nodes2 = snapshot()
    assert np.array_equal(px2, px) and nodes2 == nodes and snap2.keys() == snap.keys()
    for k in snap:
        assert np.array_equal(snap[k][0], snap2[k][0]) and snap[k][2:] == snap2[k][2:]
        for a in snap[k][1]:
            assert np.array_equal(snap[k][1][a], snap2[k][1][a]), a


def render_engine(scene, engine, path, spp=16):
    import bpy
    from participating_media.operators.image_io import read_exr

    scene.render.engine = engine
    scene.cycles.samples = spp
    if hasattr(scene, "eevee"):
        scene.eevee.taa_render_samples = spp
    scene.render.filepath = str(path)
    scene.render.image_settings.file_format = "OPEN_EXR"
    bpy.ops.render.render(write_still=True, scene=scene.name)
    return read_exr(path)


@pytest.mark.slow
def test_cycles_coverage_agrees_with_the_wang_method(tmp_path, blank):
    """Cycles (pixel centres, film transparent) against the wang method's alpha of the same
    clouds from the same camera: within 5% relative RMSE (the noise of 128 spp is part of it)."""
    import bpy
    from participating_media.operators import clouds

    bpy.ops.wm.open_mainfile(filepath=str(saved_clouds(tmp_path)))
    sc = bpy.data.scenes["Clouds"]
    objs = [o for o in sc.objects if clouds.CLOUD_TAG in o]
    want, _ = clouds.render_clouds(sc, objs, 128, 72)
    got = render_engine(sc, "CYCLES", tmp_path / "cycles.exr", spp=128)
    assert got[..., 3].max() > 0.5  # not empty
    m = (want[..., 3] > 0.01) | (got[..., 3] > 0.01)
    err = rel_rmse(got[..., 3], want[..., 3], m)
    print(f"Cycles vs wang coverage: {100 * err:.2f}% relative RMSE over {int(m.sum())} pixels")
    assert err < 0.05


@pytest.mark.slow
def test_eevee_renders_the_clouds(tmp_path, blank):
    import bpy
    from participating_media.gpu_shaders import runtime
    from participating_media.operators import clouds

    if not runtime.ensure_context().available:
        pytest.skip("no GPU context for EEVEE")
    bpy.ops.wm.open_mainfile(filepath=str(saved_clouds(tmp_path)))
    sc = bpy.data.scenes["Clouds"]
    objs = [o for o in sc.objects if clouds.CLOUD_TAG in o]
    want, _ = clouds.render_clouds(sc, objs, 128, 72)
    got = render_engine(sc, "BLENDER_EEVEE", tmp_path / "eevee.exr", spp=16)
    assert np.isfinite(got).all() and got[..., 3].max() > 0.5
    m = (want[..., 3] > 0.01) | (got[..., 3] > 0.01)
    print(f"EEVEE vs wang coverage: {100 * rel_rmse(got[..., 3], want[..., 3], m):.2f}% relative RMSE")


def test_the_panel_offers_generate_clouds(blank):
    from types import SimpleNamespace

    from participating_media.operators.panel import PM_PT_main

    buttons = {}

    class Layout:
        def operator(self, idname, **kw):
            buttons[idname] = SimpleNamespace()
            return buttons[idname]

        def __getattr__(self, name):
            return lambda *a, **kw: Layout()

    PM_PT_main.draw(SimpleNamespace(layout=Layout()), blank)
    assert "participating_media.generate_clouds" in buttons
