"""``vpl`` progressive mode (core/methods/vpl.py ``progressive``): batches of fresh VPL sets
accumulated over a direct image computed once."""

import numpy as np
import pytest
from participating_media.core.errors import InputError
from participating_media.core.methods import get, vpl
from participating_media.core.model import builtin_scenes

SPEC = get("vpl")
FAST = {"vpls": 64, "gather_steps": 6, "transmittance_steps": 2, "steps": 12, "light_steps": 4}


def scene():
    return builtin_scenes.build("smoke", 16, 16)


def run(batches, **extra):
    return list(vpl.progressive(scene(), dict(FAST, **extra), batches))


def test_same_seed_gives_the_same_images_and_another_seed_differs():
    a, b, c = run(3), run(3), run(3, vpl_seed=5)
    for (ka, ia, _), (kb, ib, _) in zip(a, b):
        assert ka == kb and np.array_equal(ia, ib)
    assert [k for k, _, _ in a] == [1, 2, 3]
    assert not np.array_equal(a[-1][1], c[-1][1])
    assert all(np.isfinite(img).all() and img.dtype == np.float32 and img.shape == (16, 16, 4) for _, img, _ in a)


def test_one_batch_equals_a_plain_render_with_the_same_seed():
    p = SPEC.params(dict(FAST, vpl_seed=7))
    plain, _ = vpl.render(scene(), p)
    (_k, img, info), = run(1, vpl_seed=7)
    assert np.array_equal(img, plain)
    assert info["vpl_count"] >= 64 and info["batch"] == 1


def test_batches_draw_distinct_vpl_sets_and_keep_the_direct_light():
    seeds = {vpl.batch_seed(0, k) for k in range(50)}
    assert len(seeds) == 50 and all(0 <= s < 2**31 for s in seeds)
    images = run(2)
    assert not np.array_equal(images[0][1], images[1][1])
    # alpha and the direct part are the raymarch image: only the RGB indirect light changes
    assert np.array_equal(images[0][1][..., 3], images[1][1][..., 3])
    assert images[1][2]["vpl_count"] > images[0][2]["vpl_count"]


def rel_rmse(a, b):
    return float(np.sqrt(np.mean((a[..., :3] - b[..., :3]) ** 2)) / np.sqrt(np.mean(b[..., :3] ** 2)))


def test_noise_falls_as_batches_accumulate():
    """rel. RMSE between image_k and image_2k is the noise of the indirect light of k batches
    (the 2k mean shares the first k): it falls like 1/sqrt(k)."""
    imgs = {k: img for k, img, _ in run(8, interleave=1)}
    d1, d2, d4 = rel_rmse(imgs[1], imgs[2]), rel_rmse(imgs[2], imgs[4]), rel_rmse(imgs[4], imgs[8])
    assert d1 > 0
    # ideal ratios 1/sqrt(2) = 0.71 per doubling, 0.5 over two doublings; bounds leave noise room
    assert d2 < 0.95 * d1 and d4 < 0.95 * d2
    assert 0.25 < d4 / d1 < 0.8


def test_progress_reaches_one_and_bad_batches_are_refused():
    seen = []
    list(vpl.progressive(scene(), FAST, 2, progress=seen.append))
    assert seen and max(seen) == pytest.approx(1.0) and min(seen) > 0
    assert seen == sorted(seen)
    with pytest.raises(InputError, match="batches must be at least 1"):
        next(vpl.progressive(scene(), FAST, 0))


def test_a_cancel_inside_a_batch_keeps_the_batches_already_done():
    from participating_media.core.numerics.marching import Cancelled

    calls = []

    def progress(f):
        calls.append(f)
        if f > 0.5:
            raise Cancelled()

    done = []
    with pytest.raises(Cancelled):
        for k, img, _ in vpl.progressive(scene(), FAST, 4, progress=progress):
            done.append((k, img))
    assert [k for k, _ in done] == [1, 2]
    assert np.array_equal(done[1][1], run(2)[1][1])
