"""auto's run-time gap (core/analysis/gap_probe.py) and its candidates measured against it
(core/analysis/truth_probe.py)."""

import math

import numpy as np
import pytest
from participating_media.core.analysis import auto_model, gap_probe, own_probe, truth_probe
from participating_media.core.analysis.gap_probe import Measured
from participating_media.core.evaluation import metrics
from participating_media.core.model import builtin_scenes
from participating_media.core.references import path_reference


def _fresh():
    from participating_media.core.methods import auto

    auto._CHOICES.clear()
    auto._PROBES.clear()
    auto._GAPS.clear()
    return auto


@pytest.fixture(scope="module")
def fog():
    """fog_point at 12 px and its gap with a long trace (other seeds than the probe's)."""
    scene = builtin_scenes.build("fog_point", 12)
    params = dict(path_reference.METHOD.defaults, spp=1024, target_noise=0.0, seed=5)
    full, info = path_reference.render(scene, params)
    single, _ = path_reference.single_part(scene, float(params["single_tol"]))
    raw = metrics.rel_rmse(single, full, metrics.medium_mask(full))
    return scene, math.sqrt(max(0.0, raw**2 - info["noise"] ** 2)), full, info


def test_the_measured_gap_matches_a_long_trace(fog):
    scene, gap, _, _ = fog
    g = gap_probe.measure(scene)
    assert 0.05 < gap < 0.9  # fog_point's higher orders are a real part of the image
    assert g.gap == pytest.approx(gap, rel=0.1)
    # it stopped by its rule: the trace's noise under half the gap (or its limits)
    assert g.noise < gap_probe.NOISE_FRACTION * g.gap or g.spp >= gap_probe.MAX_SPP
    assert g.spp % gap_probe.PASS_SPP == 0 and (g.width, g.height) == (12, 9)
    assert g.single.shape == (9, 12, 4) and g.full.shape == (9, 12, 4) and g.var.shape == (9, 12, 3)


def test_a_medium_that_does_not_scatter_has_no_gap():
    from participating_media.core.analysis import validation

    scene = validation.build_variant(validation.Variant("black_fog", "fog_point", albedo=0.0, width=8))
    assert path_reference.majorant(scene) > 0  # it still absorbs: the trace runs
    g = gap_probe.measure(scene)
    assert g.gap == pytest.approx(0.0, abs=2 * gap_probe.NOISE_FLOOR)


def test_error_of_measures_images_against_all_orders(fog):
    """Single scattering measures the gap; the long trace (an exact image to the probe's
    noise) measures near 0; 1.3 x the long trace 30% (a scale error) within its sigma."""
    scene, _, full, _ = fog
    g = gap_probe.measure(scene)
    s = gap_probe.error_of(g, g.single)
    assert s.error == pytest.approx(g.gap, rel=1e-9)
    exact = gap_probe.error_of(g, full)
    assert exact.error < max(3 * exact.sigma, 0.03)
    scaled = np.array(full, copy=True)
    scaled[..., :3] *= 1.3
    m = gap_probe.error_of(g, scaled)
    assert m.error == pytest.approx(0.3, abs=max(3 * m.sigma, 0.02))
    assert 0 < m.sigma < 0.05


def test_combine_follows_the_measurement_when_it_is_precise_and_bounds_otherwise():
    assert truth_probe.combine(0.5, Measured(0.1, 0.001)) == pytest.approx(0.1, rel=0.01)
    assert truth_probe.combine(0.1, Measured(0.1, 0.09)) == pytest.approx(0.1)  # unresolved: min(pred, bound)
    assert truth_probe.combine(0.5, Measured(0.01, 0.02)) == pytest.approx(0.05)
    # equal spreads: the geometric mean
    e = truth_probe.combine(0.4, Measured(0.1, 0.1 * truth_probe.PREDICTION_SIGMA))
    assert e == pytest.approx(0.2, rel=1e-6)


def test_auto_with_the_gap_probe_uses_the_measured_gap():
    auto = _fresh()
    model = auto_model.load()
    scene = builtin_scenes.build("fog_point", 12)
    c = auto.choose(scene, {"budget": 0.2, "probe": False, "gap_probe": True}, model)
    assert c.gap is not None and "The higher orders measured on the scene" in c.why
    preds = auto.candidates(scene, model, gap=c.gap["gap"])
    single = [p for p in preds if p.gap is not None]
    assert single and all(p.gap == pytest.approx(c.gap["gap"]) for p in single)
    off = auto.choose(scene, {"budget": 0.2, "probe": False, "gap_probe": False}, model)
    assert off.gap is None and "gap" not in off.info()


def test_the_truth_probe_rejects_a_candidate_that_measures_off():
    """The pick without probes is rendered by a fake renderer as twice the trace: it measures
    about 100% from all orders and is not chosen; what was measured is reported."""
    auto = _fresh()
    model = auto_model.load()
    scene = builtin_scenes.build("fog_point", 12)
    plain = auto.choose(scene, {"budget": 0.3, "probe": False, "gap_probe": True}, model)
    bad = auto_model.setting_key(plain.method, plain.params)
    truth = auto._GAPS[scene.fingerprint()]
    calls = []

    def render(s, method, params):
        key = auto_model.setting_key(method, params)
        calls.append(key)
        out = np.array(truth.full, np.float32, copy=True)
        if key == bad:
            out[..., :3] *= 2.0
        return out, "fake"

    _fresh()
    auto._GAPS[scene.fingerprint()] = truth
    probed = auto.choose(scene, {"budget": 0.3, "probe": True, "gap_probe": True}, model, render=render)
    assert bad in calls and auto_model.setting_key(probed.method, probed.params) != bad
    m = probed.probe["measured"][bad]
    assert m["error"] == pytest.approx(1.0, abs=max(3 * m["sigma"], 0.05))
    assert probed.probe["devices"] == ["fake"] and "measured on the scene" in probed.why
    # every measured candidate was predicted no slower than some pick, and no frame over the limit
    assert all(k not in probed.probe["skipped"] for k in probed.probe["measured"])


def test_the_truth_probe_on_the_gpu_agrees_with_the_numpy_cores(gpu):
    """The pipeline's renderer on the GPU measures what the numpy cores measure against the
    same trace (device asserted: a fallback cannot pass as the GPU)."""
    from participating_media.core.methods import auto
    from participating_media.operators import pipeline

    _fresh()
    model = auto_model.load()
    scene = builtin_scenes.build("smoke", 12)
    truth = gap_probe.measure(scene)
    preds = [p for p in auto.candidates(scene, model, gap=truth.gap) if p.method in ("raymarch", "vpl")
             and p.seconds <= truth_probe.PROBE_FRAME_SECONDS]
    on_gpu = truth_probe.measure(scene, preds, pipeline.probe_renderer("gpu"), truth)
    on_cpu = truth_probe.measure(scene, preds, pipeline.probe_renderer("cpu"), truth)
    assert on_gpu.devices == {"gpu"} and on_cpu.devices == {"cpu"}
    assert set(on_gpu.measured) == set(on_cpu.measured) and len(on_gpu.measured) >= 3
    for k, m in on_gpu.measured.items():
        assert m.error == pytest.approx(on_cpu.measured[k].error, rel=0.05, abs=0.01), k


def test_a_method_that_measures_worse_than_predicted_raises_its_unmeasured_settings_only():
    model = auto_model.load()
    scene = builtin_scenes.build("smoke", 12)
    from participating_media.core.methods import auto

    preds = [p for p in auto.candidates(scene, model) if p.method == "vpl"]
    assert len(preds) >= 2
    cheap, *rest = sorted(preds, key=lambda p: p.seconds)
    worse = truth_probe.TruthProbe(measured={cheap.key: Measured(3.0 * cheap.error, 0.01 * cheap.error)})
    applied = {p.key: p for p in worse.apply(preds)}
    assert applied[cheap.key].measured
    for p in rest:  # raised by the cheap setting's factor of 3, not measured
        assert applied[p.key].error == pytest.approx(3.0 * p.error, rel=1e-6) and not applied[p.key].measured
    better = truth_probe.TruthProbe(measured={cheap.key: Measured(0.3 * cheap.error, 0.01 * cheap.error)})
    applied = {p.key: p for p in better.apply(preds)}
    assert all(applied[p.key].error == p.error for p in rest)  # never lowered
    unresolved = truth_probe.TruthProbe(measured={cheap.key: Measured(3.0 * cheap.error, 2.0 * cheap.error)})
    assert all(a.error == p.error for a, p in zip(unresolved.apply(rest), rest))


def test_a_large_render_is_probed_on_the_small_image_at_its_cost_there():
    """At 640 px every frame is predicted slower than at the probe's 32 px: the frame limit is
    applied to the probe image's share of it, so the candidates are still measured."""
    from participating_media.core.methods import auto

    _fresh()
    model = auto_model.load()
    scene = builtin_scenes.build("fog_point", 640)
    truth = gap_probe.measure(scene)
    assert (truth.width, truth.height) == (32, 24)
    preds = auto.candidates(scene, model, gap=truth.gap)
    assert sum(p.seconds > truth_probe.PROBE_FRAME_SECONDS for p in preds) >= 3  # slow at full size

    def render(s, method, params):
        assert s.camera.width == 32
        return np.array(truth.full, np.float32, copy=True), "fake"

    probe = truth_probe.measure(scene, preds, render, truth)
    shrink = 32 * 24 / (scene.camera.width * scene.camera.height)
    small = [p for p in preds if p.seconds * shrink <= truth_probe.PROBE_FRAME_SECONDS
             and p.scene_seconds <= own_probe.PROBE_SCENE_SECONDS]
    assert {p.key for p in small} <= set(probe.measured) | {k for k, why in probe.skipped.items() if "probe time" in why}
    assert len(probe.measured) >= 3
