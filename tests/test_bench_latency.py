"""bench --latency's viewport study: frames per second and the error of each setting
against the still view's target, timed with the GPU (the device is the preview's)."""

import numpy as np


def test_viewport_study_times_and_measures_each_setting(gpu):
    from participating_media.commands import bench_latency

    settings = [("target", 1.0, {}), ("coarse", 0.25, {"steps": 8, "light_steps": 2})]
    rows = bench_latency.viewport_study("smoke", 32, 18, settings, frames=2, rounds=2)
    assert [r["settings"] for r in rows] == ["target", "coarse"]
    target, coarse = rows
    # the method's defaults at full size are the target itself; the coarse setting is not
    assert target["error_vs_still_target"] < 1e-6
    assert 1e-3 < coarse["error_vs_still_target"] < 1.0
    assert coarse["rendered"] == "8x4" and target["rendered"] == "32x18"
    for r in rows:
        assert len(r["frames_per_second_rounds"]) == 2 and np.isfinite(r["frames_per_second"])
        assert r["frames_per_second"] > 0 and r["cpu_seconds_per_frame"] > 0


def test_the_study_includes_the_preview_defaults():
    from participating_media.commands import bench_latency
    from participating_media.operators import viewport_preview

    names = {scale: params for _, scale, params in bench_latency.viewport_settings()}
    m = viewport_preview.MOVING
    assert names[m["scale"]] == {"steps": m["steps"], "light_steps": m["light_steps"]}
    assert bench_latency.PREVIOUS_MOVING[1] in names
