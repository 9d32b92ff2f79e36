"""``cycles``: Blender's Cycles as the outside referee.

The scene model becomes a new Blender scene (``operators/scene_to_blender.py``), Cycles
renders it on the CPU to a 32-bit scene-linear EXR (Standard view transform, pixel-centre
sampling, no denoising, no adaptive sampling, no clamping, a fixed seed), the EXR is read back
(row 0 at the top) and everything the render created in ``bpy.data`` and on disk is
removed again; the user's scenes are never touched.

Image convention (the project's): RGB is the radiance *with* the background, alpha = 1 - T.
Cycles renders with a transparent film, so its RGB excludes the background seen straight
through the medium and its alpha is 1 - mean(T) of the camera path; the background is then
added back as RGB += (1 - alpha) * background. That is exact where the transmittance is
grey (every built-in medium) or the background is black (every built-in scene), and
otherwise off by the spread of T across channels times the background.

Parameters: spp (samples per pixel), single (one scattering event per path: volume
bounces 0), seed, volume_bounces (for multiple scattering; 128 is enough for the dense
cloud: its mean radiance is the same at 128 and 1024 bounces and 19 % lower at 16),
diffuse_bounces (bounces off opaque meshes; 16 by default, as the path tracer bounces off
them too: with 0 Cycles was 3.4% darker than the path tracer on ``shafts``, whose slats
send light scattered up by the haze back into it; with 16 the ratio is 0.9992, at the two
images' noise, 32x24, 2 x 1024 spp each), pixel_filter
("center", the default: every sample at the pixel centre, as every method and reference
of the project samples pixels; "box": each pixel the average over its area).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..core.errors import InputError, SceneError
from ..core.methods import MethodSpec, Param


class BlackReferenceError(SceneError):
    """A Cycles reference came out black where the model says the medium is lit."""


def render_cycles(scene, spp: int = 64, single: bool = False, seed: int = 0,
                  volume_bounces: int = 128, diffuse_bounces: int = 16, pixel_filter: str = "center",
                  check_black: bool = True, progress=None) -> tuple[np.ndarray, dict]:
    """Render ``scene`` with Cycles; returns ((H, W, 4) float32 image, info)."""
    import bpy

    from .image_io import read_exr
    from .scene_to_blender import build_blender_scene, remove_blender_scene

    if int(spp) < 1:
        raise InputError(f"cycles needs spp >= 1, got {spp}")
    if pixel_filter not in ("box", "center"):
        raise InputError(f"cycles pixel_filter must be 'box' or 'center', got '{pixel_filter}'")
    t_build = time.perf_counter()
    settings = {"spp": int(spp), "seed": int(seed), "single": bool(single), "volume_bounces": int(volume_bounces),
                "diffuse_bounces": int(diffuse_bounces), "pixel_filter": str(pixel_filter)}
    built = build_blender_scene(scene, name="pm_cycles_render", cycles=settings)
    try:
        out = Path(built.temp_dir) / "render.exr"
        built.scene.render.filepath = str(out)
        t_render = time.perf_counter()
        with _quiet():
            bpy.ops.render.render(write_still=True, scene=built.scene.name)
        seconds_render = time.perf_counter() - t_render
        if not out.exists():
            raise SceneError("Cycles wrote no image (render failed)")
        img = read_exr(out)
    finally:
        remove_blender_scene(built)
    if img.shape[2] == 3:
        img = np.concatenate([img, np.ones(img.shape[:2] + (1,), np.float32)], axis=2)
    img = img[..., :4].astype(np.float32)
    bg = np.asarray(scene.background, np.float32)
    img[..., :3] += (1.0 - img[..., 3:4]) * bg
    if progress is not None:
        progress(1.0)
    if check_black:
        assert_not_black(img, scene)
    info = {"spp": int(spp), "single": bool(single), "render_seconds": round(seconds_render, 4),
            "build_seconds": round(t_render - t_build, 4)}
    return img, info


def assert_not_black(img: np.ndarray, scene) -> None:
    """Refuse a reference whose RGB is all zero while the scene has light."""
    lit = bool(scene.lights) or float(np.max(scene.background)) > 0
    if lit and not float(np.max(img[..., :3])) > 0:
        raise BlackReferenceError("the Cycles reference image is black although the scene is lit "
                                  "(a material or a unit conversion is wrong)")


class _quiet:
    """Silence Cycles' per-tile progress lines on stdout (file descriptor 1)."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 1)

    def __exit__(self, *exc):
        import sys

        sys.stdout.flush()
        os.dup2(self.saved, 1)
        os.close(self.saved)
        os.close(self.null)


def render(scene, params, progress=None):
    return render_cycles(scene, spp=params["spp"], single=params["single"], seed=params["seed"],
                         volume_bounces=params["volume_bounces"], diffuse_bounces=params["diffuse_bounces"],
                         pixel_filter=params["pixel_filter"], progress=progress)


def check(scene, params) -> list[str]:
    """Say where the Cycles image means something slightly different from the model."""
    warnings = []
    if float(np.max(scene.background)) > 0:
        grey = all(np.ptp(m.sigma_t) <= 1e-9 * max(float(np.max(m.sigma_t)), 1e-30) for m in scene.media)
        if not grey:
            warnings.append("cycles: the background behind a chromatic medium is composited with the mean "
                            "transmittance (alpha), not per channel")
        if params["single"]:
            warnings.append("cycles --single scatters the world's light once as well (single_reference does not)")
    return warnings


METHOD = MethodSpec(
    name="cycles",
    # operators/scene_to_blender.py does not export emission, other phases or an environment yet:
    # the pipeline says so for scenes that have them (MethodSpec.models)
    models=(),
    summary="Blender Cycles on the CPU (outside referee): unbiased volumetric path tracing",
    render=render,
    check=check,
    parameters=(
        Param("spp", 64, "samples per pixel", min=1, max=1_000_000, cost=+1),
        Param("single", False, "one scattering event per path (volume bounces 0)"),
        Param("seed", 0, "Cycles' random seed", min=0, max=2**31 - 1),
        Param("volume_bounces", 128, "most volume bounces (multiple scattering)", min=0, max=1024, cost=+1),
        Param("diffuse_bounces", 16, "bounces off opaque meshes (the path tracer bounces off them too)",
              min=0, max=1024, cost=+1),
        Param("pixel_filter", "center", "every sample at the pixel centre (as the project's methods), or the "
              "pixel's area", choices=("center", "box")),
    ),
    role="multiple",
    is_reference=True,
    stochastic=True,
    sweep=tuple({"spp": s} for s in (4, 16, 64, 256)),
)
