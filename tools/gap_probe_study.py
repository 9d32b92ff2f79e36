"""Could auto measure the gap at run time too? A study (issue 18, session 7), not a feature.

The gap is what single scattering misses against all orders (the held-out runs' ``ms_gap``:
single_reference against the full solution, beyond its noise). The probe (core/analysis/
own_probe.py) measures own errors; this asks whether a cheap multiple-scattering render would
estimate the gap better than the model predicts it: per variant of the saved runs, at the
variant's size on the GPU, g = rel_rmse(I_single, I_ms) over I_ms's medium mask, I_single
raymarch 512/64 and I_ms vpl (256 or 4096 VPLs) or lpv 16; scored as the mean |log(g /
ms_gap)| against the model's predicted gap (auto_model.predicted_gap).

    nice -n 5 .venv/bin/python tools/gap_probe_study.py [RUN.json ...]   (default: docs/auto/validation_run*.json)

Measured (116 variants of s4-s8, 4 min 23 s at load 2-3): model 0.266 (on s7 + s8 alone:
0.307), vpl 256 0.525 (0.676), vpl 4096 0.495 (0.647), lpv 2.02; the geometric mean of the
model's and vpl's 0.34. Worse than the model: not built into auto.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cli import load_package

load_package()

import numpy as np
from participating_media.commands.auto_validate import _vdb_medium, default_vdb, read_run
from participating_media.core.analysis import auto_model, validation
from participating_media.core.analysis.scene_features import analyse
from participating_media.core.evaluation import metrics
from participating_media.operators import pipeline

SINGLE = ("raymarch", {"steps": 512, "light_steps": 64})
ESTIMATORS = {"vpl": ("vpl", {"gather_steps": 16, "light_steps": 16, "steps": 64, "vpls": 256}),
              "vpl4k": ("vpl", {"gather_steps": 32, "light_steps": 16, "steps": 64, "vpls": 4096}),
              "lpv": ("lpv", {"cells": 16, "iterations": 8, "steps": 16})}


def gapped_variants(paths):
    """(run path, variant, measured gap, scene) for every variant of the saved runs ``paths``
    with a measured gap in (0, 1)."""
    by_name = {v.name: v for v in validation.ALL_VARIANTS}
    vdb = None
    for path in paths:
        for entry in read_run(path).get("variants", []):
            v, gap = by_name[entry["name"]], entry.get("ms_gap")
            if not gap or not 0 < gap < 1:
                continue
            if v.base == "vdb" and vdb is None:
                vdb = _vdb_medium(default_vdb())
            yield path, v, gap, validation.build_variant(v, vdb if v.base == "vdb" else None)


def main(paths) -> None:
    pipeline.load_blender_methods()
    model = auto_model.load()
    rows = []
    for path, v, gap, scene in gapped_variants(paths):
        single = pipeline.render(scene, SINGLE[0], "gpu", SINGLE[1]).image
        row = {"run": Path(path).name, "name": v.name, "measured": gap,
               "model": auto_model.predicted_gap(model, analyse(scene))}
        for tag, (method, params) in ESTIMATORS.items():
            ms = pipeline.render(scene, method, "gpu", params).image
            row[tag] = metrics.rel_rmse(single, ms, metrics.medium_mask(ms))
        rows.append(row)
        print(json.dumps(row), flush=True)
    for tag in ("model", *ESTIMATORS):
        logs = [abs(math.log(max(r[tag], 1e-4) / r["measured"])) for r in rows]
        print(f"{tag}: mean |log(estimate / measured gap)| {np.mean(logs):.3f} over {len(logs)} variants")


if __name__ == "__main__":
    main(sys.argv[1:] or sorted(str(p) for p in Path("docs/auto").glob("validation_run*.json")))
