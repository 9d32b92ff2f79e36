"""Could auto measure the gap at run time with a short path trace? A study (issue 18, session 8).

The gap is what single scattering misses against all orders (the held-out runs' ``ms_gap``:
single_reference against the 2048-spp full solution, beyond its noise). The path tracer's
hybrid mode (core/references/path_reference.py) already splits the image into the converged
single-scattering quadrature S and the traced rest M, so a short trace estimates the gap
directly: g = beyond_noise(rel_rmse(S, S + M), noise), the noise (the trace's own estimate of
its relative RMSE) removed in quadrature as the validation removes the reference's. Per variant
of the saved runs, at the variant's size, at a few spp and another seed than the runs', scored
as mean |log(g / ms_gap)| against the model's predicted gap (auto_model.predicted_gap).

    nice -n 5 .venv/bin/python tools/gap_pt_study.py [--spp 16 32 128] [RUN.json ...]

Measured (116 variants of s4-s8, session 8, `--spp 16 32 128`, load 2-4, 6 min): mean |log(estimate /
measured gap)| model 0.266 (median 0.171, worst 1.19), 16 spp 0.080 (0.050; 0.14 s median per
variant, 1.18 s most), 32 spp 0.050 (0.030, worst 0.39 on the thin clouds, whose trace noise is
near their gap; 0.21 s, 2.24 s most), 128 spp 0.022 (0.014, worst 0.14; 0.71 s, 8.83 s most on
the room). Built into auto as core/analysis/gap_probe.py (32-spp traces until the noise is
under half the gap). On the seventh set's 22 variants, which the gap probe's design never saw:
model 0.294, 32 spp 0.050 (0.25 s median, 1.64 s most).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cli import load_package

load_package()

import numpy as np
from gap_probe_study import gapped_variants
from participating_media.core.analysis import auto_model, validation
from participating_media.core.analysis.scene_features import analyse
from participating_media.core.evaluation import metrics
from participating_media.core.references import path_reference

SEED = 977


def traced_gap(scene, spp: int, single) -> tuple[float, float, float]:
    """(gap beyond the trace's noise, the raw gap, the trace's noise) at ``spp``."""
    params = dict(path_reference.METHOD.defaults, spp=spp, target_noise=0.0, min_spp=2, seed=SEED,
                  spp_per_pass=min(spp, 16))
    img, info = path_reference.render(scene, params)
    mask = metrics.medium_mask(img)
    raw = metrics.rel_rmse(single, img, mask)
    return validation.beyond_noise(raw, info["noise"]), raw, info["noise"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spp", type=int, nargs="+", default=[32, 128])
    ap.add_argument("runs", nargs="*")
    a = ap.parse_args()
    paths = a.runs or sorted(str(p) for p in Path("docs/auto").glob("validation_run*.json"))
    model = auto_model.load()
    rows = []
    for path, v, gap, scene in gapped_variants(paths):
        t = time.perf_counter()
        single, _ = path_reference.single_part(scene, 0.005)  # the hybrid trace reuses it
        row = {"run": Path(path).name, "name": v.name, "measured": gap, "single_s": time.perf_counter() - t,
               "model": auto_model.predicted_gap(model, analyse(scene))}
        for spp in a.spp:
            t = time.perf_counter()
            g, raw, noise = traced_gap(scene, spp, single)
            row[f"pt{spp}"], row[f"pt{spp}_raw"], row[f"pt{spp}_noise"] = g, raw, noise
            row[f"pt{spp}_s"] = time.perf_counter() - t
        rows.append(row)
        print(json.dumps(row), flush=True)
    for tag in ("model", *(f"pt{s}" for s in a.spp)):
        logs = [abs(math.log(max(r[tag], 1e-4) / r["measured"])) for r in rows]
        secs = [r.get(f"{tag}_s", 0.0) for r in rows]
        print(f"{tag}: mean |log(estimate / measured gap)| {np.mean(logs):.3f}, median {np.median(logs):.3f} "
              f"over {len(logs)} variants; {np.median(secs):.2f} s median, {np.max(secs):.2f} s most")


if __name__ == "__main__":
    main()
