"""raymarch's light-transmittance providers (light_transmittance = dsm | tfm): the resampled
light volume against the deep shadow map it comes from, mesh shadows on shafts against
single_reference, point lights through cube maps, the prepared state, GPU against numpy, bad input."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import PointLight
from participating_media.core.model.scene import Scene
from participating_media.core.numerics import deep_shadow, light_volume, shadow_maps
from test_raymarch import mixed_scene

#: measured 5.5% (dsm, 128^2 faces), 4.2% (tfm), 4.7% (dsm, 256^2) against 117% marched
POINT_TOLERANCE = 0.07


def test_volume_equals_the_deep_shadow_map_at_its_slices():
    """At a slice depth the grid holds the compressed visibility itself, and in x, y both are
    bilinear over the same texels: the lookups agree there (away from the map's border,
    where the grid clamps and the map reads outside texels as lit)."""
    scene = builtin_scenes.build("shafts", 8, 8)
    lp = shadow_maps.light_projection(scene, scene.lights[0], 32)
    dsm = deep_shadow.build_map(scene, lp, 64, 2, 0.01, 16)
    vol = light_volume.from_dsm(dsm, 24)
    rng = np.random.default_rng(3)
    n = 4000
    win = rng.uniform(1.0, lp.size - 1.0, (n, 2))
    k = rng.integers(0, vol.slices, n)
    z = light_volume.slice_depths(vol.z0, vol.z1, vol.slices)[k]
    # world points at those windows and depths (orthographic: affine)
    inv = np.linalg.inv(lp.view_proj)
    ndc = np.concatenate([win / lp.size * 2 - 1, np.zeros((n, 1)), np.ones((n, 1))], axis=1) @ inv.T
    p = ndc[:, :3] / ndc[:, 3:]
    forward = -lp.view[2, :3]  # depth grows along it
    x = p + (z - lp.depth(p))[:, None] * forward[None, :]
    got = light_volume.lookup(vol, x)
    want = deep_shadow.lookup(dsm, x, bilinear=True)
    assert np.ptp(want) > 0.5  # the plate's shadow and the lit gaps are both in the sample
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert got.min() >= 0 and got.max() <= 1


@pytest.mark.parametrize("provider", ["dsm", "tfm"])
def test_shafts_mesh_shadows_against_the_reference(provider):
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("shafts", 48, 36)
    ref_spec = methods.get("single_reference")
    ref, _ = methods.run_numpy(ref_spec, scene, ref_spec.params())
    marched = pipeline.render(scene, "raymarch", "cpu", {})
    assert any("ignores shadows" in w for w in marched.warnings)
    r = pipeline.render(scene, "raymarch", "cpu", {"light_transmittance": provider, "light_map_size": 384})
    assert not any("ignores shadows" in w for w in r.warnings), r.warnings
    err, err_march = rel_rmse(r.image[..., :3], ref[..., :3]), rel_rmse(marched.image[..., :3], ref[..., :3])
    print(f"shafts 48x36 raymarch light_transmittance={provider} map 384: {err:.4f} (march: {err_march:.4f})")
    assert err < 0.03 and err_march > 0.5, (err, err_march)
    assert r.one_time["map_seconds"] > 0


def point_over_plate(w, h):
    """shafts lit by a point light above the slatted plate instead of the sun."""
    base = builtin_scenes.build("shafts", w, h)
    return Scene(base.camera, (PointLight((0.3, 0.2, 4.2), 40.0),), base.media, base.meshes, name="shafts_point")


@pytest.mark.slow  # six deep shadow maps and a referee with mesh shadows: about a minute
def test_point_lights_are_shadowed_through_a_cube_map():
    from participating_media.operators import pipeline

    scene = point_over_plate(24, 18)
    ref_spec = methods.get("single_reference")
    ref, _ = methods.run_numpy(ref_spec, scene, ref_spec.params())
    marched = pipeline.render(scene, "raymarch", "cpu", {})
    r = pipeline.render(scene, "raymarch", "cpu", {"light_transmittance": "dsm"})
    err, err_march = rel_rmse(r.image[..., :3], ref[..., :3]), rel_rmse(marched.image[..., :3], ref[..., :3])
    print(f"point light over the plate 24x18, cube map 128: {err:.4f} (march: {err_march:.4f})")
    assert err < POINT_TOLERANCE and err_march > 3 * err, (err, err_march)
    assert not r.warnings, r.warnings


def test_cube_faces_cover_every_direction():
    scene = point_over_plate(4, 4)
    light = scene.lights[0]
    faces = shadow_maps.cube_projections(scene, light, 16)
    rng = np.random.default_rng(1)
    x = light.position + rng.normal(size=(2000, 3)) * 2.0
    face = shadow_maps.cube_face(x - light.position)
    for f in range(6):
        win = faces[f].window(x[face == f])
        assert np.all((win >= -1e-6) & (win <= 16 + 1e-6)), f  # inside its face's frustum
        assert np.all(faces[f].depth(x[face == f]) > 0)


def test_maps_are_prepared_once_and_rebuilt_when_their_parameters_change():
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("smoke", 8, 8)
    p = {"steps": 8, "light_transmittance": "dsm", "light_map_size": 16, "light_slices": 8, "light_map_samples": 16}
    pipeline.STATES.clear()
    first = pipeline.render(scene, "raymarch", "cpu", p).one_time
    again = pipeline.render(scene.with_resolution(10, 6), "raymarch", "cpu", p).one_time  # another camera
    other = pipeline.render(scene, "raymarch", "cpu", {**p, "light_slices": 9}).one_time
    assert not first["state_reused"] and first["map_seconds"] > 0
    assert again == {"state_reused": True}
    assert not other["state_reused"]


def test_bad_parameters():
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("smoke", 4, 4)
    for k, v in (("light_transmittance", "shadowmap"), ("light_map_size", 8), ("light_slices", 1),
                 ("light_map_samples", 2)):
        with pytest.raises(InputError, match=k):
            pipeline.render(scene, "raymarch", "cpu", {k: v})
    with pytest.raises(InputError, match="exceeds"):  # refused before anything is allocated
        pipeline.render(scene, "raymarch", "cpu", {"light_transmittance": "dsm", "light_map_size": 1024,
                                                   "light_slices": 512})
    coarse = pipeline.render(scene, "raymarch", "cpu", {"steps": 4, "light_transmittance": "tfm",
                                                        "light_map_size": 16, "light_slices": 4,
                                                        "light_map_samples": 16})
    assert any("light_map_size=16 is under-resolved" in w for w in coarse.warnings)
    assert any("light_slices=4 is under-resolved" in w for w in coarse.warnings)


def test_gpu_matches_numpy(gpu):
    from participating_media.operators import pipeline

    cases = [(builtin_scenes.build("shafts", 32, 24), {"light_transmittance": "dsm", "light_map_size": 128}),
             (builtin_scenes.build("shafts", 32, 24), {"light_transmittance": "tfm", "light_map_size": 128,
                                                       "offset": "ign"}),
             (builtin_scenes.build("cloud", 24, 24), {"light_transmittance": "dsm", "light_map_size": 64}),
             # sun + spot (a perspective map, equiangular samples) + point (a cube map)
             (mixed_scene(24, 24), {"light_transmittance": "tfm", "light_map_size": 64, "light_slices": 32,
                                    "steps": 48}),
             (point_over_plate(24, 18), {"light_transmittance": "dsm", "light_map_size": 64})]
    for scene, p in cases:
        cpu = pipeline.render(scene, "raymarch", "cpu", p)
        g = pipeline.render(scene, "raymarch", "gpu", p)
        assert g.device == "gpu", g.warnings
        mask = cpu.image[..., 3] > 1e-4
        assert mask.sum() > 50 and cpu.image[..., :3].mean() > 0, scene.name
        err = rel_rmse(g.image, cpu.image, mask)
        print(f"{scene.name} {p}: GPU vs numpy {err:.2e}")
        assert err < 5e-3, (scene.name, p, err)


def test_gpu_lookup_variants_leave_out_the_light_march(gpu):
    """The GPU compiles in only the lookups a scene needs (gpu_shaders/light_volume.py
    lookup_kinds): with every light mapped, light_steps cannot change the image, and a
    scene with a sun and a point light (cube) keeps both lookups, each against numpy."""
    from participating_media.core.methods.raymarch import light_volumes
    from participating_media.gpu_shaders import light_volume as gpu_volume
    from participating_media.operators import pipeline

    cloud = builtin_scenes.build("cloud", 16, 16)
    p = {"light_transmittance": "dsm", "light_map_size": 32, "light_slices": 16, "light_map_samples": 32, "steps": 32}
    few = pipeline.render(cloud, "raymarch", "gpu", {**p, "light_steps": 1})
    many = pipeline.render(cloud, "raymarch", "gpu", {**p, "light_steps": 64})
    marched = [pipeline.render(cloud, "raymarch", "gpu", {"steps": 32, "light_steps": n}) for n in (1, 64)]
    assert few.device == many.device == marched[0].device == "gpu"
    assert np.array_equal(few.image, many.image)
    # where the light march runs, light_steps 1 against 64 shows (measured 3.8%)
    assert rel_rmse(marched[0].image, marched[1].image, few.image[..., 3] > 1e-4) > 0.02
    mixed = mixed_scene(16, 16)
    vols = light_volumes(mixed, methods.get("raymarch").params(
        {"light_transmittance": "tfm", "light_map_size": 16, "light_slices": 8, "light_map_samples": 16}))
    assert gpu_volume.lookup_kinds(vols) == (False, True, True, len(mixed.lights))


def test_gpu_volume_provider_without_lights(gpu):
    """No light to look up: the GPU compiles the plain variant (no zero-size light array)
    and agrees with numpy (the media dark, the background behind)."""
    import dataclasses

    from participating_media.operators import pipeline

    dark = dataclasses.replace(builtin_scenes.build("cloud", 12, 12), lights=())
    p = {"light_transmittance": "dsm", "light_map_size": 16, "light_slices": 4, "light_map_samples": 8, "steps": 8}
    cpu = pipeline.render(dark, "raymarch", "cpu", p)
    g = pipeline.render(dark, "raymarch", "gpu", p)
    assert g.device == "gpu", g.warnings
    np.testing.assert_allclose(g.image, cpu.image, atol=1e-5)  # float32 alpha: 1.8e-6
