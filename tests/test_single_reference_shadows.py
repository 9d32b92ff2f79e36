"""single_reference integrates the meshes' shadows over each midpoint cell (lit_cells):
the lit length of a cell against brute-force visibility sampling, for a sun and for a
point light's equiangular cells, and the fast path against the old one (visibility sampled
at the midpoints, first order across shadow edges) on smoke_occluded."""

import numpy as np
import pytest
from participating_media.core import methods
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import PointLight
from participating_media.core.model.scene import Scene
from participating_media.core.numerics.marching import occluded
from participating_media.core.references import single_reference as SR


def medium_rays(scene):
    """Camera rays (o, d, t0, t1) that cross the media's bounds."""
    o, d = scene.camera.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t0, t1 = scene.medium_interval(o, d, t_far=scene.opaque_hit(o, d)[0])
    keep = t1 > t0
    return o[keep], d[keep], t0[keep], t1[keep]


def lit(scene, light, x):
    """Whether the light reaches points x (N, 3): a shadow ray per point."""
    to_light, dist, _ = light.incident(x)
    return ~occluded(scene, x, np.ascontiguousarray(to_light, float), np.asarray(dist, float))


def brute_lit(scene, light, o, d, cells, per_cell=1000):
    """Lit length and lit centre of every cell from per_cell uniform visibility samples."""
    R, _ = cells.mid.shape
    f = (np.arange(per_cell) + 0.5) / per_cell
    u = cells.edges[:, :-1, None] + f * cells.du[:, :, None]  # (R, n, per_cell)
    rows = np.broadcast_to(np.arange(R)[:, None, None], u.shape).ravel()
    x = o[rows] + cells.t(u.ravel(), rows)[:, None] * d[rows]
    v = lit(scene, light, x).reshape(u.shape)
    length = v.mean(axis=-1) * cells.du
    with np.errstate(invalid="ignore"):
        centre = (v * u).sum(axis=-1) / v.sum(axis=-1)
    return length, centre


def check_cells(scene, light, n):
    o, d, t0, t1 = medium_rays(scene)
    cells = SR._Cells(o, d, t0, t1, light, n)
    length, centre = SR.lit_cells(scene, o, d, light, cells)
    ref_len, ref_centre = brute_lit(scene, light, o, d, cells)
    du = np.broadcast_to(cells.du, length.shape)
    partial = (ref_len > 0.01 * du) & (ref_len < 0.99 * du)
    assert partial.sum() >= 5, "the test rays must cross shadow edges"
    np.testing.assert_allclose(length / du, ref_len / du, atol=2e-3)
    lit = ref_len > 0.01 * du
    np.testing.assert_allclose(((centre - ref_centre) / du)[lit], 0.0, atol=3e-3)
    # every weight lies in [0, du] and the samples stay inside their cells (sorted along the ray)
    assert np.all((length >= 0) & (length <= du * (1 + 1e-12)))
    assert np.all((centre >= cells.edges[:, :-1] - 1e-12) & (centre <= cells.edges[:, 1:] + 1e-12))


@pytest.mark.parametrize("name, size", [("smoke_occluded", (10, 10)), ("shafts", (8, 6))])
def test_lit_cells_match_brute_force_visibility_for_a_sun(name, size):
    """One oriented plate (overlapping intervals of its triangles), and shafts' slats
    (several disjoint shadows on one ray)."""
    scene = builtin_scenes.build(name, *size)
    check_cells(scene, scene.lights[0], 8)


def test_lit_cells_match_brute_force_visibility_for_a_point_light():
    base = builtin_scenes.build("smoke_occluded", 10, 10)
    sun = base.lights[0]
    lamp = PointLight(np.array([0.0, 0.0, 1.5]) - 4.0 * np.asarray(sun.direction), (50.0, 50.0, 50.0))
    scene = Scene(base.camera, (lamp,), base.media, base.meshes)
    check_cells(scene, lamp, 8)


def test_exact_shadows_agree_with_the_midpoint_path_and_converge_sooner():
    """The fast path converged (render) against the old path (visibility at the midpoints)
    at 8x the steps: within twice the tolerance; at the same steps the fast path is closer."""
    scene = builtin_scenes.build("smoke_occluded", 16, 16)
    spec = methods.get("single_reference")
    img, info = methods.run_numpy(spec, scene, spec.params({}))
    n, m = info["steps"], info["light_steps"]
    old_fine, _ = SR.radiance(scene, 8 * n, 4 * m, exact_shadows=False)
    old_same, _ = SR.radiance(scene, n, m, exact_shadows=False)
    err_new = SR.rel_change(img[..., :3], old_fine)
    err_old = SR.rel_change(old_same, old_fine)
    assert n <= 128, info
    assert err_new < 0.004, (err_new, info)
    assert err_new < 0.5 * err_old, (err_new, err_old)
    # scenes without meshes take the old path unchanged
    free = Scene(scene.camera, scene.lights, scene.media)
    a, _ = SR.radiance(free, 16, 8)
    b, _ = SR.radiance(free, 16, 8, exact_shadows=False)
    np.testing.assert_array_equal(a, b)
