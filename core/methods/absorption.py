"""``absorption``: the emission-absorption image that proves the pipeline.

The medium emits 1 per unit of extinction in every channel and nothing is scattered:

    L = integral_0^s T(0, t) sigma_t(t) dt = 1 - T(0, s),   T = exp(-tau),

so each channel of the image is 1 - T for that channel's sigma_t, and alpha = 1 - mean T.
The camera ray ends at the first opaque surface.

When a medium has an emission of its own (core/model/media.py Medium.emission, e.g. an
emissive Principled Volume read from Blender), that emission replaces the unit one and
what lies behind is seen through the medium, as Cycles renders an emitting, absorbing
volume:

    L = sum_i T(0, t_i) e(t_i) (1 - exp(-sigma_t,i dt)) / sigma_t,i + T(0, s) B,

e = sum_m d_m e_m (W/(m^3 sr)), B the background, the energy-conserving step of
``raymarch`` on the same midpoint samples (core/numerics/marching.py emitted). The optical depth tau is a midpoint sum
of ``steps`` samples between the medium's entry and exit (core/numerics/marching.py), the same
samples the GLSL version takes (gpu_shaders/absorption.glsl).
"""

from __future__ import annotations

import numpy as np

from ..numerics.marching import emitted, optical_depth, report, resolution_warnings, row_chunks, sample_distances
from .contract import MethodSpec, Param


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


def emits(scene) -> bool:
    return any(m.emits for m in scene.media)


def emission_image(scene, steps: int, progress=None) -> np.ndarray:
    """((H, W, 4), {"transmittance": T (H, W, 3)}): the media's own emission seen through
    them plus T times the background (the module's second equation), ``steps`` midpoint
    samples per camera ray; T lets the film separate the background (operators/film.py)."""
    from .raymarch import step_weight

    cam = scene.camera
    o, d = cam.rays()
    t_hit, _ = scene.opaque_hit(o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    img = np.zeros((cam.height, cam.width, 4), np.float32)
    trans = np.ones((cam.height, cam.width, 3), np.float32)
    behind = scene.background_radiance(d)
    for rows in row_chunks(cam.height, cam.width, steps * max(1, len(scene.media))):
        t, dt = sample_distances(t0[rows], t1[rows], steps)
        x = o[rows][..., None, :] + t[..., None] * d[rows][..., None, :]
        dens = np.stack([m.density.sample(x) for m in scene.media])
        sig_t = sum(dens[i][..., None] * m.sigma_t for i, m in enumerate(scene.media))
        tau_step = sig_t * dt[..., None, None]
        tau_before = np.cumsum(tau_step, axis=-2) - tau_step
        e = emitted(scene.media, dens)
        L = np.sum(np.exp(-tau_before) * e * step_weight(sig_t, dt[..., None, None]), axis=-2)
        T = np.exp(-tau_step.sum(axis=-2))
        img[rows, :, :3] = L + T * behind[rows]
        img[rows, :, 3] = 1.0 - T.mean(axis=-1)
        trans[rows] = T
        report(progress, rows.stop / cam.height)
    return img, {"transmittance": trans}


def render(scene, params, progress=None):
    if emits(scene):
        return emission_image(scene, int(params["steps"]), progress)
    return image_from_transmittance(transmittance_image(scene, int(params["steps"]), progress))


STEPS = Param("steps", 128, "samples between the medium's entry and exit per camera ray", min=1, max=1_000_000,
              cost=+1)


def check(scene, params):
    return resolution_warnings(scene, int(params["steps"]), exact_when_homogeneous=True)


def stability_cases():
    """Where absorption can break: very few steps on a heterogeneous plume (banding, missed
    features), optical depth up to 100 (T underflows toward 0; L = 1 - T must stay in [0, 1]),
    and steps = 0 (refused)."""
    from ..model.builtin_scenes import smoke
    from ..model.camera import Camera
    from ..model.media import BoxDensity, Medium
    from ..model.scene import Scene
    from .contract import StabilityCase

    plume = smoke(32, 32)
    cases = [StabilityCase(f"smoke, steps={n}", plume, {"steps": n}, not resolution_warnings(plume, n, exact_when_homogeneous=True))
             for n in (1, 2, 4, 8, 32)]
    cam = Camera.look_at((0, 0, 10), (0, 0, 0), np.radians(10), 16, 16, up=(0, 1, 0))
    for tau in (1.0, 10.0, 30.0, 100.0):
        slab = Scene(cam, (), (Medium(BoxDensity((-5, -5, 0), (5, 5, 1)), sigma_s=0.5 * tau, sigma_a=0.5 * tau),),
                     name=f"slab_tau{tau:g}")
        cases.append(StabilityCase(f"slab, optical depth {tau:g}, steps=8", slab, {"steps": 8},
                                   not resolution_warnings(slab, 8, exact_when_homogeneous=True)))
    cases.append(StabilityCase("smoke, steps=0", plume, {"steps": 0}, inside_range=False))
    return cases


METHOD = MethodSpec(
    name="absorption",
    models=('emission', 'phase_functions', 'environment'),
    summary="Emission-absorption (L = 1 - T), midpoint ray march",
    render=render,
    previewable=True,
    parameters=(STEPS,),
    check=check,
    role="emission",
    reference="absorption_reference",
    sweep=tuple({"steps": n} for n in (8, 16, 32, 64, 128, 256, 512)),
    stability=stability_cases,
)
