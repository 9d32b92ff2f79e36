"""Wang's billboard clouds (core/methods/wang.py): the procedural sheet, the filling, the
artistic shading, the locked facing, one back-to-front order across clouds, impostors, and
the GPU family against numpy."""

import math

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core.errors import InputError
from participating_media.core.methods import wang
from participating_media.core.model.camera import Camera
from participating_media.core.model.sprites import sprite_sheet
from participating_media.core.numerics import billboards as B
from participating_media.operators import pipeline


def field_scene(n=4, seed=3, w=48, h=32, eye=(0.0, -26.0, 4.0), fov=60):
    """n random boxes seen from ``eye``, looking at their mean centre."""
    boxes = wang.random_boxes(n, seed)
    target = np.mean([0.5 * (lo + hi) for lo, hi in boxes], axis=0)
    cam = Camera.look_at(np.asarray(eye) + [target[0], 0, 0], target, np.radians(fov), w, h)
    return wang.boxes_scene(boxes, cam)


def test_the_sheet_is_sixteen_distinct_puffs_transparent_at_their_rims():
    sheet = sprite_sheet(32)
    assert sheet.tiles == (4, 4) and sheet.pixels.shape == (128, 128, 4) and sheet.pixels.dtype == np.float32
    assert np.array_equal(sheet.pixels, sprite_sheet(32).pixels)  # seeded
    tiles = [sheet.pixels[r * 32:(r + 1) * 32, c * 32:(c + 1) * 32, 3] for r in range(4) for c in range(4)]
    for t in tiles:
        assert t.max() == pytest.approx(1.0) and t.min() == 0.0
        assert np.all(t[0] == 0) and np.all(t[-1] == 0) and np.all(t[:, 0] == 0) and np.all(t[:, -1] == 0)
    diffs = [np.abs(a - b).mean() for i, a in enumerate(tiles) for b in tiles[i + 1:]]
    assert min(diffs) > 0.01
    # premultiplied grey: rgb = alpha
    assert np.array_equal(sheet.pixels[..., 0], sheet.pixels[..., 3])


def test_fill_puts_every_sprite_in_its_box():
    lo, hi = np.array([0.0, 0, 0]), np.array([4.0, 2, 1])
    c = wang.fill(lo, hi, 200, seed=5)
    assert len(c.centres) == 200 and np.all(c.centres >= lo) and np.all(c.centres <= hi)
    assert set(np.unique(c.sprites)) <= set(range(16)) and len(np.unique(c.sprites)) > 10
    # inside the inscribed ellipsoid
    q = (c.centres - c.centre) / (0.5 * (hi - lo))
    assert np.all(np.sum(q * q, axis=-1) <= 1 + 1e-9)
    assert len(wang.fill(lo, np.array([4.0, 2, 0]), 50, 1).centres) == 0  # zero volume: none
    for bad in (4, 401):
        with pytest.raises(InputError, match="wang.sprites takes 5 to 400"):
            wang.fill(lo, hi, bad, 1)


def test_shading_is_bright_on_top_and_toward_the_sun():
    c = wang.fill((-2, -2, 0), (2, 2, 2), 400, seed=2)
    s = wang.shade(c, (1.0, 0.0, 0.0), dark=0.5, base=0.4)
    top, bottom = c.centres[:, 2] > 1.5, c.centres[:, 2] < 0.5
    sunny, away = c.centres[:, 0] > 1.0, c.centres[:, 0] < -1.0
    assert s[top].mean() > s[bottom].mean() + 0.15
    assert s[sunny & top].mean() > s[away & top].mean() + 0.2
    assert np.all((s >= 0.4 - 1e-9) & (s <= 1.0))


def test_facing_is_locked_near_the_camera_so_sprites_do_not_spin():
    """The camera slides sideways past a sprite 0.5 m away: point-facing, the sprite turns
    by up to 90 degrees; locked to the image plane, not at all."""
    x = np.array([[0.0, 0.0, 0.0]])

    def normals(lock):
        out = []
        for sx in np.linspace(-1.0, 1.0, 21):
            cam = Camera.look_at((sx, -0.5, 0.0), (sx, 1.0, 0.0), np.radians(60), 8, 8)
            r, u = wang.facing_axes(cam, x, lock)
            out.append(np.cross(r[0], u[0]))
        return np.array(out)

    def turn(n):
        return np.degrees(np.arccos(np.clip(np.sum(n[1:] * n[:-1], axis=-1), -1, 1))).sum()

    assert turn(normals(0.0)) > 80.0
    assert turn(normals(2.0)) < 1e-6
    # far away the sprites face the camera's position
    cam = Camera.look_at((0, -50, 0), (0, 0, 0), np.radians(60), 8, 8)
    r, u = wang.facing_axes(cam, np.array([[10.0, 0.0, 0.0]]), 2.0)
    n = np.cross(r[0], u[0])
    assert n @ (cam.position - [10, 0, 0]) / np.linalg.norm(cam.position - [10, 0, 0]) == pytest.approx(1.0)


def test_one_back_to_front_order_across_clouds():
    """Two overlapping clouds: the merged order interleaves their sprites by depth."""
    cam = Camera.look_at((0, -12, 0), (0, 0, 0), np.radians(50), 32, 32)
    a = wang.fill((-2, -2, -1), (1, 2, 1), 100, 1)
    b = wang.fill((-1, -1, -1), (2, 3, 1), 100, 2)
    bbs = [wang.sprite_billboards(cam, c, np.ones((100, 3)), 0.5, 2.0) for c in (a, b)]
    merged = wang.concat(bbs)
    order = B.draw_order(cam, merged)
    z = (merged.position[order] - cam.position) @ B.view_frame(cam)[1]
    assert np.all(np.diff(z) <= 0)
    owner = (order >= 100).astype(int)
    assert np.count_nonzero(np.diff(owner)) > 20  # not cloud by cloud


def test_an_impostor_reproduces_its_cloud_from_where_it_was_made():
    scene = field_scene(1, 4, 48, 48, eye=(0.0, -40.0, 4.0), fov=15)
    direct = pipeline.render(scene, "wang", "cpu", {"impostor_distance": 0.0}).image
    imp = pipeline.render(scene, "wang", "cpu", {"impostor_distance": 10.0, "impostor_size": 256})
    assert imp.info["impostors"] == 1
    m = direct[..., 3] > 0.02
    assert m.sum() > 30
    assert rel_rmse(imp.image[..., 3], direct[..., 3], m) < 0.05


def test_impostors_refresh_past_the_view_angle_threshold():
    base = field_scene(1, 4, 24, 24, eye=(0.0, -40.0, 4.0))
    params = wang.METHOD.params({"impostor_distance": 10.0, "impostor_angle": math.radians(5)})
    state, _ = wang.prepare(base, params)
    centre = state["clouds"][0].centre

    def frame(deg):
        a = math.radians(deg)
        eye = centre + 40.0 * np.array([math.sin(a), -math.cos(a), 0.0])
        cam = Camera.look_at(eye, centre, np.radians(60), 24, 24)
        from dataclasses import replace

        return wang.render(replace(base, camera=cam), params, None, state)[1]["impostor_refreshes"]

    assert frame(0.0) == 1
    assert frame(3.0) == 1  # within 5 degrees of where it was made: reused
    assert frame(4.5) == 1
    assert frame(6.0) == 2  # past the threshold: refreshed
    assert frame(8.0) == 2 and frame(12.0) == 3


def test_wang_gpu_matches_numpy_with_impostors(gpu):
    scene = field_scene(5, 3, 64, 40)
    p = {"impostor_distance": 27.0}
    cpu = pipeline.render(scene, "wang", "cpu", p)
    got = pipeline.render(scene, "wang", "gpu", p)
    assert cpu.device == "cpu" and got.device == "gpu", got.warnings
    assert cpu.info["impostors"] >= 1 and cpu.info["sprites_drawn"] > 0, cpu.info
    assert rel_rmse(got.image, cpu.image, cpu.image[..., 3] > 1e-4) < 0.01


def test_zero_volume_box_and_camera_inside_are_finite():
    from participating_media.core.model.media import BoxDensity, Medium

    scene = field_scene(2, 1, 24, 16)
    flat = Medium(BoxDensity(np.array([0.0, 0, 4]), np.array([3.0, 3, 4 + 1e-9]), 1.0), 0.1, 0.0)
    from dataclasses import replace

    z = replace(scene, media=scene.media + (flat,))
    assert any("zero volume" in w for w in wang.check(z, wang.METHOD.params()))
    r = pipeline.render(z, "wang", "cpu", {})
    assert np.isfinite(r.image).all() and r.image[..., 3].max() > 0
    lo, hi = scene.media[0].bounds()
    inside = replace(scene, camera=Camera.look_at(0.5 * (lo + hi), 0.5 * (lo + hi) + [0, 1, 0], 1.2, 24, 16))
    r = pipeline.render(inside, "wang", "cpu", {"sprites": 400})
    assert np.isfinite(r.image).all() and r.image[..., 3].max() > 0.3
