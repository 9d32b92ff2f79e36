"""Scaling studies (core/evaluation/scaling.py, ``cli.py bench --scaling``)."""

import json

import numpy as np
import pytest
from participating_media.commands import main
from participating_media.core.evaluation import scaling


def test_the_fitted_exponent_of_a_power_law_is_its_exponent():
    xs = [64**2, 128**2, 256**2, 512**2]
    pts = [(x, 1e-5 * x + 0.01) for x in xs]  # linear with a fixed cost
    # the fixed cost flattens the small sizes; fitted from 128^2 the exponent is near 1
    assert scaling.fit_exponent(pts, 128**2) == pytest.approx(1.0, abs=0.12)
    assert scaling.fit_exponent(pts) < scaling.fit_exponent(pts, 128**2)
    assert scaling.fit_exponent([(x, 2.0 * x**1.5) for x in xs]) == pytest.approx(1.5)
    assert scaling.fit_exponent([(4, 1.0)]) is None
    # a study stopped by its budget below fit_from is fitted over all its points, marked with '*'
    short = scaling.Study("m", "pixels", "cpu", points=[(64**2, 1.0), (128**2, 2.0)], fit_from=128**2)
    assert short.exponent is None and short.exponent_all_points == pytest.approx(0.5)
    assert short.exponent_text() == "0.50*"
    assert scaling.Study("m", "pixels", "cpu", points=pts, fit_from=128**2).exponent_all_points is None


def test_march_fetches_counts_every_density_fetch():
    assert scaling.march_fetches(100, 128, 1, 16) == 100 * 128 * 17
    assert scaling.march_fetches(100, 128, 0, 0) == 100 * 128


def test_bench_scaling_quick_writes_studies_chart_and_report(tmp_path):
    js, chart, rep = tmp_path / "s.json", tmp_path / "s.png", tmp_path / "s.md"
    assert main(["bench", "--scaling", "--quick", "--methods", "absorption", "--device", "cpu",
                 "--json", str(js), "--chart", str(chart), "--report", str(rep)]) == 0
    doc = json.loads(js.read_text())
    by_quantity = {s["quantity"]: s for s in doc["studies"]}
    assert {"pixels", "steps", "grid voxels", "lights"} <= set(by_quantity)
    px = by_quantity["pixels"]
    assert [p[0] for p in px["points"]] == sorted(p[0] for p in px["points"]) and len(px["points"]) == 3
    assert all(np.isfinite(p[1]) and p[1] > 0 for p in px["points"])
    assert px["device"] == "cpu" and px["exponent"] is not None
    assert chart.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| absorption | pixels |" in rep.read_text()


def test_latency_figures_split_the_first_frame_and_time_the_moving_viewport(gpu):
    from participating_media.commands import bench_latency

    ff = bench_latency.first_frame("smoke", "raymarch", 24, frames=1)
    assert ff["later_shaders_compiled"] == 0 and ff["later_textures_uploaded"] == 0
    assert ff["first_frame_seconds"] >= ff["frame_seconds"] > 0
    # the viewport study's own checks are in tests/test_bench_latency.py
    (v,) = bench_latency.viewport_study("smoke", 64, 36, [("moving", 0.5, {"steps": 8, "light_steps": 2})],
                                        frames=2, rounds=1)
    assert v["rendered"] == "32x18" and v["frames_per_second"] > 0


def test_a_study_stops_at_its_budget_after_two_points_and_says_where():
    from participating_media.commands import bench_scaling
    from participating_media.core.model import builtin_scenes

    cases = [(w * w, builtin_scenes.build("smoke", w, w), {"steps": 4}) for w in (4, 6, 8, 10)]
    study = bench_scaling._study("absorption", "pixels", "cpu", 0, cases, 1, share=0.0)
    assert [p[0] for p in study.points] == [16, 36]  # an exponent needs two points; the rest is over budget
    assert study.exponent is not None
    assert any("stopped before x=64" in n for n in study.notes)
    full = bench_scaling._study("absorption", "pixels", "cpu", 0, cases, 1)
    assert len(full.points) == 4 and not full.notes


def test_budget_fits_lets_the_first_points_run_then_keeps_to_the_share():
    from participating_media.core.evaluation.timing import Budget

    assert Budget.fits(0.0, 5.0, 5.0, done=1, least=2)
    assert not Budget.fits(8.0, 5.0, 5.0, done=2, least=2)
    assert Budget.fits(10.0, 5.0, 5.0, done=2, least=2)
