"""Results that behave like Blender's own renders (issue 11): result Images that survive
save and reopen bit for bit, the film (opaque or transparent) in the Image and the EXR,
output paths, and the memory guard, all through the operators in a bpy session."""

import math
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from participating_media.operators.image_io import exr_channel_names, read_exr, write_exr
from participating_media.operators.result_images import RESULT_KEY, image_pixels
from participating_media.operators.vdb_io import write_vdb


def add(name, data):
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def coloured_scene(tmp_path, ctx, with_mesh=True):
    """A camera, a sun, a coloured (chromatic) ball of smoke, an opaque cube partly behind
    it and a constant coloured world."""
    sc = ctx.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 32, 24, 100
    cam = add("Cam", bpy.data.cameras.new("Cam"))
    cam.location, cam.rotation_euler = (0.0, -5.0, 0.0), (math.radians(90), 0.0, 0.0)
    sc.camera = cam
    sun = add("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy, sun.data.angle = 3.0, 0.0
    sun.rotation_euler = (math.radians(30), 0.0, 0.0)
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, 12),) * 3, indexing="ij")
    data = np.clip(1 - (x**2 + y**2 + z**2), 0, None).astype(np.float32)
    m = np.diag([0.18, 0.18, 0.18, 1.0])
    m[:3, 3] = -1.0
    path = write_vdb(tmp_path / "ball.vdb", data, m)
    assert bpy.ops.participating_media.import_vdb(filepath=str(path), density_scale=3.0) == {"FINISHED"}
    pv = next(n for n in bpy.data.objects["ball"].active_material.node_tree.nodes if n.type == "PRINCIPLED_VOLUME")
    pv.inputs["Color"].default_value = (0.9, 0.6, 0.3, 1.0)
    pv.inputs["Absorption Color"].default_value = (0.2, 0.5, 0.9, 1.0)
    if with_mesh:
        bpy.ops.mesh.primitive_cube_add(size=0.8, location=(0.9, 1.5, 0.3))
    world = bpy.data.worlds.new("W")
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.3, 0.5, 0.8, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.5
    sc.world = world
    for o in ctx.view_layer.objects.selected:
        o.select_set(False)


def result_images():
    return [im for im in bpy.data.images if im.get(RESULT_KEY)]


def test_two_sizes_then_save_and_reopen_is_bit_exact(blank, tmp_path):
    coloured_scene(tmp_path, blank)
    user = bpy.data.images.new("PM raymarch", 4, 4)
    for w, h in ((32, 32), (40, 24)):  # the second size used to raise TypeError in foreach_set
        assert bpy.ops.participating_media.render(method="raymarch", device="cpu", params="steps=16 light_steps=4",
                                                  width=w, height=h) == {"FINISHED"}
    made = result_images()
    assert len(made) == 1 and made[0].size[:] == (40, 24)
    assert user.size[:] == (4, 4) and not user.get(RESULT_KEY)  # the user's image is untouched
    assert made[0].name != "PM raymarch" and ".pm" not in made[0].name
    before = image_pixels(made[0]).copy()
    assert before[..., :3].max() > 0.05
    # the scene's own size (a third size) reuses the same Image too
    assert bpy.ops.participating_media.render(method="raymarch", device="cpu", params="steps=16 light_steps=4") == {"FINISHED"}
    assert len(result_images()) == 1 and result_images()[0].size[:] == (32, 24)
    assert bpy.ops.participating_media.render(method="raymarch", device="cpu", params="steps=16 light_steps=4",
                                              width=40, height=24) == {"FINISHED"}
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    made = result_images()
    assert len(made) == 1
    after = image_pixels(made[0])
    assert after.dtype == np.float32 and after.shape == before.shape
    assert np.array_equal(after, before)  # bit for bit in float32


def test_one_image_per_method_and_view_layer(blank, tmp_path):
    coloured_scene(tmp_path, blank, with_mesh=False)
    second = blank.scene.view_layers.new("Layer B")
    kw = {"device": "cpu", "width": 12, "height": 8}
    assert bpy.ops.participating_media.render(method="absorption", **kw) == {"FINISHED"}
    with bpy.context.temp_override(view_layer=second):
        assert bpy.ops.participating_media.render(method="absorption", **kw) == {"FINISHED"}
        assert bpy.ops.participating_media.render(method="absorption", **kw) == {"FINISHED"}
    assert bpy.ops.participating_media.render(method="raymarch", params="steps=8 light_steps=2", **kw) == {"FINISHED"}
    names = sorted(im.name for im in result_images())
    first = blank.scene.view_layers[0].name
    assert names == sorted([f"PM absorption [{first}]", "PM absorption [Layer B]", f"PM raymarch [{first}]"])


def test_file_storage_beside_the_blend_survives_reopen(blank, tmp_path):
    coloured_scene(tmp_path, blank, with_mesh=False)
    blend = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=20, height=10,
                                              image_storage="FILE") == {"FINISHED"}
    img = result_images()[0]
    assert img.packed_file is None and img.filepath.startswith("//saved_pm/")
    before = image_pixels(img).copy()
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    assert np.array_equal(image_pixels(result_images()[0]), before)


def test_file_storage_in_an_unsaved_file_is_refused(blank, tmp_path):
    coloured_scene(tmp_path, blank, with_mesh=False)
    with pytest.raises(RuntimeError, match="needs a saved .blend"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8,
                                           image_storage="FILE")
    assert result_images() == []


@pytest.mark.parametrize("method,device", [("raymarch", "cpu"), ("raymarch", "gpu"), ("single_reference", "cpu"),
                                           ("absorption", "cpu")])
def test_transparent_film_composites_over_the_background_to_the_opaque_film(blank, tmp_path, method, device, request):
    if device == "gpu":
        request.getfixturevalue("gpu")
    coloured_scene(tmp_path, blank)
    sc = blank.scene
    kw = {"method": method, "device": device, "width": 24, "height": 18}
    if method == "raymarch":
        kw.update(params="steps=24 light_steps=6")
    sc.render.film_transparent = False
    opaque_exr, clear_exr = tmp_path / "opaque.exr", tmp_path / "clear.exr"
    assert bpy.ops.participating_media.render(filepath=str(opaque_exr), **kw) == {"FINISHED"}
    assert device in sc.participating_media.last_report
    opaque = read_exr(opaque_exr)
    sc.render.film_transparent = True
    assert bpy.ops.participating_media.render(filepath=str(clear_exr), **kw) == {"FINISHED"}
    names = exr_channel_names(clear_exr)
    assert set(names) == {"R", "G", "B", "A", "Transmittance.R", "Transmittance.G", "Transmittance.B"}
    clear = read_exr(clear_exr)
    ch = {n: clear[..., i] for i, n in enumerate(names)}
    rgb = np.stack([ch["R"], ch["G"], ch["B"]], -1)
    T = np.stack([ch["Transmittance.R"], ch["Transmittance.G"], ch["Transmittance.B"]], -1)
    bg = np.array([0.3, 0.5, 0.8]) * 1.5
    assert np.all(opaque[..., 3] == 1.0)
    # the opaque film holds the background, the transparent one does not
    assert opaque[0, 0, :3] == pytest.approx(bg, rel=1e-6) and np.allclose(rgb[0, 0], 0.0, atol=1e-6)
    assert np.allclose(ch["A"], 1.0 - T.mean(-1), atol=1e-6)
    # a chromatic medium: the per-channel transmittance differs across channels
    assert np.ptp(T, axis=-1).max() > 0.05
    # the cube blocks the background: transmittance 0 and alpha 1 there
    assert (T.max(-1) == 0).sum() > 4 and np.all(ch["A"][T.max(-1) == 0] == 1.0)
    over = rgb + T * bg
    assert np.abs(over - opaque[..., :3]).max() < 1e-5
    # the Image holds the premultiplied transparent film, as the EXR does
    img = result_images()[0]
    assert np.array_equal(image_pixels(img), np.concatenate([rgb, ch["A"][..., None]], -1))


def test_long_render_worker_matches_the_synchronous_render_and_reports_progress(blank, tmp_path):
    """What the modal Render Volume runs in its worker thread (the UI part, timers and Esc,
    cannot run headless: operators/modal_job.py, tests/test_long_task.py for Job)."""
    from participating_media.operators import render as R
    from participating_media.operators.modal_job import Job

    coloured_scene(tmp_path, blank)
    blank.scene.render.film_transparent = True
    scene, out, params = R.prepare(blank, "raymarch", "cpu", {"steps": 16, "light_steps": 4}, 20, 14)
    seen = []
    job = Job(R.worker_render(scene, "raymarch", params, out))
    orig = job.progress
    job.progress = lambda f: (seen.append(f), orig(f))[1]
    job.start()
    job._thread.join(60)
    assert job.done and job.error is None
    result, (film, _) = job.result
    assert seen and seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
    R.complete(blank, scene, out, result, False, (film, []))
    exr = tmp_path / "sync.exr"
    assert bpy.ops.participating_media.render(method="raymarch", device="cpu", params="steps=16 light_steps=4",
                                              width=20, height=14, filepath=str(exr)) == {"FINISHED"}
    sync = read_exr(exr)
    assert np.array_equal(film.image, sync[..., :4])


def test_output_paths_relative_unsaved_frames_and_unwritable(blank, tmp_path):
    coloured_scene(tmp_path, blank, with_mesh=False)
    with pytest.raises(RuntimeError, match="never been saved"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8,
                                           filepath="//out.exr")
    assert result_images() == []  # refused before rendering
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    t = time.perf_counter()
    with pytest.raises(RuntimeError, match="cannot create the output folder"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8,
                                           filepath=str(blocker / "sub" / "out.exr"))
    assert result_images() == [] and time.perf_counter() - t < 1.0
    (tmp_path / "proj").mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "proj" / "shot.blend"))
    blank.scene.frame_current = 7
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8,
                                              filepath="//renders/frame_####") == {"FINISHED"}
    written = tmp_path / "proj" / "renders" / "frame_0007.exr"
    assert written.is_file() and read_exr(written).shape == (8, 8, 4)
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8,
                                              filepath="//still.exr") == {"FINISHED"}
    assert (tmp_path / "proj" / "still.exr").is_file()  # no '#': no frame number appended


def test_huge_render_is_refused_within_a_second_with_its_estimate(blank, tmp_path):
    coloured_scene(tmp_path, blank, with_mesh=False)
    t = time.perf_counter()
    with pytest.raises(RuntimeError, match=r"20000x20000 render needs about [0-9.]+ GiB"):
        bpy.ops.participating_media.render(method="raymarch", device="cpu", width=20000, height=20000)
    assert time.perf_counter() - t < 1.0
    assert result_images() == []


def test_memory_limit_is_honoured(blank, tmp_path, monkeypatch):
    coloured_scene(tmp_path, blank, with_mesh=False)
    monkeypatch.setenv("PM_MEMORY_LIMIT_MIB", "100")
    with pytest.raises(RuntimeError, match="more than the limit of 100 MiB"):
        bpy.ops.participating_media.render(method="absorption", device="cpu", width=256, height=256)
    monkeypatch.setenv("PM_MEMORY_LIMIT_MIB", "2000")
    assert bpy.ops.participating_media.render(method="absorption", device="cpu", width=16, height=16) == {"FINISHED"}


def test_result_is_shown_in_the_image_editor_when_the_ui_has_one():
    from types import SimpleNamespace

    from participating_media.operators.result_images import show_in_image_editor

    editor = SimpleNamespace(type="IMAGE_EDITOR", spaces=SimpleNamespace(active=SimpleNamespace(image=None)),
                             tag_redraw=lambda: None)
    view3d = SimpleNamespace(type="VIEW_3D")
    img = object()
    assert show_in_image_editor(SimpleNamespace(screen=SimpleNamespace(areas=[view3d, editor])), img)
    assert editor.spaces.active.image is img
    assert not show_in_image_editor(SimpleNamespace(screen=SimpleNamespace(areas=[view3d])), img)
    assert not show_in_image_editor(SimpleNamespace(screen=None), img)  # background: no UI


def test_exr_extra_layer_round_trip(tmp_path):
    img = np.random.default_rng(1).random((3, 4, 7)).astype(np.float32)
    names = ("R", "G", "B", "A", "Transmittance.R", "Transmittance.G", "Transmittance.B")
    write_exr(tmp_path / "x.exr", img, names)
    back, got = read_exr(tmp_path / "x.exr"), exr_channel_names(tmp_path / "x.exr")
    for i, n in enumerate(names):
        assert np.array_equal(back[..., got.index(n)], img[..., i])
