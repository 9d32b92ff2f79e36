"""Gathering virtual point lights (core/numerics/vpl_generation.py) along camera rays.

At a point x seen along the unit direction d, the light the VPLs k scatter toward the camera is

    S_c(x) = sum_m dens_m(x) sigma_s,m sum_k p_m(dot(w_k, -d)) Phi_k p_k(dot(w_in,k, w_k))
             T(y_k, x) / max(r_k, r_c,k)^2                                   (W/(m^3 sr))

with r_k = |x - y_k|, w_k = (x - y_k) / r_k, T(y_k, x) from a midpoint march of
``transmittance_steps`` samples on the segment (one for a single homogeneous box: exact), and the
clamp radius r_c,k = clamp / sigma_t(y_k) (``clamp`` in mean free paths at the VPL; 0 turns the
clamp off, the distance then floored at 1e-6 m so an image stays finite).

Energy lost to the clamp: for one VPL in an infinite homogeneous medium, the share of its
power that the clamped gather misses is (x = sigma_t r_c)

    f(x) = 1 - e^-x - (2 - e^-x (x^2 + 2 x + 2)) / x^2     (2x/3 for small x; 0.47 at x = 1).

Compensation (after Engelhardt et al. 2012, "approximate bias compensation", which assumes a
locally homogeneous medium): within r_c of x the VPLs stand for the medium's scattered
source j(y), taken as j(x), isotropic. The gather misses sigma_s/sigma_t f j(x) = a f j(x), and
j(x) = j_d(x) + j_c(x) + a f j(x) (direct, clamped indirect and the missed part itself), so

    comp(x) = a f (j_d(x) + j_c(x)) / (1 - a f),      a = sigma_s(x) / sigma_t(x) per channel,

with j_d, j_c the direct and clamped VPL in-scattering with the isotropic phase 1/(4 pi) at x in
place of the camera's. f = f(clamp): in local mean free paths x = clamp wherever the medium is
homogeneous around the VPLs. Exact in an infinite homogeneous medium at equilibrium (a test).
Where the medium is not homogeneous within r_c of x, a f becomes h a f, h = homogeneity(x) in
[0, 1] (14 density probes at r_c / 2): at the medium's thin edge there are no VPLs outside it,
and the uncorrected compensation made the silhouette of ``smoke`` 2-5% brighter than the
unclamped estimate (24x24, 16 seeds of 1024 VPLs).

Indirect resolution (``indirect_scale`` s): the gather runs on a camera with the same frustum
at 1/s of the pixels (reduced_camera) and upsample() brings it to the image, bilinear and
guided by the opacity (the ratio L / alpha, the mean source along the ray, is interpolated).

Interleaved sampling anchored to the world: a sample x belongs to group
pcg_hash(cell) mod k^2 of the world cell floor(x / cell) (a cubic lattice of side ``cell``
metres) and gathers only the VPLs of that group (VPL k is in group k mod k^2) times k^2. Two
views see the same VPLs at the same point of the medium, unlike a k x k pixel tile, which
slides over the medium when the camera turns. The geometry-aware blur (``blur``) then averages
the indirect image over a (2 floor(k/2) + 1)^2 window weighted by the similarity of the pixels'
mean scattering depths.

The camera march: ``gather_steps`` midpoint samples on the medium interval (clipped by the first
opaque surface), the energy-conserving step weight of core/methods/raymarch.py, the march's T
before each sample, stopping below ``threshold`` as raymarch does.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .marching import CHUNK_SAMPLES, row_chunks, sample_distances, surface_hit
from .noise import pcg_hash
from .phase import ISOTROPIC, henyey_greenstein

#: the distance floor of the unclamped gather (m)
R_FLOOR = 1e-6


def clamp_loss(x):
    """f(x): share of a VPL's power the clamp 1 / max(r, r_c)^2 misses, x = sigma_t r_c, in an
    infinite homogeneous medium (a series below x = 1e-3, where the closed form cancels)."""
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        closed = 1.0 - np.exp(-x) - (2.0 - np.exp(-x) * (x * x + 2.0 * x + 2.0)) / (x * x)
    series = 2.0 * x / 3.0 - x * x / 4.0 + x ** 3 / 15.0
    return np.where(x < 1e-3, series, closed)


def hg_per_vpl(cos, g):
    """HG phase (..., K) with a per-VPL g (K,)."""
    g = np.asarray(g, float)
    denom = 1.0 + g * g - 2.0 * g * cos
    return (1.0 - g * g) / (4.0 * np.pi * denom * np.sqrt(denom))


def emitting(vpls, isotropic_from: int):
    """The VPL set as the gather uses it: with ``isotropic_from`` n > 0 the VPLs at path vertex n
    or deeper emit isotropically (g 0). After about 1 / (1 - g) scatterings a path's direction
    has forgotten where it came from, so at a point the VPLs' incoming directions are spread
    nearly evenly and their summed emission is nearly isotropic; each VPL's own forward lobe (45x
    the isotropic 1/(4 pi) at g = 0.8) is then noise. Biased where the light still flows one way
    (near the lit edge, or low orders); 0: off."""
    n = int(isotropic_from)
    if n <= 0 or not len(vpls):
        return vpls
    return dataclasses.replace(vpls, g=np.where(vpls.depth >= n, 0.0, vpls.g))


def world_group(x, cell: float, groups: int) -> np.ndarray:
    """Interleaving group (...,) of points x (..., 3): pcg_hash of their world cell mod groups."""
    if groups <= 1:
        return np.zeros(x.shape[:-1], np.int64)
    c = np.floor(np.asarray(x, np.float32) / np.float32(cell)).astype(np.int64)
    h = pcg_hash(c[..., 0] ^ pcg_hash(c[..., 1] ^ pcg_hash(c[..., 2])).astype(np.int64))
    return (h % np.uint32(groups)).astype(np.int64)


def vpl_groups(n: int, groups: int) -> np.ndarray:
    return np.arange(n) % max(1, groups)


def gather_points(scene, x, d, vpls, clamp: float, transmittance_steps: int, scale: float = 1.0):
    """For points x (P, 3) seen along d (P, 3) and a VPL set: (S_c (P, 3), J_c (P, 3)), the
    clamped VPL light scattered toward -d and the same with the isotropic phase at x
    (W/(m^3 sr)), times ``scale``."""
    P, K = len(x), len(vpls)
    S = np.zeros((P, 3))
    J = np.zeros((P, 3))
    if not P or not K:
        return S, J
    sig_s = [m.sigma_s for m in scene.media]
    dens = np.stack([m.density.sample(x) for m in scene.media])  # (M, P)
    rc = np.where(vpls.sigma_t > 0, clamp / np.maximum(vpls.sigma_t, 1e-30), 0.0)
    floor2 = np.maximum(rc, R_FLOOR) ** 2
    steps = max(1, int(transmittance_steps))
    per = max(1, CHUNK_SAMPLES // (K * (steps + 1)))
    frac = (np.arange(steps) + 0.5) / steps
    for a in range(0, P, per):
        s = slice(a, a + per)
        xs = x[s]
        v = xs[:, None, :] - vpls.position[None]  # (p, K, 3) from the VPL to x
        r2 = np.sum(v * v, axis=-1)
        r = np.sqrt(r2)
        w = v / np.maximum(r, 1e-30)[..., None]
        pts = vpls.position[None, :, None, :] + frac[None, None, :, None] * v[:, :, None, :]
        tau = scene.extinction(pts.reshape(-1, 3)).reshape(pts.shape[:3] + (3,)).sum(axis=2)
        tau *= (r / steps)[..., None]
        emit = hg_per_vpl(np.sum(vpls.w_in[None] * w, axis=-1), vpls.g)  # (p, K)
        base = (emit / np.maximum(r2, floor2))[..., None] * vpls.flux[None] * np.exp(-tau)  # (p, K, 3)
        iso = base.sum(axis=1)
        cos_cam = -np.sum(w * d[s, None, :], axis=-1)  # dot(w_k, -d)
        for m, med in enumerate(scene.media):
            dm = dens[m, s]
            if not np.any(dm):
                continue
            ph = henyey_greenstein(cos_cam, med.phase.g)
            S[s] += dm[:, None] * sig_s[m] * np.einsum("pk,pkc->pc", ph, base)
            J[s] += dm[:, None] * sig_s[m] * ISOTROPIC * iso
    return S * scale, J * scale


def gather_interleaved(scene, x, d, vpls, clamp, transmittance_steps, interleave: int, cell: float):
    """gather_points with world-anchored interleaving over interleave^2 groups."""
    groups = max(1, int(interleave)) ** 2
    if groups == 1:
        return gather_points(scene, x, d, vpls, clamp, transmittance_steps)
    gx = world_group(x, cell, groups)
    gv = vpl_groups(len(vpls), groups)
    S = np.zeros((len(x), 3))
    J = np.zeros((len(x), 3))
    for g in range(groups):
        ps, ks = np.flatnonzero(gx == g), np.flatnonzero(gv == g)
        if ps.size and ks.size:
            S[ps], J[ps] = gather_points(scene, x[ps], d[ps], vpls.take(ks), clamp, transmittance_steps, groups)
    return S, J


def direct_isotropic(scene, x, light_steps: int):
    """j_d (P, 3): sum over lights of E T_l / (4 pi) times sigma_s at x (the direct source,
    isotropic), light-marched as raymarch marches (core/methods/raymarch.py)."""
    from ..methods.raymarch import light_transmittance

    out = np.zeros((len(x), 3))
    sig_s = np.zeros((len(x), 3))
    for m in scene.media:
        sig_s += m.density.sample(x)[:, None] * m.sigma_s
    for light in scene.lights:
        _, e, tl = light_transmittance(scene, x, light, light_steps, np.full(len(x), 0.5))
        out += e * tl
    return out * sig_s * ISOTROPIC


#: the homogeneity probes' directions: the 6 axes and the 8 cube diagonals (unit)
PROBES = np.concatenate([np.vstack([np.eye(3), -np.eye(3)]),
                         np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) / np.sqrt(3.0)])


def homogeneity(scene, x, sigma_t, clamp: float) -> np.ndarray:
    """h (P,) in [0, 1]: how far the medium around x (P, 3) is as dense as at x (sigma_t (P,),
    the channel mean) within the clamp radius r_c = clamp / sigma_t, the share the
    compensation assumes: the mean over PROBES directions w of min(1, sigma_t(x + r_c w / 2) /
    sigma_t(x)). 1 in a homogeneous medium; about 1/2 at the medium's edge (no VPLs outside
    it, so the clamp misses only the inner half of the ball); toward 0 in a thin wisp whose
    r_c reaches past it."""
    sig = np.asarray(sigma_t, float)
    rc = np.where(sig > 0, clamp / np.maximum(sig, 1e-30), 0.0)
    probes = x[:, None, :] + 0.5 * rc[:, None, None] * PROBES[None]
    around = scene.extinction(probes.reshape(-1, 3)).mean(axis=-1).reshape(len(x), len(PROBES))
    return np.where(sig > 0, np.minimum(1.0, around / np.maximum(sig, 1e-30)[:, None]).mean(axis=1), 0.0)


def coefficients(scene, x):
    sig_t = np.zeros((len(x), 3))
    sig_s = np.zeros((len(x), 3))
    for m in scene.media:
        dm = m.density.sample(x)[:, None]
        sig_t += dm * m.sigma_t
        sig_s += dm * m.sigma_s
    return sig_t, sig_s


def camera_samples(scene, o, d, steps: int):
    """The gather's camera march of rays o, d (N, 3): (t0, t1 (N,) the medium interval
    clipped by the first opaque hit, t (N, steps) midpoint distances, dt (N,), x (N, steps, 3),
    sigma_t and sigma_s (N, steps, 3))."""
    t_hit, _, _ = surface_hit(scene, o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    t, dt = sample_distances(t0, t1, steps, 0.5)
    x = o[:, None, :] + t[..., None] * d[:, None, :]
    sig_t, sig_s = coefficients(scene, x.reshape(-1, 3))
    return t0, t1, t, dt, x, sig_t.reshape(t.shape + (3,)), sig_s.reshape(t.shape + (3,))


def march_indirect(scene, o, d, vpls, params):
    """Indirect radiance (N, 3) of camera rays o, d (N, 3) and their mean scattering depth
    (N,) (m, the blur's geometry; 0 where nothing scatters)."""
    from ..methods.raymarch import step_weight

    thr = float(params["threshold"])
    t0, t1, t, dt, x, sig_t, sig_s = camera_samples(scene, o, d, int(params["gather_steps"]))
    tau = sig_t * dt[:, None, None]
    T_before = np.exp(-(np.cumsum(tau, axis=1) - tau))
    live = (T_before.max(axis=-1) >= thr) & (t1 > t0)[:, None] & (sig_s.max(axis=-1) > 0)
    L = np.zeros(o.shape)
    depth = np.zeros(len(o))
    if not live.any() or not len(vpls):
        return L, depth
    ri, si = np.nonzero(live)
    xs, ds = x[ri, si], d[ri]
    clamp = float(params["clamp"])
    vpls = emitting(vpls, int(params["isotropic_from"]))
    S, J = gather_interleaved(scene, xs, ds, vpls, clamp, transmittance_steps(scene, params),
                              int(params["interleave"]), cell_size(scene, params))
    if params["compensate"] and clamp > 0:
        a = sig_s[ri, si] / np.maximum(sig_t[ri, si], 1e-30)
        af = a * float(clamp_loss(clamp)) * homogeneity(scene, xs, sig_t[ri, si].mean(axis=-1), clamp)[:, None]
        jd = direct_isotropic(scene, xs, int(params["light_steps"]))
        S = S + af * (jd + J) / (1.0 - af)
    wgt = T_before[ri, si] * step_weight(sig_t[ri, si], dt[ri][:, None])
    contrib = S * wgt
    np.add.at(L, ri, contrib)
    lum = contrib.mean(axis=-1)
    num = np.zeros(len(o))
    den = np.zeros(len(o))
    np.add.at(num, ri, lum * t[ri, si])
    np.add.at(den, ri, lum)
    depth = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    return L, depth


def transmittance_steps(scene, params) -> int:
    """Samples of the VPL-to-point march: ``transmittance_steps``, or 1 for a single
    homogeneous box, where both ends lie inside the (convex) box and one midpoint is exact."""
    if len(scene.media) == 1 and scene.media[0].homogeneous and scene.media[0].density.kind == "box":
        return 1
    return int(params["transmittance_steps"])


def cell_size(scene, params) -> float:
    """The interleaving lattice's side (m): ``cell``, or (0: auto) the media box diagonal / 48."""
    c = float(params["cell"])
    if c > 0:
        return c
    lo, hi = scene.bounds()
    return float(np.linalg.norm(hi - lo)) / 48.0


def geometry_blur(indirect: np.ndarray, depth: np.ndarray, interleave: int, sharpness: float = 10.0):
    """Average the indirect image (H, W, 3) over a (2 floor(k/2) + 1)^2 window, each
    neighbour weighted by exp(-sharpness |depth_q - depth_p| / depth_p) (depths: the pixels'
    mean scattering distances, m): a volume's 'geometry' is where along the ray it scatters."""
    r = max(1, int(interleave) // 2)
    H, W = depth.shape
    pad_i = np.pad(indirect, ((r, r), (r, r), (0, 0)), mode="edge")
    pad_d = np.pad(depth, r, mode="edge")
    num = np.zeros_like(indirect)
    den = np.zeros(depth.shape)
    ref = np.maximum(depth, 1e-6)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            dq = pad_d[r + dy:r + dy + H, r + dx:r + dx + W]
            w = np.exp(-sharpness * np.abs(dq - depth) / ref)
            w = np.where((depth > 0) == (dq > 0), w, 0.0)
            num += w[..., None] * pad_i[r + dy:r + dy + H, r + dx:r + dx + W]
            den += w
    return np.where(den[..., None] > 0, num / np.maximum(den, 1e-30)[..., None], indirect)


def reduced_camera(cam, scale: int):
    """The camera of the indirect pass: the same frustum at ceil(W / scale) x ceil(H / scale)
    pixels (square pixels; ``cam`` itself for scale 1 or a crop, whose tiles must shoot the
    one-shot image's rays)."""
    if int(scale) <= 1 or cam.tile is not None:
        return cam
    return cam.with_resolution(-(-cam.width // int(scale)), -(-cam.height // int(scale)))


def opacity(scene, steps: int) -> np.ndarray:
    """(H, W) 1 - channel-mean T of the gather's camera march of ``scene.camera`` (the guide
    of the upsampling: the same samples the indirect light was gathered at)."""
    cam = scene.camera
    o, d = cam.rays()
    out = np.zeros(cam.height * cam.width)
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    for rows in row_chunks(cam.height, cam.width, steps):
        s = slice(rows.start * cam.width, rows.stop * cam.width)
        _, _, _, dt, _, sig_t, _ = camera_samples(scene, o[s], d[s], steps)
        out[s] = 1.0 - np.exp(-sig_t.sum(axis=1) * dt[:, None]).mean(axis=-1)
    return out.reshape(cam.height, cam.width)


def upsample(indirect, alpha_low, low, full, alpha_full):
    """The indirect image (h, w, 3) of camera ``low`` at the pixels of camera ``full`` (same
    frustum): bilinear in the low image, guided by the opacity, L(p) = alpha(p) sum_i w_i L_i /
    sum_i w_i alpha_i (the four low pixels i around p, bilinear weights w_i, alpha_i their
    opacity, alpha(p) the full image's): the ratio L / alpha is the mean source along the ray,
    smooth where L is not (at the silhouette), so the light does not bleed past the medium's
    edge."""
    h, w = alpha_low.shape
    H, W = full.height, full.width
    k = w / W  # low pixels per full pixel (both axes: the same frustum, square pixels)
    px = (np.arange(W) + 0.5 - W / 2) * k + w / 2 - 0.5
    py = (np.arange(H) + 0.5 - H / 2) * k + h / 2 - 0.5
    x0 = np.clip(np.floor(px).astype(int), 0, w - 1)
    y0 = np.clip(np.floor(py).astype(int), 0, h - 1)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx = np.clip(px - x0, 0.0, 1.0)[None, :]
    fy = np.clip(py - y0, 0.0, 1.0)[:, None]
    num = np.zeros((H, W, 3))
    den = np.zeros((H, W))
    for yy, wy in ((y0, 1 - fy), (y1, fy)):
        for xx, wx in ((x0, 1 - fx), (x1, fx)):
            wgt = wy * wx
            num += wgt[..., None] * indirect[yy[:, None], xx[None, :]]
            den += wgt * alpha_low[yy[:, None], xx[None, :]]
    return np.where(den[..., None] > 1e-6, num * (alpha_full / np.maximum(den, 1e-6))[..., None], num)
