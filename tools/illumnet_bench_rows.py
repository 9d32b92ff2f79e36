"""illumnet's rows of a ``cli.py bench`` run with the light change in their time.

The bench times a frame as a render with the prepared state reused (the draw), and reports
the prepare as one-time; for illumnet the prepared state is the light's solution, so a frame
after a light change costs the direct light + the iteration + the draw. This rewrites each
illumnet record's ``seconds`` to direct_seconds + iterate_seconds (a cold start, from the
record's one-time costs) + the draw, keeps the draw as ``extra.draw_seconds`` and the network
build apart (``extra.network_seconds``), and redraws the chart and report from the result.

    .venv/bin/python tools/illumnet_bench_rows.py RUN.json --json OUT.json --chart OUT.png --report OUT.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from cli import load_package

load_package()

from participating_media.core.evaluation import benchmark

NOTE = ("illumnet: seconds = direct light + iteration (cold start, tolerance as set) + draw, the time of a frame "
        "after a light change; the network build is apart (extra.network_seconds)")


def light_change_rows(doc: dict) -> dict:
    out = json.loads(json.dumps(doc))
    for r in out["records"]:
        if r["method"] != "illumnet" or "draw_seconds" in r.get("extra", {}):
            continue
        ex = r.setdefault("extra", {})
        missing = [k for k in ("direct_seconds", "iterate_seconds") if k not in ex]
        if missing:
            raise SystemExit(f"illumnet row {r['params']} has no {', '.join(missing)}: not a bench run of illumnet")
        ex["draw_seconds"] = r["seconds"]
        r["seconds"] = r["seconds"] + ex["direct_seconds"] + ex["iterate_seconds"]
        ex["seconds_note"] = NOTE
    if NOTE not in out.get("notes", []):
        out.setdefault("notes", []).append(NOTE)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--json", required=True)
    ap.add_argument("--chart")
    ap.add_argument("--report")
    args = ap.parse_args(argv)
    doc = light_change_rows(json.loads(Path(args.run).read_text()))
    Path(args.json).write_text(json.dumps(doc, indent=1, default=float))
    chart = benchmark.draw_chart(doc["records"], args.chart) if args.chart else None
    if args.report:
        Path(args.report).write_text(benchmark.report_text(doc["records"], doc.get("notes", []),
                                                           {**doc.get("meta", {}), "chart": str(chart),
                                                            "rewritten by": "tools/illumnet_bench_rows.py"}))
    for r in doc["records"]:
        if r["method"] == "illumnet":
            print(f"[illumnet] {r['params']}: {r['seconds']:.2f} s (draw {r['extra']['draw_seconds']:.3f} s, network "
                  f"{r['extra'].get('network_seconds', 0):.2f} s apart), rel RMSE {r['rel_rmse']:.4f}")


if __name__ == "__main__":
    main()
