"""Virtual point lights: light paths traced from the lights through the media, a VPL at each
scattering vertex (instant radiosity in participating media, methods.md section 5).

Each path starts at a light chosen with probability P_l proportional to its power estimate:

- sun: a point uniform on the disc of radius R (the bounding sphere of the media's tight
  bounds) facing the sun, flux E pi R^2 / (P_l N) (W), travelling along the sun direction;
- point / spot: a direction w uniform on the sphere, flux 4 pi I(w) / (P_l N) (W), with
  I(w) = E(light + w) |w|^2 the light's intensity (its spot falloff included),

N being the number of paths traced in all. Free flights use delta tracking against the
majorant mu of core/references/path_reference.py (for a homogeneous box mu = sigma_t, so
every tentative collision is real: free-flight sampling). At a real collision x the medium
i is picked with probability P_i = mean sigma_s,i / sum_j mean sigma_s,j and the path's
power becomes beta sigma_s,i / (mean sigma_t P_i) (the albedo for grey media); a VPL is
deposited there with that power, the path's travel direction (its incoming direction) and
the medium's HG g. Then Russian roulette by the albedo (survive with q = mean of that
weight, power / q), an HG-sampled new direction (core/numerics/phase.py), and on. A path
ends when it leaves the media's bounds, meets an opaque mesh (no surface VPLs yet), is
absorbed by the roulette or reaches ``max_depth`` vertices (counted: ``truncated``).
Null collisions weigh sigma_n / mean sigma_n (1 for grey media).

A VPL of power Phi radiates intensity Phi p(cos theta) (W/sr) toward direction w, cos theta
= dot(w_in, w): the gather (core/numerics/vpl_gather.py) sums them. The VPLs stand for every
scattering event of the light, so gathering them gives the second and higher orders; the
first order is raymarch's direct term.

Seeded: paths are traced in batches, batch b drawn from default_rng([seed, b]); the same
seed and count give the same VPLs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import intersect_aabb
from ..model.lights import SunLight
from .collisions import pick_scattering_medium
from .marching import surface_hit, tight_bounds
from .phase import rotate_direction


@dataclass(frozen=True)
class VPLSet:
    """position (K, 3) m; flux (K, 3) W; w_in (K, 3) unit direction the light travelled
    before scattering there; g (K,) HG asymmetry of the medium it scattered in; sigma_t (K,)
    the channel mean of the local extinction (1/m, the clamp radius's unit); depth (K,) its
    vertex number on its path (1: light that scattered once); paths: light paths traced
    (the flux is already divided by it); truncated: paths cut at max_depth."""

    position: np.ndarray
    flux: np.ndarray
    w_in: np.ndarray
    g: np.ndarray
    sigma_t: np.ndarray
    depth: np.ndarray
    paths: int
    truncated: int = 0

    def __len__(self) -> int:
        return len(self.position)

    def take(self, idx) -> VPLSet:
        return VPLSet(self.position[idx], self.flux[idx], self.w_in[idx], self.g[idx], self.sigma_t[idx],
                      self.depth[idx], self.paths, self.truncated)


def majorant(scene) -> float:
    """mu (1/m): sum over media of max density x max channel sigma_t (path_reference's)."""
    from ..references.path_reference import majorant as path_majorant

    return path_majorant(scene)


def light_powers(scene, radius: float) -> np.ndarray:
    """Power estimates (W, channel mean) that choose the light of each path."""
    out = []
    for light in scene.lights:
        if isinstance(light, SunLight):
            out.append(float(np.mean(light.irradiance)) * np.pi * radius * radius)
        else:
            out.append(4.0 * np.pi * float(np.mean(light.intensity)))
    return np.asarray(out, float)


def _start(scene, rng, n, centre, radius, probs):
    """Origins (n, 3), directions (n, 3) and un-normalised flux (n, 3) x N of n paths."""
    pick = rng.choice(len(probs), size=n, p=probs)
    o = np.zeros((n, 3))
    w = np.zeros((n, 3))
    flux = np.zeros((n, 3))
    for li, light in enumerate(scene.lights):
        sel = np.flatnonzero(pick == li)
        if not sel.size:
            continue
        if isinstance(light, SunLight):
            d = light.direction
            r = radius * np.sqrt(rng.random(sel.size))
            phi = 2.0 * np.pi * rng.random(sel.size)
            disc = rotate_direction(np.broadcast_to(d, (sel.size, 3)).copy(), np.zeros(sel.size), phi)
            o[sel] = centre - 2.0 * radius * d + r[:, None] * disc
            w[sel] = d
            flux[sel] = light.irradiance * np.pi * radius * radius / probs[li]
        else:
            z = 1.0 - 2.0 * rng.random(sel.size)
            phi = 2.0 * np.pi * rng.random(sel.size)
            s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
            dirs = np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)
            _, _, e = light.incident(light.position + dirs)  # E at 1 m = intensity with falloff
            o[sel] = light.position
            w[sel] = dirs
            flux[sel] = 4.0 * np.pi * np.asarray(e) / probs[li]
    return o, w, flux


def _coefficients(scene, x):
    sig_t = np.zeros((len(x), 3))
    sig_s = []
    for m in scene.media:
        dens = m.density.sample(x)[:, None]
        sig_t += dens * m.sigma_t
        sig_s.append(dens * m.sigma_s)
    return sig_t, sig_s


def trace_paths(scene, o, w, beta, rng, max_depth: int, bounds):
    """The VPLs of paths starting at o (n, 3) along w (n, 3) with power beta (n, 3):
    (position, flux, w_in, g, sigma_t, depth lists of arrays, truncated count)."""
    lo, hi = bounds
    mu = majorant(scene)
    out = {k: [] for k in ("position", "flux", "w_in", "g", "sigma_t", "depth")}
    truncated = 0
    if mu <= 0 or not len(o):
        return out, truncated
    gs = np.array([m.phase.g if hasattr(m.phase, "g") else 0.0 for m in scene.media])
    pos, dirs, beta = o.copy(), w.copy(), beta.copy()
    depth = np.zeros(len(o), np.int64)

    def segment(p, d):
        t0, t1 = intersect_aabb(p, d, lo, hi)
        ts, _, _ = surface_hit(scene, p, d)
        return np.maximum(t0, 0.0), np.minimum(t1, ts)

    t, tb = segment(pos, dirs)
    act = np.flatnonzero(tb > t)
    while act.size:
        tt = t[act] - np.log1p(-rng.random(act.size)) / mu
        inside = tt < tb[act]
        act, tt = act[inside], tt[inside]
        if not act.size:
            break
        x = pos[act] + tt[:, None] * dirs[act]
        sig_t, sig_s = _coefficients(scene, x)
        mean_t = sig_t.mean(axis=-1)
        real = rng.random(act.size) * mu < mean_t
        null = ~real
        if null.any():
            cn = act[null]
            sig_n = mu - sig_t[null]
            beta[cn] *= sig_n / np.maximum(sig_n.mean(axis=-1, keepdims=True), 1e-300)
            t[cn] = tt[null]
        if not real.any():
            act = act[null]
            continue
        cr, xr = act[real], x[real]
        pick, wgt = pick_scattering_medium(np.stack([s[real] for s in sig_s]), mean_t[real], rng)
        beta[cr] *= wgt
        depth[cr] += 1
        out["position"].append(xr)
        out["flux"].append(beta[cr].copy())
        out["w_in"].append(dirs[cr].copy())
        out["g"].append(gs[pick])
        out["sigma_t"].append(mean_t[real])
        out["depth"].append(depth[cr].copy())
        # Russian roulette by the albedo: analog absorption for grey media
        q = np.clip(wgt.mean(axis=-1), 0.0, 1.0)
        alive = rng.random(cr.size) < q
        beta[cr[alive]] /= q[alive, None]
        cap = depth[cr] >= max_depth
        truncated += int((cap & alive).sum())
        alive &= ~cap
        cos = np.empty(cr.size)
        u = rng.random(cr.size)
        for i in np.unique(pick):
            sel = pick == i
            cos[sel] = scene.media[i].phase.sample(u[sel])
        newd = rotate_direction(dirs[cr], cos, 2.0 * np.pi * rng.random(cr.size))
        go = cr[alive]
        if go.size:
            pos[go], dirs[go] = xr[alive], newd[alive]
            t[go], tb[go] = segment(pos[go], dirs[go])
            go = go[tb[go] > t[go]]
        act = np.concatenate([act[null], go])
    return out, truncated


def generate(scene, count: int, seed: int, max_depth: int = 256, max_paths: int | None = None) -> VPLSet:
    """At least ``count`` VPLs (all the vertices of whole paths; fewer only when
    ``max_paths``, default 64 count + 4096, paths find no medium), seeded."""
    lo, hi = tight_bounds(scene)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    powers = light_powers(scene, radius)
    if not len(powers) or powers.sum() <= 0:
        return _empty()
    probs = powers / powers.sum()
    max_paths = max_paths or 64 * count + 4096
    parts = {k: [] for k in ("position", "flux", "w_in", "g", "sigma_t", "depth")}
    have = paths = truncated = 0
    batch = 0
    while have < count and paths < max_paths:
        if paths == 0:
            n = min(count, 256)
        elif have == 0:  # no path met the medium yet: twice as many
            n = 2 * paths
        else:
            n = int(np.ceil((count - have) / (have / paths) * 1.05))
        n = int(max(1, min(n, max_paths - paths, 1 << 16)))
        rng = np.random.default_rng([seed, batch])
        o, w, flux = _start(scene, rng, n, centre, radius, probs)
        out, tr = trace_paths(scene, o, w, flux, rng, max_depth, (lo, hi))
        for k in parts:
            parts[k] += out[k]
        have += sum(len(a) for a in out["position"])
        paths += n
        truncated += tr
        batch += 1
    if not have:
        return _empty(paths)
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return VPLSet(cat["position"], cat["flux"] / paths, cat["w_in"], cat["g"], cat["sigma_t"], cat["depth"],
                  paths, truncated)


def _empty(paths: int = 0) -> VPLSet:
    z3 = np.zeros((0, 3))
    return VPLSet(z3, z3, z3, np.zeros(0), np.zeros(0), np.zeros(0, np.int64), paths)
