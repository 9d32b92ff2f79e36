"""``cli.py render``: render a built-in scene or a VDB file with one method to an EXR."""

from __future__ import annotations

import argparse
import json
import sys

from ..core import methods
from ..core.errors import InputError
from ..core.model import builtin_scenes


def add_scene_arguments(p) -> None:
    """--scene / --vdb and the image size (shared with other commands)."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scene", choices=sorted(builtin_scenes.BUILTIN), help="a built-in scene")
    src.add_argument("--vdb", metavar="PATH", help="an OpenVDB file, framed by a default camera and sun")
    src.add_argument("--blend", metavar="FILE.blend", nargs="?", const="",
                     help="a saved Blender scene as Cycles would render it (no path: the file Blender has open)")
    p.add_argument("--grid", default="density", help="grid name in the VDB (default: density)")
    p.add_argument("--density-scale", type=float, default=1.0, help="Principled Volume density for --vdb (1/m)")
    p.add_argument("--budget-mib", type=float, default=512, help="memory budget for a VDB grid (MiB)")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)


def check_scene_arguments(args) -> None:
    """Sizes and budgets refused before anything is loaded or allocated."""
    from ..core import memory

    for flag in ("width", "height"):
        v = getattr(args, flag)
        if v is not None and v < 1:
            raise InputError(f"--{flag} must be at least 1, got {v}")
        if v is not None and v > memory.MAX_SIDE:
            raise InputError(f"--{flag} {v} exceeds the largest accepted side of {memory.MAX_SIDE} pixels")
    if not args.budget_mib > 0:
        raise InputError(f"--budget-mib must be more than 0, got {args.budget_mib:g}")


def load_scene(args):
    """The scene the arguments name, and the warnings made while loading it."""
    from pathlib import Path

    check_scene_arguments(args)
    if args.scene:
        return builtin_scenes.build(args.scene, args.width, args.height), []
    if getattr(args, "blend", None) is not None:
        from .blend_source import load_blend_model

        return load_blend_model(args)
    from ..core.model.framing import framed_scene
    from ..core.model.media import Medium
    from ..operators.vdb_io import read_vdb

    loaded = read_vdb(args.vdb, args.grid, int(args.budget_mib * 2**20))
    medium = Medium.from_principled(loaded.grid, color=0.5, density_scale=args.density_scale, name=loaded.name)
    w = args.width or 128
    h = args.height or w
    # the scene is the file (the grid is reported apart, as "grid")
    return framed_scene([medium], w, h, name=Path(args.vdb).name), loaded.warnings


def parse_params(pairs) -> dict:
    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise InputError(f"--param takes NAME=VALUE, got '{item}'")
        k, v = item.split("=", 1)
        out[k.strip().replace("-", "_")] = v
    return out


class ListMethods(argparse.Action):
    """--list-methods: print every method with its kind and summary, then exit 0."""

    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        from ..operators import pipeline

        pipeline.load_blender_methods()
        for name, spec in methods.all_methods().items():
            print(f"{name:20s} {spec.kind:6s} {spec.summary}")
        parser.exit(0)


def add_parser(sub):
    p = sub.add_parser("render", help="render one image with one method",
                       description="Render one image with one method. 'cli.py render --method NAME --help' lists "
                                   "that method's parameters, each also settable as --NAME VALUE.",
                       epilog="methods: " + ", ".join(methods.all_methods()))
    add_scene_arguments(p)
    p.add_argument("--list-methods", action=ListMethods, help="list the methods and exit")
    p.add_argument("--method", required=True, help="method name (see --list-methods)")
    p.add_argument("--out", required=True, metavar="FILE.exr",
                   help="the EXR to write; a run of # becomes the frame number (1); its folder is created")
    p.add_argument("--film", choices=["opaque", "transparent"], default="opaque",
                   help="opaque: RGB with the background, alpha 1; transparent: premultiplied RGB without the "
                        "background, alpha = 1 - mean T, and the per-channel transmittance as the EXR layer "
                        "Transmittance (as Blender's Film > Transparent)")
    p.add_argument("--memory-limit-mib", type=float,
                   help="refuse renders estimated above this (default: 80%% of the available memory)")
    p.add_argument("--device", choices=["gpu", "cpu", "auto"], default="auto",
                   help="gpu: the method's GPU family or an error; auto: the GPU when there is one")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="a method parameter (any method)")
    p.add_argument("--json", action="store_true", help="print one JSON line describing the result")
    p.add_argument("--compare", action="store_true",
                   help="also measure the image against the method's reference (computed once, then cached)")
    from .blend_source import add_arguments

    add_arguments(p)  # --frame / --frames for --blend
    p.set_defaults(func=run)


def refine_parser(p, argv) -> None:
    """With ``--method NAME`` on the command line, add that method's parameters as options
    (generated from its typed schema), so --help lists them and --steps 64 works."""
    from ..operators import pipeline

    pipeline.load_blender_methods()
    name = peek_option(argv, "--method")
    if name is None or name not in methods.all_methods():
        return
    spec = methods.get(name)
    group = p.add_argument_group(f"parameters of {name}", spec.summary)
    for param in spec.parameters:
        kw = {"nargs": "?", "const": "true"} if param.type is bool else {}
        try:
            group.add_argument("--" + param.name.replace("_", "-"), dest=f"method_param_{param.name}",
                               metavar=param.type.__name__.upper(), help=param.help(), **kw)
        except argparse.ArgumentError:
            pass  # a command option of that name exists; --param NAME=VALUE still sets it


def peek_option(argv, flag: str):
    """The value given for ``flag`` in argv (``--flag V`` or ``--flag=V``), else None."""
    for i, a in enumerate(argv):
        if a == flag and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith(flag + "="):
            return a.split("=", 1)[1]
    return None


def method_params(args, spec) -> dict:
    """--param pairs, then the method's own options (strings, coerced by the schema)."""
    params = parse_params(args.param)
    for param in spec.parameters:
        value = getattr(args, f"method_param_{param.name}", None)
        if value is not None:
            params[param.name] = value
    return params


def run(args) -> int:
    if getattr(args, "blend", None) is not None:
        from .blend_source import run_blend

        return run_blend(args, lambda spec: method_params(args, spec))
    from ..core import memory
    from ..operators import pipeline
    from ..operators.film import make_film
    from ..operators.image_io import write_exr
    from ..operators.output_paths import resolve_output

    pipeline.load_blender_methods()  # Blender-side methods such as cycles
    spec = methods.get(args.method)
    params = method_params(args, spec)
    if args.memory_limit_mib is not None and not args.memory_limit_mib > 0:
        raise InputError(f"--memory-limit-mib must be more than 0, got {args.memory_limit_mib:g}")
    out_path = resolve_output(args.out)  # before rendering: '//' refused, '#' the frame, folder made
    scene, warnings = load_scene(args)
    device = "gpu" if args.device != "cpu" and pipeline.has_gpu_family(spec) else "cpu"
    memory.check_render(scene.camera.width, scene.camera.height, memory.scene_grid_bytes(scene),
                        memory.samples_per_pixel(spec.params(params), len(scene.lights)), device,
                        args.memory_limit_mib)
    result = pipeline.render(scene, args.method, args.device, params)
    result.warnings[:0] = warnings
    film, more = make_film(scene, result, args.film == "transparent")
    result.warnings += more
    pixels, channels = film.exr_channels()
    out = write_exr(out_path, pixels, channels)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    line = {**result.summary(), "scene": scene.name, "width": scene.camera.width,
            "height": scene.camera.height, "out": str(out), "film": args.film}
    if args.vdb:
        line["grid"] = args.grid
    if args.compare:
        from ..operators.compare import compare_result, is_cached, reference_for

        requested = result.info.get("requested_method", result.method)
        ref_name = reference_for(requested if requested == "auto" else result.method)
        if ref_name and not is_cached(scene, ref_name):
            print(f"compare: computing the {ref_name} image once (it is cached for next time)...", file=sys.stderr)
        line["compare"] = cmp = compare_result(scene, result)
        if cmp.get("reference"):
            print(f"compare: against {cmp['reference']}{' (cached)' if cmp['reference_cached'] else ''}: "
                  f"rel RMSE {cmp['rel_rmse']:.4g} (reference noise {cmp['noise_floor']:.2g}), p95 {cmp['p95']:.4g}, "
                  f"bias {cmp['bias']:+.3g}, FLIP {cmp['flip'] if cmp['flip'] is None else round(cmp['flip'], 4)}"
                  + (f" ({cmp['note']})" if cmp.get("note") else ""), file=sys.stderr)
        else:
            print(f"compare: {cmp['note']}", file=sys.stderr)
    if args.json:
        print(json.dumps(line, default=float))
    else:
        print(f"{args.method} on {line['device']}: {out} ({scene.camera.width}x{scene.camera.height}, {result.seconds:.3f} s)")
    return 0
