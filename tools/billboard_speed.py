"""Speed of the GPU billboard pass (gpu_shaders/billboard_pass.py): N camera-facing sprites
of about S x S pixels each on a W x W image, drawn back to front with premultiplied
blending and the soft-particle fade, read back. Prints one line per point: the scaling in
count at S = 32 and in sprite size at N = 10,000.

    .venv/bin/python tools/billboard_speed.py [--size 512] [--repeats 3]

Each figure is the median of ``repeats`` frames after one warm-up frame (shader compiled),
including the sort, the instance upload and the readback; beside the wall-clock seconds,
the CPU seconds of the whole process (llvmpipe's threads are in it), which a loaded machine
does not inflate.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def frame_billboards(cam, n: int, pixels: float, seed: int = 0):
    from participating_media.core.methods.wang import SHEET
    from participating_media.core.numerics import billboards as B

    rng = np.random.default_rng(seed)
    z = rng.uniform(8.0, 12.0, n)
    tx, ty = cam.tan_half_fov
    x = rng.uniform(-0.9, 0.9, n) * z * tx
    y = rng.uniform(-0.9, 0.9, n) * z * ty
    pos = np.c_[x, z, y]  # the camera looks along +y from the origin
    # half-size for `pixels` pixels on screen at depth z: 2 r (W / 2) / (z tan) = pixels
    r = pixels * z * tx / cam.width
    bb = B.Billboards.facing(cam, pos, r, rng.uniform(0.2, 1.0, (n, 3)), rng.uniform(0.2, 0.8, n),
                             rng.integers(0, SHEET.count, n))
    return bb, SHEET


def measure(n: int, pixels: float, size: int, repeats: int) -> float:
    from participating_media.core.model.camera import Camera
    from participating_media.gpu_shaders import billboard_pass

    cam = Camera.look_at((0, 0, 0), (0, 1, 0), np.radians(60), size, size)
    bb, sheet = frame_billboards(cam, n, pixels)
    billboard_pass.render(cam, bb, sheet, soft="linear", scale=4.0)  # warm-up: compile, first upload
    times, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        img = billboard_pass.render(cam, bb, sheet, soft="linear", scale=4.0)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    assert np.isfinite(img).all()
    return statistics.median(times), statistics.median(cpu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from cli import load_package

    load_package()
    import bpy  # noqa: F401  (makes the gpu module importable)
    from participating_media.gpu_shaders import runtime

    status = runtime.ensure_context()
    if not status.available:
        print(f"no GPU: {status.reason}")
        return 1
    print(f"GPU: {status.renderer if hasattr(status, 'renderer') else status}; image {args.size}x{args.size}")
    print(f"billboards  sprite_px  seconds  cpu_seconds  (median of {args.repeats} frames; cpu: every thread of "
          "this process, llvmpipe's included: the work, whatever the machine's load)")
    for n, px in [(1_000, 32), (10_000, 32), (100_000, 32), (10_000, 8), (10_000, 16), (10_000, 64)]:
        wall, cpu = measure(n, px, args.size, args.repeats)
        print(f"{n:10d}  {px:9d}  {wall:7.3f}  {cpu:11.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
