"""World samples and area lights on the GPU raymarch: the same samples as numpy
(core/model/world_light.py directional samples, core/model/area_lights.py cosine points),
GPU within 0.5 % of numpy with the device asserted."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core.model import builtin_scenes
from participating_media.core.model.area_lights import area_light_points
from participating_media.core.model.scene import Scene
from participating_media.core.model.world_light import world_sample_lights

PARAMS = {"steps": 32, "light_steps": 4}


def lit_smoke(world=True, area=True):
    base = builtin_scenes.build("smoke", 32, 32)
    lights = []
    if world:
        lights += world_sample_lights(lambda w: 0.3 + 0.2 * np.maximum(w[:, 2:3], 0.0) * np.array([0.5, 0.8, 1.0]),
                                      16)
    if area:
        lo, hi = base.bounds()
        m = np.eye(4)
        m[:3, 3] = [0.5 * (lo[0] + hi[0]) + 0.3, 0.5 * (lo[1] + hi[1]), hi[2] + 0.4]  # above, shining down (-Z)
        lights += area_light_points("RECTANGLE", 0.8, 0.5, m, (20.0, 15.0, 10.0))
        m2 = m.copy()
        m2[:3, 3] = [lo[0] - 0.3, 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])]
        c, s = np.cos(np.radians(-90)), np.sin(np.radians(-90))
        m2[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]  # local -Z toward +X: facing the smoke
        lights += area_light_points("DISK", 0.6, 0.6, m2, (10.0, 10.0, 14.0))
    return Scene(base.camera, tuple(lights), base.media, name="lit smoke")


@pytest.mark.parametrize("world, area", [(True, False), (False, True), (True, True)],
                         ids=["world", "area", "world+area"])
def test_gpu_raymarch_matches_numpy(gpu, world, area):
    from participating_media.operators import pipeline

    scene = lit_smoke(world, area)
    cpu = pipeline.render(scene, "raymarch", "cpu", PARAMS)
    g = pipeline.render(scene, "raymarch", "gpu", PARAMS)
    assert g.device == "gpu" and cpu.device == "cpu"
    mask = cpu.image[..., 3] > 1e-3
    assert mask.sum() > 100 and cpu.image[mask, :3].mean() > 1e-2
    assert rel_rmse(g.image, cpu.image, mask) < 5e-3


def test_other_families_refuse_area_points(gpu):
    """Only raymarch draws the cosine points; another family falls back and says why."""
    from participating_media.operators import pipeline

    result = pipeline.render(lit_smoke(world=False), "shadowmap", "auto")
    assert result.device == "cpu"
    assert any("area_point" in w for w in result.warnings), result.warnings
