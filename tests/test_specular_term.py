"""Sun et al. 2005's specular surface term: the G_n quadrature against G0 and its own
refinement, the per-exponent table against the quadrature, the referee's Phong lobe against
G_n in unbounded fog, the wet street against single_reference, GPU against numpy."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import SceneError
from participating_media.core.methods import analytic
from participating_media.core.model.camera import Camera
from participating_media.core.model.geometry import Mesh
from participating_media.core.model.lights import PointLight
from participating_media.core.model.media import BoxDensity, Medium
from participating_media.core.model.scene import Scene
from participating_media.core.numerics import specular_table, surface_table
from participating_media.core.references import single_reference


def test_gn_quadrature_meets_g0_and_converges():
    # exponent 1 around r is the diffuse cosine lobe around n: G_1(T, theta) = G0(T, theta)
    for t, th in ((0.0, 0.0), (0.5, 1.0), (5.0, 2.5), (15.0, 0.3)):
        assert specular_table.g_n(t, th, 1.0) == pytest.approx(surface_table.g0(t, th), rel=1e-4)
    # T = 0, r on the light: 2 pi integral cos^n g (pi/2 - g/2) dg over the lobe's support
    g = np.linspace(0, 0.5 * np.pi, 200001)
    expect = np.trapezoid(2 * np.pi * np.cos(g) ** 20 * (0.5 * np.pi - 0.5 * g), g)
    assert specular_table.g_n(0.0, 0.0, 20.0) == pytest.approx(expect, rel=1e-6)
    for n in (20.0, 200.0):
        for t, th in ((0.5, 0.05), (5.0, 2.5), (15.0, 3.1), (2.0, 1e-4)):
            assert specular_table.g_n(t, th, n) == pytest.approx(specular_table.g_n(t, th, n, segments=12), rel=1e-5)


def test_roughness_mapping():
    # alpha = roughness^2, n = 1 / (2 alpha^2) - 1/2, in [1, 200]
    assert specular_table.exponent(0.4) == pytest.approx(0.5 / 0.16**2 - 0.5)
    assert specular_table.exponent(0.0) == 200.0 and specular_table.exponent(1.0) == 1.0
    r = np.linspace(0, 1, 50)
    assert np.all(np.diff(specular_table.exponent(r)) <= 0)
    with pytest.raises(SceneError, match="specular and roughness"):
        Mesh(np.eye(3), np.array([[0, 1, 2]]), specular=1.5)


@pytest.mark.parametrize("n_exp", [1.0, 20.0, 200.0])
def test_table_matches_direct_quadrature_p95(n_exp):
    rng = np.random.default_rng(int(n_exp))
    t = specular_table.T_MAX * rng.random(200)
    th = np.pi * rng.random(200)
    exact = np.array([specular_table.g_n(a, b, n_exp) for a, b in zip(t, th)])
    err = np.abs(specular_table.lookup(t, th, n_exp) / exact - 1.0)
    assert np.percentile(err, 95) < 0.005, np.percentile(err, 95)
    assert err.max() < 0.02
    assert np.all(np.isfinite(specular_table.build(n_exp)))


def test_referee_lobe_meets_gn_in_unbounded_fog():
    """Far walls (exp(-100)), the camera looking down the normal (r = n, exponent 20: the lobe
    stays above the horizon): the referee's lobe integral is sigma_s I / (2 pi D) G_n."""
    sigma_s, sigma_a, intensity = 0.4, 0.1, 10.0
    fog = Medium(BoxDensity((-200, -200, -200), (200, 200, 200)), sigma_s=sigma_s, sigma_a=sigma_a)
    scene = Scene(Camera.look_at((0, -5, 0), (0, 0, 0), 0.5, 4, 4), (PointLight((0.0, 0.0, 0.0), intensity),), (fog,))
    rng = np.random.default_rng(7)
    dist = np.array([0.5, 2.0, 4.0])
    x = rng.normal(size=(3, 3))
    x *= (dist / np.linalg.norm(x, axis=-1))[:, None]
    theta = np.array([0.1, 0.7, 1.4])
    to_light = -x / dist[:, None]
    helper = np.cross(to_light, [0.3, 0.5, 0.8])
    helper /= np.linalg.norm(helper, axis=-1, keepdims=True)
    normal = np.cos(theta)[:, None] * to_light + np.sin(theta)[:, None] * helper
    _, got = single_reference.surface_scattered(scene, x, normal, 64, 8, lobe=(normal, np.full(3, 20.0)))
    t_sp = (sigma_s + sigma_a) * dist
    expect = sigma_s * intensity / (2 * np.pi * dist) * np.array([specular_table.g_n(t, a, 20.0)
                                                                  for t, a in zip(t_sp, theta)])
    np.testing.assert_allclose(got[:, 0], expect, rtol=0.01)


@pytest.mark.slow  # about 20 s alone, a minute under load (the referee's hemisphere rays)
def test_wet_street_meets_the_referee_with_surface_scattering():
    scene = analytic.wet_street(12, 9)
    spec = methods.get("single_reference")
    ref, info = methods.run_numpy(spec, scene, spec.params({"surface_scattering": True}))
    assert info["surface_change"] < 0.005
    mask = np.ones(ref.shape[:2], bool)
    a = methods.get("analytic")
    wet, _ = methods.run_numpy(a, scene, a.params())
    dry, _ = methods.run_numpy(a, analytic.wet_street(12, 9, specular=0.0), a.params())
    assert rel_rmse(wet[..., :3], ref[..., :3], mask) < 0.01
    assert rel_rmse(dry[..., :3], ref[..., :3], mask) > 0.05  # what the lobe adds


def test_gpu_matches_numpy_with_the_specular_term(gpu):
    from participating_media.operators import pipeline

    # roughness 0.4 (n = 19) and 0.15 (clamped to 200): two exponents, two tables
    scene = analytic.wet_street(40, 30)
    meshes = (scene.meshes[0], Mesh(scene.meshes[1].vertices, scene.meshes[1].faces, scene.meshes[1].albedo,
                                    "wall", specular=0.5, roughness=0.15))
    two = Scene(scene.camera, scene.lights, scene.media, meshes, name="wet_street_glossy_wall")
    for sc in (scene, two):
        for p in ({}, {"surface_scattering": False}):
            cpu = pipeline.render(sc, "analytic", "cpu", p)
            g = pipeline.render(sc, "analytic", "gpu", p)
            assert g.device == "gpu" and g.method == "analytic", g.warnings
            mask = np.ones(cpu.image.shape[:2], bool)
            assert rel_rmse(g.image[..., :3], cpu.image[..., :3], mask) < 5e-3, (sc.name, p)


def test_specular_meshes_are_not_exported_to_cycles():
    """Cycles has no Phong lobe: exporting the wet street would render another scene."""
    import bpy
    from participating_media.core.errors import InputError
    from participating_media.operators.scene_to_blender import build_blender_scene

    before = len(bpy.data.scenes)
    with pytest.raises(InputError, match="specular meshes"):
        build_blender_scene(analytic.wet_street(8, 6))
    assert len(bpy.data.scenes) == before  # what was made before the refusal is removed
