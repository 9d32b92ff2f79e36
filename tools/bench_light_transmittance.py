#!/usr/bin/env python3
"""Frame time at equal error of raymarch's light-transmittance providers (issue 9's speed
target): on a scene (default ``cloud`` at 256x256) raymarch with its own light march
(``light_transmittance=march``, a sweep of camera and light steps) against the deep
shadow map and TFM providers (a sweep of camera steps and light-volume sizes), each image
measured against ``single_reference`` (operators/compare.py, cached) on the medium's
pixels. Frame time: median of ``--repeats`` frames after one warm-up (the map build is in
the warm-up and reported apart as map_seconds, core/evaluation/timing.py).

Prints one line per configuration and, per provider, the fastest frame within
``--target`` (default 2%) and its speed-up over the fastest light march within it.

    .venv/bin/python tools/bench_light_transmittance.py [--scene cloud --size 256 --device gpu]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: light_steps 32-64 are the issue's comparison; 8 and 16 show where the light march itself stands
MARCH = [{"steps": n, "light_steps": m} for n, m in
         ((32, 32), (64, 32), (64, 64), (96, 32), (128, 32), (128, 64), (32, 8), (64, 8), (64, 16), (128, 16))]
VOLUME = [{"steps": n, "light_map_size": s, "light_slices": k, "light_map_samples": m} for n, s, k, m in
          ((32, 128, 96, 128), (64, 128, 96, 128), (96, 128, 96, 128), (128, 128, 96, 128), (64, 128, 96, 256),
           (64, 256, 128, 256), (96, 256, 128, 256), (128, 256, 128, 256))]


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
    from participating_media.core.evaluation.timing import time_frames
    from participating_media.core.model import builtin_scenes
    from participating_media.operators import compare, pipeline

    scene = builtin_scenes.build(args.scene, args.size, args.size)
    ref = compare.reference_image(scene, "single_reference")[0]
    mask = metrics.medium_mask(ref)
    rows = []
    for provider in args.providers.split(","):
        for point in MARCH if provider == "march" else VOLUME:
            params = {**point, "light_transmittance": provider}
            pipeline.STATES.clear()  # the warm-up builds the map: map_seconds apart from the frame
            result, timing = time_frames(lambda p=params: pipeline.render(scene, "raymarch", args.device, p),
                                         warmup=1, repeats=args.repeats)
            row = {"provider": provider, **point, "device": result.device, "seconds": round(timing["seconds"], 4),
                   "map_seconds": timing.get("map_seconds", 0.0),
                   "rel_rmse": round(metrics.rel_rmse(result.image, ref, mask), 5)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    best = {}
    for provider in args.providers.split(","):
        ok = [r for r in rows if r["provider"] == provider and r["rel_rmse"] <= args.target]
        best[provider] = min(ok, key=lambda r: r["seconds"]) if ok else None
    base = best.get("march")
    for provider, row in best.items():
        if row is None:
            print(f"{provider}: no configuration within {args.target:.1%}")
            continue
        speed = f", {base['seconds'] / row['seconds']:.2f}x the light march's frame rate" if base else ""
        print(f"{provider}: fastest within {args.target:.1%}: {row['seconds'] * 1e3:.1f} ms per frame at "
              f"{row['rel_rmse']:.2%} ({ {k: v for k, v in row.items() if k in ('steps', 'light_steps', 'light_map_size', 'light_slices', 'light_map_samples')} }), "
              f"map built in {row['map_seconds']:.2f} s{speed}")
    if args.json:
        Path(args.json).write_text(json.dumps({"scene": args.scene, "size": args.size, "rows": rows,
                                               "best": best}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
