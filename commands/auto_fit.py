"""``cli.py auto-fit BENCH.json``: refit auto's model (core/analysis/auto_model.json) from
the records of a ``cli.py bench`` run; the scenes' features are measured at the run's size.

    cli.py auto-fit BENCH.json [--out MODEL.json] [--times TIMES.json]
    cli.py auto-fit BENCH.json --retime TIMES.json [--under 0.5] [--frames 7]

A bench row's time is one frame. Under a tenth of a second on a loaded machine one frame
does not rank the settings (the same setting measured 0.005 s and 0.075 s on two scenes of
one size), so ``--retime`` renders the built-in scenes again, at the bench's sizes, for the
rows faster than ``--under`` seconds: a warm-up of each, then ``--frames`` frames of it
(one after the other: interleaved, the pipeline's few prepared states would be evicted and
every frame would rebuild its maps), and the median; it writes TIMES.json and fits with it.
``--times`` fits with a saved one. Only the times change (the errors stay the bench's),
and only built-in scenes are rendered: training data, never the held-out variants.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from pathlib import Path

from ..core.errors import InputError


def add_parser(sub):
    p = sub.add_parser("auto-fit", help="refit auto's cost and error model from a bench document")
    p.add_argument("bench", metavar="BENCH.json", help="the --json document of cli.py bench")
    p.add_argument("--out", metavar="MODEL.json", help="write here instead of core/analysis/auto_model.json")
    p.add_argument("--times", metavar="TIMES.json", help="frame times measured by --retime, in place of the bench's")
    p.add_argument("--retime", metavar="TIMES.json",
                   help="measure the fast rows' frame times again (median of --frames) on the built-in scenes, "
                        "write them here and fit with them")
    p.add_argument("--under", type=float, default=0.5, help="--retime: rows whose bench time is under this (s)")
    p.add_argument("--frames", type=int, default=7, help="--retime: timed frames per setting after a warm-up")
    p.add_argument("--loso", action="store_true",
                   help="instead of fitting: leave-one-scene-out on the training rows (core/analysis/loso.py) for "
                        "every --safety margin, with and without the per-scene one-time cost in the time, and with "
                        "run-time probing simulated; prints the counts")
    p.add_argument("--safety", type=float, nargs="+", default=[0.8],
                   help="the margin(s): a candidate must be predicted within this fraction of the budget")
    p.add_argument("--budgets", type=float, nargs="+", help="--loso: these budgets (default: the validation's)")
    p.add_argument("--gap-combine", choices=("quadrature", "linear", "none"), default=None,
                   help="how the medium's gap and the surface_gap feature make the predicted gap "
                        "(default: auto_model.GAP_COMBINE; none: the medium's alone, as version 4)")
    p.add_argument("--own-bias", nargs="+", metavar="RUN.json", default=[],
                   help="after fitting: per single-scattering setting, a factor on its predicted own error from "
                        "these auto-validate runs (auto_model.own_factors: the median of predicted / measured own "
                        "error, the measured one inverted with each variant's measured gap)")
    p.add_argument("--no-scene-seconds", action="store_true",
                   help="fit a model whose time leaves out the per-scene one-time cost (map builds)")
    p.set_defaults(func=run)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _rkey(scene: str, method: str, params: dict) -> str:
    from ..core.analysis.auto_model import params_key

    return f"{scene} {method} {params_key(params)}"


def retime(records: list[dict], under: float, frames: int) -> dict:
    """Median frame times of the candidate rows under ``under`` seconds, per built-in scene
    at its bench size (see the module docstring)."""
    from ..core.methods import all_methods
    from ..core.model import builtin_scenes
    from ..operators import pipeline

    pipeline.load_blender_methods()
    registry = all_methods()
    by_scene: dict = {}
    for r in records:
        spec = registry.get(r["method"])
        if (r.get("peer") or spec is None or spec.is_reference or spec.choose is not None
                or r["scene"] not in builtin_scenes.BUILTIN or float(r["seconds"]) >= under):
            continue
        by_scene.setdefault((r["scene"], int(r["width"]), int(r["height"])), []).append(r)
    out = []
    for (name, w, h), rows in by_scene.items():
        scene = builtin_scenes.build(name, w, h)

        def frame(r, scene=scene):
            t = time.perf_counter()
            result = pipeline.render(scene, r["method"], r["device"], dict(r["params"]))
            return time.perf_counter() - t, result.device

        devices, times = {}, {}
        for r in rows:  # a warm-up (compiles, this scene's maps), then the frames one after the other:
            k = _rkey(name, r["method"], r["params"])  # interleaved, the pipeline's 3 prepared states
            devices[k] = frame(r)[1]                   # would be evicted and every frame a cold one
            times[k] = [frame(r)[0] for _ in range(frames)]
        load = round(os.getloadavg()[0], 1)
        for r in rows:
            k = _rkey(name, r["method"], r["params"])
            out.append({"scene": name, "method": r["method"], "params": r["params"], "device": devices[k],
                        "bench_seconds": float(r["seconds"]), "seconds": statistics.median(times[k]),
                        "frames": times[k], "load": load})
        _log(f"[auto-fit] retimed {len(rows)} settings on {name} ({w}x{h}) at load {load}")
    return {"meta": {"frames": frames, "under": under, "when": time.strftime("%Y-%m-%d %H:%M:%S")}, "times": out}


def with_times(records: list[dict], doc: dict, scale_rest: bool = True) -> list[dict]:
    """The records with the retimed medians as their seconds (rows rendered by another
    device than the bench's are left as they were). ``scale_rest``: a row that was not
    retimed (over --under) gets its bench time times the median retimed / bench ratio of its
    method's retimed rows on the same scene, so that the rows of one method stay on one
    clock (the bench's vpl frames were 1.7-16x faster than the same settings retimed on
    current code: left alone, 16384 VPLs would be predicted faster than 4096)."""
    times = {_rkey(t["scene"], t["method"], t["params"]): t for t in doc.get("times", [])}
    ratios: dict = {}
    for r in records:
        t = times.get(_rkey(r["scene"], r["method"], r["params"]))
        if t is not None and t.get("device") == r.get("device") and float(r["seconds"]) > 0:
            ratios.setdefault((r["scene"], r["method"]), []).append(t["seconds"] / float(r["seconds"]))
    out = []
    for r in records:
        t = times.get(_rkey(r["scene"], r["method"], r["params"]))
        if t is not None and t.get("device") == r.get("device"):
            out.append({**r, "seconds": t["seconds"], "bench_seconds": r["seconds"]})
        elif scale_rest and ratios.get((r["scene"], r["method"])):
            k = statistics.median(ratios[(r["scene"], r["method"])])
            out.append({**r, "seconds": float(r["seconds"]) * k, "bench_seconds": r["seconds"], "time_scaled": k})
        else:
            out.append(r)
    return out


def loso(records, features, meta, margins, times=None, budgets=None) -> int:
    """Print leave-one-scene-out counts per design choice (training rows only)."""
    from ..core.analysis.loso import leave_one_scene_out, row_key

    frames = {row_key(t["scene"], t["method"], t["params"]): t["frames"] for t in (times or {}).get("times", [])}
    print("| safety | time has the per-scene cost | probe | right | time within 2x | mean probe s |")
    print("|---|---|---|---|---|---|")
    for safety in margins:
        if not 0 < safety <= 1:
            raise InputError("--safety must be in (0, 1]")
        for once in (True, False):
            for probe in (None, {"ratio": 3.0, "seconds": 2.0}):
                if probe and not frames:
                    continue
                out = leave_one_scene_out(records, features, meta, safety, once, probe, frames, budgets)
                s, cases = out["summary"], out["cases"]
                mean_probe = sum(c["probe_seconds"] for c in cases) / max(1, len(cases))
                print(f"| {safety:g} | {'yes' if once else 'no'} | {'yes' if probe else 'no'} | {s['right']}/{s['cases']} | "
                      f"{s['time_ok']}/{s['meetable']} | {mean_probe:.3f} |", flush=True)
    return 0


def own_bias_pairs(model: dict, runs) -> list:
    """(setting key, predicted own error, measured own error) of every single-scattering
    setting measured in the auto-validate ``runs`` (paths), predicted by ``model`` (without
    own factors) on each variant: e = e_own (1 - gap) + gap inverted, with the predicted gap
    for the prediction and the variant's measured gap for the measurement."""
    from ..core.analysis import auto_model, validation
    from ..core.analysis.scene_features import analyse
    from ..core.methods import auto
    from ..operators import pipeline
    from .auto_validate import _key, _vdb_medium, default_vdb, read_run

    pipeline.load_blender_methods()
    model = {**model, "own_factor": {}}
    single = {}
    for r in model["rows"]:
        k = _key(r["method"], r["params"])
        single[k] = single.get(k, True) and r.get("own_reference") == auto_model.SINGLE
    by_name = {v.name: v for v in validation.ALL_VARIANTS}
    vdb, pairs = None, []
    for path in runs:
        for entry in read_run(path).get("variants", []):
            v = by_name.get(entry["name"])
            gm = entry.get("ms_gap")
            if v is None or gm is None or not 0 <= gm < 1:
                continue
            if v.base == "vdb" and vdb is None:
                vdb = _vdb_medium(default_vdb())
            scene = validation.build_variant(v, vdb if v.base == "vdb" else None)
            f = analyse(scene)
            gp = auto_model.predicted_gap(model, f)
            if gp is None or gp >= 1:
                continue
            preds = {_key(p.method, p.params): p for p in auto.candidates(scene, model, f)}
            for c in entry["candidates"]:
                p = preds.get(c["key"])
                if p is None or not single.get(c["key"]) or c.get("error") is None:
                    continue
                pairs.append((c["key"], (p.error - gp) / (1 - gp), (c["error"] - gm) / (1 - gm)))
    return pairs


def run(args) -> int:
    from ..core.analysis import auto_model
    from ..core.analysis.scene_features import analyse
    from ..core.model import builtin_scenes

    path = Path(args.bench)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the bench document '{path}': {exc}") from None
    records = doc.get("records", [])
    meta = {"bench": path.name, "meta": doc.get("meta", {})}
    if args.retime and args.times:
        raise InputError("give --retime (measure) or --times (a saved measurement), not both")
    if args.retime:
        if args.frames < 1 or args.under <= 0:
            raise InputError("--frames must be at least 1 and --under positive")
        times = retime(records, args.under, args.frames)
        Path(args.retime).write_text(json.dumps(times, indent=1, default=float) + "\n")
        records, meta["times"] = with_times(records, times), Path(args.retime).name
    elif args.times:
        try:
            times = json.loads(Path(args.times).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the times '{args.times}': {exc}") from None
        records, meta["times"] = with_times(records, times), Path(args.times).name
    sizes = {r["scene"]: (r["width"], r["height"]) for r in records if r.get("width")}
    unknown = sorted(set(sizes) - set(builtin_scenes.BUILTIN))
    features = {name: analyse(builtin_scenes.build(name, *wh)) for name, wh in sizes.items() if name in builtin_scenes.BUILTIN}
    if args.loso:
        return loso(records, features, meta, args.safety, times if (args.retime or args.times) else None, args.budgets)
    if len(args.safety) != 1 or not 0 < args.safety[0] <= 1:
        raise InputError("give one --safety in (0, 1] to fit with")
    how = auto_model.GAP_COMBINE if args.gap_combine is None else (None if args.gap_combine == "none" else args.gap_combine)
    model = auto_model.fit(records, features, meta, how)
    model["safety"] = args.safety[0]
    model["time"] = {"scene_seconds": not args.no_scene_seconds}
    if args.own_bias:
        model["own_factor"] = auto_model.own_factors(own_bias_pairs(model, args.own_bias))
        model["fitted_from"]["own_bias"] = [Path(p).name for p in args.own_bias]
    out = auto_model.save(model, args.out)
    note = f" (scenes not built in, left out: {', '.join(unknown)})" if unknown else ""
    print(f"auto-fit: {len(model['rows'])} rows over {len(features)} scenes and "
          f"{len({r['method'] for r in model['rows']})} methods -> {out}{note}", file=sys.stderr)
    return 0
