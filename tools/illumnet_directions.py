"""Ray effects of illumnet at few directions: ``cloud`` rendered with D = 6, 16, 64 and 256
network directions (the same particles), side by side with the same exposure, and the
multiply scattered part alone (the single-scattered part is exact in the view direction,
so the streaks of a small D are in the multiple scattering).

    .venv/bin/python tools/illumnet_directions.py [--size 96] [--particles 4000] [--out docs/illumnet/directions.png]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from cli import load_package

load_package()

import numpy as np
from participating_media.core import methods
from participating_media.core.methods import illumnet
from participating_media.core.model import builtin_scenes
from participating_media.core.numerics import billboards as splatting


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--particles", type=int, default=4000)
    ap.add_argument("--directions", type=int, nargs="+", default=[6, 16, 64, 256])
    ap.add_argument("--out", default=str(ROOT / "docs" / "illumnet" / "directions.png"))
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scene = builtin_scenes.build("cloud", args.size, args.size)
    spec = methods.get("illumnet")
    rows = []
    for d in args.directions:
        p = spec.params({"particles": args.particles, "directions": d, "warm_start": False, "tolerance": 1e-4})
        state, info = spec.prepare(scene, p)
        full = spec.render(scene, p, None, state)[0]
        ms_state = {**state, "terms": []}  # the multiply scattered part alone
        bb = illumnet.billboards_for_view(scene, ms_state)
        ms = splatting.splat(scene.camera, bb, illumnet.GAUSSIAN, None, **illumnet.DRAW)
        rows.append((d, info, full, ms))
        print(f"D={d}: {info['iterations']} iterations, g kept {info['g_effective']:.2f}, "
              f"mean {full[..., :3].mean():.4f}", flush=True)
    s_full = max(float(np.percentile(r[2][..., :3], 99.5)) for r in rows)
    s_ms = max(float(np.percentile(r[3][..., :3], 99.5)) for r in rows)
    fig, ax = plt.subplots(2, len(rows), figsize=(2.6 * len(rows), 5.6))
    for k, (d, info, full, ms) in enumerate(rows):
        for j, (img, s, what) in enumerate(((full, s_full, "all orders"), (ms, s_ms, "multiple only"))):
            a = ax[j, k] if len(rows) > 1 else ax[j]
            a.imshow(np.clip(img[..., :3] / s, 0, 1) ** (1 / 2.2))
            a.set_axis_off()
            a.set_title(f"D={d}, {what}\ng kept {info['g_effective']:.2f}", fontsize=8)
    fig.suptitle(f"illumnet on cloud, {rows[0][1]['particles']} particles (load {os.getloadavg()[0]:.0f})", fontsize=9)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100, bbox_inches="tight")
    print(args.out)


if __name__ == "__main__":
    main()
