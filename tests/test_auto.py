"""auto (core/methods/auto.py) on a model fitted from synthetic benchmark rows."""

import json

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
    yield m
    auto._CHOICES.clear()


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
