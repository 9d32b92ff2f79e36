"""``shadowmap``: single scattering with opaque shadows from shadow maps (methods.md, 8).

The camera march of ``raymarch`` (core/raymarch.py: energy-conserving steps, the same
pixel offsets u) where the light reaching a sample x from light l is

    E_l(x) V_l(x) T_l(x)

with V_l the shadow-map visibility of the opaque meshes (core/numerics/shadow_maps.py: sun maps
orthographic and fitted to the media and meshes, spot maps perspective; depth bias
``bias`` texels, ``pcf`` = 0 a hard texel test, k >= 1 k x k bilinear comparisons; point
lights are not shadowed, with a warning) and T_l the medium's transmittance toward the
light: for homogeneous boxes in closed form, exp(-sigma_t d rho), rho the length of the
light ray inside the box (up to the light); for the other media a midpoint march of
``light_steps`` samples with the pixel's offset over the light ray's part inside the
media box, as raymarch does.

Camera samples (``stepping``):
- "uniform": ``steps`` samples t_i = t0 + (i + u) dt on [t0, t1], as raymarch;
- "shadow": uniform in the shadow map of the first shadowed light: the ray's segment
  projects to a segment of P texels in the map; n = clamp(ceil(P), 1, steps) intervals
  of equal length in map space, boundaries t(s_i) at s_i = i / n with the perspective-
  correct map t(s) = ((1 - s) t0 / w0 + s t1 / w1) / ((1 - s) / w0 + s / w1) (w the clip
  w of the endpoints; w = 1 for a sun, where this is uniform in t with n per ray), the
  sample of interval i at t(s_i + u / n), its length dt_i = t(s_{i+1}) - t(s_i).
  A spot's near / far rays thus get samples spaced as the map's texels.
The march stops before a sample where max_c T < ``threshold``, like raymarch.

Surfaces behind the medium are shaded diffusely with the same V_l T_l (looked up one texel
off the surface along its normal, toward the camera's side) times the camera ray's T.

gpu_shaders/shadowmap.glsl runs the same samples in float32 on the maps that
gpu_shaders/shadow_map_raster.py rasterises (equal to the numpy maps on >= 99.5% of the
texels, tests/test_shadow_maps.py).
"""

from __future__ import annotations

import time

import numpy as np

from ..numerics import shadow_maps
from ..numerics.equiangular import equiangular_lights
from ..numerics.marching import CHUNK_SAMPLES, light_segment, march_camera, occluded, resolution_warnings, surface_hit
from ..numerics.phase import henyey_greenstein
from .contract import MethodSpec, Param, StabilityCase
from .raymarch import MARCH_PARAMETERS, light_resolution_warnings, step_weight

STEPPING = ("uniform", "shadow")
MAX_PCF = 8

MAP_SIZE = Param("map_size", 1024, "shadow map texels per side", min=shadow_maps.MIN_SIZE, max=shadow_maps.MAX_SIZE,
                 cost=+1)
BIAS = Param("bias", 1.0, "depth bias of the shadow test, in texels", min=0.0, max=64.0)
PCF = Param("pcf", 1, "percentage-closer filtering: 0 a hard texel test, k >= 1 k x k bilinear comparisons",
            min=0, max=MAX_PCF, cost=+1)
EDGES = ("filtered", "traced", "boxes")
MAX_BOX_SHADOWS = 16
EDGES_PARAM = Param("edges", "filtered", "shadow edges: the map's filtered texels; 'traced': where the texels "
                    "under the filter disagree, the shadow ray is traced against the meshes (exact edges); 'boxes': "
                    "as 'traced', and when the first light is a sun and every mesh an axis-aligned box (at most "
                    f"{MAX_BOX_SHADOWS}), the medium's shadow intervals along each camera ray in closed form",
                    choices=EDGES)
MAX_EDGE_SEARCH = 12
EDGE_SEARCH = Param("edge_search", 0, "bisections locating a shadow edge inside a camera step (the visibility is "
                    "looked up at both ends of each step and at its sample; 0: at the sample only)",
                    min=0, max=MAX_EDGE_SEARCH, cost=+1)
STEPPING_PARAM = Param("stepping", "uniform", "camera samples uniform along the ray, or uniform in shadow-map space",
                       choices=STEPPING)
PARAMETERS = (*MARCH_PARAMETERS[:2], MAP_SIZE, BIAS, PCF, EDGES_PARAM, EDGE_SEARCH, STEPPING_PARAM, *MARCH_PARAMETERS[2:])


# --------------------------------------------------------------------------- light side


def medium_transmittance(scene, x, to_light, ta, tb, light_steps: int, off) -> np.ndarray:
    """T (K, 3) from points x (K, 3) toward the light along unit to_light over [ta, tb]
    (the light ray inside the media box): boxes in closed form, the rest marched."""
    tau = np.zeros(x.shape)
    het = [m for m in scene.media if not m.homogeneous]
    for med in scene.media:
        if med.homogeneous:
            from ..model.geometry import intersect_aabb

            b0, b1 = intersect_aabb(x, to_light, med.density.lo, med.density.hi)
            length = np.maximum(np.minimum(b1, tb) - np.maximum(b0, ta), 0.0)
            tau += (med.density.density * length)[:, None] * med.sigma_t
    if het:
        n = int(light_steps)
        per = max(1, CHUNK_SAMPLES // n)
        for a in range(0, len(x), per):
            s = slice(a, a + per)
            length = np.maximum(tb[s] - ta[s], 0.0)
            dt = length / n
            t = ta[s, None] + (np.arange(n) + off[s, None]) * dt[:, None]
            p = x[s, None, :] + t[..., None] * to_light[s, None, :]
            acc = np.zeros((len(t), 3))
            for med in het:
                acc += med.density.sample(p).sum(axis=-1)[:, None] * med.sigma_t
            tau[s] += acc * dt[:, None]
    return np.exp(-tau)


def light_arrival(scene, maps, k: int, x, params, off, surface_normal=None, shadowed=True):
    """For light k at points x (K, 3): (to_light (K, 3), E V T (K, 3)) where V is the shadow
    map's visibility (left out when not ``shadowed``) and T the medium's transmittance."""
    light = scene.lights[k]
    to_light, dist, e, ta, tb = light_segment(scene, x, light)
    tl = medium_transmittance(scene, x, to_light, ta, tb, int(params["light_steps"]), off)
    lp, m = maps.projections[k], maps.maps[k]
    if lp is not None and shadowed:
        q = x
        if surface_normal is not None:  # one texel off the surface against self-shadowing
            q = x + surface_normal * lp.bias_metres(1.0, x)[:, None]
        v = shadow_maps.lookup(m, lp, q, float(params["bias"]), int(params["pcf"]))
        if params.get("edges", "filtered") != "filtered":
            v = traced_edges(scene, m, lp, q, to_light, dist, v, params)
        tl = tl * v[:, None]
    return to_light, e * tl


def visibility(scene, maps, k: int, x, params):
    """V (K,) of light k at points x (K, 3) (light_arrival's), None for an unshadowed light."""
    lp, m = maps.projections[k], maps.maps[k]
    if lp is None:
        return None
    v = shadow_maps.lookup(m, lp, x, float(params["bias"]), int(params["pcf"]))
    if params.get("edges", "filtered") != "filtered":
        to_light, dist, _, _, _ = light_segment(scene, x, scene.lights[k])
        v = traced_edges(scene, m, lp, x, to_light, dist, v, params)
    return v


def occluder_rows(meshes) -> np.ndarray:
    """(2 n, 4) rows per mesh: (lo, 1 when the mesh is exactly its axis-aligned box, else 0)
    and (hi, 0): the GPU's traced edges test a box mesh by its slabs, any other mesh whose box
    the ray meets by its triangles."""
    rows = np.zeros((2 * max(1, len(meshes)), 4), np.float32)
    for i, mesh in enumerate(meshes):
        tri = mesh.triangles()
        lo, hi = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
        rows[2 * i, :3], rows[2 * i + 1, :3] = lo, hi
        rows[2 * i, 3] = float(is_box(tri, lo, hi))
    return rows


def is_box(tri: np.ndarray, lo, hi) -> bool:
    """Whether triangles (F, 3, 3) are the surface of the box [lo, hi]: every triangle in one
    face's plane, the areas in each face plane summing to that face's area."""
    size = np.asarray(hi, float) - np.asarray(lo, float)
    if len(tri) == 0 or np.any(size <= 0):
        return False
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=-1)
    tol = 1e-9 * max(1.0, float(np.abs(tri).max()))
    covered = np.zeros(len(tri), bool)
    for axis in range(3):
        face_area = size[(axis + 1) % 3] * size[(axis + 2) % 3]
        for plane in (lo[axis], hi[axis]):
            on = np.all(np.abs(tri[:, :, axis] - plane) <= tol, axis=1)
            if abs(area[on].sum() - face_area) > 1e-6 * face_area:
                return False
            covered |= on
    return bool(covered.all())


def box_shadows_apply(scene, params) -> bool:
    """Whether ``edges="boxes"`` computes light 0's shadows in the medium in closed form: a sun
    first, 1..MAX_BOX_SHADOWS meshes, each its axis-aligned box."""
    return (params.get("edges", "filtered") == "boxes" and bool(scene.lights) and scene.lights[0].kind == "sun"
            and 0 < len(scene.meshes) <= MAX_BOX_SHADOWS and bool(np.all(occluder_rows(scene.meshes)[0::2, 3])))


def sun_box_shadows(o, d, to_light, lo, hi):
    """[t_in, t_out] (R, B) each of rays o + t d (R, 3) in the shadow of the boxes [lo, hi]
    (B, 3) lit from the unit direction to_light (3,); t_in > t_out when never: the t for which
    some s >= 0 puts o + t d + s to_light in the box, a 2-D linear program solved by pairing
    every lower bound on s with every upper one."""
    r = len(o)
    t_lo, t_hi = np.full((r, len(lo)), -np.inf), np.full((r, len(lo)), np.inf)
    lowers, uppers = [(np.zeros((1, 1)), np.zeros((1, 1)))], []
    for k in range(3):
        ok, dk, lk = o[:, k, None], d[:, k, None], float(to_light[k])
        if abs(lk) > 1e-12:  # s between (lo - o - t d) / l and (hi - o - t d) / l
            p1, p2 = ((lo[None, :, k] - ok) / lk, -dk / lk), ((hi[None, :, k] - ok) / lk, -dk / lk)
            lowers.append(p1 if lk > 0 else p2)
            uppers.append(p2 if lk > 0 else p1)
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo[None, :, k] - ok) / dk, (hi[None, :, k] - ok) / dk
        moving = np.abs(dk) > 0
        t_lo = np.where(moving, np.maximum(t_lo, np.minimum(ta, tb)), t_lo)
        t_hi = np.where(moving, np.minimum(t_hi, np.maximum(ta, tb)), t_hi)
        inside = (ok >= lo[None, :, k]) & (ok <= hi[None, :, k])
        t_hi = np.where(~moving & ~inside, -np.inf, t_hi)
    for a_i, b_i in lowers:
        for c_j, e_j in uppers:
            coef, rhs = b_i - e_j, c_j - a_i  # (b_i - e_j) t <= c_j - a_i
            coef, rhs = np.broadcast_to(coef, t_lo.shape), np.broadcast_to(rhs, t_lo.shape)
            with np.errstate(divide="ignore", invalid="ignore"):
                bound = rhs / coef
            t_hi = np.where(coef > 1e-15, np.minimum(t_hi, bound), t_hi)
            t_lo = np.where(coef < -1e-15, np.maximum(t_lo, bound), t_lo)
            t_hi = np.where((np.abs(coef) <= 1e-15) & (rhs < 0), -np.inf, t_hi)
    return t_lo, t_hi


def shadow_pieces(t_lo, t_hi, t0, t1):
    """Disjoint pieces (R, B) covering the union of the intervals [t_lo, t_hi] (R, B) inside
    [t0, t1] (R,): sorted by start, piece j = [max(start_j, the largest end before it), end_j]."""
    lo, hi = np.maximum(t_lo, t0[:, None]), np.minimum(t_hi, t1[:, None])
    empty = ~(hi > lo)
    lo, hi = np.where(empty, np.inf, lo), np.where(empty, -np.inf, hi)
    order = np.argsort(lo, axis=1, kind="stable")
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    before = np.maximum.accumulate(np.concatenate([np.full((len(lo), 1), -np.inf), hi[:, :-1]], axis=1), axis=1)
    return np.maximum(lo, before), hi


def shadowed_weight(pieces, a, b, sig_t):
    """The integral of exp(-sigma_t (s - a)) over the parts of the steps [a, b] (K,) inside the
    pieces (K, P) (K, 3)."""
    p_lo, p_hi = pieces
    w = np.zeros(sig_t.shape)
    for j in range(p_lo.shape[1]):
        pa, pb = np.clip(p_lo[:, j], a, b), np.clip(p_hi[:, j], a, b)
        inside = pb > pa
        if inside.any():
            w += np.where(inside[:, None], step_weight(sig_t, (pb - a)[:, None]) - step_weight(sig_t, (pa - a)[:, None]),
                          0.0)
    return w


def traced_edges(scene, depth_map, lp, q, to_light, dist, v, params):
    """Visibility with exact edges: where the map's texels under the filter footprint (pcf
    x pcf bilinear taps, at least one) disagree, the shadow ray is traced against the meshes."""
    pcf = max(1, int(params["pcf"]))
    band = v if int(params["pcf"]) >= 1 else shadow_maps.lookup(depth_map, lp, q, float(params["bias"]), pcf)
    near = (band > 0.0) & (band < 1.0)
    if not near.any():
        return v
    v = np.array(v, float)
    v[near] = ~occluded(scene, q[near], to_light[near], np.broadcast_to(dist, near.shape)[near])
    return v


# --------------------------------------------------------------------------- camera side


def first_shadowed(projections):
    return next((k for k, p in enumerate(projections) if p is not None), None)


def camera_samples(lp, o, d, t0, t1, steps: int, off, stepping: str, with_start: bool = False):
    """Sample distances t (R, steps), interval lengths dt (R, steps) and which samples are
    used (R, steps) (see the module docstring); with_start: also where each interval starts
    (R, steps)."""
    r = len(o)
    i = np.arange(steps)
    if stepping == "uniform" or lp is None:
        length = np.maximum(t1 - t0, 0.0)
        dt = length / steps
        t = t0[:, None] + (i + off[:, None]) * dt[:, None]
        out = t, np.broadcast_to(dt[:, None], t.shape).copy(), np.ones((r, steps), bool)
        return out + (t0[:, None] + i * dt[:, None],) if with_start else out
    a = o + np.maximum(t0, 0.0)[:, None] * d
    b = o + np.maximum(t1, t0)[:, None] * d
    ca, cb = lp.clip(a), lp.clip(b)
    w0, w1 = ca[:, 3], cb[:, 3]
    good = (w0 > 1e-9) & (w1 > 1e-9)
    w0s, w1s = np.where(good, w0, 1.0), np.where(good, w1, 1.0)
    span = (cb[:, :2] / w1s[:, None] - ca[:, :2] / w0s[:, None]) * 0.5 * lp.size
    texels = np.linalg.norm(span, axis=-1)
    n = np.where(good, np.clip(np.ceil(texels), 1, steps), steps).astype(np.int64)

    def t_of(s):
        num = (1 - s) * (t0 / w0s)[:, None] + s * (t1 / w1s)[:, None]
        den = (1 - s) / w0s[:, None] + s / w1s[:, None]
        return num / den

    nn = n[:, None].astype(float)
    used = i[None, :] < n[:, None]
    s_lo = np.minimum(i[None, :], nn) / nn
    s_hi = np.minimum(i[None, :] + 1, nn) / nn
    s_mid = np.minimum((i[None, :] + off[:, None]) / nn, 1.0)
    t = t_of(s_mid)
    start = t_of(s_lo)
    dt = np.where(used, t_of(s_hi) - start, 0.0)
    return (t, dt, used, start) if with_start else (t, dt, used)


def edge_weights(vis, o, d, a, t, b, va, vt, vb, sig_t, levels: int):
    """sum over the step's pieces of V times the integral of exp(-sigma_t (s - a)) over the
    piece (K, 3), for camera steps [a, b] (K,) with their sample at t: the visibility vis(x)
    (K,) is known at a, t and b (va, vt, vb); each half [a, t], [t, b] whose ends differ is
    cut where V crosses the mean of its ends, found by ``levels`` bisections, and V is
    taken constant on each piece (an edge in each half at most)."""
    def edge(lo, hi, v_lo, v_hi):
        cut = np.abs(v_hi - v_lo) > 1e-6
        e = np.array(t, float)
        if cut.any():
            lo, hi, v_lo, v_hi = lo[cut], hi[cut], v_lo[cut], v_hi[cut]
            level = 0.5 * (v_lo + v_hi)
            for _ in range(levels):
                mid = 0.5 * (lo + hi)
                vm = vis(o[cut] + mid[:, None] * d[cut])
                up = (vm - level) * (v_hi - v_lo) > 0.0  # mid is on hi's side
                hi = np.where(up, mid, hi)
                lo = np.where(up, lo, mid)
            e[cut] = 0.5 * (lo + hi)
        return e

    e1, e2 = edge(a, t, va, vt), edge(t, b, vt, vb)

    def w(p, q):
        return np.exp(-sig_t * (p - a)[:, None]) * step_weight(sig_t, (q - p)[:, None])

    return va[:, None] * w(a, e1) + vt[:, None] * w(e1, e2) + vb[:, None] * w(e2, b)


def march_rays(scene, projections, arrival, o, d, off, params, visibility=None, boxes=None):
    """Radiance (N, 3) and transmittance (N, 3) of rays (N, 3) with offsets off (N,).

    projections: per light its LightProjection or None (the first one drives "shadow"
    stepping); arrival(k, x, off, surface_normal) -> (to_light, E V T): the light provider
    (light_arrival here, the deep shadow map in core/methods/dsm.py). With ``visibility``
    (k, x) -> V (K,) or None (unshadowed light) and ``edge_search`` > 0, arrival leaves V out
    in the medium and each step's V is integrated piecewise (edge_weights). With ``boxes`` (lo, hi)
    (B, 3), light 0 (a sun) is shadowed in the medium by those boxes in closed form
    (sun_box_shadows) and arrival leaves its V out there."""
    steps = int(params["steps"])
    thr = float(params["threshold"])
    t_hit, normal, albedo = surface_hit(scene, o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    k0 = first_shadowed(projections)
    lp = projections[k0] if k0 is not None else None
    levels = int(params.get("edge_search", 0)) if visibility is not None else 0
    t, dt, used, start = camera_samples(lp, o, d, t0, t1, steps, off, params["stepping"], with_start=True)
    x = o[:, None, :] + t[..., None] * d[:, None, :]
    live = used & (t1 > t0)[:, None]
    dens = np.zeros((len(scene.media),) + t.shape)
    sig_t = np.zeros(t.shape + (3,))
    for m, med in enumerate(scene.media):
        if live.any():
            dens[m][live] = med.density.sample(x[live])
        sig_t += dens[m][..., None] * med.sigma_t
    tau_step = np.where(live[..., None], sig_t * dt[..., None], 0.0)
    tau_before = np.cumsum(tau_step, axis=1) - tau_step
    T_before = np.exp(-tau_before)
    run = T_before.max(axis=-1) >= thr
    T = np.exp(-np.sum(np.where(run[..., None], tau_step, 0.0), axis=1))
    L = np.zeros(o.shape)
    scat = run & live & (dens.sum(axis=0) > 0)
    pieces = None
    if boxes is not None:
        pieces = shadow_pieces(*sun_box_shadows(o, d, -scene.lights[0].direction, *boxes), t0, t1)
    if scat.any() and scene.lights:
        ri, si = np.nonzero(scat)
        xs, ds = x[ri, si], d[ri]
        S = np.zeros(xs.shape)
        st, dts = sig_t[ri, si], dt[ri, si]
        plain = step_weight(st, dts[:, None])
        for k in range(len(scene.lights)):
            to_light, arriving = arrival(k, xs, off[ri], None)
            cos = np.sum(to_light * ds, axis=-1)
            coef = np.zeros(xs.shape)
            for m, med in enumerate(scene.media):
                coef += (dens[m][ri, si] * henyey_greenstein(cos, med.g))[:, None] * med.sigma_s
            if k == 0 and pieces is not None:
                a = start[ri, si]
                lit = np.maximum(plain - shadowed_weight((pieces[0][ri], pieces[1][ri]), a, a + dts, st), 0.0)
                S += coef * arriving * lit
                continue
            v_at = (lambda x, k=k: visibility(k, x)) if levels else None
            vt = v_at(xs) if levels else None
            if vt is None:
                S += coef * arriving * plain
                continue
            a, b = start[ri, si], start[ri, si] + dts
            oo = o[ri]
            va, vb = v_at(oo + a[:, None] * ds), v_at(oo + b[:, None] * ds)
            S += coef * arriving * edge_weights(v_at, oo, ds, a, t[ri, si], b, va, vt, vb, st, levels)
        contrib = np.zeros(t.shape + (3,))
        contrib[ri, si] = T_before[ri, si] * S
        L = contrib.sum(axis=1)
    behind = np.broadcast_to(scene.background, o.shape).copy()
    hit = np.isfinite(t_hit)
    if hit.any():
        p = o[hit] + t_hit[hit, None] * d[hit]
        surf = np.zeros(p.shape)
        for k in range(len(scene.lights)):
            to_light, arriving = arrival(k, p, off[hit], normal[hit])
            cos = np.maximum(np.sum(normal[hit] * to_light, axis=-1), 0.0)
            surf += albedo[hit] / np.pi * arriving * cos[:, None]
        behind[hit] = surf
    return L + T * behind, T


# --------------------------------------------------------------------------- method


def prepare(scene, params, progress=None):
    """(the shadow maps of every light, info): they depend on the lights, meshes, media
    bounds and ``map_size``, not on the camera."""
    t = time.perf_counter()
    maps = shadow_maps.build(scene, int(params["map_size"]))
    return maps, {"map_seconds": round(time.perf_counter() - t, 6)}


def render(scene, params, progress=None, state=None):
    maps = state if state is not None else prepare(scene, params)[0]
    refine = int(params["edge_search"]) > 0 and bool(scene.meshes)  # without meshes every V is 1
    closed = box_shadows_apply(scene, params)
    boxes = None
    if closed:
        corners = [m.triangles().reshape(-1, 3) for m in scene.meshes]
        boxes = (np.array([c.min(axis=0) for c in corners]), np.array([c.max(axis=0) for c in corners]))

    def arrival(k, x, o_ff, normal):
        in_medium = normal is None
        return light_arrival(scene, maps, k, x, params, o_ff, surface_normal=normal,
                             shadowed=not in_medium or not (refine or (closed and k == 0)))

    def vis(k, x):
        return visibility(scene, maps, k, x, params)

    return march_image(scene, maps.projections, arrival, params, progress, visibility=vis if refine else None,
                       boxes=boxes)


def march_image(scene, projections, arrival, params, progress=None, visibility=None, boxes=None):
    """The (H, W, 4) image of march_rays over the camera's pixels (pixel offsets per
    ``offset`` and ``seed``)."""
    per_pixel = int(params["steps"]) * (1 + len(scene.lights))
    return march_camera(scene.camera, params, per_pixel,
                        lambda o, d, off: march_rays(scene, projections, arrival, o, d, off, params, visibility,
                                                     boxes),
                        progress)


def point_light_sampling_warnings(scene, method: str) -> list[str]:
    """The shadow methods' march spaces its samples evenly: near a point or spot light
    inside the medium it misses the peak of the in-scattered light (fog_point: 21.6% at
    128 steps), which raymarch samples equiangularly."""
    inside = [k for k, eq in enumerate(equiangular_lights(scene, "auto")) if eq]
    if not inside:
        return []
    return [(f"{method} spaces its samples evenly: it under-samples the in-scattering near point/spot light(s) "
             f"{', '.join(map(str, inside))} inside the medium (raymarch samples them equiangularly)")]


def check(scene, params):
    warnings = point_light_sampling_warnings(scene, "shadowmap")
    points = [k for k, light in enumerate(scene.lights) if light.kind == "point"]
    if points and scene.meshes:
        warnings.append(f"shadowmap does not shadow point lights (light(s) {', '.join(map(str, points))}): "
                        "their light passes through opaque meshes")
    spots = [k for k, light in enumerate(scene.lights)
             if light.kind == "spot" and light.spot_size > shadow_maps.MAX_SPOT_ANGLE]
    if spots and scene.meshes:
        warnings.append(f"spot light(s) {', '.join(map(str, spots))} are wider than the shadow map's "
                        f"{np.degrees(shadow_maps.MAX_SPOT_ANGLE):.0f} degrees: unshadowed beyond it")
    if int(params["map_size"]) < 256 and scene.meshes:
        warnings.append(f"shadowmap map_size={params['map_size']} is coarse (< 256 texels): "
                        "expect errors above 5% at shadow edges")
    if params.get("edges") == "boxes" and scene.meshes and not box_shadows_apply(scene, params):
        warnings.append("edges='boxes' needs a sun as the first light and at most "
                        f"{MAX_BOX_SHADOWS} meshes that are axis-aligned boxes: traced edges are used instead")
    warnings += resolution_warnings(scene, int(params["steps"]))
    if scene.lights and not all(m.homogeneous for m in scene.media):
        warnings += light_resolution_warnings(scene, int(params["light_steps"]))
    if not scene.lights:
        warnings.append("the scene has no lights: only the attenuated background is drawn")
    return warnings


def _stability():
    from ..model import builtin_scenes
    from ..model.geometry import Mesh
    from ..model.lights import SunLight
    from ..model.scene import Scene

    base = builtin_scenes.build("shafts", 32, 24)
    cases = [StabilityCase(f"steps={n}", base, {"steps": n}, n >= 8) for n in (1, 4, 16)]
    cases += [StabilityCase(f"map_size={n}", base, {"map_size": n}, n >= 256) for n in (16, 64)]
    cases += [StabilityCase("bias=0, pcf=0", base, {"bias": 0.0, "pcf": 0}, True)]
    cases += [StabilityCase(f"edges=traced, edge_search={e}, steps=8", base,
                            {"edges": "traced", "edge_search": e, "steps": 8}, True) for e in (1, MAX_EDGE_SEARCH)]
    cases += [StabilityCase("edges=boxes, steps=8", base, {"edges": "boxes", "steps": 8}, True)]
    # a sun grazing the plate: 2 degrees above the horizon
    grazing = SunLight(builtin_scenes.sun_direction(2.0, 90.0), 5.0)
    cases.append(StabilityCase("sun grazing the plate (2 deg)", Scene(base.camera, (grazing,), base.media,
                                                                      base.meshes, name="shafts_grazing"),
                               {}, True))
    thin = Mesh.box((-2.0, -2.0, 3.0), (2.0, 2.0, 3.0 + 1e-4), albedo=0.4, name="foil")
    cases.append(StabilityCase("plate 0.1 mm thick", Scene(base.camera, base.lights, base.media, (thin,),
                                                           name="shafts_foil"), {}, True))
    return cases


METHOD = MethodSpec(
    name="shadowmap",
    summary="Single scattering with opaque shadows from shadow maps (sun: orthographic, spot: perspective)",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="single",
    reference="single_reference",
    prepare=prepare,
    state_params=("map_size", "edges"),
    # box shadows in closed form where they apply, else traced edges with the edge search (scenes
    # with meshes; elsewhere the plain march); maps of 1024^2 at least: at 512^2 room's walls seen
    # edge-on fall between texel centres (16% off)
    sweep=tuple({"steps": n, "light_steps": m, "map_size": s, "edges": "boxes", "edge_search": e} for n, m, s, e in
                ((2, 2, 1024, 3), (4, 2, 1024, 3), (6, 2, 1024, 3), (8, 4, 1024, 3), (12, 4, 1024, 3),
                 (16, 8, 1024, 4), (32, 8, 1024, 4), (64, 16, 2048, 4), (128, 32, 2048, 4))),
    stability=_stability,
)
