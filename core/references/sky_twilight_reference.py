"""The sky's brute-force reference in twilight (issue 20): order 2 by guided direction
sampling, the other orders from the path tracer with next-event estimation.

With the sun 12-18 degrees below the horizon, nearly all the light is scattered twice:
once in the sunlit upper atmosphere far towards the sun, once more towards the viewer.
Order 2 seen along a view ray is

    L_2 = int_0^t_end T(0, t) int_4pi [beta_R rho_R p_R(w . w') + beta_M rho_M p_M(w . w')] L_1(x_t, w') dw' dt

(plus the ground's share where the ray ends on it), L_1 the single-scattered light arriving
at x_t from w' (``sky_reference._sun_light_along``: a quadrature along that ray, no noise).
The inner integral is sharply peaked: only directions that cross the sunlit shell, a
band a few degrees wide about the local horizon towards the sun, see any light.

Here, per view ray, ``vertices`` points x_t are drawn (stratified, from the mixture of the
path tracer's scattering weight and length along the ray: unbiased, weight w / P). At
each, a guide over directions is built: cells in elevation (about the local horizon,
0.5 deg wide within +-10 deg) x azimuth (from the sun's), each valued by the phase times a
coarse L_1 (mean over wavelengths) along the cell's centre. ``directions`` directions
are drawn from the guide mixed with the phase lobe (``lobe`` share: the mixture covers
every direction, so the estimate is unbiased whatever the guide misses), and each gets the
full L_1 of the path tracer (its own march), weighted by phase / mixture density.
"""

from __future__ import annotations

import math

import numpy as np

from ..sky.atmosphere import SpectralAtmosphere, mie_phase, rayleigh_phase
from . import sky_reference as R

# ruff: noqa: B023 -- the helpers defined inside the per-ray loop (world, phase, lobe_pdf) are
# called only within the iteration that defines them, so they read that iteration's values

_EL_EDGES = np.radians(np.concatenate([[-90.0, -50.0, -30.0, -20.0, -15.0], np.arange(-10.0, 10.01, 0.5),
                                       [15.0, 20.0, 30.0, 50.0, 90.0]]))


def guided_order2(atm: SpectralAtmosphere, altitude: float, dirs, sun, sun_T, vertices: int = 16,
                  directions: int = 32, lobe: float = 0.2, nodes: int = 96, guide_nodes: int = 16,
                  n_azimuth: int = 24, seed: int = 1) -> np.ndarray:
    """Order 2 (n_dirs, n) in W/(m^2 sr nm) seen from ``altitude`` along unit ``dirs``, sun
    direction ``sun``; ``sun_T`` the path tracer's SunTransmittance. See the module's text."""
    if vertices < 1 or directions < 1 or not (0.0 < lobe <= 1.0) or guide_nodes < 2 or n_azimuth < 4:
        raise ValueError(f"guided order 2 needs vertices, directions >= 1, 0 < lobe <= 1, guide_nodes >= 2, "
                         f"n_azimuth >= 4, got {vertices}, {directions}, {lobe}, {guide_nodes}, {n_azimuth}")
    rng = np.random.default_rng(seed)
    dirs = np.asarray(dirs, float)
    sun = np.asarray(sun, float)
    g = atm.atmosphere.mie_g
    nl = len(atm.wavelengths)
    cam = np.array([0.0, 0.0, atm.bottom + altitude])
    el_e = _EL_EDGES
    az_e = np.linspace(-math.pi, math.pi, n_azimuth + 1)
    el_c = 0.5 * (el_e[1:] + el_e[:-1])
    az_c = 0.5 * (az_e[1:] + az_e[:-1])
    omega = (np.sin(el_e[1:]) - np.sin(el_e[:-1]))[:, None] * np.diff(az_e)[None, :]      # (E, A)
    ncell = omega.size
    out = np.zeros((len(dirs), nl))
    for i, d0 in enumerate(dirs):
        cur = R.march(atm, cam[None], d0[None], nodes)
        _, wt, p, _, dens, tau, _, ground = cur
        T = np.exp(-tau[0])                                                   # (N, n)
        rR, rM, _ = (e[0] for e in dens)
        sR = rR[:, None] * atm.rayleigh_scattering
        sM = rM[:, None] * atm.mie_scattering
        w_med = wt[0][:, None] * T * (sR + sM)
        w_gnd = (T[-1] * atm.ground_albedo)[None] if ground[0] else np.zeros((1, nl))
        w_all = np.concatenate([w_med, w_gnd])                                # (N + 1, n)
        m = w_all.mean(-1)
        ln = np.concatenate([wt[0] * T.mean(-1), [0.0]])
        prob = 0.5 * m / max(m.sum(), 1e-300) + 0.5 * ln / max(ln.sum(), 1e-300)
        cdf = np.cumsum(prob)
        u = (np.arange(vertices) + rng.random(vertices)) / vertices * cdf[-1]
        k = np.minimum(np.searchsorted(cdf, u, side="right"), len(prob) - 1)
        on_gnd = k == len(prob) - 1
        kk = np.minimum(k, len(wt[0]) - 1)
        x = np.where(on_gnd[:, None], p[0, -1], p[0, kk])
        up = x / np.linalg.norm(x, axis=-1, keepdims=True)
        x = x + np.where(on_gnd[:, None], up * 0.01, 0.0)
        _, east, north = R._sun_frame(x, sun)
        V = len(k)

        def world(el, az):
            ce = np.cos(el)
            return ((ce * np.cos(az))[..., None] * east[:, None] + (ce * np.sin(az))[..., None] * north[:, None]
                    + np.sin(el)[..., None] * up[:, None])

        # the vertex's phase (or the ground's cosine / pi), per wavelength, for directions w (V, K, 3)
        def phase(w):
            mu = np.clip(np.sum(d0 * w, -1), -1.0, 1.0)
            sRk, sMk = sR[kk], sM[kk]
            f = ((sRk[:, None] * rayleigh_phase(mu)[..., None] + sMk[:, None] * mie_phase(g, mu)[..., None])
                 / np.maximum(sRk + sMk, 1e-300)[:, None])
            cg = np.maximum(np.sum(up[:, None] * w, -1), 0.0) / math.pi
            return np.where(on_gnd[:, None, None], cg[..., None], f), mu

        def lobe_pdf(mu, w):
            sRk, sMk = sR[kk].mean(-1), sM[kk].mean(-1)
            a = (sRk / np.maximum(sRk + sMk, 1e-300))[:, None]
            cg = np.maximum(np.sum(up[:, None] * w, -1), 0.0) / math.pi
            return np.where(on_gnd[:, None], cg, a * rayleigh_phase(mu) + (1 - a) * R._hg(g, mu))

        # guide: phase x coarse L_1 at each cell's centre
        EL, AZ = np.meshgrid(el_c, az_c, indexing="ij")
        wc = world(EL.ravel()[None].repeat(V, 0), AZ.ravel()[None].repeat(V, 0))     # (V, C, 3)
        xc = np.repeat(x, ncell, 0)
        cc = R.march(atm, xc, wc.reshape(-1, 3), guide_nodes)
        L1c = R._sun_light_along(atm, sun_T, sun, wc.reshape(-1, 3), *cc[1:]).reshape(V, ncell, nl)
        fc, _ = phase(wc)
        # dilated (the largest of each cell's neighbours, per unit solid angle): a band of
        # light narrower than a cell is not missed because it misses the cell's centre
        dens_c = np.pad(np.mean(fc * L1c, -1).reshape(V, len(el_c), n_azimuth), ((0, 0), (1, 1), (0, 0)))
        dens_c = np.concatenate([dens_c[..., -1:], dens_c, dens_c[..., :1]], -1)
        dil = np.max([dens_c[:, a:a + len(el_c), b:b + n_azimuth] for a in range(3) for b in range(3)], 0)
        val = dil.reshape(V, ncell) * omega.ravel()[None]                           # (V, C)
        tot = val.sum(1, keepdims=True)
        P_cell = np.where(tot > 0, val / np.maximum(tot, 1e-300), 0.0)
        share = np.where(tot[:, 0] > 0, 1.0 - lobe, 0.0)[:, None]                   # guide's share
        # draws: from the guide with probability share, else from the lobe
        K = directions
        cdfc = np.cumsum(P_cell, 1)
        uc = rng.random((V, K)) * np.maximum(cdfc[:, -1:], 1e-300)
        ci = np.minimum(np.array([np.searchsorted(cdfc[v], uc[v], side="right") for v in range(V)]), ncell - 1)
        ei, ai = np.divmod(ci, n_azimuth)
        se = np.sin(el_e[ei]) + (np.sin(el_e[ei + 1]) - np.sin(el_e[ei])) * rng.random((V, K))
        azs = az_e[ai] + (az_e[ai + 1] - az_e[ai]) * rng.random((V, K))
        w_guide = world(np.arcsin(np.clip(se, -1.0, 1.0)), azs)
        # the lobe: Rayleigh / HG mixture about the path's direction, or the cosine lobe on the ground
        sRm, sMm = sR[kk].mean(-1), sM[kk].mean(-1)
        a = np.repeat((sRm / np.maximum(sRm + sMm, 1e-300))[:, None], K, 1).ravel()
        xi = rng.random(V * K)
        mu_l = np.clip(np.where(rng.random(V * K) < a, R._sample_rayleigh(xi), R._sample_hg(g, xi)), -1.0, 1.0)
        w_lobe_m = R._frame_rotate(np.repeat(d0[None], V * K, 0), mu_l, 2 * math.pi * rng.random(V * K))
        w_lobe_g = R._frame_rotate(np.repeat(up, K, 0), np.sqrt(rng.random(V * K)), 2 * math.pi * rng.random(V * K))
        w_lobe = np.where(np.repeat(on_gnd, K)[:, None], w_lobe_g, w_lobe_m).reshape(V, K, 3)
        use_g = rng.random((V, K)) < share
        w = np.where(use_g[..., None], w_guide, w_lobe)
        # mixture density of each drawn direction
        s_e = np.clip(np.sum(w * up[:, None], -1), -1.0, 1.0)
        az = np.arctan2(np.sum(w * north[:, None], -1), np.sum(w * east[:, None], -1))
        e_i = np.clip(np.searchsorted(np.sin(el_e), s_e, side="right") - 1, 0, len(el_c) - 1)
        a_i = np.clip(np.searchsorted(az_e, az, side="right") - 1, 0, n_azimuth - 1)
        cell = e_i * n_azimuth + a_i
        p_guide = np.take_along_axis(P_cell, cell, 1) / omega.ravel()[cell]
        f, mu = phase(w)
        q = share * p_guide + (1.0 - share) * lobe_pdf(mu, w)
        cf = R.march(atm, np.repeat(x, K, 0), w.reshape(-1, 3), nodes)
        L1 = R._sun_light_along(atm, sun_T, sun, w.reshape(-1, 3), *cf[1:]).reshape(V, K, nl)
        inner = np.mean(f * L1 / np.maximum(q, 1e-300)[..., None], 1)               # (V, n)
        out[i] = np.sum(w_all[k] / (V * prob[k])[:, None] * inner, 0)
    return out
