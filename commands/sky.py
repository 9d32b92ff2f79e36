"""``cli.py sky``: write a sky texture (equirectangular EXR, the layout Blender's
Environment Texture reads) and optionally a .blend whose World uses it, wired exactly as
the "Generate Sky" operator wires it (operators/sky.py generate_sky)."""

from __future__ import annotations

import json
import math
import sys

from ..core.errors import InputError


def add_parser(sub):
    p = sub.add_parser("sky", help="write a sky texture (and optionally a .blend using it)")
    p.add_argument("--model", choices=["preetham", "precomputed"], default="preetham")
    p.add_argument("--sun-elevation", type=float, default=15.0, metavar="DEG",
                   help="as on Blender's Sky Texture node (default 15)")
    p.add_argument("--sun-rotation", type=float, default=0.0, metavar="DEG",
                   help="as on Blender's Sky Texture node (default 0)")
    p.add_argument("--turbidity", type=float, default=2.2, help="Preetham's turbidity (default 2.2)")
    p.add_argument("--altitude", type=float, help="viewer altitude in metres (precomputed)")
    p.add_argument("--width", type=int, default=1024, help="texture width; height = width / 2")
    p.add_argument("--out", required=True, metavar="FILE.exr")
    p.add_argument("--blend", metavar="FILE.blend", help="also save a .blend whose World shows the sky")
    p.add_argument("--replace-world", action="store_true", help="with --blend: rewire the default World")
    p.add_argument("--sun-lamp", action="store_true", help="with --blend: add a matching sun lamp")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="any other method parameter")
    p.add_argument("--device", choices=["gpu", "cpu", "auto"], default="auto")
    p.add_argument("--json", action="store_true", help="print one JSON line describing the result")
    p.set_defaults(func=run)


def sky_params(args) -> dict:
    from .render import parse_params

    for k in ("sun_elevation", "sun_rotation", "turbidity"):
        if not math.isfinite(getattr(args, k)):
            raise InputError(f"--{k.replace('_', '-')} must be finite")
    if args.width < 4:
        raise InputError("--width must be at least 4")
    params = parse_params(args.param)
    params.update(sun_elevation=math.radians(args.sun_elevation), sun_rotation=math.radians(args.sun_rotation),
                  width=args.width)
    if args.model == "preetham":
        params["turbidity"] = args.turbidity
    elif args.altitude is not None:
        params["altitude"] = args.altitude
    return params


def run(args) -> int:
    from ..operators import pipeline
    from ..operators.image_io import write_exr

    params = sky_params(args)
    if args.blend:
        import bpy

        from ..operators.sky import generate_sky

        if not args.blend.lower().endswith(".blend"):
            raise InputError(f"--blend must name a .blend file, got '{args.blend}'")
        bpy.ops.wm.read_homefile(use_empty=False, use_factory_startup=True)
        result, world, out = generate_sky(args.model, params, device=args.device, out_path=args.out,
                                          replace_world=args.replace_world, sun_lamp=args.sun_lamp)
        bpy.ops.wm.save_as_mainfile(filepath=str(__import__("pathlib").Path(args.blend).resolve()))
    else:
        result = pipeline.render(None, args.model, args.device, params)
        out = write_exr(args.out, result.image)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    h, w = result.image.shape[:2]
    line = {**result.summary(), "width": w, "height": h, "out": str(out)}
    if args.blend:
        line["blend"] = args.blend
    if args.json:
        print(json.dumps(line, default=float))
    else:
        print(f"{args.model} sky on {result.device}: {out} ({w}x{h}, {result.seconds:.3f} s)")
    return 0
