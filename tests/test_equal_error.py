"""Equal-error interpolation on curves with known answers."""

import math

from participating_media.core.evaluation.equal_error import speedups, time_to_reach


def test_time_to_reach_interpolates_in_log_log():
    # error = 1 / t exactly: a straight line in log-log
    pts = [(1.0, 1.0), (10.0, 0.1), (100.0, 0.01)]
    assert math.isclose(time_to_reach(pts, 0.1), 10.0)
    assert math.isclose(time_to_reach(pts, 10 ** -1.5), 10 ** 1.5, rel_tol=1e-12)
    assert time_to_reach(pts, 2.0) == 1.0  # already reached by the cheapest point
    assert time_to_reach(pts, 0.001) is None  # never reached: no speed-up claimed


def test_error_plateau_uses_the_best_so_far():
    pts = [(1.0, 0.5), (2.0, 0.05), (4.0, 0.06), (8.0, 0.04)]
    assert math.isclose(time_to_reach(pts, 0.05), 2.0)
    t = time_to_reach(pts, 0.045)
    assert 4.0 < t < 8.0


def test_speedups_ratio():
    rows = speedups([(0.01, 0.1), (0.1, 0.01)], [("16", 5.0, 0.1), ("256", 50.0, 0.001)])
    assert math.isclose(rows[0]["speedup"], 500.0)
    assert rows[1]["method_seconds"] is None and rows[1]["speedup"] is None


def test_box_downsample_is_the_block_mean_and_keeps_the_mean_otherwise():
    import numpy as np
    import pytest
    from participating_media.core.evaluation.metrics import box_downsample, rms_difference

    rng = np.random.default_rng(3)
    img = rng.random((8, 12, 4))
    out = box_downsample(img, 2, 3)
    np.testing.assert_allclose(out, img.reshape(2, 4, 3, 4, 4).mean(axis=(1, 3)), rtol=1e-6)
    odd = box_downsample(img, 3, 5)  # sizes that do not divide: area weights, mean kept
    np.testing.assert_allclose(odd.mean(axis=(0, 1)), img.mean(axis=(0, 1)), rtol=1e-5)
    with pytest.raises(ValueError, match="only shrinks"):
        box_downsample(img, 16, 12)
    ref = np.ones((2, 2, 4))
    assert rms_difference(ref * 1.5, ref, ref * 2.0) == pytest.approx(0.25)
