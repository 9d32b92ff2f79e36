"""``vpl``: instant volume radiosity (methods.md section 5): multiple scattering from virtual
point lights.

The image is raymarch's (core/methods/raymarch.py, called with the same march parameters:
the background, surfaces and single scattering from the lights, alpha) plus the light that
scattered at least twice, gathered from VPLs deposited at every scattering vertex of light
paths traced from the lights (core/numerics/vpl_generation.py: delta tracking, HG sampling,
Russian roulette by the albedo, seeded). Along each camera ray, at ``gather_steps`` midpoint
samples, the sum over VPLs of transmittance x sigma_s x phase x flux / max(r, r_c)^2
(core/numerics/vpl_gather.py: the transmittance from a short march of ``transmittance_steps``
samples; the clamp r_c = ``clamp`` mean free paths at the VPL; the compensation of the clamped
energy assuming a locally homogeneous medium; world-anchored interleaving of interleave^2 VPL
groups with a geometry-aware blur).

The VPLs depend on the scene's media and lights, not on the camera: they are the prepared
state, so views and frames reuse the same set (no flicker when the camera moves).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..numerics import vpl_gather, vpl_generation
from ..numerics.marching import report, row_chunks
from . import raymarch
from .contract import MethodSpec, Param, StabilityCase

VPL_PARAMETERS = (
    Param("vpls", 1024, "virtual point lights to generate (whole light paths are kept, so a few more)",
          min=1, max=10_000_000, cost=+1),
    Param("vpl_seed", 0, "seed of the light paths", min=0, max=2**31 - 1),
    Param("max_depth", 256, "most scattering vertices (VPLs) per light path", min=1, max=100_000),
    Param("gather_steps", 16, "midpoint samples per camera ray that gather the VPLs", min=1, max=100_000,
          cost=+1),
    Param("transmittance_steps", 4, "midpoint samples of the transmittance between a VPL and a gather sample",
          min=1, max=1024, cost=+1),
    Param("clamp", 0.1, "clamp radius of the 1/r^2 term in mean free paths at the VPL (0: off)", min=0.0,
          max=10.0),
    Param("compensate", True, "add back the clamped energy assuming a locally homogeneous medium "
          "(Engelhardt et al. 2012)"),
    Param("interleave", 2, "k: each gather sample sees 1/k^2 of the VPLs (groups anchored to a world lattice)",
          min=1, max=16, cost=-1),
    Param("cell", 0.0, "side of the interleaving lattice's cells (0: the media box diagonal / 48)", unit="m",
          min=0.0),
    Param("blur", True, "geometry-aware blur of the indirect light over the interleaving window (interleave > 1)"),
    Param("isotropic_from", 0, "VPLs at this vertex of their light path or deeper emit isotropically (less "
          "noise in forward-scattering media, biased near the lit edge; 0: off)", min=0, max=100_000),
    Param("indirect_scale", 1, "s: the indirect light is gathered at 1/s of the resolution (each axis) and "
          "upsampled guided by the opacity", min=1, max=8, cost=-1),
)
PARAMETERS = (*raymarch.PARAMETERS, *VPL_PARAMETERS)
GENERATION_PARAMS = ("vpls", "vpl_seed", "max_depth")
#: the largest clamp radius (mean free paths) claimed: beyond it the compensation's locally
#: homogeneous medium no longer holds
MAX_CLAMP = 0.5


def generate(scene, params) -> vpl_generation.VPLSet:
    return vpl_generation.generate(scene, int(params["vpls"]), int(params["vpl_seed"]), int(params["max_depth"]))


def raymarch_params(params) -> dict:
    return {p.name: params[p.name] for p in raymarch.PARAMETERS}


def prepare(scene, params, progress=None):
    """(state, info): the VPL set and raymarch's prepared state (its macro grid)."""
    start = time.perf_counter()
    vpls = generate(scene, params)
    seconds = time.perf_counter() - start
    state = {"vpls": vpls, "raymarch": raymarch.prepare(scene, raymarch_params(params))[0]}
    return state, {"generation_seconds": seconds, "vpl_count": len(vpls), "light_paths": vpls.paths}


def indirect_scene(scene, params):
    """The scene the indirect light is gathered in: its camera at 1/indirect_scale of the
    resolution (vpl_gather.reduced_camera; the scene itself at scale 1)."""
    cam = vpl_gather.reduced_camera(scene.camera, int(params["indirect_scale"]))
    return scene if cam is scene.camera else dataclasses.replace(scene, camera=cam)


def indirect_image(scene, params, vpls, progress=None):
    """(h, w, 3) light scattered twice or more, and (h, w) mean scattering depth (m), at the
    pixels of ``scene``'s camera (indirect_scene's when reduced)."""
    cam = scene.camera
    o, d = cam.rays()
    per_pixel = int(params["gather_steps"]) * max(1, len(vpls)) // max(1, int(params["interleave"]) ** 2)
    L = np.zeros((cam.height, cam.width, 3))
    depth = np.zeros((cam.height, cam.width))
    for rows in row_chunks(cam.height, cam.width, max(1, per_pixel) * int(params["transmittance_steps"])):
        h = rows.stop - rows.start
        li, di = vpl_gather.march_indirect(scene, o[rows].reshape(-1, 3), d[rows].reshape(-1, 3), vpls, params)
        L[rows] = li.reshape(h, cam.width, 3)
        depth[rows] = di.reshape(h, cam.width)
        report(progress, rows.stop / cam.height)
    return L, depth


def finished_indirect(direct, indirect, depth, params, scene, low):
    """(h, w, 3) float32: the indirect light gathered in scene ``low`` (indirect_scene),
    blurred and upsampled to ``scene``'s pixels, as finish adds it to ``direct``."""
    if params["blur"] and int(params["interleave"]) > 1:
        indirect = vpl_gather.geometry_blur(indirect, depth, int(params["interleave"]))
    if low is not scene:
        alpha_low = vpl_gather.opacity(low, int(params["gather_steps"]))
        indirect = vpl_gather.upsample(indirect, alpha_low, low.camera, scene.camera, direct[..., 3])
    return indirect.astype(np.float32)


def finish(direct, indirect, depth, params, vpls, info, scene, low):
    """The image: direct + (blurred) indirect, the indirect gathered in scene ``low``
    (indirect_scene) upsampled to ``scene``'s pixels; info with the VPL counts."""
    img = np.array(direct, np.float32)
    img[..., :3] += finished_indirect(direct, indirect, depth, params, scene, low)
    info = dict(info, vpl_count=len(vpls), light_paths=vpls.paths, truncated_paths=vpls.truncated)
    return img, info


def render(scene, params, progress=None, state=None):
    if state is None:
        state = prepare(scene, params)[0]
    vpls = state["vpls"]
    start = time.perf_counter()
    direct = raymarch.render(scene, raymarch_params(params), None, state["raymarch"])
    t_direct = time.perf_counter() - start
    low = indirect_scene(scene, params)
    indirect, depth = indirect_image(low, params, vpls, progress)
    t_gather = time.perf_counter() - start - t_direct
    return finish(direct, indirect, depth, params, vpls, {"direct_seconds": t_direct, "gather_seconds": t_gather},
                  scene, low)


def batch_seed(vpl_seed: int, k: int) -> int:
    """The light paths' seed of progressive batch k (0-based): batch 0 uses ``vpl_seed``
    itself (so one batch is the plain render), later ones a hash of (vpl_seed, k)."""
    if k == 0:
        return int(vpl_seed)
    return int(np.random.SeedSequence([int(vpl_seed), int(k)]).generate_state(1)[0]) & 0x7FFFFFFF


def progressive(scene, params, batches: int, progress=None):
    """Progressive mode: yields (k, image, info) after batch k = 1..``batches``. Batch k
    draws a fresh VPL set (seed batch_seed(vpl_seed, k - 1)) and gathers it; the image is
    the direct light (raymarch's, computed once) plus the mean of the batches' finished
    indirect light, i.e. the image of k x vpls VPLs. Deterministic for a seed; after one
    batch it equals ``render`` with the same parameters. ``progress`` gets the overall
    fraction (it may raise Cancelled between and inside batches)."""
    from ..errors import InputError

    batches = int(batches)
    if batches < 1:
        raise InputError(f"vpl progressive: batches must be at least 1, got {batches}")
    params = METHOD.params(params)
    start = time.perf_counter()
    direct = raymarch.render(scene, raymarch_params(params), None, raymarch.prepare(scene, raymarch_params(params))[0])
    t_direct = time.perf_counter() - start
    base = np.array(direct, np.float32)
    low = indirect_scene(scene, params)
    total = np.zeros(base.shape[:2] + (3,))
    vpl_count = paths = truncated = 0
    t_gen = t_gather = 0.0
    for k in range(1, batches + 1):
        t0 = time.perf_counter()
        vpls = vpl_generation.generate(scene, int(params["vpls"]), batch_seed(params["vpl_seed"], k - 1),
                                       int(params["max_depth"]))
        t1 = time.perf_counter()
        sub = (lambda f, k=k: report(progress, (k - 1 + f) / batches)) if progress else None
        indirect, depth = indirect_image(low, params, vpls, sub)
        total += finished_indirect(direct, indirect, depth, params, scene, low)
        t_gen, t_gather = t_gen + t1 - t0, t_gather + time.perf_counter() - t1
        vpl_count, paths, truncated = vpl_count + len(vpls), paths + vpls.paths, truncated + vpls.truncated
        img = base.copy()
        img[..., :3] += (total / k).astype(np.float32)
        yield k, img, {"batch": k, "batches": batches, "vpl_count": vpl_count, "light_paths": paths,
                       "truncated_paths": truncated, "direct_seconds": t_direct, "generation_seconds": t_gen,
                       "gather_seconds": t_gather}


def check(scene, params):
    warnings = raymarch.check(scene, raymarch_params(params))
    if scene.meshes:
        warnings.append("vpl: opaque meshes end light paths (no VPLs on surfaces) and do not shadow the gather")
    if float(params["clamp"]) == 0.0:
        warnings.append("vpl: clamp=0 leaves the 1/r^2 singularity: splotches near VPLs (claimed from "
                        f"up to {MAX_CLAMP:g} mean free paths)")
    elif float(params["clamp"]) > MAX_CLAMP:
        # smoke 24x24, 4096 VPLs against the path tracer, before the homogeneity factor: compensated
        # 1.0 mfp +14% bright, 2.0 +53%; with it (1024 VPLs, 8 seeds), 2.0 mfp is 0.73x the unclamped image
        warnings.append(f"vpl: clamp={params['clamp']:g} mean free paths is beyond the claimed {MAX_CLAMP:g}: "
                        + ("the compensation's locally homogeneous medium no longer holds (too dark where the "
                           "medium varies within the clamp radius)"
                           if params["compensate"] else "the clamp darkens the image"))
    n = int(params["isotropic_from"])
    if n > 0 and scene.media:
        g = max(abs(float(m.phase.g)) for m in scene.media)
        early = 1.0 / max(1.0 - g, 1e-6)  # scatterings until a path forgets its direction
        if n < early:
            # cloud 24x24, 4096 VPLs: n = 3 made the image 1.30x the path tracer's (n = 8: 1.04x)
            warnings.append(f"vpl: isotropic_from={n} is before the ~{early:.0f} scatterings (1 / (1 - g), "
                            f"g {g:g}) after which the light's direction is spread: too bright or dark")
    if int(params["vpls"]) < 64:
        warnings.append(f"vpl: {params['vpls']} VPLs are too few for a smooth image (claimed from 64)")
    if not scene.lights:
        warnings.append("vpl: the scene has no lights: no VPLs")
    return warnings


def _stability():
    from ..model import builtin_scenes
    from ..model.lights import PointLight
    from ..model.scene import Scene

    cases = []
    small = builtin_scenes.build("smoke", 16, 16)
    for n in (1, 10, 100, 1000, 100_000):
        cases.append(StabilityCase(f"vpls={n}", small, {"vpls": n, "gather_steps": 8, "transmittance_steps": 2,
                                                        "steps": 16, "light_steps": 4}, n >= 64))
    for c in (0.0, 0.01, 0.3, 1.0, 2.0):
        cases.append(StabilityCase(f"clamp={c:g} mfp", small, {"clamp": c, "vpls": 256, "gather_steps": 8,
                                                               "steps": 16, "light_steps": 4}, 0 < c <= MAX_CLAMP))
    from ..model.media import BoxDensity, Medium

    lo, hi = np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0])
    for a in (0.0, 0.5, 0.9, 0.999):  # optical depth 5 across a 1 m box
        med = Medium(BoxDensity(lo, hi), sigma_s=5.0 * a, sigma_a=5.0 * (1 - a), g=0.3)
        sc = Scene(small.camera, small.lights, (med,), name=f"box albedo {a}")
        cases.append(StabilityCase(f"albedo={a:g}", sc, {"vpls": 256, "gather_steps": 8, "steps": 16,
                                                         "light_steps": 4}))
    cloud = builtin_scenes.build("cloud", 16, 16)
    lo, hi = cloud.bounds()
    inside = Scene(cloud.camera, (PointLight(0.5 * (lo + hi), (5.0, 5.0, 5.0)),), cloud.media,
                   name="point light inside the cloud")
    cases.append(StabilityCase("point light inside a dense cloud", inside,
                               {"vpls": 512, "gather_steps": 16, "steps": 32, "light_steps": 16}))
    return cases


METHOD = MethodSpec(
    name="vpl",
    summary="Multiple scattering: instant volume radiosity with virtual point lights (clamped, compensated)",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="multiple",
    stochastic=True,
    reference="reference",
    prepare=prepare,
    state_params=("skip", *GENERATION_PARAMS),
    needs_lights=False,
    gpu_tolerance=0.01,
    sweep=tuple({"vpls": n, "gather_steps": g, "steps": 64, "light_steps": 16} for n, g in
                ((256, 16), (1024, 16), (4096, 32), (16384, 32))),
    stability=_stability,
)
