"""``lpv``: light propagation volumes with participating media (methods.md, 6).

Direct light is shadowmap's march (core/methods/shadowmap.py march_rays: the media lit
by the suns and spots through shadow maps, surfaces shaded with the same visibility).
Indirect light, one diffuse bounce off the surfaces the suns light:

1. a reflective shadow map per sun (core/numerics/rsm.py, ``rsm_size``^2 surfels), the
   flux of each times the medium's transmittance from the surface to the sun;
2. injection into one ``cells``^3 volume of 2-band SH intensities around the scene's
   meshes and media, the surfels moved half a cell along their normals
   (core/numerics/lpv_propagation.py); ``inject`` "camera_side" keeps only the surfels
   whose front a viewpoint on the camera's side sees (camera_side: a room's outside, lit
   by the sun, would otherwise leak its bounce through walls thinner than a cell);
3. a geometry volume of blocking potentials (``geometry``): "none", "rsm" (the RSM's
   surfels, area texel^2 / cos) or "rsm_camera" (those or the camera's depth buffer at
   DEPTH_WIDTH pixels wide, area t^2 (2 tan(fov_x/2)/W)^2 / (cos^3 a |n . d|), per cell
   the one with the larger band 0: a surface both see is blocked once, not twice);
4. ``iterations`` gathering steps through the five faces with the exact face solid angles,
   ``clamp`` (negative SH intensities set to 0 or not; off by default: unclamped
   propagation conserves flux, clamping adds 13.8% on the first step of a cosine lobe),
   ``medium_propagation`` (Billeter et al. 2012: extinction and scattering in each step);
5. the camera march: at each of the ``steps`` uniform samples x on the ray (offsets as
   raymarch) the medium adds

       sigma_s(x) max(0, int p(w . d) L(x, w) dw) T(x) w(x),   L = I / h^2 (the volume's radiance,
       trilinear), w(x) the energy-conserving step weight (Hillaire 2015),

   and a surface hit at p with normal n and albedo rho adds rho / pi max(0, E(p + h/2 n, n)) T,
   E the volume's irradiance (core/numerics/sh.py irradiance).

Point and spot lights are lit directly only (they inject nothing; warned).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..numerics import lpv_propagation as lpv
from ..numerics import rsm as rsm_mod
from ..numerics import sh, shadow_maps
from ..numerics.marching import light_segment, march_camera, resolution_warnings, surface_hit
from . import shadowmap
from .contract import MethodSpec, Param, StabilityCase
from .raymarch import MARCH_PARAMETERS, step_weight

GEOMETRY = ("none", "rsm", "rsm_camera")
INJECT = ("all", "camera_side")
DEPTH_WIDTH = 64
#: camera_side injection: the viewpoints are the camera and VIEWPOINT_GRID^2 points of its
#: view, each VIEWPOINT_PULL of the way from the camera to the surface its ray hits
VIEWPOINT_GRID, VIEWPOINT_PULL = 4, 0.9
MIN_CELLS = 16
MAX_CASCADES = 8
#: numpy's propagation holds per cascade about this many float64 per cell (injected, sum,
#: two ping-pong volumes and a step's temporaries of 12 each, the geometry volume and its
#: six face occlusions of 4 each); more than MEMORY_LIMIT bytes is refused before it is taken
BYTES_PER_CELL = 8 * (12 * 6 + 4 * 7)
MEMORY_LIMIT = 2 * 1024**3

PARAMETERS = (
    *MARCH_PARAMETERS[:2],
    # 16 cells x 32 iterations by default: the 2-band propagation spreads like a diffusion,
    # its light reaches few cells, and on ``room`` (6 m) 16 x 32 lit the walls 5-50x more than
    # 32 x 16 and came nearest Cycles (README, "Light propagation volumes")
    Param("cells", 16, "LPV cells per side", min=4, max=96, cost=+1),
    Param("iterations", 32, "propagation iterations (reach: iterations x cell size)", min=0, max=128, cost=+1),
    Param("rsm_size", 128, "reflective shadow map texels per side (each texel a virtual point light)",
          min=shadow_maps.MIN_SIZE, max=1024, cost=+1),
    Param("geometry", "rsm_camera", "geometry volume (occlusion in propagation): none, the RSM's surfels, "
          "or those and the camera's depth buffer", choices=GEOMETRY, cost=+1),
    Param("inject", "camera_side", "which RSM surfels inject light: all, or those on the camera's side of the "
          "surfaces (seen from the camera or from points it sees; light of the others would only leak through "
          "walls thinner than a cell)", choices=INJECT, cost=+1),
    Param("cascades", 1, "nested volumes around the camera (cell sizes h/2, h, 2h, ...; 1: one volume fitted "
          "to the scene)", min=1, max=MAX_CASCADES, cost=+1),
    Param("cell_size", 0.0, "cell side of the finest cascade (0: from the scene, its size / (cells - 2)); set, "
          "the cascades (cell_size, 2 cell_size, ...) are centred on the camera", unit="m", min=0.0, max=100.0,
          cost=-1),
    Param("clamp", False, "clamp negative SH intensities to 0 in propagation (adds flux)"),
    Param("medium_propagation", False, "attenuate and scatter the propagated light in the medium "
          "(Billeter et al. 2012)"),
    shadowmap.MAP_SIZE, shadowmap.BIAS, shadowmap.PCF,
    *MARCH_PARAMETERS[2:],
)


@dataclass(frozen=True)
class LPVState:
    """What a frame reuses: the shadow maps (direct light) and the suns' RSM surfels
    (positions, normals (K, 3), flux (K, 3) W, blocking areas (K,) m^2)."""

    maps: object
    position: np.ndarray
    normal: np.ndarray
    flux: np.ndarray
    area: np.ndarray
    fitted: lpv.LPVGrid


@dataclass(frozen=True)
class Cascade:
    """One propagated volume: its placement, accumulated intensities (n, n, n, 4, 3) and
    the flux (3,) W of the surfels injected (inside it or not)."""

    grid: lpv.LPVGrid
    volume: np.ndarray
    injected_flux: np.ndarray | None = None


def scene_box(scene):
    """(lo, hi) of the media and the meshes (m)."""
    boxes = [m.bounds() for m in scene.media] + [(mesh.vertices.min(axis=0), mesh.vertices.max(axis=0))
                                                for mesh in scene.meshes if len(mesh.vertices)]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    return lo, hi


def reflective_maps(scene, params, rsm_build=rsm_mod.build):
    """Per sun its RSM (``rsm_build``: numpy's rsm.build or the GPU family's rasterised
    one, same signature) with the flux attenuated by the medium between surface and sun."""
    out = []
    for light in scene.lights:
        if light.kind != "sun":
            continue
        r = rsm_build(scene, light, int(params["rsm_size"]))
        x = r.position[r.hit]
        if len(x):
            to_light, _, _, ta, tb = light_segment(scene, x, light)
            t = shadowmap.medium_transmittance(scene, x, to_light, ta, tb, int(params["light_steps"]),
                                               np.full(len(x), 0.5))
            flux = r.flux.copy()
            flux[r.hit] *= t
            r = rsm_mod.ReflectiveShadowMap(r.position, r.normal, flux, r.hit, r.texel_area, r.direction)
        out.append(r)
    return out


def prepare(scene, params, progress=None, rsm_build=rsm_mod.build, with_maps=True):
    """(LPVState, info): shadow maps and the RSM surfels (neither depends on the camera).
    The GPU family passes its rasterised ``rsm_build`` and no numpy shadow maps
    (``with_maps`` False: it draws the direct light with its own)."""
    t = time.perf_counter()
    maps = shadow_maps.build(scene, int(params["map_size"])) if with_maps else None
    parts = [[], [], [], []]
    for r in reflective_maps(scene, params, rsm_build):
        p, n, f = r.position[r.hit], r.normal[r.hit], r.flux[r.hit]
        cos = np.maximum(-(n @ r.direction), 0.1)
        for acc, v in zip(parts, (p, n, f, r.texel_area / cos)):
            acc.append(v)
    p, n, f, a = (np.concatenate(v) if v else np.zeros((0, 3) if i < 3 else (0,)) for i, v in enumerate(parts))
    fitted = lpv.LPVGrid.around(*scene_box(scene), int(params["cells"]))
    info = {"prepare_seconds_lpv": round(time.perf_counter() - t, 6), "surfels": len(p)}
    return LPVState(maps, p, n, f, a, fitted), info


def memory_estimate(params) -> int:
    """Bytes numpy's propagation takes for ``cascades`` volumes of ``cells``^3 (BYTES_PER_CELL)."""
    return int(params["cascades"]) * int(params["cells"]) ** 3 * BYTES_PER_CELL


def require_memory(params) -> None:
    """InputError when memory_estimate exceeds MEMORY_LIMIT (checked before anything is allocated)."""
    need = memory_estimate(params)
    if need > MEMORY_LIMIT:
        raise InputError(f"lpv: {params['cascades']} cascade(s) of {params['cells']}^3 cells need about "
                         f"{need / 1024**3:.1f} GiB (limit {MEMORY_LIMIT / 1024**3:.0f} GiB): use fewer cells or cascades")


def finest_cell(scene, params) -> float:
    """The finest cascade's cell side (m): ``cell_size``, or from the scene's box (LPVGrid.around;
    with several cascades half of it)."""
    if float(params["cell_size"]) > 0:
        return float(params["cell_size"])
    lo, hi = scene_box(scene)
    h = float((hi - lo).max()) / (int(params["cells"]) - 2.0)
    return h if int(params["cascades"]) == 1 else 0.5 * h


def cascade_grids(scene, state: LPVState, params) -> list[lpv.LPVGrid]:
    """The volumes' placements, finest first. One cascade without ``cell_size``: the grid
    fitted around the scene. Otherwise cell sizes h0 2^k (k = 0 .. cascades - 1; h0 =
    ``cell_size``, or half the fitted grid's cell), each n^3 grid centred on the camera with
    its origin snapped to a multiple of its own cell size (the grids move in whole cells, so
    a moving camera does not make them flicker)."""
    k = int(params["cascades"])
    cell = float(params["cell_size"])
    if k == 1 and cell <= 0:
        return [state.fitted]
    n = state.fitted.n
    h0 = cell if cell > 0 else 0.5 * state.fitted.h
    cam = scene.camera.position
    out = []
    for level in range(k):
        h = h0 * 2.0**level
        origin = np.floor((cam - 0.5 * n * h) / h + 0.5) * h
        out.append(lpv.LPVGrid(origin, h, n))
    return out


def depth_surfels(scene):
    """(x (K, 3), normal (K, 3), blocking area (K,)) of the camera's depth buffer, DEPTH_WIDTH
    pixels wide: area t^2 (2 tan(fov_x/2)/W)^2 / (cos^3 a |n . d|) per pixel that hits."""
    cam = scene.camera
    w = DEPTH_WIDTH
    h = max(1, round(w * cam.full_size[1] / cam.full_size[0]))
    depth_cam = cam.with_resolution(w, h)
    o, d = depth_cam.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t, n, _ = surface_hit(scene, o, d)
    hit = np.isfinite(t)
    x = o[hit] + t[hit, None] * d[hit]
    return x, n[hit], depth_areas(scene, x, n[hit])


def depth_areas(scene, x: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(K,) blocking areas of depth-buffer surfels at x with normals (depth_surfels)."""
    cam = scene.camera
    v = x - cam.position
    t = np.linalg.norm(v, axis=1)
    d = v / np.maximum(t, 1e-30)[:, None]
    forward = -cam.to_world[:3, 2] / np.linalg.norm(cam.to_world[:3, 2])
    cos_a = np.maximum(d @ forward, 1e-3)
    pix = 2.0 * np.tan(0.5 * cam.fov_x) / DEPTH_WIDTH
    return (t * pix) ** 2 / cos_a**3 / np.maximum(np.abs(np.sum(normal * d, -1)), 0.1)


def geometry_volume(scene, state: LPVState, grid, params, depth=None):
    """The geometry volume of ``grid`` the ``geometry`` parameter asks for (None for "none");
    ``depth`` depth_surfels' (x, normal, area) for "rsm_camera"."""
    mode = params["geometry"]
    if mode == "none":
        return None
    gv = lpv.geometry_volume(grid, state.position, state.normal, state.area)
    if mode == "rsm_camera":
        # a surface both the sun and the camera see is in both: per cell the source that
        # covers more (larger band 0), not their sum (which blocks it twice)
        cam = lpv.geometry_volume(grid, *(depth if depth is not None else depth_surfels(scene)))
        gv = np.where((cam[..., :1] > gv[..., :1]), cam, gv)
    return gv


def medium_cells(scene, grid):
    """(sigma_t (n, n, n, 3), albedo (n, n, n, 3), g): the media at the cell centres (g the
    sigma_s-weighted mean of the media's)."""
    c = grid.centres().reshape(-1, 3)
    st = np.zeros((len(c), 3))
    ss = np.zeros((len(c), 3))
    gw = 0.0
    for med in scene.media:
        dens = med.density.sample(c)[:, None]
        st += dens * med.sigma_t
        ss += dens * med.sigma_s
        gw += float(med.g) * float(np.mean(med.sigma_s))
    gsum = sum(float(np.mean(m.sigma_s)) for m in scene.media)
    albedo = np.where(st > 0, ss / np.where(st > 0, st, 1.0), 0.0)
    shape = (grid.n,) * 3 + (3,)
    return st.reshape(shape), albedo.reshape(shape), (gw / gsum if gsum > 0 else 0.0)


def propagate_all(items, iterations: int, clamp: bool) -> list[np.ndarray]:
    """numpy's propagation of (injected, gv, medium) volumes one after the other (the GPU
    family's gpu_shaders/lpv.py propagate_many does them in one batch)."""
    return [lpv.propagate(injected, iterations, gv, clamp, medium) for injected, gv, medium in items]


def viewpoints(scene) -> np.ndarray:
    """(1 + VIEWPOINT_GRID^2, 3) points on the camera's side of every surface: the camera and
    points VIEWPOINT_PULL of the way along a grid of its rays to what they hit (rays that hit
    nothing add nothing)."""
    cam = scene.camera.with_resolution(VIEWPOINT_GRID, VIEWPOINT_GRID)
    o, d = (a.reshape(-1, 3) for a in cam.rays())
    t, _, _ = surface_hit(scene, o, d)
    hit = np.isfinite(t)
    return np.concatenate([scene.camera.position[None], o[hit] + VIEWPOINT_PULL * t[hit, None] * d[hit]])


def camera_side(scene, x: np.ndarray, normal: np.ndarray, h: float) -> np.ndarray:
    """(K,) whether each surfel at x (K, 3) with normal (K, 3) is seen from any of
    ``viewpoints``: the viewpoint in front of it (on its normal's side) and the segment to
    the point half a cell ``h`` along its normal (where it injects) unobstructed. Light from
    the far side of a wall (a room's outside) reaches the camera's side only by leaking
    through it (or, for the outside around a window, through the window: one bounce of it
    is kept only if a viewpoint sees the surfel's front)."""
    q = x + 0.5 * h * normal
    keep = np.zeros(len(x), bool)
    for v in viewpoints(scene):
        todo = ~keep & (np.sum((v - x) * normal, axis=1) > 0)
        if not todo.any():
            break
        d = q[todo] - v
        dist = np.linalg.norm(d, axis=1)
        dist = np.where(dist > 0, dist, 1.0)
        t, _, _ = surface_hit(scene, np.broadcast_to(v, d.shape).copy(), d / dist[:, None])
        idx = np.flatnonzero(todo)
        keep[idx] = t >= dist * (1.0 - 1e-6)
    return keep


def injected_surfels(scene, state: LPVState, params, side=camera_side):
    """(position, normal, flux) of the surfels the ``inject`` parameter keeps (``side``:
    camera_side's signature, numpy's or the GPU family's)."""
    if params["inject"] == "all" or not len(state.position):
        return state.position, state.normal, state.flux
    keep = side(scene, state.position, state.normal, state.fitted.h)
    return state.position[keep], state.normal[keep], state.flux[keep]


def cascades(scene, state: LPVState, params, propagate_many=propagate_all, camera_side=camera_side,
             depth_surfels=depth_surfels) -> list[Cascade]:
    """Every cascade injected and propagated; ``propagate_many`` (propagate_all's
    signature), ``camera_side`` and ``depth_surfels`` are numpy's or the GPU family's."""
    require_memory(params)
    grids = cascade_grids(scene, state, params)
    position, normal, flux = injected_surfels(scene, state, params, camera_side)
    depth = depth_surfels(scene) if params["geometry"] == "rsm_camera" else None
    items = []
    for grid in grids:
        injected = lpv.inject(grid, position, normal, flux)
        medium = None
        if params["medium_propagation"]:
            st, alb, g = medium_cells(scene, grid)
            medium = (st, alb, g, grid.h)
        items.append((injected, geometry_volume(scene, state, grid, params, depth), medium))
    vols = propagate_many(items, int(params["iterations"]), bool(params["clamp"]))
    return [Cascade(grid, v, flux.sum(axis=0)) for grid, v in zip(grids, vols)]


#: cascade blending: a cascade counts fully beyond BLEND_START + BLEND_WIDTH cells from its
#: border, not at all within BLEND_START cells, linearly between
BLEND_START, BLEND_WIDTH = 1.0, 2.0


def cascade_weights(grid: lpv.LPVGrid, x: np.ndarray) -> np.ndarray:
    """(K,) weight of ``grid`` at points x (K, 3) before the finer cascades take theirs."""
    u = (x - grid.origin) / grid.h
    inside = np.minimum(u, grid.n - u).min(axis=-1)
    return np.clip((inside - BLEND_START) / BLEND_WIDTH, 0.0, 1.0)


def radiance_sh(vols: list[Cascade], x: np.ndarray) -> np.ndarray:
    """(K, 4, 3) radiance SH (I / h^2) at points x, the cascades blended finest first; the
    coarsest takes whatever weight remains."""
    out = np.zeros((len(x), 4, 3))
    left = np.ones(len(x))
    for i, c in enumerate(vols):
        w = left if i == len(vols) - 1 else left * cascade_weights(c.grid, x)
        live = w > 0
        if live.any():
            out[live] += w[live, None, None] * lpv.sample(c.grid, c.volume, x[live]) / c.grid.h**2
        left = left - w
    return out


def indirect_rays(scene, vols: list[Cascade], o, d, off, params):
    """The indirect radiance (N, 3) of rays: the medium's in-scattering of the volume's
    light and the surfaces' diffuse reflection of its irradiance (module docstring, 5)."""
    steps = int(params["steps"])
    thr = float(params["threshold"])
    t_hit, normal, albedo = surface_hit(scene, o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    length = np.maximum(t1 - t0, 0.0)
    dt = length / steps
    t = t0[:, None] + (np.arange(steps) + off[:, None]) * dt[:, None]
    x = o[:, None, :] + t[..., None] * d[:, None, :]
    live = np.broadcast_to((t1 > t0)[:, None], t.shape)
    sig_t = np.zeros(t.shape + (3,))
    dens = []
    for med in scene.media:
        rho = np.zeros(t.shape)
        if live.any():
            rho[live] = med.density.sample(x[live])
        dens.append(rho)
        sig_t += rho[..., None] * med.sigma_t
    tau_step = np.where(live[..., None], sig_t * dt[:, None, None], 0.0)
    tau_before = np.cumsum(tau_step, axis=1) - tau_step
    T_before = np.exp(-tau_before)
    run = T_before.max(axis=-1) >= thr
    T = np.exp(-np.sum(np.where(run[..., None], tau_step, 0.0), axis=1))
    L = np.zeros(o.shape)
    scat = run & live & (sum(dens) > 0)
    if scat.any():
        ri, si = np.nonzero(scat)
        coeffs = radiance_sh(vols, x[ri, si])
        S = np.zeros((len(ri), 3))
        for m, med in enumerate(scene.media):
            # 2-band SH ring negative away from their lobes: no negative in-scattering
            S += dens[m][ri, si][:, None] * med.sigma_s * np.maximum(
                sh.phase_convolved(coeffs, d[ri], float(med.g)), 0.0)
        contrib = np.zeros(t.shape + (3,))
        contrib[ri, si] = T_before[ri, si] * S * step_weight(sig_t[ri, si], dt[ri][:, None])
        L = contrib.sum(axis=1)
    hit = np.isfinite(t_hit)
    if hit.any():
        p = o[hit] + t_hit[hit, None] * d[hit] + 0.5 * vols[0].grid.h * normal[hit]
        e = np.maximum(sh.irradiance(radiance_sh(vols, p), normal[hit]), 0.0)
        L[hit] += albedo[hit] / np.pi * e * T[hit]
    return L


def indirect_image(scene, vols: list[Cascade], params, progress=None) -> np.ndarray:
    """(H, W, 3) indirect radiance of the camera's pixels (indirect_rays, the pixel offsets
    of march_camera), for the GPU family's volumes."""
    per_pixel = int(params["steps"]) * 2

    def march(o, d, off):
        return indirect_rays(scene, vols, o, d, off, params), np.ones(o.shape)

    return march_camera(scene.camera, params, per_pixel, march, progress)[..., :3]


def render(scene, params, progress=None, state=None):
    state = state if state is not None else prepare(scene, params)[0]
    t = time.perf_counter()
    vols = cascades(scene, state, params)
    t_prop = time.perf_counter() - t

    def arrival(k, x, o_ff, normal):
        return shadowmap.light_arrival(scene, state.maps, k, x, params, o_ff, surface_normal=normal)

    march_params = {**params, "stepping": "uniform"}

    def march(o, d, off):
        L, T = shadowmap.march_rays(scene, state.maps.projections, arrival, o, d, off, march_params)
        return L + indirect_rays(scene, vols, o, d, off, params), T

    per_pixel = int(params["steps"]) * (2 + len(scene.lights))
    img = march_camera(scene.camera, params, per_pixel, march, progress)
    return img, info_of(vols, t_prop, state)


def info_of(vols, t_prop: float, state: LPVState) -> dict:
    return {"propagation_seconds": round(t_prop, 6), "cell_sizes": [round(c.grid.h, 6) for c in vols],
            "rsm_flux": state.flux.sum(axis=0).round(6).tolist(),
            "injected_flux": np.asarray(vols[0].injected_flux).round(6).tolist()}


def check(scene, params):
    warnings = shadowmap.point_light_sampling_warnings(scene, "lpv")
    others = [k for k, light in enumerate(scene.lights) if light.kind != "sun"]
    if others:
        warnings.append(f"lpv injects only suns: light(s) {', '.join(map(str, others))} light the scene directly, "
                        "without indirect light")
    if not scene.meshes:
        warnings.append("lpv: the scene has no surfaces to bounce light; only direct light is drawn")
    warnings += resolution_warnings(scene, int(params["steps"]))
    if scene.lights and not all(m.homogeneous for m in scene.media):
        from .raymarch import light_resolution_warnings

        warnings += light_resolution_warnings(scene, int(params["light_steps"]))
    if int(params["cells"]) < MIN_CELLS:
        warnings.append(f"lpv cells={params['cells']} is coarse (< {MIN_CELLS} per side): light leaks through "
                        "walls and spreads sideways over whole cells")
    require_memory(params)
    if scene.meshes:
        lo, hi = scene_box(scene)
        size = float((hi - lo).max())
        n, k = int(params["cells"]), int(params["cascades"])
        h0 = finest_cell(scene, params)
        # not warned: a point inside a cascade takes its light from that cascade alone (only surfaces
        # inside the finest light the points nearest the camera), but on room finest cells of 0.01 to
        # 0.2 m came as near Cycles as one fitted volume (README, "Light propagation volumes")
        h = h0 * 2.0 ** (k - 1)  # the coarsest cascade carries the light furthest
        reach = h * int(params["iterations"])
        if reach < 0.25 * size:
            warnings.append(f"lpv: light travels at most {reach:.2f} m (iterations x cell {h:.2f} m), "
                            f"less than a quarter of the scene's {size:.2f} m")
        if float(params["cell_size"]) > 0:
            far = np.max(np.abs(np.stack([lo, hi]) - scene.camera.position))
            if 0.5 * n * h < far:
                warnings.append(f"lpv: the coarsest cascade ({n * h:.2f} m across, centred on the camera) does not "
                                f"hold the scene (up to {far:.2f} m from the camera): light beyond it is dropped")
    return warnings


def _stability():
    from ..model import builtin_scenes

    room = builtin_scenes.build("room", 24, 18)
    cases = [StabilityCase(f"iterations={n}", room, {"iterations": n, "steps": 16}, n >= 8) for n in (1, 8, 64)]
    # cell sizes 6.2 m / (n - 2): 0.78 m (8 cells), 0.21 m (32: twice the 10 cm walls), 0.10 m (64), 0.066 m
    # (96: 16 iterations then reach 1.1 m, warned), each at 16 iterations
    cases += [StabilityCase(f"cells={n}", room, {"cells": n, "iterations": 16, "steps": 16}, MIN_CELLS <= n <= 64)
              for n in (8, 32, 64, 96)]
    cases.append(StabilityCase("cascades=3", room, {"cascades": 3, "steps": 16}, True))
    # the finest cell from a tenth (0.01 m) to twice (0.2 m) the room's 10 cm walls, enough cascades
    # (doubling) for the coarsest to hold the room around the camera (on room 48x36 against Cycles
    # 33.8-37.3% excess RMSE, one fitted volume 37.4%: README); too few to hold it is warned
    for cell, n, k, inside in ((0.01, 32, 8, True), (0.02, 32, 6, True), (0.05, 32, 4, True), (0.1, 16, 4, True),
                               (0.2, 16, 3, True), (0.01, 16, 4, False)):
        cases.append(StabilityCase(f"cell_size={cell}, cells={n}, cascades={k}", room,
                                   {"cell_size": cell, "cells": n, "cascades": k, "steps": 16}, inside))
    # refused before anything is allocated (memory_estimate: about 5.6 GiB)
    cases.append(StabilityCase("cells=96, cascades=8", room, {"cells": 96, "cascades": 8, "steps": 16}, False))
    return cases


METHOD = MethodSpec(
    name="lpv",
    summary="Light propagation volume: one diffuse bounce of the suns' light through 2-band SH, in the media "
            "and on the surfaces, with shadow-mapped direct light",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="multiple",
    reference="reference",
    prepare=prepare,
    state_params=("map_size", "cells", "rsm_size", "light_steps"),
    sweep=tuple({"steps": n, "iterations": k, "cells": g} for n, k, g in ((16, 8, 16), (32, 16, 32), (64, 16, 32))),
    stability=_stability,
)
