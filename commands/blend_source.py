"""``cli.py render --blend FILE.blend [--frame N | --frames A:B]``: render a saved Blender
scene (or the file Blender already has open) with one method, frame by frame.

    .venv/bin/python cli.py render --blend scene.blend --frames 1:24 --method raymarch --out //out/f_####.exr
    blender -b scene.blend -P cli.py -- render --blend --frames 1:24 --method raymarch --out out_####.exr

``--blend`` without a path reads the file Blender has open (the second form). Each frame is
set with ``scene.frame_set`` (animation, drivers, Geometry Nodes and VDB sequences follow
it), read with ``scene_from_blender`` exactly as the Render operator reads it, and rendered;
``--world-lighting`` scatters the world into the medium (operators/world_light.py; numpy
and GPU), as Cycles does. ``--method cycles`` renders the Blender scene itself with Cycles under
the referee settings
(operators/cycles_blend.py). ``--width/--height`` override the scene's render size.

Output paths follow the project's rules (operators/output_paths.py): ``//`` is the .blend's
folder, the last run of ``#`` the zero-padded frame; several frames need a ``#`` in
``--out`` (they would overwrite each other). ``--film`` as for the other sources
(operators/film.py); for ``--method cycles`` the opaque film composites the constant world
behind Cycles' transparent film with the mean transmittance (alpha), as the cycles method
does.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from ..core.errors import InputError


def add_arguments(p) -> None:
    """The frame options of ``render`` (``--blend`` itself sits in the source group)."""
    frames = p.add_mutually_exclusive_group()
    frames.add_argument("--frame", type=int, help="with --blend: the frame to render (default: the scene's current)")
    frames.add_argument("--frames", metavar="A:B", help="with --blend: render frames A to B inclusive")
    p.add_argument("--blend-scene", metavar="NAME", help="with --blend: the scene to render (default: the active one)")
    p.add_argument("--world-lighting", action="store_true",
                   help="with --blend: the world lights the medium through directional samples, as in Cycles "
                        "(the numpy core and every GPU family draw them, up to 160 lights on the GPU)")


def frame_list(args, current: int) -> list[int]:
    if getattr(args, "frames", None):
        m = re.fullmatch(r"\s*(-?\d+)\s*:\s*(-?\d+)\s*", args.frames)
        if m is None:
            raise InputError(f"--frames takes A:B (two integers), got '{args.frames}'")
        a, b = int(m.group(1)), int(m.group(2))
        if b < a:
            raise InputError(f"--frames {a}:{b}: the last frame comes before the first")
        if b - a >= 100000:
            raise InputError(f"--frames {a}:{b} is more than 100000 frames")
        return list(range(a, b + 1))
    if getattr(args, "frame", None) is not None:
        return [int(args.frame)]
    return [int(current)]


def open_blend(path) -> None:
    """Open ``path`` unless it is the file already open; ``''`` means the open file."""
    import bpy

    if path in (None, ""):
        if not bpy.data.filepath:
            raise InputError("--blend without a path reads the file Blender has open, but none is "
                             "(use 'blender -b FILE.blend -P cli.py -- render --blend ...' or give the path)")
        return
    p = Path(path)
    if not p.is_file():
        raise InputError(f"no such .blend file: '{p}'")
    if p.suffix.lower() != ".blend":
        raise InputError(f"--blend takes a .blend file, got '{p}'")
    if bpy.data.filepath and Path(bpy.data.filepath).resolve() == p.resolve():
        return
    try:
        bpy.ops.wm.open_mainfile(filepath=str(p.resolve()), load_ui=False)
    except RuntimeError as exc:
        raise InputError(f"'{p}' could not be opened by Blender ({exc})") from None


def load_blend_model(args):
    """The model of the .blend's scene at its current frame (for commands that take one
    scene, such as export): (Scene, warnings)."""
    import bpy

    from ..core.errors import SceneError
    from ..operators.scene_from_blender import scene_from_blender

    open_blend(args.blend)
    try:
        return scene_from_blender(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), args.width, args.height)
    except SceneError as exc:
        raise InputError(str(exc)) from None


def run_blend(args, params_for) -> int:
    """Render the frames; ``params_for(spec)`` gives the method's parameters from args."""
    import bpy

    from ..core import methods
    from ..core.errors import SceneError
    from ..operators import pipeline
    from ..operators.film import make_film
    from ..operators.image_io import write_exr
    from ..operators.output_paths import resolve_output
    from ..operators.scene_from_blender import scene_from_blender

    pipeline.load_blender_methods()
    spec = methods.get(args.method)
    params = params_for(spec)
    open_blend(args.blend)
    if args.blend_scene:
        if args.blend_scene not in bpy.data.scenes:
            raise InputError(f"no scene '{args.blend_scene}' in the file (scenes: {', '.join(bpy.data.scenes.keys())})")
        bl_scene = bpy.data.scenes[args.blend_scene]
        if bpy.context.window is not None:
            bpy.context.window.scene = bl_scene
    else:
        bl_scene = bpy.context.scene
    frames = frame_list(args, bl_scene.frame_current)
    if len(frames) > 1 and "#" not in str(args.out):
        raise InputError(f"--frames renders {len(frames)} frames: put a run of # in --out for the frame number "
                         f"(e.g. {Path(str(args.out)).stem}_####.exr), or they would overwrite each other")
    transparent = getattr(args, "film", "opaque") == "transparent"
    for frame in frames:
        out = resolve_output(str(args.out), frame, bpy.data.filepath)
        bl_scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        try:
            scene, warnings = scene_from_blender(bl_scene, depsgraph, args.width, args.height,
                                                 world_lighting=bool(getattr(args, "world_lighting", False)))
        except SceneError as exc:
            raise InputError(f"frame {frame}: {exc}") from None
        if spec.name == "cycles":
            line = _cycles_frame(bl_scene, scene, params, out, transparent)
        else:
            result = pipeline.render(scene, args.method, args.device, params)
            film, more = make_film(scene, result, transparent)
            warnings += result.warnings + more
            write_exr(out, *film.exr_channels())
            line = result.summary()
        for w in warnings:
            print(f"warning: frame {frame}: {w}", file=sys.stderr)
        line.update({"scene": bl_scene.name, "frame": frame, "width": scene.camera.width,
                     "height": scene.camera.height, "out": str(out), "film": "transparent" if transparent else "opaque",
                     "warnings": warnings})
        if args.json:
            print(json.dumps(line, default=float))
        else:
            print(f"{args.method} frame {frame}: {out} ({scene.camera.width}x{scene.camera.height})")
    return 0


def _flag(v) -> bool:
    """A boolean parameter that may still be the string of --param NAME=VALUE."""
    if isinstance(v, str):
        if v.strip().lower() not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
            raise InputError(f"single takes true or false, got '{v}'")
        return v.strip().lower() in ("1", "true", "yes", "on")
    return bool(v)


def _cycles_frame(bl_scene, scene, params, out, transparent: bool) -> dict:
    """The Blender scene itself through Cycles (referee settings), written to ``out``."""
    import time

    from ..operators.cycles_blend import render_blender_scene
    from ..operators.image_io import write_exr

    t = time.perf_counter()
    img = render_blender_scene(bl_scene, spp=int(params.get("spp", 64)), seed=int(params.get("seed", 0)),
                               single=_flag(params.get("single", False)),
                               volume_bounces=int(params.get("volume_bounces", 128)),
                               width=scene.camera.width, height=scene.camera.height,
                               background=None if transparent else scene.background)
    if not transparent:
        img[..., 3] = 1.0
    write_exr(out, img)
    return {"method": "cycles", "device": "cycles-cpu", "seconds": round(time.perf_counter() - t, 4),
            "params": {k: params[k] for k in ("spp", "seed", "single") if k in params}}
