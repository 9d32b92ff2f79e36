"""Print the GPU propagation time of light propagation volumes (issue 16's speed figure):
``cascades`` volumes of ``cells``^3 for ``iterations`` steps in one batch (gpu_shaders/lpv.py
propagate_many: one dispatch per iteration for every cascade and colour channel), the compute
dispatches alone (from the first dispatch to the end of the first readback, which waits for
them) and the whole call (uploads and readbacks included), best of ``repeats``, with the
process's CPU time over the dispatches (llvmpipe's threads included: what the load of other
processes does not inflate) and the load average.

    .venv/bin/python tools/lpv_propagation_bench.py [--cells 32] [--iterations 8] [--cascades 3]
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
from participating_media.gpu_shaders import runtime


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=32)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--cascades", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    status = runtime.ensure_context()
    from participating_media.gpu_shaders import lpv as gpu_lpv  # needs the context's gpu module

    rng = np.random.default_rng(0)
    n = a.cells
    g = rng.random((n, n, n, 4, 3)) * 0.01
    gv = rng.random((n + 1, n + 1, n + 1, 4)) * 0.1
    items = [(g, gv, None)] * a.cascades
    whole, dispatch, cpu = [], [], []
    for _ in range(a.repeats):
        timings = {}
        t, c = time.perf_counter(), time.process_time()
        gpu_lpv.propagate_many(items, a.iterations, timings=timings)
        whole.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        dispatch.append(timings["dispatch_seconds"])
    load = os.getloadavg()[0]
    print(f"{status.renderer}: {a.cascades} x {n}^3, {a.iterations} iterations: dispatches {1000 * min(dispatch):.0f} ms "
          f"(uploads + readback: {1000 * min(whole):.0f} ms; CPU {1000 * min(cpu):.0f} ms over the whole call) "
          f"at load {load:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
