"""Render Progressive (operators/vpl_progressive.py) in background Blender: the result
Image after N batches is the core API's image after N batches of the same scene."""

import numpy as np
import pytest
from helpers import add_camera, add_fog_cube, add_object

FAST = {"vpls": 64, "gather_steps": 6, "transmittance_steps": 2, "steps": 12, "light_steps": 4}


def fog_scene(context):
    import bpy

    add_camera()
    add_fog_cube(density=2.0)
    light = add_object("Point", bpy.data.lights.new("Point", "POINT"))
    light.location = (0.5, -1.5, 1.0)
    light.data.energy = 500.0
    context.scene.participating_media.method = "vpl"


def test_operator_image_equals_the_api_after_n_batches(blank):
    import bpy
    from participating_media.core.methods import vpl
    from participating_media.operators.properties import panel_params, set_panel_params
    from participating_media.operators.result_images import find_result_image, image_pixels, result_key
    from participating_media.operators.scene_from_blender import scene_from_context

    fog_scene(blank)
    set_panel_params(blank.scene, "vpl", dict(FAST, vpl_seed=3))
    blank.scene.pm_vpl_progressive_batches = 3
    assert bpy.ops.participating_media.render_progressive(width=12, height=10) == {"FINISHED"}
    img = find_result_image(result_key(blank.scene.name, blank.view_layer.name, "vpl"))
    got = image_pixels(img)

    scene, _ = scene_from_context(blank, 12, 10, only_selected=False)
    *_, (k, want, info) = vpl.progressive(scene, panel_params(blank.scene, "vpl"), 3)
    want = want.copy()
    want[..., 3] = 1.0  # the opaque film
    assert k == 3 and info["batches"] == 3
    assert got.shape == (10, 12, 4) and np.abs(want[..., :3]).max() > 0
    assert np.array_equal(got, want)
    # not the one-batch image: the batches were accumulated
    first = next(vpl.progressive(scene, panel_params(blank.scene, "vpl"), 1))[1]
    assert not np.array_equal(got[..., :3], first[..., :3])


def test_transparent_film_is_refused_with_a_clear_error(blank):
    import bpy

    fog_scene(blank)
    blank.scene.render.film_transparent = True
    with pytest.raises(RuntimeError, match="progressive vpl writes the opaque film"):
        bpy.ops.participating_media.render_progressive(width=8, height=8, batches=1)


def test_panel_draws_the_progressive_setting_only_for_vpl(blank):
    from participating_media.operators import vpl_progressive

    class Layout:
        def __init__(self):
            self.props, self.ops = [], []

        def box(self):
            return self

        def prop(self, data, name):
            self.props.append(name)

        def operator(self, idname, **kw):
            self.ops.append(idname)
            return type("Op", (), {})()

    fog_scene(blank)
    lay = Layout()
    vpl_progressive.draw_panel_section(lay, blank)
    assert lay.props == ["pm_vpl_progressive_batches"] and lay.ops == ["participating_media.render_progressive"]
    blank.scene.participating_media.method = "raymarch"
    lay = Layout()
    vpl_progressive.draw_panel_section(lay, blank)
    assert lay.props == [] and lay.ops == []


def test_view_key_changes_with_the_camera_and_not_otherwise(blank):
    from participating_media.operators.vpl_progressive import view_key

    fog_scene(blank)
    before = view_key(blank)
    blank.scene.participating_media.width = 99  # a panel setting is not the view
    assert view_key(blank) == before
    blank.scene.camera.rotation_euler[2] += 0.01
    blank.view_layer.update()
    moved = view_key(blank)
    assert moved != before
    blank.scene.camera.data.lens += 1.0
    assert view_key(blank) != moved
