"""Print how progressive ``vpl`` converges (issue 14 part 4): after batch k of ``--vpls``
VPLs each (core/methods/vpl.py ``progressive``, numpy), the seconds so far and the relative
RMSE against the path tracer ``reference`` (cached, two seeds; its noise floor removed in
quadrature as in the README's table), beside a one-shot ``vpl`` render with k x vpls VPLs
(the same VPL budget in one set), and the batch-to-batch change rel. RMSE(image_k, image_2k).

    nice -n 5 .venv/bin/python tools/vpl_progressive_bench.py [--scene smoke] [--size 24] [--batches 16]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cli import load_package

load_package()

import numpy as np
from participating_media.core.evaluation import metrics as M
from participating_media.core.methods import get, vpl
from participating_media.core.model import builtin_scenes
from participating_media.operators.compare import reference_image


def beyond(err: float, floor: float) -> float:
    return float(np.sqrt(max(err * err - floor * floor, 0.0)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="smoke")
    ap.add_argument("--size", type=int, default=24)
    ap.add_argument("--batches", type=int, default=16)
    ap.add_argument("--vpls", type=int, default=256)
    args = ap.parse_args()
    scene = builtin_scenes.build(args.scene, args.size, args.size)
    # the README table's smoke setting: clamp 0.3 compensated, 32 gather samples, no interleaving
    params = {"vpls": args.vpls, "clamp": 0.3, "gather_steps": 32, "interleave": 1, "steps": 128, "light_steps": 32}
    t0 = time.perf_counter()
    ref, _info, floor, cached = reference_image(scene, "reference")
    print(f"{args.scene} {args.size}x{args.size}: reference {'cached' if cached else 'computed'} "
          f"({time.perf_counter() - t0:.1f} s), noise floor {100 * floor:.2f}%; load {os.getloadavg()[0]:.1f}")
    mask = M.medium_mask(ref)
    images = {}
    start = time.perf_counter()
    print(" k  VPLs   seconds  progressive err | one-shot k*vpls err  seconds")
    for k, img, info in vpl.progressive(scene, params, args.batches):
        t = time.perf_counter() - start
        images[k] = img
        line = f"{k:2d} {info['vpl_count']:6d} {t:8.2f}  {100 * beyond(M.rel_rmse(img, ref, mask), floor):6.2f}%"
        if k in (1, 2, 4, 8, 16, 32):
            t1 = time.perf_counter()
            one, _ = vpl.render(scene, get("vpl").params(dict(params, vpls=k * args.vpls)))
            t_one = time.perf_counter() - t1
            line += f"        | {100 * beyond(M.rel_rmse(one, ref, mask), floor):6.2f}%  {t_one:8.2f}"
            start += t_one  # the one-shot render is not progressive time
        print(line, flush=True)
    steps = [k for k in (1, 2, 4, 8, 16) if 2 * k in images]
    print("rel. RMSE(image_k, image_2k): " + ", ".join(
        f"k={k}: {100 * M.rel_rmse(images[k], images[2 * k], mask):.2f}%" for k in steps))
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
