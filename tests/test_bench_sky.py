"""The sky methods in the benchmark (commands/bench_sky.py), on a tiny direction set."""

import math

import numpy as np
import pytest
from participating_media.commands import bench_sky


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    monkeypatch.setenv("PM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(bench_sky, "ELEVATIONS", (10.0, 50.0))
    monkeypatch.setattr(bench_sky, "AZIMUTHS", 2)


@pytest.mark.slow
def test_precomputed_error_falls_with_orders_and_the_budget_stops_the_variants(tiny):
    from participating_media.operators import pipeline

    pipeline.load_blender_methods()
    study = bench_sky.precomputed_study(paths=4, variants=(("reduced", 3, 1), ("reduced", 3, 2)), device="cpu",
                                        width=16, repeats=1)
    one, two = study["rows"]
    assert study["directions"] == 4 and study["reference_floor"] > 0
    assert np.isfinite(one["error"]) and one["error"] > two["error"]  # single scattering alone is too dark
    assert one["build_seconds"] > 0 and one["texture_seconds"] > 0 and one["texture_device"] == "cpu"
    # the reference is cached: a second study reuses it; a spent budget skips what is left
    again = bench_sky.precomputed_study(paths=4, variants=(("reduced", 3, 1), ("reduced", 3, 2)), device="cpu",
                                        width=16, repeats=1, budget_seconds=1e-9)
    assert len(again["rows"]) == 1 and again["skipped"] == [{"tables": "reduced", "wavelengths": 3, "orders": 2}]
    assert again["rows"][0]["error"] == pytest.approx(one["error"]) and again["rows"][0]["build_cached"]
    text = "\n".join(bench_sky.report_rows({"precomputed": again}))
    assert "| reduced | 3 | 1 |" in text and "not run (budget)" in text


def test_directions_are_rows_of_one_elevation(tiny):
    d = bench_sky.directions()
    assert d.shape == (2, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    np.testing.assert_allclose(d[:, :, 2], np.sin(np.radians([[10.0, 10.0], [50.0, 50.0]])))
    assert bench_sky.sun_at(90.0)[2] == pytest.approx(0.0, abs=1e-12) and math.isclose(bench_sky.sun_at(0)[2], 1)
