"""``single_reference``: converged single scattering, the ground truth of single-scattering
methods.

Along each camera ray (pixel centres), up to the first opaque surface at s:

    L = T(0, s) L_behind + integral_0^s T(0, t) sigma_s(t) sum_lights p(cos) E_l(t) T_l(t) V_l(t) dt

with T(a, b) = exp(-integral sigma_t), p the Henyey-Greenstein phase of the medium, E_l the
light's unattenuated irradiance (W/m^2), T_l the transmittance toward the light (sun: up to
where the light ray leaves the media's bounding box; point / spot: up to the light) and V_l
the opaque-mesh visibility of the light (meshes shadow the medium: the ``shafts`` scene's
slats draw its shafts). L_behind is the background radiance when the ray escapes, or the
diffuse surface's reflected direct light, albedo / pi * sum_l E_l cos T_l V_l.

Only direct light is scattered: the world (constant background radiance) is seen through
the medium but is NOT scattered in (no ambient in-scattering; every built-in scene has a
black background, and a warning says so when the background is not black).

Quadrature, per light:
- sun: the midpoint rule in t on [t0, t1] with N samples;
- point / spot: the midpoint rule in the equiangular angle theta (Kulla and Fajardo 2012),
  t = delta + b tan(theta), where b is the ray's distance to the light; E dt = I dtheta / b,
  so the 1/r^2 peak of a ray passing close to a light is integrated exactly.
T(0, t) at the samples is the trapezoid sum of sigma_t over the sorted samples; T_l uses M
midpoint samples through the heterogeneous media (homogeneous boxes are attenuated in closed
form). With opaque meshes, V_l is not sampled at the midpoints (a sample lit or dark for its
whole cell makes the rule first order across a shadow edge: smoke_occluded needed 1024
samples per ray): each cell's lit length is integrated, the shadow edges found between the
cells' edges and midpoints by bisection (``lit_cells``), and its sample weighted by that
length at the lit part's centre. Light rays start only from samples with sigma_s > 0 that
the camera still sees (T(0, t) > e^-30) and are not wholly in a mesh's shadow. N and M double together until the image changes by less than
``tol`` (relative L2 norm over the image). The remaining error is estimated by Richardson
extrapolation with the observed order p of the last three levels (error ~ h^p):
error_estimate = change / (2^p - 1), as a relative L2 norm; it is in ``info``.

Surface scattering (``surface_scattering``, off by default): the diffuse surfaces also
reflect the light scattered once by the medium toward them (the referee of Sun et al.'s
diffuse surface term, core/numerics/surface_table.py), albedo / pi times

    E_s(x) = integral_{n . w > 0} L_1(x, w) (n . w) dw,

L_1(x, w) the single-scattered radiance arriving at x from direction w: the in-scattering
integral above on the ray from x along w up to the first opaque surface or the
media's edge (what other surfaces reflect is not included: one scattering event in the
medium, then the reflection). Per light, w = cos gamma l + sin gamma (cos psi e1 + sin psi e2)
around the direction l to the light, dw = sin gamma dgamma dpsi (the 1/gamma peak of the
radiance toward a point light is cancelled), by the midpoint rule on n_gamma x 2 n_gamma
nodes, each ray integrated with SURFACE_RAY_STEPS equiangular samples; n_gamma doubles from
8 until the surface term changes by less than ``surface_tol`` (relative L2 over the surface
pixels); the last change is ``surface_change`` in ``info``.

Specular meshes (``Mesh.specular`` k_s > 0): the BRDF times the cosine is the diffuse
albedo / pi (n . w) plus the normalised Phong lobe k_s (n_exp + 2) / (2 pi) max(0, r . w)^n_exp
for n . w > 0 (r the mirror direction of the camera ray, n_exp from the roughness by
core/numerics/specular_table.py exponent), the BRDF of analytic's specular term: the lights
are reflected through it always, and with ``surface_scattering`` the same hemisphere rays
carry the lobe's weight beside the cosine (the hemisphere clipped, unlike analytic's G_n).
"""

from __future__ import annotations

import numpy as np

from ..errors import MethodRangeError
from ..methods.contract import MethodSpec, Param
from ..model.geometry import intersect_aabb
from ..model.lights import SunLight
from ..numerics.marching import light_segment, occluded, optical_depth, report, row_chunks, surface_hit, tight_bounds


def _scatter_coefficients(scene, x):
    """Per medium: (sigma_s (..., 3), its phase function) at points x (..., 3)."""
    return [(m.density.sample(x)[..., None] * m.sigma_s, m.phase) for m in scene.media]


def _light_transmittance(scene, x, light, steps, bounds=None, visibility=True):
    """T_l * V_l (N, 3), the direction to the light and E for points x (N, 3); the light
    ray is marched inside ``bounds`` (default: the media's bounding box). Without
    ``visibility`` the meshes are not tested (T_l alone: the caller weighs V_l itself)."""
    to_light, dist, e, ta, tb = light_segment(scene, x, light, bounds)
    # homogeneous boxes in closed form, the rest by the midpoint rule
    tau = np.zeros((len(x), 3))
    het = [med for med in scene.media if not med.homogeneous]
    for med in scene.media:
        if med.homogeneous:
            t0, t1 = intersect_aabb(x, to_light, med.density.lo, med.density.hi)
            length = np.maximum(np.minimum(t1, tb) - np.maximum(t0, ta), 0.0)
            tau += (med.density.density * length)[:, None] * med.sigma_t
    if het:
        parts = [(med.density.sample, med.sigma_t) for med in het]

        def extinction(p):
            return sum(f(p)[..., None] * st for f, st in parts)

        tau += optical_depth(extinction, x, to_light, ta, tb, steps)
    tr = np.exp(-tau)
    if visibility:
        tr[occluded(scene, x, to_light, dist)] = 0.0
    return tr, to_light, e


class _Cells:
    """The midpoint rule's n cells on [t0, t1] of rays (R,) in its parameter u (sun: u = t;
    point / spot: the equiangular angle theta, t = delta + b tan(theta)): ``edges`` (R, n + 1),
    ``mid`` (R, n), ``du`` (R, 1); the samples sit at t(mid) with weights du * dt/du."""

    def __init__(self, o, d, t0, t1, light, n):
        k = np.arange(n + 1)
        self.sun = isinstance(light, SunLight)
        if self.sun:
            dt = np.maximum(t1 - t0, 0.0) / n
            self.edges = t0[:, None] + k * dt[:, None]
            self.mid = t0[:, None] + (k[:-1] + 0.5) * dt[:, None]
            self.du = dt[:, None]
            return
        rel = light.position - o
        delta = np.sum(rel * d, axis=-1)
        self.delta, self.b = delta, np.maximum(np.linalg.norm(rel - delta[:, None] * d, axis=-1), 1e-9)
        ta = np.arctan((t0 - delta) / self.b)
        tb = np.arctan((np.maximum(t1, t0) - delta) / self.b)
        dth = (tb - ta) / n
        self.edges = ta[:, None] + k * dth[:, None]
        self.mid = ta[:, None] + (k[:-1] + 0.5) * dth[:, None]
        self.du = dth[:, None]

    def t(self, u, rows=None):
        """Distances t(u): u (R, k), or u (K,) of rays ``rows`` (K,)."""
        if self.sun:
            return u
        delta, b = (self.delta[:, None], self.b[:, None]) if rows is None else (self.delta[rows], self.b[rows])
        return delta + b * np.tan(u)

    def jacobian(self, t, rows=None):
        """dt/du at distances t (shaped as for ``t``)."""
        if self.sun:
            return np.ones_like(t)
        delta, b = (self.delta[:, None], self.b[:, None]) if rows is None else (self.delta[rows], self.b[rows])
        return (b**2 + (t - delta) ** 2) / b


#: bisections locating a shadow edge inside a half cell (to 2^-40 of its length)
EDGE_BISECTIONS = 40


def _lit(scene, light, x):
    """Whether the light reaches points x (N, 3) past the opaque meshes."""
    to_light, dist, _ = light.incident(x)
    return ~occluded(scene, x, np.ascontiguousarray(to_light, float), np.asarray(dist, float))


def lit_cells(scene, o, d, light, cells):
    """The meshes' shadow on the midpoint cells (_Cells) of rays o, d (R, 3): (lit length
    of each cell in u (R, n), the centre of its lit part in u (R, n)). The light is tested
    at the cells' edges and midpoints; where the two ends of a half cell differ, the shadow
    edge between them is found by EDGE_BISECTIONS bisections (one edge per half cell: a
    shadow inside a half cell that does not reach its ends is missed, as the plain midpoint
    rule misses what falls between its samples). Weighing each sample by its cell's lit
    length, placed at the lit part's centre, integrates the visibility exactly up to the
    edges' positions: the rule stays second order across shadow boundaries, where a sample
    lit or dark for its whole cell makes it first order."""
    R, n = cells.mid.shape

    def lit_at(u, rows):
        return _lit(scene, light, o[rows] + cells.t(u, rows)[:, None] * d[rows])

    rows_all = np.broadcast_to(np.arange(R)[:, None], cells.edges.shape)
    v_edge = lit_at(cells.edges.ravel(), rows_all.ravel()).reshape(R, n + 1)
    v_mid = lit_at(cells.mid.ravel(), rows_all[:, :n].ravel()).reshape(R, n)
    length = np.zeros((R, n))
    moment = np.zeros((R, n))
    for lo_u, hi_u, lo_v, hi_v in ((cells.edges[:, :-1], cells.mid, v_edge[:, :-1], v_mid),
                                   (cells.mid, cells.edges[:, 1:], v_mid, v_edge[:, 1:])):
        both = lo_v & hi_v
        length += np.where(both, hi_u - lo_u, 0.0)
        moment += np.where(both, 0.5 * (hi_u - lo_u) * (hi_u + lo_u), 0.0)
        r, c = np.nonzero(lo_v != hi_v)
        if not r.size:
            continue
        a, b, va = lo_u[r, c].copy(), hi_u[r, c].copy(), lo_v[r, c]
        for _ in range(EDGE_BISECTIONS):
            m = 0.5 * (a + b)
            same = lit_at(m, r) == va
            a, b = np.where(same, m, a), np.where(same, b, m)
        edge = 0.5 * (a + b)
        # the lit piece: [lo, edge] when the low end is lit, else [edge, hi]
        p0 = np.where(va, lo_u[r, c], edge)
        p1 = np.where(va, edge, hi_u[r, c])
        np.add.at(length, (r, c), p1 - p0)
        np.add.at(moment, (r, c), 0.5 * (p1 - p0) * (p1 + p0))
    full = v_edge[:, :-1] & v_mid & v_edge[:, 1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = np.where(full, cells.mid, np.where(length > 0, moment / length, cells.mid))
    return np.where(full, np.broadcast_to(cells.du, (R, n)), length), centre


def _inscatter(scene, o, d, t0, t1, light, n, m, bounds=None, exact_shadows=True):
    """integral over [t0, t1] of T(0,t) sigma_s p E T_l V_l dt for one light, (R, 3). With
    meshes and ``exact_shadows`` the visibility V_l is integrated over each cell (lit_cells);
    otherwise it is sampled at the midpoints like the rest."""
    cells = _Cells(o, d, t0, t1, light, n)
    lit = None
    if scene.meshes and exact_shadows:
        lit, u = lit_cells(scene, o, d, light, cells)
        t = cells.t(u)
        w = lit * cells.jacobian(t)
    else:
        t = cells.t(cells.mid)
        w = cells.du * cells.jacobian(t)
    x = o[:, None, :] + t[..., None] * d[:, None, :]
    # T(0, t): trapezoid sum of sigma_t over t0 and the sorted samples
    s_all = scene.extinction(np.concatenate([(o + t0[:, None] * d)[:, None], x], axis=1))
    gaps = np.diff(np.concatenate([t0[:, None], t], axis=1), axis=1)
    tau = np.cumsum(0.5 * (s_all[:, 1:] + s_all[:, :-1]) * gaps[..., None], axis=1)
    R = len(o)
    coeffs = _scatter_coefficients(scene, x)
    # light rays only from samples that can contribute: sigma_s > 0 and the camera still
    # sees them (T(0, t) > e^-30: what is skipped is below 1e-13 of the light's radiance)
    live = (sum(c.sum(axis=-1) for c, _ in coeffs) > 0) & (tau.max(axis=-1) < 30.0)
    if lit is not None:
        live &= lit > 0  # cells wholly in a mesh's shadow
    f = np.zeros((R, n, 3))
    if live.any():
        tr_l, to_light, e = _light_transmittance(scene, x[live], light, m, bounds, visibility=lit is None)
        cos = np.sum(to_light * np.broadcast_to(d[:, None, :], x.shape)[live], axis=-1)
        scat = np.zeros((len(cos), 3))
        for sigma_s, phase in coeffs:
            scat += sigma_s[live] * phase.eval(cos)[..., None]
        f[live] = np.exp(-tau[live]) * scat * e * tr_l * w[live][:, None]
    return f.sum(axis=1)


#: equiangular samples along each hemisphere ray of the surface-scattering quadrature
SURFACE_RAY_STEPS = 32
#: hemisphere rays per numpy chunk
_RAY_CHUNK = 8192


def _light_direction(light, x):
    to_light, _, _ = light.incident(x)
    return np.ascontiguousarray(to_light, float)


def surface_scattered(scene, x, normal, n_gamma: int, m: int, bounds=None, lobe=None):
    """E_s (K, 3) W/m^2 at surface points x (K, 3) with unit normals (K, 3): the light the
    medium scatters once toward them, over the hemisphere (see the module docstring). With
    ``lobe`` = (mirror directions r (K, 3), exponents (K,)): (E_s, P), P (K, 3) the same
    radiance weighted by max(0, r . w)^n_exp instead of n . w."""
    K = len(x)
    out = np.zeros((K, 3))
    spec = np.zeros((K, 3))
    n_psi = 2 * n_gamma
    g = (np.arange(n_gamma) + 0.5) * np.pi / n_gamma
    p = (np.arange(n_psi) + 0.5) * 2.0 * np.pi / n_psi
    gg, pp = np.meshgrid(g, p, indexing="ij")
    gg, pp = gg.ravel(), pp.ravel()
    dw = np.sin(gg) * (np.pi / n_gamma) * (2.0 * np.pi / n_psi)
    lo, hi = scene.bounds() if bounds is None else bounds
    for light in scene.lights:
        ell = _light_direction(light, x)
        helper = np.where(np.abs(ell[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        e1 = np.cross(ell, helper)
        e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
        e2 = np.cross(ell, e1)
        w = (np.cos(gg)[None, :, None] * ell[:, None, :]
             + np.sin(gg)[None, :, None] * (np.cos(pp)[None, :, None] * e1[:, None, :]
                                            + np.sin(pp)[None, :, None] * e2[:, None, :]))
        cos_n = np.sum(w * normal[:, None, :], axis=-1)
        ki, di = np.nonzero(cos_n > 0)
        for a in range(0, len(ki), _RAY_CHUNK):
            k, j = ki[a:a + _RAY_CHUNK], di[a:a + _RAY_CHUNK]
            o, d = x[k], w[k, j]
            t_hit, _, _ = surface_hit(scene, o, d)
            s0, s1 = intersect_aabb(o, d, lo, hi)
            t0, t1 = np.maximum(s0, 0.0), np.minimum(s1, t_hit)
            t1 = np.maximum(t1, t0)
            L = _inscatter(scene, o, d, t0, t1, light, SURFACE_RAY_STEPS, m, bounds)
            np.add.at(out, k, L * (cos_n[k, j] * dw[j])[:, None])
            if lobe is not None:
                weight = np.maximum(np.sum(d * lobe[0][k], axis=-1), 0.0) ** lobe[1][k]
                np.add.at(spec, k, L * (weight * dw[j])[:, None])
    return out if lobe is None else (out, spec)


def specular_lobe(scene, d, normal, mesh):
    """(k_s (K,), mirror directions (K, 3), exponents (K,)) of surface hits of rays d (K, 3)
    on meshes ``mesh`` (K,) (indices into scene.meshes); None when no mesh is specular."""
    from ..numerics import specular_table

    if not any(mm.specular > 0.0 for mm in scene.meshes):
        return None
    k_s = np.array([scene.meshes[i].specular for i in mesh])
    rough = np.array([scene.meshes[i].roughness for i in mesh])
    n_exp = np.array([specular_table.table_key(specular_table.exponent(r)) for r in rough])
    refl = d - 2.0 * np.sum(d * normal, axis=-1, keepdims=True) * normal
    return k_s, refl, n_exp


def radiance(scene, n: int, m: int, progress=None, p0=0.0, p1=1.0, exact_shadows=True):
    """Single-scattering image (H, W, 3) and camera-ray transmittance (H, W, 3) with n
    samples per camera ray (per light) and m per light ray; ``exact_shadows``: the meshes'
    shadows integrated over each cell (lit_cells), else sampled at the midpoints."""
    cam = scene.camera
    H, W = cam.height, cam.width
    o_all, d_all = cam.rays()
    o_all, d_all = o_all.reshape(-1, 3), d_all.reshape(-1, 3)
    L = np.zeros((H * W, 3))
    T = np.ones((H * W, 3))
    per_pixel = max(1, n * (m + 2) * max(1, len(scene.lights)))
    bounds = tight_bounds(scene)
    for rows in row_chunks(H, W, per_pixel):
        sl = slice(rows.start * W, rows.stop * W)
        o, d = o_all[sl], d_all[sl]
        t_hit, normal, albedo, mesh = surface_hit(scene, o, d, with_mesh=True)
        t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
        # only where some density is non-zero (marching.tight_bounds): no samples wasted
        s0, s1 = intersect_aabb(o, d, *bounds)
        t0, t1 = np.maximum(t0, s0), np.minimum(t1, s1)
        inside = t1 > t0
        t0c, t1c = t0.copy(), np.maximum(t1, t0)
        tau = np.zeros((len(o), 3))
        if inside.any():
            tau[inside] = optical_depth(scene.extinction, o[inside], d[inside], t0c[inside], t1c[inside], 2 * n)
        T[sl] = np.exp(-tau)
        acc = np.zeros((len(o), 3))
        if inside.any():
            for light in scene.lights:
                acc[inside] += _inscatter(scene, o[inside], d[inside], t0c[inside], t1c[inside], light, n, m, bounds,
                                          exact_shadows)
        # behind the medium: a diffuse surface lit directly, or the background
        hit = np.isfinite(t_hit)
        behind = np.broadcast_to(scene.background, (len(o), 3)).copy()
        if hit.any():
            xs = o[hit] + t_hit[hit, None] * d[hit]
            xs_off = xs + 1e-6 * np.maximum(1.0, np.abs(xs).max()) * normal[hit]
            surf = np.zeros((int(hit.sum()), 3))
            spec = np.zeros((int(hit.sum()), 3))
            lobe = specular_lobe(scene, d[hit], normal[hit], mesh[hit])
            for light in scene.lights:
                tr_l, to_light, e = _light_transmittance(scene, xs_off, light, m, bounds)
                cos = np.maximum(np.sum(normal[hit] * to_light, axis=-1), 0.0)
                surf += e * tr_l * cos[:, None]
                if lobe is not None:
                    k_s, refl, n_exp = lobe
                    weight = np.where(cos > 0, np.maximum(np.sum(refl * to_light, axis=-1), 0.0) ** n_exp, 0.0)
                    spec += e * tr_l * (k_s * (n_exp + 2.0) / (2.0 * np.pi) * weight)[:, None]
            behind[hit] = albedo[hit] / np.pi * surf + spec
        L[sl] = acc + T[sl] * behind
        report(progress, p0 + (p1 - p0) * rows.stop / H)
    return L.reshape(H, W, 3), T.reshape(H, W, 3)


def rel_change(a, b) -> float:
    """||a - b|| / ||b|| (L2 over all pixels and channels); 0 for two black images."""
    nb = float(np.sqrt(np.sum(b * b)))
    diff = float(np.sqrt(np.sum((a - b) ** 2)))
    return diff / nb if nb > 0 else (0.0 if diff == 0 else np.inf)


def render(scene, params, progress=None):
    tol = float(params["tol"])
    n, m = int(params["start_steps"]), int(params["start_light_steps"])
    max_steps = int(params["max_steps"])
    levels = max(1, int(np.log2(max(1, max_steps // n))) + 1)
    prev, _ = radiance(scene, n, m, progress, 0.0, 1.0 / 4**levels)
    changes = []
    T = None
    k = 0
    while 2 * n <= max_steps:
        n, m = 2 * n, 2 * m
        k += 1
        cur, T = radiance(scene, n, m, progress, 1.0 / 4 ** (levels - k + 1), 1.0 / 4 ** (levels - k))
        changes.append(rel_change(prev, cur))
        prev = cur
        if len(changes) >= 2 and changes[-1] < tol:  # two levels agree: no lucky early stop
            break
    if T is None:
        raise MethodRangeError("single_reference needs max_steps >= 2 * start_steps")
    change = changes[-1]
    if not change < tol:
        raise MethodRangeError(f"single_reference did not converge to {tol} within {max_steps} steps "
                               f"(last change {change:.2e})")
    # Richardson with the observed order (error ~ h^p), p clamped to [0.5, 3]
    order = 2.0
    if len(changes) >= 2 and changes[-1] > 0 and changes[-2] > 0:
        order = float(np.clip(np.log2(changes[-2] / changes[-1]), 0.5, 3.0))
    if params["surface_scattering"]:
        surface, surface_info = surface_term(scene, m, float(params["surface_tol"]), int(params["max_surface_gamma"]))
        prev = prev + surface * T
        info_extra = surface_info
    else:
        info_extra = {}
    img = np.empty(prev.shape[:2] + (4,), np.float32)
    img[..., :3] = prev
    img[..., 3] = 1.0 - T.mean(axis=-1)
    report(progress, 1.0)
    info = {"steps": n, "light_steps": m, "last_change": change, "order": order,
            "error_estimate": change / (2.0**order - 1.0),
            "transmittance": T.astype(np.float32)}  # per channel, for the film (operators/film.py)
    info.update(info_extra)
    return img, info


def surface_term(scene, m: int, tol: float, max_gamma: int):
    """(H, W, 3) albedo / pi E_s (plus the specular lobe's share, specular_lobe) at the
    camera rays' first surfaces (0 elsewhere), not yet attenuated toward the camera, and its
    convergence info: n_gamma doubles from 8 until the term changes by less than ``tol``
    (relative L2 over the image)."""
    cam = scene.camera
    H, W = cam.height, cam.width
    o, d = cam.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t_hit, normal, albedo, mesh = surface_hit(scene, o, d, with_mesh=True)
    hit = np.isfinite(t_hit)
    out = np.zeros((H * W, 3))
    if not hit.any():
        return out.reshape(H, W, 3), {"surface_gamma": 0, "surface_change": 0.0}
    xs = o[hit] + t_hit[hit, None] * d[hit]
    xs = xs + 1e-6 * np.maximum(1.0, np.abs(xs).max()) * normal[hit]
    bounds = tight_bounds(scene)
    lobe = specular_lobe(scene, d[hit], normal[hit], mesh[hit])

    def term(n_gamma):
        if lobe is None:
            return albedo[hit] / np.pi * surface_scattered(scene, xs, normal[hit], n_gamma, m, bounds)
        k_s, refl, n_exp = lobe
        e_s, p_s = surface_scattered(scene, xs, normal[hit], n_gamma, m, bounds, (refl, n_exp))
        return albedo[hit] / np.pi * e_s + (k_s * (n_exp + 2.0) / (2.0 * np.pi))[:, None] * p_s

    n_gamma = 8
    prev = term(n_gamma)
    change = np.inf
    while 2 * n_gamma <= max_gamma:
        n_gamma *= 2
        cur = term(n_gamma)
        change = rel_change(prev, cur)
        prev = cur
        if change < tol:
            break
    if not change < tol:
        raise MethodRangeError(f"single_reference: the surface scattering did not converge to {tol} within "
                               f"{max_gamma} hemisphere rings (last change {change:.2e})")
    out[hit] = prev
    return out.reshape(H, W, 3), {"surface_gamma": n_gamma, "surface_change": change}


def check(scene, params):
    warnings = []
    if np.any(scene.background > 0) and not any(lt.kind == "world_sample" for lt in scene.lights):
        warnings.append("single_reference does not scatter the background's light into the medium "
                        "(it only attenuates it); compare with the path tracer 'reference' for that")
    if not scene.lights:
        warnings.append("the scene has no lights: single scattering is black apart from the background")
    return warnings


METHOD = MethodSpec(
    name="single_reference",
    models=('phase_functions',),
    summary="Converged single scattering (step halving to 0.2%), ground truth of single-scattering methods",
    render=render,
    parameters=(
        Param("tol", 0.002, "relative image change between two step doublings that counts as converged",
              min=1e-6, max=1.0, cost=-1),
        Param("start_steps", 16, "camera-ray samples of the first pass", min=1, max=100_000, cost=+1),
        Param("start_light_steps", 8, "light-ray samples of the first pass", min=1, max=100_000, cost=+1),
        Param("max_steps", 1024, "most camera-ray samples before giving up", min=1, max=1_000_000, cost=+1),
        Param("surface_scattering", False, "diffuse surfaces also reflect the light the medium scatters once "
              "toward them (hemisphere quadrature; the referee of analytic's surface term)"),
        Param("surface_tol", 0.005, "relative change of the surface term between two doublings of the "
              "hemisphere rings that counts as converged", min=1e-6, max=1.0, cost=-1),
        Param("max_surface_gamma", 128, "most hemisphere rings (x twice as many azimuths) before giving up",
              min=8, max=4096, cost=+1),
    ),
    check=check,
    role="single",
    is_reference=True,
    # fixed quality settings for the benchmark: two doublings up to max_steps, accepted at once
    sweep=tuple({"tol": 1.0, "start_steps": n // 4, "start_light_steps": max(1, n // 8), "max_steps": n}
                for n in (8, 32, 128)),
)
