#!/usr/bin/env python3
"""Frame time at equal error of raymarch's light-transmittance providers (issue 9's speed
target): on a scene (default ``cloud`` at 256x256) raymarch with its own light march
(``light_transmittance=march``, a sweep of camera and light steps) against the deep
shadow map and TFM providers (a sweep of camera steps and light-volume sizes), each image
measured against ``single_reference`` (operators/compare.py, cached) on the medium's
pixels.

Each light volume is built once (its build time, ``map_seconds``, reported apart, as the
prepared state: core/evaluation/timing.py) and kept for the frames of every camera step
count that uses it. The frames are then timed interleaved: ``--repeats`` rounds, each
rendering every configuration once, so the machine's load falls on all of them alike.
Per configuration: the median wall time and the median CPU time of the process
(``time.process_time``: llvmpipe's threads are the process's, so this is the work done,
much less sensitive to other processes on a loaded machine than the wall time).

Prints the load (``os.getloadavg``), one line per configuration and, per provider, the
fastest frame within ``--target`` (default 2%) and its speed-up over the fastest light
march within it, by wall and by CPU time.

    .venv/bin/python tools/bench_light_transmittance.py [--scene cloud --size 256 --device gpu]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: camera steps x light steps: where the light march reaches the target, and below it
MARCH = [{"steps": n, "light_steps": m} for n in (32, 48, 64, 96, 128) for m in (8, 16, 32, 64)]
#: camera steps x light volumes (texels per side, depth slices, extinction samples per texel)
MAPS = [(128, 96, 128), (192, 128, 192), (256, 128, 256)]
VOLUME = [{"steps": n, "light_map_size": s, "light_slices": k, "light_map_samples": m}
          for s, k, m in MAPS for n in (32, 48, 64, 96)]
SHOWN = ("steps", "light_steps", "light_map_size", "light_slices", "light_map_samples")


def configurations(providers) -> list[dict]:
    return [{**point, "light_transmittance": p} for p in providers for point in (MARCH if p == "march" else VOLUME)]


def fastest(rows, provider: str, target: float, key: str):
    ok = [r for r in rows if r["provider"] == provider and r["rel_rmse"] <= target]
    return min(ok, key=lambda r: r[key]) if ok else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="cloud")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--device", default="gpu")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--target", type=float, default=0.02)
    ap.add_argument("--providers", default="march,dsm,tfm")
    ap.add_argument("--json", default=None, help="write the rows to this file")
    args = ap.parse_args(argv)

    from cli import load_package

    load_package()
    from participating_media.core.evaluation import metrics
    from participating_media.core.model import builtin_scenes
    from participating_media.operators import compare, pipeline

    providers = args.providers.split(",")
    scene = builtin_scenes.build(args.scene, args.size, args.size)
    ref = compare.reference_image(scene, "single_reference")[0]
    mask = metrics.medium_mask(ref)
    configs = configurations(providers)
    pipeline.STATES.clear()
    pipeline.STATES.capacity = 4 * len(MAPS) + 4  # every map stays prepared while the rounds run
    print(f"load average at the start: {os.getloadavg()}", flush=True)

    def render(p):
        result = pipeline.render(scene, "raymarch", args.device, p)
        if result.device != args.device:
            raise SystemExit(f"raymarch ran on {result.device}, not {args.device}: {result.warnings}")
        return result

    rows, images, maps = [], {}, {}
    for i, p in enumerate(configs):  # warm-up: compiles the shaders, builds each map once
        result = render(p)
        key = tuple(p.get(k) for k in ("light_transmittance", "light_map_size", "light_slices", "light_map_samples"))
        if p["light_transmittance"] != "march" and key not in maps:
            maps[key] = float(result.one_time.get("map_seconds", 0.0))
        images[i] = result.image
    walls = {i: [] for i in range(len(configs))}
    cpus = {i: [] for i in range(len(configs))}
    for _ in range(max(1, args.repeats)):
        for i, p in enumerate(configs):
            c, t = time.process_time(), time.perf_counter()
            render(p)
            walls[i].append(time.perf_counter() - t)
            cpus[i].append(time.process_time() - c)
    for i, p in enumerate(configs):
        key = tuple(p.get(k) for k in ("light_transmittance", "light_map_size", "light_slices", "light_map_samples"))
        row = {"provider": p["light_transmittance"], **{k: p[k] for k in SHOWN if k in p}, "device": args.device,
               "seconds": round(statistics.median(walls[i]), 4), "cpu_seconds": round(statistics.median(cpus[i]), 4),
               "map_seconds": round(maps.get(key, 0.0), 2),
               "rel_rmse": round(metrics.rel_rmse(images[i], ref, mask), 5)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(f"load average at the end: {os.getloadavg()}", flush=True)
    best = {}
    for provider in providers:
        best[provider] = {key: fastest(rows, provider, args.target, key) for key in ("seconds", "cpu_seconds")}
    for provider in providers:
        for key, what in (("seconds", "wall"), ("cpu_seconds", "CPU")):
            row, base = best[provider][key], best.get("march", {}).get(key)
            if row is None:
                print(f"{provider}: no configuration within {args.target:.1%}")
                break
            speed = f", {base[key] / row[key]:.2f}x the light march's frame rate" if base else ""
            print(f"{provider}: fastest within {args.target:.1%} by {what} time: {row[key] * 1e3:.1f} ms per frame at "
                  f"{row['rel_rmse']:.2%} ({ {k: row[k] for k in SHOWN if k in row} }), "
                  f"map built in {row['map_seconds']:.1f} s{speed}")
    if args.json:
        Path(args.json).write_text(json.dumps({"scene": args.scene, "size": args.size, "rows": rows,
                                               "best": best}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
