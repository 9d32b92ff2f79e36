"""``cli.py bench --latency``: first-frame latency and the viewport preview's frame rate.

First frame (this process, nothing cached): the GPU context, then the Render path's first
frame split into its one-time parts (the prepared state's uploads and tables,
``prepare_seconds``; shader compiles, the rest of the first frame's excess over a warm
frame) and the per-frame cost of the next frames. A second render of the unchanged scene
compiles and uploads nothing (the counters are printed; tests/conformance.py asserts it).

Viewport: the preview's draw path offscreen (operators/viewport_preview.draw_offscreen)
with the viewport's matrices orbiting the scene a little every frame (the per-scene state
is reused, the camera changes), at the preview's moving-view settings: ``steps`` 64,
``light_steps`` 8, rendered at the region size times ``moving_scale`` and drawn at the
region size. Frames per second = frames / wall time.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core.model import builtin_scenes

MOVING = {"steps": 64, "light_steps": 8}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def first_frame(scene_name: str, method: str, width: int, frames: int = 3) -> dict:
    from ..gpu_shaders import runtime
    from ..operators import pipeline

    t = time.perf_counter()
    status = runtime.ensure_context()
    context_seconds = time.perf_counter() - t
    pipeline.load_blender_methods()
    scene = builtin_scenes.build(scene_name, width)
    shaders, uploads = runtime.compiled_shader_count(), runtime.UPLOADS.uploads
    t = time.perf_counter()
    first = pipeline.render(scene, method, "gpu")
    first_seconds = time.perf_counter() - t
    first_shaders = runtime.compiled_shader_count() - shaders
    first_uploads = runtime.UPLOADS.uploads - uploads
    shaders, uploads = runtime.compiled_shader_count(), runtime.UPLOADS.uploads
    walls = []
    for _ in range(frames):
        t = time.perf_counter()
        pipeline.render(scene, method, "gpu")
        walls.append(time.perf_counter() - t)
    frame = float(np.median(walls))
    prepare = float(first.one_time.get("prepare_seconds", 0.0))
    return {"scene": scene_name, "method": method, "width": scene.camera.width, "height": scene.camera.height,
            "gpu": status.describe(), "context_seconds": context_seconds, "first_frame_seconds": first_seconds,
            "prepare_seconds": prepare, "shaders_compiled": first_shaders, "textures_uploaded": first_uploads,
            "compile_and_other_seconds": max(0.0, first_seconds - frame - prepare), "frame_seconds": frame,
            "later_shaders_compiled": runtime.compiled_shader_count() - shaders,
            "later_textures_uploaded": runtime.UPLOADS.uploads - uploads}


def orbit(scene, k: int, degrees: float):
    """The scene's camera turned by k x ``degrees`` about the vertical axis through its target."""
    from dataclasses import replace

    from ..core.model.camera import Camera

    cam = scene.camera
    target = np.array([0.0, 0.0, 1.0])
    a = np.radians(k * degrees)
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    eye = target + rot @ (cam.to_world[:3, 3] - target)
    return replace(scene, camera=Camera.look_at(eye, target, cam.fov_x, cam.width, cam.height))


def viewport_rate(scene_name: str, width: int, height: int, scale: float, frames: int = 20,
                  method: str = "raymarch") -> dict:
    from ..operators.viewport_preview import draw_offscreen

    scene = builtin_scenes.build(scene_name, width, height)

    def draw(k):
        s = orbit(scene, k, 0.5)
        return draw_offscreen(s, s.camera.view_matrix(), s.camera.projection_matrix(0.05, 200.0), width, height,
                              method, MOVING, render_scale=scale)
    draw(0)  # compile, prepare, upload
    t = time.perf_counter()
    for k in range(1, frames + 1):
        pixels = draw(k)
    seconds = time.perf_counter() - t
    assert np.isfinite(pixels).all()
    return {"scene": scene_name, "method": method, "region": f"{width}x{height}", "render_scale": scale,
            "rendered": f"{max(1, round(width * scale))}x{max(1, round(height * scale))}", **MOVING,
            "frames": frames, "seconds": seconds, "frames_per_second": frames / seconds}


def run(args) -> int:
    rows = {"first_frame": first_frame("smoke", "raymarch", 256),
            "viewport": [viewport_rate("smoke", 320, 180, s) for s in (0.2, 0.5, 1.0)],
            "load average": " ".join(f"{v:.1f}" for v in os.getloadavg())}
    ff = rows["first_frame"]
    _log(f"[latency] context {ff['context_seconds']:.2f} s; first frame {ff['first_frame_seconds']:.2f} s = "
         f"prepare {ff['prepare_seconds']:.2f} s + compiles ({ff['shaders_compiled']} shaders) and other "
         f"{ff['compile_and_other_seconds']:.2f} s + frame {ff['frame_seconds']:.3f} s; later frames compiled "
         f"{ff['later_shaders_compiled']} shaders, uploaded {ff['later_textures_uploaded']} textures")
    for v in rows["viewport"]:
        _log(f"[latency] viewport {v['region']} rendered at {v['rendered']}: {v['frames_per_second']:.1f} frames/s")
    text = json.dumps(rows, indent=1, default=float)
    if args.json == "-":
        print(json.dumps(rows, default=float))
    else:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
    return 0
