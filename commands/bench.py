"""``cli.py bench``: error against time for every scene x method x quality setting.

    cli.py bench [--scenes ...] [--methods ...] [--quick] --json FILE --chart FILE.png [--report FILE.md]

For each built-in scene and each image method (MethodSpec.kind == "image"), every point of
the method's quality sweep (MethodSpec.sweep, cheapest first; the defaults when it has none)
is rendered through operators/pipeline.render, timed (core/evaluation/timing.py: median wall time per
frame after one warm-up run; references run once, they have no one-time costs) and
measured against the method's reference (operators/compare.py; references are cached on
disk, core/evaluation/benchmark.py) and, every method, against the full solution (the path
tracer ``reference``, all orders). When the ``cycles`` method is registered, Cycles at increasing
samples per pixel gives two peer curves: all bounces against ``reference``, one volume bounce
against ``single_reference``.

--quick: scenes fog_point and smoke, 24 px wide, at most three sweep points per method,
quick-quality references (path tracer: 256 spp or 5% noise), Cycles at 4 and 16 spp, no
budget. Without it, a user's size: every scene at 256 px wide, at most 5 sweep points per
method, standard references (8192 spp or 2% noise), Cycles at 1..256 spp once per setting,
within a 20-minute budget (--budget-minutes; time computing references is not counted)
shared out over scene x method as the run goes (core/evaluation/timing.py Budget). The path
tracer, whose 8192 spp at 256^2 would take hours in numpy, runs at --reference-width (64):
every image measured against it is box-filtered to that size (metrics.box_downsample) and
scored no lower than the resampling floor (the converged single_reference at 256 px
box-filtered, against itself at 64 px), which the notes give per scene; the deterministic
references (single_reference, the emission-absorption reference) run at the full size.

References are computed once and cached (core/evaluation/benchmark.py). Before computing a
missing one the run says how long it should take (obtain_reference): the path tracer from two
short probes (its fixed and per-spp cost, and its noise, which falls as 1/sqrt(spp)); a
deterministic reference from the same reference at 1/8 of the width, scaled by the pixels.
Each path-tracer reference is capped at --reference-minutes (10 by default, none with
--quick): when the noise target would take longer, it runs at the largest power-of-two spp
that fits, a note gives the noise floor it reached, and every error measured against it has
that floor removed in quadrature (metrics.remove_noise_floor; never scored below it). A
deterministic reference predicted to take over DETERMINISTIC_CAP (6) times that is not computed:
the notes name it and the rows it would measure are skipped.
--references-only computes what a run needs and stops.

The equal-error study (equal_error_study, on by default but with --quick) and the sky study
(commands/bench_sky.py, --sky) follow the sweep; --scaling and --latency replace it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ..core import methods
from ..core.errors import InputError
from ..core.evaluation import benchmark
from ..core.evaluation import metrics as M
from ..core.evaluation.timing import Budget, time_frames
from ..core.model import builtin_scenes

QUICK_SCENES = ("fog_point", "smoke")
PEER = "cycles"
PEER_REFERENCE = benchmark.FULL_SOLUTION
SINGLE_REFERENCE = "single_reference"
#: the equal-error study: Cycles spp to match, Cycles referee spp (with --equal-error-referee cycles)
EQUAL_ERROR_SPP = (16, 64, 256)
#: the default sweep: image width, path-tracer reference width, budget, sweep points per method
WIDTH, QUICK_WIDTH, REFERENCE_WIDTH, BUDGET_MINUTES, SWEEP_POINTS = 256, 24, 64, 20.0, 5
#: the equal-error study times numpy beside the GPU only while a numpy frame takes less than this
NUMPY_SECONDS = 20.0
REFEREE_SPP = 4096
#: a Cycles curve's share of the sweep budget, in method sweeps (its settings cost far more a
#: point than a GPU method's, and it is the curve every method is read against)
PEER_WEIGHT = 4
#: a method whose cheapest point took more than this many times a slot's share on an earlier
#: scene is skipped on the next (noted): a budgeted run cannot afford it at every scene
SKIP_FACTOR = 3.0
#: a point's timed frames stop once they took this long together (at least one after the warm-up)
REPEAT_SECONDS = 2.0
#: the seed of every Cycles row (the benchmark's and the equal-error study's are the same renders)
PEER_SEED = 7


def add_parser(sub):
    p = sub.add_parser("bench", help="speed against accuracy: sweep methods, chart error vs time")
    p.add_argument("--scenes", nargs="+", choices=sorted(builtin_scenes.BUILTIN), help="built-in scenes (default: all; --quick: fog_point smoke)")
    p.add_argument("--methods", nargs="+", help="methods to run (default: every image method)")
    p.add_argument("--quick", action="store_true", help="small images, few sweep points, quick references")
    p.add_argument("--json", metavar="FILE", help="write the records here ('-': one JSON line on stdout); required "
                                                  "but with --from")
    p.add_argument("--from", dest="from_json", nargs="+", metavar="FILE.json",
                   help="render nothing: draw --chart / --report (and write --json) from these benchmark JSONs; "
                        "a later file's rows replace an earlier one's of the same scene x method")
    p.add_argument("--chart", metavar="FILE.png", help="log-log error against time (required but with --latency)")
    p.add_argument("--report", metavar="FILE.md", help="a Markdown report with one table per scene")
    p.add_argument("--width", type=int, help=f"image width (default {WIDTH}, --quick {QUICK_WIDTH}); height keeps "
                                             "the scene's aspect")
    p.add_argument("--reference-width", type=int,
                   help=f"width of the path-tracer reference (all orders); images are box-filtered to it "
                        f"(default {REFERENCE_WIDTH}, --quick: the image width)")
    p.add_argument("--budget-minutes", type=float,
                   help=f"time budget of the sweep with references cached, shared out over scene x method "
                        f"(default {BUDGET_MINUTES:g}, --quick: none; 0: none); with --scaling: per method, "
                        f"shared over its studies (default 1.5, --quick: none)")
    p.add_argument("--reference-minutes", type=float,
                   help=f"cap of one stochastic reference's predicted time: the path tracer runs at fewer spp when "
                        f"its noise target would take longer, and the noise floor it reaches is noted and removed in "
                        f"quadrature; a deterministic reference predicted over {DETERMINISTIC_CAP:g} times this is not computed, "
                        f"named in the notes (default {REFERENCE_MINUTES:g}, --quick: none; 0: none)")
    p.add_argument("--references-only", action="store_true",
                   help="compute and cache the references this run needs (saying how long each should take), "
                        "then stop")
    p.add_argument("--device", choices=["auto", "gpu", "cpu"], default="auto")
    p.add_argument("--repeats", type=int, default=1, help="timed frames per point after the warm-up (median)")
    p.add_argument("--sweep-points", type=int, help="at most this many sweep points per method (spread over the sweep)")
    p.add_argument("--cycles-spp", type=int, nargs="+", help="samples per pixel of the Cycles peer curve")
    p.add_argument("--no-flip", action="store_true", help="skip HDR-FLIP")
    p.add_argument("--no-cycles", action="store_true", help="no Cycles peer curves in the sweep")
    p.add_argument("--equal-error", action=argparse.BooleanOptionalAction, default=None,
                   help="every single-scattering method against Cycles with one bounce at equal error, one "
                        "referee (default: on, off with --quick)")
    p.add_argument("--equal-error-width", type=int, default=256, help="image width of the equal-error study")
    p.add_argument("--equal-error-scenes", nargs="+", choices=sorted(builtin_scenes.BUILTIN),
                   help="scenes of the equal-error study (default: the benchmark's)")
    p.add_argument("--equal-error-referee", choices=["single_reference", "cycles"], default="single_reference",
                   help="what both sides are measured against: the converged single_reference (default) or "
                        "Cycles with one bounce at --referee-spp")
    p.add_argument("--equal-error-methods", nargs="+", metavar="METHOD",
                   help="methods of the equal-error study (default: --methods, else every single-scattering "
                        "method that takes the scene)")
    p.add_argument("--equal-error-variants", nargs="+", metavar="CHOICE",
                   help=f"the {VARIANT_PARAM} choices the study runs per method that has them (default: all)")
    p.add_argument("--equal-error-only", action="store_true",
                   help="only the equal-error study (no sweep of every method; --chart then draws nothing)")
    p.add_argument("--equal-error-numpy-seconds", type=float, default=NUMPY_SECONDS,
                   help="time numpy beside the GPU in the study while a numpy frame takes less than this (0: never)")
    p.add_argument("--referee-spp", type=int, default=REFEREE_SPP, help="Cycles samples per pixel of the referee")
    p.add_argument("--latency", action="store_true",
                   help="instead of error against time: the first frame's one-time costs and the viewport "
                        "preview's frames per second (writes --json only)")
    p.add_argument("--scaling", action="store_true",
                   help="instead of error against time: frame time against pixels, cost parameters, grid size "
                        "and lights, with fitted exponents and the fetch rate against the probe's peak")
    p.add_argument("--sky", action=argparse.BooleanOptionalAction, default=None,
                   help="the sky methods' study (commands/bench_sky.py; default: on when they are among the "
                        "methods, off with --quick)")
    p.add_argument("--sky-paths", type=int, default=96, help="paths a direction of the brute-force sky reference")
    p.add_argument("--sky-budget-minutes", type=float, default=10.0,
                   help="time budget of precomputed's table variants (0: none)")
    p.add_argument("--sky-tables", nargs="+", choices=("reduced", "medium", "full"),
                   default=("reduced", "medium", "full"), help="precomputed's table sizes the sky study runs")
    p.add_argument("--keep", metavar="FILE.json",
                   help="with --scaling: keep the studies of an earlier run's JSON for the methods this run "
                        "does not measure (their run's settings are listed in the report)")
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


#: one Cycles run per (scene, width, parameters) in a process: the equal-error study reuses
#: the benchmark's Cycles rows (the same render call, timed once)
_PEER_RUNS: dict = {}


def peer_render(scene, params: dict):
    """(result, timing) of Cycles with ``params`` on ``scene``, timed once as its render call
    (scene sync included); memoised per scene fingerprint and parameters."""
    from ..operators import pipeline

    key = (scene.fingerprint(), tuple(sorted(params.items())))
    if key not in _PEER_RUNS:
        _PEER_RUNS[key] = time_frames(lambda: pipeline.render(scene, PEER, "auto", dict(params)), warmup=0, repeats=1)
    return _PEER_RUNS[key]


#: the default cap of one stochastic reference's predicted time, in minutes (the full bench;
#: --quick has none): the path tracer runs at fewer spp when it would take longer
REFERENCE_MINUTES = 10.0
#: the two one-seed probes (spp) a stochastic reference's time and noise are predicted from
PROBE_SPP = (8, 24)
#: a deterministic reference's time is predicted from the same reference at 1/8 of the width (at least this)
PROBE_WIDTH = 8
#: a deterministic reference (it cannot trade accuracy for time) predicted to take more than
#: this many times --reference-minutes is not computed; the rows it would measure are skipped, said
DETERMINISTIC_CAP = 6.0


def _dur(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def _note(notes: list | None, msg: str) -> None:
    if notes is not None and msg not in notes:
        notes.append(msg)


def _cached(scene, name: str, quality: str, extra: dict):
    """compare.reference_image's tuple when the entry is cached, else None."""
    from ..operators import compare

    if not compare.is_cached(scene, name, quality, extra):
        return None
    return compare.reference_image(scene, name, quality, extra=extra)


def find_cached(scene, name: str, quality: str, extra: dict, capped: bool = False):
    """(compare.reference_image's tuple, None) when the entry at the quality's parameters is
    cached; with ``capped``, a stochastic reference's largest cached capped entry
    (benchmark.CAPPED_SPP below the quality's spp) as (tuple, its spp); else (None, None)."""
    from ..operators import compare

    hit = _cached(scene, name, quality, extra)
    spec = methods.get(name)
    if hit is not None or not (capped and spec.stochastic):
        return hit, None
    most = int(spec.params({**compare.reference_params(name, quality), **extra})["spp"])
    for spp in sorted((s for s in benchmark.CAPPED_SPP if s < most), reverse=True):
        hit = _cached(scene, name, quality, {**extra, "spp": spp})
        if hit is not None:
            return hit, spp
    return None, None


def obtain_reference(scene, name: str, quality: str, extra: dict | None = None, cap_minutes: float | None = None,
                     notes: list | None = None):
    """compare.reference_image(scene, name, quality, extra=extra), saying before computing a
    missing one how long it should take, and bounding a stochastic one's cost.

    Stochastic (the path tracer): a cached entry at the quality's spp is used, else the largest
    cached capped entry (benchmark.CAPPED_SPP); else two short one-seed probes
    (PROBE_SPP) predict its time and noise (benchmark.plan_stochastic) and, when that exceeds
    ``cap_minutes``, its spp is lowered to fit: the noise floor it reaches is then above the
    quality's target, and a note says so (the floor is removed in quadrature from the errors
    measured against it, metrics.remove_noise_floor). Deterministic (at 32 px wide or more):
    the same reference at 1/8 of the width is rendered first (not cached; about 1/64 of the
    cost) and its time, scaled by the pixels, is the estimate (stored beside the cache,
    benchmark.store_estimate, so a later run does not probe again); over DETERMINISTIC_CAP x
    ``cap_minutes`` it is not computed (InputError, noted: the rows it would measure are skipped)."""
    from ..operators import compare, pipeline

    extra = dict(extra or {})
    spec = methods.get(name)
    where = f"{scene.name} {scene.camera.width}x{scene.camera.height}"
    hit, capped_spp = find_cached(scene, name, quality, extra, cap_minutes is not None)
    if hit is not None:
        if capped_spp:
            _note(notes, f"{scene.name}: {name} at {scene.camera.width}x{scene.camera.height} capped at {capped_spp} "
                         f"spp (cached), noise floor {hit[2]:.3g}")
        return hit
    if spec.stochastic and cap_minutes is not None:
        params = spec.params({**compare.reference_params(name, quality), **extra})
        probe = []
        for spp in (PROBE_SPP[0], *PROBE_SPP):  # the first run pays the process's one-time costs
            t = time.perf_counter()
            r = pipeline.render(scene, name, "cpu", dict(params, spp=spp, target_noise=0.0, seed=benchmark.SEEDS[0] + 7))
            probe.append((spp, time.perf_counter() - t))
        plan = benchmark.plan_stochastic(tuple(probe[1:]), float(r.info.get("noise", 0.0)), int(params["spp"]),
                                         float(params.get("target_noise", 0.0)), int(params.get("min_spp", 1)),
                                         int(params.get("spp_per_pass", 1)), 60.0 * cap_minutes)
        _log(f"[bench] {where}: computing {name}, predicted {_dur(plan.seconds)} for up to {plan.spp} spp, "
             f"noise floor about {plan.floor:.3g} (probes " + ", ".join(f"{t:.1f} s at {n} spp" for n, t in probe)
             + ")")
        if plan.capped:
            extra["spp"] = plan.spp
            msg = (f"{scene.name}: {name} at {scene.camera.width}x{scene.camera.height} capped at {plan.spp} spp "
                   f"to fit --reference-minutes {cap_minutes:g} (predicted {_dur(plan.seconds)} instead of "
                   f"{_dur(plan.uncapped_seconds)}; noise floor about {plan.floor:.3g}, target {params.get('target_noise')})")
            _log(f"[bench] {msg}")
            _note(notes, msg)
    elif not spec.stochastic and scene.camera.width >= 4 * PROBE_WIDTH:
        key = benchmark.cache_key(scene, name, spec.params({**compare.reference_params(name, quality), **extra}))
        known = benchmark.load_estimate(key)
        if known is not None:
            predicted, how = float(known["predicted_seconds"]), f"{known.get('how', 'an earlier probe')}, stored"
        else:
            pw = max(PROBE_WIDTH, scene.camera.width // 8)
            small = scene.with_resolution(pw, max(1, round(pw * scene.camera.height / scene.camera.width)))
            t = time.perf_counter()
            compare.reference_image(small, name, quality, extra=extra, use_cache=False)
            took = time.perf_counter() - t
            ratio = (scene.camera.width * scene.camera.height) / (small.camera.width * small.camera.height)
            predicted = took * ratio
            how = f"{took:.1f} s at {small.camera.width}x{small.camera.height} x{ratio:.0f} pixels"
            benchmark.store_estimate(key, predicted, {"scene": scene.name, "method": name, "how": how})
        _log(f"[bench] {where}: computing {name}, predicted {_dur(predicted)} ({how})")
        if cap_minutes is not None and predicted > DETERMINISTIC_CAP * 60.0 * cap_minutes:
            msg = (f"{scene.name}: {name} at {scene.camera.width}x{scene.camera.height} not computed: predicted "
                   f"{_dur(predicted)} ({how}), over {DETERMINISTIC_CAP:g} x --reference-minutes {cap_minutes:g}")
            _note(notes, msg)
            raise InputError(msg)
    else:
        _log(f"[bench] {where}: computing {name}")
    t = time.perf_counter()
    out = compare.reference_image(scene, name, quality, extra=extra)
    _log(f"[bench] {where}: {name} computed in {time.perf_counter() - t:.1f} s, noise floor {out[2]:.3g}"
         + (f", {out[1].get('spp')} spp" if spec.stochastic else ""))
    return out


def reduced_width(spec, width: int, reference_width: int | None) -> int:
    """The width a reference runs at: a stochastic reference (the path tracer) at
    ``reference_width`` when that is smaller than the image, else the image's width."""
    if reference_width and spec.stochastic and reference_width < width:
        return reference_width
    return width


def run_bench(scenes, method_names, quick: bool, width: int, device: str = "auto", repeats: int = 1,
              sweep_points: int | None = None, cycles_spp=None, with_flip: bool = True, progress=None,
              reference_width: int | None = None, budget_seconds: float | None = None, with_peer: bool = True,
              reference_minutes: float | None = None, study_spps: dict | None = None):
    """The benchmark loop; returns (records as dicts, notes). progress(fraction) is called
    after every row (a modal operator can raise core.marching.Cancelled from it).

    reference_width: stochastic references (the path tracer ``reference``, all orders) are
    computed at this width when it is smaller than ``width``, and every image measured
    against one is box-filtered to its size first (metrics.box_downsample); the error is
    then never scored below the resampling floor (the converged single_reference at full
    size box-filtered, against itself at the reduced size; extra["resample_floor"]).
    budget_seconds: the run's time budget, None for no limit: each scene in turn gets what is
    left of it over the scenes left (a Budget shared over its method sweeps and Cycles curves).
    reference_minutes: the cap of one stochastic reference's predicted time (obtain_reference).
    study_spps: {scene: spps} Cycles one-bounce settings the equal-error study renders on that
    scene at this width: rendered in the sweep's one-bounce curve even past its budget share
    (the study reuses them, timed once; their time counts against the budget)."""
    from ..core.numerics.marching import report
    from ..operators import compare, pipeline

    pipeline.load_blender_methods()
    quality = "quick" if quick else "standard"
    registry = methods.all_methods()
    notes: list[str] = []
    names = list(method_names) if method_names else [n for n in registry if n != PEER]
    if not with_peer:
        registry = {n: s for n, s in registry.items() if n != PEER}
        notes.append(f"no {PEER} peer curves (--no-cycles)")
    for n in names:
        if n not in registry:
            raise InputError(f"unknown method '{n}'; known methods: {', '.join(registry)}")
    chosen = []
    for n in names:
        spec = registry[n]
        if spec.kind != "image":
            notes.append(f"{n}: kind '{spec.kind}' is benchmarked by the sky study, not as an image row")
        elif n == PEER:
            notes.append(f"{n} is the peer curve; it runs at --cycles-spp, not as a method row")
        else:
            chosen.append(spec)
    records: list[dict] = []
    k = 3 if quick and sweep_points is None else sweep_points
    spps = cycles_spp or ((4, 16) if quick else (1, 4, 16, 64, 256))
    total = max(1, len(scenes) * (sum(len(pick(s.sweep or ({},), k)) for s in chosen)
                                  + (2 * len(spps) if PEER in registry else 0)))
    slots_per_scene = len(chosen) + (2 * PEER_WEIGHT if PEER in registry else 0)
    scene_budgets: list[Budget] = []  # each scene gets what is left over the scenes left
    first_cost: dict = {}  # method -> (wall seconds of its cheapest point's frames, scene)
    done = 0

    def stopped(what: str, n: int, kind: str):
        """Budget.slot's on_stop: a note, and the progress counted past what is skipped."""
        def on_stop(i: int, share: float) -> None:
            nonlocal done
            notes.append(f"{what}: budget share {share:.0f} s reached after {i} of {n} {kind}")
            done += n - i
        return on_stop

    def timed_reference(scene, name, extra=None):
        """obtain_reference; called outside the slots, so the budget does not count it."""
        return obtain_reference(scene, name, quality, extra, reference_minutes, notes)

    for si, scene_name in enumerate(scenes):
        left = None if budget_seconds is None else max(0.0, budget_seconds - sum(b.spent for b in scene_budgets))
        budget = Budget(None if left is None else left / (len(scenes) - si), slots_per_scene)
        scene_budgets.append(budget)
        scene = builtin_scenes.build(scene_name, width)
        w, h = scene.camera.width, scene.camera.height
        full_spec = registry.get(PEER_REFERENCE)
        small_w = reduced_width(full_spec, width, reference_width) if full_spec else width
        small = builtin_scenes.build(scene_name, small_w) if small_w != width else scene
        resample_floor = 0.0
        if small is not scene:
            # what measuring a box-filtered image against a point-sampled smaller reference costs
            # by itself: the converged single scattering at both sizes
            try:
                s_full = timed_reference(scene, SINGLE_REFERENCE)[0]
                s_small = timed_reference(small, SINGLE_REFERENCE)[0]
                f_small = timed_reference(small, PEER_REFERENCE)[0]
                resample_floor = M.rms_difference(M.box_downsample(s_full, *s_small.shape[:2]), s_small, f_small)
                notes.append(f"{scene_name}: {PEER_REFERENCE} at {small.camera.width}x{small.camera.height}, images "
                             f"box-filtered to it; resampling floor {resample_floor:.3g}"
                             + ("" if resample_floor <= benchmark.MAX_RESAMPLE_FLOOR else
                                f": over {benchmark.MAX_RESAMPLE_FLOOR:g}, the comparison with every order "
                                "cannot tell this scene's images apart at this width and is left off the chart"))
            except InputError as exc:
                notes.append(f"{scene_name}: no resampling floor for the reduced {PEER_REFERENCE} ({exc})")

        def measure(image, ref, floor, resample_floor=resample_floor, stochastic=False):
            """M.compare of ``image`` against ``ref``, box-filtered to its size when smaller; a
            stochastic reference's noise floor removed in quadrature."""
            if image.shape[:2] != ref.shape[:2]:
                image = M.box_downsample(image, *ref.shape[:2])
                if resample_floor > floor:
                    floor, stochastic = resample_floor, False  # a bias, not noise: scored no lower
            return M.compare(image, ref, floor=floor, with_flip=with_flip, remove_floor=stochastic)

        # Ground truth with every scattering order: what a single-scattering method's image
        # is also measured against, so the report shows when one bounce is not enough.
        try:
            full_ref, _, full_floor, _ = timed_reference(small, PEER_REFERENCE)
        except InputError as exc:
            full_ref, full_floor = None, 0.0
            notes.append(f"{scene_name}: no {PEER_REFERENCE} ({exc}); no multiple-scattering column")

        def vs_full(image, ref=full_ref, floor=full_floor, resample_floor=resample_floor,
                    stochastic=full_spec is not None and full_spec.stochastic):
            """The error against the full solution (the chart's main row), scored like the rest."""
            if image.shape[:2] != ref.shape[:2]:
                image = M.box_downsample(image, *ref.shape[:2])
                if resample_floor > floor:
                    floor, stochastic = resample_floor, False
            return M.compare(image, ref, floor=floor, with_flip=False, remove_floor=stochastic)["rel_rmse_scored"]

        for spec in chosen:
            ref_name = compare.reference_for(spec.name)
            if ref_name is None:
                notes.append(f"{spec.name}: no reference to measure against (skipped)")
                continue
            points = spec.sweep or ({},)
            if ref_name == spec.name and not spec.sweep:
                continue  # a reference without a sweep is only the ground truth of others
            # a reference's own sweep runs where it is measured; a stochastic one at the reduced size
            run_scene = small if spec.is_reference and spec.stochastic else scene
            ref_scene = small if registry[ref_name].stochastic else scene
            try:
                t = time.perf_counter()
                ref, ref_info, floor, cached = timed_reference(ref_scene, ref_name,
                                                               compare.measuring_params(spec.name, scene))
                _log(f"[bench] {scene_name}: reference {ref_name} {'(cached)' if cached else f'computed in {time.perf_counter() - t:.1f} s'}, noise floor {floor:.2g}")
            except InputError as exc:
                notes.append(f"{scene_name}/{spec.name}: reference {ref_name} failed ({exc}); skipped")
                continue
            for msg in ref_info.get("warnings", []):
                notes.append(f"{scene_name}: reference {ref_name}: {msg}")
            is_ref = spec.is_reference
            sweep = pick(points, k)
            share = budget.share()
            if spec.name in first_cost and first_cost[spec.name][0] > SKIP_FACTOR * share:
                # its cheapest point costs far more than its share: it ran on an earlier scene
                cost, where = first_cost[spec.name]
                notes.append(f"{scene_name}/{spec.name}: skipped by the budget (its first point took {cost:.0f} s "
                             f"on {where}, over {SKIP_FACTOR:g} x its share {share:.0f} s)")
                budget.close_slot()
                done += len(sweep)
                continue
            for i, params in enumerate(budget.slot(sweep, stopped(f"{scene_name}/{spec.name}", len(sweep),
                                                                  "sweep points"))):
                done += 1
                report(progress, done / total)
                t_point = time.perf_counter()
                try:
                    result, timing = time_frames(lambda p=params, sc=run_scene, nm=spec.name: pipeline.render(sc, nm, device, p),
                                                 warmup=0 if is_ref else 1, repeats=1 if is_ref else repeats,
                                                 repeat_seconds=REPEAT_SECONDS)
                except InputError as exc:
                    notes.append(f"{scene_name}/{spec.name} {params}: refused ({exc})")
                    continue
                finally:
                    if i == 0 and budget.seconds is not None:
                        first_cost[spec.name] = (time.perf_counter() - t_point, scene_name)
                m = measure(result.image, ref, floor, stochastic=registry[ref_name].stochastic)
                rw, rh = run_scene.camera.width, run_scene.camera.height
                rec = benchmark.Record(
                    scene=scene_name, method=spec.name, device=result.device, params=dict(params),
                    seconds=timing["seconds"], rel_rmse=m["rel_rmse"], p95=m["p95"], flip=m["flip"],
                    reference=ref_name, bias=m["bias"], noise_floor=m["noise_floor"], rel_rmse_scored=m["rel_rmse_scored"],
                    first_seconds=timing["first_seconds"], one_time_seconds=timing["one_time_seconds"],
                    shaders_compiled=int(timing.get("shaders_compiled", 0)), width=rw, height=rh,
                    warnings=list(result.warnings),
                    extra={**{k: v for k, v in timing.items() if k.endswith("_seconds") and k not in
                              ("seconds", "first_seconds", "one_time_seconds")},
                           **({"rel_rmse_vs_reference": vs_full(result.image), "full_resample_floor": resample_floor}
                              if full_ref is not None and ref_name != PEER_REFERENCE else {}),
                           **({"reference_width": ref.shape[1], "resample_floor": resample_floor}
                              if ref.shape[1] != rw else {})})
                records.append(rec.to_json())
                _log(f"[bench] {scene_name} {spec.name} {params}: {timing['seconds']:.3f} s, rel RMSE {m['rel_rmse']:.3g} ({result.device})")
        # the peer curves: Cycles with all bounces against the full solution, and with one
        # volume bounce against single_reference (the single-scattering methods' referee)
        if PEER not in registry or full_ref is None:
            continue
        peer_refs = {False: (PEER_REFERENCE, full_ref, full_floor)}
        try:
            single_ref, _, single_floor, _ = timed_reference(scene, SINGLE_REFERENCE)
            peer_refs[True] = (SINGLE_REFERENCE, single_ref, single_floor)
        except InputError as exc:
            notes.append(f"{scene_name}: no {SINGLE_REFERENCE} ({exc}); no one-bounce Cycles curve")
        def peer_row(single, spp, ref_name, ref, floor, scene=scene, scene_name=scene_name, w=w, h=h,
                     resample_floor=resample_floor, measure=measure, vs_full=vs_full):
            params = {"spp": spp, "seed": PEER_SEED, **({"single": True} if single else {})}
            try:
                result, timing = peer_render(scene, params)
            except InputError as exc:
                notes.append(f"{scene_name}: {PEER} {params} refused ({exc})")
                return
            m = measure(result.image, ref, floor, stochastic=registry[ref_name].stochastic)
            records.append(benchmark.Record(
                scene=scene_name, method=PEER, device=result.device, params=params,
                seconds=timing["seconds"], rel_rmse=m["rel_rmse"], p95=m["p95"], flip=m["flip"],
                reference=ref_name, bias=m["bias"], noise_floor=m["noise_floor"], rel_rmse_scored=m["rel_rmse_scored"],
                first_seconds=timing["first_seconds"], one_time_seconds=None, width=w, height=h, peer=True,
                warnings=list(result.warnings),
                extra={**({"rel_rmse_vs_reference": vs_full(result.image), "full_resample_floor": resample_floor}
                          if single else {}),
                       **({"reference_width": ref.shape[1], "resample_floor": resample_floor}
                          if ref.shape[1] != w else {})}).to_json())
            _log(f"[bench] {scene_name} {PEER} {params}: {timing['seconds']:.2f} s, rel RMSE {m['rel_rmse']:.3g} vs {ref_name}")

        for single, (ref_name, ref, floor) in peer_refs.items():
            ran = []
            for spp in budget.slot(spps, stopped(f"{scene_name}/{PEER}{' single' if single else ''}", len(spps),
                                                 "spp settings"), weight=PEER_WEIGHT):
                done += 1
                report(progress, done / total)
                peer_row(single, spp, ref_name, ref, floor)
                ran.append(spp)
            forced = [spp for spp in (study_spps or {}).get(scene_name, ()) if single and spp not in ran]
            if forced:  # the equal-error study renders them anyway: here they are timed once and drawn
                t = time.perf_counter()
                for spp in forced:
                    peer_row(single, spp, ref_name, ref, floor)
                budget.spent += time.perf_counter() - t
                notes.append(f"{scene_name}/{PEER} single: {', '.join(map(str, forced))} spp rendered past the budget "
                             f"share for the equal-error study ({time.perf_counter() - t:.0f} s, counted)")
    if PEER not in registry and with_peer:
        note = f"the '{PEER}' method is not registered: no Cycles peer curve"
        print(f"note: {note}", file=sys.stderr)
        notes.append(note)
    report(progress, 1.0)
    return records, notes


def compute_references(scenes, method_names, width: int, reference_width: int | None, quality: str,
                       cap_minutes: float | None, study_scenes=(), study_width: int = 256,
                       study_only: bool = False) -> int:
    """``--references-only``: every reference the run needs (run_bench's and the equal-error
    study's), cheapest kind first, computed and cached through obtain_reference (which says
    how long each should take before it starts); a summary line of what was cached."""
    from ..operators import compare, pipeline

    pipeline.load_blender_methods()
    registry = methods.all_methods()
    names = list(method_names) if method_names else [n for n in registry if n != PEER]
    wanted = []  # (scene, reference, extra)
    for scene_name in ([] if study_only else scenes):
        scene = builtin_scenes.build(scene_name, width)
        small_w = reduced_width(registry[PEER_REFERENCE], width, reference_width)
        small = builtin_scenes.build(scene_name, small_w) if small_w != width else scene
        wanted.append((scene, SINGLE_REFERENCE, {}))
        if small is not scene:
            wanted.append((small, SINGLE_REFERENCE, {}))
        wanted.append((small, PEER_REFERENCE, {}))
        for n in names:
            spec = registry.get(n)
            ref = compare.reference_for(n) if spec is not None and spec.kind == "image" and n != PEER else None
            if ref is not None:
                target = small if registry[ref].stochastic else scene
                wanted.append((target, ref, compare.measuring_params(n, scene)))
    for scene_name in study_scenes:
        wanted.append((builtin_scenes.build(scene_name, study_width), SINGLE_REFERENCE, {}))
    seen, todo = set(), []
    for scene, ref, extra in wanted:
        key = (scene.fingerprint(), ref, tuple(sorted(extra.items())))
        if key not in seen:
            seen.add(key)
            todo.append((scene, ref, extra))
    # deterministic before stochastic, small images first: the estimates of the later ones use them
    todo.sort(key=lambda t: (registry[t[1]].stochastic, t[0].camera.width * t[0].camera.height))
    missing = [t for t in todo if find_cached(t[0], t[1], quality, t[2], cap_minutes is not None)[0] is None]
    _log(f"[bench] references: {len(todo)} needed, {len(todo) - len(missing)} cached, {len(missing)} to compute"
         + (f" (each stochastic one capped at {cap_minutes:g} min)" if cap_minutes else ""))
    notes: list[str] = []
    t0, failed = time.perf_counter(), 0
    for scene, ref, extra in todo:
        try:
            obtain_reference(scene, ref, quality, extra, cap_minutes, notes)
        except InputError as exc:
            failed += 1
            _log(f"[bench] {scene.name}: reference {ref} failed ({exc})")
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    _log(f"[bench] references: {len(missing) - failed} computed, {failed} not, in {time.perf_counter() - t0:.0f} s")
    return 0


def cycles_referee(scene, spp: int):
    """Cycles, single scattering, mean of two seeds at spp / 2 each; cached. Returns
    (image, noise floor = rel_rmse(a, b) / 2)."""
    from ..operators import pipeline

    params = {"spp": spp, "single": True}
    key = benchmark.cache_key(scene, "cycles_referee", params)
    hit = benchmark.load_reference(key)
    if hit is not None:
        return hit[0], float(hit[1]["noise_floor"])
    t = time.perf_counter()
    a, b = (pipeline.render(scene, PEER, "auto", {"spp": spp // 2, "single": True, "seed": s}).image
            for s in benchmark.SEEDS)
    image = 0.5 * (a + b)
    floor = M.rel_rmse(a, b, M.medium_mask(image)) / 2.0
    benchmark.store_reference(key, image, {"noise_floor": floor, "seconds": time.perf_counter() - t},
                              {"scene": scene.name, "method": "cycles_referee", "params": params})
    _log(f"[bench] {scene.name}: Cycles referee at {spp} spp in {time.perf_counter() - t:.1f} s, noise floor {floor:.2g}")
    return image, floor


def equal_error_methods(scene) -> list[str]:
    """The single-scattering rendering methods that take ``scene`` without a fallback."""
    from ..operators import pipeline

    return [n for n in methods.rendering_methods("image")
            if methods.get(n).role == "single" and pipeline.resolve(scene, n)[3] is None]


#: the parameter whose choices the equal-error study runs as variants of a method (how the
#: light's transmittance reaches each sample: its own march, a deep shadow map, ...)
VARIANT_PARAM = "light_transmittance"


def method_variants(spec, only=None) -> list[dict]:
    """[{VARIANT_PARAM: choice}, ...] for a method with that parameter (the choices in
    ``only`` when given), else [{}]."""
    for prm in spec.parameters:
        if prm.name == VARIANT_PARAM and prm.choices:
            return [{VARIANT_PARAM: c} for c in prm.choices if only is None or c in only] or [{}]
    return [{}]


def equal_error_study(scene_name: str, width: int, peer_spps=EQUAL_ERROR_SPP, referee: str = "single_reference",
                      referee_spp: int = REFEREE_SPP, method_names=None, repeats: int = 3, quality: str = "standard",
                      variants=None, numpy_seconds: float = NUMPY_SECONDS) -> dict:
    """Every single-scattering method that takes the scene (those of ``method_names``) against
    Cycles with one volume bounce, all measured against ONE referee: the converged
    ``single_reference`` (default; at a user's size Cycles' own 4096-spp referee is not
    needed) or Cycles at ``referee_spp`` (core/evaluation/equal_error.py). Cycles runs once
    per setting, timed as its render call (the benchmark's own Cycles rows when it ran them).
    Each method runs its quality sweep on the GPU once per choice of its light transmittance
    (method_variants; ``variants`` limits the choices), with numpy timed too for the
    GPU/numpy ratio while a numpy frame takes under ``numpy_seconds``. A sweep stops once
    its error is below every Cycles point's (its later, costlier points would change no
    speed-up: the time to an error is read off the cheapest point that reaches it)."""
    from ..core.evaluation import equal_error
    from ..operators import compare, pipeline

    pipeline.load_blender_methods()
    scene = builtin_scenes.build(scene_name, width)
    if referee == "cycles":
        ref, floor = cycles_referee(scene, referee_spp)
        referee_text = f"cycles single, {referee_spp} spp (2 seeds)"
    else:
        ref, _, floor, _ = compare.reference_image(scene, SINGLE_REFERENCE, quality)
        referee_text = f"{SINGLE_REFERENCE} ({quality})"
    mask = M.medium_mask(ref)
    peer = []
    for spp in peer_spps:
        result, timing = peer_render(scene, {"spp": spp, "seed": PEER_SEED, "single": True})
        peer.append((f"{spp}", timing["seconds"], M.rel_rmse(result.image, ref, mask)))
        _log(f"[bench] equal-error {scene_name} cycles {spp} spp: {timing['seconds']:.2f} s, error {peer[-1][2]:.3g}")
    rows = []
    chosen = equal_error_methods(scene)
    for method in [m for m in chosen if m in method_names] if method_names else chosen:
        spec = methods.get(method)
        for variant in method_variants(spec, variants):
            points, numpy_ok, target = [], numpy_seconds > 0, min(e for _, _, e in peer)
            for sweep_params in spec.sweep or ({},):
                if points and min(p["error"] for p in points) <= target:
                    break  # below every Cycles point's error: the costlier points change no speed-up
                params = {**sweep_params, **variant}
                try:
                    gpu_result, gpu_t = time_frames(lambda p=params, m=method: pipeline.render(scene, m, "auto", p),
                                                    warmup=1, repeats=repeats)
                except InputError as exc:
                    _log(f"[bench] equal-error {scene_name} {method} {params}: refused ({exc})")
                    continue
                cpu_t = None
                if gpu_result.device == "gpu" and numpy_ok:
                    _, cpu_t = time_frames(lambda p=params, m=method: pipeline.render(scene, m, "cpu", p), warmup=0,
                                           repeats=1)
                    numpy_ok = cpu_t["seconds"] < numpy_seconds
                points.append({"params": dict(params), "seconds": gpu_t["seconds"], "device": gpu_result.device,
                               "cpu_seconds": cpu_t["seconds"] if cpu_t else None,
                               "error": M.rel_rmse(gpu_result.image, ref, mask)})
                _log(f"[bench] equal-error {scene_name} {method} {params}: {gpu_result.device} {gpu_t['seconds']:.3f} s, "
                     f"error {points[-1]['error']:.3g}")
            rows.append({"method": method, "light_transmittance": variant.get(VARIANT_PARAM, "-"), "points": points,
                         "speedups": equal_error.speedups([(p["seconds"], p["error"]) for p in points], peer)})
    return {"scene": scene_name, "width": scene.camera.width, "height": scene.camera.height,
            "referee": referee_text, "referee_floor": floor,
            "peer_points": [{"spp": lbl, "seconds": t, "error": e} for lbl, t, e in peer], "methods": rows}


def run_from(args) -> int:
    """``--from``: one document merged from earlier runs' JSONs (benchmark.merge_documents),
    drawn and reported without rendering."""
    if not (args.chart or args.report or args.json):
        raise InputError("--from needs at least one of --chart, --report, --json")
    docs = []
    for name in args.from_json:
        path = Path(name)
        if not path.is_file():
            raise InputError(f"--from: no such file: {name}")
        try:
            docs.append(json.loads(path.read_text()))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"--from: {name} is not JSON ({exc})") from exc
    try:
        doc = benchmark.merge_documents(docs, list(args.from_json))
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--from: {exc}") from exc
    write_outputs(args, doc)
    return 0


def run(args) -> int:
    from ..operators import pipeline

    if args.from_json:
        return run_from(args)
    if not args.json and not args.references_only:
        raise InputError("--json FILE is required (but with --from or --references-only)")
    if args.scaling:
        from .bench_scaling import run as run_scaling

        return run_scaling(args)
    if args.latency:
        from .bench_latency import run as run_latency

        return run_latency(args)
    if not args.chart and not args.equal_error_only and not args.references_only:
        raise InputError("--chart FILE.png is required (but with --latency, --scaling or --equal-error-only)")
    if args.width is not None and args.width < 4:
        raise InputError("--width must be at least 4")
    if args.repeats < 1:
        raise InputError("--repeats must be at least 1")
    scenes = args.scenes or (QUICK_SCENES if args.quick else tuple(builtin_scenes.BUILTIN))
    width = args.width or (QUICK_WIDTH if args.quick else WIDTH)
    ref_width = args.reference_width if args.reference_width is not None else (None if args.quick else REFERENCE_WIDTH)
    minutes = args.budget_minutes if args.budget_minutes is not None else (None if args.quick else BUDGET_MINUTES)
    sweep_points = args.sweep_points if args.sweep_points is not None else (None if args.quick else SWEEP_POINTS)
    ref_minutes = args.reference_minutes if args.reference_minutes is not None else (
        None if args.quick else REFERENCE_MINUTES)
    ref_minutes = ref_minutes or None
    t0, load0 = time.perf_counter(), __import__("os").getloadavg()
    pipeline.load_blender_methods()
    want_study = args.equal_error_only or (
        (not args.quick) if args.equal_error is None else args.equal_error)
    study_scenes = list(args.equal_error_scenes or scenes) if want_study else []
    if args.references_only:
        return compute_references(scenes, args.methods, width, ref_width, "quick" if args.quick else "standard",
                                  ref_minutes, study_scenes, args.equal_error_width, args.equal_error_only)
    only_skies = bool(args.methods) and all(n in methods.all_methods() and methods.get(n).kind == "sky"
                                            for n in args.methods)
    records, notes = ([], []) if args.equal_error_only or only_skies else run_bench(
        scenes, args.methods, args.quick, width, args.device, args.repeats, sweep_points, args.cycles_spp,
        not args.no_flip, reference_width=ref_width, budget_seconds=60.0 * minutes if minutes else None,
        with_peer=not args.no_cycles, reference_minutes=ref_minutes,
        study_spps={sc: EQUAL_ERROR_SPP for sc in study_scenes if sc in scenes}
        if args.equal_error_width == width and args.equal_error_referee == SINGLE_REFERENCE else None)
    studies = []
    want_study = want_study and not only_skies
    if want_study:
        pipeline.load_blender_methods()
        if PEER not in methods.all_methods():
            notes.append("equal-error study skipped: it needs the cycles method")
        else:
            for scene_name in args.equal_error_scenes or scenes:
                studies.append(equal_error_study(scene_name, args.equal_error_width, referee=args.equal_error_referee,
                                                 referee_spp=args.referee_spp,
                                                 method_names=args.equal_error_methods or args.methods,
                                                 quality="quick" if args.quick else "standard",
                                                 variants=args.equal_error_variants,
                                                 numpy_seconds=args.equal_error_numpy_seconds))
    sky = {}
    sky_names = [n for n, spec in methods.all_methods().items() if spec.kind == "sky"]
    want_sky = args.sky if args.sky is not None else (
        not args.quick and not args.equal_error_only and (not args.methods or any(n in args.methods for n in sky_names)))
    if want_sky:
        from . import bench_sky

        if "precomputed" in sky_names and (not args.methods or "precomputed" in args.methods):
            sky["precomputed"] = bench_sky.precomputed_study(
                args.sky_paths, device=args.device,
                variants=[v for v in bench_sky.PRECOMPUTED_VARIANTS if v[0] in args.sky_tables],
                budget_seconds=60.0 * args.sky_budget_minutes if args.sky_budget_minutes else None)
        if "preetham" in sky_names and (not args.methods or "preetham" in args.methods):
            sky["preetham"] = bench_sky.preetham_study(device=args.device)
    if not args.no_flip and any(r.get("flip") is None for r in records):
        notes.append("HDR-FLIP was unavailable for some rows (see flip_note in the metrics)")
    gpu = pipeline.gpu_status()
    import os

    meta = {"quick": bool(args.quick), "width": width, "reference_width": ref_width or width,
            "budget_minutes": minutes, "reference_minutes": ref_minutes, "sweep_points": sweep_points, "scenes": list(scenes), "device": args.device,
            "load average (start, end)": " ".join(f"{v:.1f}" for v in load0) + ", "
                                         + " ".join(f"{v:.1f}" for v in os.getloadavg()),
            "gpu": gpu.describe() if hasattr(gpu, "describe") else str(gpu),
            "reference_cache": str(benchmark.reference_dir()), "total_seconds": round(time.perf_counter() - t0, 2),
            **({"equal_error_width": args.equal_error_width} if studies else {})}
    doc = {"meta": meta, "records": records, "notes": notes, "equal_error": studies, "sky": sky}
    write_outputs(args, doc)
    return 0


def write_outputs(args, doc: dict) -> None:
    """Write --json, --chart (and the sky chart beside it) and --report of a document."""
    meta, records, notes, studies, sky = doc["meta"], doc["records"], doc["notes"], doc["equal_error"], doc["sky"]
    out = None
    if not args.json:
        pass
    elif args.json == "-":  # the JSON document is then the only thing on stdout
        out = "stdout"
        print(json.dumps(doc, default=float))
    else:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=1, default=float))
    chart = benchmark.draw_chart(records, args.chart) if args.chart else None
    if sky and args.chart:
        from .bench_sky import draw_chart as draw_sky

        meta["sky chart"] = str(draw_sky(sky, Path(args.chart).with_name(Path(args.chart).stem + "_sky.png")))
    if args.report:
        rp = Path(args.report)
        rp.parent.mkdir(parents=True, exist_ok=True)
        text = benchmark.report_text(records, notes, {**meta, "chart": str(chart)})
        if studies:
            from ..core.evaluation.equal_error import report_rows

            text += "\n## Equal-error speed-up against Cycles (single scattering)\n\n" + "\n".join(
                line for st in studies for line in report_rows(st))
        if sky:
            from .bench_sky import report_rows as sky_rows

            text += "\n## Skies\n\n" + "\n".join(sky_rows(sky))
        rp.write_text(text)
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    took = f" in {meta['total_seconds']} s" if "total_seconds" in meta else ""
    print(f"bench: {len(records)} rows, {len(studies)} equal-error studies{took} -> {out}, {chart}"
          + (f", {args.report}" if args.report else ""), file=sys.stderr)
