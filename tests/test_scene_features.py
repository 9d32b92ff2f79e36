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
