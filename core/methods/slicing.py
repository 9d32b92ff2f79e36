"""``slicing``: view-aligned texture slicing (GPU Gems 1, ch. 39; methods.md, 2).

``slices`` planes perpendicular to the camera's forward axis f cut the media's bounding box
(core/numerics/slices.py: 3-6 vertex polygons at depths z_k = z_min + (k + 1/2) d, clipped
below at the near depth). Pixel p's ray (unit direction r, from the eye e) meets slice k at

    x_k = e + t_k r,   t_k = z_k / (r . f),

and crosses D = d / (r . f) metres of medium between two slices. Each slice sample has the
per-channel opacity and premultiplied source (energy-conserving, as raymarch's step)

    a_k = 1 - exp(-sigma_t(x_k) D)                 (opacity correction on: a0 at d0 raised to D / d0)
    a_k = 1 - exp(-sigma_t(x_k) d0)                (correction off: the opacity authored for d0)
    s_k = S(x_k) (1 - exp(-sigma_t D)) / sigma_t   (single scattering; S as raymarch's
                                                    in_scattering, a light march per sample)
    s_k = a_k                                       (emission-absorption: L = 1 - T)

with d0 = |hi - lo| / slices, the spacing of a view along the box diagonal. The slices are
composited back to front with "over", per channel:

    C <- C (1 - a_k) + s_k,   T <- T (1 - a_k),

and the image is C + T B, B the background or the diffusely lit opaque surface behind
(raymarch's surface_radiance); slices at or behind the first opaque hit are not drawn
(clipped by the surfaces' depth), nor those outside [clip_start, clip_end].

gpu_shaders/slicing.py rasterises the same polygons back to front into float targets
(a MULTIPLY then an ADD blend per slice, so the "over" is per channel) with the same
samples; this core composites the same slices in the same order.
"""

from __future__ import annotations

import numpy as np

from ..numerics import slices
from ..numerics.marching import report, resolution_warnings, surface_hit
from .contract import MethodSpec, Param, StabilityCase
from .raymarch import in_scattering, step_weight, surface_radiance

SLICES = Param("slices", 128, "number of view-aligned slices through the media box", min=1, max=8192, cost=+1)
LIGHT_STEPS = Param("light_steps", 32, "samples of the light march from each slice sample", min=1, max=100_000,
                    cost=+1)
CORRECTION = Param("opacity_correction", True, "correct each slice's opacity for the spacing the ray crosses, "
                   "a' = 1 - (1 - a)^(D/d0)")
SHADING = Param("shading", "single", "single scattering (light march per sample) or emission-absorption "
                "(L = 1 - T)", choices=("emission", "single"))
PARAMETERS = (SLICES, LIGHT_STEPS, CORRECTION, SHADING)


def forward_axis(cam) -> np.ndarray:
    """The camera's unit viewing direction f (Blender: local -Z)."""
    f = -cam.to_world[:3, 2]
    return f / np.linalg.norm(f)


def near_depth(scene) -> float:
    """The depth (metres along f) below which no slice is placed: the camera's clip start,
    at least 1e-4 of the media box's diagonal (a camera inside the medium)."""
    lo, hi = scene.bounds()
    return max(float(scene.camera.clip_start), 1e-4 * float(np.linalg.norm(hi - lo)))


def reference_spacing(scene, count: int) -> float:
    """d0 = |hi - lo| / count (metres): the spacing the uncorrected opacities are authored for."""
    lo, hi = scene.bounds()
    return float(np.linalg.norm(hi - lo)) / count


def view_slices(scene, count: int):
    """(z (n,), d): the view slices' depths along the camera's forward axis and spacing."""
    lo, hi = scene.bounds()
    cam = scene.camera
    return slices.slice_depths(lo, hi, forward_axis(cam), cam.position, count, near_depth(scene))


def behind_radiance(scene, o, d, light_steps: int):
    """(B (N, 3), t_hit (N,)): the radiance behind the medium along rays (N, 3) (the
    background, or the opaque surface hit, diffusely lit through the medium) and the first
    opaque hit's distance (inf on a miss)."""
    t_hit, normal, albedo = surface_hit(scene, o, d)
    behind = np.broadcast_to(scene.background, o.shape).copy()
    hit = np.isfinite(t_hit)
    if hit.any():
        p = o[hit] + t_hit[hit, None] * d[hit]
        behind[hit] = surface_radiance(scene, p, normal[hit], albedo[hit], light_steps, np.full(hit.sum(), 0.5))
    return behind, t_hit


def slice_sample(scene, x, r, step, params):
    """(a (K, 3), s (K, 3)): opacity and premultiplied source of slice samples at points x
    (K, 3) seen along r (K, 3), ``step`` (K,) the length the opacity is taken over."""
    dens = np.stack([m.density.sample(x) for m in scene.media])
    sig_t = np.zeros(x.shape)
    for m, med in enumerate(scene.media):
        sig_t += dens[m][:, None] * med.sigma_t
    a = -np.expm1(-sig_t * step[:, None])
    if params["shading"] == "emission":
        return a, a
    s = np.zeros(x.shape)
    lit = dens.sum(axis=0) > 0
    if lit.any() and scene.lights:
        S = in_scattering(scene, x[lit], r[lit], dens[:, lit], int(params["light_steps"]), np.full(lit.sum(), 0.5))
        s[lit] = S * step_weight(sig_t[lit], step[lit, None])
    return a, s


def render(scene, params, progress=None):
    cam = scene.camera
    o, r = (v.reshape(-1, 3) for v in cam.rays())
    behind, t_hit = behind_radiance(scene, o, r, int(params["light_steps"]))
    lo, hi = scene.bounds()
    f, eye = forward_axis(cam), cam.position
    z, spacing = view_slices(scene, int(params["slices"]))
    d0 = reference_spacing(scene, int(params["slices"]))
    cos_r = r @ f
    C = np.zeros(o.shape)
    T = np.ones(o.shape)
    for n, k in enumerate(range(len(z) - 1, -1, -1)):  # back to front
        t = z[k] / cos_r
        ok = (t >= cam.clip_start) & (t <= cam.clip_end) & (t < t_hit)
        x = eye + t[:, None] * r
        ok &= np.all((x >= lo) & (x <= hi), axis=-1)
        idx = np.flatnonzero(ok)
        if idx.size:
            step = spacing / cos_r[idx] if params["opacity_correction"] else np.full(idx.size, d0)
            a, s = slice_sample(scene, x[idx], r[idx], step, params)
            C[idx] = C[idx] * (1.0 - a) + s
            T[idx] *= 1.0 - a
        report(progress, (n + 1) / max(1, len(z)))
    img = np.empty((cam.height, cam.width, 4), np.float32)
    img[..., :3] = (C + T * behind).reshape(cam.height, cam.width, 3)
    img[..., 3] = (1.0 - T.mean(axis=-1)).reshape(cam.height, cam.width)
    return img, {"slice_spacing": spacing, "slices_drawn": len(z)}


def thin_medium_warning(scene, spacing: float, count: int, method: str) -> list[str]:
    """A medium thinner than two slice spacings along every axis is sampled by at most a
    slice or two: it flickers in and out as the view moves."""
    for m in scene.media:
        sup = m.density.support() or m.density.bounds()
        thick = float(np.min(np.asarray(sup[1]) - np.asarray(sup[0])))
        if spacing > 0 and thick < 2.0 * spacing:
            return [(f"{method}: a medium {thick:.3g} m thin is crossed by fewer than two of the {count} slices "
                    f"(spacing {spacing:.3g} m): it is under-sampled, use more slices")]
    return []


#: fewest slices claimed (stability sweep on smoke at 16 px: 6.0% from single_reference at 8, 0.23% at 32)
MIN_SLICES = 16


def check(scene, params):
    count = int(params["slices"])
    _, spacing = view_slices(scene, count)
    warnings = [w.replace("steps", "slices") for w in resolution_warnings(scene, count, "slices", MIN_SLICES)]
    warnings += thin_medium_warning(scene, spacing, count, "slicing")
    if not params["opacity_correction"]:
        warnings.append("slicing: opacity correction is off: the image depends on the view's slice spacing")
    if scene.meshes:
        warnings.append(f"slicing ignores shadows of opaque meshes on light rays ({len(scene.meshes)} mesh(es))")
    if not scene.lights and params["shading"] == "single":
        warnings.append("the scene has no lights: only the attenuated background is drawn")
    return warnings


def stability_cases(method: str = "slicing"):
    """Slice counts 8 to 512 on smoke, the camera inside a fog box, a medium thinner than the
    slice spacing (every one marked as check() judges it)."""
    from ..model import builtin_scenes
    from ..model.camera import Camera
    from ..model.media import BoxDensity, Medium
    from ..model.scene import Scene
    from . import get

    spec = get(method)
    base = builtin_scenes.build("smoke", 24, 24)
    cases = []

    def claimed(scene, p):
        return not spec.check(scene, spec.params(p))

    for n in (8, 32, 128, 512):
        p = {"slices": n}
        cases.insert(0 if n == 128 else len(cases), StabilityCase(f"slices={n}", base, p, claimed(base, p)))
    fog = Medium(BoxDensity(np.array([-2.0, -2.0, -1.0]), np.array([2.0, 2.0, 1.0])), sigma_s=0.4, sigma_a=0.1)
    inside = Scene(Camera.look_at((0.0, -0.5, 0.0), (0.0, 2.0, 0.0), np.radians(60), 24, 24), base.lights,
                   (fog,), name="camera inside fog")
    cases.append(StabilityCase("camera inside the medium", inside, {"slices": 128}, claimed(inside, {"slices": 128})))
    # a 4 cm slab facing the camera: thin along the view, where the slices are spaced
    thin = Medium(BoxDensity(np.array([-1.0, -0.02, 0.0]), np.array([1.0, 0.02, 2.0])), sigma_s=10.0, sigma_a=1.0)
    haze = Medium(BoxDensity(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 2.0])), sigma_s=0.05, sigma_a=0.01)
    thin_scene = Scene(base.camera, base.lights, (thin, haze), name="thin slab in a faint haze")
    for n in (32, 512):
        cases.append(StabilityCase(f"very thin medium (4 cm), slices={n}", thin_scene, {"slices": n},
                                   claimed(thin_scene, {"slices": n})))
    return cases


METHOD = MethodSpec(
    name="slicing",
    summary="View-aligned slicing: box-clipped planes composited back to front, opacity corrected",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="single",
    previewable=False,
    reference="single_reference",
    sweep=tuple({"slices": n, "light_steps": m} for n, m in ((16, 4), (32, 8), (64, 16), (128, 16), (256, 32),
                                                            (512, 64))),
    stability=stability_cases,
    gpu_tolerance=0.01,
)
