"""auto's held-out validation (core/analysis/validation.py, commands/auto_validate.py) and the
model's multiple-scattering gap (core/analysis/auto_model.py)."""

import itertools
import json

import numpy as np
import pytest
from participating_media.core.analysis import auto_model, loso, validation
from participating_media.core.analysis.scene_features import analyse
from participating_media.core.model import builtin_scenes


def _c(key, error, seconds):
    return {"key": key, "error": error, "seconds": seconds}


def test_noise_is_removed_in_quadrature_and_the_tight_budget_needs_little_multiple_scattering():
    assert validation.beyond_noise(0.05, 0.03) == pytest.approx(0.04)
    assert validation.beyond_noise(0.02, 0.03) == 0.0
    assert validation.budgets_for(0.004) == (0.01, 0.05, 0.2)
    assert validation.budgets_for(0.03) == (0.05, 0.2)
    # a training row at its reference's floor is unknown below it: half the floor
    assert auto_model.beyond_floor(0.05, 0.05) == pytest.approx(0.025)
    assert auto_model.beyond_floor(0.10, 0.06) == pytest.approx(0.08)


def test_verdict_against_brute_force():
    cands = [_c("fast", 0.30, 0.01), _c("mid", 0.04, 0.10), _c("slow", 0.01, 1.0)]
    ok = validation.verdict(cands, "mid", True, 0.05)
    assert ok["right"] and ok["time_ok"] and ok["best"] == "mid" and ok["time_ratio"] == pytest.approx(1.0)
    slow = validation.verdict(cands, "slow", True, 0.05)  # within budget, 10x the cheapest meeting it
    assert slow["right"] and not slow["time_ok"] and slow["time_ratio"] == pytest.approx(10.0)
    over = validation.verdict(cands, "fast", True, 0.05)
    assert not over["right"] and not over["time_ok"]
    # nothing meets 0.5%: right only when auto said the budget is not met
    assert validation.verdict(cands, "slow", False, 0.005)["right"]
    assert not validation.verdict(cands, "slow", True, 0.005)["right"]
    # a chosen setting that was not measured is a failure
    gone = validation.verdict(cands, "other", True, 0.05, pruned={"other"})
    assert not gone["right"] and "pruned" in gone["note"]
    s = validation.summary([ok, slow, over, validation.verdict(cands, "slow", False, 0.005)])
    assert (s["cases"], s["right"], s["meetable"], s["time_ok"], s["unmeetable_said"]) == (4, 3, 3, 1, 1)


def test_a_pair_re_timed_interleaved_decides_the_time_ratio():
    """Where the chosen setting and the brute-force cheapest differ, their interleaved
    re-timing (same process, same load) gives the ratio, not their separate medians."""
    cands = [_c("cheap", 0.04, 0.010), _c("mine", 0.03, 0.050)]
    alone = validation.verdict(cands, "mine", True, 0.05)
    assert alone["time_ratio"] == pytest.approx(5.0) and not alone["time_ok"]
    pairs = {validation.pair_key("mine", "cheap"): {"chosen": [0.020, 0.019, 0.05], "best": [0.012, 0.011, 0.013]}}
    v = validation.verdict(cands, "mine", True, 0.05, pairs=pairs)
    assert v["time_ratio"] == pytest.approx(0.020 / 0.012) and v["time_ok"] and "interleaved" in v["note"]
    # a pair of other settings does not apply
    assert validation.verdict(cands, "mine", True, 0.05, pairs={"a | b": pairs[validation.pair_key("mine", "cheap")]})[
        "time_ratio"] == pytest.approx(5.0)


def test_fair_timing_is_a_median_after_a_warm_up_and_pairs_alternate(monkeypatch):
    from participating_media.commands import auto_validate
    from participating_media.core.methods import auto

    calls = []
    clock = iter([0.9, 0.02, 0.03, 0.01] + [0.5, 0.5] + [0.04, 0.01] * 5)  # warm-up, 3 frames; pair warm-ups, 5 rounds

    def frame(scene, method, params):
        calls.append(method)
        return type("R", (), {"method": method})(), next(clock)

    monkeypatch.setattr(auto_validate, "_frame", frame)
    _, median, frames = auto_validate._timed(None, "raymarch", {}, "raymarch {}")
    assert median == pytest.approx(0.02) and frames == [0.02, 0.03, 0.01] and len(calls) == 4
    choice = auto.Choice("vpl", {"vpls": 256}, 0.03, 0.04, True, "why")
    monkeypatch.setattr(auto, "choose", lambda scene, params, model=None, render=None: choice)
    mine = auto_validate._key("vpl", {"vpls": 256})
    entry = {"name": "x", "ms_gap": 0.3, "candidates": [
        {"key": mine, "method": "vpl", "params": {"vpls": 256}, "error": 0.03, "seconds": 0.05},
        {"key": "raymarch {}", "method": "raymarch", "params": {}, "error": 0.04, "seconds": 0.01}]}
    calls.clear()
    assert auto_validate.fair_pairs(entry, None, (None,), rounds=5) == 1  # 20%: the same cheapest, timed once
    assert calls == ["vpl", "raymarch"] + ["vpl", "raymarch"] * 5
    pair = entry["pairs"][validation.pair_key(mine, "raymarch {}")]
    assert pair["chosen"] == [0.04] * 5 and pair["best"] == [0.01] * 5 and pair["load"] >= 0


def test_selection_margin_and_the_probe_shortlist():
    from participating_media.core.methods import auto

    def p(name, err, secs):
        return auto_model.Prediction(name, {}, err, secs, 0.0, "smoke")

    preds = [p("a", 0.30, 0.01), p("b", 0.035, 0.02), p("c", 0.032, 0.05), p("d", 0.01, 0.07), p("e", 0.005, 5.0)]
    assert auto.select(preds, 0.05, 0.8)[0].method == "b"
    assert auto.select(preds, 0.05, 0.6)[0].method == "d"  # 0.035 and 0.032 > 0.6 x 5%
    pick, met = auto.select(preds, 0.001, 0.8)  # nothing: the most accurate, said not met
    assert pick.method == "e" and not met
    # within the budget, within 3x of the cheapest such (0.02 s): b, c (0.05 s); d (0.07) is over 3x
    assert [q.method for q in loso.probe_shortlist(preds, 0.05, 0.8, 3.0, 2.0)] == ["b", "c"]
    assert [q.method for q in loso.probe_shortlist(preds, 0.05, 0.8, 3.0, 0.03)] == ["b"]  # the probe time cap


def test_leave_one_scene_out_judges_each_scene_with_a_model_fitted_without_it():
    from participating_media.core.analysis import loso

    def row(scene, method, steps, seconds, error):
        return {"scene": scene, "method": method, "device": "cpu", "params": {"steps": steps}, "seconds": seconds,
                "rel_rmse_scored": error, "reference": "reference", "width": 8, "height": 8, "extra": {}}

    feats = {n: analyse(builtin_scenes.build(n, 8)) for n in ("smoke", "cloud")}
    # on smoke the cheap setting is good enough for 20%; on cloud it is not
    recs = [row("smoke", "raymarch", 8, 0.01, 0.10), row("smoke", "raymarch", 64, 0.08, 0.02),
            row("cloud", "raymarch", 8, 0.01, 0.40), row("cloud", "raymarch", 64, 0.08, 0.03)]
    out = loso.leave_one_scene_out(recs, feats, budgets=[0.2])
    by = {c["variant"]: c for c in out["cases"]}
    # cloud, judged by smoke's rows: predicted 10% (<= 0.8 x 20%), measured 40%: wrong
    assert by["cloud"]["chosen"].endswith('{"steps": 8}') and not by["cloud"]["right"]
    # smoke, judged by cloud's rows: the cheap one predicted 40%: the 64 steps, 8x the cheapest meeting it
    assert by["smoke"]["chosen"].endswith('{"steps": 64}') and by["smoke"]["right"] and not by["smoke"]["time_ok"]
    assert out["summary"]["cases"] == 2

    names = [v.name for v in validation.VARIANTS]
    assert len(names) >= 20 and len(set(names)) == len(names)
    assert not set(names) & set(builtin_scenes.BUILTIN)
    assert any(v.base == "vdb" for v in validation.VARIANTS)
    smoke = builtin_scenes.build("smoke")
    dark = validation.build_variant(validation.Variant("d", "smoke", albedo=0.3, density=0.5, g=0.6, width=20))
    m0, m1 = smoke.media[0], dark.media[0]
    assert m1.sigma_s / (m1.sigma_s + m1.sigma_a) == pytest.approx(np.full(3, 0.3))
    assert (m1.sigma_s + m1.sigma_a) == pytest.approx(0.5 * (m0.sigma_s + m0.sigma_a))
    assert m1.g == 0.6 and dark.camera.width == 20 and dark.camera.height == 20
    coarse = validation.build_variant(validation.Variant("c", "smoke", block=2, sun=(70.0, 200.0)))
    assert coarse.media[0].density.voxels.shape == (34, 34, 34)  # 32^3 and the padding
    assert coarse.lights[0].direction == pytest.approx(builtin_scenes.sun_direction(70.0, 200.0))
    moved = validation.build_variant(validation.Variant("m", "fog_point", move=(1.0, 0.0, 0.0)))
    assert moved.lights[0].position[0] == pytest.approx(-0.5)
    with pytest.raises(Exception, match="needs the imported VDB"):
        validation.build_variant(validation.Variant("v", "vdb"))


def test_the_gap_follows_the_scene_and_single_scattering_is_chosen_where_it_is_small():
    """With the committed model: a darker smoke has a smaller predicted multiple-scattering
    gap, so a loose budget takes a single-scattering method there and not on the smoke."""
    from participating_media.core.methods import all_methods, auto

    model = auto_model.load()
    gaps = []
    for albedo in (0.9, 0.3, 0.02):
        scene = validation.build_variant(validation.Variant("a", "smoke", albedo=albedo, width=12))
        gaps.append(auto_model.predicted_gap(model, analyse(scene)))
    assert all(a > b for a, b in itertools.pairwise(gaps)) and gaps[-1] < 0.02 and gaps[0] > 0.3
    dark = validation.build_variant(validation.Variant("a", "smoke", albedo=0.05, width=12))
    pick = auto.choose(dark, {"budget": 0.2}, model)
    assert pick.met and all_methods()[pick.method].role == "single"
    smoke = auto.choose(builtin_scenes.build("smoke", 12), {"budget": 0.2}, model)
    assert all_methods()[smoke.method].role == "multiple"


def test_fit_calibrates_the_gap_on_single_reference_rows():
    def row(scene, method, ref, err, own=None, floor=0.0, extra=None):
        return {"scene": scene, "method": method, "device": "cpu", "params": {}, "seconds": 0.01,
                "rel_rmse_scored": own if own is not None else err, "reference": ref, "noise_floor": floor,
                "width": 8, "height": 8, "extra": extra or {}}

    features = {"smoke": analyse(builtin_scenes.build("smoke", 16))}
    records = [row("smoke", "vpl", "reference", 0.10, floor=0.06),
               row("smoke", "single_reference", "single_reference", None, own=0.001, extra={"rel_rmse_vs_reference": 0.4}),
               row("smoke", "raymarch", "single_reference", None, own=0.05, extra={"rel_rmse_vs_reference": 0.42}),
               row("smoke", "a_new_method", "reference", 0.2)]  # a method auto has no code for joins by its rows
    m = auto_model.fit(records, features)
    s = features["smoke"].multiple_scattering
    gap = m["scene_gaps"]["smoke"]
    # the gap beyond the full solution's noise (0.06): sqrt(0.4^2 - 0.06^2)
    assert gap["gap"] == pytest.approx(np.sqrt(0.4**2 - 0.06**2))
    assert gap["c"] * s / (1 + gap["c"] * s) == pytest.approx(gap["gap"])
    preds = {p.method: p for p in auto_model.predict(m, features["smoke"], 64, 1)}
    assert preds["raymarch"].error == pytest.approx(0.05 * (1 - gap["gap"]) + gap["gap"])
    assert preds["vpl"].error == pytest.approx(0.08)  # its own scene: the fraction times the same gap
    assert preds["a_new_method"].error == pytest.approx(np.sqrt(0.2**2 - 0.06**2))


def test_judging_a_saved_run_again_uses_the_brute_force_it_holds(tmp_path):
    """--from: auto's choice (with the committed model) judged against a stored brute force."""
    from participating_media.commands import auto_validate
    from participating_media.core.methods import auto

    v = validation.VARIANTS[0]
    scene = validation.build_variant(v)
    model = auto_model.load()
    cands = auto.candidates(scene, model)
    rows = [{"key": auto_validate._key(p.method, p.params), "error": 0.5, "seconds": 1.0} for p in cands]
    chosen = auto.choose(scene, {"budget": 0.2}, model)
    for r in rows:  # the chosen setting met 20% at twice the time of the cheapest meeting it
        if r["key"] == auto_validate._key(chosen.method, chosen.params):
            r.update(error=0.1, seconds=2.0)
    rows.append({"key": "cheap", "error": 0.15, "seconds": 1.0})
    doc = {"meta": {}, "variants": [{"name": v.name, "ms_gap": 0.2, "candidates": rows}]}
    out = auto_validate.judge_run(doc, model, None)
    by_budget = {c["budget"]: c for c in out["cases"]}
    assert set(by_budget) == {0.05, 0.2}
    c20 = by_budget[0.2]
    assert c20["right"] and c20["time_ratio"] == pytest.approx(2.0) and c20["time_ok"] and c20["best"] == "cheap"
    assert by_budget[0.05]["best"] is None  # nothing measured meets 5%
    assert "Right (within budget" in auto_validate.table(out)
    json.dumps(out, default=float)


def test_resume_adds_only_the_settings_auto_now_picks_that_the_run_lacks(monkeypatch):
    """--resume on a saved run: auto's current choices missing from a variant are rendered
    against the same full solution and marked as added; a different full solution is refused."""
    from dataclasses import replace

    from participating_media.commands import auto_validate
    from participating_media.core.errors import InputError
    from participating_media.core.methods import auto
    from participating_media.operators import compare, pipeline

    pipeline.load_blender_methods()
    def row(method, params, seconds, error):  # a small model of quick settings (vpl would compile for 12 s)
        return {"scene": "fog_point", "method": method, "device": "gpu", "params": params, "seconds": seconds,
                "rel_rmse_scored": error, "reference": "reference", "width": 24, "height": 18, "extra": {}}

    model = auto_model.fit([row("raymarch", {"steps": 16, "light_steps": 4}, 0.01, 0.1),
                            row("analytic", {}, 0.002, 0.3), row("raymarch", {"steps": 64, "light_steps": 8}, 0.05, 0.005)],
                           {"fog_point": analyse(builtin_scenes.build("fog_point", 24))})
    v = replace({x.name: x for x in validation.VARIANTS}["fog_faint"], width=6)
    scene = validation.build_variant(v)
    # numpy renders: this checks the bookkeeping (the GPU's first draw costs ~10 s on llvmpipe)
    monkeypatch.setattr(auto_validate, "_timed",
                        lambda sc, m, p, k, frames=None: (pipeline.render(sc, m, "cpu", p), 0.01, [0.01, 0.01, 0.01]))
    _, _, floor, _ = compare.reference_image(scene, "reference", "standard", extra={"spp": 8, "target_noise": 0.2})
    chosen = {auto_validate._key(c.method, c.params) for c in (auto.choose(scene, {"budget": b}, model)
                                                               for b in (0.01, 0.05, 0.2))}
    entry = {"name": v.name, "ms_gap": 0.005, "reference": {"noise_floor": floor},
             "candidates": [{"key": "kept", "error": 0.1, "seconds": 1.0}], "pruned": []}
    added = auto_validate.fill_missing(entry, v, None, (model,), 8, 0.2)
    assert set(added) == chosen and entry["candidates"][0]["key"] == "kept"
    new = entry["candidates"][1:]
    assert all(c["added"]["when"] and c["seconds"] > 0 and c["error"] >= 0 for c in new)
    assert auto_validate.fill_missing(entry, v, None, (model,), 8, 0.2) == []  # nothing left to add
    entry2 = {**entry, "candidates": [], "reference": {"noise_floor": floor + 0.5}}
    with pytest.raises(InputError, match="not the run's"):
        auto_validate.fill_missing(entry2, v, None, (model,), 8, 0.2)


@pytest.fixture(scope="module")
def reduced_run():
    """A reduced held-out validation (3 variants at 12 px, a quicker full solution): auto's
    choices measured against brute force over every candidate, timed fairly (a warm-up, the
    median of 3 frames, the choice and the cheapest re-timed interleaved). The full runs (25
    and 24 variants) are in the README's auto section."""
    from dataclasses import replace

    from participating_media.commands import auto_validate
    from participating_media.operators import pipeline

    pipeline.load_blender_methods()
    model = auto_model.load()
    by_name = {v.name: v for v in validation.VARIANTS}
    doc = {"meta": {}, "variants": []}
    small = {n: replace(by_name[n], width=12) for n in ("fog_faint", "smoke_faint", "fog_dark")}
    for v in small.values():
        doc["variants"].append(auto_validate.measure_variant(v, None, model, 512, 0.03))
    cases = [c for e in doc["variants"] for c in auto_validate.judge(e, validation.build_variant(small[e["name"]]), model)]
    s = validation.summary(cases)
    return s, auto_validate.table({**doc, "cases": cases, "summary": s})


@pytest.mark.slow
def test_held_out_reduced_the_chosen_error_is_within_the_budget(reduced_run):
    s, text = reduced_run
    assert s["cases"] >= 6
    assert s["right_fraction"] >= 0.9, text


@pytest.mark.slow
def test_held_out_reduced_the_chosen_time_is_within_2x_of_brute_force(reduced_run):
    s, text = reduced_run
    assert s["time_ok_fraction"] >= 0.9, text


def test_rows_not_retimed_are_put_on_the_retimed_clock_of_their_method_and_scene():
    from participating_media.commands.auto_fit import with_times

    def rec(scene, vpls, seconds):
        return {"scene": scene, "method": "vpl", "device": "gpu", "params": {"vpls": vpls}, "seconds": seconds}

    records = [rec("smoke", 256, 0.05), rec("smoke", 4096, 1.5), rec("smoke", 16384, 6.0), rec("cloud", 16384, 4.0)]
    times = {"times": [{"scene": "smoke", "method": "vpl", "params": {"vpls": 256}, "device": "gpu", "seconds": 0.4},
                       {"scene": "smoke", "method": "vpl", "params": {"vpls": 4096}, "device": "gpu", "seconds": 6.0}]}
    out = with_times(records, times)
    assert [r["seconds"] for r in out[:2]] == [0.4, 6.0]
    # 16384 on smoke: the median of smoke's ratios (8 and 4) = 6 times its bench frame; cloud has none: kept
    assert out[2]["seconds"] == pytest.approx(36.0) and out[2]["time_scaled"] == pytest.approx(6.0)
    assert out[3]["seconds"] == 4.0 and "time_scaled" not in out[3]
    assert with_times(records, times, scale_rest=False)[2]["seconds"] == 6.0



def test_variants_as_training_rows_leave_the_judged_variant_out():
    """--train-on-others: a measured variant becomes rows (a single-scattering row's own error
    inverted from e = e_own (1 - gap) + gap) and a gap, and the model a variant is judged with
    holds the others' rows, never its own."""
    from participating_media.core.methods import all_methods

    refs = {n: s.reference for n, s in all_methods().items()}
    model = auto_model.load()
    data = {}
    for v in validation.VARIANTS[:2]:
        f = analyse(validation.build_variant(v))
        entry = {"name": v.name, "ms_gap": 0.3, "width": 24, "height": 18,
                 "candidates": [{"method": "raymarch", "params": {"steps": 64, "light_steps": 8}, "error": 0.44,
                                 "measured": 0.45, "seconds": 0.01},
                                {"method": "vpl", "params": {"vpls": 256}, "error": 0.05, "seconds": 0.5},
                                {"method": "dsm", "params": {"map_size": 4096}, "error": None, "seconds": None}]}
        data[v.name] = loso.variant_rows(entry, f, refs)
    rows, gap = data[validation.VARIANTS[0].name]
    assert [r["method"] for r in rows] == ["raymarch", "vpl"]  # unmeasured settings are not rows
    assert rows[0]["own_reference"] == "single_reference" and rows[0]["own_error"] == pytest.approx(0.2)
    assert rows[1]["own_reference"] == "reference" and rows[1]["own_error"] is None
    assert gap["gap"] == 0.3 and gap["c"] == pytest.approx(0.3 / (gap["multiple_scattering"] * 0.7))
    m = loso.with_variants(model, data, leave_out=validation.VARIANTS[0].name)
    scenes = {r["scene"] for r in m["rows"]}
    assert validation.VARIANTS[1].name in scenes and validation.VARIANTS[0].name not in scenes
    assert validation.VARIANTS[0].name not in m["scene_gaps"] and len(m["rows"]) == len(model["rows"]) + 2
    assert len(auto_model.load()["rows"]) == len(model["rows"])  # the model itself is not changed


def test_held_out_sets_are_disjoint_and_large_enough():
    """Each held-out set has at least 20 variants (the issue's floor), no name twice across the
    sets (a saved run is judged by name), and none is a training scene."""
    names = [v.name for v in validation.ALL_VARIANTS]
    assert len(names) == len(set(names))
    assert all(len(s) >= 20 for s in validation.SETS.values())
    assert not set(names) & set(builtin_scenes.BUILTIN)
