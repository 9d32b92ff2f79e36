"""``cli.py bench``: error against time for every scene x method x quality setting.

    cli.py bench [--scenes ...] [--methods ...] [--quick] --json FILE --chart FILE.png [--report FILE.md]

For each built-in scene and each image method (MethodSpec.kind == "image"), every point of
the method's quality sweep (MethodSpec.sweep, cheapest first; the defaults when it has none)
is rendered through operators/pipeline.render, timed (core/timing.py: median wall time per
frame after one warm-up run; references run once, they have no one-time costs) and
measured against the method's reference (operators/compare.py; references are cached on
disk, core/benchmark.py). When the ``cycles`` method is registered, Cycles at increasing
samples per pixel is the peer curve, measured against the path tracer ``reference``.

--quick: scenes fog_point and smoke, 24 px wide, at most three sweep points per method,
quick-quality references (path tracer: 256 spp or 5% noise), Cycles at 4 and 16 spp.
Without it: every scene, 48 px wide, the whole sweep, standard references (8192 spp or 2%
noise), Cycles at 1..256 spp. Sky methods (kind "sky") are skipped with a note.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..core import benchmark, builtin_scenes, methods
from ..core import metrics as M
from ..core.errors import InputError
from ..core.timing import time_frames

QUICK_SCENES = ("fog_point", "smoke")
PEER = "cycles"
PEER_REFERENCE = "reference"


def add_parser(sub):
    p = sub.add_parser("bench", help="speed against accuracy: sweep methods, chart error vs time")
    p.add_argument("--scenes", nargs="+", choices=sorted(builtin_scenes.BUILTIN), help="built-in scenes (default: all; --quick: fog_point smoke)")
    p.add_argument("--methods", nargs="+", help="methods to run (default: every image method)")
    p.add_argument("--quick", action="store_true", help="small images, few sweep points, quick references")
    p.add_argument("--json", required=True, metavar="FILE", help="write the records here")
    p.add_argument("--chart", required=True, metavar="FILE.png", help="log-log error against time")
    p.add_argument("--report", metavar="FILE.md", help="a Markdown report with one table per scene")
    p.add_argument("--width", type=int, help="image width (default 48, --quick 24); height keeps the scene's aspect")
    p.add_argument("--device", choices=["auto", "gpu", "cpu"], default="auto")
    p.add_argument("--repeats", type=int, default=1, help="timed frames per point after the warm-up (median)")
    p.add_argument("--sweep-points", type=int, help="at most this many sweep points per method (spread over the sweep)")
    p.add_argument("--cycles-spp", type=int, nargs="+", help="samples per pixel of the Cycles peer curve")
    p.add_argument("--no-flip", action="store_true", help="skip HDR-FLIP")
    p.set_defaults(func=run)


def pick(points: tuple, k: int | None) -> list:
    """At most k points spread evenly over the sweep, keeping the first and the last."""
    points = list(points)
    if k is None or len(points) <= k:
        return points
    if k <= 1:
        return points[-1:]
    idx = sorted({round(i * (len(points) - 1) / (k - 1)) for i in range(k)})
    return [points[i] for i in idx]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_bench(scenes, method_names, quick: bool, width: int, device: str = "auto", repeats: int = 1,
              sweep_points: int | None = None, cycles_spp=None, with_flip: bool = True, progress=None):
    """The benchmark loop; returns (records as dicts, notes). progress(fraction) is called
    after every row (a modal operator can raise core.marching.Cancelled from it)."""
    from ..core.marching import report
    from ..operators import compare, pipeline

    pipeline.load_blender_methods()
    quality = "quick" if quick else "standard"
    registry = methods.all_methods()
    notes: list[str] = []
    names = list(method_names) if method_names else [n for n in registry if n != PEER]
    for n in names:
        if n not in registry:
            raise InputError(f"unknown method '{n}'; known methods: {', '.join(registry)}")
    chosen = []
    for n in names:
        spec = registry[n]
        if spec.kind != "image":
            notes.append(f"{n}: kind '{spec.kind}' is not benchmarked by this runner yet (skipped)")
        elif n == PEER:
            notes.append(f"{n} is the peer curve; it runs at --cycles-spp, not as a method row")
        else:
            chosen.append(spec)
    records: list[dict] = []
    k = 3 if quick and sweep_points is None else sweep_points
    spps = cycles_spp or ((4, 16) if quick else (1, 4, 16, 64, 256))
    total = max(1, len(scenes) * (sum(len(pick(s.sweep or ({},), k)) for s in chosen)
                                  + (len(spps) if PEER in registry else 0)))
    done = 0
    for scene_name in scenes:
        scene = builtin_scenes.build(scene_name, width)
        w, h = scene.camera.width, scene.camera.height
        for spec in chosen:
            ref_name = compare.reference_for(spec.name)
            if ref_name is None:
                notes.append(f"{spec.name}: no reference to measure against (skipped)")
                continue
            points = spec.sweep or ({},)
            if ref_name == spec.name and not spec.sweep:
                continue  # a reference without a sweep is only the ground truth of others
            try:
                t = time.perf_counter()
                ref, ref_info, floor, cached = compare.reference_image(scene, ref_name, quality)
                _log(f"[bench] {scene_name}: reference {ref_name} {'(cached)' if cached else f'computed in {time.perf_counter() - t:.1f} s'}, noise floor {floor:.2g}")
            except InputError as exc:
                notes.append(f"{scene_name}/{spec.name}: reference {ref_name} failed ({exc}); skipped")
                continue
            for msg in ref_info.get("warnings", []):
                notes.append(f"{scene_name}: reference {ref_name}: {msg}")
            is_ref = spec.name in benchmark.REFERENCE_METHODS
            for params in pick(points, k):
                done += 1
                report(progress, done / total)
                try:
                    result, timing = time_frames(lambda p=params, sc=scene, nm=spec.name: pipeline.render(sc, nm, device, p),
                                                 warmup=0 if is_ref else 1, repeats=1 if is_ref else repeats)
                except InputError as exc:
                    notes.append(f"{scene_name}/{spec.name} {params}: refused ({exc})")
                    continue
                m = M.compare(result.image, ref, floor=floor, with_flip=with_flip)
                rec = benchmark.Record(
                    scene=scene_name, method=spec.name, device=result.device, params=dict(params),
                    seconds=timing["seconds"], rel_rmse=m["rel_rmse"], p95=m["p95"], flip=m["flip"],
                    reference=ref_name, bias=m["bias"], noise_floor=floor, rel_rmse_scored=m["rel_rmse_scored"],
                    first_seconds=timing["first_seconds"], one_time_seconds=timing["one_time_seconds"],
                    shaders_compiled=int(timing.get("shaders_compiled", 0)), width=w, height=h,
                    warnings=list(result.warnings),
                    extra={k: v for k, v in timing.items() if k.endswith("_seconds") and k not in
                           ("seconds", "first_seconds", "one_time_seconds")})
                records.append(rec.to_json())
                _log(f"[bench] {scene_name} {spec.name} {params}: {timing['seconds']:.3f} s, rel RMSE {m['rel_rmse']:.3g} ({result.device})")
        # the peer curve
        if PEER not in registry:
            continue
        try:
            ref, _, floor, _ = compare.reference_image(scene, PEER_REFERENCE, quality)
        except InputError as exc:
            notes.append(f"{scene_name}: no {PEER_REFERENCE} for the peer curve ({exc})")
            continue
        for spp in spps:
            done += 1
            report(progress, done / total)
            try:
                result, timing = time_frames(lambda s=spp, sc=scene: pipeline.render(sc, PEER, "auto", {"spp": s}),
                                             warmup=0, repeats=1)
            except InputError as exc:
                notes.append(f"{scene_name}: {PEER} at {spp} spp refused ({exc})")
                continue
            m = M.compare(result.image, ref, floor=floor, with_flip=with_flip)
            records.append(benchmark.Record(
                scene=scene_name, method=PEER, device=result.device, params={"spp": spp},
                seconds=timing["seconds"], rel_rmse=m["rel_rmse"], p95=m["p95"], flip=m["flip"],
                reference=PEER_REFERENCE, bias=m["bias"], noise_floor=floor, rel_rmse_scored=m["rel_rmse_scored"],
                first_seconds=timing["first_seconds"], one_time_seconds=None, width=w, height=h, peer=True,
                warnings=list(result.warnings)).to_json())
            _log(f"[bench] {scene_name} {PEER} spp={spp}: {timing['seconds']:.2f} s, rel RMSE {m['rel_rmse']:.3g}")
    if PEER not in registry:
        note = f"the '{PEER}' method is not registered: no Cycles peer curve"
        print(f"note: {note}", file=sys.stderr)
        notes.append(note)
    report(progress, 1.0)
    return records, notes


def run(args) -> int:
    from ..operators import pipeline

    if args.width is not None and args.width < 4:
        raise InputError("--width must be at least 4")
    if args.repeats < 1:
        raise InputError("--repeats must be at least 1")
    scenes = args.scenes or (QUICK_SCENES if args.quick else tuple(builtin_scenes.BUILTIN))
    width = args.width or (24 if args.quick else 48)
    t0 = time.perf_counter()
    records, notes = run_bench(scenes, args.methods, args.quick, width, args.device, args.repeats,
                               args.sweep_points, args.cycles_spp, not args.no_flip)
    if not args.no_flip and any(r.get("flip") is None for r in records):
        notes.append("HDR-FLIP was unavailable for some rows (see flip_note in the metrics)")
    gpu = pipeline.gpu_status()
    meta = {"quick": bool(args.quick), "width": width, "scenes": list(scenes), "device": args.device,
            "gpu": gpu.describe() if hasattr(gpu, "describe") else str(gpu),
            "reference_cache": str(benchmark.reference_dir()), "total_seconds": round(time.perf_counter() - t0, 2)}
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "records": records, "notes": notes}, indent=1, default=float))
    chart = benchmark.draw_chart(records, args.chart)
    if args.report:
        rp = Path(args.report)
        rp.parent.mkdir(parents=True, exist_ok=True)
        rp.write_text(benchmark.report_text(records, notes, {**meta, "chart": str(chart)}))
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    print(f"bench: {len(records)} rows in {meta['total_seconds']} s -> {out}, {chart}" + (f", {args.report}" if args.report else ""))
    return 0
