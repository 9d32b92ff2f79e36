"""analytic with spot lights: the cone's interval on a ray against dense sampling, the
masked airlight against single_reference (a hard cone: the table's accuracy; Blender's
smooth edge: the cone's error, measured), several lights, GPU against numpy."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.methods import analytic
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import SpotLight
from participating_media.core.model.scene import Scene


def test_cone_span_matches_dense_sampling():
    rng = np.random.default_rng(11)
    n = 400
    w = rng.normal(size=(n, 3)) * rng.uniform(0.01, 3.0, size=(n, 1))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    s0 = rng.uniform(-5.0, 0.0, n)
    s1 = s0 + rng.uniform(0.0, 8.0, n)
    hits = 0
    for cos_m in (0.0, 0.3, 0.9):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        a, b = analytic.cone_span(w, d, s0, s1, axis, cos_m)
        s = s0[:, None] + (s1 - s0)[:, None] * np.linspace(0, 1, 4001)[None, :]
        x = w[:, None, :] + s[..., None] * d[:, None, :]
        inside = (x @ axis) >= cos_m * np.linalg.norm(x, axis=-1)
        step = (s1 - s0) / 4000
        for k in range(n):
            if inside[k].any():
                hits += 1
                assert b[k] > a[k]
                assert abs(a[k] - s[k][inside[k]].min()) <= step[k] + 1e-9
                assert abs(b[k] - s[k][inside[k]].max()) <= step[k] + 1e-9
                # one interval: every sample between a and b is inside (convex cone)
                between = (s[k] > a[k] + step[k]) & (s[k] < b[k] - step[k])
                assert inside[k][between].all()
            else:
                assert not b[k] > a[k] + step[k]
    assert hits > 100


def spot_fog(blend, direction=(1.0, 0.0, 0.0), size=2.5, w=32, h=24):
    """fog_point with its first light turned into a spot (the second stays a point light)."""
    base = builtin_scenes.build("fog_point", w, h)
    first = base.lights[0]
    spot = SpotLight(first.position, first.intensity, direction=direction, spot_size=size, blend=blend)
    return Scene(base.camera, (spot, base.lights[1]), base.media, name=f"fog_spot blend={blend:g}")


@pytest.mark.parametrize("blend, bound", [(0.0, 0.005), (0.15, 0.02)])
def test_masked_airlight_meets_the_referee(blend, bound):
    """A hard cone (blend 0) is exact up to the table (measured 0.05%); Blender's default
    smooth edge made hard at half falloff: measured 0.6% here, 0.8% with a narrower spot
    seen across its edge (and 4.5% at blend 0.5)."""
    scene = spot_fog(blend)
    spec = methods.get("single_reference")
    ref, _ = methods.run_numpy(spec, scene, spec.params({"max_steps": 8192}))  # the hard edge converges slowly
    a, _ = methods.run_numpy(methods.get("analytic"), scene, {})
    mask = np.ones(a.shape[:2], bool)
    assert rel_rmse(a[..., :3], ref[..., :3], mask) < bound
    # the cone matters: the isotropic light is far off
    iso = builtin_scenes.build("fog_point", 32, 24)
    b, _ = methods.run_numpy(methods.get("analytic"), iso, {})
    assert rel_rmse(b[..., :3], ref[..., :3], mask) > 0.1


def test_spot_runs_analytic_and_says_what_it_approximates():
    from participating_media.operators import pipeline

    result = pipeline.render(spot_fog(0.15, w=8, h=6), "analytic", "cpu")
    assert result.method == "analytic"
    assert any("hard cone" in w for w in result.warnings)
    assert not analytic.out_of_range(spot_fog(0.0, w=8, h=6))
    # a spot over surfaces: reflected directly only, and said so
    street = builtin_scenes.build("street", 8, 6)
    lamp = street.lights[0]
    spot = SpotLight(lamp.position, lamp.intensity, direction=(0, 0.3, -1), spot_size=1.4, blend=0.0)
    scene = Scene(street.camera, (spot,), street.media, street.meshes)
    result = pipeline.render(scene, "analytic", "cpu")
    assert any("no surface term for spot lights" in w for w in result.warnings)
    plain = pipeline.render(scene, "analytic", "cpu", {"surface_scattering": False})
    np.testing.assert_array_equal(result.image, plain.image)


def test_gpu_matches_numpy_with_spot_lights(gpu):
    from participating_media.operators import pipeline

    street = builtin_scenes.build("street", 40, 30)
    lamp = street.lights[0]
    street_spot = Scene(street.camera, (SpotLight(lamp.position, lamp.intensity, direction=(0, 0.3, -1), spot_size=1.4,
                                                  blend=0.15),), street.media, street.meshes, name="street_spot")
    scenes = [spot_fog(0.0, w=40, h=30), spot_fog(0.15, (0.2, 0.3, -1.0), 1.0, 40, 30),
              spot_fog(0.3, (0.0, -1.0, -0.3), 1.2, 40, 30),  # the camera near the cone, rays past the apex
              spot_fog(0.0, (0.0, 0.0, 1.0), np.pi, 40, 30), street_spot]
    for scene in scenes:
        cpu = pipeline.render(scene, "analytic", "cpu")
        g = pipeline.render(scene, "analytic", "gpu")
        assert g.device == "gpu" and g.method == "analytic", g.warnings
        mask = np.ones(cpu.image.shape[:2], bool)
        assert cpu.image[..., :3].max() > 0
        assert rel_rmse(g.image[..., :3], cpu.image[..., :3], mask) < 5e-3, scene.name
