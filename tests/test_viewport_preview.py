"""The viewport preview: Camera.from_view_projection, and the draw path offscreen against the
Render path's image for the same matrices."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core.errors import SceneError
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera


def view_and_projection(w=40, h=30, scene="smoke"):
    s = builtin_scenes.build(scene, w, h)
    return s, s.camera.view_matrix(), s.camera.projection_matrix(0.05, 200.0)


def test_camera_from_view_projection_shoots_the_same_rays():
    scene, view, proj = view_and_projection(40, 30)
    cam = Camera.from_view_projection(view, proj, 40, 30)
    o, d = cam.rays()
    o0, d0 = scene.camera.rays()
    np.testing.assert_allclose(d, d0, atol=1e-12)
    np.testing.assert_allclose(o, o0, atol=1e-12)
    assert cam.clip_start == pytest.approx(0.05) and cam.clip_end == pytest.approx(200.0)


def test_camera_from_view_projection_refuses_what_it_cannot_model():
    _, view, proj = view_and_projection()
    ortho = np.diag([0.5, 0.5, -0.01, 1.0])
    with pytest.raises(SceneError, match="orthographic"):
        Camera.from_view_projection(view, ortho, 16, 16)
    shifted = proj.copy()
    shifted[0, 2] = 0.2
    with pytest.raises(SceneError, match="shifted"):
        Camera.from_view_projection(view, shifted, 16, 16)


@pytest.fixture(scope="module")
def preview(gpu):
    from participating_media.operators import viewport_preview

    return viewport_preview


PREVIEW_PARAMS = {"raymarch": {"steps": 48, "light_steps": 6}, "analytic": {}, "absorption": {"steps": 48},
                  "billboards": {"cells": 12, "light_steps": 6}, "wang": {"sprites": 20},
                  "illumnet": {"particles": 500, "directions": 16}}


@pytest.mark.parametrize("method,scene_name", [("raymarch", "smoke"), ("analytic", "fog_point"),
                                               ("analytic", "smoke"), ("absorption", "smoke"),
                                               ("billboards", "cloud"), ("wang", "cloud"),
                                               ("illumnet", "cloud")])
def test_offscreen_draw_matches_the_render_path(preview, method, scene_name):
    """A family with ``dispatch`` (raymarch, analytic) draws straight into the texture;
    the others (absorption, billboards, wang, illumnet) are rendered and uploaded: both must draw the
    Render path's image."""
    from participating_media.operators import pipeline

    scene, view, proj = view_and_projection(40, 30, scene_name)
    params = PREVIEW_PARAMS[method]
    drawn = preview.draw_offscreen(scene, view, proj, 40, 30, method, params)
    seen = preview.preview_scene(scene, view, proj, 40, 30)
    result = pipeline.render(seen, method, "gpu", params)
    assert result.device == "gpu"
    mask = np.ones((30, 40), bool)
    assert result.image[..., :3].max() > 0
    assert rel_rmse(drawn, result.image, mask) < 1e-5, (method, scene_name, result.method)


def test_offscreen_draw_in_display_space_and_reduced_resolution(preview):
    from participating_media.operators import pipeline

    scene, view, proj = view_and_projection(40, 30)
    params = {"steps": 32, "light_steps": 4}
    seen = preview.preview_scene(scene, view, proj, 40, 30)
    linear = pipeline.render(seen, "raymarch", "gpu", params).image
    srgb = preview.draw_offscreen(scene, view, proj, 40, 30, "raymarch", params, display_srgb=True)
    rgb = np.clip(linear[..., :3], 0, 1)
    expected = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * rgb ** (1 / 2.4) - 0.055)
    assert np.abs(srgb[..., :3] - expected).max() < 2e-3
    # A quarter-resolution render scaled up keeps the picture (a blurred version of it).
    low = preview.draw_offscreen(scene, view, proj, 40, 30, "raymarch", params, render_scale=0.25)
    mask = linear[..., 3] > 1e-3
    err = rel_rmse(low, linear, mask)
    assert 1e-4 < err < 0.5


def test_a_reduced_render_is_drawn_bilinearly_upsampled(preview):
    """Two texels (black, white) drawn over 8 pixels ramp between them, as GL LINEAR
    filtering does (centres at pixels 2 and 6), instead of two blocks of 4."""
    import gpu
    from mathutils import Matrix

    texels = np.array([[0, 0, 0, 1], [1, 1, 1, 1]], np.float32)
    tex = gpu.types.GPUTexture((2, 1), format="RGBA32F", data=gpu.types.Buffer("FLOAT", 8, texels.ravel().tolist()))
    off = gpu.types.GPUOffScreen(8, 1, format="RGBA32F")
    with off.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=(0.0, 0.0, 0.0, 0.0))
        with gpu.matrix.push_pop():
            gpu.matrix.load_matrix(Matrix.Identity(4))
            gpu.matrix.load_projection_matrix(Matrix(((2 / 8, 0, 0, -1), (0, 2, 0, -1), (0, 0, 1, 0), (0, 0, 0, 1))))
            preview.draw_preview(tex, 8, 1, display_srgb=False)
        red = np.asarray(fb.read_color(0, 0, 8, 1, 4, 0, "FLOAT"), np.float32).reshape(8, 4)[:, 0]
    off.free()
    x = (np.arange(8) + 0.5) / 8 * 2 - 0.5  # texel coordinate of each pixel centre, minus the first centre
    np.testing.assert_allclose(red, np.clip(x, 0, 1), atol=1e-3)


def test_moving_settings_are_lighter_than_the_still_view(preview):
    """The moving view renders fewer pixels and camera steps than the still one (the
    panel's defaults, test_operator_toggles_the_draw_handler)."""
    m, s = preview.MOVING, preview.STILL
    assert m["scale"] <= s["scale"] and m["steps"] <= s["steps"] and m["light_steps"] <= s["light_steps"]
    assert m["scale"] ** 2 * m["steps"] < s["scale"] ** 2 * s["steps"]


def test_operator_toggles_the_draw_handler(preview):
    import bpy

    for cls in preview.CLASSES:
        bpy.utils.register_class(cls)
    preview.register_extra()
    try:
        assert not preview.is_enabled()
        preview.enable()
        assert preview.is_enabled()
        assert preview._on_depsgraph_update in bpy.app.handlers.depsgraph_update_post
        preview.disable()
        assert not preview.is_enabled()
        assert preview._on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post
        settings = bpy.context.window_manager.pm_viewport_preview
        assert settings.method == "raymarch"
        # the panel's defaults are the settings bench --latency measures
        for key in ("scale", "steps", "light_steps"):
            assert getattr(settings, key) == pytest.approx(preview.STILL[key])
            assert getattr(settings, f"moving_{key}") == pytest.approx(preview.MOVING[key])
    finally:
        preview.unregister_extra()
        for cls in reversed(preview.CLASSES):
            bpy.utils.unregister_class(cls)


def test_preview_of_a_blender_scene(preview):
    """The handler's path: the Blender scene -> core scene -> viewport matrices -> drawn."""
    import bpy
    import participating_media as pm
    from participating_media.operators import pipeline

    bpy.ops.wm.read_factory_settings(use_empty=True)
    pm.register()
    try:
        sc = bpy.context.scene
        cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
        sc.collection.objects.link(cam)
        sc.camera = cam
        lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
        lamp.data.energy, lamp.data.shadow_soft_size = 200.0, 0.0
        lamp.location = (0.3, 0.2, 0.4)
        sc.collection.objects.link(lamp)
        bpy.ops.mesh.primitive_cube_add(size=3.0, location=(0.0, 0.0, 0.0))
        fog = bpy.context.active_object
        mat = bpy.data.materials.new("Fog")
        if mat.node_tree is None:  # node trees are the default from Blender 5
            mat.use_nodes = True
        nodes = mat.node_tree.nodes
        for n in [n for n in nodes if n.type != "OUTPUT_MATERIAL"]:
            nodes.remove(n)
        pv = nodes.new("ShaderNodeVolumePrincipled")
        pv.inputs["Density"].default_value = 0.4
        mat.node_tree.links.new(pv.outputs["Volume"], nodes["Material Output"].inputs["Volume"])
        fog.data.materials.append(mat)
        scene, _ = preview._scene_from_context(bpy.context)
        assert len(scene.media) == 1 and len(scene.lights) == 1
        view_cam = Camera.look_at((1.0, -6.0, 1.5), (0, 0, 0), np.radians(45), 32, 24)
        view, proj = view_cam.view_matrix(), view_cam.projection_matrix(0.1, 100.0)
        for method in ("analytic", "raymarch"):
            drawn = preview.draw_offscreen(scene, view, proj, 32, 24, method, {"steps": 32, "light_steps": 4})
            ref = pipeline.render(preview.preview_scene(scene, view, proj, 32, 24), method, "gpu",
                                  {"steps": 32, "light_steps": 4} if method == "raymarch" else {})
            assert ref.method == method and ref.image[..., :3].max() > 0
            mask = np.ones((24, 32), bool)
            assert rel_rmse(drawn, ref.image, mask) < 1e-5, method
    finally:
        pm.unregister()


def test_every_previewable_method_has_a_gpu_family():
    from participating_media.core import methods
    from participating_media.operators import pipeline

    offered = [n for n, s in methods.all_methods().items() if s.previewable]
    assert {"raymarch", "analytic", "absorption", "billboards", "wang", "illumnet"} <= set(offered)
    for name in offered:
        impl, why = pipeline.gpu_implementation(methods.get(name))
        assert impl is not None, (name, why)
