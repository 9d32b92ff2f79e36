"""``absorption``: the emission-absorption image that proves the pipeline.

The medium emits 1 per unit of extinction in every channel and nothing is scattered:

    L = integral_0^s T(0, t) sigma_t(t) dt = 1 - T(0, s),   T = exp(-tau),

so each channel of the image is 1 - T for that channel's sigma_t, and alpha = 1 - mean T.
The camera ray ends at the first opaque surface. The optical depth tau is a midpoint sum
of ``steps`` samples between the medium's entry and exit (core/marching.py), the same
samples the GLSL version takes (gpu_shaders/absorption.glsl).
"""

from __future__ import annotations

import numpy as np

from .marching import optical_depth, report, row_chunks
from .methods import MethodSpec


def transmittance_image(scene, steps: int, progress=None) -> np.ndarray:
    """Per-pixel RGB transmittance (H, W, 3) of the camera rays with ``steps`` samples."""
    cam = scene.camera
    o, d = cam.rays()
    t_hit, _ = scene.opaque_hit(o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    T = np.ones((cam.height, cam.width, 3))
    for rows in row_chunks(cam.height, cam.width, steps):
        tau = optical_depth(scene.extinction, o[rows], d[rows], t0[rows], t1[rows], steps)
        T[rows] = np.exp(-tau)
        report(progress, rows.stop / cam.height)
    return T


def image_from_transmittance(T: np.ndarray) -> np.ndarray:
    img = np.empty(T.shape[:2] + (4,), np.float32)
    img[..., :3] = 1.0 - T
    img[..., 3] = 1.0 - T.mean(axis=-1)
    return img


def render(scene, params, progress=None):
    return image_from_transmittance(transmittance_image(scene, int(params["steps"]), progress))


def check(scene, params):
    if int(params["steps"]) < 1:
        from .errors import MethodRangeError

        raise MethodRangeError("absorption needs at least 1 step")
    return []


METHOD = MethodSpec(
    name="absorption",
    summary="Emission-absorption (L = 1 - T), midpoint ray march",
    render=render,
    defaults={"steps": 128},
    check=check,
    gpu_family="absorption",
    reference="absorption_reference",
)
