"""The benchmark runner end to end on tiny images, the reference cache and render --compare."""

import json

import numpy as np
import pytest
from participating_media.commands import main
from participating_media.core import methods
from participating_media.core.evaluation import benchmark
from participating_media.core.model import builtin_scenes


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PM_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_cache_folder_is_pm_cache_or_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("PM_CACHE", str(tmp_path / "x"))
    assert benchmark.cache_dir() == tmp_path / "x"
    monkeypatch.delenv("PM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert benchmark.cache_dir() == tmp_path / "xdg" / "participating-media"


def test_quick_bench_writes_json_chart_and_report(cache, tmp_path):
    js, chart, rep = tmp_path / "b.json", tmp_path / "c.png", tmp_path / "r.md"
    argv = ["bench", "--quick", "--scenes", "smoke", "--methods", "absorption", "single_reference", "reference",
            "--width", "12", "--sweep-points", "2", "--cycles-spp", "1", "--device", "cpu",
            "--json", str(js), "--chart", str(chart), "--report", str(rep)]
    assert main(argv) == 0
    data = json.loads(js.read_text())
    recs = data["records"]
    for r in recs:
        for key in ("scene", "method", "device", "params", "seconds", "rel_rmse", "p95", "flip", "reference"):
            assert key in r
        assert r["seconds"] > 0 and np.isfinite(r["rel_rmse"])
        assert r["rel_rmse_scored"] >= r["noise_floor"]
    absorption = sorted((r for r in recs if r["method"] == "absorption"), key=lambda r: r["params"]["steps"])
    assert [r["params"]["steps"] for r in absorption] == [8, 512]
    assert absorption[0]["rel_rmse"] > absorption[1]["rel_rmse"]
    assert all(r["reference"] == "absorption_reference" for r in absorption)
    refs = [r for r in recs if r["method"] == "reference"]
    assert len(refs) == 2 and refs[0]["rel_rmse"] > refs[1]["rel_rmse"]  # 4 spp noisier than 64 spp
    assert any(r["method"] == "single_reference" for r in recs)
    if "cycles" in methods.all_methods():
        peers = [r for r in recs if r["peer"] and r["method"] == "cycles"]
        # all bounces against the full solution, one bounce against single_reference
        assert {(bool(r["params"].get("single")), r["reference"]) for r in peers} == {
            (False, "reference"), (True, "single_reference")}
    else:
        assert any("cycles" in n for n in data["notes"])
    assert chart.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # every row has its error against the full solution (the chart's main row)
    full = benchmark.curves(recs, "full")["smoke"]
    assert any(label.startswith("absorption") for label in full)
    assert any(label.startswith("single_reference") for label in full)
    text = rep.read_text()
    assert "## smoke" in text and "| absorption |" in text
    # the references are now cached in the one cache folder
    assert len(list((cache / "references").glob("*.npz"))) >= 3


def test_reference_cache_round_trip(cache):
    from participating_media.operators import compare

    scene = builtin_scenes.build("smoke", 10, 10)
    a, _, floor_a, cached_a = compare.reference_image(scene, "reference", "quick")
    b, info_b, floor_b, cached_b = compare.reference_image(scene, "reference", "quick")
    assert not cached_a and cached_b
    np.testing.assert_array_equal(a, b)
    assert floor_a == floor_b > 0
    assert info_b["stderr"].shape == (10, 10, 3)
    # another scene (different fingerprint) is another entry
    other = builtin_scenes.build("smoke", 10, 12)
    assert not compare.reference_image(other, "absorption_reference")[3]


def test_render_compare_adds_the_error_to_the_json_line(cache, tmp_path, capsys):
    out = tmp_path / "a.exr"
    assert main(["render", "--scene", "smoke", "--width", "16", "--method", "absorption", "--steps", "4",
                 "--device", "cpu", "--out", str(out), "--json", "--compare"]) == 0
    captured = capsys.readouterr()
    line = json.loads(captured.out.strip().splitlines()[-1])
    cmp = line["compare"]
    assert cmp["reference"] == "absorption_reference" and cmp["rel_rmse"] > 0.01
    assert "rel RMSE" in captured.err


def test_chart_rows_measure_against_the_full_solution_and_the_own_reference():
    """A single-scattering row is on the top row with its error against all orders and on
    the bottom row with its error against single_reference; a Cycles one-bounce row is
    labelled apart from the all-bounce one."""
    rows = [
        {"scene": "s", "method": "raymarch", "device": "gpu", "params": {"steps": 8}, "seconds": 0.1,
         "rel_rmse_scored": 0.01, "reference": "single_reference", "extra": {"rel_rmse_vs_reference": 0.4}},
        {"scene": "s", "method": "cycles", "device": "cpu", "params": {"spp": 4}, "seconds": 2.0, "peer": True,
         "rel_rmse_scored": 0.2, "reference": "reference", "extra": {}},
        {"scene": "s", "method": "cycles", "device": "cpu", "params": {"spp": 4, "single": True}, "seconds": 1.0,
         "peer": True, "rel_rmse_scored": 0.15, "reference": "single_reference",
         "extra": {"rel_rmse_vs_reference": 0.45}},
    ]
    full, own = benchmark.curves(rows, "full")["s"], benchmark.curves(rows, "own")["s"]
    assert full["raymarch (gpu)"] == [(0.1, 0.4)]
    assert own["raymarch (gpu) vs single_reference"] == [(0.1, 0.01)]
    assert full["peer: cycles (cpu)"] == [(2.0, 0.2)]
    assert full["peer: cycles, 1 bounce (cpu)"] == [(1.0, 0.45)]
    assert own["peer: cycles, 1 bounce (cpu) vs single_reference"] == [(1.0, 0.15)]


def test_equal_error_study_measures_methods_and_cycles_against_one_referee(cache):
    from participating_media.commands.bench import equal_error_study
    from participating_media.core.evaluation.equal_error import report_rows
    from participating_media.operators import pipeline

    pipeline.load_blender_methods()
    if "cycles" not in methods.all_methods():
        pytest.skip("no cycles method here")
    study = equal_error_study("fog_point", 16, peer_spps=(4,), method_names=["raymarch", "analytic"], repeats=1,
                              quality="quick", variants=["march"])
    assert [(r["method"], r["light_transmittance"]) for r in study["methods"]] == [("raymarch", "march"),
                                                                                   ("analytic", "-")]
    assert all(p["params"]["light_transmittance"] == "march" for p in study["methods"][0]["points"])
    assert study["referee"].startswith("single_reference")
    raymarch = study["methods"][0]
    errors = [p["error"] for p in raymarch["points"]]
    target = study["peer_points"][0]["error"]
    assert all(np.isfinite(errors)) and target > min(errors)  # 4 spp Cycles is noisier than the converged sweep
    # the sweep stops at its first point below Cycles' error: the costlier ones would change no speed-up
    assert errors[-1] <= target and all(e > target for e in errors[:-1])
    assert len(errors) < len(methods.get("raymarch").sweep)
    assert raymarch["speedups"][0]["method_seconds"] is not None
    text = "\n".join(report_rows(study))
    assert "| raymarch |" in text and "speed-up at Cycles 4 spp" in text


def test_variants_are_the_choices_of_the_light_transmittance_parameter():
    from participating_media.commands.bench import VARIANT_PARAM, method_variants

    raymarch, analytic = methods.get("raymarch"), methods.get("analytic")
    choices = next(p.choices for p in raymarch.parameters if p.name == VARIANT_PARAM)
    assert method_variants(raymarch) == [{VARIANT_PARAM: c} for c in choices] and len(choices) > 1
    assert method_variants(raymarch, ["march"]) == [{VARIANT_PARAM: "march"}]
    assert method_variants(analytic) == [{}]


def test_budget_shares_what_is_left_over_the_slots_left():
    from participating_media.commands.bench import Budget

    b = Budget(100.0, 4)
    assert b.share() == 25.0
    b.spent += 10.0  # a cheap slot leaves time to the others
    b.close_slot()
    assert b.share() == 30.0
    assert Budget(None, 3).share() == float("inf")
    w = Budget(100.0, 1 + 4)  # one method sweep and one Cycles curve of weight 4
    assert w.share(4) == 80.0 and w.share() == 20.0
    list(w.slot([1], weight=4))
    assert w.slots_left == 1 and w.share() == pytest.approx(100.0 - w.spent)


def test_a_reduced_reference_is_compared_on_box_filtered_images(cache, tmp_path):
    """The path tracer at a smaller width: every image measured against it is box-filtered to
    its size and scored no lower than the resampling floor, which the notes state."""
    js = tmp_path / "b.json"
    argv = ["bench", "--quick", "--scenes", "smoke", "--methods", "absorption", "reference", "--width", "16",
            "--reference-width", "8", "--sweep-points", "1", "--no-cycles", "--device", "cpu", "--no-flip",
            "--json", str(js), "--chart", str(tmp_path / "c.png")]
    assert main(argv) == 0
    data = json.loads(js.read_text())
    row = next(r for r in data["records"] if r["method"] == "absorption")
    assert row["width"] == 16 and "reference_width" not in row["extra"]  # its own reference is full size
    full = row["extra"]["rel_rmse_vs_reference"]
    floor = next(float(n.rsplit(" ", 1)[1]) for n in data["notes"] if "resampling floor" in n)
    assert floor > 0 and full >= floor
    path_row = next(r for r in data["records"] if r["method"] == "reference")
    assert path_row["width"] == 8  # the path tracer's own sweep runs at the reduced size
    assert not any(r["peer"] for r in data["records"])


def test_a_budget_slot_stops_where_its_share_is_spent_and_counts_its_time():
    import time

    from participating_media.core.evaluation.timing import Budget

    b, stops = Budget(0.05, 2), []
    ran = []
    for x in b.slot([1, 2, 3], lambda i, share: stops.append((i, share))):
        time.sleep(0.03)  # each point takes longer than the slot's 0.025 s share
        ran.append(x)
    assert ran == [1] and stops == [(1, 0.025)] and b.spent >= 0.03
    assert list(Budget(None, 1).slot([1, 2, 3])) == [1, 2, 3]


def _doc(rows, studies=(), notes=(), width=256):
    return {"meta": {"width": width}, "records": list(rows), "notes": list(notes), "equal_error": list(studies),
            "sky": {}}


def _row(scene, method, seconds, err, **params):
    return {"scene": scene, "method": method, "device": "gpu", "params": params, "seconds": seconds,
            "rel_rmse": err, "rel_rmse_scored": err, "p95": err, "flip": None, "bias": 0.0, "noise_floor": 0.0,
            "reference": "single_reference", "peer": method == "cycles", "extra": {}, "warnings": []}


def test_bench_from_merges_jsons_later_rows_replacing_a_scene_x_method(tmp_path):
    study_a = {"scene": "shafts", "width": 256, "height": 192, "referee": "single_reference", "referee_floor": 0.002,
               "peer_points": [{"spp": "16", "seconds": 3.0, "error": 0.06}],
               "methods": [{"method": "raymarch", "light_transmittance": "march", "points": [], "speedups": []}]}
    study_b = dict(study_a, methods=[{"method": "shadowmap", "light_transmittance": "-", "points": [],
                                      "speedups": []}])
    a = _doc([_row("smoke", "raymarch", 0.1, 0.05, steps=8), _row("smoke", "raymarch", 0.2, 0.02, steps=16),
              _row("smoke", "lpv", 0.3, 0.2), _row("cloud", "lpv", 0.3, 0.3)], [study_a], ["from a"])
    b = _doc([_row("smoke", "lpv", 0.05, 0.1, cells=32), _row("smoke", "illumnet", 0.4, 0.15)], [study_b])
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    js, chart, rep = tmp_path / "m.json", tmp_path / "m.png", tmp_path / "m.md"
    assert main(["bench", "--from", str(pa), str(pb), "--json", str(js), "--chart", str(chart),
                 "--report", str(rep)]) == 0
    merged = json.loads(js.read_text())
    got = sorted((r["scene"], r["method"], r["seconds"]) for r in merged["records"])
    # smoke x lpv replaced by b's row; cloud x lpv (not in b) and smoke x raymarch kept; illumnet added
    assert got == [("cloud", "lpv", 0.3), ("smoke", "illumnet", 0.4), ("smoke", "lpv", 0.05),
                   ("smoke", "raymarch", 0.1), ("smoke", "raymarch", 0.2)]
    # a study covering other methods of the same scene is kept beside the earlier one (own Cycles timings)
    assert [m["method"] for st in merged["equal_error"] for m in st["methods"]] == ["raymarch", "shadowmap"]
    assert [s["file"] for s in merged["meta"]["sources"]] == [str(pa), str(pb)]
    assert merged["notes"] == [f"{pa}: from a"]
    assert chart.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = rep.read_text()
    assert "| illumnet |" in text and "| lpv |" in text and "Equal-error" in text
    assert f"From `{pb}`" in text and f"  - `{pa}`: width: 256" in text
    # a later study of the same scene and methods replaces the earlier one
    pc = tmp_path / "c.json"
    pc.write_text(json.dumps(_doc([], [dict(study_a, referee_floor=0.001)])))
    assert main(["bench", "--from", str(pa), str(pc), "--json", str(js)]) == 0
    studies = json.loads(js.read_text())["equal_error"]
    assert len(studies) == 1 and studies[0]["referee_floor"] == 0.001


def test_bench_from_refuses_what_it_cannot_read(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["bench", "--from", str(bad), "--json", str(tmp_path / "o.json")]) == 2
    assert "not JSON" in capsys.readouterr().err
    assert main(["bench", "--from", str(tmp_path / "missing.json"), "--chart", str(tmp_path / "c.png")]) == 2
    assert "no such file" in capsys.readouterr().err
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"records": [{"method": "x"}]}))
    assert main(["bench", "--from", str(wrong), "--json", str(tmp_path / "o.json")]) == 2
    assert "without scene" in capsys.readouterr().err
    assert main(["bench", "--from", str(wrong)]) == 2
    assert main(["bench", "--scenes", "smoke", "--chart", str(tmp_path / "c.png")]) == 2  # --json required


def test_plan_stochastic_predicts_time_and_noise_and_caps_to_fit():
    """Two probes give the fixed and per-spp cost; noise falls as 1/sqrt(spp); over the cap the
    spp drops to the largest power of two that fits and the floor rises accordingly."""
    # 2 s fixed + 0.01 s per spp; 10% noise at 24 spp; target 2%
    plan = benchmark.plan_stochastic(((8, 2.08), (24, 2.24)), 0.10, 8192, 0.02, 64, 16, None)
    assert plan.fixed_seconds == pytest.approx(2.0) and plan.per_spp_seconds == pytest.approx(0.01)
    seed_spp = 24 * (0.10 / (0.02 * np.sqrt(2.0))) ** 2  # 300 -> 304 in passes of 16
    assert plan.seconds == pytest.approx(2 * (2.0 + 0.01 * 304))
    assert plan.floor == pytest.approx(0.10 * np.sqrt(24 / 304) / np.sqrt(2.0)) and plan.floor < 0.02
    assert not plan.capped and seed_spp < 304
    capped = benchmark.plan_stochastic(((8, 2.08), (24, 2.24)), 0.10, 8192, 0.02, 64, 16, 8.0)
    assert capped.capped and capped.spp == 256 and capped.seconds <= 8.0  # 2 x (2 + 1.28) s
    assert capped.floor > plan.floor and capped.uncapped_seconds == pytest.approx(plan.seconds)
    # nothing fits: the smallest capped spp, still said to be capped
    assert benchmark.plan_stochastic(((8, 2.08), (24, 2.24)), 0.10, 8192, 0.02, 64, 16, 1.0).spp == 256


def test_the_noise_floor_is_removed_in_quadrature():
    from participating_media.core.evaluation import metrics as M

    rng = np.random.default_rng(3)
    truth = np.ones((64, 64, 4), np.float32)
    reference = truth.copy()
    reference[..., :3] += rng.normal(0.0, 0.05, (64, 64, 3)).astype(np.float32)  # a 5% noisy referee
    image = truth.copy()
    image[..., :3] *= 1.10  # 10% too bright
    floor = M.rel_rmse(reference, truth, M.medium_mask(truth))
    raw = M.compare(image, reference, floor=floor, with_flip=False)
    removed = M.compare(image, reference, floor=floor, with_flip=False, remove_floor=True)
    assert raw["rel_rmse_scored"] == pytest.approx(np.hypot(0.1, 0.05), rel=0.05)  # the referee's noise added
    assert removed["rel_rmse_scored"] == pytest.approx(0.1, rel=0.03) and not removed["at_noise_floor"]
    # an image as good as the truth is scored at the floor, not below
    exact = M.compare(truth, reference, floor=floor, with_flip=False, remove_floor=True)
    assert exact["rel_rmse_scored"] == pytest.approx(floor) and exact["at_noise_floor"]


def test_a_capped_path_tracer_reference_says_so_and_is_found_again(cache, tmp_path, capsys):
    """--reference-minutes: the path tracer's predicted time over the cap lowers its spp; the
    note gives the floor it reached, the rows measure against it with that floor removed in
    quadrature, and a second run finds the capped entry in the cache (no probes)."""
    js = tmp_path / "b.json"
    argv = ["bench", "--scenes", "smoke", "--methods", "absorption", "--width", "12", "--reference-width", "12",
            "--sweep-points", "1", "--no-cycles", "--no-equal-error", "--no-sky", "--reference-minutes", "0.0001",
            "--budget-minutes", "0", "--device", "cpu", "--no-flip", "--json", str(js), "--chart",
            str(tmp_path / "c.png")]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "predicted" in err and "capped at 256 spp" in err
    data = json.loads(js.read_text())
    assert data["meta"]["reference_minutes"] == 0.0001
    note = next(n for n in data["notes"] if "capped at 256 spp" in n)
    assert "noise floor about" in note
    entries = [json.loads(p.read_text()) for p in (cache / "references").glob("*.json")]
    capped = [e for e in entries if e["method"] == "reference"]
    assert [e["params"]["spp"] for e in capped] == [256] and capped[0]["info"]["spp"] <= 256
    row = next(r for r in data["records"] if r["method"] == "absorption")
    assert row["extra"]["rel_rmse_vs_reference"] >= capped[0]["info"]["noise_floor"] > 0.02
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "predicted" not in err.split("absorption_reference")[0]  # the capped entry came from the cache
    assert any("capped at 256 spp (cached)" in n for n in json.loads(js.read_text())["notes"])


def test_references_only_computes_what_the_run_needs_and_then_nothing(cache, tmp_path, capsys):
    argv = ["bench", "--references-only", "--scenes", "fog_point", "--methods", "absorption", "--width", "32",
            "--reference-width", "8", "--no-equal-error", "--reference-minutes", "0.0001"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    # single_reference at 32 and 8 px, the path tracer at 8 px, the absorption reference at 32 px
    assert "4 needed, 0 cached, 4 to compute" in err
    # deterministic ones predicted from a render at 1/8 of the width, the path tracer from its probes
    assert "absorption_reference, predicted" in err and "at 8x6 x16 pixels" in err
    assert "fog_point 8x6: computing reference, predicted" in err and "capped at 256 spp" in err
    # a deterministic reference cannot trade accuracy for time: over 6x the cap it is not computed, said
    assert "absorption_reference at 32x24 not computed: predicted" in err
    assert "single_reference at 32x24 not computed: predicted" in err
    assert "bench:" not in err  # no sweep ran
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "4 needed, 2 cached, 2 to compute" in err  # the capped path tracer found again
    # and the two predictions, without probing again
    assert sum("computing" in ln and "x16 pixels, stored" in ln for ln in err.splitlines()) == 2
    assert main(argv[:-1] + ["1"]) == 0  # a cap they fit in: computed, then cached
    capsys.readouterr()
    assert main(argv[:-1] + ["1"]) == 0
    assert "4 needed, 4 cached, 0 to compute" in capsys.readouterr().err


def test_the_equal_error_studys_cycles_settings_run_past_the_budget_and_count(cache):
    """The one-bounce Cycles settings the equal-error study needs are rendered in the sweep
    even where its budget share stops the curve (timed once, reused by the study)."""
    from participating_media.commands import bench
    from participating_media.operators import pipeline

    pipeline.load_blender_methods()
    if "cycles" not in methods.all_methods():
        pytest.skip("no cycles method here")
    bench._PEER_RUNS.clear()
    records, notes = bench.run_bench(["fog_point"], ["absorption"], True, 12, device="cpu", sweep_points=1,
                                     cycles_spp=(1, 2), with_flip=False, budget_seconds=1e-3,
                                     study_spps={"fog_point": (2,)})
    spps = {single: [r["params"]["spp"] for r in records if r["peer"] and bool(r["params"].get("single")) == single]
            for single in (False, True)}
    assert spps == {False: [1], True: [1, 2]}
    assert any("2 spp rendered past the budget share for the equal-error study" in n for n in notes)
    scene = builtin_scenes.build("fog_point", 12)
    assert any(k[0] == scene.fingerprint() and ("spp", 2) in k[1] for k in bench._PEER_RUNS)


def test_time_frames_stops_repeating_a_slow_frame():
    import time

    from participating_media.core.evaluation.timing import time_frames

    calls = []

    def render():
        calls.append(1)
        time.sleep(0.02)

    _, t = time_frames(render, warmup=1, repeats=5, repeat_seconds=0.03)
    assert len(calls) == 3 and t["repeats"] == 2  # the warm-up, then frames until 0.03 s were timed
    calls.clear()
    _, t = time_frames(render, warmup=1, repeats=3)
    assert len(calls) == 4 and t["repeats"] == 3


def test_a_method_too_costly_for_its_share_runs_on_the_first_scene_only(cache):
    from participating_media.commands import bench

    records, notes = bench.run_bench(["smoke", "fog_point"], ["absorption"], True, 8, device="cpu", sweep_points=2,
                                     with_flip=False, budget_seconds=1e-3, with_peer=False)
    assert {r["scene"] for r in records if r["method"] == "absorption"} == {"smoke"}
    assert any(n.startswith("fog_point/absorption: skipped by the budget (its first point took") and "on smoke" in n
               for n in notes)
    # without a budget nothing is skipped
    records, _ = bench.run_bench(["smoke", "fog_point"], ["absorption"], True, 8, device="cpu", sweep_points=1,
                                 with_flip=False, with_peer=False)
    assert {r["scene"] for r in records} == {"smoke", "fog_point"}


def test_a_reduced_full_solution_that_cannot_tell_images_apart_is_left_off_the_chart():
    # fog_point at 64 px: the resampling floor is 4.8 (one pixel ray past a lamp), so neither a
    # method measured against that reference nor a single-scattering method's "vs all orders"
    # says anything; below the bound both are charted as before
    from participating_media.core.evaluation import benchmark as B

    big, small = B.MAX_RESAMPLE_FLOOR * 2, B.MAX_RESAMPLE_FLOOR / 2
    full = {"reference": B.FULL_SOLUTION, "rel_rmse_scored": 0.3, "extra": {"resample_floor": big}}
    single = {"reference": "single_reference", "rel_rmse_scored": 0.01,
              "extra": {"rel_rmse_vs_reference": 0.4, "full_resample_floor": big}}
    assert B.error_against(full, "full") is None and B.error_against(full, "own") is None
    assert B.error_against(single, "full") is None and B.error_against(single, "own") == 0.01
    full["extra"]["resample_floor"] = small
    single["extra"]["full_resample_floor"] = small
    assert B.error_against(full, "full") == 0.3 and B.error_against(single, "full") == 0.4
