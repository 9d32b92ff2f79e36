"""``slicing`` (core/methods/slicing.py, gpu_shaders/slicing.py) and the slice geometry of
core/numerics/slices.py: polygons, opacity correction, the orbit ratio, convergence to
single_reference, the GPU against numpy."""

import dataclasses
import itertools

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.methods import run_numpy
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.numerics import slices


def test_slice_polygons_are_convex_3_to_6_gons_on_the_plane_inside_the_box():
    rng = np.random.default_rng(3)
    lo, hi = np.array([-1.0, -0.5, 0.0]), np.array([2.0, 1.0, 0.7])
    seen = set()
    for _ in range(300):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        origin = rng.normal(size=3)
        z0, z1 = slices.depth_range(lo, hi, n, origin)
        z = rng.uniform(z0, z1)
        p = slices.slice_polygon(lo, hi, n, origin, z)
        assert 3 <= len(p) <= 6
        seen.add(len(p))
        assert np.allclose((p - origin) @ n, z, atol=1e-9)
        assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
        # convex and ordered: every turn has the same sign about n
        e = np.roll(p, -1, axis=0) - p
        turns = np.cross(e, np.roll(e, -1, axis=0)) @ n
        assert np.all(turns > -1e-12)
    assert seen == {3, 4, 5, 6}
    assert len(slices.slice_polygon(lo, hi, (0, 0, 1), (0, 0, 0), 5.0)) == 0


def test_slice_depths_are_interval_midpoints_clipped_at_near():
    lo, hi = np.zeros(3), np.ones(3)
    z, d = slices.slice_depths(lo, hi, (0, 0, 1), (0, 0, -1), 4)
    assert d == pytest.approx(0.25) and np.allclose(z, [1.125, 1.375, 1.625, 1.875])
    z, d = slices.slice_depths(lo, hi, (0, 0, 1), (0, 0, 0.5), 2, near=0.1)  # eye inside the box
    assert d == pytest.approx(0.2) and np.allclose(z, [0.2, 0.4])


def test_opacity_correction_is_the_exponential_at_the_crossed_spacing():
    sigma, d0 = 3.0, 0.05
    a0 = 1.0 - np.exp(-sigma * d0)
    for spacing in (0.01, 0.05, 0.2):
        assert slices.corrected_opacity(a0, spacing, d0) == pytest.approx(1.0 - np.exp(-sigma * spacing))


def _orbit(base, azimuths, elevation_deg=15.0, radius=3.6):
    lo, hi = base.bounds()
    c = 0.5 * (lo + hi)
    el = np.radians(elevation_deg)
    for az in azimuths:
        a = np.radians(az)
        eye = c + radius * np.array([np.cos(el) * np.sin(a), -np.cos(el) * np.cos(a), np.sin(el)])
        cam = Camera.look_at(eye, c, base.camera.fov_x, base.camera.width, base.camera.height)
        yield az, dataclasses.replace(base, camera=cam)


def test_orbit_ratio_to_single_reference_is_flat_with_opacity_correction_and_drifts_without():
    """The mean brightness changes about 2x over the orbit; slicing/single_reference stays
    within 2% of its mean with the correction (measured: 0.05%), and drifts without it
    (the slice spacing the opacities assume is the box diagonal's, 2-20% too opaque)."""
    base = builtin_scenes.build("smoke", 20, 20)
    ref, sl = methods.get("single_reference"), methods.get("slicing")
    bright, on, off = [], [], []
    for _, sc in _orbit(base, range(0, 360, 45)):
        r = run_numpy(ref, sc, ref.params())[0][..., :3].mean()
        bright.append(r)
        on.append(run_numpy(sl, sc, sl.params({"slices": 64}))[0][..., :3].mean() / r)
        off.append(run_numpy(sl, sc, sl.params({"slices": 64, "opacity_correction": False}))[0][..., :3].mean() / r)
    on, off = np.array(on), np.array(off)
    print("brightness", np.round(bright, 5), "ratio on", np.round(on, 4), "off", np.round(off, 4))
    assert max(bright) / min(bright) > 1.6
    assert np.max(np.abs(on / on.mean() - 1.0)) < 0.02
    assert np.max(np.abs(off / off.mean() - 1.0)) > 0.05


def test_slicing_converges_to_single_reference_on_smoke():
    sc = builtin_scenes.build("smoke", 24, 24)
    ref = run_numpy(methods.get("single_reference"), sc, methods.get("single_reference").params())[0]
    sl = methods.get("slicing")
    errs = [rel_rmse(run_numpy(sl, sc, sl.params({"slices": n}))[0], ref) for n in (8, 16, 32, 64, 256)]
    print("slicing error against single_reference at 8..256 slices:", np.round(errs, 5))
    assert all(b < a for a, b in itertools.pairwise(errs))
    assert errs[-1] <= 0.02


def test_bad_slice_count_is_one_line():
    with pytest.raises(InputError, match=r"slicing.slices takes int in \[1, 8192\], got 0"):
        methods.get("slicing").params({"slices": 0})


def test_thin_medium_is_flagged_and_claimed_cases_are_near_the_reference():
    cases = {c.label: c for c in methods.get("slicing").stability()}
    assert not cases["very thin medium (4 cm), slices=32"].inside_range
    assert cases["very thin medium (4 cm), slices=512"].inside_range
    assert cases["camera inside the medium"].inside_range


@pytest.mark.parametrize("scene,params", [("smoke_occluded", {"slices": 48}), ("fog_point", {"slices": 48}),
                                          ("smoke", {"slices": 48, "shading": "emission"}),
                                          ("smoke", {"slices": 48, "opacity_correction": False})])
def test_gpu_matches_numpy(gpu, scene, params):
    from participating_media.operators import pipeline

    sc = builtin_scenes.build(scene, 24, 18 if scene == "fog_point" else 24)
    cpu = pipeline.render(sc, "slicing", "cpu", params)
    gpu_ = pipeline.render(sc, "slicing", "gpu", params)
    assert cpu.device == "cpu" and gpu_.device == "gpu"
    err = rel_rmse(gpu_.image, cpu.image, cpu.image[..., 3] > 1e-4)
    assert err < 1e-3, err


def test_gpu_matches_numpy_on_a_crop(gpu):
    from participating_media.operators import pipeline

    sc = builtin_scenes.build("smoke", 24, 24)
    crop = dataclasses.replace(sc, camera=sc.camera.crop(5, 7, 12, 10))
    full = pipeline.render(sc, "slicing", "cpu", {"slices": 32}).image
    g = pipeline.render(crop, "slicing", "gpu", {"slices": 32})
    assert g.device == "gpu"
    assert rel_rmse(g.image, full[7:17, 5:17]) < 1e-3
