"""``cli.py auto-validate``: auto on held-out scene variants, against brute force.

    cli.py auto-validate --json RUN.json [--variants NAME ...] [--vdb PATH] [--spp N] [--noise F]
    cli.py auto-validate --from RUN.json [--json OUT.json] [--model MODEL.json]

For every variant of core/analysis/validation.py (the built-in scenes with other densities,
albedos, anisotropies, lights, grid sizes and view sizes, and the imported VDB), it renders
the full solution (``reference``: two seeds, at most --spp samples per pixel or --noise
relative noise), ``single_reference`` (to tell where multiple scattering adds less than
1%), and every candidate of auto's model (every method and setting with rows that takes
the scene), each timed (a second frame when the first took under a second: shaders
compiled) and measured against the full solution beyond its noise (in quadrature). Then
auto chooses for each budget (5%, 20%, and 1% where multiple scattering adds < 1%) and the
choice is judged against the brute force (core/analysis/validation.py verdict).

The document is rewritten after every variant (a long run keeps what it measured).
``--from`` judges a saved run again with the current (or --model) model without rendering:
auto's choice is one of the brute-forced settings as long as the model's candidates are.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from pathlib import Path

from ..core.errors import InputError

DEFAULT_SPP = 2048
DEFAULT_NOISE = 0.02


def add_parser(sub):
    p = sub.add_parser("auto-validate", help="auto on held-out scene variants against brute force over every setting")
    p.add_argument("--json", metavar="FILE", help="write the run (candidates, choices, verdicts) here")
    p.add_argument("--from", dest="from_run", nargs="+", metavar="RUN.json",
                   help="judge a saved run again without rendering (several: their variants merged, e.g. the parts "
                        "of a run made in parallel processes)")
    p.add_argument("--model", metavar="MODEL.json", help="auto's model to judge with (default: core/analysis/auto_model.json)")
    p.add_argument("--train-on-others", action="store_true",
                   help="with --from: judge each variant with the model plus the run's other variants as training "
                        "rows (leave one variant out)")
    p.add_argument("--also-model", nargs="+", default=[], metavar="MODEL.json",
                   help="models whose choices are measured too (so that --from can judge them)")
    p.add_argument("--variants", nargs="+", help="only these variants (default: all of --set)")
    p.add_argument("--set", dest="which", default="s4", choices=("s4", "s5", "s6", "s7", "s8", "s9", "s10"),
                   help="the held-out set (core/analysis/validation.py SETS): s4 the first, s5 the second, s6 the third, "
                        "s7 the fourth, s8 the fifth, s9 the sixth, s10 the seventh")
    p.add_argument("--frames", type=int, default=FRAMES, help="timed frames per setting after its warm-up (median)")
    p.add_argument("--rounds", type=int, default=PAIR_ROUNDS,
                   help="interleaved rounds re-timing auto's choice against the brute-force cheapest")
    p.add_argument("--probe", choices=("on", "own", "off"), default="on",
                   help="on: auto measures on each variant the gap by a short path trace (its gap_probe "
                        "parameter) and its candidates against that trace (its probe parameter) before choosing, as "
                        "by default; own: session 7's probe, the single-scattering candidates' own errors, as s8 was "
                        "judged; off: the model's predictions alone, as the sets before s8 were judged")
    p.add_argument("--method-factors", choices=("on", "off"), default="on",
                   help="with the truth probe: raise a method's unmeasured settings by the factor its measured "
                        "ones are off (core/analysis/truth_probe.py method_factors; on by default)")
    p.add_argument("--references-only", action="store_true",
                   help="only render (into the cache) the variants' full solutions and single_reference")
    p.add_argument("--vdb", metavar="PATH", help="the OpenVDB file of the vdb variants (default: ../shared/data/smoke.vdb)")
    p.add_argument("--spp", type=int, default=DEFAULT_SPP, help="most samples per pixel of the full solution (two seeds)")
    p.add_argument("--noise", type=float, default=DEFAULT_NOISE, help="relative noise the full solution may stop at")
    p.add_argument("--table", metavar="FILE.md", help="write the Markdown table here")
    p.add_argument("--cap", type=float, metavar="SECONDS",
                   help="do not render settings predicted (calibrated in the run) slower than this, but auto's "
                        "choices: they are listed as capped, and 'none meets the budget' then means none under the cap")
    p.add_argument("--resume", action="store_true",
                   help="keep the variants the --json file already holds and measure only the others, and on the "
                        "kept ones the settings auto now chooses that they lack (marked 'added')")
    p.add_argument("--calibrate", nargs="+", default=[], metavar="RUN.json",
                   help="seed the run's time calibration from earlier runs")
    p.add_argument("--savings", type=int, metavar="WIDTH",
                   help="instead: per built-in scene, auto's choice at 1/5/20%% and the time it saves against "
                        "the chosen method's defaults, both measured at this width, interleaved")
    p.set_defaults(func=run)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _key(method: str, params: dict) -> str:
    from ..core.analysis.auto_model import setting_key

    return setting_key(method, params)


def _vdb_medium(path):
    from ..core.model.media import Medium
    from ..operators.vdb_io import read_vdb

    loaded = read_vdb(path)
    return Medium.from_principled(loaded.grid, color=0.9, density_scale=2.0, name="vdb")


def default_vdb() -> Path:
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "smoke.vdb"


def selected(names, which: str = "s4"):
    from ..core.analysis import validation

    if not names:
        return list(validation.SETS[which])
    by_name = {v.name: v for v in validation.ALL_VARIANTS}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise InputError(f"unknown variant(s) {', '.join(unknown)}; variants: {', '.join(by_name)}")
    return [by_name[n] for n in names]


#: whether auto measures candidates on the scene (its ``probe`` parameter: against the gap
#: probe's trace, core/analysis/truth_probe.py, or their own errors, own_probe.py) and the gap
#: (``gap_probe``, core/analysis/gap_probe.py) in this run's choices (--probe)
PROBE = {"on": True, "gap": True}


def choice(scene, budget: float, model):
    """auto's Choice for ``scene`` at ``budget`` with ``model``, probing as --probe says (with
    the pipeline's renderer: the GPU families, as a render would)."""
    from ..core.methods import auto
    from ..operators import pipeline

    on = PROBE["on"]
    return auto.choose(scene, {"budget": budget, "probe": on, "gap_probe": PROBE["gap"]}, model,
                       render=pipeline.probe_renderer("auto") if on else None)


_SEEN: set = set()  # (method, params) keys run in this process: their shaders are compiled
#: measured / predicted seconds per (method, homogeneous) in this run: the run's own load and
#: what the training rows did not see (a method far slower on grids at this load)
_RATIOS: dict = {}

#: a candidate is not rendered when every budget already has a measured setting meeting it
#: and it is predicted (times scaled by this run's measured / predicted) this many times
#: slower than the slowest of those: it cannot be the cheapest unless its time is mispredicted
#: by that factor
PRUNE = 4.0


#: timed frames per setting after its warm-up (the median is its time)
FRAMES = 3
#: rounds of the interleaved re-timing of auto's choice and the brute-force cheapest
PAIR_ROUNDS = 5


def _frame(scene, method, params):
    from ..operators import pipeline

    t = time.perf_counter()
    r = pipeline.render(scene, method, "auto", params)
    return r, time.perf_counter() - t


def _timed(scene, method, params, key, frames: int | None = None):
    """(result, median seconds, the frames' seconds) of a setting on this scene: a warm-up
    frame (shader compiles, this scene's maps and uploads), then ``frames`` (FRAMES) timed
    frames, one after the other; their median is the setting's time."""
    _SEEN.add(key)
    result, _ = _frame(scene, method, params)
    times = []
    for _ in range(max(1, frames or FRAMES)):
        result, seconds = _frame(scene, method, params)
        times.append(seconds)
    return result, statistics.median(times), times


def fair_pairs(entry: dict, scene, models, rounds: int | None = None) -> int:
    """Where a model's choice (within budget) and the brute-force cheapest setting meeting
    the budget differ, time both again interleaved in this process (a warm-up of each, then
    ``rounds`` rounds of one frame each), so that the two are compared at the same load;
    stored in entry["pairs"] (validation.verdict judges on them). Returns how many pairs."""
    from ..core.analysis import validation

    by_key = {c["key"]: c for c in entry["candidates"]}
    pairs = entry.setdefault("pairs", {})
    n = 0
    for m in models:
        for budget in validation.budgets_for(entry["ms_gap"]):
            c = choice(scene, budget, m)
            key = _key(c.method, c.params)
            best = validation.cheapest_meeting(entry["candidates"], budget)
            mine = by_key.get(key)
            pk = validation.pair_key(key, best["key"]) if best else None
            if best is None or mine is None or key == best["key"] or mine["error"] > budget or pk in pairs:
                continue
            a, b = (mine["method"], mine["params"]), (best["method"], best["params"])
            _frame(scene, *a)
            _frame(scene, *b)
            ta, tb = [], []
            for _ in range(max(1, rounds or PAIR_ROUNDS)):
                ta.append(_frame(scene, *a)[1])
                tb.append(_frame(scene, *b)[1])
            pairs[pk] = {"chosen": ta, "best": tb, "load": round(os.getloadavg()[0], 1)}
            _log(f"[auto-validate] {entry['name']} {100 * budget:g}%: re-timed interleaved {key} "
                 f"{statistics.median(ta):.4f} s vs {best['key']} {statistics.median(tb):.4f} s")
            n += 1
    return n


def _scale(method: str, homogeneous: bool) -> float:
    import statistics

    own = _RATIOS.get((method, homogeneous))
    if own:
        return statistics.median(own)
    every = [r for v in _RATIOS.values() for r in v]
    return statistics.median(every) if every else 1.0


def read_run(path) -> dict:
    """A saved run (``--json``'s document), or a clear InputError."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the run '{path}': {exc}") from None


def calibrate(paths) -> None:
    """Seed the run's measured / predicted seconds from earlier runs (their candidates)."""
    for path in paths:
        for entry in read_run(path).get("variants", []):
            hom = bool(entry.get("features", {}).get("homogeneous"))
            for c in entry.get("candidates", []):
                if c.get("predicted_seconds"):
                    _RATIOS.setdefault((c["method"], hom), []).append(c["seconds"] / max(c["predicted_seconds"], 1e-6))


def measure_variant(variant, vdb_medium, model, spp: int, noise: float, also=(), cap: float | None = None) -> dict:
    """Render the full solution, single_reference and every candidate for one variant
    (cheapest predicted first; those PRUNE x slower than settings already meeting every
    budget are listed as pruned, not rendered)."""
    from ..core.analysis import validation
    from ..core.analysis.scene_features import analyse
    from ..core.evaluation import metrics as M
    from ..core.methods import auto
    from ..operators import compare

    scene = validation.build_variant(variant, vdb_medium)
    t = time.perf_counter()
    ref, ref_info, floor, cached = compare.reference_image(scene, "reference", "standard",
                                                           extra={"spp": spp, "target_noise": noise})
    _log(f"[auto-validate] {variant.name}: reference {'cached' if cached else f'{time.perf_counter() - t:.1f} s'}, "
         f"{ref_info.get('spp')} spp, noise floor {floor:.3g}")
    mask = M.medium_mask(ref)
    single, _, single_floor, _ = compare.reference_image(scene, "single_reference", "standard")
    ms_gap = validation.beyond_noise(M.rel_rmse(single, ref, mask), floor)
    budgets = validation.budgets_for(ms_gap)
    t = time.perf_counter()
    features = analyse(scene)
    analysis_seconds = time.perf_counter() - t
    hom = bool(features.homogeneous)
    preds = sorted(auto.candidates(scene, model, features), key=lambda p: p.seconds * _scale(p.method, hom))
    # the choices of auto (with this model and the ``also`` models) are always measured
    must = {_key(c.method, c.params) for m in (model, *also) for c in (choice(scene, b, m)
                                                                       for b in budgets)}
    rows, pruned = [], []
    for p in preds:
        key = _key(p.method, p.params)
        best = [validation.cheapest_meeting(rows, b) for b in budgets]
        scale = _scale(p.method, hom)
        if key not in must and all(best) and p.seconds * scale > PRUNE * max(b["seconds"] for b in best):
            pruned.append({"key": key, "predicted_seconds": p.seconds * scale})
            continue
        if key not in must and cap is not None and p.seconds * scale > cap:
            pruned.append({"key": key, "predicted_seconds": p.seconds * scale, "capped": True})
            continue
        try:
            result, seconds, frames = _timed(scene, p.method, p.params, key)
        except InputError as exc:
            _log(f"[auto-validate] {variant.name} {p.method} {p.params}: refused ({exc})")
            continue
        if result.method != p.method:
            _log(f"[auto-validate] {variant.name} {p.method}: rendered by {result.method} (fallback): left out")
            continue
        _RATIOS.setdefault((p.method, hom), []).append(seconds / max(p.seconds, 1e-6))
        measured = M.rel_rmse(result.image, ref, mask)
        rows.append({"key": key, "method": p.method, "params": p.params, "device": result.device,
                     "seconds": seconds, "frames": frames, "predicted_seconds": p.seconds, "measured": measured,
                     "error": validation.beyond_noise(measured, floor), "load": round(os.getloadavg()[0], 1)})
        _log(f"[auto-validate] {variant.name} {p.method} {p.params}: {seconds:.3f} s, {100 * rows[-1]['error']:.3g}% "
             f"({result.device})")
    _log(f"[auto-validate] {variant.name}: {len(rows)} settings measured, {len(pruned)} pruned, "
         f"multiple scattering adds {100 * ms_gap:.2g}%")
    entry = {"name": variant.name, "description": variant.describe(), "width": scene.camera.width,
             "height": scene.camera.height, "reference": {"spp": ref_info.get("spp"), "noise_floor": floor,
                                                           "seconds": ref_info.get("seconds")},
             "ms_gap": ms_gap, "single_floor": single_floor, "features": features.to_json(),
             "analysis_seconds": analysis_seconds, "candidates": rows, "pruned": pruned, "pairs": {}}
    fair_pairs(entry, scene, (model, *also))
    return entry


def fill_missing(entry: dict, variant, vdb_medium, models, spp: int, noise: float) -> list[str]:
    """Render, on a variant of a saved run, the settings auto now chooses (with ``models``)
    that the run did not measure, and add them to its candidates marked ``added`` (with the
    load then: they were timed later than the rest). Returns the keys added."""
    import os

    from ..core.analysis import validation
    from ..core.evaluation import metrics as M
    from ..operators import compare

    scene = validation.build_variant(variant, vdb_medium)
    have = {c["key"] for c in entry["candidates"]}
    want = []
    for m in models:
        for budget in validation.budgets_for(entry["ms_gap"]):
            c = choice(scene, budget, m)
            key = _key(c.method, c.params)
            if key not in have and key not in {k for k, _ in want}:
                want.append((key, c))
    if not want:
        return []
    ref, _, floor, _ = compare.reference_image(scene, "reference", "standard", extra={"spp": spp, "target_noise": noise})
    if abs(floor - entry["reference"]["noise_floor"]) > 1e-6 * max(1.0, floor):
        raise InputError(f"{variant.name}: the reference rendered now (noise floor {floor:.4g}) is not the run's "
                         f"({entry['reference']['noise_floor']:.4g}); cannot add to it")
    mask = M.medium_mask(ref)
    added = []
    for key, c in want:
        result, seconds, frames = _timed(scene, c.method, c.params, key)
        measured = M.rel_rmse(result.image, ref, mask)
        entry["candidates"].append({"key": key, "method": c.method, "params": c.params, "device": result.device,
                                    "seconds": seconds, "frames": frames, "predicted_seconds": c.predicted_seconds,
                                    "measured": measured,
                                    "error": validation.beyond_noise(measured, floor),
                                    "added": {"when": time.strftime("%Y-%m-%d %H:%M:%S"),
                                              "load": round(os.getloadavg()[0], 1)}})
        entry["pruned"] = [p for p in entry.get("pruned", []) if p["key"] != key]
        _log(f"[auto-validate] {variant.name} {c.method} {c.params} (added): {seconds:.3f} s, "
             f"{100 * entry['candidates'][-1]['error']:.3g}% ({result.device})")
        added.append(key)
    return added


def judge(entry: dict, scene, model) -> list[dict]:
    """auto's choice per budget on one measured variant, judged against its brute force."""
    from ..core.analysis import validation

    cases = []
    for budget in validation.budgets_for(entry["ms_gap"]):
        c = choice(scene, budget, model)
        v = validation.verdict(entry["candidates"], _key(c.method, c.params), c.met, budget,
                               pruned={p["key"] for p in entry.get("pruned", [])}, pairs=entry.get("pairs"))
        v.update(variant=entry["name"], predicted_error=c.predicted_error, predicted_seconds=c.predicted_seconds,
                 capped=sum(1 for p in entry.get("pruned", []) if p.get("capped")))
        cases.append(v)
    return cases


def table(doc: dict) -> str:
    """The Markdown table of a judged run."""
    from ..core.analysis import validation

    s = doc["summary"]
    lines = [("| variant | budget | chosen (predicted) | measured error / s | cheapest meeting the budget (brute force) "
              "| within budget | time ratio |"), "|---|---|---|---|---|---|---|"]
    for c in doc["cases"]:
        best = (f"{c['best']} {100 * c['best_error']:.2g}% / {c['best_seconds']:.3g} s" if c["best"]
                else "none meets it" + (f" ({c['capped']} settings over the cap not run)" if c.get("capped") else ""))
        ratio = "-" if c["time_ratio"] is None else f"{c['time_ratio']:.2g}"
        if c.get("paired_chosen_seconds") is not None:
            ratio += (f" (interleaved: {c['paired_chosen_seconds']:.3g} / {c['paired_best_seconds']:.3g} s"
                      f", load {c.get('paired_load')})")
        err = "-" if c["chosen_error"] is None else f"{100 * c['chosen_error']:.2g}% / {c['chosen_seconds']:.3g} s"
        lines.append(f"| {c['variant']} | {100 * c['budget']:g}% | {c['chosen']} ({100 * c['predicted_error']:.2g}%"
                     f"{'' if c['chosen_predicted_met'] else ', said not met'}) | {err} | {best} | "
                     f"{'yes' if c['within_budget'] else 'no'} | {ratio}{'' if c['time_ok'] or c['best'] is None else ' (over 2)'} |")
    lines += ["", (f"Right (within budget, or a budget nothing meets said so): {s['right']} of {s['cases']} "
                   f"({100 * s['right_fraction']:.0f}%; target 90%). Time within {validation.TIME_FACTOR:g}x of the "
                   f"cheapest setting meeting the budget: {s['time_ok']} of {s['meetable']} "
                   f"({100 * s['time_ok_fraction']:.0f}%). Budgets no setting meets: {s['unmeetable']} "
                   f"({s['unmeetable_said']} said so).")]
    return "\n".join(lines)


def judge_run(doc: dict, model, vdb_medium, train_on_others: bool = False) -> dict:
    """Every variant of a run judged with ``model``; ``train_on_others``: with the model plus
    the run's other variants as training rows (core/analysis/loso.with_variants)."""
    from ..core.analysis import loso, validation
    from ..core.analysis.scene_features import analyse
    from ..core.methods import all_methods

    by_name = {v.name: v for v in validation.ALL_VARIANTS}
    scenes = {}
    for entry in doc["variants"]:
        v = by_name.get(entry["name"])
        if v is None:
            raise InputError(f"the run holds variant '{entry['name']}', which core/analysis/validation.py no longer defines")
        scenes[entry["name"]] = validation.build_variant(v, vdb_medium if v.base == "vdb" else None)
    data = {}
    if train_on_others:
        refs = {n: s.reference for n, s in all_methods().items()}
        how = (model.get("gap") or {}).get("combine")
        data = {e["name"]: loso.variant_rows(e, analyse(scenes[e["name"]]), refs, how) for e in doc["variants"]}
    cases = []
    for entry in doc["variants"]:
        m = loso.with_variants(model, data, leave_out=entry["name"]) if train_on_others else model
        cases += judge(entry, scenes[entry["name"]], m)
    return {**doc, "cases": cases, "summary": validation.summary(cases)}


def savings(model, width: int, scenes=None, repeats: int = 3) -> list[dict]:
    """Per built-in scene and budget (1%, 5%, 20%): auto's choice and the measured seconds of
    the chosen setting and of the chosen method at its defaults (same scene, a warm-up of
    each, then ``repeats`` timed frames of each, alternating; the median: without the
    warm-up, whichever ran first on a scene paid its one-time costs, which a run at load 25
    showed as 256 VPLs 4x slower than 1024)."""
    import os
    import statistics

    from ..core.model import builtin_scenes
    from ..operators import pipeline

    def frame(scene, method, params):
        t = time.perf_counter()
        pipeline.render(scene, method, "auto", params)
        return time.perf_counter() - t

    out = []
    for name in scenes or builtin_scenes.BUILTIN:
        scene = builtin_scenes.build(name, width)
        choices = {b: choice(scene, b, model) for b in (0.01, 0.05, 0.20)}
        settings = []
        for c in choices.values():
            for params in (c.params, {}):
                if (c.method, _key(c.method, params)) not in {(m, k) for m, k, _ in settings}:
                    settings.append((c.method, _key(c.method, params), params))
        for method, _, params in settings:  # warm-ups: compiles, this scene's maps
            frame(scene, method, params)
        times = {k: [] for _, k, _ in settings}
        for _ in range(repeats):
            for method, k, params in settings:
                times[k].append(frame(scene, method, params))
        med = {k: statistics.median(v) for k, v in times.items()}
        load = round(os.getloadavg()[0], 1)
        for method, k, params in settings:
            _log(f"[auto-validate] savings {name} {k}: {med[k]:.3f} s (median of {repeats}, load {load})")
        for budget, c in choices.items():
            out.append({"scene": name, "budget": budget, "method": c.method, "params": c.params,
                        "predicted_error": c.predicted_error, "predicted_seconds": c.predicted_seconds, "met": c.met,
                        "seconds": med[_key(c.method, c.params)], "default_seconds": med[_key(c.method, {})],
                        "load": load, "why": c.why})
    return out


def savings_table(rows: list[dict], width: int) -> str:
    lines = [(f"| scene ({width} px) | budget | chosen | predicted error | budget met (predicted) | measured s | "
              "the method at its defaults, s | saved |"), "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        params = ", ".join(f"{k}={v}" for k, v in r["params"].items())
        saved = r["default_seconds"] / r["seconds"] if r["seconds"] > 0 else float("inf")
        lines.append(f"| {r['scene']} | {100 * r['budget']:g}% | {r['method']} {params} | {100 * r['predicted_error']:.2g}% | "
                     f"{'yes' if r['met'] else 'no'} | {r['seconds']:.3g} | {r['default_seconds']:.3g} | {saved:.2g}x |")
    return "\n".join(lines)


def run(args) -> int:
    from ..core.analysis import auto_model, validation
    from ..operators import pipeline

    if args.savings:
        if args.savings < 4:
            raise InputError("--savings WIDTH must be at least 4")
        model = auto_model.load(args.model) if args.model else auto_model.load()
        if model is None:
            raise InputError("no fitted model; run cli.py auto-fit BENCH.json")
        pipeline.load_blender_methods()
        rows = savings(model, args.savings)
        if args.json:
            Path(args.json).write_text(json.dumps({"width": args.savings, "rows": rows}, indent=1, default=float))
        text = savings_table(rows, args.savings)
        if args.table:
            Path(args.table).write_text(text + "\n")
        print(text)
        return 0
    PROBE["on"], PROBE["gap"] = args.probe != "off", args.probe == "on"
    from ..core.analysis import truth_probe

    truth_probe.METHOD_FACTORS = args.method_factors == "on"
    if not args.json and not args.from_run and not args.references_only:
        raise InputError("give --json FILE (a new run) or --from RUN.json (judge a saved run)")
    model = auto_model.load(args.model) if args.model else auto_model.load()
    if model is None:
        raise InputError(f"no fitted model at {args.model or auto_model.MODEL_PATH}; run cli.py auto-fit BENCH.json")
    also = []
    for path in args.also_model:
        m = auto_model.load(path)
        if m is None:
            raise InputError(f"no fitted model at {path}")
        also.append(m)
    pipeline.load_blender_methods()
    variants = selected(args.variants, args.which)
    needs_vdb = any(v.base == "vdb" for v in variants)
    vdb_path = Path(args.vdb) if args.vdb else default_vdb()
    vdb_medium = _vdb_medium(vdb_path) if needs_vdb else None
    if args.frames < 1 or args.rounds < 1:
        raise InputError("--frames and --rounds must be at least 1")
    global FRAMES, PAIR_ROUNDS
    FRAMES, PAIR_ROUNDS = args.frames, args.rounds
    if args.references_only:
        from ..operators import compare

        for v in variants:
            scene = validation.build_variant(v, vdb_medium if v.base == "vdb" else None)
            t = time.perf_counter()
            _, info, floor, cached = compare.reference_image(scene, "reference", "standard",
                                                             extra={"spp": args.spp, "target_noise": args.noise})
            compare.reference_image(scene, "single_reference", "standard")
            _log(f"[auto-validate] {v.name}: reference {'cached' if cached else f'{time.perf_counter() - t:.1f} s'}, "
                 f"{info.get('spp')} spp, noise floor {floor:.3g}")
        return 0
    if args.from_run:
        doc = None
        for path in args.from_run:
            part = read_run(path)
            if doc is None:
                doc = {**part, "meta": {**part.get("meta", {}), "parts": []}}
                doc["variants"] = []
            have = {e["name"] for e in doc["variants"]}
            dup = [e["name"] for e in part.get("variants", []) if e["name"] in have]
            if dup:
                raise InputError(f"the runs both hold variant(s) {', '.join(dup)}")
            doc["variants"] += part.get("variants", [])
            doc["meta"]["parts"].append({"file": Path(path).name, **{k: part.get("meta", {}).get(k) for k in
                                                                     ("started", "seconds", "model", "frames")}})
        doc = judge_run(doc, model, vdb_medium, args.train_on_others)
    else:
        if args.train_on_others:
            raise InputError("--train-on-others judges a saved run: give --from RUN.json")
        if args.spp < 2:
            raise InputError("--spp must be at least 2 (two seeds)")
        calibrate(args.calibrate)
        doc = {"meta": {"spp": args.spp, "noise": args.noise, "cap_seconds": args.cap, "vdb": str(vdb_path),
                        "frames": args.frames, "pair_rounds": args.rounds, "load_start": round(os.getloadavg()[0], 1),
                        "model": model.get("fitted_from", {}).get("bench"), "started": time.strftime("%Y-%m-%d %H:%M:%S")},
               "variants": []}
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        if args.resume and out.is_file():
            try:
                old = json.loads(out.read_text())
                doc["variants"] = old["variants"]
            except (OSError, ValueError, KeyError) as exc:
                raise InputError(f"cannot resume from '{out}': {exc}") from None
            doc["meta"] = {**old.get("meta", {}), "resumed": doc["meta"]["started"],
                           "resumed_model": doc["meta"]["model"]}
            calibrate([out])
            by_name = {v.name: v for v in variants}
            for entry in doc["variants"]:  # settings auto now picks that the run lacks
                v = by_name.get(entry["name"])
                if v is None:
                    continue
                vm = vdb_medium if v.base == "vdb" else None
                added = fill_missing(entry, v, vm, (model, *also), args.spp, args.noise)
                if fair_pairs(entry, validation.build_variant(v, vm), (model, *also)) or added:
                    out.write_text(json.dumps(doc, indent=1, default=float))
        done = {e["name"] for e in doc["variants"]}
        t0 = time.perf_counter()
        for v in (v for v in variants if v.name not in done):
            doc["variants"].append(measure_variant(v, vdb_medium, model, args.spp, args.noise, also, args.cap))
            doc["meta"]["seconds"] = round(time.perf_counter() - t0, 1)
            doc["meta"].setdefault("loads", []).append(round(os.getloadavg()[0], 1))
            out.write_text(json.dumps(doc, indent=1, default=float))
        doc = judge_run(doc, model, vdb_medium)
    doc["meta"]["gpu"] = str(pipeline.gpu_status().describe() if hasattr(pipeline.gpu_status(), "describe") else "")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1, default=float))
    text = table(doc)
    if args.table:
        Path(args.table).write_text(text + "\n")
    print(text)
    return 0
