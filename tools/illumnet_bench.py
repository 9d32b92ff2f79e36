"""illumnet on ``cloud``: error against the path tracer ``reference`` as N and D grow (with
the best single-scattering error beside it), and the speed figures of issue 15 measured in
one run: network build, light change -> image within 2x of the converged error, to
convergence, and Cycles' time to the same error (interleaved with illumnet's timings).

    .venv/bin/python tools/illumnet_bench.py [--size 128] [--ref-spp 512] [--out docs/illumnet/bench]

Prints each figure as it is measured and writes <out>.json and <out>.md. The reference
is the mean of two seeds (cached in the reference cache); every error is the relative RMSE
over the pixels the medium covers, with the reference's noise floor beside it and the
excess over it (removed in quadrature).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from cli import load_package

load_package()

import numpy as np
from participating_media.core.evaluation import benchmark
from participating_media.core.evaluation import metrics as M
from participating_media.core.evaluation.equal_error import time_to_reach
from participating_media.core.methods import illumnet
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import SunLight


def log(*a):
    print(*a, flush=True)


def reference(scene, spp):
    from participating_media.operators import pipeline

    params = {"spp": spp, "target_noise": 0.0, "tool": "illumnet_bench"}
    key = benchmark.cache_key(scene, "reference", params)
    hit = benchmark.load_reference(key)
    if hit is not None:
        return hit[0], float(hit[1]["noise_floor"]), float(hit[1]["seconds"])
    t = time.perf_counter()
    a, b = (pipeline.render(scene, "reference", "cpu", {"spp": spp, "target_noise": 0.0, "seed": s}).image
            for s in benchmark.SEEDS)
    img = 0.5 * (a + b)
    floor = M.rel_rmse(a, b, M.medium_mask(img)) / 2.0  # of the mean of the two
    sec = time.perf_counter() - t
    benchmark.store_reference(key, img, {"noise_floor": floor, "seconds": sec},
                              {"scene": scene.name, "method": "reference", "params": params})
    return img, floor, sec


def excess(err, floor):
    return math.sqrt(max(err * err - floor * floor, 0.0))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--ref-spp", type=int, default=512)
    ap.add_argument("--cycles-spp", type=int, nargs="+", default=[4, 16, 64])
    ap.add_argument("--table", default="500x64,2000x64,8000x64,2000x16,2000x32,2000x128")
    ap.add_argument("--speed", default="2000x64", help="particles x directions of the speed figures")
    ap.add_argument("--device", default="gpu")
    ap.add_argument("--timing-size", type=int, default=128,
                    help="also time illumnet's light change at this image size (no error: no reference there; 0: skip)")
    ap.add_argument("--criterion", choices=("total", "excess"), default="total",
                    help="compare errors as they are (total) or with the reference's noise floor removed in "
                         "quadrature (excess): 'within 2x of the converged error' and Cycles' time to it")
    ap.add_argument("--out", default=str(ROOT / "docs" / "illumnet" / "bench"))
    args = ap.parse_args(argv)
    from participating_media.operators import pipeline

    load = os.getloadavg()
    log(f"[illumnet] load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    scene = builtin_scenes.build("cloud", args.size, args.size)
    out = {"size": args.size, "ref_spp": args.ref_spp, "load_start": load, "table": [], "device": args.device,
           "criterion": args.criterion, "raymarch": None, "noise_floor": None}
    if args.table:  # the N x D table and the single-scattering error need the first light's reference
        t = time.perf_counter()
        ref, floor, ref_sec = reference(scene, args.ref_spp)
        log(f"[illumnet] reference {args.ref_spp} spp x 2 seeds: {ref_sec:.0f} s (got in "
            f"{time.perf_counter() - t:.0f} s), noise floor {floor:.4f}")
        mask = M.medium_mask(ref)
        out["noise_floor"] = floor

        def err(img):
            e = M.rel_rmse(img, ref, mask)
            return e, excess(e, floor)

        rm = pipeline.render(scene, "raymarch", "auto", {"steps": 512, "light_steps": 64})
        out["raymarch"] = {"params": "steps=512, light_steps=64", "error": err(rm.image)[0],
                           "excess": err(rm.image)[1]}
        log(f"[illumnet] raymarch (single scattering, best): {out['raymarch']}")

    for item in filter(None, args.table.split(",")):
        n, d = (int(x) for x in item.split("x"))
        p = {"particles": n, "directions": d, "tolerance": 1e-3, "warm_start": False, "iterations": 400}
        illumnet.NETWORK_CACHE.clear()
        pipeline.STATES.clear()
        r = pipeline.render(scene, "illumnet", args.device, p)
        e, x = err(r.image)
        row = {"particles": r.one_time.get("particles"), "requested": n, "directions": d, "error": e, "excess": x,
               "iterations": r.one_time.get("iterations"), "network_seconds": r.one_time.get("network_seconds"),
               "iterate_seconds": r.one_time.get("iterate_seconds"), "draw_seconds": r.seconds,
               "g_effective": r.one_time.get("g_effective"), "device": r.device, "warnings": r.warnings}
        out["table"].append(row)
        log(f"[illumnet] N={row['particles']} D={d}: error {e:.4f} (excess {x:.4f}), {row['iterations']} it, "
            f"network {row['network_seconds']:.2f} s, iterate {row['iterate_seconds']:.2f} s, draw {r.seconds:.3f} s "
            f"on {r.device}")

    best = min(out["table"], key=lambda r: r["error"]) if out["table"] else None
    out["best"] = {"particles": best["requested"], "directions": best["directions"]} if best else None
    n, d = (int(x) for x in args.speed.split("x"))
    out["speed_setting"] = {"particles": n, "directions": d}
    # speed at the best setting: the network once, then a light change (the sun 5 deg over)
    moved = replace(scene, lights=(SunLight(builtin_scenes.sun_direction(40.0, 125.0), 4.0),))
    ref_m, floor_m, _ = reference(moved, args.ref_spp)
    mask_m = M.medium_mask(ref_m)
    out["noise_floor_moved"] = floor_m
    log(f"[illumnet] reference of the moved light: {args.ref_spp} spp x 2, noise floor {floor_m:.4f}")

    def err_m(img):
        return M.rel_rmse(img, ref_m, mask_m)

    def crit(e):  # the error the 2x and equal-error figures compare
        return excess(e, floor_m) if args.criterion == "excess" else e

    base = {"particles": n, "directions": d, "tolerance": 0.0, "warm_start": True}
    illumnet.NETWORK_CACHE.clear()
    illumnet.LAST_SOLUTION.clear()
    pipeline.STATES.clear()
    r0 = pipeline.render(scene, "illumnet", args.device, {**base, "tolerance": 1e-4, "iterations": 400})
    out["network_seconds"] = r0.one_time["network_seconds"]
    solved = illumnet.LAST_SOLUTION[next(k for k in illumnet.LAST_SOLUTION)]
    conv = pipeline.render(moved, "illumnet", args.device, {**base, "tolerance": 1e-4, "iterations": 400,
                                                            "warm_start": False})
    e_conv = err_m(conv.image)
    t_conv = conv.one_time["direct_seconds"] + conv.one_time["iterate_seconds"] + conv.seconds
    out["converged"] = {"error": e_conv, "excess": excess(e_conv, floor_m), "iterations": conv.one_time["iterations"],
                        "seconds": t_conv, "noise_floor": floor_m}
    log(f"[illumnet] converged after the light change (cold): {out['converged']}")
    curve = []
    for start in ("warm", "cold"):
        for k in (1, 2, 4, 8, 16):
            pipeline.STATES.clear()
            for kk in list(illumnet.LAST_SOLUTION):
                illumnet.LAST_SOLUTION[kk] = solved  # the old light's solution
            r = pipeline.render(moved, "illumnet", args.device, {**base, "iterations": k, "warm_start": start == "warm"})
            sec = r.one_time["direct_seconds"] + r.one_time["iterate_seconds"] + r.seconds
            e = err_m(r.image)
            curve.append({"start": start, "iterations": k, "seconds": sec, "error": e, "excess": excess(e, floor_m)})
            log(f"[illumnet] light change, {start} start, {k} iterations: {sec:.3f} s, error {e:.4f}")
    out["light_change"] = curve
    out["transport"] = illumnet.METHOD.params({})["transport"]
    out["iteration_device"] = conv.one_time.get("iteration_device")
    out["device_trial"] = conv.one_time.get("device_trial")
    other = "sweep" if out["transport"] == "hop" else "hop"
    pipeline.STATES.clear()
    alt = pipeline.render(moved, "illumnet", args.device, {**base, "tolerance": 1e-4, "iterations": 400,
                                                           "warm_start": False, "transport": other})
    out["other_transport"] = {"transport": other, "iterations": alt.one_time["iterations"],
                              "seconds": alt.one_time["iterate_seconds"], "error": err_m(alt.image)}
    log(f"[illumnet] {other} to 1e-4 cold: {out['other_transport']}; iterating on {out['iteration_device']} "
        f"(one timed iteration each: {out['device_trial']})")
    for start in ("warm", "cold"):
        ok = [c for c in curve if c["start"] == start and crit(c["error"]) <= 2.0 * crit(e_conv)]
        out[f"within_2x_{start}"] = min(ok, key=lambda c: c["seconds"]) if ok else None
    # Cycles (all bounces) at increasing spp, interleaved with illumnet's converged frame
    from participating_media.operators.cycles_reference import render_cycles

    cyc, ill_times = [], []
    for spp in (s for s in args.cycles_spp if s > 0):
        pipeline.STATES.clear()
        r = pipeline.render(moved, "illumnet", args.device, {**base, "tolerance": 1e-4, "iterations": 400,
                                                             "warm_start": False})
        ill_times.append(r.one_time["direct_seconds"] + r.one_time["iterate_seconds"] + r.seconds)
        t = time.perf_counter()
        img, _ = render_cycles(moved, spp=spp, seed=3)
        sec = time.perf_counter() - t
        e = err_m(img)
        cyc.append({"spp": spp, "seconds": sec, "error": e, "excess": excess(e, floor_m), "load": os.getloadavg()[0]})
        log(f"[illumnet] cycles {spp} spp: {sec:.1f} s, error {e:.4f} (excess {excess(e, floor_m):.4f}); "
            f"illumnet converged {ill_times[-1]:.2f} s; load {os.getloadavg()[0]:.1f}")
    out["cycles"] = cyc
    out["illumnet_converged_seconds"] = ill_times
    t_same = time_to_reach([(c["seconds"], crit(c["error"])) for c in cyc], crit(e_conv))
    out["cycles_seconds_to_converged_error"] = t_same
    # illumnet's light change at the timing size: the same solution, a larger draw
    big = moved.with_resolution(args.timing_size, args.timing_size) if args.timing_size > 0 else None
    timing = []
    for start in ("warm", "cold") if args.timing_size > 0 else ():
        pipeline.STATES.clear()
        for kk in list(illumnet.LAST_SOLUTION):
            illumnet.LAST_SOLUTION[kk] = solved
        r = pipeline.render(big, "illumnet", args.device, {**base, "tolerance": 1e-4, "iterations": 400,
                                                           "warm_start": start == "warm"})
        timing.append({"start": start, "iterations": r.one_time["iterations"], "direct_seconds": r.one_time[
            "direct_seconds"], "iterate_seconds": r.one_time["iterate_seconds"], "draw_seconds": r.seconds})
        log(f"[illumnet] {args.timing_size}^2 light change to convergence, {start}: {timing[-1]}")
    out["timing_size"], out["timing"] = args.timing_size, timing
    out["load_end"] = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".json").write_text(json.dumps(out, indent=1, default=str))
    log(f"[illumnet] Cycles to error {e_conv:.4f}: {t_same} s; illumnet converged median "
        f"{float(np.median(ill_times)):.2f} s; load {out['load_end']}")
    write_md(out, Path(args.out + ".md"))


def write_md(out, path):
    lines = [f"# illumnet on cloud, {out['size']}x{out['size']}, {out['device']}", "",
             (f"Reference: path tracer, {out['ref_spp']} spp x 2 seeds, noise floor "
              + (f"{out['noise_floor']:.4f} (first light), " if out["noise_floor"] is not None else "")
              + f"{out['noise_floor_moved']:.4f} (the moved light: the speed figures). "
              f"Load {out['load_start'][0]:.1f} at the start, {out['load_end'][0]:.1f} at the end."), "",
             ("Errors compared with the noise floor removed in quadrature (excess)." if out["criterion"] == "excess"
              else "Errors compared as measured (noise floor included)."), "",
             "| particles | directions | g kept | iterations | rel RMSE | excess over noise | network s | iterate s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in out["table"]:
        lines.append(f"| {r['particles']} | {r['directions']} | {r['g_effective']:.2f} | {r['iterations']} | "
                     f"{r['error']:.3f} | {r['excess']:.3f} | {r['network_seconds']:.2f} | {r['iterate_seconds']:.2f} |")
    rm = out["raymarch"]
    if rm:
        lines += ["", (f"Best single scattering (raymarch {rm['params']}): rel RMSE {rm['error']:.3f} "
                       f"(excess {rm['excess']:.3f}).")]
    lines.append("")
    c = out["converged"]
    sp = out["speed_setting"]
    lines += [f"Speed figures at {sp['particles']} particles x {sp['directions']} directions "
              + (f"(best of the table: {out['best']['particles']} x {out['best']['directions']})." if out["best"]
                 else "."),
              f"Network build: {out['network_seconds']:.2f} s.",
              (f"Light change (sun 5 deg over) to convergence ({out['transport']}, cold, tolerance 1e-4): "
               f"{c['seconds']:.2f} s, {c['iterations']} iterations, error {c['error']:.3f} "
               f"(excess {c['excess']:.3f}); iterated on "
               f"{out['iteration_device']} (one timed iteration each: {out['device_trial']})."), ""]
    for start in ("warm", "cold"):
        w = out[f"within_2x_{start}"]
        lines.append(f"Within 2x of the converged error, {start} start: "
                     + (f"{w['seconds']:.3f} s ({w['iterations']} iterations, error {w['error']:.3f}, "
                        f"excess {w.get('excess', float('nan')):.3f})" if w else "not reached"))
    h = out["other_transport"]
    lines.append(f"transport={h['transport']} instead, cold, to 1e-4: {h['iterations']} iterations, "
                 f"{h['seconds']:.2f} s iterating (default {out['transport']}: {c['iterations']}).")
    lines += ["", "| Cycles spp | seconds | rel RMSE | excess | load |", "|---|---|---|---|---|"]
    lines += [f"| {x['spp']} | {x['seconds']:.1f} | {x['error']:.3f} | {x.get('excess', float('nan')):.3f} | "
              f"{x.get('load', float('nan')):.1f} |" for x in out["cycles"]]
    t = out["cycles_seconds_to_converged_error"]
    lines += ["", "Cycles' time to illumnet's converged error (straight line in log-log between the bracketing spp): "
              + (f"{t:.1f} s" if t else "not reached at these spp")]
    if out["timing"]:
        lines += ["", f"At {out['timing_size']}x{out['timing_size']} (times only):", "",
                  "| start | iterations | direct s | iterate s | draw s |", "|---|---|---|---|---|"]
        lines += [f"| {x['start']} | {x['iterations']} | {x['direct_seconds']:.3f} | {x['iterate_seconds']:.2f} | "
              f"{x['draw_seconds']:.3f} |" for x in out["timing"]]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
