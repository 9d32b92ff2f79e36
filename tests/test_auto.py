"""auto (core/methods/auto.py) on a model fitted from synthetic benchmark rows."""

import json

import numpy as np
import pytest
from participating_media.core.analysis import auto_model
from participating_media.core.analysis.scene_features import analyse
from participating_media.core.model import builtin_scenes


def _row(scene, method, params, seconds, error, w=24, h=24):
    return {"scene": scene, "method": method, "device": "gpu", "params": params, "seconds": seconds,
            "rel_rmse_scored": error, "reference": "reference", "width": w, "height": h, "extra": {}}


RECORDS = [
    # on smoke: raymarch cheap and 40% off (single scattering), a slow accurate stand-in method
    _row("smoke", "raymarch", {"steps": 16, "light_steps": 4}, 0.01, 0.41),
    _row("smoke", "raymarch", {"steps": 128, "light_steps": 16}, 0.05, 0.40),
    _row("smoke", "shadowmap", {"steps": 64, "light_steps": 8, "map_size": 512}, 0.5, 0.02),
    _row("fog_point", "raymarch", {"steps": 16, "light_steps": 4}, 0.01, 0.25),
    _row("fog_point", "analytic", {}, 0.002, 0.24),
    _row("fog_point", "shadowmap", {"steps": 64, "light_steps": 8, "map_size": 512}, 0.4, 0.03),
    _row("fog_point", "single_reference", {}, 3.0, 0.24),  # a reference: never a candidate
]


@pytest.fixture
def model(tmp_path, monkeypatch):
    features = {n: analyse(builtin_scenes.build(n, 24)) for n in ("smoke", "fog_point")}
    m = auto_model.fit(RECORDS, features)
    path = tmp_path / "auto_model.json"
    auto_model.save(m, path)
    monkeypatch.setattr(auto_model, "MODEL_PATH", path)
    from participating_media.core.methods import auto

    auto._CHOICES.clear()
    auto._PROBES.clear()
    auto._GAPS.clear()
    yield m
    auto._CHOICES.clear()
    auto._PROBES.clear()


def test_a_training_scene_is_predicted_by_its_own_rows_and_time_follows_pixels(model):
    f = analyse(builtin_scenes.build("smoke", 24))
    preds = {(p.method, json.dumps(p.params, sort_keys=True)): p
             for p in auto_model.predict(model, f, 48 * 48, 1)}
    fast = preds[("raymarch", json.dumps({"light_steps": 4, "steps": 16}))]
    assert fast.nearest == "smoke" and fast.distance == pytest.approx(0.0, abs=1e-9)
    assert fast.error == pytest.approx(0.41, rel=0.05)
    assert fast.seconds == pytest.approx(0.04, rel=0.05)  # 4x the pixels


def test_auto_picks_the_cheapest_candidate_within_the_budget_and_says_why(model):
    from participating_media.core.methods import auto

    scene = builtin_scenes.build("smoke", 24)
    loose = auto.choose(scene, {"budget": 0.6})
    assert loose.method == "raymarch" and loose.params["steps"] == 16 and loose.met
    tight = auto.choose(scene, {"budget": 0.05})
    assert tight.method == "shadowmap" and tight.met  # one bounce is not enough: 40% of the light is missing
    assert "raymarch" in tight.why and "heterogeneous" in tight.why
    impossible = auto.choose(scene, {"budget": 0.001})
    assert not impossible.met and "closest" in impossible.why and impossible.method == "shadowmap"


def test_auto_leaves_out_references_and_methods_outside_their_range(model):
    from participating_media.core.methods import auto

    fog = auto.choose(builtin_scenes.build("fog_point", 24), {"budget": 0.5})
    assert fog.method == "analytic"  # in range on fog_point, and fastest
    smoke = auto.choose(builtin_scenes.build("smoke", 24), {"budget": 0.5})
    assert "analytic" not in smoke.why  # out of range on smoke: not a candidate
    assert "single_reference" not in fog.why


def test_render_with_auto_renders_the_choice_and_reports_it(model):
    from participating_media.operators import compare, pipeline

    scene = builtin_scenes.build("smoke", 16)
    result = pipeline.render(scene, "auto", "cpu", {"budget": 0.6})
    assert result.method == "raymarch" and result.info["requested_method"] == "auto"
    assert result.info["chosen"] == {"method": "raymarch", "params": {"steps": 16, "light_steps": 4}}
    assert result.info["predicted"]["budget_met"] and "Chose raymarch" in result.info["why"]
    assert result.params["steps"] == 16
    # --compare measures auto against the full solution, not against the chosen method's referee
    assert compare.reference_for("auto") == "reference"


def test_a_budget_nothing_meets_is_said_in_the_render_warnings(model):
    from participating_media.operators import pipeline

    result = pipeline.render(builtin_scenes.build("smoke", 12), "auto", "cpu", {"budget": 0.001})
    assert not result.info["predicted"]["budget_met"]
    assert any(w.startswith("auto: no method is predicted within the 0.1% budget") for w in result.warnings)
    met = pipeline.render(builtin_scenes.build("smoke", 12), "auto", "cpu", {"budget": 0.6})
    assert not any(w.startswith("auto:") for w in met.warnings)


def _timed_row(scene, method, params, seconds, one_time, error=0.1):
    r = _row(scene, method, params, seconds, error)
    r.update(one_time_seconds=one_time, first_seconds=seconds + one_time, shaders_compiled=0)
    return r


def test_time_counts_the_per_scene_map_build_but_not_the_methods_warm_up():
    """A method's first frame on each scene pays its warm-up (the median over scenes is left
    out); a later setting's one-time cost is a per-scene build and is added to its frame."""
    features = {n: analyse(builtin_scenes.build(n, 24)) for n in ("smoke", "fog_point", "cloud")}
    small, big = {"map_size": 128}, {"map_size": 512}
    records = [_timed_row("smoke", "dsm", small, 0.005, 0.7), _timed_row("smoke", "dsm", big, 0.02, 6.0),
               _timed_row("fog_point", "dsm", small, 0.005, 0.3), _timed_row("fog_point", "dsm", big, 0.02, 0.0),
               _timed_row("cloud", "dsm", small, 0.005, 0.5), _timed_row("cloud", "dsm", big, 0.02, 7.0)]
    m = auto_model.fit(records, features)
    got = {(r["scene"], r["params"]["map_size"]): r["scene_seconds"] for r in m["rows"]}
    assert got[("smoke", 128)] == pytest.approx(0.2) and got[("fog_point", 128)] == 0.0  # 0.7 - median 0.5
    assert got[("smoke", 512)] == pytest.approx(6.0) and got[("fog_point", 512)] == 0.0
    preds = {p.params["map_size"]: p for p in auto_model.predict(m, features["smoke"], 24 * 24, 1)}
    assert preds[512].seconds == pytest.approx(6.02, rel=1e-6)  # its own scene: frame + build
    fog = {p.params["map_size"]: p for p in auto_model.predict(m, features["fog_point"], 24 * 18, 2)}
    assert fog[512].seconds == pytest.approx(0.02 * (24 * 18) / (24 * 24), rel=1e-6)  # no build on fog, its pixels


def test_a_single_scattering_methods_own_error_does_not_follow_the_albedo():
    """At a fixed extinction the albedo scales the single-scattering image uniformly, so the
    own error of a darker smoke is the smoke's, not a mix with the other scenes'."""
    from participating_media.core.analysis import validation

    def own_row(scene, own, full):
        return {"scene": scene, "method": "raymarch", "device": "gpu", "params": {}, "seconds": 0.01,
                "rel_rmse_scored": own, "reference": "single_reference", "noise_floor": 0.0, "width": 24,
                "height": 24, "extra": {"rel_rmse_vs_reference": full}}

    features = {n: analyse(builtin_scenes.build(n, 24)) for n in ("smoke", "fog_point")}
    records = [own_row("smoke", 0.02, 0.45), own_row("fog_point", 0.20, 0.3),
               {**own_row("smoke", 0.001, 0.44), "method": "single_reference"},
               {**own_row("fog_point", 0.001, 0.26), "method": "single_reference"}]
    m = auto_model.fit(records, features)
    dark = analyse(validation.build_variant(validation.Variant("d", "smoke", albedo=0.1, width=24)))
    gap = auto_model.predicted_gap(m, dark)
    (p,) = [p for p in auto_model.predict(m, dark, 24 * 24, 1) if p.method == "raymarch"]
    own = (p.error - gap) / (1 - gap)
    assert own == pytest.approx(0.02, rel=0.02)
    legacy = {k: v for k, v in m.items() if k != "kernel"}  # version 2 weights: every feature
    (q,) = [q for q in auto_model.predict(legacy, dark, 24 * 24, 1) if q.method == "raymarch"]
    assert (q.error - auto_model.predicted_gap(legacy, dark)) / (1 - auto_model.predicted_gap(legacy, dark)) > 0.025


def test_retimed_frames_replace_the_bench_times_only_where_the_device_matches():
    from participating_media.commands import auto_fit

    records = [_row("smoke", "raymarch", {"steps": 16}, 0.002, 0.4), _row("smoke", "shadowmap", {}, 0.002, 0.4)]
    times = {"times": [{"scene": "smoke", "method": "raymarch", "params": {"steps": 16}, "device": "gpu", "seconds": 0.013},
                       {"scene": "smoke", "method": "shadowmap", "params": {}, "device": "cpu", "seconds": 0.5}]}
    out = auto_fit.with_times(records, times)
    assert out[0]["seconds"] == 0.013 and out[0]["bench_seconds"] == 0.002
    assert out[1]["seconds"] == 0.002 and "bench_seconds" not in out[1]  # rendered elsewhere: kept
    assert records[0]["seconds"] == 0.002  # the bench's records are not changed


def test_the_surface_gap_raises_the_predicted_error_where_surfaces_reflect_the_light():
    """Shafts at albedo 0.05: the medium's gap c s / (1 + c s) is small (s ~ 0.02), but the
    slats reflect the fog's and each other's light whatever its albedo (measured 19.3% for
    single scattering on VARIANTS_S6 shafts_faint). With the surface term combined in
    (version 5) the single-scattering prediction carries it; without (version 4) it does not.
    The calibration takes the surface term out of the training scene's measured gap, so the
    dense shafts the model was fitted on are predicted as measured either way."""
    from participating_media.core.analysis import validation

    def rows(scene, own, full, gap):
        base = {"scene": scene, "method": "raymarch", "device": "gpu", "params": {}, "seconds": 0.01,
                "reference": "single_reference", "noise_floor": 0.0, "width": 24, "height": 18}
        return [{**base, "rel_rmse_scored": own, "extra": {"rel_rmse_vs_reference": full}},
                {**base, "method": "single_reference", "rel_rmse_scored": 0.001, "extra": {"rel_rmse_vs_reference": gap}}]

    features = {"shafts": analyse(builtin_scenes.build("shafts", 24, 18)),
                "smoke": analyse(builtin_scenes.build("smoke", 24, 24))}
    records = rows("shafts", 0.02, 0.38, 0.369) + rows("smoke", 0.02, 0.45, 0.441)
    v5, v4 = auto_model.fit(records, features, gap_combine="linear"), auto_model.fit(records, features, gap_combine=None)
    assert v5["version"] == 5 and v4["version"] == 4 and "surface_gap" in v5["features"]
    assert all(len(r["features"]) == len(v5["features"]) for r in v5["rows"])
    for m in (v5, v4):
        assert auto_model.predicted_gap(m, features["shafts"]) == pytest.approx(0.369, rel=0.01)
    faint = analyse(validation.build_variant(validation.Variant("f", "shafts", albedo=0.05, width=24)))
    assert faint.surface_gap > 0.15
    g5, g4 = auto_model.predicted_gap(v5, faint), auto_model.predicted_gap(v4, faint)
    assert g4 < 0.1 and g5 > max(0.15, 2 * g4)
    e5, e4 = (next(p.error for p in auto_model.predict(m, faint, 24 * 18, 1) if p.method == "raymarch") for m in (v5, v4))
    assert e5 > 0.15 > e4


def test_the_gap_combination_inverts_and_a_version_4_model_keeps_its_features():
    for how in ("linear", "quadrature"):
        for gm, gs in ((0.3, 0.1), (0.05, 0.2)):
            g = auto_model.combine_gaps(gm, gs, how)
            assert g > max(gm, gs) and auto_model.medium_part(g, gs, how) == pytest.approx(gm)
    assert auto_model.combine_gaps(0.3, 0.0, "linear") == 0.3 and auto_model.combine_gaps(0.3, 0.2, None) == 0.3
    assert auto_model.medium_part(0.2, 0.3, "linear") == pytest.approx(0.02)  # the floor: 0.1 x the gap
    f = analyse(builtin_scenes.build("smoke", 24))
    assert len(auto_model.feature_vector(f, auto_model.FEATURES[:10])) == 10  # a saved version 4 model's list


def test_own_factors_take_the_median_ratio_of_settings_with_enough_cases():
    pairs = [("a", 0.2, 0.1)] * 4 + [("a", 0.1, 0.1)] + [("b", 0.3, 0.1)] * 4 + [("c", 1.0, 0.02)] * 5
    pairs += [("a", 0.005, 0.1)] * 9  # under 1%: not counted
    f = auto_model.own_factors(pairs)
    assert f["a"] == pytest.approx(0.5) and "b" not in f  # b: 4 cases
    assert f["c"] == pytest.approx(1.0 / auto_model.OWN_CLIP)  # 50x, clipped


# --------------------------------------------------------------------------- the own-error probe


def _committed():
    from participating_media.core.methods import auto

    auto._PROBES.clear()
    return auto_model.load()


def _key(method, params):
    return auto_model.setting_key(method, params)


def test_the_probe_replaces_a_mispredicted_own_error_and_moves_the_choice():
    """A candidate the model predicts within the budget but which measures far off on the
    scene (the probe's renderer gives it an image twice the proxy's) is not chosen; the
    measured own error is in the probe's report, and the error predicted for the new choice
    uses measured own errors where it has them."""
    from participating_media.core import methods
    from participating_media.core.analysis import own_probe
    from participating_media.core.methods import auto
    from participating_media.core.methods.contract import run_numpy

    model = _committed()
    scene = builtin_scenes.build("fog_point", 12)
    plain = auto.choose(scene, {"budget": 0.5, "probe": False}, model)
    preds = {p.key: p for p in auto.candidates(scene, model)}
    bad = _key(plain.method, plain.params)
    assert preds[bad].own is not None  # a single-scattering pick: the probe can measure it
    proxy = own_probe.proxy_of(list(preds.values()))
    spec = methods.get(proxy.method)
    image = run_numpy(spec, own_probe.probe_scene(scene), spec.params(proxy.params))[0]
    calls = []

    def render(s, method, params):
        calls.append(_key(method, params))
        out = image.copy()
        if _key(method, params) == bad:
            out[..., :3] *= 2.0
        return out, "fake"

    probed = auto.choose(scene, {"budget": 0.5, "probe": True, "gap_probe": False}, model, render=render)
    assert _key(probed.method, probed.params) != bad
    assert probed.probe["own"][bad] == pytest.approx(1.0, rel=1e-6)
    assert probed.probe["devices"] == ["fake"] and calls[0] == proxy.key
    assert probed.predicted_error <= 0.5 and "measured on the scene" in probed.why
    assert "probe" in probed.info() and "probe" not in plain.info()


def test_the_probe_measures_nothing_when_off_and_the_proxy_keeps_its_prediction():
    from participating_media.core.analysis import own_probe
    from participating_media.core.methods import auto

    model = _committed()
    scene = builtin_scenes.build("smoke", 12)

    def render(*_):
        raise AssertionError("probe off: nothing is rendered")

    off = auto.choose(scene, {"budget": 0.2, "probe": False}, model, render=render)
    assert off.probe is None
    preds = auto.candidates(scene, model)
    proxy = own_probe.proxy_of(preds)
    same = own_probe.measure(scene, preds, lambda s, m, p: (np.ones((9, 12, 4), np.float32), "fake"))
    assert same.proxy == proxy.key and same.own[same.proxy] == proxy.own
    assert all(v == 0.0 for k, v in same.own.items() if k != same.proxy)  # identical images: no own error
    # a candidate whose per-scene cost (a map build) is predicted over the probe's limit is not probed
    assert all(p.scene_seconds > own_probe.PROBE_SCENE_SECONDS for p in preds if p.key in same.skipped)


def test_the_probe_on_the_gpu_agrees_with_the_numpy_probe(gpu):
    """The pipeline's probe renderer on the GPU measures the own errors the numpy cores do
    (device asserted: a fallback cannot pass as the GPU)."""
    from participating_media.core.analysis import own_probe
    from participating_media.core.methods import auto
    from participating_media.operators import pipeline

    model = _committed()
    scene = builtin_scenes.build("smoke", 12)
    preds = [p for p in auto.candidates(scene, model) if p.method == "raymarch"]
    proxy = own_probe.proxy_of(preds)
    on_gpu = own_probe.measure(scene, preds, pipeline.probe_renderer("gpu"), proxy=proxy)
    on_cpu = own_probe.measure(scene, preds, pipeline.probe_renderer("cpu"), proxy=proxy)
    assert on_gpu.devices == {"gpu"} and on_cpu.devices == {"cpu"}
    assert set(on_gpu.own) == set(on_cpu.own) and len(on_gpu.own) == 3
    for k, v in on_gpu.own.items():
        assert v == pytest.approx(on_cpu.own[k], rel=0.02, abs=1e-3), k
    assert max(on_gpu.own.values()) > 0.05  # the coarse settings are measurably off
