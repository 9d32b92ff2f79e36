"""Scene analysis (core/analysis/scene_features.py): the features auto decides on."""

import numpy as np
import pytest
from participating_media.core.analysis.scene_features import analyse, block_average_loss
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.model.lights import SunLight
from participating_media.core.model.media import BoxDensity, Medium
from participating_media.core.model.scene import Scene


def test_a_slab_seen_face_on_has_the_optical_depth_of_its_thickness():
    """A 2 m thick box of sigma_t 0.5 1/m filling the view: every ray crosses tau ~ 1 (a
    narrow field of view: the corner rays are 1% longer)."""
    box = Medium(BoxDensity((-50, -50, -1), (50, 50, 1)), sigma_s=0.4, sigma_a=0.1, g=0.3)
    cam = Camera.look_at((0, 0, 10), (0, 0, 0), np.radians(10), 16, 16, up=(0, 1, 0))
    f = analyse(Scene(cam, (SunLight((0, 0, -1.0), 1.0),), (box,)))
    assert f.homogeneous and f.camera_tau[0] == pytest.approx(1.0, rel=0.01)
    assert f.albedo == pytest.approx(0.8) and f.g == pytest.approx(0.3)
    # half way through the slab, the sun straight above: tau 0.5 to the top face
    assert f.light_tau[0] == pytest.approx(0.5, rel=0.02)
    assert f.screen_pixels == 256 and not f.lights_inside and not f.grid_detail


def test_builtin_scenes_features_tell_them_apart():
    fog, smoke, cloud, shafts = (analyse(builtin_scenes.build(n)) for n in ("fog_point", "smoke", "cloud", "shafts"))
    assert fog.homogeneous and not smoke.homogeneous
    assert fog.lights_inside == [0, 1] and not smoke.lights_inside
    assert shafts.occluded_lights == [0] and not fog.occluded_lights
    assert cloud.camera_tau[0] > 5 * smoke.camera_tau[0] and cloud.light_tau[0] > 5 * smoke.light_tau[0]
    assert cloud.multiple_scattering > smoke.multiple_scattering
    d = smoke.grid_detail
    assert 0 < d[2] < d[4] < d[8] < 1
    assert 0.1 < smoke.voxels_per_pixel < 10
    assert "heterogeneous" in smoke.describe() and "inside the medium" in fog.describe()


def test_block_average_loss_is_zero_for_constant_grids_and_grows_with_noise():
    rng = np.random.default_rng(0)
    assert block_average_loss(np.ones((8, 8, 8)), 2) == 0.0
    smooth = np.fromfunction(lambda z, y, x: 1 + np.sin(x / 8.0), (16, 16, 16))
    noisy = smooth + rng.random((16, 16, 16))
    assert block_average_loss(smooth, 2) < block_average_loss(noisy, 2)


def _closed_box(albedo, light_inside=True):
    """A 4 m closed box room (six walls of one albedo) in thin fog, the camera and (or not)
    a point light inside it."""
    from participating_media.core.model.geometry import Mesh
    from participating_media.core.model.lights import PointLight

    t = 0.1
    walls = [Mesh.box(lo, hi, albedo, f"w{i}") for i, (lo, hi) in enumerate([
        ((-2 - t, -2 - t, -t), (2 + t, 2 + t, 0.0)), ((-2 - t, -2 - t, 4.0), (2 + t, 2 + t, 4 + t)),
        ((-2 - t, -2 - t, 0.0), (-2.0, 2 + t, 4.0)), ((2.0, -2 - t, 0.0), (2 + t, 2 + t, 4.0)),
        ((-2.0, -2 - t, 0.0), (2.0, -2.0, 4.0)), ((-2.0, 2.0, 0.0), (2.0, 2 + t, 4.0))])]
    fog = Medium(BoxDensity((-2, -2, 0), (2, 2, 4)), sigma_s=0.02, sigma_a=0.005, g=0.0)
    light = PointLight((0.5, 0.5, 3.0) if light_inside else (0.0, 0.0, 10.0), (20.0, 20.0, 20.0))
    cam = Camera.look_at((0.0, -1.8, 1.5), (0.0, 2.0, 1.2), np.radians(70), 24, 18)
    return Scene(cam, (light,), (fog,), tuple(walls))


def test_the_surface_gap_is_zero_without_meshes_and_follows_the_walls_albedo():
    """No meshes: no surface bounce. A closed box lit inside: white walls send back most of
    the light (the bounce is a large part of the image), grey ones less, black ones none;
    lit from outside (the walls shadow everything) nothing reaches the camera either way."""
    assert analyse(builtin_scenes.build("fog_point", 24)).surface_gap == 0.0
    white, grey, black = (analyse(_closed_box(a)).surface_gap for a in (0.8, 0.3, 0.0))
    assert black == 0.0
    assert 0.15 < grey < 0.4 < white
    assert white > 0.45  # B = B1 (1 + q), q ~ 0.75: the bounce is about half the image (0.57)
    assert analyse(_closed_box(0.8, light_inside=False)).surface_gap == 0.0


def test_the_surface_gap_of_the_faint_shafts_is_near_their_measured_surface_part():
    """Shafts at albedo 0.05 (VARIANTS_S6 shafts_faint): single scattering against all orders
    measured 19.3%, 97% of its squared difference on the 13% of pixels that see a slat; the
    estimate (no rendering of the full solution) must find most of that, and the dense
    original shafts (gap mostly the medium's) a much smaller share."""
    from participating_media.core.analysis import validation
    from participating_media.core.analysis.scene_features import surface_bounce

    faint = validation.build_variant(validation.Variant("f", "shafts", albedo=0.05, width=24))
    est = surface_bounce(faint)
    assert 0.15 < est["gap"] < 0.25 and 0.1 < est["surface_pixels"] < 0.2
    assert surface_bounce(builtin_scenes.build("shafts", 24, 18))["gap"] < 0.5 * est["gap"]
