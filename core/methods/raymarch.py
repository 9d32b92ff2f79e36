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
Light transmittance (``light_transmittance``): "march" as above (opaque meshes do not
shadow light rays; check() says so on a scene with meshes); "dsm" / "tfm": for suns and
spots T_l (mesh shadows included) is one trilinear lookup in the light's deep shadow map
or transmittance function map resampled to a light-space grid of ``light_map_size``^2 x
``light_slices`` (core/numerics/light_volume.py; a point light: six, the faces of a cube
map), built once in ``prepare`` (its time ``map_seconds``, apart from the frame).

gpu_shaders/raymarch.glsl runs the same samples in float32 (one shader variant per list of
media kinds; long marches split into passes because llvmpipe ends loops after about 65535
iterations per invocation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..numerics import equiangular, light_volume, macrogrid, noise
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
    Param("light_transmittance", "march", "light transmittance of suns and spots: their own light march, or one "
          "lookup in a deep shadow map or transmittance function map resampled to a light-space grid (mesh "
          "shadows included)", choices=light_volume.PROVIDERS),
    Param("light_map_size", 128, "light-space grid texels per side (dsm, tfm)", min=16, max=1024, cost=+1),
    Param("light_slices", 96, "light-space grid depth slices (dsm, tfm)", min=2, max=512, cost=+1),
    Param("light_map_samples", 128, "extinction samples per texel ray of the map build (dsm, tfm)", min=8,
          max=4096, cost=+1),
)
#: the parameters the prepared state depends on
STATE_PARAMS = ("skip", "light_transmittance", "light_map_size", "light_slices", "light_map_samples")


def step_weight(sigma_t: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """(1 - exp(-sigma_t dt)) / sigma_t (m), -> dt as sigma_t -> 0 (Hillaire 2015)."""
    x = sigma_t * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(x > 1e-8, -np.expm1(-x) / np.where(x > 0, sigma_t, 1.0), dt * (1.0 - 0.5 * x))
    return w


def light_transmittance(scene, x: np.ndarray, light, light_steps: int, off: np.ndarray, volume=None, normal=None):
    """For points x (K, 3): (to_light (K, 3), E (K, 3) W/m^2, T_l (K, 3)), the light march
    of ``light_steps`` midpoint-offset samples on the light ray's part inside the media box;
    with a ``volume`` (core/numerics/light_volume.py) its lookup instead (surface points,
    with their ``normal``, lifted off the opaque step)."""
    if volume is not None:
        to_light, _, e = light.incident(x)
        to_light, e = np.asarray(to_light, float), np.asarray(e, float)
        return to_light, e, np.repeat(light_volume.transmittance(volume, x, normal, to_light)[:, None], 3, axis=1)
    to_light, _, e, ta, tb = light_segment(scene, x, light)
    tau = np.zeros(x.shape)
    per = max(1, CHUNK_SAMPLES // max(1, light_steps))
    for a in range(0, len(x), per):
        s = slice(a, a + per)
        t, dt = sample_distances(ta[s], np.maximum(tb[s], ta[s]), light_steps, off[s])
        p = x[s, None, :] + t[..., None] * to_light[s, None, :]
        tau[s] = scene.extinction(p).sum(axis=-2) * dt[:, None]
    return to_light, e, np.exp(-tau)


def in_scattering(scene, x, d, dens, light_steps, off, lights=None, volumes=None):
    """S (K, 3) at points x (K, 3) seen along unit directions d (K, 3); dens (M, K) the
    media's densities at x; from ``lights`` (default: all the scene's); volumes: {id(light):
    LightVolume} of the lights whose transmittance is looked up, not marched."""
    s = np.zeros(x.shape)
    for light in scene.lights if lights is None else lights:
        to_light, e, tl = light_transmittance(scene, x, light, light_steps, off, (volumes or {}).get(id(light)))
        cos = np.sum(to_light * d, axis=-1)
        coef = np.zeros(x.shape)
        for m, med in enumerate(scene.media):
            coef += (dens[m] * med.phase.eval(cos))[:, None] * med.sigma_s
        s += coef * e * tl
    return s


def surface_radiance(scene, p, normal, albedo, light_steps, off, volumes=None):
    """Diffuse radiance (K, 3) leaving surface points p toward the camera."""
    out = np.zeros(p.shape)
    for light in scene.lights:
        to_light, e, tl = light_transmittance(scene, p, light, light_steps, off, (volumes or {}).get(id(light)),
                                              normal)
        cos = np.maximum(np.sum(normal * to_light, axis=-1), 0.0)
        out += albedo / np.pi * e * tl * cos[:, None]
    return out


def march_rays(scene, o, d, off, params, macro=None, volumes=None):
    """Radiance (N, 3) and transmittance (N, 3) of rays (N, 3) with offsets off (N,);
    volumes: see in_scattering."""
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
        S = in_scattering(scene, x[ri, si], d[ri], dens[:, ri, si], light_steps, off[ri], even_lights, volumes)
        if emission is not None:
            S = S + emission[ri, si]
        contrib = np.zeros(t.shape + (3,))
        contrib[ri, si] = T_before[ri, si] * S * step_weight(sig_t[ri, si], dt[ri][:, None])
        L = contrib.sum(axis=1)
    for light, e in zip(scene.lights, equi):
        if e:
            L = L + equiangular_in_scattering(scene, o, d, t0, t1, off, light, steps, light_steps, thr, volumes)
    behind = scene.background_radiance(d)  # the world seen behind: constant, or an environment image
    hit = np.isfinite(t_hit)
    if hit.any():
        p = o[hit] + t_hit[hit, None] * d[hit]
        behind[hit] = surface_radiance(scene, p, normal[hit], albedo[hit], light_steps, off[hit], volumes)
    return L + T * behind, T


def equiangular_in_scattering(scene, o, d, t0, t1, off, light, steps, light_steps, thr, volumes=None):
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
        S = in_scattering(scene, x[ri, si], dd[ri], dens[:, ri, si], light_steps, u[ri], [light], volumes)
        contrib = np.zeros(t.shape + (3,))
        contrib[ri, si] = T[ri, si] * S * w[ri, si][:, None]
        L[live] = contrib.sum(axis=1)
    return L


@dataclass(frozen=True)
class MarchState:
    """What a frame reuses: the macro grid (None without ``skip``) and per light its
    LightVolume, or CubeVolume for a point light (None: marched)."""

    macro: object
    volumes: tuple


def light_volumes(scene, params) -> tuple:
    """Per light the light-transmittance volume of ``light_transmittance`` (None for
    "march": marched); a point light's is a CubeVolume of six faces."""
    provider = params["light_transmittance"]
    if provider == "march":
        return tuple(None for _ in scene.lights)
    faces = sum(6 if light.kind == "point" else 1 for light in scene.lights)
    voxels = int(params["light_map_size"]) ** 2 * int(params["light_slices"]) * faces
    if voxels > light_volume.MAX_VOXELS:
        raise InputError(f"raymarch.light_map_size^2 x light_slices x {faces} map(s) = {voxels} voxels exceeds "
                         f"{light_volume.MAX_VOXELS} (a {4 * voxels / 2**20:.0f} MiB grid); lower either")
    return tuple(light_volume.build(scene, light, provider, int(params["light_map_size"]),
                                    int(params["light_slices"]), int(params["light_map_samples"]))
                 for light in scene.lights)


def prepare(scene, params, progress=None):
    """(MarchState, info): the macro grid of the media for empty-space skipping and the
    light volumes; they depend on the media, meshes and lights, not on the camera."""
    t = time.perf_counter()
    volumes = light_volumes(scene, params)
    info = {"map_seconds": round(time.perf_counter() - t, 6)} if any(v is not None for v in volumes) else {}
    return MarchState(macrogrid.build(scene) if params["skip"] else None, volumes), info


def render(scene, params, progress=None, state=None):
    state = state if state is not None else prepare(scene, params)[0]
    vols = {id(light): v for light, v in zip(scene.lights, state.volumes) if v is not None}
    per_pixel = int(params["steps"]) * (1 + len(scene.lights))
    return march_camera(scene.camera, params, per_pixel,
                        lambda o, d, off: march_rays(scene, o, d, off, params, state.macro, vols), progress)


def mesh_shadow_warning(scene, method: str) -> list[str]:
    if scene.meshes:
        return [(f"{method} ignores shadows of opaque meshes on light rays "
                f"({len(scene.meshes)} mesh(es) in the scene light the medium as if absent)")]
    return []


#: light maps below this many texels a side are warned: on the binary-voxel cloud
#: (shadow_stability.hard_edged_cloud, 20x20 px) dsm / tfm are 5.7% / 5.4% from single_reference
#: at 64 texels and 2.8% / 2.3% at 128 (the default)
MIN_LIGHT_MAP = 128


def check(scene, params):
    mapped = params["light_transmittance"] != "march"
    warnings = []
    if not mapped:
        warnings += mesh_shadow_warning(scene, "raymarch")
    if mapped and int(params["light_map_size"]) < MIN_LIGHT_MAP:
        warnings.append(f"raymarch light_map_size={params['light_map_size']} is under-resolved "
                        f"(< {MIN_LIGHT_MAP} texels): expect errors above 5% at sharp shadow edges")
    if mapped and int(params["light_slices"]) < 16:
        warnings.append(f"raymarch light_slices={params['light_slices']} is under-resolved (< 16): the "
                        "light's transmittance is interpolated over long depths")
    warnings += resolution_warnings(scene, int(params["steps"]))
    if scene.lights and not mapped:
        warnings += light_resolution_warnings(scene, int(params["light_steps"]))
    if mapped and not all(m.homogeneous for m in scene.media):
        warnings += resolution_warnings(scene, int(params["light_map_samples"]), "light_map_samples",
                                        path_fraction=1.0)
    if mapped:
        warnings += thin_layer_warnings(scene, params)
    if any(m.emits for m in scene.media) and any(np.any(m.sigma_s > 0) for m in scene.media):
        warnings.append("the media emit and scatter: their own emitted light scattered by the media (the glow "
                        "a fire casts into its smoke) is not modelled, only lights are")
    if not scene.lights:
        warnings.append("the scene has no lights: only the attenuated background"
                        + (" and the media's emission are" if any(m.emits for m in scene.media) else " is")
                        + " drawn")
    return warnings


def thin_layer_warnings(scene, params) -> list[str]:
    """A homogeneous box of optical depth > 2 thinner than two depth slices of the light
    volume (taking the media's diagonal as the depth range) is smeared over them; with
    ``tfm`` one thinner than 1/16 of the diagonal also rings (core/methods/tfm.py)."""
    lo, hi = scene.bounds()
    diag = float(np.linalg.norm(hi - lo))
    limit = 2.0 * diag / max(int(params["light_slices"]) - 1, 1)
    if params["light_transmittance"] == "tfm":
        limit = max(limit, diag / 16)
    thin = [m.name for m in scene.media if m.homogeneous
            and float((m.density.hi - m.density.lo).min()) < limit
            and m.density.density * float(m.sigma_t.mean()) * float((m.density.hi - m.density.lo).min()) > 2]
    if not thin:
        return []
    return [(f"raymarch light_transmittance={params['light_transmittance']}: medium {', '.join(thin)} is a thin "
             f"dense layer (thinner than {limit:.3g} m): under-resolved by the light volume, which smears or rings "
             "its shadow")]


def light_resolution_warnings(scene, light_steps: int) -> list[str]:
    """Light rays start inside the media (about half the box on average), and through a
    constant box the midpoint transmittance is exact."""
    return resolution_warnings(scene, light_steps, "light_steps", min_steps=2, path_fraction=0.5,
                               exact_when_homogeneous=True)


def _resolved(scene, params) -> bool:
    """Whether check() raises no resolution warning: the range raymarch claims."""
    return not (resolution_warnings(scene, params["steps"]) or light_resolution_warnings(scene, params["light_steps"]))



def builtin_scenes_build(name, w, h):
    from ..model import builtin_scenes

    return builtin_scenes.build(name, w, h)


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
    return cases + _provider_stability()


def _provider_stability():
    """Issue 9's cases for the light-transmittance providers (core/methods/shadow_stability.py):
    inside where check() is silent (grazing sun: 1.3% / 0.7% from single_reference with
    dsm / tfm at 24x18, map 128), outside where it warns."""
    from . import shadow_stability as ss

    shafts = builtin_scenes_build("shafts", 24, 18)
    grazing, layer, hard = ss.grazing_shafts(), ss.thin_layer_over_smoke(), ss.hard_edged_cloud()
    small = {"light_map_size": 64, "light_map_samples": 64, "steps": 64}
    cases = []
    for prov in ("dsm", "tfm"):
        cases += [StabilityCase(f"{prov}: sun grazing the plate ({ss.GRAZING_DEG:g} deg)", grazing,
                                {"light_transmittance": prov}, True),
                  StabilityCase(f"{prov}: light_map_size=16", shafts, {"light_transmittance": prov,
                                                                       "light_map_size": 16}, False),
                  StabilityCase(f"{prov}: light_slices=4", shafts, {"light_transmittance": prov, "light_slices": 4},
                                False),
                  StabilityCase(f"{prov}: steps=4", shafts, {"light_transmittance": prov, "steps": 4}, False),
                  StabilityCase(f"{prov}: thin dense layer", layer, {"light_transmittance": prov, **small}, False),
                  StabilityCase(f"{prov}: hard cloud edges, light_map_size=64", hard,
                                {"light_transmittance": prov, **small, "light_map_samples": 128}, False),
                  StabilityCase(f"{prov}: hard cloud edges", hard, {"light_transmittance": prov, **small,
                                                                    "light_map_size": 128,
                                                                    "light_map_samples": 128}, True)]
    return cases


METHOD = MethodSpec(
    name="raymarch",
    models=('emission', 'phase_functions', 'environment'),
    summary="Single scattering: ray marching with light marching (energy-conserving steps)",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="single",
    previewable=True,
    reference="single_reference",
    prepare=prepare,
    state_params=STATE_PARAMS,
    sweep=tuple({"steps": n, "light_steps": m} for n, m in
                ((8, 2), (16, 4), (32, 8), (64, 8), (128, 16), (256, 32), (512, 64))),
    stability=_stability,
)
