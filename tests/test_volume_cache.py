"""Repaired VDB copies cannot collide (issue 11): two different files both called fx.vdb,
both needing repair, each keep their own grid after save and reopen, and a saved .blend
never depends on the cache folder."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import participating_media as pm
from participating_media.operators.import_volume import cache_volume_dir
from participating_media.operators.vdb_io import read_volume_object, write_vdb


@pytest.fixture
def blank(tmp_path, monkeypatch):
    monkeypatch.setenv("PM_CACHE", str(tmp_path / "cache"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    pm.register()
    yield bpy.context
    pm.unregister()


def fx_file(folder, shape, value, seed):
    """A grid that needs repair: NaN and negative voxels around a blob."""
    rng = np.random.default_rng(seed)
    data = np.full(shape, value, np.float32) * rng.uniform(0.5, 1.0, shape).astype(np.float32)
    data[0, 0, 0] = np.nan
    data[-1, -1, -1] = -1.0
    folder.mkdir(parents=True)
    m = np.diag([0.1, 0.1, 0.1, 1.0])
    m[:3, 3] = -0.05 * np.array(shape[::-1])
    return write_vdb(folder / "fx.vdb", data, m), data


def camera(ctx):
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    ctx.scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0.0, -6.0, 0.0), (math.radians(90), 0.0, 0.0)
    ctx.scene.camera = cam


def render_alone(ctx, obj):
    for o in ctx.view_layer.objects.selected:
        o.select_set(False)
    obj.select_set(True)
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=16, height=16,
                                              only_selected=True) == {"FINISHED"}
    img = next(im for im in bpy.data.images if im.get("participating_media_result"))
    return np.array(img.pixels[:], np.float32)


@pytest.mark.parametrize("saved_first", [False, True])
def test_two_same_named_vdbs_needing_repair_keep_their_own_grid(blank, tmp_path, saved_first):
    a_path, a = fx_file(tmp_path / "shotA", (6, 8, 10), 2.0, 1)
    b_path, b = fx_file(tmp_path / "shotB", (9, 5, 7), 7.0, 2)
    blend = tmp_path / "project" / "fx.blend"
    blend.parent.mkdir()
    camera(blank)
    if saved_first:
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    for p in (a_path, b_path):
        assert bpy.ops.participating_media.import_vdb(filepath=str(p)) == {"FINISHED"}
    obj_a, obj_b = bpy.data.objects["fx"], bpy.data.objects["fx.001"]
    assert obj_a.data.filepath != obj_b.data.filepath
    if saved_first:  # written beside the .blend, relative
        assert obj_a.data.filepath.startswith("//fx_pm_volumes/")
    else:  # the cache until saved
        assert obj_a.data.filepath.startswith(str(cache_volume_dir()))
    img_a, img_b = render_alone(blank, obj_a), render_alone(blank, obj_b)
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    for obj in (obj_a, obj_b):  # the saved file does not depend on the cache
        assert obj.data.filepath.startswith("//fx_pm_volumes/")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    pm.unregister()
    pm.register()
    import shutil

    shutil.rmtree(cache_volume_dir(), ignore_errors=True)  # nothing may depend on it now
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    obj_a, obj_b = bpy.data.objects["fx"], bpy.data.objects["fx.001"]
    dg = blank.evaluated_depsgraph_get()
    for obj, src in ((obj_a, a), (obj_b, b)):
        grid = read_volume_object(obj, dg).grid.data[1:-1, 1:-1, 1:-1]
        expect = np.nan_to_num(src, nan=0.0).clip(0.0)
        assert grid.shape == expect.shape and np.array_equal(grid, expect)
    assert np.array_equal(render_alone(blank, obj_a), img_a)
    assert np.array_equal(render_alone(blank, obj_b), img_b)
    assert not np.array_equal(img_a, img_b)
