"""Does auto stay right above the probe's size? A check (issue 18, session 8), not a feature.

auto measures its candidates on a probe image at most 32 px wide (core/analysis/gap_probe.py,
truth_probe.py); the held-out sets render at 16-24 px, where the probe image is the render itself.
Here variants of the seventh held-out set are rendered at ``--width`` (default 64: the probe then
sees a quarter of the pixels), auto chooses at 5% and 20%, and its choice is measured against a
full solution at that size beyond its noise: right when within the budget, or when auto said the
budget is not met. No brute force (too slow at this size): time is not judged.

    nice -n 5 .venv/bin/python tools/auto_size_check.py [--width 64] [--variants NAME ...]

Measured (session 8, load 1-2): at 64 px, fog_07_g06, smoke_13_g03_bright, shafts_g03_dark,
vdb_dense_g03: right 8 of 8 (5 min); at 128 px, the first three: 6 of 6 (7 min), vpl 256 on the
smoke 11.5% at the probe's 32 px, 14.2% at 64, 18.6% at 128 (README, auto).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cli import load_package

load_package()

from participating_media.commands.auto_validate import _vdb_medium, default_vdb
from participating_media.core.analysis import auto_model, validation
from participating_media.core.evaluation import metrics
from participating_media.core.methods import auto
from participating_media.operators import compare, pipeline

DEFAULT = ("fog_07_g06", "smoke_13_g03_bright", "smoke_detail_thin_g04", "shafts_g03_dark", "cloud_thin_dark",
           "vdb_dense_g03")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--variants", nargs="+", default=list(DEFAULT))
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--noise", type=float, default=0.02)
    a = ap.parse_args()
    pipeline.load_blender_methods()
    by_name = {v.name: v for v in validation.ALL_VARIANTS}
    vdb = None
    rows = []
    for name in a.variants:
        v = replace(by_name[name], width=a.width)
        if v.base == "vdb" and vdb is None:
            vdb = _vdb_medium(default_vdb())
        scene = validation.build_variant(v, vdb if v.base == "vdb" else None)
        t = time.perf_counter()
        ref, info, floor, _ = compare.reference_image(scene, "reference", "standard",
                                                      extra={"spp": a.spp, "target_noise": a.noise})
        ref_s = time.perf_counter() - t
        mask = metrics.medium_mask(ref)
        for budget in (0.05, 0.2):
            c = auto.choose(scene, {"budget": budget}, render=pipeline.probe_renderer("auto"))
            r = pipeline.render(scene, c.method, "auto", c.params)
            err = validation.beyond_noise(metrics.rel_rmse(r.image, ref, mask), floor)
            key = auto_model.setting_key(c.method, c.params)
            probe = (c.probe or {}).get("measured", {}).get(key)
            row = {"variant": name, "size": [scene.camera.width, scene.camera.height], "budget": budget,
                   "chosen": key, "predicted": c.predicted_error, "met": c.met, "measured": err,
                   "probe_measured": probe["error"] if probe else None, "noise_floor": floor,
                   "reference_seconds": ref_s, "reference_spp": info.get("spp"), "right": err <= budget or not c.met, "device": r.device}
            rows.append(row)
            print(json.dumps(row), flush=True)
    right = sum(r["right"] for r in rows)
    print(f"right {right} of {len(rows)} at {a.width} px wide (within the budget, or said not met)")


if __name__ == "__main__":
    main()
