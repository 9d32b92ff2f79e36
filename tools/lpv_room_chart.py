"""`room`'s error against time chart (issue 16): `lpv` settings, `shadowmap` and Cycles at
several sample counts, every image against Cycles' many-bounce high-spp image (16 diffuse
bounces, ``--spp`` x 2 seeds, cached by tools/lpv_room_study.py in out/lpv_room) with that
reference's own noise removed in quadrature:

    excess = sqrt(max(e^2 - noise^2, 0)),  e = sqrt(mean((img - ref)^2)) / mean(ref),

noise the two-seed mean's relative RMSE (half the seeds' difference, / sqrt 2). The same
for the fog's scattering alone (the image minus that of an absorbing-only fog of the same
extinction, both rendered the same way), the second panel.

Timing, every point in one run, interleaved (method settings, then a Cycles count, and
so on): `lpv` and `shadowmap` through pipeline.render on the GPU (device asserted), "cold"
with the prepared state cleared first (shadow maps and RSM built again, as Cycles builds
its scene again) and "warm" (the state reused: a camera moving in a still scene); Cycles
its render call (seed 7, 16 diffuse bounces). Writes docs/lpv/room_chart.png, .json (rows
in core/evaluation/benchmark.py's Record format, reference "cycles_16_bounces", the
excess error as rel_rmse_scored and the reference's noise as noise_floor) and .md.

    .venv/bin/python tools/lpv_room_chart.py [--width 48] [--spp 512] [--cycles-spp 1,2,...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli import load_package

load_package()

import numpy as np
from lpv_room_study import cycles, rel_rmse, variants
from participating_media.core.evaluation.benchmark import Record
from participating_media.core.model import builtin_scenes
from participating_media.operators import pipeline
from participating_media.operators.cycles_reference import render_cycles

#: (curve, method, params) in sweep order (cheapest first along a curve)
SETTINGS = (
    ("lpv, 16 cells, iterations 8/16/32/64", "lpv", [{"iterations": k} for k in (8, 16, 32, 64)]),
    ("lpv, 32 cells, iterations 16/32", "lpv", [{"cells": 32, "iterations": k} for k in (16, 32)]),
    ("lpv, 3 cascades (fitted / cell_size 0.2 m)", "lpv", [{"cascades": 3}, {"cell_size": 0.2, "cascades": 3}]),
    ("lpv, cell_size 0.01 m, 32 cells, 8 cascades", "lpv", [{"cell_size": 0.01, "cells": 32, "cascades": 8}]),
    ("shadowmap, steps 16/32/64", "shadowmap", [{"steps": s} for s in (16, 32, 64)]),
)
REFERENCE = "cycles_16_bounces"


def excess(e: float, noise: float) -> float:
    return float(np.sqrt(max(e * e - noise * noise, 0.0)))


def timed_gpu(scene, method, params):
    """(image, cold seconds, warm seconds) of pipeline.render on the GPU."""
    pipeline.STATES.clear()
    t = time.perf_counter()
    r = pipeline.render(scene, method, "gpu", params)
    cold = time.perf_counter() - t
    assert r.device == "gpu", r.warnings
    t = time.perf_counter()
    r = pipeline.render(scene, method, "gpu", params)
    warm = time.perf_counter() - t
    return r.image[..., :3], cold, warm, r.warnings


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=48)
    ap.add_argument("--spp", type=int, default=512)
    ap.add_argument("--steps", type=int, default=32, help="lpv's march steps (shadowmap's come from its curve)")
    ap.add_argument("--cycles-spp", default="1,2,4,8,16,32,64,128")
    ap.add_argument("--cache", default="out/lpv_room")
    ap.add_argument("--out", default="docs/lpv/room_chart")
    ap.add_argument("--redraw", action="store_true", help="only redraw the .png and .md from the .json")
    a = ap.parse_args()
    if a.redraw:
        data = json.loads(Path(a.out).with_suffix(".json").read_text())
        draw(data["rows"], data["meta"], Path(a.out).with_suffix(".png"))
        Path(a.out).with_suffix(".md").write_text(table(data["rows"], data["meta"]))
        return
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    w, h = a.width, round(a.width * 3 / 4)
    scene = builtin_scenes.build("room", w, h)
    var = variants(scene)
    full, absorb = var["full"], var["absorb"]
    refs = {k: cycles(cache, k, var[k], 16, a.spp) for k in ("full", "absorb")}
    ref = {k: np.mean(v, axis=0) for k, v in refs.items()}
    noise = {k: float(np.sqrt(np.mean((v[0] - v[1]) ** 2) / 2) / ref[k].mean() / np.sqrt(2)) for k, v in refs.items()}
    fog_ref = ref["full"] - ref["absorb"]
    # the fog's reference noise: the two seeds' fog images' difference
    fog_noise = float(np.sqrt(np.mean(((refs["full"][0] - refs["absorb"][0]) - (refs["full"][1] - refs["absorb"][1])) ** 2)
                              / 2) / fog_ref.mean() / np.sqrt(2))
    loads = [os.getloadavg()[0]]
    print(f"room {w}x{h}; reference Cycles 16 bounces {a.spp} spp x 2 (noise {100 * noise['full']:.1f}%, fog "
          f"{100 * fog_noise:.1f}%); load {loads[0]:.1f}", flush=True)
    jobs = [(curve, method, p) for curve, method, ps in SETTINGS for p in ps]
    # warm-up, not recorded: the shaders compiled and Cycles' first-render set-up done once
    for method in ("lpv", "shadowmap"):
        pipeline.render(full, method, "gpu", {"steps": a.steps})
    render_cycles(full, spp=1, seed=7, check_black=False)
    spps = [int(s) for s in a.cycles_spp.split(",")]
    rows, records = [], []
    # interleave: one method setting, one Cycles count, ...
    order = []
    for i in range(max(len(jobs), len(spps))):
        if i < len(jobs):
            order.append(("method", jobs[i]))
        if i < len(spps):
            order.append(("cycles", spps[i]))
    for kind, job in order:
        if kind == "method":
            curve, method, p = job
            params = {"steps": a.steps, **p} if method == "lpv" else dict(p)
            img, cold, warm, warnings = timed_gpu(full, method, params)
            img_abs = timed_gpu(absorb, method, params)[0]
            label, seconds = curve, {"cold": cold, "warm": warm}
        else:
            spp = job
            t = time.perf_counter()
            img, _ = render_cycles(full, spp=spp, seed=7, check_black=False)
            cold = time.perf_counter() - t
            img_abs, _ = render_cycles(absorb, spp=spp, seed=7, check_black=False)
            img, img_abs = img[..., :3], img_abs[..., :3]
            method, params, label, seconds, warnings = "cycles", {"spp": spp, "diffuse_bounces": 16}, \
                "Cycles, 16 bounces, 1-128 spp", {"cold": cold}, []
        e = rel_rmse(img, ref["full"])
        fog = img - img_abs
        ef = rel_rmse(fog, fog_ref)
        loads.append(os.getloadavg()[0])
        row = {"curve": label, "method": method, "params": params, "seconds": seconds,
               "excess_rel_rmse": excess(e, noise["full"]), "rel_rmse": e,
               "fog_excess_rel_rmse": excess(ef, fog_noise), "fog_mean_over_cycles": float(fog.mean() / fog_ref.mean()),
               "mean_over_cycles": float(img.mean() / ref["full"].mean()), "load": loads[-1]}
        rows.append(row)
        records.append(Record("room", method, "gpu" if method != "cycles" else "cycles", params,
                              seconds.get("warm", seconds["cold"]), e, None, None, REFERENCE,
                              noise_floor=noise["full"], rel_rmse_scored=row["excess_rel_rmse"],
                              first_seconds=seconds["cold"], width=w, height=h, peer=method == "cycles",
                              warnings=list(warnings),
                              extra={"fog_excess_rel_rmse": row["fog_excess_rel_rmse"], "load": loads[-1]}).to_json())
        print(f"{label:46s} {json.dumps(params):52s} cold {seconds['cold']:6.2f} s"
              + (f" warm {seconds['warm']:5.2f} s" if "warm" in seconds else " " * 14)
              + f" | excess {100 * row['excess_rel_rmse']:5.1f}% | fog excess {100 * row['fog_excess_rel_rmse']:5.1f}% "
              f"(mean {row['fog_mean_over_cycles']:.2f} of Cycles') | load {loads[-1]:.1f}", flush=True)
    meta = {"scene": "room", "width": w, "height": h, "reference": f"Cycles 16 diffuse bounces, {a.spp} spp x 2 seeds",
            "reference_noise": noise["full"], "fog_reference_noise": fog_noise,
            "load": [min(loads), max(loads)], "error": "relative RMSE / mean(reference), the reference's noise "
            "removed in quadrature"}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows, "records": records}, indent=1))
    draw(rows, meta, out.with_suffix(".png"))
    out.with_suffix(".md").write_text(table(rows, meta))
    print(f"wrote {out}.png/.json/.md")


def draw(rows, meta, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    curves: dict = {}
    for r in rows:
        curves.setdefault(r["curve"], []).append(r)
    for ax, key, title in ((axes[0], "excess_rel_rmse", "whole image"),
                           (axes[1], "fog_excess_rel_rmse", "the fog's scattering (image minus absorbing-only fog)")):
        for k, (curve, rs) in enumerate(curves.items()):
            color = f"C{k}"
            style = "--" if rs[0]["method"] == "cycles" else "-"
            ax.plot([r["seconds"]["cold"] for r in rs], [100 * r[key] for r in rs], style, marker="o", ms=4,
                    color=color, label=curve + (" (cold)" if rs[0]["method"] != "cycles" else ""))
            if "warm" in rs[0]["seconds"]:
                ax.plot([r["seconds"]["warm"] for r in rs], [100 * r[key] for r in rs], ":", marker="o", ms=4,
                        mfc="none", color=color, label=curve + " (warm)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("seconds per frame (wall)")
        ax.set_ylabel("excess relative RMSE vs Cycles 16 bounces (%)")
        ax.set_title(f"room {meta['width']}x{meta['height']}: {title}", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.suptitle(f"lpv against shadowmap and Cycles ({meta['reference']}, its noise removed in quadrature; "
                 f"load {meta['load'][0]:.0f}-{meta['load'][1]:.0f})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(rows, meta) -> str:
    lines = [f"# `room` error against time ({meta['width']}x{meta['height']})", "",
             (f"Reference: {meta['reference']} (its own noise {100 * meta['reference_noise']:.1f}% on the whole image, "
             f"{100 * meta['fog_reference_noise']:.1f}% on the fog, removed in quadrature). Error: {meta['error']}. "
             f"Load {meta['load'][0]:.1f}-{meta['load'][1]:.1f} (2 cores, shared). Made by "
             "`.venv/bin/python tools/lpv_room_chart.py`; chart: room_chart.png, rows: room_chart.json."), "",
             ("Equal error: the cheapest Cycles count whose whole-image excess RMSE is no larger than the "
             "row's, and Cycles' seconds over the row's cold seconds (> 1: the row is faster)."), "",
             ("| curve | params | cold s | warm s | excess RMSE | fog excess RMSE | fog mean / Cycles' | "
             "Cycles at equal error |"),
             "|---|---|---|---|---|---|---|---|"]
    cyc = sorted((r for r in rows if r["method"] == "cycles"), key=lambda r: r["params"]["spp"])
    for r in [r for r in rows if r["method"] != "cycles"] + cyc:  # (timed interleaved, listed by curve)
        warm = f"{r['seconds']['warm']:.2f}" if "warm" in r["seconds"] else "-"
        eq = "-"
        if r["method"] != "cycles":
            match = next((c for c in cyc if c["excess_rel_rmse"] <= r["excess_rel_rmse"]), None)
            eq = (f"{match['params']['spp']} spp, {match['seconds']['cold']:.2f} s "
                  f"({match['seconds']['cold'] / r['seconds']['cold']:.1f}x)") if match else "beyond the counts run"
        lines.append(f"| {r['curve']} | `{json.dumps(r['params'])}` | {r['seconds']['cold']:.2f} | {warm} | "
                     f"{100 * r['excess_rel_rmse']:.1f}% | {100 * r['fog_excess_rel_rmse']:.1f}% | "
                     f"{r['fog_mean_over_cycles']:.2f} | {eq} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
