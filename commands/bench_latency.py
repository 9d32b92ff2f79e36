"""``cli.py bench --latency``: first-frame latency and the viewport preview's frame rate.

First frame (this process, nothing cached): the GPU context, then the Render path's first
frame split into its one-time parts (the prepared state's uploads and tables,
``prepare_seconds``; shader compiles, the rest of the first frame's excess over a warm
frame) and the per-frame cost of the next frames. A second render of the unchanged scene
compiles and uploads nothing (the counters are printed; tests/conformance.py asserts it).

Viewport: the preview's draw path offscreen (operators/viewport_preview.draw_offscreen)
with the viewport's matrices orbiting the scene a little every frame (the per-scene state
is reused, the camera changes), rendered at the region size times the scale and drawn
(bilinearly upsampled) at the region size, each frame read back. Frames per second =
frames / wall time. Settings studied, interleaved round by round so that the machine's load
falls on all alike (the median of the rounds is reported): the preview's moving-view
defaults (viewport_preview.MOVING), the previous defaults (scale 0.2, 64/8 steps), its
still view and the full-resolution render; each with its error against the still view's
target, ``raymarch``'s default 128/16 steps at the full region size (relative RMSE of the
drawn RGB over the medium's pixels). On a loaded machine the wall time measures the share of
the cores the process got; the CPU time a frame costs (every thread of the process, the
software GPU's included) is measured too, and 1 / (CPU seconds per frame) is the frame rate
one idle core would give (a conservative estimate for the idle machine: llvmpipe spreads a
dispatch over every core).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core.model import builtin_scenes

#: (name, render scale, raymarch parameters) of the settings the viewport study times
PREVIOUS_MOVING = ("previous moving (0.2, 64/8)", 0.2, {"steps": 64, "light_steps": 8})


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


def _cpu_seconds() -> float:
    """This process's CPU time, every thread's (llvmpipe's rasteriser threads run in it)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def viewport_settings() -> list[tuple[str, float, dict]]:
    from ..operators.viewport_preview import MOVING, STILL

    def steps(d):
        return {"steps": d["steps"], "light_steps": d["light_steps"]}

    return [(f"moving ({MOVING['scale']:g}, {MOVING['steps']}/{MOVING['light_steps']})", MOVING["scale"], steps(MOVING)),
            PREVIOUS_MOVING,
            (f"still ({STILL['scale']:g}, {STILL['steps']}/{STILL['light_steps']})", STILL["scale"], steps(STILL)),
            ("full (1, 64/8)", 1.0, {"steps": 64, "light_steps": 8})]


def viewport_study(scene_name: str = "smoke", width: int = 320, height: int = 180, settings=None,
                   frames: int = 10, rounds: int = 3, method: str = "raymarch") -> list[dict]:
    """Frames per second and error of each (name, scale, params) of ``settings`` (default
    ``viewport_settings()``), timed in ``rounds`` interleaved rounds of ``frames`` frames."""
    from ..core.evaluation.metrics import medium_mask, rel_rmse
    from ..operators.viewport_preview import draw_offscreen

    settings = settings or viewport_settings()
    scene = builtin_scenes.build(scene_name, width, height)

    def draw(k, scale, params):
        s = orbit(scene, k, 0.5)
        return draw_offscreen(s, s.camera.view_matrix(), s.camera.projection_matrix(0.05, 200.0), width, height,
                              method, params, render_scale=scale)
    target = draw(0, 1.0, {})  # the method's defaults at the full region size
    mask = medium_mask(target)
    errors = []
    for _, scale, params in settings:
        first = draw(0, scale, params)  # also compiles, prepares and uploads what it needs
        assert np.isfinite(first).all()
        errors.append(rel_rmse(first, target, mask))
    walls = [[] for _ in settings]
    cpus = [[] for _ in settings]
    for _ in range(rounds):
        for i, (_, scale, params) in enumerate(settings):
            c, t = _cpu_seconds(), time.perf_counter()
            for k in range(1, frames + 1):
                draw(k, scale, params)
            walls[i].append(time.perf_counter() - t)
            cpus[i].append(_cpu_seconds() - c)
    rows = []
    for (name, scale, params), wall, cpu, err in zip(settings, walls, cpus, errors):
        seconds = float(np.median(wall))
        cpu_frame = float(np.median(cpu)) / frames
        rows.append({"scene": scene_name, "method": method, "settings": name, "region": f"{width}x{height}",
                     "render_scale": scale,
                     "rendered": f"{max(1, round(width * scale))}x{max(1, round(height * scale))}", **params,
                     "frames": frames, "rounds": rounds, "seconds": seconds, "frames_per_second": frames / seconds,
                     "frames_per_second_rounds": [frames / w for w in wall], "cpu_seconds_per_frame": cpu_frame,
                     "idle_frames_per_second_estimate": 1.0 / cpu_frame, "error_vs_still_target": err})
    return rows


def run(args) -> int:
    load = os.getloadavg()
    rows = {"first_frame": first_frame("smoke", "raymarch", 256), "viewport": viewport_study("smoke", 320, 180)}
    rows["load average"] = " ".join(f"{(a + b) / 2:.1f}" for a, b in zip(load, os.getloadavg()))
    ff = rows["first_frame"]
    _log(f"[latency] context {ff['context_seconds']:.2f} s; first frame {ff['first_frame_seconds']:.2f} s = "
         f"prepare {ff['prepare_seconds']:.2f} s + compiles ({ff['shaders_compiled']} shaders) and other "
         f"{ff['compile_and_other_seconds']:.2f} s + frame {ff['frame_seconds']:.3f} s; later frames compiled "
         f"{ff['later_shaders_compiled']} shaders, uploaded {ff['later_textures_uploaded']} textures")
    for v in rows["viewport"]:
        _log(f"[latency] viewport {v['region']} {v['settings']:28s} rendered at {v['rendered']:7s}: "
             f"{v['frames_per_second']:5.1f} frames/s ({1000 * v['cpu_seconds_per_frame']:.1f} ms of CPU a frame: "
             f"{v['idle_frames_per_second_estimate']:.0f} frames/s on one idle core), error "
             f"{100 * v['error_vs_still_target']:.2f}% against 128/16 steps at full size")
    _log(f"[latency] load average {rows['load average']} (1, 5, 15 min; mean of start and end)")
    text = json.dumps(rows, indent=1, default=float)
    if args.json == "-":
        print(json.dumps(rows, default=float))
    else:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
    return 0
