"""The operators as a user meets them (issue 11): one prefix, File > Import, poll
functions, Generate Sky that leaves nothing behind, handlers that survive File > Open."""

import glob
import math
import os
import tempfile

import pytest

bpy = pytest.importorskip("bpy")

from participating_media import operators


def test_every_operator_has_the_participating_media_prefix(blank):
    ops = [c for c in operators._classes() if issubclass(c, bpy.types.Operator)]
    assert len(ops) >= 5
    for cls in ops:
        assert cls.bl_idname.startswith("participating_media."), cls.bl_idname
    assert "generate_sky" in dir(bpy.ops.participating_media)


def test_file_import_menu_has_the_openvdb_entry(blank):
    from participating_media.operators.import_volume import menu_import

    assert menu_import in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()

    class Layout:
        def operator(self, idname, text=""):
            self.got = (idname, text)

    menu = type("M", (), {"layout": Layout()})()
    menu_import(menu, bpy.context)
    assert menu.layout.got == ("participating_media.import_vdb", "OpenVDB (Participating Media)")


def test_render_polls_for_a_camera(blank):
    assert not bpy.ops.participating_media.render.poll()
    assert not bpy.ops.participating_media.render_long.poll()
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    blank.scene.collection.objects.link(cam)
    blank.scene.camera = cam
    assert bpy.ops.participating_media.render.poll()


def _temp_sky_folders():
    return set(glob.glob(os.path.join(tempfile.gettempdir(), "pm_sky_*")))


def test_repeated_generate_sky_leaves_no_folders_worlds_or_images(blank):
    user_world = bpy.data.worlds.new("user world")
    blank.scene.world = user_world
    folders, worlds = _temp_sky_folders(), set(bpy.data.worlds)
    for elevation in (10, 20, 30):
        assert bpy.ops.participating_media.generate_sky(model="preetham", width=32, device="cpu",
                                                        sun_elevation=math.radians(elevation)) == {"FINISHED"}
    assert _temp_sky_folders() == folders
    new = set(bpy.data.worlds) - worlds
    assert len(new) == 1 and blank.scene.world in new  # one sky World, rewired each time
    assert user_world.use_fake_user  # the user's World is kept, once
    skies = [im for im in bpy.data.images if im.get("participating_media_generated")]
    assert len(skies) == 1 and skies[0].users == 1 and skies[0].packed_file is not None
    assert '"sun_elevation": 0.5235' in blank.scene.world["pm_sky"]


def test_viewport_preview_handlers_survive_file_open(blank, tmp_path):
    from participating_media.operators import viewport_preview as vp

    blend = tmp_path / "a.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    vp.enable()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend))
        assert vp._on_depsgraph_update in bpy.app.handlers.depsgraph_update_post
        assert vp._on_load_post in bpy.app.handlers.load_post
        assert vp._state["scene"] is None and vp._state["dirty"]
    finally:
        vp.disable()
    assert vp._on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post
