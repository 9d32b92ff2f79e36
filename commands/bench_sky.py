"""``cli.py bench --sky``: the sky methods on the benchmark's terms (error against time).

precomputed
    Its error against the brute-force sky path tracer (core/references/sky_reference.py:
    20 orders, the mean of two seeds, its noise floor half their difference) at the ground,
    sun zenith ``SUN_ZENITH``, over 6 elevations x 4 azimuths, in linear Rec.709 (the
    reference at 15 wavelengths, so a 3-wavelength table's colour error counts), for table
    sizes x wavelengths x orders, with each table set's build time (GPU builder when there
    is a context) and the time of one equirectangular texture from it (median of 3 after a
    warm-up). Variants run cheapest first within a time budget; the reference is cached in
    the reference cache.
preetham
    Against Blender's own PREETHAM Sky Texture (5.x still has it, beside SINGLE_SCATTERING,
    MULTIPLE_SCATTERING and HOSEK_WILKIE) baked through Cycles (operators/sky.py), with
    Blender's bake time beside ours, over a few suns and turbidities.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..core.evaluation import benchmark
from ..core.evaluation import metrics as M
from ..core.evaluation.timing import Budget, time_frames

SUN_ZENITH = 65.0
ELEVATIONS = (1.0, 4.0, 10.0, 25.0, 50.0, 85.0)
AZIMUTHS = 4
#: (tables, wavelengths, orders), roughly cheapest first: orders and wavelengths on the
#: reduced tables, then table size at the default 4 orders
PRECOMPUTED_VARIANTS = (("reduced", 3, 1), ("reduced", 3, 2), ("reduced", 3, 4), ("reduced", 3, 8),
                        ("reduced", 15, 4), ("medium", 3, 4), ("medium", 15, 4), ("full", 3, 4))
#: (sun elevation deg, sun rotation deg, turbidity)
PREETHAM_CASES = ((5.0, 0.0, 2.0), (30.0, 90.0, 3.0), (60.0, 200.0, 10.0))


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def directions(elevations=None, n_azimuth: int | None = None) -> np.ndarray:
    """(n_el, n_az, 3) unit directions, rows of one elevation (spectral_radiance's layout);
    ELEVATIONS x AZIMUTHS by default."""
    n_azimuth = n_azimuth or AZIMUTHS
    el = np.radians(np.asarray(ELEVATIONS if elevations is None else elevations, float))[:, None]
    az = ((np.arange(n_azimuth) + 0.5) / n_azimuth * 2 * math.pi)[None, :]
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) + 0 * az], -1)


def sun_at(zenith_deg: float) -> np.ndarray:
    z = math.radians(zenith_deg)
    return np.array([math.sin(z), 0.0, math.cos(z)])


def sky_reference(paths: int, orders: int = 20, zenith: float = SUN_ZENITH):
    """(RGB (n_dirs, 3), noise floor, seconds, cached?) of the brute-force sky, cached."""
    from ..core.methods import sky_precomputed as SP
    from ..core.references import sky_reference as R
    from ..core.sky import atmosphere as A

    desc = {"method": "sky_reference", "paths": paths, "orders": orders, "zenith": zenith,
            "elevations": list(ELEVATIONS), "azimuths": AZIMUTHS, "wavelengths": 15}
    key = hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:24]
    hit = benchmark.load_reference(key)
    if hit is not None:
        return hit[0], float(hit[1]["noise_floor"]), float(hit[1]["seconds"]), True
    params = SP.METHOD.params({})
    atm = SP.atmosphere_from_params(params).spectral(A.WAVELENGTHS_15)
    dirs = directions().reshape(-1, 3)
    t = time.perf_counter()
    sun_T = R.SunTransmittance(atm, n_r=128, n_mu=512, nodes=256)
    runs = [A.spectrum_to_rgb(atm.wavelengths, R.reference_radiance(atm, 0.0, dirs, sun_at(zenith), orders=orders,
                                                                     paths=paths // 2, sun_T=sun_T, seed=s))
            for s in (1, 2)]
    seconds = time.perf_counter() - t
    rgb = 0.5 * (runs[0] + runs[1])
    floor = R.compare(runs[0], runs[1]) / 2.0
    benchmark.store_reference(key, rgb, {"noise_floor": floor, "seconds": seconds}, desc)
    return rgb.astype(np.float32), floor, seconds, False


def table_builder(device: str):
    """The GPU table builder when there is a context (and device allows), else numpy's."""
    from ..core.sky.bruneton_tables import NUMPY_BUILDER

    if device == "cpu":
        return NUMPY_BUILDER
    from ..gpu_shaders import runtime

    if not runtime.ensure_context().available:
        return NUMPY_BUILDER
    from ..gpu_shaders.sky_precomputed import GPU_BUILDER

    return GPU_BUILDER


def precomputed_study(paths: int = 128, variants=PRECOMPUTED_VARIANTS, device: str = "auto", width: int = 256,
                      budget_seconds: float | None = None, repeats: int = 3) -> dict:
    """precomputed's error against the brute-force sky per (tables, wavelengths, orders),
    with the build and per-texture times; a variant starts only while the budget is not
    spent (the first always runs; what was not run is listed as skipped)."""
    from ..core.methods import sky_precomputed as SP
    from ..core.references import sky_reference as R
    from ..core.sky import atmosphere as A
    from ..operators import pipeline

    ref, floor, ref_seconds, cached = sky_reference(paths)
    _log(f"[sky] reference ({paths} paths, 20 orders) {'cached' if cached else f'in {ref_seconds:.0f} s'}, "
         f"noise floor {floor:.3g}")
    builder = table_builder(device)
    budget = Budget(budget_seconds, len(variants))
    rows, skipped = [], []
    dirs = directions()
    for i, (tables, wavelengths, orders) in enumerate(variants):
        if i and budget.seconds is not None and budget.spent >= budget.seconds:
            skipped.append({"tables": tables, "wavelengths": wavelengths, "orders": orders})
            continue
        t0 = time.perf_counter()
        params = SP.METHOD.params({"tables": tables, "wavelengths": wavelengths, "orders": orders, "width": width,
                                   "sun_elevation": math.radians(90.0 - SUN_ZENITH)})
        tab, info = SP.tables_for(params, builder)
        ours = A.spectrum_to_rgb(tab.wavelengths, SP.spectral_radiance(params, tab, dirs, sun_at(SUN_ZENITH)))
        error = R.compare(ours.reshape(-1, 3), ref)
        result, timing = time_frames(lambda p=params: pipeline.render(None, "precomputed", device, p), warmup=1,
                                     repeats=repeats)
        rows.append({"tables": tables, "wavelengths": wavelengths, "orders": orders, "builder": tab.builder,
                     "build_seconds": float(tab.seconds), "build_cached": bool(info["tables_cached"]),
                     "texture_seconds": timing["seconds"], "texture": f"{width}x{width // 2}",
                     "texture_device": result.device, "error": error, "scored": max(error, floor),
                     "within_noise": error <= floor, "wall_seconds": time.perf_counter() - t0})
        _log(f"[sky] precomputed {tables}/{wavelengths} wl/{orders} orders: error {error:.4f}, build "
             f"{tab.seconds:.1f} s ({'cached' if info['tables_cached'] else tab.builder}), texture "
             f"{timing['seconds']:.3f} s ({result.device})")
        budget.spent += time.perf_counter() - t0
        budget.close_slot()
    return {"sun_zenith": SUN_ZENITH, "directions": len(dirs.reshape(-1, 3)), "reference_paths": paths,
            "reference_orders": 20, "reference_floor": floor, "reference_seconds": ref_seconds, "rows": rows,
            "skipped": skipped}


def preetham_study(cases=PREETHAM_CASES, width: int = 128, samples: int = 16, device: str = "auto",
                   repeats: int = 3) -> dict:
    """preetham against Blender's PREETHAM Sky Texture baked through Cycles at ``samples``
    spp: relative RMSE over the texture, our texture time and Blender's bake time."""
    from ..core.methods import sky_preetham as P
    from ..operators import pipeline
    from ..operators import sky as S

    rows = []
    for e, r, T in cases:
        params = P.METHOD.params({"sun_elevation": math.radians(e), "sun_rotation": math.radians(r),
                                  "turbidity": T, "width": width})
        result, timing = time_frames(lambda p=params: pipeline.render(None, "preetham", device, p), warmup=1,
                                     repeats=repeats)
        theirs, bake_seconds = S.bake_blender_sky("PREETHAM", math.radians(e), math.radians(r), T, width,
                                                  width // 2, samples=samples)
        err = M.rel_rmse(result.image, theirs, np.ones(theirs.shape[:2], bool))
        rows.append({"sun_elevation": e, "sun_rotation": r, "turbidity": T, "error": err,
                     "seconds": timing["seconds"], "device": result.device, "blender_bake_seconds": bake_seconds})
        _log(f"[sky] preetham e={e:g} r={r:g} T={T:g}: {err:.4%} from Blender's PREETHAM; ours "
             f"{timing['seconds']:.3f} s ({result.device}), Blender's bake {bake_seconds:.2f} s")
    return {"texture": f"{width}x{width // 2}", "blender_samples": samples, "rows": rows}


def report_rows(sky: dict) -> list[str]:
    """Markdown for the sky studies."""
    lines = []
    pre = sky.get("precomputed")
    if pre:
        lines += [(f"### precomputed against the brute-force sky (sun zenith {pre['sun_zenith']:g} deg, ground, "
                   f"{pre['directions']} directions, {pre['reference_paths']} paths a direction, "
                   f"{pre['reference_orders']} orders; its noise floor {pre['reference_floor']:.3g})"), "",
                  "| tables | wavelengths | orders | rel RMSE (RGB) | build s (builder) | texture s |",
                  "|---|---|---|---|---|---|"]
        for r in pre["rows"]:
            floor = " (at the reference's noise)" if r["within_noise"] else ""
            lines.append(f"| {r['tables']} | {r['wavelengths']} | {r['orders']} | {r['error']:.4f}{floor} | "
                         f"{r['build_seconds']:.1f} ({r['builder']}{', cached' if r['build_cached'] else ''}) | "
                         f"{r['texture_seconds']:.3f} ({r['texture']}, {r['texture_device']}) |")
        for s in pre.get("skipped", []):
            lines.append(f"| {s['tables']} | {s['wavelengths']} | {s['orders']} | not run (budget) | - | - |")
        lines.append("")
    pr = sky.get("preetham")
    if pr:
        lines += [(f"### preetham against Blender's PREETHAM Sky Texture ({pr['texture']}, baked through Cycles at "
                   f"{pr['blender_samples']} spp)"), "",
                  "| sun elevation | rotation | turbidity | rel RMSE | ours s | Blender bake s |",
                  "|---|---|---|---|---|---|"]
        for r in pr["rows"]:
            lines.append(f"| {r['sun_elevation']:g} | {r['sun_rotation']:g} | {r['turbidity']:g} | {r['error']:.4%} | "
                         f"{r['seconds']:.3f} ({r['device']}) | {r['blender_bake_seconds']:.2f} |")
        lines.append("")
    return lines


def draw_chart(sky: dict, path) -> Path:
    """Two log-log panels: precomputed's error against its table build time and against
    the time of one texture (a marker per table size x wavelengths x orders, the
    reference's noise dotted), preetham's error against Blender's beside its texture time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    pre = sky.get("precomputed") or {"rows": []}
    for r in pre["rows"]:
        label = f"precomputed {r['tables']}, {r['wavelengths']} wl, {r['orders']} orders"
        for ax, x in zip(axes, (r["build_seconds"], r["texture_seconds"]), strict=True):
            ax.plot([x], [max(r["error"], 1e-5)], "o", label=label)
    for r in (sky.get("preetham") or {"rows": []})["rows"]:
        label = f"preetham vs Blender, elevation {r['sun_elevation']:g}, T {r['turbidity']:g}"
        axes[1].plot([r["seconds"]], [max(r["error"], 1e-5)], "s", label=label)
        axes[1].plot([r["blender_bake_seconds"]], [max(r["error"], 1e-5)], "x", color="black")
    for ax, xlabel in zip(axes, ("table build seconds (once, then cached)",
                                 "seconds per texture (x: Blender's own PREETHAM bake)"), strict=True):
        if pre.get("reference_floor"):
            ax.axhline(pre["reference_floor"], ls=":", color="grey", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel("relative RMSE (RGB)", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(f"Skies: precomputed against the brute-force sky (sun zenith {pre.get('sun_zenith', SUN_ZENITH):g} "
                 "deg; dotted: its noise), preetham against Blender's PREETHAM")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
