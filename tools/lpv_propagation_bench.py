"""Print the GPU propagation time of light propagation volumes (issue 16's speed figure):
``cascades`` volumes of ``cells``^3 for ``iterations`` steps, the compute dispatches alone
(from the first dispatch to the end of the first readback, which waits for them) and the whole call (uploads and
readbacks included), best of ``repeats``.

    .venv/bin/python tools/lpv_propagation_bench.py [--cells 32] [--iterations 8] [--cascades 3]
"""

from __future__ import annotations

import argparse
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
    whole, dispatch = [], []
    for _ in range(a.repeats):
        t = time.perf_counter()
        for _ in range(a.cascades):
            gpu_lpv.propagate(g, a.iterations, gv)
        whole.append(time.perf_counter() - t)
        spent = 0.0
        for _ in range(a.cascades):
            timings = {}
            gpu_lpv.propagate(g, a.iterations, gv, timings=timings)
            spent += timings["dispatch_seconds"]
        dispatch.append(spent)
    print(f"{status.renderer}: {a.cascades} x {n}^3, {a.iterations} iterations: dispatches {1000 * min(dispatch):.0f} ms "
          f"(uploads + one readback per cascade: {1000 * min(whole):.0f} ms)")


if __name__ == "__main__":
    main()
