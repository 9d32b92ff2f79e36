"""``cli.py bench --scaling``: frame time against pixels, cost parameters, grid size and lights.

For every image method (not the references) on ``smoke``: time against the pixel count
(widths 64..1024), against each integer parameter whose larger values cost more
(Param.cost = +1: steps, light steps, slices, VPLs, map sizes, ... as methods declare them;
from a quarter to four times the default), against the grid's voxel count (the smoke plume
resampled to 64^3..512^3) and against the number of suns (1..8). Each study's exponent is
fitted above its first points (core/evaluation/scaling.py), and raymarch's and absorption's
fetch rate (skipping and termination off, so every fetch is counted) is set against the
probe's peak (gpu_shaders/throughput.py).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..core import methods
from ..core.errors import InputError, MethodRangeError
from ..core.evaluation import scaling
from ..core.evaluation.timing import Budget, time_frames
from ..core.model import builtin_scenes
from ..core.model.lights import SunLight

BASE_SCENE = "smoke"
FULL = {"widths": (64, 128, 256, 512, 1024), "factors": (0.25, 0.5, 1, 2, 4), "grids": (64, 128, 256, 512),
        "lights": (1, 2, 4, 8), "base_width": 256, "fit_pixels": 128**2, "efficiency_width": 512,
        "method_seconds": 90.0, "slow_frame": 0.5}
QUICK = {"widths": (32, 64, 128), "factors": (0.5, 1, 2), "grids": (32, 64), "lights": (1, 2),
         "base_width": 64, "fit_pixels": 32**2, "efficiency_width": 64, "method_seconds": None, "slow_frame": None}
#: marchers whose density fetches are counted exactly with skipping and termination off
FETCH_COUNTED = {"raymarch": {"skip": False, "threshold": 0.0}, "absorption": {}}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


_GRIDS: dict = {}


def grid_variant(scene, n: int):
    """The smoke plume resampled to n^3 voxels (same extent, same coefficients per unit density);
    the medium is built once per n and shared by every method of the run."""
    if n not in _GRIDS:
        density = builtin_scenes.upsample_linear(builtin_scenes.smoke_density(64).astype(np.float64), n)
        _GRIDS[n] = builtin_scenes.grid_medium(density.astype(np.float32), 2.0, "smoke", color=0.9,
                                               density_scale=6.0, anisotropy=0.2)
    return dataclasses.replace(scene, media=(_GRIDS[n],))


def light_variant(scene, k: int):
    """k suns spread in azimuth around the scene's sun, sharing its irradiance."""
    sun = scene.lights[0]
    suns = tuple(SunLight(builtin_scenes.sun_direction(35.0, 60.0 + 360.0 * i / k), np.asarray(sun.irradiance) / k)
                 for i in range(k))
    return dataclasses.replace(scene, lights=suns)


def cost_params(spec) -> list:
    """The integer parameters whose larger values cost more time (Param.cost = +1)."""
    return [p for p in spec.parameters if p.cost > 0 and isinstance(p.default, int) and not isinstance(p.default, bool)]


def _time(scene, method: str, device: str, params: dict, repeats: int):
    from ..operators import pipeline

    result, timing = time_frames(lambda: pipeline.render(scene, method, device, params), warmup=1, repeats=repeats)
    if result.method != method:
        raise MethodRangeError(f"{method} fell back to {result.method}")
    return result, timing["seconds"]


def _study(method: str, quantity: str, device: str, fit_from: float, cases, repeats: int,
           share: float = float("inf")) -> scaling.Study:
    """cases: [(x, scene, params)] in increasing x (a callable scene is built when its point runs).
    A point starts only while the study's time so far plus the next point's predicted time
    (the last point's wall time scaled linearly in x) stays within ``share`` seconds; the
    first two points always run (an exponent needs two). The point reached is in the notes."""
    study = scaling.Study(method, quantity, device, fit_from=fit_from)
    t0, last, last_x = time.perf_counter(), 0.0, None
    for i, (x, scene, params) in enumerate(cases):
        predicted = last * (x / last_x) if last_x else 0.0
        if not Budget.fits(share, time.perf_counter() - t0, predicted, i, least=2):
            study.notes.append(f"budget {share:.0f} s: stopped before x={x:g} (predicted {predicted:.1f} s)")
            _log(f"[scaling] {method} {quantity}: {study.notes[-1]}")
            break
        t_point = time.perf_counter()
        try:
            result, seconds = _time(scene() if callable(scene) else scene, method, device, params, repeats)
        except (InputError, MethodRangeError) as exc:
            study.notes.append(f"x={x:g}: {exc}")
            continue
        last, last_x = time.perf_counter() - t_point, float(x)
        study.device = result.device
        study.points.append((float(x), float(seconds)))
        _log(f"[scaling] {method} {quantity} {x:g}: {seconds:.3f} s ({result.device})")
    return study


def pixels_in_medium(scene) -> int:
    o, d = scene.camera.rays()
    t0, t1 = scene.medium_interval(o, d)
    return int((t1 > t0).sum())


def efficiency(method: str, width: int, device: str, repeats: int, peak: float) -> dict:
    spec = methods.get(method)
    scene = builtin_scenes.build(BASE_SCENE, width)
    params = {**FETCH_COUNTED[method], "steps": 128, **({"light_steps": 16} if "light_steps" in spec.defaults else {})}
    result, seconds = _time(scene, method, device, params, repeats)
    fetches = scaling.march_fetches(pixels_in_medium(scene), params["steps"],
                                    len(scene.lights) if "light_steps" in params else 0, params.get("light_steps", 0))
    rate = fetches / seconds
    return {"method": method, "scene": BASE_SCENE, "width": scene.camera.width, "height": scene.camera.height,
            "steps": params["steps"], "light_steps": params.get("light_steps", 0), "device": result.device,
            "fetches": fetches, "seconds": seconds, "fetches_per_second": rate,
            "fraction_of_peak": rate / peak if peak else float("nan")}


def base_scene_for(name: str, width: int):
    """smoke when the method takes it, else the first built-in scene it renders without a
    fallback (analytic: fog_point), else None."""
    from ..operators import pipeline

    for scene_name in (BASE_SCENE, *builtin_scenes.BUILTIN):
        scene = builtin_scenes.build(scene_name, width)
        if pipeline.resolve(scene, name)[3] is None:
            return scene_name
    return None


def run_scaling(method_names, quick: bool, device: str, repeats: int, method_seconds: float | None = -1.0):
    """Every study of every method (method_seconds: each method's time budget, shared out
    over its studies; -1: the configuration's, None: no limit). A method whose frame at the
    base width takes longer than the configuration's slow_frame runs its parameter studies at
    the largest measured width that does not (said in the study's notes)."""
    from ..operators import pipeline

    pipeline.load_blender_methods()
    cfg = QUICK if quick else FULL
    if method_seconds == -1.0:
        method_seconds = cfg["method_seconds"]
    names = list(method_names) if method_names else methods.rendering_methods("image")
    studies: list[scaling.Study] = []
    for name in names:
        spec = methods.get(name)
        scene_name = base_scene_for(name, cfg["base_width"])
        if scene_name is None:
            _log(f"[scaling] {name}: no built-in scene in its range (skipped)")
            continue
        params_list = cost_params(spec)
        budget = Budget(method_seconds, 1 + len(params_list) + (2 if scene_name == BASE_SCENE else 0))

        def timed(study_fn, budget=budget):
            t = time.perf_counter()
            study = study_fn(budget.share())
            budget.spent += time.perf_counter() - t
            budget.close_slot()
            studies.append(study)
            return study

        px = timed(lambda share, sn=scene_name, nm=name: _study(
            nm, f"pixels ({sn})" if sn != BASE_SCENE else "pixels", device, cfg["fit_pixels"],
            [(w * builtin_scenes.build(sn, w).camera.height, (lambda w=w: builtin_scenes.build(sn, w)), {})
             for w in cfg["widths"]], repeats, share))
        base_width = cfg["base_width"]
        if cfg["slow_frame"]:
            # the slow methods' parameter studies at a smaller size: the largest measured width
            # at or below the base whose frame took under slow_frame (else the smallest measured)
            sized = {round(x / builtin_scenes.build(scene_name, 1).camera.height): t for x, t in px.points}
            measured = {w: sized.get(w) for w in cfg["widths"] if w <= base_width}
            fast = [w for w, t in measured.items() if t is not None and t <= cfg["slow_frame"]]
            base_width = max(fast) if fast else min(cfg["widths"])
        base = builtin_scenes.build(scene_name, base_width)
        note = [] if base_width == cfg["base_width"] else [(f"at {base.camera.width}x{base.camera.height} "
                                                            f"(a frame at {cfg['base_width']} px took over "
                                                            f"{cfg['slow_frame']} s)")]
        for p in params_list:
            values = sorted({int(min(p.max or 1e12, max(p.min or 1, round(p.default * f)))) for f in cfg["factors"]})
            timed(lambda share, p=p, values=values, nm=name, base=base: _study(
                nm, p.name, device, p.default * cfg["factors"][0] * 2, [(v, base, {p.name: v}) for v in values],
                repeats, share)).notes[:0] = note
        if scene_name != BASE_SCENE:
            continue  # the grid and light variants are of the smoke plume
        timed(lambda share, nm=name, base=base: _study(nm, "grid voxels", device, cfg["grids"][1] ** 3,
                                            [(n**3, (lambda n=n: grid_variant(base, n)), {}) for n in cfg["grids"]],
                                            repeats, share)).notes[:0] = note
        timed(lambda share, nm=name, base=base: _study(nm, "lights", device, 1,
                                            [(k, light_variant(base, k), {}) for k in cfg["lights"]], repeats,
                                            share)).notes[:0] = note
    eff = []
    if device != "cpu":
        from ..gpu_shaders import throughput

        try:
            peak = throughput.measure()
            for m in FETCH_COUNTED:
                if m in names:
                    eff.append(efficiency(m, cfg["efficiency_width"], "gpu", repeats, peak.fetches_per_second))
                    _log(f"[scaling] {m} fetch rate {eff[-1]['fetches_per_second']:.3g}/s, "
                         f"{100 * eff[-1]['fraction_of_peak']:.0f}% of the probe's {peak.fetches_per_second:.3g}/s")
        except InputError as exc:
            _log(f"[scaling] no fetch-rate figures: {exc}")
    return studies, eff


def run(args) -> int:
    import os

    t0 = time.perf_counter()
    minutes = getattr(args, "budget_minutes", None)
    per_method = -1.0 if minutes is None else (60.0 * minutes if minutes > 0 else None)
    studies, eff = run_scaling(args.methods, args.quick, args.device, args.repeats, per_method)
    cfg = QUICK if args.quick else FULL
    meta = {"quick": bool(args.quick), "scene": BASE_SCENE, "device": args.device, "repeats": args.repeats,
            "budget per method (s)": cfg["method_seconds"] if per_method == -1.0 else per_method,
            "load average": " ".join(f"{v:.1f}" for v in os.getloadavg()), "total_seconds": round(time.perf_counter() - t0, 1)}
    keep = getattr(args, "keep", None)
    if keep:
        try:
            old = json.loads(Path(keep).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--keep {keep}: cannot read it ({exc})") from None
        ran = {s.method for s in studies}
        kept = [scaling.Study(**{k: v for k, v in d.items() if not k.startswith("exponent")})
                for d in old.get("studies", []) if d["method"] not in ran]
        studies = kept + studies
        eff = [e for e in old.get("efficiency", []) if e["method"] not in ran] + eff
        meta["kept from " + keep] = (f"{sorted({s.method for s in kept})} ("
                                     + ", ".join(f"{k}: {v}" for k, v in old.get("meta", {}).items()) + ")")
    doc = {"meta": meta, "studies": [s.to_json() for s in studies], "efficiency": eff}
    if args.json == "-":
        print(json.dumps(doc, default=float))
    else:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1, default=float))
    chart = scaling.draw_chart(studies, args.chart)
    if args.report:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(scaling.report_text(studies, {**meta, "chart": str(chart)}, eff))
    _log(f"bench --scaling: {len(studies)} studies in {meta['total_seconds']} s -> {args.json}, {chart}")
    return 0
