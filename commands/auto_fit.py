"""``cli.py auto-fit BENCH.json``: refit auto's model (core/analysis/auto_model.json) from
the records of a ``cli.py bench`` run; the scenes' features are measured at the run's size."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..core.errors import InputError


def add_parser(sub):
    p = sub.add_parser("auto-fit", help="refit auto's cost and error model from a bench document")
    p.add_argument("bench", metavar="BENCH.json", help="the --json document of cli.py bench")
    p.add_argument("--out", metavar="MODEL.json", help="write here instead of core/analysis/auto_model.json")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.analysis import auto_model
    from ..core.analysis.scene_features import analyse
    from ..core.model import builtin_scenes

    path = Path(args.bench)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the bench document '{path}': {exc}") from None
    records = doc.get("records", [])
    sizes = {r["scene"]: (r["width"], r["height"]) for r in records if r.get("width")}
    unknown = sorted(set(sizes) - set(builtin_scenes.BUILTIN))
    features = {name: analyse(builtin_scenes.build(name, *wh)) for name, wh in sizes.items() if name in builtin_scenes.BUILTIN}
    model = auto_model.fit(records, features, {"bench": path.name, "meta": doc.get("meta", {})})
    out = auto_model.save(model, args.out)
    note = f" (scenes not built in, left out: {', '.join(unknown)})" if unknown else ""
    print(f"auto-fit: {len(model['rows'])} rows over {len(features)} scenes and "
          f"{len({r['method'] for r in model['rows']})} methods -> {out}{note}", file=sys.stderr)
    return 0
