"""The path-traced ``reference`` of tools/illumnet_bench.py's light-change scene (``cloud``, the
sun moved to 125 deg azimuth) rendered in chunks, so a long reference can be stopped at any
time and still be used: each chunk is ``--chunk-spp`` samples with its own seed, saved as it
finishes. Two runs with different ``--group`` (started side by side, one per core) give the two
independent halves whose difference is the noise floor.

    nice -n 5 .venv/bin/python tools/illumnet_ref_chunks.py render --size 128 --group 0 --dir /tmp/h7/ref
    nice -n 5 .venv/bin/python tools/illumnet_ref_chunks.py render --size 128 --group 1 --dir /tmp/h7/ref
    .venv/bin/python tools/illumnet_ref_chunks.py store --size 128 --dir /tmp/h7/ref

``store`` averages the chunks each group finished (the same count from each), writes it into the
reference cache under the key tools/illumnet_bench.py's ``reference(scene, spp)`` looks up
(spp = samples per group), with the noise floor of the mean = rel RMSE(A, B) / 2.
"""

from __future__ import annotations

import argparse
import math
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
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import SunLight


def moved_scene(size):
    scene = builtin_scenes.build("cloud", size, size)
    return replace(scene, lights=(SunLight(builtin_scenes.sun_direction(40.0, 125.0), 4.0),))


def render(args):
    from participating_media.operators import pipeline

    scene = moved_scene(args.size)
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    for c in range(args.chunks):
        seed = benchmark.SEEDS[args.group] * 1000 + c
        path = out / f"g{args.group}_c{c:03d}_{args.chunk_spp}.npy"
        if path.exists():
            continue
        t = time.perf_counter()
        r = pipeline.render(scene, "reference", "cpu", {"spp": args.chunk_spp, "target_noise": 0.0, "seed": seed})
        np.save(path, r.image)
        print(f"[ref] group {args.group} chunk {c} ({args.chunk_spp} spp, seed {seed}): "
              f"{time.perf_counter() - t:.0f} s", flush=True)


def store(args):
    d = Path(args.dir)
    groups = [sorted(d.glob(f"g{g}_c*_{args.chunk_spp}.npy")) for g in (0, 1)]
    n = min(len(g) for g in groups)
    if n == 0:
        raise SystemExit(f"no finished chunk in both groups under {d}")
    a, b = (np.mean([np.load(p) for p in g[:n]], axis=0) for g in groups)
    img = 0.5 * (a + b)
    floor = M.rel_rmse(a, b, M.medium_mask(img)) / 2.0
    spp = n * args.chunk_spp
    scene = moved_scene(args.size)
    params = {"spp": spp, "target_noise": 0.0, "tool": "illumnet_bench"}
    key = benchmark.cache_key(scene, "reference", params)
    benchmark.store_reference(key, img, {"noise_floor": floor, "seconds": math.nan, "chunks": n,
                                         "chunk_spp": args.chunk_spp},
                              {"scene": scene.name, "method": "reference", "params": params})
    print(f"[ref] stored {spp} spp x 2 groups ({n} chunks each), noise floor of the mean {floor:.4f}, key {key}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=("render", "store"))
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--group", type=int, default=0, choices=(0, 1))
    ap.add_argument("--chunk-spp", type=int, default=64)
    ap.add_argument("--chunks", type=int, default=64)
    ap.add_argument("--dir", default="/tmp/illumnet_ref")
    args = ap.parse_args(argv)
    render(args) if args.mode == "render" else store(args)


if __name__ == "__main__":
    main()
