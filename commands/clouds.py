"""``cli.py clouds``: a .blend of Wang's billboard clouds, and the ``wang`` method's preview.

    cli.py clouds --boxes N --seed S --out FILE.blend [--preview FILE.png] [--sprites K]
                  [--width W --height H] [--json]

The file holds one scene: a camera looking over the field of N cloud boxes
(core/methods/wang.py random_boxes: wire cubes hidden in renders, for the user to move and
regenerate), a sun, a sky-blue world, and a cloud object per box (operators/clouds.py:
points with size/sprite/shade/colour/opacity, a Geometry Nodes modifier instancing
camera-facing sprite planes, the packed sprite sheet), with Cycles' transparency bounces
set for the sprites' overlap. ``--preview`` writes the ``wang`` method's image of the same
clouds from that camera (a display PNG; ``.exr`` writes the float image).
"""

from __future__ import annotations

import json
import sys

import numpy as np

from ..core.errors import InputError


def add_parser(sub):
    p = sub.add_parser("clouds", help="write Wang's billboard clouds into a .blend (and a preview)")
    p.add_argument("--boxes", type=int, required=True, help="number of cloud boxes (1 to 64)")
    p.add_argument("--seed", type=int, default=1, help="seed of the boxes and of their sprites")
    p.add_argument("--sprites", type=int, default=60, help="sprites per box (5 to 400)")
    p.add_argument("--out", required=True, metavar="FILE.blend")
    p.add_argument("--preview", metavar="FILE.png", help="the wang method's image of the same clouds")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=180)
    p.add_argument("--json", action="store_true", help="print one JSON line")
    p.set_defaults(func=run)


def camera_for(boxes, width: int, height: int):
    """A camera south of the field (looking +y, slightly up), seeing every box."""
    from ..core.model.camera import Camera

    los, his = np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])
    lo, hi = los.min(axis=0), his.max(axis=0)
    centre = 0.5 * (lo + hi)
    span = float(max(hi[0] - lo[0], hi[2] - lo[2], 4.0))
    eye = np.array([centre[0], lo[1] - 0.9 * span, max(1.5, lo[2] - 1.0)])
    return Camera.look_at(eye, centre, np.radians(60), width, height, clip_start=0.1, clip_end=1000.0)


def build(boxes, seed: int, sprites: int, width: int, height: int, out):
    """Build the scene in Blender and write it to ``out``; returns (clouds, scene, warnings)."""
    import bpy

    from ..core.methods import wang
    from ..operators import clouds as bl_clouds
    from ..operators.scene_to_blender import _Builder, configure_cycles

    model = wang.boxes_scene(boxes, camera_for(boxes, width, height))
    b = _Builder(model, "Clouds", None, for_file=True)
    b.camera()
    b.light(0, model.lights[0])
    b.world()
    configure_cycles(b.bscene, spp=32)
    bscene = b.bscene
    box_objs = []
    for k, (lo, hi) in enumerate(boxes):
        mesh = bpy.data.meshes.new(f"Cloud Box {k:02d}")
        c = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float) - 0.5
        quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
        mesh.from_pydata(c.tolist(), [], quads)
        obj = bpy.data.objects.new(mesh.name, mesh)
        obj.location = tuple(0.5 * (np.asarray(lo) + np.asarray(hi)))
        obj.scale = tuple(np.asarray(hi) - np.asarray(lo))
        bscene.collection.objects.link(obj)
        box_objs.append(obj)
    bpy.context.view_layer.update()
    for o in box_objs:
        o.matrix_world = o.matrix_basis  # no parents: the world matrix now, for box_bounds
    clouds, warnings = bl_clouds.generate(bscene, box_objs, {"sprites": sprites, "seed": seed})
    ids = set(b.ids) | set(box_objs) | {o.data for o in box_objs} | set(clouds) | {o.data for o in clouds}
    ids |= {bpy.data.node_groups[bl_clouds.GROUP_NAME], bpy.data.materials[bl_clouds.MATERIAL_NAME],
            bl_clouds.sheet_image()}
    bpy.data.libraries.write(str(out), ids, path_remap="NONE", fake_user=False, compress=False)
    if b.temp_dir:  # the builder's VDB folder (no volumes here)
        import shutil

        shutil.rmtree(b.temp_dir, ignore_errors=True)
    return clouds, bscene, warnings


def run(args) -> int:
    from ..core.methods import wang
    from ..operators.output_paths import resolve_output
    from ..operators.quiet import stdout_to_stderr

    if not 1 <= args.boxes <= 64:
        raise InputError(f"--boxes takes 1 to 64 boxes, got {args.boxes}")
    if not 5 <= args.sprites <= 400:
        raise InputError(f"--sprites takes 5 to 400 sprites per box, got {args.sprites}")
    if not (16 <= args.width <= 8192 and 16 <= args.height <= 8192):
        raise InputError(f"--width and --height take 16 to 8192 pixels, got {args.width}x{args.height}")
    if not str(args.out).lower().endswith(".blend"):
        raise InputError(f"--out must name a .blend file, got '{args.out}'")
    out = resolve_output(args.out, suffix=".blend")
    preview = None
    if args.preview:
        if not str(args.preview).lower().endswith((".png", ".exr")):
            raise InputError(f"--preview must name a .png or .exr file, got '{args.preview}'")
        preview = resolve_output(args.preview, suffix=".png")
    boxes = wang.random_boxes(args.boxes, args.seed)
    with stdout_to_stderr():
        clouds, bscene, warnings = build(boxes, args.seed, args.sprites, args.width, args.height, out)
    line = {"out": str(out), "boxes": args.boxes, "seed": args.seed,
            "sprites": int(sum(len(o.data.vertices) for o in clouds)),
            "transparent_bounces": int(bscene.cycles.transparent_max_bounces),
            "sprite_overlap": int(bscene.get("pm_cloud_overlap", 0)), "warnings": warnings}
    if preview is not None:
        from ..operators import clouds as bl_clouds

        image, device = bl_clouds.render_clouds(bscene, clouds, args.width, args.height, {"seed": args.seed})
        if str(preview).lower().endswith(".exr"):
            from ..operators.image_io import write_exr

            write_exr(preview, image)
        else:
            from .demo import preview_png

            preview_png(image, preview)
        line.update(preview=str(preview), device=device)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(line))
    else:
        print(f"wrote {out}: {len(clouds)} cloud(s), {line['sprites']} sprites, Cycles transparent bounces "
              f"{line['transparent_bounces']} (sprite overlap {line['sprite_overlap']})"
              + (f"; preview {preview}" if preview else ""))
    return 0
