"""``billboards``: a medium drawn as camera-facing billboards with soft particles.

The media's tight box is cut into cubic cells of side h (``cells`` along its longest
axis). Each cell whose mean extinction is not zero becomes one billboard at its centre:
a camera-facing quad of half-size h carrying the tent sprite (1 - |u|)(1 - |v|)
(core/numerics/billboards.py tent_sprite) and the optical depth

    tau_k = mean_c(sigma_t,c(x_k)) h        (sigma_t averaged over 2x2x2 points of the cell)

so that a pixel's alpha is 1 - exp(-sum_k tau_k w_k): the tents of a lattice add up to 1
over a plane, hence sum_k tau_k w_k is on average the optical depth of the camera ray
(exact for rays along a lattice axis; other directions ripple around it). Each billboard
emits the single-scattering source of its cell, self-shadowed by its own optical depth
toward each light (``light_steps`` midpoint samples from its centre to the media's box):

    J_k = albedo sum_l E_l exp(-tau_l(x_k)) p(cos theta_l),   rgb_k = J_k a_k

with p the HG phase (cos theta_l = to_light . view direction, as raymarch). The billboards
are drawn back to front over the opaque scene with the soft-particle fade (``soft``) against
its linear depth; behind them is the world's radiance or a diffusely lit surface
(albedo / pi sum_l E_l max(n . l, 0), unshadowed). Grey alpha: a coloured extinction
keeps its mean.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..numerics import billboards as splatting
from ..numerics.marching import light_segment, optical_depth, surface_hit, tight_bounds
from ..numerics.particle_fit import cell_means
from .contract import MethodSpec, Param, StabilityCase

SPRITE = splatting.tent_sprite(32)
#: billboards above which the numpy core is refused (the GPU draws them; the numpy loop
#: would take minutes)
MAX_BILLBOARDS = 2_000_000


def lattice(scene, cells: int):
    """(centres (n, 3), cell side h) of the occupied cells: a cube lattice over the tight
    box, ``cells`` along its longest axis."""
    lo, hi = tight_bounds(scene)
    ext = np.maximum(hi - lo, 0.0)
    h = float(ext.max()) / cells if ext.max() > 0 else 0.0
    if h <= 0:
        return np.zeros((0, 3)), 0.0
    counts = np.maximum(np.ceil(ext / h - 1e-9).astype(int), 1)
    if int(np.prod(counts)) > MAX_BILLBOARDS:
        raise InputError(f"billboards.cells={cells} makes {int(np.prod(counts))} cells, over {MAX_BILLBOARDS}")
    axes = [lo[i] + (np.arange(counts[i]) + 0.5) * h for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return g, h


def prepare(scene, params, progress=None):
    """The camera-independent billboards: centres, half-sizes, tau, albedo and the light
    terms sum_l E_l exp(-tau_l) per light (the phase is applied per view)."""
    cells, steps = int(params["cells"]), int(params["light_steps"])
    centres, h = lattice(scene, cells)
    sig_t, sig_s = cell_means(scene, centres, h, sub=2)
    keep = sig_t.mean(axis=1) > 0
    centres, sig_t, sig_s = centres[keep], sig_t[keep], sig_s[keep]
    tau = sig_t.mean(axis=1) * h
    with np.errstate(invalid="ignore", divide="ignore"):
        albedo = np.where(sig_t > 0, sig_s / sig_t, 0.0)
    lights = []
    for light in scene.lights:
        to_light, _, e, ta, tb = light_segment(scene, centres, light)
        tl = optical_depth(scene.extinction, centres, to_light, ta, np.maximum(tb, ta), steps)
        lights.append((to_light, e * np.exp(-tl)))
    g = scene.media[0].g if scene.media else 0.0
    state = {"centres": centres, "h": h, "tau": tau, "albedo": albedo, "lights": lights, "g": float(g)}
    return state, {"billboards": len(centres)}


def billboards_for_view(scene, state) -> splatting.Billboards:
    """The state's billboards facing the scene's camera, coloured for its view."""
    from ..numerics.phase import HenyeyGreenstein

    cam = scene.camera
    c = state["centres"]
    view = c - cam.position
    view /= np.maximum(np.linalg.norm(view, axis=-1, keepdims=True), 1e-12)
    phase = HenyeyGreenstein(state["g"])
    j = np.zeros((len(c), 3))
    for to_light, e in state["lights"]:
        j += e * phase.eval(np.sum(to_light * view, axis=-1))[:, None]
    return splatting.Billboards.facing(cam, c, state["h"], state["albedo"] * j, state["tau"], 0)


def backdrop(scene):
    """(linear view depth (H, W) of the opaque scene, inf where none; radiance (H, W, 3)
    behind the billboards: the world, or a diffuse surface lit without shadows)."""
    cam = scene.camera
    o, d = cam.rays()
    flat_o, flat_d = o.reshape(-1, 3), d.reshape(-1, 3)
    t, normal, albedo = surface_hit(scene, flat_o, flat_d)
    rad = np.broadcast_to(scene.background, flat_d.shape).copy()
    hit = np.isfinite(t)
    if hit.any():
        p = flat_o[hit] + t[hit, None] * flat_d[hit]
        e = np.zeros((int(hit.sum()), 3))
        for light in scene.lights:
            to_light, _, irr = light.incident(p)
            e += irr * np.maximum(np.sum(normal[hit] * to_light, axis=-1), 0.0)[:, None]
        rad[hit] = albedo[hit] / np.pi * e
    depth = splatting.linear_depth(cam, t, flat_d).reshape(cam.height, cam.width)
    return depth, rad.reshape(cam.height, cam.width, 3)


def draw_settings(params) -> dict:
    return {"soft": params["soft"], "scale": float(params["soft_scale"]), "power": float(params["soft_power"]),
            "alpha_mode": "optical_depth"}


def render(scene, params, progress=None, state=None):
    bb = billboards_for_view(scene, state)
    depth, behind = backdrop(scene)
    premult = splatting.splat(scene.camera, bb, SPRITE, depth, progress=progress, **draw_settings(params))
    return splatting.composite(premult, behind), {"billboards": len(bb)}


def check(scene, params):
    warnings = []
    if scene.meshes:
        warnings.append(f"billboards light opaque meshes without shadows and the medium without mesh shadows "
                        f"({len(scene.meshes)} mesh(es))")
    if np.any(scene.background > 0):
        warnings.append("billboards ignore the world's light on the medium (it is only seen behind it)")
    if int(params["cells"]) < 8:
        warnings.append(f"billboards.cells={int(params['cells'])}: under 8 cells the puffs do not resolve the medium")
    if int(params["light_steps"]) < 4:
        warnings.append(f"billboards.light_steps={int(params['light_steps'])}: self-shadowing under-resolved")
    return warnings


def _stability():
    from ..model import builtin_scenes
    from ..model.camera import Camera

    smoke = builtin_scenes.build("smoke", 32, 32)
    inside = smoke.with_resolution(32, 32)
    cam_in = Camera.look_at((0.0, 0.0, 1.0), (0.0, 1.0, 1.0), np.radians(60), 32, 32)
    from dataclasses import replace

    return [
        StabilityCase("smoke, cells=24", smoke, {"cells": 24}),
        StabilityCase("smoke, cells=4", smoke, {"cells": 4}, False),
        StabilityCase("smoke, light_steps=1", smoke, {"light_steps": 1}, False),
        StabilityCase("camera inside the plume", replace(inside, camera=cam_in), {"cells": 24}),
        StabilityCase("shafts (meshes)", builtin_scenes.build("shafts", 32, 24), {}, False),
    ]


METHOD = MethodSpec(
    name="billboards",
    summary="The medium as camera-facing billboards (tent puffs carrying its optical depth), soft particles",
    render=render,
    previewable=True,
    prepare=prepare,
    state_params=("cells", "light_steps"),
    parameters=(
        Param("cells", 24, "billboards along the longest axis of the medium's box (one per occupied cell)",
              min=1, max=256, cost=+1),
        Param("light_steps", 16, "samples of each billboard's optical depth toward a light", min=1, max=4096,
              cost=+1),
        Param("soft", "linear", "soft-particle fade against the opaque scene's depth (none: a hard depth test)",
              choices=splatting.SOFT_MODES),
        Param("soft_scale", 4.0, "soft-particle fade: 1 / the depth gap (m) over which alpha fades in",
              unit="1/m", min=1e-3, max=1e6),
        Param("soft_power", 2.0, "power of Lorach's contrast curve (soft=contrast)", min=0.1, max=16.0),
    ),
    check=check,
    role="single",
    reference="single_reference",
    sweep=({"cells": 12, "light_steps": 8}, {"cells": 24, "light_steps": 16}, {"cells": 48, "light_steps": 32}),
    stability=_stability,
    gpu_tolerance=0.01,
)
