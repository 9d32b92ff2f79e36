"""``reference``: multiple scattering, a volumetric path tracer (the ground truth of
multiple-scattering methods).

It solves the radiative transfer equation with delta lights, opaque diffuse meshes and a
constant background, unbiased apart from the bounce cap (``max_bounces``, counted in
``info["truncated_paths"]``):

- free flights: delta tracking (Woodcock) against one constant majorant
  mu = sum over media of max density * max_channel sigma_t (1/m) in the media's bounding box.
  A tentative collision at x is real with probability P_r = mean_c sigma_t(x) / mu; the
  throughput is then multiplied by sigma_s_i(x) / (mean sigma_t(x) P_i) for the medium i chosen
  with probability P_i = mean sigma_s_i / sum_j mean sigma_s_j (absorption is taken as a
  weight, not a termination). A null collision multiplies it by sigma_n / mean sigma_n with
  sigma_n = mu - sigma_t. For grey media (every built-in scene) all null weights are 1 and
  a real collision weighs the albedo: analog delta tracking.
- next-event estimation: one shadow ray per light, transmittance by ratio tracking,
  T *= 1 - sigma_t / mu_h per tentative collision against the heterogeneous media's own
  majorant mu_h (with Russian roulette once T < 0.1), times the closed form exp(-sigma_t
  length) of the homogeneous boxes (ratio tracking in a box whose majorant equals its
  sigma_t would give T = 0 or 1 only), blocked by opaque meshes. Suns: at every real collision, beta * p_HG(cos) * E * T.
  Point and spot lights: NEE at a collision near the light has infinite variance (E ~ 1/r^2),
  so instead every free-flight segment takes one equiangular sample toward each point light
  (Kulla and Fajardo 2012), whose pdf cancels the 1/r^2 (see _Tracer.segment_nee).
  Surfaces: beta * albedo / pi * E cos * T for every light.
- new directions: Henyey-Greenstein sampling (core/numerics/phase.py) in the medium, cosine-weighted
  hemisphere on surfaces; the weight p / pdf is 1 (HG) and albedo (surface).
- Russian roulette after ``rr_depth`` bounces: survive with q = min(1, max_c beta).
- escapes add beta * background (the world lights the medium from every direction).

Pixels are sampled at their centres, like every other method (camera.rays()), so edges
match pixel for pixel; noise is the only difference from the exact image.

The renderer is a wavefront: all paths of a pass (pixels x spp_per_pass) advance one
tentative collision per iteration in numpy, shadow rays in a second pool alongside. Passes
run until ``spp`` samples or, after at least ``min_spp`` (the estimate of the noise is
itself unreliable with few samples), until the estimated relative noise falls below
``target_noise``: noise = sqrt(mean stderr^2) / sqrt(mean L^2) over the pixels the medium
covers (alpha > 1e-3), the relative RMSE the image is expected to have against the exact
one. ``info`` holds ``spp``, ``noise`` and ``stderr`` (H, W, 3), the per-pixel standard
error of the mean. Each pass p uses the generator default_rng([seed, p]): the same seed and
pass size give the same image.

Hybrid mode (``hybrid``, the default): the image is split exactly into the part light
reaches the camera with at most one scattering or surface event (attenuated background,
directly lit surfaces, single scattering) and the rest. The first part is the converged
quadrature of ``single_reference`` (tolerance ``single_tol``; its error estimate is in
info["single_error_estimate"]); the path tracer adds only the rest (no next-event estimate at
the first vertex, no escape before it). This removes the noise of single scattering, most
of all the 1/r^2 spikes of point lights seen through fog, which have infinite variance
for a path tracer. ``hybrid=false`` is the plain path tracer.

alpha = 1 - mean T of the camera ray is computed deterministically (a midpoint march with
about four samples per voxel), not estimated.
"""

from __future__ import annotations

import numpy as np

from ..methods.contract import MethodSpec, Param
from ..model.geometry import intersect_aabb
from ..model.lights import SunLight
from ..numerics.collisions import pick_scattering_medium
from ..numerics.marching import light_segment, occluded, optical_depth, report, row_chunks, surface_hit, tight_bounds
from ..numerics.phase import rotate_direction as _frame_rotate
from .absorption_reference import start_steps

#: ratio-tracking transmittance below which shadow rays play Russian roulette
SHADOW_RR = 0.1
#: the medium-coverage mask used for the noise estimate
ALPHA_MASK = 1e-3


def majorant(scene) -> float:
    """mu (1/m): an upper bound of max_c sigma_t over the media's bounding box."""
    return float(sum(m.density.max_density * float(np.max(m.sigma_t)) for m in scene.media))


class _Tracer:
    """One pass of the wavefront path tracer."""

    def __init__(self, scene, params, rng):
        self.scene = scene
        self.rng = rng
        self.mu = max(majorant(scene), 1e-30)  # an empty medium: every flight passes through
        self.lo, self.hi = tight_bounds(scene)
        self.max_bounces = int(params["max_bounces"])
        self.rr_depth = int(params["rr_depth"])
        # hybrid: vertex 0's direct light and the depth-0 escape come from the quadrature
        self.skip_first = bool(params["hybrid"])
        self.truncated = 0
        self.events = 0
        self.bg = scene.background
        # the shadow-ray pool: origins, directions, t, t_end, weight, owning path, 2nd leg
        self.sh = None
        # homogeneous boxes are attenuated in closed form on shadow rays; ratio tracking
        # handles the rest against their own majorant (mu_shadow, 0 when there is none)
        self.dens = [m.density.sample for m in scene.media]
        self.box_media = [m for m in scene.media if m.homogeneous]
        self.het_media = [m for m in scene.media if not m.homogeneous]
        self.mu_shadow = float(sum(m.density.max_density * float(np.max(m.sigma_t)) for m in self.het_media))
        self.point_lights = [lt for lt in scene.lights if not isinstance(lt, SunLight)]
        # world samples (core/world_light.py) stand for the background, which escapes add already
        self.sun_lights = [lt for lt in scene.lights if isinstance(lt, SunLight) and lt.kind != "world_sample"]

    # ---------------------------------------------------------------- media

    def coefficients(self, x):
        """sigma_t (N, 3) and per medium sigma_s (N, 3) at points x (N, 3)."""
        sig_t = np.zeros(x.shape[:-1] + (3,))
        sig_s = []
        for m, f in zip(self.scene.media, self.dens):
            dens = f(x)[..., None]
            sig_t += dens * m.sigma_t
            sig_s.append(dens * m.sigma_s)
        return sig_t, sig_s

    # ---------------------------------------------------------------- segments

    def segment(self, o, d, primary=False):
        """(t start, t end in the medium, t of the opaque surface (inf), normal, albedo)."""
        ts, normal, albedo = surface_hit(self.scene, o, d)
        t0, t1 = intersect_aabb(o, d, self.lo, self.hi)
        t0, t1 = np.maximum(t0, 0.0), np.minimum(t1, ts)
        if primary:  # the camera's clipping range, as scene.medium_interval applies it
            cam = self.scene.camera
            t0, t1 = np.maximum(t0, cam.clip_start), np.minimum(t1, cam.clip_end)
        return np.minimum(t0, t1), t1, ts, normal, albedo

    # ---------------------------------------------------------------- shadow rays

    def _box_transmittance(self, x, w, ta, tb):
        """exp(-tau) (N, 3) of the homogeneous box media along x + t w, t in [ta, tb]:
        exact, so shadow rays track only the heterogeneous media."""
        tau = np.zeros((len(x), 3))
        for m in self.box_media:
            t0, t1 = intersect_aabb(x, w, m.density.lo, m.density.hi)
            length = np.maximum(np.minimum(t1, tb) - np.maximum(t0, ta), 0.0)
            tau += (m.density.density * length)[:, None] * m.sigma_t
        return np.exp(-tau)

    def _queue(self, new):
        if self.box_media:
            new["tr"] = new["tr"] * self._box_transmittance(new["x"], new["w"], new["t"], new["tb"])
            two = new["next"]
            if two.any():
                new["tr"][two] *= self._box_transmittance(new["x2"][two], new["w2"][two], new["ta2"][two], new["tb2"][two])
        if self.sh is None:
            self.sh = new
        else:
            self.sh = {key: np.concatenate([self.sh[key], new[key]]) for key in new}

    def add_shadow_rays(self, x, owner, beta_f, lights_weight, lights=None):
        """Queue one shadow ray per light from x (N, 3); lights_weight(to_light, e)
        returns the unshadowed contribution factor (N, 3) multiplying beta_f."""
        for light in self.scene.lights if lights is None else lights:
            w, dist, e, ta, tb = light_segment(self.scene, x, light, (self.lo, self.hi))
            contrib = beta_f * lights_weight(w, e)
            keep = np.any(contrib > 0, axis=-1) & ~occluded(self.scene, x, w, dist)
            if not keep.any():
                continue
            k = np.flatnonzero(keep)
            n = len(k)
            self._queue({"x": x[k], "w": w[k], "t": np.minimum(ta[k], tb[k]), "tb": tb[k],
                         "c": contrib[k], "tr": np.ones((n, 3)), "owner": owner[k],
                         "next": np.zeros(n, bool), "x2": np.zeros((n, 3)), "w2": np.zeros((n, 3)),
                         "ta2": np.zeros(n), "tb2": np.zeros(n)})

    def segment_nee(self, idx, pos, dirs, beta, t0, t1):
        """Point and spot lights: for each new free-flight segment [t0, t1] of paths idx,
        one equiangular sample t_e (pdf b / ((theta_b - theta_a) (b^2 + (t - delta)^2)),
        Kulla and Fajardo 2012) of the light scattered toward the path there:
        beta T(t0, t_e) sum_i sigma_s,i p_i E T_l V / pdf. This replaces next-event estimation
        at the collisions for these lights: its 1/r^2 cancels against the pdf, where NEE at a
        collision near the light has infinite variance. T(t0, t_e) and T_l are two ratio-
        tracked legs of one shadow ray."""
        ok = t1[idx] > t0[idx]
        if not ok.any() or not self.point_lights:
            return
        idx = idx[ok]
        o, d, a, b_end = pos[idx], dirs[idx], t0[idx], t1[idx]
        for light in self.point_lights:
            rel = light.position - o
            delta = np.sum(rel * d, axis=-1)
            bb = np.maximum(np.linalg.norm(rel - delta[:, None] * d, axis=-1), 1e-9)
            th_a, th_b = np.arctan((a - delta) / bb), np.arctan((b_end - delta) / bb)
            th = th_a + self.rng.random(idx.size) * (th_b - th_a)
            te = np.clip(delta + bb * np.tan(th), a, b_end)
            inv_pdf = (th_b - th_a) * (bb * bb + (te - delta) ** 2) / bb
            xe = o + te[:, None] * d
            w, dist, e, ta2, tb2 = light_segment(self.scene, xe, light, (self.lo, self.hi))
            cos = np.sum(w * d, axis=-1)
            scat = np.zeros((idx.size, 3))
            for m, f in zip(self.scene.media, self.dens):
                scat += f(xe)[..., None] * m.sigma_s * m.phase.eval(cos)[:, None]
            c = beta[idx] * scat * e * inv_pdf[:, None]
            keep = np.any(c > 0, axis=-1) & ~occluded(self.scene, xe, w, dist)
            if not keep.any():
                continue
            k = np.flatnonzero(keep)
            n = len(k)
            self._queue({"x": o[k], "w": d[k], "t": a[k], "tb": te[k], "c": c[k], "tr": np.ones((n, 3)),
                         "owner": idx[k], "next": np.ones(n, bool), "x2": xe[k], "w2": w[k],
                         "ta2": np.minimum(ta2[k], tb2[k]), "tb2": tb2[k]})

    def step_shadows(self, L):
        """Advance every shadow ray by one ratio-tracking step; finished ones add to L
        (or, at the end of a first leg, turn toward the light)."""
        sh = self.sh
        if sh is None or len(sh["t"]) == 0:
            return
        n = len(sh["t"])
        if self.mu_shadow > 0:
            t = sh["t"] - np.log1p(-self.rng.random(n)) / self.mu_shadow
        else:
            t = np.full(n, np.inf)
        done = t >= sh["tb"]
        turn = done & sh["next"]
        fin = done & ~sh["next"]
        if fin.any():
            np.add.at(L, sh["owner"][fin], sh["c"][fin] * sh["tr"][fin])
        if turn.any():  # the first leg reached the scattering point: continue to the light
            sh["x"][turn], sh["w"][turn] = sh["x2"][turn], sh["w2"][turn]
            t[turn], sh["tb"][turn] = sh["ta2"][turn], sh["tb2"][turn]
            sh["next"][turn] = False
        go = ~done
        tr = sh["tr"].copy()
        alive = turn.copy()
        if go.any():
            x = sh["x"][go] + t[go, None] * sh["w"][go]
            sig_t = np.zeros((len(x), 3))
            for m, f in zip(self.scene.media, self.dens):
                if not m.homogeneous:
                    sig_t += f(x)[..., None] * m.sigma_t
            tg = tr[go] * np.clip(1.0 - sig_t / self.mu_shadow, 0.0, 1.0)
            # Russian roulette on weak shadow rays keeps dense media cheap, unbiased
            m = tg.max(axis=-1)
            weak = m < SHADOW_RR
            live = m > 0
            if weak.any():
                q = m[weak] / SHADOW_RR
                surv = self.rng.random(int(weak.sum())) < q
                tg[weak] /= np.maximum(q, 1e-300)[:, None]
                live[np.flatnonzero(weak)[~surv]] = False
            tr[go] = tg
            alive[np.flatnonzero(go)[live]] = True
        idx = np.flatnonzero(alive)
        if idx.size:
            self.sh = {key: (t if key == "t" else tr if key == "tr" else v)[idx] for key, v in sh.items()}
        else:
            self.sh = None

    # ---------------------------------------------------------------- paths

    def trace(self, o, d):
        """Radiance (N, 3) of the paths starting at o along d (N, 3)."""
        n = len(o)
        L = np.zeros((n, 3))
        pos, dirs = o.copy(), d.copy()
        beta = np.ones((n, 3))
        depth = np.zeros(n, np.int64)
        t, tb, ts, nrm, alb = self.segment(pos, dirs, primary=True)
        act = np.arange(n)  # indices of live paths
        if not self.skip_first:
            self.segment_nee(act, pos, dirs, beta, t, tb)
        mu = self.mu
        while act.size or (self.sh is not None and len(self.sh["t"])):
            if act.size:
                act = self._advance(act, L, pos, dirs, beta, depth, t, tb, ts, nrm, alb, mu)
            self.step_shadows(L)
        return L

    def _advance(self, act, L, pos, dirs, beta, depth, t, tb, ts, nrm, alb, mu):
        rng = self.rng
        tt = t[act] - np.log1p(-rng.random(act.size)) / mu
        passed = tt >= tb[act]
        keep = np.ones(act.size, bool)
        # ---- left the medium: a surface or the background
        if passed.any():
            p = act[passed]
            surf = np.isfinite(ts[p])
            esc = p[~surf]
            if self.skip_first:
                esc = esc[depth[esc] > 0]
            if esc.size:
                L[esc] += beta[esc] * self.bg
            keep[np.flatnonzero(passed)[~surf]] = False
            s = p[surf]
            if s.size:
                x = pos[s] + ts[s, None] * dirs[s]
                n = nrm[s]
                x = x + 1e-6 * np.maximum(1.0, np.abs(x).max()) * n
                a = alb[s]
                nee = depth[s] > 0 if self.skip_first else np.ones(s.size, bool)
                if nee.any():
                    nn = n[nee]
                    self.add_shadow_rays(x[nee], s[nee], beta[s[nee]] * a[nee] / np.pi,
                                         lambda w, e: e * np.maximum(np.sum(nn * w, axis=-1), 0.0)[:, None])
                # cosine-weighted bounce: weight albedo
                u1, u2 = rng.random(s.size), rng.random(s.size)
                newd = _frame_rotate(n, np.sqrt(u1), 2 * np.pi * u2)
                beta[s] *= a
                ok = self._bounce(s, x, newd, pos, dirs, beta, depth, t, tb, ts, nrm, alb)
                keep[np.flatnonzero(passed)[surf][~ok]] = False
        # ---- a tentative collision inside the medium
        inn = ~passed
        if inn.any():
            c = act[inn]
            tc = tt[inn]
            x = pos[c] + tc[:, None] * dirs[c]
            sig_t, sig_s = self.coefficients(x)
            mean_t = sig_t.mean(axis=-1)
            real = rng.random(c.size) * mu < mean_t
            null = ~real
            if null.any():
                cn = c[null]
                sig_n = mu - sig_t[null]
                beta[cn] *= sig_n / np.maximum(sig_n.mean(axis=-1, keepdims=True), 1e-300)
                t[cn] = tc[null]
            if real.any():
                cr = c[real]
                xr = x[real]
                self.events += cr.size
                # choose the scattering medium in proportion to its mean sigma_s
                pick, w = pick_scattering_medium(np.stack([s[real] for s in sig_s]), mean_t[real], rng)
                beta[cr] *= w
                phases = [m.phase for m in self.scene.media]
                d_in = dirs[cr]

                def phase_weight(wl, e, d_in=d_in, pick=pick):
                    cos = np.sum(wl * d_in, axis=-1)
                    ph = np.empty(len(cos))
                    for i in np.unique(pick):
                        sel = pick == i
                        ph[sel] = phases[i].eval(cos[sel])
                    return e * ph[:, None]

                # suns: next-event estimation here; point lights: segment_nee did it
                nee = depth[cr] > 0 if self.skip_first else np.ones(cr.size, bool)
                if nee.any() and self.sun_lights:
                    self.add_shadow_rays(xr[nee], cr[nee], beta[cr[nee]],
                                         lambda wl, e: phase_weight(wl, e, d_in[nee], pick[nee]), self.sun_lights)
                cos = np.empty(cr.size)
                u = rng.random(cr.size)
                for i in np.unique(pick):
                    sel = pick == i
                    cos[sel] = phases[i].sample(u[sel])
                newd = _frame_rotate(d_in, cos, 2 * np.pi * rng.random(cr.size))
                ok = self._bounce(cr, xr, newd, pos, dirs, beta, depth, t, tb, ts, nrm, alb)
                keep[np.flatnonzero(inn)[real][~ok]] = False
        return act[keep]

    def _bounce(self, idx, x, newd, pos, dirs, beta, depth, t, tb, ts, nrm, alb):
        """Start new segments for paths idx at x along newd; returns which survive."""
        depth[idx] += 1
        ok = np.any(beta[idx] > 0, axis=-1)
        rr = depth[idx] > self.rr_depth
        if rr.any():
            q = np.minimum(1.0, beta[idx].max(axis=-1))
            surv = self.rng.random(idx.size) < q
            ok &= ~rr | surv
            sel = rr & surv
            beta[idx[sel]] /= q[sel, None]
        cap = depth[idx] >= self.max_bounces
        self.truncated += int((cap & ok).sum())
        ok &= ~cap
        j = idx[ok]
        if j.size:
            pos[j], dirs[j] = x[ok], newd[ok]
            t[j], tb[j], ts[j], nrm[j], alb[j] = self.segment(pos[j], dirs[j])
            self.segment_nee(j, pos, dirs, beta, t, tb)
        return ok


def medium_mask(alpha: np.ndarray) -> np.ndarray:
    return alpha > ALPHA_MASK


def noise_level(mean: np.ndarray, stderr: np.ndarray, mask: np.ndarray) -> float:
    """Expected relative RMSE of ``mean`` against the exact image: sqrt(mean stderr^2) /
    sqrt(mean mean^2) over the mask."""
    if not mask.any():
        mask = np.ones(mask.shape, bool)
    den = float(np.sqrt(np.mean(mean[mask] ** 2)))
    num = float(np.sqrt(np.mean(stderr[mask] ** 2)))
    return num / den if den > 0 else (0.0 if num == 0 else np.inf)


def camera_transmittance(scene, steps: int) -> np.ndarray:
    """T (H, W, 3) of the camera rays (up to the first opaque surface), midpoint rule with
    ``steps`` samples (about four per voxel along the box diagonal)."""
    cam = scene.camera
    o, d = cam.rays()
    t_hit, _ = scene.opaque_hit(o, d)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    ext = scene.extinction
    T = np.ones((cam.height, cam.width, 3))
    for rows in row_chunks(cam.height, cam.width, steps):
        T[rows] = np.exp(-optical_depth(ext, o[rows], d[rows], t0[rows], t1[rows], steps))
    return T


#: the deterministic single-scattering part of recent hybrid renders, by (scene, tol):
#: two seeds of one reference (core/evaluation/benchmark.py) compute it once
_SINGLE_MEMO: dict = {}


def single_part(scene, tol: float):
    """(image, info) of single_reference at ``tol``: the deterministic part of a hybrid render
    (kept for the last few scenes; auto's gap probe reads it too)."""
    from . import single_reference

    key = (scene.fingerprint(), tol)
    if key not in _SINGLE_MEMO:
        if len(_SINGLE_MEMO) >= 4:
            _SINGLE_MEMO.pop(next(iter(_SINGLE_MEMO)))
        _SINGLE_MEMO[key] = single_reference.render(scene, dict(single_reference.METHOD.defaults, tol=tol))
    return _SINGLE_MEMO[key]


def render(scene, params, progress=None):
    spp, per_pass, seed = int(params["spp"]), int(params["spp_per_pass"]), int(params["seed"])
    target = float(params["target_noise"])
    cam = scene.camera
    H, W = cam.height, cam.width
    o, d = cam.rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    T = camera_transmittance(scene, 2 * start_steps(scene))
    alpha = 1.0 - T.mean(axis=-1)
    mask = medium_mask(alpha).reshape(-1)
    s1 = np.zeros((H * W, 3))
    s2 = np.zeros((H * W, 3))
    n = 0
    p = 0
    truncated = events = 0
    noise = np.inf
    single = single_info = None
    if params["hybrid"]:
        single, single_info = single_part(scene, float(params["single_tol"]))
        single = single.astype(np.float64).reshape(H * W, 4)
    while n < spp:
        k = min(per_pass, spp - n)
        tracer = _Tracer(scene, params, np.random.default_rng([seed, p]))
        L = tracer.trace(np.tile(o, (k, 1)), np.tile(d, (k, 1))).reshape(k, H * W, 3)
        s1 += L.sum(axis=0)
        s2 += (L * L).sum(axis=0)
        truncated += tracer.truncated
        events += tracer.events
        n += k
        p += 1
        report(progress, n / spp)
        if n >= 2:
            mean = s1 / n
            var = np.maximum(s2 / n - mean * mean, 0.0) * n / (n - 1)
            total = mean + (single[:, :3] if single is not None else 0.0)
            noise = noise_level(total, np.sqrt(var / n), mask)
            if target > 0 and n >= int(params["min_spp"]) and noise < target:
                break
    mean = s1 / n
    var = np.maximum(s2 / n - mean * mean, 0.0) * (n / (n - 1) if n > 1 else np.inf)
    stderr = np.sqrt(var / n).reshape(H, W, 3)
    img = np.empty((H, W, 4), np.float32)
    img[..., :3] = (mean + (single[:, :3] if single is not None else 0.0)).reshape(H, W, 3)
    img[..., 3] = alpha
    if single is not None:  # the noise relative to the whole image, not to the L>=2 part
        noise = noise_level(img[..., :3].reshape(-1, 3), stderr.reshape(-1, 3), mask)
    info = {"spp": n, "noise": float(noise), "stderr": stderr.astype(np.float32),
            "scatter_events_per_path": events / (n * H * W), "truncated_paths": truncated,
            "seed": seed, "hybrid": single is not None,
            "transmittance": T.astype(np.float32)}  # per channel, for the film (operators/film.py)
    if single is not None:
        info["single_error_estimate"] = single_info["error_estimate"]
    return img, info


def check(scene, params):
    warnings = []
    if majorant(scene) <= 0:
        warnings.append("the media have zero extinction: the reference only sees the background")
    return warnings


METHOD = MethodSpec(
    name="reference",
    models=('phase_functions',),
    summary="Volumetric path tracer (delta + ratio tracking, NEE, HG sampling), ground truth of multiple scattering",
    render=render,
    parameters=(
        Param("spp", 1024, "most samples per pixel", min=1, max=10_000_000, cost=+1),
        Param("spp_per_pass", 16, "samples per pixel of one pass (the noise is checked between passes)",
              min=1, max=100_000),
        Param("seed", 0, "random seed", min=0, max=2**31 - 1),
        Param("target_noise", 0.01, "stop once the estimated relative noise is below this (0: run all spp)",
              min=0.0, max=1.0, cost=-1),
        Param("min_spp", 64, "fewest samples per pixel before the noise target may stop the render",
              min=1, max=10_000_000),
        Param("max_bounces", 1000, "most scattering events per path", min=1, max=100_000, cost=+1),
        Param("rr_depth", 8, "bounces before Russian roulette starts", min=0, max=100_000),
        Param("hybrid", True, "single scattering from the converged quadrature, higher orders traced"),
        Param("single_tol", 0.005, "tolerance of the hybrid's single-scattering quadrature", min=1e-6, max=1.0,
              cost=-1),
    ),
    check=check,
    role="multiple",
    is_reference=True,
    stochastic=True,
    # 2% noise or the cap: the dense cloud reaches about 4% at 8192 spp (48x48: ~6 min once)
    quality_params={"standard": {"spp": 8192, "target_noise": 0.02}, "quick": {"spp": 256, "target_noise": 0.05}},
    sweep=tuple({"spp": k, "target_noise": 0.0, "seed": 1, "hybrid": False} for k in (4, 16, 64)),
)
