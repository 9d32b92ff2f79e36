"""Scene analysis: the features that decide how much model a scene needs.

Every feature is measured on the scene itself, cheaply (a camera of at most ``PROBE_WIDTH``
pixels, ``PROBE_STEPS`` midpoint samples per ray), in SI units:

- ``homogeneous``: every medium has a constant density (closed-form transmittance works);
- ``camera_tau``: optical depth tau = integral of sigma_t ds along the camera rays that
  see medium (tau > 1e-4; mean of the RGB channels), as (median, 90th percentile, max);
- ``light_tau``: optical depth from points inside the medium (half way along each camera
  ray's segment in it) toward each light, inside the media's box (median, p90): how much
  self-shadowing the light march must resolve;
- ``albedo``, ``g``: the extinction-weighted single-scattering albedo and mean cosine of
  the media (``g`` of the phase function, Medium.g);
- ``multiple_scattering``: a predictor of how much multiple scattering adds, the expected
  number of further scatterings of a photon after its first, a / (1 - a) capped by the
  optical depth it can cross: s = a tau_s / (1 + (1 - a) tau_s) with tau_s = (1 - g)
  (camera median + light median) / 2 the transport optical depth (forward scattering lets
  light through, so (1 - g) scales it); about 0 for thin or dark media, large for clouds;
- ``lights_inside``: point and spot lights inside the media's box with density there;
- ``occluded_lights``: lights that an opaque mesh hides from part of the medium;
- ``grid_detail``: for voxel grids, the relative RMS lost by averaging k^3 blocks,
  k = 2, 4, 8 (block_average_loss): how coarse a grid the image can take;
- ``lights``: how many lights (a light march per light);
- ``screen_pixels``: the pixels whose rays cross the media at the scene's resolution, and
  ``voxels_per_pixel``: the finest grid's voxel count along a pixel's footprint at the
  medium's distance (> 1: the grid is finer than the image shows);
- ``surface_gap`` (new in model version 5): the predicted relative RMSE of single
  scattering against all orders from light that reached the camera after a bounce off a
  surface, which the medium's albedo does not scale away (``surface_bounce``, below); 0
  without meshes.

``surface_bounce``: on the probe camera (``PROBE_WIDTH`` px), S the single-scattering image
(core/references/single_reference.radiance at ``SURFACE_STEPS`` samples per ray: the fog's
single scattering plus T_cam times the diffuse surfaces' direct light, albedo / pi sum_l
E_l cos T_l V_l), and at each surface point x the camera sees (albedo rho(x), normal n) the
light reflected once more,

    B1(x) = rho(x) / pi integral_{n . w > 0} L_1(x, w) (n . w) dw
          ~ rho(x) mean_j L_1(x, w_j),   w_j cosine-distributed (``SURFACE_RAYS`` per point),

L_1(x, w) (W/(m^2 sr)) the single-scattering radiance arriving at x from w: the medium's
single scattering along the ray up to the first surface y (light -> medium -> x), plus
T(x, y) rho(y) / pi sum_l E_l cos T_l V_l at y (light -> surface -> x: the direct light at the
bounce point shadowed by meshes and attenuated by the medium), plus T times the background
where the ray escapes. The second surface order as q times the first, B = B1 (1 + q), q (per
point and channel) the mean over those rays of T(x, y) rho(y) (what a bounce sends back to
surfaces); the third and later are left out (the geometric series B1 / (1 - q) put the closed
room at 0.316 against its measured 0.231, the two orders at 0.220: the first bounce's light is
concentrated near the sun patch, so q times it overstates the later orders).
Then, over the pixels the medium covers (camera transmittance under 1 - 1e-3, as the
validation's mask), with T_cam the camera ray's transmittance to x (0 off surfaces),

    surface_gap = || T_cam B || / || S + T_cam B ||     (dimensionless, L2 over pixels and RGB).

Left out: light reflected by surfaces into the medium and then scattered to the camera
(surface -> medium -> camera; 1.04x on the fog-only pixels of the shafts at albedo 0.05),
specular lobes (diffuse only), and the medium's own higher orders (multiple_scattering).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..model.lights import PointLight
from ..numerics import marching

PROBE_WIDTH = 24
PROBE_STEPS = 48
BLOCKS = (2, 4, 8)
#: samples per ray (and per light ray) of the surface-bounce estimate's single scattering
SURFACE_STEPS = (16, 8)
#: cosine-distributed rays per visible surface point (a fixed stratified pattern)
SURFACE_RAYS = 16


def block_average_loss(d: np.ndarray, k: int) -> float:
    """Relative RMS, over the non-empty voxels, of d minus its k^3 block averages (what a
    k times coarser grid loses); 0 for a constant grid."""
    n = [s // k * k for s in d.shape]
    if min(n) == 0:
        return 0.0
    d = np.asarray(d[: n[0], : n[1], : n[2]], float)
    coarse = d.reshape(n[0] // k, k, n[1] // k, k, n[2] // k, k).mean(axis=(1, 3, 5))
    up = np.repeat(np.repeat(np.repeat(coarse, k, 0), k, 1), k, 2)
    m = d > 0
    if not m.any():
        return 0.0
    return float(np.sqrt(((d - up) ** 2)[m].mean() / (d[m] ** 2).mean()))


@dataclass
class SceneFeatures:
    homogeneous: bool
    camera_tau: tuple
    light_tau: tuple
    albedo: float
    g: float
    multiple_scattering: float
    lights_inside: list = field(default_factory=list)
    occluded_lights: list = field(default_factory=list)
    grid_detail: dict = field(default_factory=dict)
    screen_pixels: int = 0
    voxels_per_pixel: float = 0.0
    lights: int = 0
    surface_gap: float = 0.0

    def to_json(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """One line for a *why*."""
        parts = ["homogeneous" if self.homogeneous else "heterogeneous",
                 f"view tau {self.camera_tau[0]:.2g} (p90 {self.camera_tau[1]:.2g})",
                 f"light tau {self.light_tau[0]:.2g}", f"albedo {self.albedo:.2f}", f"g {self.g:.2f}",
                 f"multiple scattering {self.multiple_scattering:.2g}"]
        if self.lights_inside:
            parts.append(f"lights {self.lights_inside} inside the medium")
        if self.occluded_lights:
            parts.append(f"lights {self.occluded_lights} shadowed by meshes")
        if self.grid_detail:
            parts.append("grid loses " + ", ".join(f"{100 * v:.0f}% at /{k}" for k, v in self.grid_detail.items()))
        parts.append(f"{self.screen_pixels} px on screen, {self.voxels_per_pixel:.2g} voxels per pixel")
        if self.surface_gap > 0:
            parts.append(f"surface bounces {100 * self.surface_gap:.2g}%")
        return "; ".join(parts)


def _stats(v: np.ndarray) -> tuple:
    if v.size == 0:
        return (0.0, 0.0, 0.0)
    return (float(np.median(v)), float(np.percentile(v, 90)), float(v.max()))


def _cosine_directions(normal: np.ndarray, k: int) -> np.ndarray:
    """(N, k, 3) unit directions about unit normals (N, 3), cosine-distributed: a fixed
    stratified pattern (sqrt(k) x sqrt(k) cells, jittered by a seeded generator), so the
    feature is deterministic."""
    side = max(1, round(np.sqrt(k)))
    rng = np.random.default_rng(12345)
    u = (np.arange(side)[:, None] + rng.random((side, side))) / side
    v = (np.arange(side)[None, :] + rng.random((side, side))) / side
    u, v = u.ravel(), v.ravel()
    r, phi = np.sqrt(u), 2.0 * np.pi * v
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1.0 - u))], axis=-1)
    helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(normal, e1)
    return (local[None, :, 0:1] * e1[:, None] + local[None, :, 1:2] * e2[:, None] + local[None, :, 2:3] * normal[:, None])


def _segment_transmittance(scene, o, d, t0, t1, steps):
    """exp(-tau) (N, 3) on [t0, t1] of rays (N, 3) (the midpoint rule; 1 where empty)."""
    tr = np.ones((len(o), 3))
    live = t1 > t0
    if live.any():
        tr[live] = np.exp(-marching.optical_depth(scene.extinction, o[live], d[live], t0[live], t1[live], steps))
    return tr


def _incoming_single(scene, o, d, n, m, bounds):
    """(L_1 (N, 3), the ray's transmittance to its first surface T (N, 3), that surface's
    albedo (N, 3), 0 on an escape): the single-scattering radiance arriving at o from
    direction -d (see surface_bounce), diffuse surfaces only."""
    from ..model.geometry import intersect_aabb
    from ..references import single_reference as sr

    t_hit, normal, albedo = marching.surface_hit(scene, o, d)
    s0, s1 = intersect_aabb(o, d, *bounds)
    t0 = np.maximum(s0, 0.0)
    t1 = np.maximum(np.minimum(s1, t_hit), t0)
    L = np.zeros((len(o), 3))
    inside = t1 > t0
    if inside.any():
        for light in scene.lights:
            L[inside] += sr._inscatter(scene, o[inside], d[inside], t0[inside], t1[inside], light, n, m, bounds,
                                       exact_shadows=False)
    T = _segment_transmittance(scene, o, d, t0, t1, n)
    hit = np.isfinite(t_hit)
    if hit.any():
        xs = o[hit] + t_hit[hit, None] * d[hit]
        xs = xs + 1e-6 * np.maximum(1.0, np.abs(xs).max()) * normal[hit]
        surf = np.zeros((int(hit.sum()), 3))
        for light in scene.lights:
            tr_l, to_light, e = sr._light_transmittance(scene, xs, light, m, bounds)
            surf += e * tr_l * np.maximum(np.sum(normal[hit] * to_light, axis=-1), 0.0)[:, None]
        L[hit] += T[hit] * albedo[hit] / np.pi * surf
    if (~hit).any():
        L[~hit] += T[~hit] * scene.background_radiance(d[~hit])
    return L, T, np.where(hit[:, None], albedo, 0.0)


def surface_bounce(scene, rays: int = SURFACE_RAYS, steps=SURFACE_STEPS) -> dict:
    """The surface-bounce estimate on ``scene`` as it is (call it on the probe): {"gap": the
    predicted relative RMSE of single scattering against it (module docstring), "q": the
    surfaces' mean return fraction (RGB), "surface_pixels": the fraction of the masked pixels
    that see a surface, "ratio": ||S + T_cam B|| / ||S|| on those pixels}. 0 without meshes."""
    from ..references import single_reference as sr

    out = {"gap": 0.0, "q": [0.0, 0.0, 0.0], "surface_pixels": 0.0, "ratio": 1.0}
    if not scene.meshes or not scene.lights:
        return out
    n, m = steps
    S, T_cam = sr.radiance(scene, n, m, exact_shadows=False)
    S, T_cam = S.reshape(-1, 3), T_cam.reshape(-1, 3)
    o, d = scene.camera.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t_hit, normal, albedo = marching.surface_hit(scene, o, d)
    mask = 1.0 - T_cam.mean(axis=-1) > 1e-3
    hit = np.isfinite(t_hit) & mask & (albedo.max(axis=-1) > 0)
    if not hit.any():
        return out
    xs = o[hit] + t_hit[hit, None] * d[hit]
    xs = xs + 1e-6 * np.maximum(1.0, np.abs(xs).max()) * normal[hit]
    w = _cosine_directions(normal[hit], rays)
    k = w.shape[1]
    L1, T, rho_y = _incoming_single(scene, np.repeat(xs, k, axis=0), w.reshape(-1, 3), n, m, marching.tight_bounds(scene))
    q = np.clip((T * rho_y).reshape(-1, k, 3).mean(axis=1), 0.0, 0.95)  # per point and channel
    b1 = albedo[hit] * L1.reshape(-1, k, 3).mean(axis=1)
    B = np.zeros_like(S)
    B[hit] = b1 * (1.0 + q)  # the second surface order as q times the first
    TB = T_cam * B
    full = S + TB
    num, den = float(np.sqrt(np.sum(TB[mask] ** 2))), float(np.sqrt(np.sum(full[mask] ** 2)))
    s_hit = float(np.sqrt(np.sum(S[hit] ** 2)))
    out.update(gap=num / den if den > 0 else 0.0, q=q.mean(axis=0).tolist(),
               surface_pixels=float(hit.sum() / max(1, mask.sum())),
               ratio=float(np.sqrt(np.sum(full[hit] ** 2))) / s_hit if s_hit > 0 else float("inf"))
    return out


def analyse(scene) -> SceneFeatures:
    """The features of ``scene`` (see the module docstring)."""
    cam = scene.camera
    probe = scene.with_resolution(min(cam.width, PROBE_WIDTH), max(1, round(cam.height * min(cam.width, PROBE_WIDTH) / cam.width)))
    o, d = probe.camera.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t_hit = scene.opaque_hit(o, d)[0] if scene.meshes else None
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    crossing = t1 > t0
    tau_all = marching.optical_depth(scene.extinction, o[crossing], d[crossing], t0[crossing], t1[crossing],
                                     PROBE_STEPS).mean(axis=-1)
    tau_cam = tau_all[tau_all > 1e-4]  # the rays that see medium, not the empty corners of its box
    mid = o[crossing] + (0.5 * (t0 + t1))[crossing, None] * d[crossing]
    inside = scene.extinction(mid).mean(axis=-1) > 0 if len(mid) else np.zeros(0, bool)
    mid = mid[inside]
    light_taus, occluded = [], []
    for i, light in enumerate(scene.lights):
        if len(mid) == 0:
            break
        w, dist, _, ta, tb = marching.light_segment(scene, mid, light)
        light_taus.append(marching.optical_depth(scene.extinction, mid, w, ta, np.maximum(tb, ta), PROBE_STEPS).mean(axis=-1))
        if scene.meshes and marching.occluded(scene, mid, w, np.where(np.isfinite(dist), dist, 1e6)).any():
            occluded.append(i)
    tau_light = np.concatenate(light_taus) if light_taus else np.zeros(0)
    # extinction-weighted albedo and g over the media (weights: mean sigma_t x max density)
    weights = np.array([m.sigma_t.mean() * getattr(m.density, "max_density", 1.0) for m in scene.media])
    weights = weights / weights.sum() if weights.sum() > 0 else np.full(len(weights), 1.0 / max(1, len(weights)))
    albedo = float(sum(w * m.albedo.mean() for w, m in zip(weights, scene.media)))
    g = float(sum(w * m.g for w, m in zip(weights, scene.media)))
    cam_stats, light_stats = _stats(tau_cam), _stats(tau_light)
    tau_s = (1.0 - g) * 0.5 * (cam_stats[0] + light_stats[0])
    ms = albedo * tau_s / (1.0 + (1.0 - albedo) * tau_s)
    lo, hi = scene.bounds()
    lights_inside = [i for i, light in enumerate(scene.lights)
                     if isinstance(light, PointLight) and np.all(light.position >= lo) and np.all(light.position <= hi)
                     and scene.extinction(np.asarray(light.position, float)[None]).max() > 0]
    detail, vpp = {}, 0.0
    grids = [m.density for m in scene.media if getattr(m.density, "voxels", None) is not None]
    if grids:
        finest = min(grids, key=lambda gr: gr.voxel_size)
        detail = {k: block_average_loss(finest.voxels, k) for k in BLOCKS}
        centre = 0.5 * (np.asarray(finest.bounds()[0]) + np.asarray(finest.bounds()[1]))
        distance = float(np.linalg.norm(centre - cam.to_world[:3, 3]))
        pixel_footprint = 2.0 * distance * np.tan(0.5 * cam.fov_x) / cam.width  # metres per pixel there
        vpp = pixel_footprint / finest.voxel_size
    screen = round(float(crossing.mean()) * cam.width * cam.height)
    return SceneFeatures(homogeneous=all(m.density.constant for m in scene.media), camera_tau=cam_stats,
                         light_tau=light_stats, albedo=albedo, g=g, multiple_scattering=float(ms),
                         lights_inside=lights_inside, occluded_lights=occluded, grid_detail=detail,
                         screen_pixels=screen, voxels_per_pixel=float(vpp), lights=len(scene.lights),
                         surface_gap=float(surface_bounce(probe)["gap"]))
