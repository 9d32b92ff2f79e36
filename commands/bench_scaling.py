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
from ..core.evaluation.timing import time_frames
from ..core.model import builtin_scenes
from ..core.model.lights import SunLight

BASE_SCENE = "smoke"
FULL = {"widths": (64, 128, 256, 512, 1024), "factors": (0.25, 0.5, 1, 2, 4), "grids": (64, 128, 256, 512),
        "lights": (1, 2, 4, 8), "base_width": 256, "fit_pixels": 128**2, "efficiency_width": 512}
QUICK = {"widths": (32, 64, 128), "factors": (0.5, 1, 2), "grids": (32, 64), "lights": (1, 2),
         "base_width": 64, "fit_pixels": 32**2, "efficiency_width": 64}
#: marchers whose density fetches are counted exactly with skipping and termination off
FETCH_COUNTED = {"raymarch": {"skip": False, "threshold": 0.0}, "absorption": {}}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def grid_variant(scene, n: int):
    """The smoke plume resampled to n^3 voxels (same extent, same coefficients per unit density)."""
    density = builtin_scenes.upsample_linear(builtin_scenes.smoke_density(64).astype(np.float64), n)
    med = builtin_scenes.grid_medium(density.astype(np.float32), 2.0, "smoke", color=0.9, density_scale=6.0,
                                     anisotropy=0.2)
    return dataclasses.replace(scene, media=(med,))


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


def _study(method: str, quantity: str, device: str, fit_from: float, cases, repeats: int) -> scaling.Study:
    """cases: [(x, scene, params)]."""
    study = scaling.Study(method, quantity, device, fit_from=fit_from)
    for x, scene, params in cases:
        try:
            result, seconds = _time(scene, method, device, params, repeats)
        except (InputError, MethodRangeError) as exc:
            study.notes.append(f"x={x:g}: {exc}")
            continue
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


def run_scaling(method_names, quick: bool, device: str, repeats: int):
    from ..operators import pipeline

    pipeline.load_blender_methods()
    cfg = QUICK if quick else FULL
    names = list(method_names) if method_names else methods.rendering_methods("image")
    studies: list[scaling.Study] = []
    for name in names:
        spec = methods.get(name)
        scene_name = base_scene_for(name, cfg["base_width"])
        if scene_name is None:
            _log(f"[scaling] {name}: no built-in scene in its range (skipped)")
            continue
        base = builtin_scenes.build(scene_name, cfg["base_width"])
        sized = [builtin_scenes.build(scene_name, w) for w in cfg["widths"]]
        studies.append(_study(name, f"pixels ({scene_name})" if scene_name != BASE_SCENE else "pixels", device,
                              cfg["fit_pixels"], [(s.camera.width * s.camera.height, s, {}) for s in sized], repeats))
        for p in cost_params(spec):
            values = sorted({int(min(p.max or 1e12, max(p.min or 1, round(p.default * f)))) for f in cfg["factors"]})
            studies.append(_study(name, p.name, device, p.default * cfg["factors"][0] * 2,
                                  [(v, base, {p.name: v}) for v in values], repeats))
        if scene_name != BASE_SCENE:
            continue  # the grid and light variants are of the smoke plume
        studies.append(_study(name, "grid voxels", device, cfg["grids"][1] ** 3,
                              [(n**3, grid_variant(base, n), {}) for n in cfg["grids"]], repeats))
        studies.append(_study(name, "lights", device, 1,
                              [(k, light_variant(base, k), {}) for k in cfg["lights"]], repeats))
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
    studies, eff = run_scaling(args.methods, args.quick, args.device, args.repeats)
    meta = {"quick": bool(args.quick), "scene": BASE_SCENE, "device": args.device, "repeats": args.repeats,
            "load average": " ".join(f"{v:.1f}" for v in os.getloadavg()), "total_seconds": round(time.perf_counter() - t0, 1)}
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
