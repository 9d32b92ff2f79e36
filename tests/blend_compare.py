"""The extension against Cycles on the same Blender scene (helpers for the tests).

``agreement(bl_scene)`` reads the scene with ``scene_from_blender``, renders it with
``raymarch`` (numpy, fine steps) and renders the Blender scene itself with Cycles
(``operators/cycles_blend.py``: one scattering event, pixel centres, two seeds). The noise of
the two-seed mean is removed in quadrature, as tests/test_cycles.py does:

    excess = sqrt(max(0, rel_rmse(mean, raymarch)^2 - noise^2)),
    noise = rel_rmse(seed 0, seed 1) / 2,

over the pixels the medium covers (raymarch alpha > 1e-3), and ratio = mean Cycles
luminance / mean raymarch luminance over those pixels.
"""

from __future__ import annotations

import json
import time

import numpy as np

RAYMARCH = {"steps": 384, "light_steps": 64}


#: fine settings of the other methods compared with Cycles
FINE = {"raymarch": RAYMARCH, "absorption": {"steps": 384}}


def extension_image(bl_scene, params=None, method: str = "raymarch"):
    import bpy
    from participating_media.operators import pipeline
    from participating_media.operators.scene_from_blender import scene_from_blender

    scene, warnings = scene_from_blender(bl_scene, bpy.context.evaluated_depsgraph_get(), world_lighting=True)
    result = pipeline.render(scene, method, "cpu", {**FINE[method], **(params or {})})
    return result.image, scene, warnings + list(result.warnings)


def agreement(bl_scene, spp: int = 1024, label: str = "", params=None) -> dict:
    return agreements(bl_scene, spp, label, params)[0]


def agreements(bl_scene, spp: int = 1024, label: str = "", params=None, methods=("raymarch",)) -> list[dict]:
    """One dict per method (``method`` among them), against one pair of Cycles renders."""
    from participating_media.operators.cycles_blend import render_blender_scene

    shots = None
    outs = []
    for method in methods:
        t = time.perf_counter()
        ours, scene, warnings = extension_image(bl_scene, params, method)
        t_ours = time.perf_counter() - t
        if shots is None:
            t = time.perf_counter()
            # Cycles' transparent film composited over the world the extension sees behind
            # (per pixel for an environment image; exact for grey media, whose alpha is T)
            behind = scene.background if scene.environment is None else \
                scene.background_radiance(scene.camera.rays()[1]).astype(np.float32)
            shots = [render_blender_scene(bl_scene, spp=spp, seed=s, single=True, background=behind)
                     for s in (0, 1)]
            t_cycles = (time.perf_counter() - t) / 2
        outs.append(_compare(ours, shots, scene, warnings, f"{label} {method}".strip(), t_ours, t_cycles, spp))
        outs[-1]["method"] = method
    return outs


def _compare(ours, shots, scene, warnings, label, t_ours, t_cycles, spp) -> dict:
    from participating_media.core.evaluation import metrics

    mask = metrics.medium_mask(ours)
    mean = 0.5 * (shots[0] + shots[1])
    err = metrics.rel_rmse(mean, ours, mask)
    noise = metrics.rel_rmse(shots[0], shots[1], mask) / 2.0
    excess = float(np.sqrt(max(0.0, err**2 - noise**2)))
    lum = metrics.LUMA
    ratio = float((mean[mask, :3] @ lum).mean() / max((ours[mask, :3] @ lum).mean(), 1e-30))
    alpha_ratio = float(mean[mask, 3].mean() / max(ours[mask, 3].mean(), 1e-30))
    out = {"case": label, "pixels": int(mask.sum()), "rel_rmse": err, "noise_cycles": noise, "excess": excess,
           "ratio_of_means": ratio, "alpha_ratio": alpha_ratio, "media": len(scene.media),
           "seconds_raymarch": t_ours, "seconds_cycles_per_seed": t_cycles, "cycles_spp": 2 * spp,
           "warnings": warnings}
    print("\nblend-agreement", json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in out.items()}))
    return out
