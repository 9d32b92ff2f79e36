"""Billboards with soft particles: the splatting core (core/numerics/billboards.py), the GPU
pass (gpu_shaders/billboard_pass.py) and the ``billboards`` method (a medium as billboards)."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core.errors import InputError
from participating_media.core.methods import billboards as method
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.model.geometry import Mesh
from participating_media.core.model.lights import SunLight
from participating_media.core.model.media import BoxDensity, Medium
from participating_media.core.model.scene import Scene
from participating_media.core.numerics import billboards as B
from participating_media.operators import pipeline


def flat_sheet(alpha=1.0, size=8):
    """A one-tile sheet of constant premultiplied (alpha, alpha, alpha, alpha)."""
    return B.single_sprite(np.full((size, size), alpha))


def random_billboards(cam, n, rng, opacity=None, sheet_count=1):
    return B.Billboards.facing(cam, rng.uniform([-1, -1, 0], [1, 1, 2], (n, 3)), rng.uniform(0.05, 0.4, n),
                               rng.uniform(0, 1, (n, 3)), rng.uniform(0.2, 1.0, n) if opacity is None else opacity,
                               rng.integers(0, sheet_count, n))


def random_camera(rng, w=40, h=30):
    eye = rng.normal(size=3)
    eye = 4.0 * eye / np.linalg.norm(eye) + [0, 0, 1]
    return Camera.look_at(eye, rng.uniform(-0.3, 0.3, 3) + [0, 0, 1], np.radians(rng.uniform(30, 70)), w, h)


# --------------------------------------------------------------------------- draw order

def test_draw_order_is_back_to_front_for_random_cameras():
    rng = np.random.default_rng(3)
    for _ in range(20):
        cam = random_camera(rng)
        bb = random_billboards(cam, 200, rng)
        idx = B.draw_order(cam, bb)
        _, fwd = B.view_frame(cam)
        z = (bb.position[idx] - cam.position) @ fwd
        assert len(idx) > 150 and np.all(np.diff(z) <= 0)


def test_opaque_billboards_show_the_nearest_one_for_random_cameras():
    """With opaque sprites, each pixel is the colour of the nearest billboard covering it
    (found by brute force): the splat composites back to front."""
    rng = np.random.default_rng(5)
    sheet = flat_sheet(1.0)
    for _ in range(5):
        cam = random_camera(rng, 32, 24)
        bb = random_billboards(cam, 60, rng, opacity=np.ones(60))
        img = B.splat(cam, bb, sheet, soft="none")
        o, fwd = B.view_frame(cam)
        _, d = cam.rays()
        d = d / (d @ fwd)[..., None]  # view depth as the ray parameter
        best = np.full(d.shape[:2], np.inf)
        want = np.zeros(d.shape[:2] + (3,))
        for k in B.draw_order(cam, bb):
            z = (bb.position[k] - o) @ fwd
            rel = o + z * d - bb.position[k]
            u = rel @ bb.axis_u[k] / (bb.axis_u[k] @ bb.axis_u[k])
            v = rel @ bb.axis_v[k] / (bb.axis_v[k] @ bb.axis_v[k])
            hit = (np.abs(u) < 1) & (np.abs(v) < 1) & (z < best)
            best[hit] = z
            want[hit] = bb.color[k]
        covered = np.isfinite(best)
        assert covered.sum() > 50
        assert np.allclose(img[covered, :3], want[covered], atol=1e-5)
        assert np.allclose(img[covered, 3], 1.0)


def test_gpu_draws_in_the_same_order(gpu):
    from participating_media.gpu_shaders import billboard_pass

    rng = np.random.default_rng(8)
    sheet = flat_sheet(1.0)
    for _ in range(3):
        cam = random_camera(rng, 48, 36)
        bb = random_billboards(cam, 300, rng, opacity=np.ones(300))
        cpu = B.splat(cam, bb, sheet, soft="none")
        gpu_img = billboard_pass.render(cam, bb, sheet, soft="none")
        # opaque sprites: any order mistake shows another billboard's colour in whole pixels
        wrong = np.abs(cpu - gpu_img).max(axis=-1) > 1e-4
        assert wrong.mean() < 0.01, wrong.mean()  # edge texels only (sub-pixel snapping)


# --------------------------------------------------------------------------- soft particles

def tilted_ground_scene(w=64, h=48):
    """A camera looking along +y at a ground plane rising toward the back, and a unit
    billboard standing at y = 0 that the plane cuts through."""
    cam = Camera.look_at((0, -4, 0.0), (0, 0, 0.0), np.radians(40), w, h)
    ground = Mesh(np.array([[-5, -3, -1.5], [5, -3, -1.5], [5, 3, 1.5], [-5, 3, 1.5]], float),
                  np.array([[0, 1, 2], [0, 2, 3]]), np.array([0.5, 0.5, 0.5]), "ground")
    med = Medium(BoxDensity(np.array([-1, -1, -1.0]), np.array([1, 1, 1.0]), 1.0), 0.5, 0.5)
    return Scene(cam, (SunLight((0, 0, -1), 1.0),), (med,), (ground,))


def intersection_alpha(scene, soft, render):
    cam = scene.camera
    bb = B.Billboards.facing(cam, [(0, 0, 0)], 0.9, (1, 1, 1), 0.8, 0)
    depth, _ = method.backdrop(scene)
    img = render(cam, bb, flat_sheet(1.0), depth, soft)
    cover = render(cam, bb, flat_sheet(1.0), None, "none")[..., 3] > 0
    return img[..., 3], cover


def numpy_render(cam, bb, sheet, depth, soft):
    return B.splat(cam, bb, sheet, depth, soft=soft, scale=1.0)


def largest_vertical_jump(alpha, cover):
    """The largest alpha step between vertically adjacent pixels both on the billboard
    (its own edges are not the intersection)."""
    both = cover[1:] & cover[:-1]
    return float(np.abs(np.diff(alpha, axis=0))[both].max())


@pytest.mark.parametrize("soft", ["linear", "contrast"])
def test_alpha_is_continuous_across_a_surface_with_soft_particles(soft):
    scene = tilted_ground_scene()
    alpha, cover = intersection_alpha(scene, soft, numpy_render)
    hard, _ = intersection_alpha(scene, "none", numpy_render)
    # the plane cuts the billboard: part of it is hidden, part visible
    assert (hard > 0.79).sum() > 100 and ((hard == 0) & (np.abs(np.diff(hard, axis=0, prepend=0)) > 0)).any()
    assert largest_vertical_jump(hard, cover) > 0.75  # without soft particles: a hard edge of the full opacity
    # with them alpha fades to 0 at the intersection line: no step much above a ramp's slope
    assert largest_vertical_jump(alpha, cover) < 0.2
    assert alpha.max() > 0.7  # and it is not just faded away everywhere


def test_soft_particles_on_the_gpu_match_numpy(gpu):
    from participating_media.gpu_shaders import billboard_pass

    scene = tilted_ground_scene()
    cam = scene.camera
    rng = np.random.default_rng(2)
    bb = B.Billboards.facing(cam, rng.uniform([-1, -0.5, -1], [1, 0.5, 1], (80, 3)), rng.uniform(0.1, 0.6, 80),
                             rng.uniform(0, 1, (80, 3)), rng.uniform(0.3, 1, 80), 0)
    depth, _ = method.backdrop(scene)
    for soft in ("none", "linear", "contrast"):
        cpu = B.splat(cam, bb, method.SPRITE, depth, soft=soft, scale=2.0, power=2.5)
        got = billboard_pass.render(cam, bb, method.SPRITE, scene.meshes, soft=soft, scale=2.0, power=2.5)
        assert rel_rmse(got, cpu, cpu[..., 3] > 1e-4) < 0.01, soft


def test_contrast_curve_is_lorachs():
    d = np.linspace(0, 1, 11)
    f = B.soft_factor(d, "contrast", 1.0, 2.0)
    assert f[0] == 0 and f[-1] == 1 and f[5] == pytest.approx(0.5)
    assert f[2] == pytest.approx(0.5 * 0.4**2) and f[8] == pytest.approx(1 - 0.5 * 0.4**2)
    assert np.array_equal(B.soft_factor(d - 0.5, "none", 1.0, 2.0), (d > 0.5).astype(float))


# --------------------------------------------------------------------------- a medium as billboards

def test_billboards_reproduce_the_optical_depth_of_a_box():
    """A homogeneous cube seen along a lattice axis: alpha = 1 - exp(-sigma_t L) inside."""
    med = Medium(BoxDensity(np.array([-1, -1, -1.0]), np.array([1, 1, 1.0]), 1.0), 0.4, 0.3)
    cam = Camera.look_at((0, -30, 0), (0, 0, 0), np.radians(3), 24, 24)
    scene = Scene(cam, (SunLight((0, 0, -1), 1.0),), (med,))
    r = pipeline.render(scene, "billboards", "cpu", {"cells": 16})
    centre = r.image[6:18, 6:18, 3]
    assert centre == pytest.approx(1 - np.exp(-0.7 * 2.0), rel=0.03)


def test_self_shadowing_darkens_the_far_side():
    """Lit from +x, the billboards on the -x side of a dense cube are darker."""
    med = Medium(BoxDensity(np.array([-1, -1, -1.0]), np.array([1, 1, 1.0]), 1.0), 2.0, 0.0)
    cam = Camera.look_at((0, -6, 0), (0, 0, 0), np.radians(30), 32, 32)
    scene = Scene(cam, (SunLight((-1, 0, 0), 1.0),), (med,))
    img = pipeline.render(scene, "billboards", "cpu", {"cells": 8}).image
    assert img[16, 20, 0] > 3 * img[16, 11, 0] > 0


def test_billboards_gpu_matches_numpy_on_smoke(gpu):
    s = builtin_scenes.build("smoke", 40, 40)
    cpu = pipeline.render(s, "billboards", "cpu", {"cells": 16})
    got = pipeline.render(s, "billboards", "gpu", {"cells": 16})
    assert cpu.device == "cpu" and got.device == "gpu", got.warnings
    assert rel_rmse(got.image, cpu.image, cpu.image[..., 3] > 1e-4) < 0.01


def test_billboards_converge_to_single_reference_on_smoke():
    s = builtin_scenes.build("smoke", 24, 24)
    ref = pipeline.render(s, "single_reference", "cpu", {}).image
    m = ref[..., 3] > 1e-3
    errs = [rel_rmse(pipeline.render(s, "billboards", "cpu", {"cells": c}).image, ref, m) for c in (8, 24)]
    assert errs[1] < 0.08 and errs[1] < 0.6 * errs[0], errs


# --------------------------------------------------------------------------- particle systems

def test_a_particle_system_animates_over_frames_seeded():
    ps = B.ParticleSystem.emit(500, seed=4, lo=(-1, -1, 0), hi=(1, 1, 1), speed=0.5, lifetime=(1.0, 3.0),
                               size=(0.05, 0.2), sprites=16)
    again = B.ParticleSystem.emit(500, seed=4, lo=(-1, -1, 0), hi=(1, 1, 1), speed=0.5, lifetime=(1.0, 3.0),
                                  size=(0.05, 0.2), sprites=16)
    assert np.array_equal(ps.position, again.position) and np.array_equal(ps.velocity, again.velocity)
    a, b = ps.state(1.0), ps.state(1.25)
    alive = a.alive & b.alive
    assert alive.sum() > 50
    assert np.allclose(b.position[alive] - a.position[alive], 0.25 * ps.velocity[alive])
    assert np.all(a.opacity[~a.alive] == 0) and np.all((a.opacity >= 0) & (a.opacity <= 1))
    assert not np.array_equal(ps.state(0.0).alive, ps.state(5.0).alive)


# --------------------------------------------------------------------------- stability

def test_zero_size_and_transparent_billboards_draw_nothing():
    cam = Camera.look_at((0, -4, 0), (0, 0, 0), np.radians(40), 24, 24)
    zero = B.Billboards.facing(cam, [(0, 0, 0)], 0.0, (1, 1, 1), 1.0)
    clear = B.Billboards.facing(cam, [(0, 0, 0)], 0.5, (1, 1, 1), 0.0)
    assert len(B.draw_order(cam, zero)) == 0
    assert not B.splat(cam, zero, flat_sheet()).any()
    assert not B.splat(cam, clear, flat_sheet()).any()
    assert not B.splat(cam, B.Billboards.facing(cam, [(0, 0, 0)], 0.5, (1, 1, 1), 1.0), flat_sheet(0.0)).any()


def test_bad_billboards_are_refused_with_one_line():
    cam = Camera.look_at((0, -4, 0), (0, 0, 0), np.radians(40), 8, 8)
    with pytest.raises(InputError, match="opacity must be finite and >= 0"):
        B.Billboards.facing(cam, [(0, 0, 0)], 0.5, (1, 1, 1), -1.0)
    with pytest.raises(InputError, match="position must be finite"):
        B.Billboards.facing(cam, [(0, np.nan, 0)], 0.5, (1, 1, 1), 1.0)
    with pytest.raises(InputError, match=r"sprite indices must be in \[0, 0\]"):
        B.splat(cam, B.Billboards.facing(cam, [(0, 0, 0)], 0.5, (1, 1, 1), 1.0, 3), flat_sheet())


def test_camera_inside_the_billboards_stays_finite():
    rng = np.random.default_rng(1)
    cam = Camera.look_at((0, 0, 1), (0, 1, 1), np.radians(60), 24, 24)
    bb = random_billboards(cam, 2000, rng)
    img = B.splat(cam, bb, method.SPRITE)
    assert np.isfinite(img).all() and img[..., 3].max() <= 1.0 + 1e-6 and img[..., 3].max() > 0.5


def test_a_hundred_thousand_overlapping_billboards_on_the_gpu(gpu):
    from participating_media.gpu_shaders import billboard_pass

    rng = np.random.default_rng(9)
    cam = Camera.look_at((0, -4, 1), (0, 0, 1), np.radians(40), 64, 64)
    bb = random_billboards(cam, 100_000, rng, opacity=rng.uniform(0, 0.05, 100_000))
    img = billboard_pass.render(cam, bb, method.SPRITE)
    assert np.isfinite(img).all() and 0.99 < img[32, 32, 3] <= 1.0 + 1e-5
