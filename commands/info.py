"""``cli.py info``: versions and the GPU backend (or why there is none)."""

from __future__ import annotations

import json
import platform
import sys


def add_parser(sub):
    p = sub.add_parser("info", help="Blender, Python, numpy, OpenVDB versions and the GPU backend")
    p.add_argument("--json", action="store_true", help="print one JSON line")
    p.add_argument("--probe", action="store_true",
                   help="also measure the GPU's peak trilinear 3D-texture fetch rate and ALU rate")
    p.set_defaults(func=run)


def collect() -> dict:
    import numpy as np

    info = {"python": platform.python_version(), "numpy": np.__version__}
    try:
        import bpy

        info["blender"] = bpy.app.version_string
        info["background"] = bool(bpy.app.background)
        from ..operators.vdb_io import openvdb_module

        info["openvdb"] = ".".join(map(str, openvdb_module().LIBRARY_VERSION))
    except ImportError as exc:
        info["blender"] = f"not importable ({exc})"
    from ..gpu_shaders import runtime

    status = runtime.probe()
    info["gpu"] = status.available
    info["gpu_backend"] = status.backend
    info["gpu_renderer"] = status.renderer
    info["gpu_version"] = status.version
    if not status.available:
        info["gpu_reason"] = status.reason
    return info


def probe_rates() -> dict:
    """The GPU's peak rates (gpu_shaders/throughput.py), or why there are none."""
    from ..core.errors import InputError
    from ..gpu_shaders import throughput

    try:
        t = throughput.measure()
    except InputError as exc:
        return {"probe": f"not measured: {exc}"}
    return {"fetches_per_second": t.fetches_per_second, "flops_per_second": t.flops_per_second,
            "probe_seconds": round(t.seconds, 3)}


def run(args) -> int:
    info = collect()
    if args.probe:
        info.update(probe_rates())
    if args.json:
        print(json.dumps(info))
        return 0
    width = max(map(len, info))
    for k, v in info.items():
        print(f"{k:<{width}}  {v:.3g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    sys.stdout.flush()
    return 0
