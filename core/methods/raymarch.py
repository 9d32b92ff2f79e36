"""``raymarch``: single scattering by ray marching with light marching (methods.md, 1).

Along each camera ray, between the media's entry t0 and exit t1 (clipped by the first
opaque surface), ``steps`` samples sit at t_i = t0 + (i + u) dt, dt = (t1 - t0) / steps,
with u the pixel's offset (core/numerics/noise.py pixel_offsets: the midpoint 0.5, white noise,
blue noise or interleaved gradient noise). At each sample x the in-scattered radiance is

    S(x) = sum_m d_m(x) sigma_s,m sum_l p_m(cos theta_l) E_l(x) T_l(x)     (W/(m^3 sr))

with p_m the HG phase of medium m (core/numerics/phase.py, cos theta_l = dot(to_light, d)), E_l the
light's irradiance before attenuation (core/model/lights.py incident) and T_l the transmittance
toward the light: a midpoint sum of ``light_steps`` samples on the part of the light ray
inside the media box, up to the light (point, spot) or the box exit (sun), with the same
offset u. The energy-conserving step (Hillaire 2015) accumulates

    L += T S (1 - exp(-sigma_t dt)) / sigma_t,    T *= exp(-sigma_t dt)

per RGB channel (the factor tends to dt as sigma_t dt -> 0), S including the media's
emission sum_m d_m(x) e_m (core/numerics/marching.py emitted; Cycles' volume emission).
Behind the medium: the background radiance (Scene.background_radiance: the constant, or the
environment image along the ray), or an opaque surface shaded diffusely, albedo / pi sum_l E_l
max(0, n . l) T_l (light-marched like a volume sample; the world background does not light
surfaces or the medium), both times the camera ray's T.

Point and spot lights (``light_sampling``): evenly spaced samples miss the 1/r^2 peak of
the in-scattered light where a ray passes close to a light (fog_point at 128x96, 128/16
steps: 21.6% from single_reference). With ``equiangular`` (``auto``: for the point and spot
lights inside the media box, the default) such a light's term is not taken from the
evenly spaced samples but from ``steps`` samples of its own placed by angle around the
light (core/numerics/equiangular.py, Kulla and Fajardo 2012; the same pixel offset u),

    L_l = sum_k T(0, t_k) S_l(t_k) w_k,

with T(0, t_k) from the midpoint rule on the gaps between those samples, sub-divided to
the evenly spaced step where they are sparse (exact in homogeneous media); the evenly spaced samples keep the camera ray's T (what is seen
behind the medium) and the other lights. (fog_point, 128x96, 128/16: 0.04%.)

Early termination: the march stops before a sample where max_c T < ``threshold``; T
then stays as it was, so the background still shows through at that T.
Empty-space skipping (``skip``): samples whose macro-grid cell (core/numerics/macrogrid.py) bounds
sigma_t by exactly 0 are not evaluated; their density is 0, so the image is unchanged.
Opaque meshes do not shadow light rays (check() says so on a scene with meshes).

gpu_shaders/raymarch.glsl runs the same samples in float32 (one shader variant per list of
media kinds; long marches split into passes because llvmpipe ends loops after about 65535
iterations per invocation).
"""

from __future__ import annotations

import numpy as np

from ..numerics import equiangular, macrogrid, noise
from ..numerics.marching import (
    CHUNK_SAMPLES,
    emitted,
    light_segment,
    march_camera,
    resolution_warnings,
    sample_distances,
    surface_hit,
)
from .contract import MethodSpec, Param, StabilityCase

STEPS = Param("steps", 128, "samples between the medium's entry and exit per camera ray", min=1, max=1_000_000,
              cost=+1)
LIGHT_STEPS = Param("light_steps", 16, "samples along each light ray inside the media box", min=1, max=100_000,
                    cost=+1)
OFFSET = Param("offset", "midpoint", "sample offset within each step: midpoint, white noise, blue noise or "
               "interleaved gradient noise", choices=noise.OFFSET_MODES)
SEED = Param("seed", 0, "seed of the white-noise offsets", min=0, max=2**24 - 1)
THRESHOLD = Param("threshold", 1e-3, "early termination: stop once the camera ray's transmittance is below this",
                  min=0.0, max=0.999999, cost=-1)
#: what every camera march takes (shadowmap, dsm and tfm march the same samples)
MARCH_PARAMETERS = (STEPS, LIGHT_STEPS, OFFSET, SEED, THRESHOLD)
PARAMETERS = (
    *MARCH_PARAMETERS,
    Param("skip", True, "skip samples in macro-grid cells that hold no medium (exact)"),
    Param("light_sampling", "auto", "in-scattering of point and spot lights: 'equiangular' places `steps` "
          "samples per light by angle (Kulla and Fajardo 2012), 'even' uses the evenly spaced samples, "
          "'auto' is equiangular for the lights inside the media box", choices=equiangular.MODES),
)


def step_weight(sigma_t: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """(1 - exp(-sigma_t dt)) / sigma_t (m), -> dt as sigma_t -> 0 (Hillaire 2015)."""
    x = sigma_t * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(x > 1e-8, -np.expm1(-x) / np.where(x > 0, sigma_t, 1.0), dt * (1.0 - 0.5 * x))
    return w


def light_transmittance(scene, x: np.ndarray, light, light_steps: int, off: np.ndarray):
    """For points x (K, 3): (to_light (K, 3), E (K, 3) W/m^2, T_l (K, 3)), the light march
    of ``light_steps`` midpoint-offset samples on the light ray's part inside the media box."""
    to_light, _, e, ta, tb = light_segment(scene, x, light)
    tau = np.zeros(x.shape)
    per = max(1, CHUNK_SAMPLES // max(1, light_steps))
    for a in range(0, len(x), per):
        s = slice(a, a + per)
        t, dt = sample_distances(ta[s], np.maximum(tb[s], ta[s]), light_steps, off[s])
        p = x[s, None, :] + t[..., None] * to_light[s, None, :]
        tau[s] = scene.extinction(p).sum(axis=-2) * dt[:, None]
    return to_light, e, np.exp(-tau)


def in_scattering(scene, x, d, dens, light_steps, off, lights=None):
    """S (K, 3) at points x (K, 3) seen along unit directions d (K, 3); dens (M, K) the
    media's densities at x; from ``lights`` (default: all the scene's)."""
    s = np.zeros(x.shape)
    for light in scene.lights if lights is None else lights:
        to_light, e, tl = light_transmittance(scene, x, light, light_steps, off)
        cos = np.sum(to_light * d, axis=-1)
        coef = np.zeros(x.shape)
        for m, med in enumerate(scene.media):
            coef += (dens[m] * med.phase.eval(cos))[:, None] * med.sigma_s
        s += coef * e * tl
    return s


def surface_radiance(scene, p, normal, albedo, light_steps, off):
    """Diffuse radiance (K, 3) leaving surface points p toward the camera."""
    out = np.zeros(p.shape)
    for light in scene.lights:
        to_light, e, tl = light_transmittance(scene, p, light, light_steps, off)
        cos = np.maximum(np.sum(normal * to_light, axis=-1), 0.0)
        out += albedo / np.pi * e * tl * cos[:, None]
    return out


def march_rays(scene, o, d, off, params, macro=None):
    """Radiance (N, 3) and transmittance (N, 3) of rays (N, 3) with offsets off (N,)."""
    steps, light_steps = int(params["steps"]), int(params["light_steps"])
    thr = float(params["threshold"])
    t_hit, normal, albedo = surface_hit(scene, o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    t, dt = sample_distances(t0, t1, steps, off)
    x = o[:, None, :] + t[..., None] * d[:, None, :]
    live = np.broadcast_to((t1 > t0)[:, None], t.shape)
    if macro is not None:
        live = live & macro.occupied(x)
    dens = np.zeros((len(scene.media),) + t.shape)
    sig_t = np.zeros(t.shape + (3,))
    for m, med in enumerate(scene.media):
        if live.any():
            dens[m][live] = med.density.sample(x[live])
        sig_t += dens[m][..., None] * med.sigma_t
    tau_step = sig_t * dt[:, None, None]
    tau_before = np.cumsum(tau_step, axis=1) - tau_step
    T_before = np.exp(-tau_before)
    run = T_before.max(axis=-1) >= thr  # monotone along the ray: the march stops at the first False
    T = np.exp(-np.sum(np.where(run[..., None], tau_step, 0.0), axis=1))
    L = np.zeros(o.shape)
    equi = equiangular.equiangular_lights(scene, params["light_sampling"])
    # media that scatter nothing (emitting, absorbing ones) need no light marches
    if not any(np.any(med.sigma_s > 0) for med in scene.media):
        equi = [False] * len(scene.lights)
        even_lights = []
    else:
        even_lights = [light for light, e in zip(scene.lights, equi) if not e]
    scat = run & live & (dens.sum(axis=0) > 0)
    emission = emitted(scene.media, dens)
    if scat.any() and (even_lights or emission is not None):
        ri, si = np.nonzero(scat)
        S = in_scattering(scene, x[ri, si], d[ri], dens[:, ri, si], light_steps, off[ri], even_lights)
        if emission is not None:
            S = S + emission[ri, si]
        contrib = np.zeros(t.shape + (3,))
        contrib[ri, si] = T_before[ri, si] * S * step_weight(sig_t[ri, si], dt[ri][:, None])
        L = contrib.sum(axis=1)
    for light, e in zip(scene.lights, equi):
        if e:
            L = L + equiangular_in_scattering(scene, o, d, t0, t1, off, light, steps, light_steps, thr)
    behind = scene.background_radiance(d)  # the world seen behind: constant, or an environment image
    hit = np.isfinite(t_hit)
    if hit.any():
        p = o[hit] + t_hit[hit, None] * d[hit]
        behind[hit] = surface_radiance(scene, p, normal[hit], albedo[hit], light_steps, off[hit])
    return L + T * behind, T


def equiangular_in_scattering(scene, o, d, t0, t1, off, light, steps, light_steps, thr):
    """Radiance (N, 3) scattered from one point or spot light into rays (N, 3) on
    [t0, t1], from ``steps`` equiangular samples (core/numerics/equiangular.py):

        sum_k T(0, t_k) S_l(t_k) w_k,   T from the midpoint rule on the gaps between samples,

    the sum stopping (as the march does) before the first sample with max_c T < thr."""
    live = t1 > t0
    L = np.zeros(o.shape)
    if not live.any():
        return L
    oo, dd, a, b, u = o[live], d[live], t0[live], t1[live], off[live]
    t, w = equiangular.samples(oo, dd, a, b, light.position, steps, u)
    T = np.exp(-equiangular.gap_optical_depth(scene.extinction, oo, dd, a, b, t))
    x = oo[:, None, :] + t[..., None] * dd[:, None, :]
    dens = np.stack([med.density.sample(x) for med in scene.media])
    scat = (T.max(axis=-1) >= thr) & (dens.sum(axis=0) > 0)
    if scat.any():
        ri, si = np.nonzero(scat)
        S = in_scattering(scene, x[ri, si], dd[ri], dens[:, ri, si], light_steps, u[ri], [light])
        contrib = np.zeros(t.shape + (3,))
        contrib[ri, si] = T[ri, si] * S * w[ri, si][:, None]
        L[live] = contrib.sum(axis=1)
    return L


def prepare(scene, params, progress=None):
    """(state, info): the macro grid of the media for empty-space skipping (None without
    ``skip``). It depends on the media only, not on the camera."""
    return (macrogrid.build(scene) if params["skip"] else None), {}


def render(scene, params, progress=None, state=None):
    per_pixel = int(params["steps"]) * (1 + len(scene.lights))
    return march_camera(scene.camera, params, per_pixel,
                        lambda o, d, off: march_rays(scene, o, d, off, params, state), progress)


def mesh_shadow_warning(scene, method: str) -> list[str]:
    if scene.meshes:
        return [f"{method} ignores shadows of opaque meshes on light rays "
                f"({len(scene.meshes)} mesh(es) in the scene light the medium as if absent)"]
    return []


def check(scene, params):
    warnings = mesh_shadow_warning(scene, "raymarch")
    warnings += resolution_warnings(scene, int(params["steps"]))
    if scene.lights:
        warnings += light_resolution_warnings(scene, int(params["light_steps"]))
    if any(m.emits for m in scene.media) and any(np.any(m.sigma_s > 0) for m in scene.media):
        warnings.append("the media emit and scatter: their own emitted light scattered by the media (the glow "
                        "a fire casts into its smoke) is not modelled, only lights are")
    if not scene.lights:
        warnings.append("the scene has no lights: only the attenuated background"
                        + (" and the media's emission are" if any(m.emits for m in scene.media) else " is")
                        + " drawn")
    return warnings


def light_resolution_warnings(scene, light_steps: int) -> list[str]:
    """Light rays start inside the media (about half the box on average), and through a
    constant box the midpoint transmittance is exact."""
    return resolution_warnings(scene, light_steps, "light_steps", min_steps=2, path_fraction=0.5,
                               exact_when_homogeneous=True)


def _resolved(scene, params) -> bool:
    """Whether check() raises no resolution warning: the range raymarch claims."""
    return not (resolution_warnings(scene, params["steps"]) or light_resolution_warnings(scene, params["light_steps"]))


def _stability():
    from ..model import builtin_scenes
    from ..model.media import BoxDensity, Medium
    from ..model.scene import Scene

    base = builtin_scenes.build("smoke", 24, 24)
    cases = [StabilityCase(f"steps={n}, light_steps={m}", base, {"steps": n, "light_steps": m},
                           _resolved(base, {"steps": n, "light_steps": m}))
             for n, m in ((1, 1), (2, 1), (4, 2), (16, 4))]
    lo, hi = np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 2.0])
    for tau in (1.0, 10.0, 100.0):
        # optical depth tau across the 2 m box
        med = Medium(BoxDensity(lo, hi), sigma_s=0.9 * tau / 2.0, sigma_a=0.1 * tau / 2.0, g=0.5)
        sc = Scene(base.camera, base.lights, (med,), name=f"box tau {tau}")
        for n in (1, 8, 64):
            p = {"steps": n, "light_steps": max(1, n // 8)}
            cases.append(StabilityCase(f"optical depth {tau:g}, steps={n}", sc, p, _resolved(sc, p)))
    return cases


METHOD = MethodSpec(
    name="raymarch",
    summary="Single scattering: ray marching with light marching (energy-conserving steps)",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="single",
    previewable=True,
    reference="single_reference",
    prepare=prepare,
    state_params=("skip",),
    sweep=tuple({"steps": n, "light_steps": m} for n, m in
                ((8, 2), (16, 4), (32, 8), (64, 8), (128, 16), (256, 32), (512, 64))),
    stability=_stability,
)
