"""Light propagation volumes (issue 16): SH maths, flux conservation, clamping, leaking
through a thin wall with and without the geometry volume, the method on ``room``."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.model import builtin_scenes
from participating_media.core.numerics import lpv_propagation as lpv
from participating_media.core.numerics import rsm, sh

N = 32


def rectangle_solid_angle(a: float, b: float, d: float) -> float:
    """Solid angle of a 2a x 2b rectangle centred d in front of the eye."""
    return 4.0 * np.arcsin(a * b / np.sqrt((a * a + d * d) * (b * b + d * d)))


def test_face_solid_angles_are_the_exact_ones():
    assert sh.FACE_OPPOSITE == pytest.approx(0.4006696846, abs=1e-10)
    assert sh.FACE_SIDE == pytest.approx(0.4234313544, abs=1e-10)
    assert sh.FACE_OPPOSITE == pytest.approx(rectangle_solid_angle(0.5, 0.5, 1.5), rel=1e-12)
    # a side face (x in [0.5, 1.5], z in [-0.5, 0.5] at y = 0.5): the strip [0, 1.5] minus [0, 0.5]
    side = 0.5 * (rectangle_solid_angle(1.5, 0.5, 0.5) - rectangle_solid_angle(0.5, 0.5, 0.5))
    assert sh.FACE_SIDE == pytest.approx(side, rel=1e-9)


def test_sh_lobe_integrals_and_irradiance():
    rng = np.random.default_rng(1)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    lobe = sh.cosine_lobe(n)[:, None]
    assert sh.integral(lobe)[0] == pytest.approx(np.pi, rel=1e-12)
    # constant radiance 1 from every direction: irradiance pi on any surface
    const = np.zeros((4, 1))
    const[0, 0] = np.sqrt(4 * np.pi)
    assert sh.irradiance(const, n)[0] == pytest.approx(np.pi, rel=1e-12)
    # the lobe evaluates to 1/4 + cos/2 (its 2-band truncation)
    w = rng.normal(size=3)
    w /= np.linalg.norm(w)
    assert sh.evaluate(lobe, w)[0] == pytest.approx(0.25 + 0.5 * n @ w, abs=1e-6)


def point_source(direction=None) -> np.ndarray:
    g = np.zeros((N, N, N, 4, 1))
    if direction is None:  # isotropic, unit flux
        g[N // 2, N // 2, N // 2, 0, 0] = 1.0 / np.sqrt(4 * np.pi)
    else:  # a surfel's clamped cosine lobe, unit flux
        g[N // 2, N // 2, N // 2, :, 0] = sh.cosine_lobe(np.asarray(direction, float)) / np.pi
    return g


@pytest.mark.parametrize("direction", [None, (0.0, 0.0, 1.0), (0.6, 0.0, 0.8)])
def test_unclamped_propagation_conserves_flux(direction):
    """Empty space, no clamp: each iteration's light carries the flux of the one before
    it through the closed surface of the cells it moves into, within 5%."""
    g = point_source(direction)
    log = []
    lpv.propagate(g, 8, clamp=False, flux_log=log)
    flux = [lpv.total_flux(g)[0]] + [f[0] for f in log]
    ratios = np.array(flux[1:]) / np.array(flux[:-1])
    assert np.all(np.abs(ratios - 1.0) < 0.05), ratios


def test_clamping_adds_flux_to_a_cosine_lobe():
    """Clamping the negative part of a 2-band cosine lobe adds flux on its first step
    (issue: about +14%); measured here, printed for the report."""
    g = point_source((0.0, 0.0, 1.0))
    log = []
    lpv.propagate(g, 4, clamp=True, flux_log=log)
    gain = log[0][0] / lpv.total_flux(g)[0] - 1.0
    print(f"clamping: first iteration {100 * gain:+.1f}% flux, then "
          + ", ".join(f"{100 * (b[0] / a[0] - 1):+.2f}%" for a, b in itertools.pairwise(log)))
    assert 0.10 < gain < 0.18


def wall_leak(with_gv: bool) -> float:
    """Fraction of a lobe's propagated flux found beyond a wall 1/10 of a cell thick
    (the plane x = 12.45 cells) after 16 iterations, the source 4 cells before it."""
    grid = lpv.LPVGrid(np.zeros(3), 1.0, N)
    g = np.zeros((N, N, N, 4, 1))
    g[8, N // 2, N // 2, :, 0] = sh.cosine_lobe(np.array([1.0, 0.0, 0.0])) / np.pi
    gv = None
    if with_gv:
        ys, zs = np.meshgrid(np.arange(N + 1), np.arange(N + 1), indexing="ij")
        p = np.stack([np.full(ys.size, 12.45), ys.ravel(), zs.ravel()], -1).astype(float)
        normal = np.tile([-1.0, 0.0, 0.0], (len(p), 1))  # facing the source
        gv = lpv.geometry_volume(grid, p, normal, np.ones(len(p)))
    acc = lpv.propagate(g, 16, gv=gv) - g
    beyond = lpv.total_flux(acc[13:])[0]
    return beyond / lpv.total_flux(acc)[0]


def test_geometry_volume_reduces_leaking_through_a_thin_wall():
    leak_open, leak_gv = wall_leak(False), wall_leak(True)
    print(f"leaking beyond a 0.1-cell wall: {100 * leak_open:.1f}% of the propagated flux without the geometry "
          f"volume, {100 * leak_gv:.1f}% with it")
    assert leak_gv < 0.5 * leak_open


def test_injection_offsets_half_a_cell_along_the_normal():
    grid = lpv.LPVGrid(np.zeros(3), 1.0, 8)
    g = lpv.inject(grid, np.array([[3.9, 4.2, 4.2]]), np.array([[1.0, 0.0, 0.0]]), np.array([[2.0, 2.0, 2.0]]))
    assert g[4, 4, 4, 0, 0] > 0 and g[3, 4, 4, 0, 0] == 0
    assert lpv.total_flux(g) == pytest.approx([2.0] * 3, rel=1e-12)


def test_rsm_carries_the_sun_flux_into_the_room():
    """The window's beam: the RSM's reflected flux is the albedo times E times the window's
    area across the beam (within 10%: texel coverage of the window's outline; the thin fog
    is not applied by rsm.build)."""
    scene = builtin_scenes.build("room", 8, 6)
    sun = scene.lights[0]
    r = rsm.build(scene, sun, 256)
    inside = r.hit & np.all(np.abs(r.position[:, :2]) < 3.0, axis=1) & (r.position[:, 2] > -1e-6) \
        & (r.position[:, 2] < 3.0 - 1e-6)
    window_area = 2.0 * 1.2 * abs(sun.direction[1])  # the window (normal y) across the beam
    assert r.flux[inside].sum(axis=0) / (0.7 * sun.irradiance) == pytest.approx(window_area, rel=0.1)


def test_lpv_on_room_adds_indirect_light_to_shadowmap():
    scene = builtin_scenes.build("room", 16, 12)
    lp, sm = methods.get("lpv"), methods.get("shadowmap")
    p = lp.params({"steps": 16, "rsm_size": 64})
    img, _ = methods.run_numpy(lp, scene, p)
    direct, _ = methods.run_numpy(sm, scene, sm.params({"steps": 16}))
    assert np.all(np.isfinite(img))
    extra = img[..., :3] - direct[..., :3]
    assert extra.mean() > 0.05 * direct[..., :3].mean()
    assert extra.min() > -1e-4 * direct[..., :3].max()  # the direct part is shadowmap's, unchanged


def test_gpu_propagation_matches_numpy(gpu):
    """The compute-shader propagation against numpy's, step for step: clamped or not,
    with the geometry volume and the in-medium step (float32 against float64)."""
    from participating_media.gpu_shaders import lpv as gpu_lpv

    rng = np.random.default_rng(0)
    g = np.zeros((16, 16, 16, 4, 3))
    ix = rng.integers(0, 16, (60, 3))
    g[ix[:, 0], ix[:, 1], ix[:, 2]] = rng.random((60, 4, 3)) * np.array([1.0, 0.5, 0.5, 0.5])[:, None]
    gv = rng.random((17, 17, 17, 4)) * 0.2
    medium = (rng.random((16, 16, 16, 3)) * 0.5, rng.random((16, 16, 16, 3)), 0.3, 0.2)
    for clamp, occ, med in ((False, None, None), (True, gv, None), (False, gv, medium)):
        a = lpv.propagate(g, 6, occ, clamp, med)
        b = gpu_lpv.propagate(g, 6, occ, clamp, med)
        assert np.sqrt(np.mean((a - b) ** 2)) < 1e-5 * np.sqrt(np.mean(a**2)), (clamp, occ is None, med is None)


def test_gpu_batch_of_cascades_matches_numpy_one_by_one(gpu):
    """Three volumes stacked along z in one dispatch per iteration: each as numpy propagates
    it alone (no light crosses from one cascade's block into the next), with occlusion."""
    from participating_media.gpu_shaders import lpv as gpu_lpv

    rng = np.random.default_rng(2)
    items = []
    for k in range(3):
        g = np.zeros((12, 12, 12, 4, 3))
        g[:, :, (0, 11)] = rng.random((12, 12, 2, 4, 3))  # light at the blocks' z borders
        items.append((g, rng.random((13, 13, 13, 4)) * 0.2, None))
    got = gpu_lpv.propagate_many(items, 5)
    for (g, gv, _), b in zip(items, got):
        a = lpv.propagate(g, 5, gv)
        assert np.sqrt(np.mean((a - b) ** 2)) < 1e-5 * np.sqrt(np.mean(a**2))


def test_camera_side_injection_keeps_the_room_inside():
    """room: the sun lights 100+ W of the outside and about 5 W inside through the window;
    camera_side keeps the inside's surfels (those behind the boxes too) and drops the
    outside's but the window's sill and jambs (within the wall's 10 cm)."""
    from participating_media.core.methods import lpv as core_lpv

    scene = builtin_scenes.build("room", 16, 12)
    state, _ = core_lpv.prepare(scene, methods.get("lpv").params({"rsm_size": 96}))
    keep = core_lpv.camera_side(scene, state.position, state.normal, state.fitted.h)
    x, f = state.position, state.flux[:, 0]
    inside = np.all((x > [-3.001, -3.001, -0.001]) & (x < [3.001, 3.001, 3.001]), axis=1)
    in_wall = (x[:, 1] > 2.999) & (x[:, 1] < 3.101) & (np.abs(x[:, 0]) <= 1.001)  # the window's opening
    assert f[~inside].sum() > 10 * f[inside].sum()
    assert f[keep & inside].sum() == pytest.approx(f[inside].sum(), rel=0.02)
    assert f[keep & ~inside & ~in_wall].sum() < 0.01 * f[inside].sum()


def test_gpu_render_matches_numpy_on_room(gpu):
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("room", 24, 18)
    p = {"steps": 16, "rsm_size": 64, "map_size": 512}
    cpu = pipeline.render(scene, "lpv", "cpu", p)
    g = pipeline.render(scene, "lpv", "gpu", p)
    assert g.device == "gpu", g.warnings
    assert cpu.image[..., :3].mean() > 0
    assert rel_rmse(g.image, cpu.image) < 0.01


def test_camera_crossing_a_cascade_snap_makes_no_seam():
    """Three cascades follow the camera in whole cells: a camera 2 mm either side of the
    finest cascade's snapping boundary sees the same indirect light within 5%."""
    from dataclasses import replace

    from participating_media.core.methods import lpv as core_lpv

    spec = methods.get("lpv")
    scene = builtin_scenes.build("room", 16, 12)
    p = spec.params({"steps": 16, "rsm_size": 64, "iterations": 8, "cascades": 3})
    state, _ = core_lpv.prepare(scene, p)
    finest = core_lpv.cascade_grids(scene, state, p)[0].h

    def indirect(dx):
        m = scene.camera.to_world.copy()
        m[0, 3] = 0.5 * finest + dx  # the finest origin snaps at odd multiples of h/2
        s = replace(scene, camera=replace(scene.camera, to_world=m))
        vols = core_lpv.cascades(s, state, p)
        return vols[0].grid.origin, core_lpv.indirect_image(s, vols, p)

    (o_a, a), (o_b, b) = indirect(-1e-3), indirect(1e-3)
    assert o_b[0] - o_a[0] == pytest.approx(finest)  # it did snap
    assert a.mean() > 0
    print(f"cascade snap: indirect image changes by {100 * rel_rmse(b, a):.2f}% (relative RMSE)")
    assert rel_rmse(b, a) < 0.05


def test_gpu_rsm_matches_the_numpy_rsm(gpu):
    """The RSM rasterised on the GPU (gpu_shaders/rsm.py) against rsm.build's rays through
    the texel centres: the same texels hit, positions, normals and flux equal, on >= 99.5%
    of the texels (triangle edges through a texel centre may go either way)."""
    from participating_media.gpu_shaders import rsm as gpu_rsm

    scene = builtin_scenes.build("room", 8, 6)
    sun = scene.lights[0]
    for size in (64, 200):
        a, b = rsm.build(scene, sun, size), gpu_rsm.build(scene, sun, size)
        assert a.position.shape == b.position.shape and a.texel_area == pytest.approx(b.texel_area)
        pos_ok = np.linalg.norm(a.position - b.position, axis=1) <= 1e-4 * (1 + np.linalg.norm(a.position, axis=1))
        n_ok = np.abs(a.normal - b.normal).max(axis=1) < 1e-5
        f_ok = np.abs(a.flux - b.flux).max(axis=1) <= 1e-5 * (1 + np.abs(a.flux).max(axis=1))
        same = (a.hit == b.hit) & (~a.hit | (pos_ok & n_ok & f_ok))
        assert 0.3 < a.hit.mean() < 0.99  # walls, floor and the ground outside, some sky
        assert same.mean() >= 0.995, (size, same.mean())
        assert b.flux.sum(axis=0) == pytest.approx(a.flux.sum(axis=0), rel=0.01)


@pytest.mark.parametrize("extra", [{}, {"cascades": 3}])
def test_gpu_gather_matches_numpy(gpu, extra):
    """The indirect gather in lpv.glsl (LPV_GATHER) against core/methods/lpv.py
    indirect_image on the same propagated volumes: within 1% relative RMSE (float32)."""
    from participating_media.core.methods import lpv as core_lpv
    from participating_media.gpu_shaders import lpv as gpu_lpv

    scene = builtin_scenes.build("room", 20, 15)
    p = methods.get("lpv").params({"steps": 16, "rsm_size": 64, "offset": "blue", **extra})
    state, _ = core_lpv.prepare(scene, p)
    vols = core_lpv.cascades(scene, state, p)
    want = core_lpv.indirect_image(scene, vols, p)
    uploads, _ = gpu_lpv.prepare(scene, p)
    got = gpu_lpv.gather(scene, vols, p, uploads.shadow)
    assert want.mean() > 0 and want.shape == got.shape
    assert rel_rmse(got, want) < 0.01


def test_cell_size_sets_the_finest_cascade_and_memory_is_refused_first():
    """cell_size: cascades of cell_size 2^k centred on the camera, snapped to their cells; a
    tenth of the room's 10 cm walls renders finite; too much memory is refused by check and
    by the render before anything is allocated, in one line."""
    from participating_media.core.errors import InputError
    from participating_media.core.methods import lpv as core_lpv

    spec = methods.get("lpv")
    scene = builtin_scenes.build("room", 8, 6)
    p = spec.params({"cell_size": 0.01, "cells": 16, "cascades": 8, "iterations": 8, "steps": 8, "rsm_size": 32})
    assert core_lpv.check(scene, p) == []
    state, _ = core_lpv.prepare(scene, p)
    grids = core_lpv.cascade_grids(scene, state, p)
    assert [g.h for g in grids] == pytest.approx([0.01 * 2**k for k in range(8)])
    for g in grids:
        assert np.allclose(np.round(g.origin / g.h), g.origin / g.h, atol=1e-6)
        assert np.all(np.abs(g.origin + 0.5 * g.n * g.h - scene.camera.position) <= g.h)
    img, info = methods.run_numpy(spec, scene, p)
    assert np.all(np.isfinite(img)) and info["cell_sizes"][0] == pytest.approx(0.01)
    few = spec.params({"cell_size": 0.01, "cells": 16, "cascades": 4})
    assert any("coarsest cascade" in w for w in core_lpv.check(scene, few))
    big = spec.params({"cells": 96, "cascades": 8})
    for call in (lambda: core_lpv.check(scene, big), lambda: core_lpv.cascades(scene, state, big)):
        with pytest.raises(InputError, match=r"need about 5\.\d GiB") as err:
            call()
        assert "\n" not in str(err.value)


def test_gpu_camera_side_matches_numpy(gpu):
    """camera_side in lpv.glsl (LPV_CAMERA_SIDE) against numpy's on room's RSM surfels: the
    same surfels kept (>= 99.5%; rays grazing an edge may go either way), the same flux."""
    from participating_media.core.methods import lpv as core_lpv
    from participating_media.gpu_shaders import lpv as gpu_lpv

    scene = builtin_scenes.build("room", 16, 12)
    state, _ = core_lpv.prepare(scene, methods.get("lpv").params({"rsm_size": 96}))
    a = core_lpv.camera_side(scene, state.position, state.normal, state.fitted.h)
    b = gpu_lpv.camera_side(scene, state.position, state.normal, state.fitted.h)
    assert 0.01 < a.mean() < 0.5  # the inside's surfels out of the sunlit outside's
    assert (a == b).mean() >= 0.995
    f = state.flux[:, 0]
    assert f[b].sum() == pytest.approx(f[a].sum(), rel=0.01)


def test_gpu_depth_buffer_matches_numpy(gpu):
    """The camera's depth buffer rasterised (gpu_shaders/rsm.py depth_surfels) against
    numpy's rays through the same pixel centres: the same pixels hit (>= 99.5%), and the
    geometry volume they make within 1% relative RMSE."""
    from participating_media.core.methods import lpv as core_lpv
    from participating_media.gpu_shaders import rsm as gpu_rsm

    scene = builtin_scenes.build("room", 16, 12)
    a, b = core_lpv.depth_surfels(scene), gpu_rsm.depth_surfels(scene)
    pixels = core_lpv.DEPTH_WIDTH * 48
    assert len(a[0]) > 0.9 * pixels  # the closed room: nearly every pixel hits
    assert abs(len(a[0]) - len(b[0])) <= 0.005 * pixels
    grid = lpv.LPVGrid.around(*core_lpv.scene_box(scene), 16)
    ga, gb = lpv.geometry_volume(grid, *a), lpv.geometry_volume(grid, *b)
    assert rel_rmse(gb, ga) < 0.01
