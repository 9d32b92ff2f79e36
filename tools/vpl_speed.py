"""Print vpl's speed against Cycles at equal error (issue 14): Cycles with ``--spp`` samples per
pixel (multiple scattering) rendered with two seeds, vpl with each configuration, interleaved in
one run on one scene (``smoke`` at 128x128 by default, the GPU for vpl, the CPU for Cycles).

The truth is the mean of the two Cycles images (errors over the pixels its alpha marks as medium, as core/evaluation/metrics.py measures); its noise (their relative RMSE / 2) is removed in
quadrature from every error against it; Cycles' own error is their relative RMSE / sqrt 2 (one
image's). vpl's time is the frame (the pipeline's ``seconds``: the direct term, the gather, the
upsampling and the blur), its one-time cost (shader compiles, VPL generation) printed beside it;
Cycles' time is the pipeline's ``seconds`` (scene build and render). The ratio is Cycles' mean
time over vpl's mean time, for each vpl configuration whose error is at most Cycles'.

    nice -n 5 .venv/bin/python tools/vpl_speed.py [--size 128] [--spp 256] [--scene smoke] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cli import load_package

load_package()

import numpy as np
from participating_media.core.evaluation.metrics import rel_rmse

BASE = {"transmittance_steps": 2, "steps": 64, "light_steps": 16}
CONFIGS = {
    "1024 VPLs, k 4, 16 gather, full res": {"vpls": 1024, "interleave": 4, "gather_steps": 16},
    "1024 VPLs, k 4, 16 gather, 1/2 res": {"vpls": 1024, "interleave": 4, "gather_steps": 16, "indirect_scale": 2},
    "1024 VPLs, k 2, 8 gather, 1/2 res": {"vpls": 1024, "interleave": 2, "gather_steps": 8, "indirect_scale": 2},
    "1024 VPLs, k 2, 8 gather, 1/4 res": {"vpls": 1024, "interleave": 2, "gather_steps": 8, "indirect_scale": 4},
    "2048 VPLs, k 2, 8 gather, 1/4 res": {"vpls": 2048, "interleave": 2, "gather_steps": 8, "indirect_scale": 4},
}


def load() -> str:
    return "load average " + ", ".join(f"{v:.1f}" for v in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="smoke")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=2, help="vpl frames per configuration after each Cycles render")
    ap.add_argument("--configs", help="JSON object name -> vpl parameters (replaces the built-in set)")
    ap.add_argument("--json", help="write the figures to this file")
    a = ap.parse_args()
    from participating_media.core.model import builtin_scenes
    from participating_media.gpu_shaders import runtime
    from participating_media.operators import pipeline

    status = runtime.ensure_context()
    if not status.available:
        raise SystemExit(f"no GPU context: {status.reason}")
    configs = json.loads(a.configs) if a.configs else CONFIGS
    sc = builtin_scenes.build(a.scene, a.size, a.size)
    print(f"{a.scene} {a.size}x{a.size}, Cycles {a.spp} spp (multiple scattering), vpl on {status.renderer}; {load()}")
    one_time, vpl_t, vpl_img, parts = {}, {n: [] for n in configs}, {}, {n: [] for n in configs}
    for name, extra in configs.items():  # compiles and VPL generation, outside the timed frames
        r = pipeline.render(sc, "vpl", "gpu", {**BASE, **extra})
        assert r.device == "gpu", r.warnings
        one_time[name] = r.one_time
    cyc_t, cyc = [], []
    for seed in (0, 1):
        r = pipeline.render(sc, "cycles", "auto", {"spp": a.spp, "seed": seed})
        cyc_t.append(r.seconds)
        cyc.append(r.image.astype(float))
        print(f"  cycles seed {seed}: {r.seconds:.2f} s ({load()})")
        for name, extra in configs.items():
            for _ in range(a.rounds):
                r = pipeline.render(sc, "vpl", "gpu", {**BASE, **extra})
                vpl_t[name].append(r.seconds)
                parts[name].append((r.info["direct_seconds"], r.info["gather_seconds"]))
                vpl_img[name] = r.image.astype(float)
    truth = 0.5 * (cyc[0] + cyc[1])
    pair = rel_rmse(cyc[0], cyc[1])
    noise = pair / 2.0
    cyc_err = pair / np.sqrt(2.0)
    ct = float(np.mean(cyc_t))
    print(f"Cycles: {ct:.2f} s a frame (mean of {', '.join(f'{t:.2f}' for t in cyc_t)}), error {100 * cyc_err:.2f}% "
          f"(the truth's noise {100 * noise:.2f}%)")
    rows = []
    for name in configs:
        e = float(np.sqrt(max(rel_rmse(vpl_img[name], truth) ** 2 - noise ** 2, 0.0)))
        t = float(np.mean(vpl_t[name]))
        d, g = np.mean(parts[name], axis=0)
        gen = one_time[name].get("core_generation_seconds", 0.0)
        ratio = ct / t
        met = e <= cyc_err
        print(f"  vpl {name}: {t:.2f} s a frame (direct {d:.2f} s, gather {g:.2f} s, the rest {t - d - g:.2f} s; "
              f"one-time: generation {gen:.2f} s, prepare {one_time[name].get('prepare_seconds', 0.0):.2f} s), "
              f"error {100 * e:.2f}%: {'at or below' if met else 'ABOVE'} Cycles' -> {ratio:.1f}x less time"
              + ("" if met else " (not at equal error)"))
        rows.append({"config": name, "params": {**BASE, **configs[name]}, "seconds": t, "direct_seconds": float(d),
                     "gather_seconds": float(g), "generation_seconds": gen, "error": e, "ratio": ratio,
                     "equal_error": bool(met)})
    print(f"({load()} at the end)")
    if a.json:
        Path(a.json).write_text(json.dumps({"scene": a.scene, "size": a.size, "spp": a.spp, "cycles_seconds": cyc_t,
                                            "cycles_error": cyc_err, "truth_noise": noise, "vpl": rows,
                                            "load": os.getloadavg()}, indent=1))


if __name__ == "__main__":
    main()
