"""Where illumnet's error on ``cloud`` comes from: the single-scattered part alone against
``single_reference``, the multiply scattered part against (reference - single_reference), the
energy (mean over the medium's pixels) of each part against its reference's, per setting.

    .venv/bin/python tools/illumnet_accuracy.py [--size 32] [--ref-spp 256] [--settings 2000x64,...]
        [--param k=v ...] [--json out.json]

Every error is the relative RMSE over the pixels the medium covers (the path tracer's mask);
the multiple part's error is relative to the reference's multiple part; "excess" removes the
path tracer's noise floor in quadrature (its floor relative to the full image, scaled to the
multiple part's norm for that part). Numpy core (the same state the GPU iterates).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))
from cli import load_package

load_package()

import illumnet_bench as ib
import numpy as np
from participating_media.core.evaluation import metrics as M
from participating_media.core.methods import illumnet
from participating_media.core.model import builtin_scenes


def parts_images(scene, params):
    """(full, single only, multiple only) images (H, W, 4) and the solve's info."""
    state, info = illumnet.solve_state(scene, params)
    full = illumnet.render(scene, params, state=state)[0]
    single = illumnet.render(scene, params, state={**state, "single_only": True})[0]
    multi = full.copy()
    multi[..., :3] = full[..., :3] - single[..., :3]
    return full, single, multi, info


def parse_value(v):
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(v.lower(), v)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--ref-spp", type=int, default=256)
    ap.add_argument("--settings", default="2000x64")
    ap.add_argument("--param", action="append", default=[], help="k=v over illumnet's defaults")
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    from participating_media.operators import compare

    load = os.getloadavg()
    print(f"[accuracy] load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}", flush=True)
    scene = builtin_scenes.build("cloud", args.size, args.size)
    ref, floor, _ = ib.reference(scene, args.ref_spp)
    single_ref = compare.reference_image(scene, "single_reference")[0]
    mask = M.medium_mask(ref)
    ms_ref = ref[..., :3] - single_ref[..., :3]
    norm = lambda x: float(np.sqrt(np.mean(np.asarray(x, float)[mask][..., :3] ** 2)))
    mean = lambda x: float(np.mean(np.asarray(x, float)[..., :3][mask]))
    # the noise is all in the multiple part (single_reference is deterministic)
    floor_ms = floor * norm(ref) / max(norm(ms_ref), 1e-30)
    print(f"[accuracy] reference {args.ref_spp} spp x 2, noise floor {floor:.4f} (of the multiple part "
          f"{floor_ms:.4f}); mean radiance: all {mean(ref):.5f}, single {mean(single_ref):.5f}, "
          f"multiple {mean(ms_ref):.5f}", flush=True)
    extra = {k: parse_value(v) for k, v in (p.split("=", 1) for p in args.param)}
    rows = []
    for item in filter(None, args.settings.split(",")):
        n, d = (int(x) for x in item.split("x"))
        params = illumnet.METHOD.params({"particles": n, "directions": d, "tolerance": 1e-4, "iterations": 400,
                                         "warm_start": False, **extra})
        illumnet.NETWORK_CACHE.clear()
        t = time.perf_counter()
        full, single, multi, info = parts_images(scene, params)
        e_full = M.rel_rmse(full, ref, mask)
        e_single = M.rel_rmse(single, single_ref, mask)
        e_multi = norm(multi[..., :3] - ms_ref) / max(norm(ms_ref), 1e-30)
        row = {"particles": info["particles"], "directions": d, "params": extra, "iterations": info["iterations"],
               "g_effective": info["g_effective"], "error": e_full,
               "excess": ib.excess(e_full, floor), "single_error": e_single,
               "single_mean_ratio": mean(single) / mean(single_ref), "multiple_error": e_multi,
               "multiple_excess": ib.excess(e_multi, floor_ms), "multiple_mean_ratio": mean(multi) / mean(ms_ref),
               "all_mean_ratio": mean(full) / mean(ref), "seconds": time.perf_counter() - t}
        rows.append(row)
        print(f"[accuracy] N={row['particles']} D={d} {extra}: all {e_full:.3f} (excess {row['excess']:.3f}, mean "
              f"x{row['all_mean_ratio']:.3f}); single {e_single:.3f} (mean x{row['single_mean_ratio']:.3f}); "
              f"multiple {e_multi:.3f} (excess {row['multiple_excess']:.3f}, mean x{row['multiple_mean_ratio']:.3f}); "
              f"g kept {info['g_effective']:.2f}, {info['iterations']} it., {row['seconds']:.1f} s", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"size": args.size, "ref_spp": args.ref_spp, "noise_floor": floor,
                                               "noise_floor_multiple": floor_ms, "load": load, "rows": rows,
                                               "load_end": os.getloadavg()}, indent=1))


if __name__ == "__main__":
    main()
