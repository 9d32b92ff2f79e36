"""shadowmap: against single_reference on shafts (where raymarch ignores the slats), GPU
against numpy, shadow-map-space steps, warnings, stability, bad input."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.methods import shadowmap
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import PointLight, SpotLight
from participating_media.core.model.scene import Scene


def run(scene, **kw):
    spec = methods.get("shadowmap")
    img, _ = methods.run_numpy(spec, scene, spec.params(kw))
    return img


def spot_shafts(w=32, h=24):
    base = builtin_scenes.build("shafts", w, h)
    spot = SpotLight((0.4, 0.0, 5.0), 300.0, direction=(0.0, 0.1, -1.0), spot_size=1.3, blend=0.2)
    return Scene(base.camera, (spot,), base.media, base.meshes, name="shafts_spot")


def two_lights(w=32, h=24):
    """shafts' sun and spot_shafts' spot: two shadowed lights (the second is not light 0)."""
    base = builtin_scenes.build("shafts", w, h)
    return Scene(base.camera, base.lights + spot_shafts(w, h).lights, base.media, base.meshes, name="shafts_two")


@pytest.fixture(scope="module")
def shafts_reference():
    scene = builtin_scenes.build("shafts", 48, 36)
    spec = methods.get("single_reference")
    ref, info = methods.run_numpy(spec, scene, spec.params())
    return scene, ref, info


def test_shafts_within_3_percent_of_the_reference(shafts_reference):
    scene, ref, info = shafts_reference
    assert ref[..., :3].mean() > 0 and info["error_estimate"] < 0.005
    err = rel_rmse(run(scene)[..., :3], ref[..., :3])
    assert err < 0.03, err
    # the same march without mesh shadows is far off: the test can tell
    rm, _ = methods.run_numpy(methods.get("raymarch"), scene, methods.get("raymarch").params())
    assert rel_rmse(rm[..., :3], ref[..., :3]) > 0.5
    # a coarse map is worse than the default one
    assert rel_rmse(run(scene, map_size=64)[..., :3], ref[..., :3]) > err


def test_traced_edges_and_edge_search_approach_the_reference(shafts_reference):
    scene, ref, _ = shafts_reference
    few = {"steps": 8, "map_size": 256}
    plain = rel_rmse(run(scene, **few)[..., :3], ref[..., :3])
    traced = run(scene, edges="traced", **few)
    searched = rel_rmse(run(scene, edges="traced", edge_search=5, **few)[..., :3], ref[..., :3])
    # the map's edges are off by up to half a texel; the traced ones are not, and the edge
    # search integrates V piecewise inside each step: at 8 steps well under the plain march
    assert searched < 0.5 * plain and searched < 0.012, (plain, searched)
    assert rel_rmse(traced[..., :3], ref[..., :3]) > searched


def test_box_shadow_intervals_agree_with_traced_shadow_rays():
    from participating_media.core.numerics.marching import occluded

    scene = builtin_scenes.build("shafts", 16, 12)
    corners = [m.triangles().reshape(-1, 3) for m in scene.meshes]
    lo, hi = np.array([c.min(0) for c in corners]), np.array([c.max(0) for c in corners])
    to_light = -scene.lights[0].direction
    o, d = scene.camera.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t0, t1 = scene.medium_interval(o, d)
    pieces = shadowmap.shadow_pieces(*shadowmap.sun_box_shadows(o, d, to_light, lo, hi), t0, t1)
    t = np.linspace(0.0, 1.0, 203)[1:-1]
    ts = t0[:, None] + t[None, :] * (t1 - t0)[:, None]
    keep = t1 > t0
    x = (o[:, None, :] + ts[..., None] * d[:, None, :])[keep].reshape(-1, 3)
    dark = occluded(scene, x, np.broadcast_to(to_light, x.shape), np.full(len(x), np.inf)).reshape(-1, len(t))
    p_lo, p_hi = pieces[0][keep], pieces[1][keep]
    inside = ((ts[keep][..., None] >= p_lo[:, None, :]) & (ts[keep][..., None] <= p_hi[:, None, :])).any(-1)
    assert dark.mean() > 0.2 and (~dark).mean() > 0.2  # both occur: the test can tell
    assert np.mean(inside != dark) < 1e-3
    # the pieces are disjoint: their lengths sum to the union's
    lengths = np.clip(p_hi - p_lo, 0.0, None).sum(axis=1)
    assert np.all(lengths <= (t1 - t0)[keep] + 1e-9)


def test_box_shadows_are_exact_at_few_steps(shafts_reference):
    scene, ref, _ = shafts_reference
    boxes = rel_rmse(run(scene, edges="boxes", steps=4, map_size=256)[..., :3], ref[..., :3])
    traced = rel_rmse(run(scene, edges="traced", steps=4, map_size=256)[..., :3], ref[..., :3])
    assert boxes < 0.006 and boxes < 0.5 * traced, (boxes, traced)
    assert shadowmap.box_shadows_apply(scene, {"edges": "boxes"})
    assert not shadowmap.box_shadows_apply(spot_shafts(), {"edges": "boxes"})  # a spot: the traced edges
    assert not shadowmap.box_shadows_apply(builtin_scenes.build("smoke_occluded", 8, 8), {"edges": "boxes"})


def test_edge_weights_integrate_a_step_function_exactly():
    # V = 1 on [0, 0.3), 0 after, over a step [0, 1] with its sample at 0.5: the weight is the
    # integral of exp(-sigma s) over [0, 0.3]
    sig = np.array([[0.7, 0.7, 0.7]])
    o, d = np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]])

    def vis(x):
        return (x[:, 0] < 0.3).astype(float)

    a, t, b = np.array([0.0]), np.array([0.5]), np.array([1.0])
    w = shadowmap.edge_weights(vis, o, d, a, t, b, vis(o), vis(o + 0.5 * d), vis(o + d), sig, 12)
    np.testing.assert_allclose(w, (1 - np.exp(-0.7 * 0.3)) / 0.7, rtol=1e-3)
    # a shadow inside the step (both ends lit, the sample dark): two cuts
    def slab(x):
        return 1.0 - ((x[:, 0] > 0.4) & (x[:, 0] < 0.6)).astype(float)

    w2 = shadowmap.edge_weights(slab, o, d, a, t, b, np.ones(1), np.zeros(1), np.ones(1), sig, 12)
    exact = (1 - np.exp(-0.7 * 0.4)) / 0.7 + (np.exp(-0.7 * 0.6) - np.exp(-0.7)) / 0.7
    np.testing.assert_allclose(w2, exact, rtol=1e-3)


def test_box_meshes_are_recognised():
    from participating_media.core.model.geometry import Mesh

    box = Mesh.box((0, 0, 0), (1, 2, 3))
    assert shadowmap.is_box(box.triangles(), np.zeros(3), np.array([1.0, 2.0, 3.0]))
    rows = shadowmap.occluder_rows(builtin_scenes.build("shafts", 8, 6).meshes)
    assert rows.shape == (10, 4) and np.all(rows[0::2, 3] == 1)
    tilted = builtin_scenes.build("smoke_occluded", 8, 8).meshes  # a plate turned toward the sun
    assert shadowmap.occluder_rows(tilted)[0, 3] == 0
    half = box.triangles()[:6]  # an open box is not its box
    assert not shadowmap.is_box(half, np.zeros(3), np.array([1.0, 2.0, 3.0]))


def test_shadow_space_steps_converge_to_the_uniform_image():
    scene = spot_shafts()
    fine = run(scene, steps=1024)
    sparse = run(scene, steps=512, stepping="shadow")
    assert fine[..., :3].mean() > 0
    assert rel_rmse(sparse[..., :3], fine[..., :3]) < 0.01
    t, _, _ = shadowmap.camera_samples(
        None, np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), np.array([1.0]), np.array([3.0]), 8, np.array([0.5]),
        "shadow")
    np.testing.assert_allclose(t[0], 1.0 + (np.arange(8) + 0.5) * 0.25)  # no shadowed light: uniform


def test_shadow_space_intervals_tile_the_segment():
    scene = spot_shafts()
    maps = shadowmap.shadow_maps.build(scene, 256)
    lp = maps.projections[0]
    o, d = scene.camera.rays()
    o, d = o.reshape(-1, 3)[::37], d.reshape(-1, 3)[::37]
    t0, t1 = scene.medium_interval(o, d)
    keep = t1 > t0
    o, d, t0, t1 = o[keep], d[keep], t0[keep], t1[keep]
    t, dt, used = shadowmap.camera_samples(lp, o, d, t0, t1, 128, np.full(len(o), 0.5), "shadow")
    np.testing.assert_allclose(dt.sum(axis=1), t1 - t0, rtol=1e-9)
    assert np.all((t[used] >= np.repeat(t0, used.sum(axis=1))) & (t[used] <= np.repeat(t1, used.sum(axis=1))))
    # consecutive samples about one texel apart in the map (or the cap)
    counts = used.sum(axis=1)
    assert counts.min() >= 1 and counts.max() <= 128 and len(np.unique(counts)) > 3
    w = lp.window(o[:, None, :] + t[..., None] * d[:, None, :])
    gaps = np.linalg.norm(np.diff(w, axis=1), axis=-1)
    ok = np.diff(used.astype(int), axis=1) == 0
    ok &= used[:, 1:] & (counts < 128)[:, None]
    assert np.all(gaps[ok] <= 1.0 + 1e-6)


def test_warnings_and_bad_parameters():
    from participating_media.operators import pipeline

    base = builtin_scenes.build("shafts", 8, 6)
    with_point = Scene(base.camera, base.lights + (PointLight((0, 0, 1), 1.0),), base.media, base.meshes)
    r = pipeline.render(with_point, "shadowmap", "cpu", {"steps": 8, "map_size": 64})
    assert any("does not shadow point lights" in w for w in r.warnings)
    spot = pipeline.render(spot_shafts(8, 6), "shadowmap", "cpu", {"steps": 8, "map_size": 64, "edges": "boxes"})
    assert any("traced edges are used instead" in w for w in spot.warnings)
    for k, v, msg in (("map_size", 8, "map_size"), ("pcf", 9, "pcf"), ("bias", -1.0, "bias"),
                      ("stepping", "random", "stepping"), ("offset", "sobol", "offset"),
                      ("edges", "exact", "edges"), ("edge_search", 13, "edge_search")):
        with pytest.raises(InputError, match=msg):
            pipeline.render(base, "shadowmap", "cpu", {k: v})


def test_stability_cases_are_finite_and_bounded():
    spec = methods.get("shadowmap")
    cases = spec.stability()
    assert any("grazing" in c.label for c in cases) and any("map_size=16" in c.label for c in cases)
    for case in cases:
        scene = case.scene.with_resolution(12, 9)
        img, _ = methods.run_numpy(spec, scene, spec.params(case.params))
        assert np.all(np.isfinite(img)) and np.all(img >= 0), case.label
        assert np.all(img[..., 3] <= 1.0), case.label


def test_gpu_matches_numpy(gpu):
    from participating_media.operators import pipeline

    cases = [(builtin_scenes.build("shafts", 32, 24), {}), (builtin_scenes.build("shafts", 32, 24), {"pcf": 0}),
             (builtin_scenes.build("smoke", 32, 32), {"steps": 64, "light_steps": 8, "offset": "ign"}),
             (spot_shafts(), {"stepping": "shadow", "pcf": 2, "map_size": 512}),
             (builtin_scenes.build("shafts", 32, 24), {"edges": "traced", "edge_search": 4, "steps": 8,
                                                       "map_size": 256}),
             (builtin_scenes.build("shafts", 32, 24), {"edges": "traced", "pcf": 0, "map_size": 256}),
             (spot_shafts(), {"stepping": "shadow", "edges": "traced", "edge_search": 3, "map_size": 256}),
             (builtin_scenes.build("smoke_occluded", 32, 32), {"steps": 32, "light_steps": 8, "edges": "traced",
                                                               "edge_search": 3, "map_size": 256}),
             (two_lights(), {"edges": "traced", "edge_search": 3, "steps": 12, "map_size": 256}),
             (builtin_scenes.build("shafts", 32, 24), {"edges": "boxes", "steps": 4, "map_size": 256}),
             (two_lights(), {"edges": "boxes", "edge_search": 3, "steps": 8, "map_size": 256})]
    for scene, p in cases:
        cpu = pipeline.render(scene, "shadowmap", "cpu", p)
        g = pipeline.render(scene, "shadowmap", "gpu", p)
        assert g.device == "gpu", g.warnings
        mask = cpu.image[..., 3] > 1e-4
        assert mask.sum() > 50 and cpu.image[..., :3].mean() > 0, scene.name
        assert rel_rmse(g.image, cpu.image, mask) < 5e-3, (scene.name, p)


def test_gpu_long_marches_are_split_into_passes(gpu):
    from participating_media.gpu_shaders import shadowmap as family
    from participating_media.operators import pipeline

    # the light march, and the edge search (V at a step's start looked up again in the next pass)
    for scene, p, tol in ((builtin_scenes.build("smoke", 12, 12), {"steps": 512, "light_steps": 64, "pcf": 2}, 1e-3),
                          (builtin_scenes.build("shafts", 12, 9),
                           {"steps": 600, "edges": "traced", "edge_search": 3, "map_size": 256}, 2e-3)):
        assert family.samples_per_pass(scene, methods.get("shadowmap").params(p)) < p["steps"]
        cpu = pipeline.render(scene, "shadowmap", "cpu", p)
        g = pipeline.render(scene, "shadowmap", "gpu", p)
        assert g.device == "gpu"
        mask = cpu.image[..., 3] > 1e-4
        assert rel_rmse(g.image, cpu.image, mask) < tol, scene.name
