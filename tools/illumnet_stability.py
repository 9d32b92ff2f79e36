"""illumnet's stability cases against the path tracer: each case's error with the reference's
noise removed in quadrature (method-done.md item 4), the particles' line optical depth (the
claimed range's criterion, core/methods/illumnet.py ``MAX_LINE_DEPTH``), whether the case is
claimed and whether the method warned.

    .venv/bin/python tools/illumnet_stability.py [--quality standard] [--out docs/illumnet/stability_errors]

The reference is ``reference`` (the path tracer) at the case's own size, cached in the
reference cache ($PM_CACHE); its noise floor is rel_rmse(seed a, seed b) / 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from cli import load_package

load_package()

from participating_media.core.evaluation import metrics as M
from participating_media.core.methods import illumnet


def excess(err: float, floor: float) -> float:
    return math.sqrt(max(err * err - floor * floor, 0.0))


def measure(case, quality: str = "standard", device: str = "auto") -> dict:
    from participating_media.operators import compare, pipeline

    params = illumnet.METHOD.params(case.params)
    t = time.perf_counter()
    r = pipeline.render(case.scene, "illumnet", device, case.params)
    sec = time.perf_counter() - t
    ref, _, floor, _ = compare.reference_image(case.scene, "reference", quality)
    e = M.rel_rmse(r.image, ref)
    parts = illumnet.NETWORK_CACHE[next(reversed(illumnet.NETWORK_CACHE))][0]
    depth = illumnet.line_depth(parts)
    own = [w for w in r.warnings if w.startswith("illumnet")]
    return {"case": case.label, "claimed": bool(case.inside_range), "particles": len(parts),
            "directions": int(params["directions"]), "line_depth_p95": depth, "error": e, "noise_floor": floor,
            "excess": excess(e, floor), "warned": bool(own), "warnings": own, "device": r.device,
            "seconds": sec}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quality", default="standard")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--skip-over", type=int, default=20_000, help="skip cases with more particles (numpy is slow)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "illumnet" / "stability_errors"))
    args = ap.parse_args(argv)
    load = os.getloadavg()
    print(f"[stability] load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}", flush=True)
    rows = []
    for case in illumnet.METHOD.stability():
        if illumnet.METHOD.params(case.params)["particles"] > args.skip_over:
            continue
        row = measure(case, args.quality, args.device)
        rows.append(row)
        print(f"[stability] {row['case']}: claimed {row['claimed']}, warned {row['warned']}, error {row['error']:.4f} "
              f"(floor {row['noise_floor']:.4f}, excess {row['excess']:.4f}), line depth p95 "
              f"{row['line_depth_p95']:.2f}, {row['seconds']:.1f} s", flush=True)
    out = {"quality": args.quality, "load_start": load, "load_end": os.getloadavg(), "rows": rows,
           "max_excess": illumnet.CLAIMED_ERROR}
    Path(args.out + ".json").write_text(json.dumps(out, indent=1))
    lines = [f"# illumnet stability cases against the path tracer ({args.quality} quality)", "",
             (f"Load {load[0]:.1f} at the start, {out['load_end'][0]:.1f} at the end. excess = the error over the "
              "reference's noise floor, removed in quadrature. A claimed case must have excess <= "
              f"{illumnet.CLAIMED_ERROR:g}; an unclaimed one must carry illumnet's own warning."), "",
             "| case | particles | D | line depth p95 | claimed | warned | rel RMSE | noise floor | excess | ok |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ok = (r["excess"] <= illumnet.CLAIMED_ERROR) if r["claimed"] else r["warned"]
        lines.append(f"| {r['case']} | {r['particles']} | {r['directions']} | {r['line_depth_p95']:.2f} | "
                     f"{'yes' if r['claimed'] else 'no'} | {'yes' if r['warned'] else 'no'} | {r['error']:.3f} | "
                     f"{r['noise_floor']:.3f} | {r['excess']:.3f} | {'yes' if ok else '**no**'} |")
    Path(args.out + ".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
