"""Brute-force spectral sky radiance for the precomputed method's atmosphere: the reference.

For a viewer at altitude h and a few hundred view directions it solves the radiative
transfer equation in the spherical atmosphere by path tracing over orders of scattering,
with no table of scattering at all:

    L(x, w) = int_0^t_end T(x, x_t) sigma_s(x_t) [ E_sun T_sun(x_t) p(w . s) + int p L dw' ] dt
              + T(x, x_g) (a / pi) [ E_sun T_sun(x_g) (n . s) + int L (n . w') dw' ]   (ground)

- Each ray is split at the point closest to the planet's centre (altitude varies
  monotonically on either side) and sampled at ``nodes`` points per side, clustered
  quadratically towards the low-altitude end; optical depth is accumulated by the
  trapezoid rule on these nodes, so T(x, x_t) comes from the ray's own densities.
- The sun's transmittance T_sun(r, mu_s) to every node comes from a fine table
  (``SunTransmittance``: 256 r x 1024 angles from the ray grazing the ground, dense there,
  each entry a 768-node quadrature of the same kind), read log-linearly; the sun is a
  point (0 past the grazing ray; its disc is ignored).
- Order 1 (single scattering) and the ground's direct light are summed over all nodes of
  the camera ray: no noise. Each further order continues the path from one node chosen in
  proportion to its scattering weight w_k T_k sigma_s,k (or from the ground, in
  proportion to T_g a), in a direction drawn from the Rayleigh / Henyey-Greenstein mixture
  (the Cornette-Shanks phase is reached by weighting) or from the cosine lobe of the
  ground, and again sums the sun's light over all nodes of the new ray.
- Spectral: every wavelength shares the path; throughputs are per wavelength (choices
  use the mean over wavelengths).

Radiance in W/(m^2 sr nm) at the wavelengths of the SpectralAtmosphere.
"""

from __future__ import annotations

import math

import numpy as np

from ..sky.atmosphere import SpectralAtmosphere, mie_phase, rayleigh_phase
from .sky_shell_sampling import ShellSampler, scattered_sun_at, segment_transmittance
from .sky_shell_sampling import sun_frame as _sun_frame


def _ray_geometry(atm: SpectralAtmosphere, x, d):
    """For rays from points x (P, 3) along unit d (P, 3): distance to the exit (ground or
    top), whether the ground is hit, and the distance to the closest approach t_c (clamped
    into [0, t_end])."""
    r2 = np.sum(x * x, -1)
    b = np.sum(x * d, -1)
    disc_g = b * b - r2 + atm.bottom**2
    t_g = -b - np.sqrt(np.maximum(disc_g, 0.0))
    # A ray starting on the ground and going down hits it at once (t_g ~ 0, maybe -eps).
    ground = (disc_g >= 0) & (t_g > -1.0) & (b < 0)
    t_g = np.maximum(t_g, 0.0)
    disc_t = b * b - r2 + atm.top**2
    t_top = -b + np.sqrt(np.maximum(disc_t, 0.0))
    t_end = np.where(ground, t_g, np.maximum(t_top, 0.0))
    t_c = np.clip(-b, 0.0, t_end)
    return t_end, ground, t_c


def ray_nodes(atm: SpectralAtmosphere, x, d, nodes: int = 96):
    """The nodes of ``march`` without the medium: t (P, 2 nodes + 1), trapezoid weights
    wt, positions p (P, N, 3), the steps dt, t_end and the ground flag."""
    t_end, ground, t_c = _ray_geometry(atm, x, d)
    s = np.linspace(0.0, 1.0, nodes + 1)
    t1 = t_c[:, None] * (1.0 - (1.0 - s) ** 2)[None, :]
    t2 = t_c[:, None] + (t_end - t_c)[:, None] * (s**2)[None, :]
    t = np.concatenate([t1, t2[:, 1:]], axis=1)
    dt = np.diff(t, axis=1)
    wt = np.zeros_like(t)
    wt[:, :-1] += 0.5 * dt
    wt[:, 1:] += 0.5 * dt
    p = x[:, None, :] + t[..., None] * d[:, None, :]
    return t, wt, p, dt, t_end, ground


def march(atm: SpectralAtmosphere, x, d, nodes: int = 96):
    """Quadrature nodes along rays: positions t (P, 2 nodes + 1), trapezoid weights wt (same
    shape, m), densities (rho_R, rho_M, rho_O) at the nodes, cumulative optical depth tau
    (P, N, n) from the ray's start, t_end and the ground flag.

    Side 1 covers [0, t_c] with t = t_c (1 - (1 - s)^2) (nodes dense at t_c, the lowest
    point); side 2 covers [t_c, t_end] with t = t_c + (t_end - t_c) s^2."""
    t, wt, p, dt, t_end, ground = ray_nodes(atm, x, d, nodes)
    r = np.linalg.norm(p, axis=-1)
    dens = atm.densities(r - atm.bottom)
    sig = atm.extinction_from_densities(dens)
    tau = np.concatenate([np.zeros_like(sig[:, :1]), np.cumsum(0.5 * (sig[:, 1:] + sig[:, :-1]) * dt[..., None], 1)], 1)
    return t, wt, p, r, dens, tau, t_end, ground


class SunTransmittance:
    """T_sun(r, mu_s): the transmittance to the top of the atmosphere from radius r
    towards a direction of cosine mu_s with the local zenith, for a point sun (0 where the
    ray hits the ground), tabulated per r (quadratic in altitude) on angles measured from
    the ray that grazes the ground, x = theta_h(r) - theta (theta_h = 90 deg + the horizon's
    dip at r), x = theta_h u^2 with u uniform: nodes 1e-3 deg apart at the grazing ray, where
    T falls by decades per tenth of a degree, 0.35 deg apart towards the zenith (n_mu = 512).
    Read log-linearly between nodes (in sqrt(altitude) and u); exactly 0 past the grazing
    ray. Each entry a ``nodes`` x 2 quadrature (clustered as in ``march``). ``theta``: a
    uniform grid of zenith angles 0..180 deg (n_mu rows) for users that tabulate per angle
    (``ShellSampler``).

    Until session 6 the table was uniform in theta with T read linearly, which near the
    Earth's shadow kept part of the brighter node: at 20 km, the sun 0.2 deg above the
    grazing ray, 400x the exact T at 376 nm, 2.6x at 407 nm (against sky_single_quadrature.optical_depth_to_top)."""

    def __init__(self, atm: SpectralAtmosphere, n_r: int = 256, n_mu: int = 1024, nodes: int = 384):
        if n_r < 2 or n_mu < 2:
            raise ValueError(f"the sun's transmittance table needs n_r, n_mu >= 2, got {n_r}, {n_mu}")
        self.atm = atm
        top_h = atm.top - atm.bottom
        self.s = np.linspace(0.0, 1.0, n_r)
        self.h = top_h * self.s**2
        self.theta = np.linspace(0.0, math.pi, n_mu)
        self.u = np.linspace(0.0, 1.0, n_mu)
        table = np.empty((n_r, n_mu, len(atm.wavelengths)))
        for i, h in enumerate(self.h):
            th_h = self._theta_h(atm.bottom + h)
            theta = th_h - np.maximum(th_h * self.u**2, 1e-8)
            x = np.tile([0.0, 0.0, atm.bottom + h], (n_mu, 1))
            d = np.stack([np.sin(theta), np.zeros(n_mu), np.cos(theta)], -1)
            _, _, _, _, _, tau, _, ground = march(atm, x, d, nodes)
            table[i] = np.where(ground[:, None], 0.0, np.exp(-tau[:, -1]))
        self.table = table
        self.log_table = np.log(np.maximum(table, 1e-300))
        self.top_h = top_h

    def _theta_h(self, r):
        return 0.5 * math.pi + np.arccos(np.clip(self.atm.bottom / np.maximum(r, self.atm.bottom), -1.0, 1.0))

    def __call__(self, r, mu_s):
        r = np.asarray(r, float)
        h = np.clip(r - self.atm.bottom, 0.0, self.top_h)
        si = np.sqrt(h / self.top_h) * (len(self.s) - 1)
        th_h = self._theta_h(self.atm.bottom + h)
        x = th_h - np.arccos(np.clip(mu_s, -1.0, 1.0))
        ui = np.sqrt(np.clip(x / th_h, 0.0, 1.0)) * (len(self.u) - 1)
        i0 = np.clip(np.floor(si).astype(int), 0, len(self.s) - 2)
        j0 = np.clip(np.floor(ui).astype(int), 0, len(self.u) - 2)
        fi = (si - i0)[..., None]
        fj = (ui - j0)[..., None]
        L = self.log_table
        v = ((L[i0, j0] * (1 - fj) + L[i0, j0 + 1] * fj) * (1 - fi)
             + (L[i0 + 1, j0] * (1 - fj) + L[i0 + 1, j0 + 1] * fj) * fi)
        return np.where((x >= 0)[..., None], np.exp(v), 0.0)


def _sample_rayleigh(xi):
    """cos theta with density (3/8)(1 + mu^2) on [-1, 1]: the real root of
    mu^3 + 3 mu + 4 - 8 xi = 0 (Cardano)."""
    q = 4.0 - 8.0 * xi
    sq = np.sqrt(q * q / 4.0 + 1.0)
    return np.cbrt(-q / 2.0 + sq) + np.cbrt(-q / 2.0 - sq)


def _sample_hg(g, xi):
    s = (1.0 - g * g) / (1.0 - g + 2.0 * g * xi)
    return (1.0 + g * g - s * s) / (2.0 * g)


def _hg(g, mu):
    return (1.0 - g * g) / (4.0 * math.pi * np.power(1.0 + g * g - 2.0 * g * mu, 1.5))


def _frame_rotate(d, mu, phi):
    """Directions at angle acos(mu) from unit d (P, 3), azimuth phi."""
    a = np.where(np.abs(d[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    u = np.cross(d, a)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(d, u)
    st = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))[:, None]
    out = mu[:, None] * d + st * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _sun_light_along(atm, sun_T, sun, d, wt, p, r, dens, tau, t_end, ground, node_weight=None):
    """The sun's light scattered once towards -d along each ray plus the ground's direct
    reflection at its end, (P, n): sum_k wt_k T_k (beta_R rho_R p_R + beta_M rho_M p_M)
    E_sun T_sun(r_k, mu_s,k) + T_g (a / pi) E_sun T_sun(r_b, mu_s,g) max(mu_s,g, 0);
    ``node_weight`` (P, N) multiplies each node's term (the medium's, not the ground's)."""
    nu = d @ sun
    mu_s = np.sum(p * sun, -1) / r
    Ts = sun_T(r, mu_s)
    T = np.exp(-tau)
    rR, rM, _ = dens
    ph = (rR[..., None] * atm.rayleigh_scattering * rayleigh_phase(nu)[:, None, None]
          + rM[..., None] * atm.mie_scattering * mie_phase(atm.atmosphere.mie_g, nu)[:, None, None])
    if node_weight is not None:
        wt = wt * node_weight
    L = np.sum(wt[..., None] * T * ph * Ts, axis=1) * atm.solar_irradiance
    mu_g = mu_s[:, -1]
    Lg = T[:, -1] * (atm.ground_albedo / math.pi) * atm.solar_irradiance * Ts[:, -1] * np.maximum(mu_g, 0.0)[:, None]
    return L + np.where(ground[:, None], Lg, 0.0)


def reference_radiance(atm: SpectralAtmosphere, altitude: float, dirs, sun, orders: int = 20, paths: int = 256,
                       nodes: int = 96, seed: int = 1, sun_T: SunTransmittance | None = None,
                       chunk: int = 4096, roulette_from: int | None = None,
                       survival: float = 0.5, band: float = 0.0,
                       band_degrees: tuple[float, float, float] = (60.0, -8.0, 8.0), nee: int = 0,
                       nee_cells: tuple[int, int] = (32, 48), order2_paths: int = 0,
                       order2=None, guide=None, guide_share: float = 0.9,
                       guide_vertex: float = 0.7) -> np.ndarray:
    """Spectral radiance (n_dirs, n) in W/(m^2 sr nm) seen from ``altitude`` (m, inside
    the atmosphere) along unit ``dirs`` (n_dirs, 3), sun direction ``sun``; ``orders``
    orders of scattering (order 1 exact up to the quadrature; higher orders by ``paths``
    paths per direction).

    ``roulette_from``: from this order on, each path continues to the next order with
    probability ``survival`` and its throughput is divided by it (Russian roulette:
    unbiased; the orders it thins carry a few percent of the light, and a path then costs
    about ``roulette_from + 1 / (1 - survival)`` rays instead of ``orders``).

    ``band``: the share of scattering directions drawn uniformly from a band towards the
    sun instead of from the phase function (one-sample mixture, weighted by the phase over
    the mixture's density: unbiased, as the phase lobe still covers every direction).
    ``band_degrees`` = (half width in azimuth about the sun's azimuth, lowest and highest
    elevation), in the frame of the scattering point's own horizon. In deep twilight the
    only light left comes from the sunlit upper atmosphere over the horizon towards the
    sun, a few degrees about the local horizon: the phase lobe finds it on well under 1%
    of its draws.

    ``nee``: draws per path vertex of points in the sunlit atmosphere (next-event
    estimation, ``sky_shell_sampling``), combined with the phase's direction by the
    balance heuristic; ``nee_cells`` = the (theta, psi) cells of the visible cap. For
    twilight, where the phase lobe alone is heavy-tailed. Not with ``band``.

    ``order2_paths``: if > 0, order 2 (in deep twilight most of the light) comes from its
    own run of this many paths a direction (one scattering each: cheap), and the ``paths``
    paths count from order 3 on. ``order2``: if given, an estimator of order 2 used instead
    of the path tracer's, called as ``order2(atm, altitude, dirs, sun, sun_T, nodes=nodes,
    seed=seed + 7919)`` -> (n_dirs, n): ``sky_twilight_reference.guided_order2`` (guided
    direction sampling at drawn vertices of the view ray; a functools.partial of it for other
    settings). Passed in, so this module does not depend on that one.

    ``guide``: a ``sky_path_guide.PathGuide`` of this atmosphere, or a callable making one from
    ``atm`` (the class itself: passed in, so this module does not depend on that one; with
    ``nee`` only): each
    vertex is drawn with probability ``guide_vertex`` in proportion to the guide's order-2
    source along the ray (else as without it), each direction at a vertex in the medium with
    probability ``guide_share`` from the guide's cells (phase x the order-2 light arriving
    from them), else from the phase lobe; weights and MIS use the mixtures' densities."""
    if guide is not None and not (nee > 0 and 0.0 <= guide_share < 1.0 and 0.0 <= guide_vertex < 1.0):
        raise ValueError(f"the path guide needs nee > 0, 0 <= guide_share < 1 and 0 <= guide_vertex < 1, got "
                         f"nee={nee}, guide_share={guide_share}, guide_vertex={guide_vertex}")
    if order2_paths and order2 is not None:
        raise ValueError("order2_paths and order2 are two ways to the same order: choose one")
    if order2_paths < 0:
        raise ValueError(f"order2_paths needs a count >= 0, got {order2_paths}")
    if nee < 0 or (nee and band > 0.0):
        raise ValueError(f"nee needs a count >= 0 and no band sampling, got nee={nee}, band={band}")
    if roulette_from is not None and not (roulette_from >= 2 and 0.0 < survival < 1.0):
        raise ValueError(f"roulette needs roulette_from >= 2 and 0 < survival < 1, got {roulette_from}, {survival}")
    half_az, e_lo, e_hi = (math.radians(float(v)) for v in band_degrees)
    if not (0.0 <= band < 1.0 and 0.0 < half_az <= math.pi and -math.pi / 2 <= e_lo < e_hi <= math.pi / 2):
        raise ValueError(f"band needs 0 <= band < 1 and 0 < half width <= 180, -90 <= low < high <= 90 deg, "
                         f"got {band}, {band_degrees}")
    band_pdf = 1.0 / (2.0 * half_az * (math.sin(e_hi) - math.sin(e_lo)))
    rng = np.random.default_rng(seed)
    dirs = np.asarray(dirs, float)
    sun = np.asarray(sun, float)
    sun_T = sun_T or SunTransmittance(atm)
    nd, nl = len(dirs), len(atm.wavelengths)
    cam = np.array([0.0, 0.0, atm.bottom + altitude])
    # Order 1 and direct ground light: deterministic, one ray per direction.
    x = np.tile(cam, (nd, 1))
    _, wt, p, r, dens, tau, t_end, ground = march(atm, x, dirs, nodes)
    out = _sun_light_along(atm, sun_T, sun, dirs, wt, p, r, dens, tau, t_end, ground)
    if orders <= 1 or (paths <= 0 and order2 is None):
        return out
    g = atm.atmosphere.mie_g
    shell = ShellSampler(atm, sun_T, sun, *nee_cells) if nee else None
    if guide is not None and (isinstance(guide, type) or not hasattr(guide, "for_sun")):
        guide = guide(atm)  # a factory (e.g. the class sky_path_guide.PathGuide): built for this atmosphere
    gd = guide.for_sun(sun) if guide is not None else None
    def trace(orders, paths, first):
        """Orders first..orders by ``paths`` paths a direction, (nd, n)."""
        acc = np.zeros((nd, nl))
        idx_all = np.repeat(np.arange(nd), paths)
        for s0 in range(0, len(idx_all), chunk):
            owner = idx_all[s0:s0 + chunk]
            n = len(owner)
            x = np.tile(cam, (n, 1))
            d = dirs[owner]
            thr = np.ones((n, nl))
            cur = march(atm, x, d, nodes)
            for order in range(2, orders + 1):
                _, wt, p, r, dens, tau, _, ground = cur
                T = np.exp(-tau)
                rR, rM, _ = dens
                sR = rR[..., None] * atm.rayleigh_scattering
                sM = rM[..., None] * atm.mie_scattering
                w_med = wt[..., None] * T * (sR + sM)                                    # (P, N, n)
                w_gnd = np.where(ground[:, None], T[:, -1] * atm.ground_albedo, 0.0)       # (P, n)
                m_med = w_med.mean(-1)
                m_gnd = w_gnd.mean(-1)
                total = m_med.sum(1) + m_gnd
                if shell is not None:
                    # In twilight the shell's light seen from a vertex grows with altitude about
                    # as fast as the density falls: half the vertices by length along the ray.
                    m_len = wt * T.mean(-1)
                    tot_len = m_len.sum(1)
                    s_t = np.where(total > 0, 0.5 / np.maximum(total, 1e-300), 0.0)
                    s_l = np.where(tot_len > 0, 0.5 / np.maximum(tot_len, 1e-300), 0.0)
                    m_med = m_med * s_t[:, None] + m_len * s_l[:, None]
                    m_gnd = m_gnd * s_t
                    if gd is not None and guide_vertex > 0.0:
                        m_j = wt * np.mean(T * (sR + sM), -1) * gd.j_at(r, np.sum(p * sun, -1) / r)
                        tot_j = m_j.sum(1)
                        s_j = np.where(tot_j > 0, guide_vertex / np.maximum(tot_j, 1e-300), 0.0)
                        keep_share = np.where(tot_j > 0, 1.0 - guide_vertex, 1.0)
                        m_med = m_med * keep_share[:, None] + m_j * s_j[:, None]
                        m_gnd = m_gnd * keep_share
                    total = m_med.sum(1) + m_gnd
                # Choose the ground or one node with probability m / total; the estimator's
                # weight is w / (m / total) per wavelength.
                if gd is not None and order == 2:
                    # guided paths: the first vertex stratified over each direction's paths
                    # (path j of P draws u in [j, j + 1) / P of the cdf; each still has the same pdf)
                    u = ((np.arange(s0, s0 + n) % paths) + rng.random(n)) / paths * total
                else:
                    u = rng.random(n) * total
                pick_ground = u < m_gnd
                cdf = np.cumsum(m_med, 1)
                k = np.minimum(np.sum(cdf < (u - m_gnd)[:, None], 1), cdf.shape[1] - 1)
                rows = np.arange(n)
                w_pick = np.where(pick_ground[:, None], w_gnd, w_med[rows, k])
                m_pick = np.where(pick_ground, m_gnd, m_med[rows, k])
                ok = (total > 1e-14) & (m_pick > 0)
                thr = np.where(ok[:, None], thr * w_pick * (total / np.where(ok, m_pick, 1.0))[:, None], 0.0)
                new_x = np.where(pick_ground[:, None], p[:, -1], p[rows, k])
                # Ground: cosine lobe about the normal (its albedo is already in w_gnd).
                n_g = new_x / np.linalg.norm(new_x, axis=-1, keepdims=True)
                d_g = _frame_rotate(n_g, np.sqrt(rng.random(n)), 2 * math.pi * rng.random(n))
                # Medium: the Rayleigh lobe with probability a (its mean share of scattering),
                # else Henyey-Greenstein(g); weight f / q turns it into the true mixture.
                sRk, sMk = sR[rows, k], sM[rows, k]
                a = sRk.mean(-1) / np.maximum((sRk + sMk).mean(-1), 1e-300)
                xi = rng.random(n)
                use_r = rng.random(n) < a
                mu_l = np.clip(np.where(use_r, _sample_rayleigh(xi), _sample_hg(g, xi)), -1.0, 1.0)
                d_m = _frame_rotate(d, mu_l, 2 * math.pi * rng.random(n))
                if band > 0.0:
                    up, east, north = _sun_frame(new_x, sun)
                    use_b = rng.random(n) < band
                    az_b = (2.0 * rng.random(n) - 1.0) * half_az
                    sin_e = math.sin(e_lo) + (math.sin(e_hi) - math.sin(e_lo)) * rng.random(n)
                    cos_e = np.sqrt(1.0 - sin_e * sin_e)
                    d_b = (cos_e * np.cos(az_b))[:, None] * east + (cos_e * np.sin(az_b))[:, None] * north \
                        + sin_e[:, None] * up
                    d_m = np.where(use_b[:, None], d_b, d_m)
                    mu_l = np.clip(np.sum(d * d_m, -1), -1.0, 1.0)
                    s_e = np.sum(d_m * up, -1)
                    az_m = np.arctan2(np.sum(d_m * north, -1), np.sum(d_m * east, -1))
                    inside = (np.abs(az_m) <= half_az) & (s_e >= math.sin(e_lo)) & (s_e <= math.sin(e_hi))
                    q = (1.0 - band) * (a * rayleigh_phase(mu_l) + (1 - a) * _hg(g, mu_l)) + band * band_pdf * inside
                else:
                    q = a * rayleigh_phase(mu_l) + (1 - a) * _hg(g, mu_l)
                q_fn = None
                if gd is not None and guide_share > 0.0:
                    prob, frame, lit = gd.cells(new_x, d, sRk, sMk, g)
                    share = np.where(lit & ~pick_ground, guide_share, 0.0)
                    d_m = np.where((rng.random(n) < share)[:, None], gd.sample(rng, prob, frame), d_m)
                    mu_l = np.clip(np.sum(d * d_m, -1), -1.0, 1.0)
                    q = ((1.0 - share) * (a * rayleigh_phase(mu_l) + (1 - a) * _hg(g, mu_l))
                         + share * gd.pdf(d_m[:, None], prob, frame)[:, 0])

                    def q_fn(w, mu, share=share, prob=prob, frame=frame, a=a):
                        return ((1.0 - share)[:, None] * (a[:, None] * rayleigh_phase(mu) + (1 - a)[:, None] * _hg(g, mu))
                                + share[:, None] * gd.pdf(w, prob, frame))
                f = (sRk * rayleigh_phase(mu_l)[:, None] + sMk * mie_phase(g, mu_l)[:, None]) / np.maximum(sRk + sMk, 1e-300)
                x = new_x + np.where(pick_ground[:, None], n_g * 0.01, 0.0)  # start just above the ground
                if shell is not None and order >= first:
                    state = _next_event(atm, sun_T, sun, shell, rng, nee, x, d, n_g, pick_ground, sRk, sMk, a, g,
                                        thr, owner, acc, nodes, q_fn)
                thr = np.where(pick_ground[:, None], thr, thr * f / np.maximum(q, 1e-300)[:, None])
                q_dir = np.where(pick_ground, np.sum(n_g * d_g, -1) / math.pi, q)
                d = np.where(pick_ground[:, None], d_g, d_m)
                cur = march(atm, x, d, nodes)
                m_dir = None
                if shell is not None and order >= first:
                    pk = shell.pdf(cur[2], state)
                    pw = nee * np.sum(cur[1] * pk * cur[0] ** 2, 1, keepdims=True)
                    m_dir = np.where(pk > 0, q_dir[:, None] / np.maximum(q_dir[:, None] + pw, 1e-300), 1.0)
                if order >= first:
                    np.add.at(acc, owner, thr * _sun_light_along(atm, sun_T, sun, d, *cur[1:], node_weight=m_dir))
                keep = thr.max(-1) > 1e-8
                if roulette_from is not None and order >= roulette_from and order < orders:
                    keep &= rng.random(n) < survival
                    thr = thr / survival
                if not keep.any():
                    break
                if not keep.all():
                    x, d, thr, owner = x[keep], d[keep], thr[keep], owner[keep]
                    cur = tuple(c[keep] if isinstance(c, np.ndarray) else tuple(e[keep] for e in c) for c in cur)
                    n = len(owner)
        return acc / paths

    guided = order2 is not None
    acc = trace(orders, paths, 3 if (order2_paths or guided) else 2) if paths > 0 and (orders >= 3 or not guided) else 0.0
    if order2_paths:
        acc = acc + trace(2, order2_paths, 2)
    if guided:
        acc = acc + order2(atm, altitude, dirs, sun, sun_T, nodes=nodes, seed=seed + 7919)
    return out + acc


def _next_event(atm, sun_T, sun, shell, rng, count, x, d, n_g, pick_ground, sRk, sMk, a, g, thr, owner, acc,
                nodes, q_fn=None):
    """Adds to ``acc`` the light of ``count`` points y in the sunlit atmosphere per vertex x
    (the medium's phase at x for paths arriving along d, the ground's cosine where the
    vertex is on it), returns the sampler's cell state (for the direction's node weights).

    The two strategies are weighted by the balance heuristic in the space of directions
    from x: the phase's draw has density q(w), the shell's the marginal
    p~(w) = int p_y(x + t w) t^2 dt (here the sum over the nodes of the ray x + t w, the
    same nodes the phase's ray is summed on: the same function for both), so a point y
    gets weight q / (q + M p~) on the phase's ray and M p~ / (q + M p~) from the shell,
    except where p_y(y) = 0 (weight 1 on the phase's ray): unbiased for any p~."""
    y, p_y, state = shell.sample(rng, x, count)
    seg = y - x[:, None]
    t = np.linalg.norm(seg, axis=-1)
    dy = seg / np.maximum(t, 1e-300)[..., None]
    mu = np.clip(np.sum(d[:, None] * dy, -1), -1.0, 1.0)
    f_med = ((sRk[:, None] * rayleigh_phase(mu)[..., None] + sMk[:, None] * mie_phase(g, mu)[..., None])
             / np.maximum(sRk + sMk, 1e-300)[:, None])
    q_med = a[:, None] * rayleigh_phase(mu) + (1 - a)[:, None] * _hg(g, mu) if q_fn is None else q_fn(dy, mu)
    f_gnd = np.maximum(np.sum(n_g[:, None] * dy, -1), 0.0) / math.pi
    f = np.where(pick_ground[:, None, None], f_gnd[..., None], f_med)
    q = np.where(pick_ground[:, None], f_gnd, q_med)
    light = f * segment_transmittance(atm, x[:, None], y) * scattered_sun_at(atm, sun_T, sun, y, dy)
    P, M = p_y.shape
    tn, wn, pn, *_ = ray_nodes(atm, np.repeat(x, M, 0), dy.reshape(-1, 3), nodes)
    pt = np.sum(wn * shell.pdf(pn.reshape(P, -1, 3), state).reshape(P * M, -1) * tn**2, 1).reshape(P, M)
    # g / p_y x M p~ / (q + M p~) / M, g = light / t^2
    wgt = np.where(p_y > 0, pt / np.maximum(p_y * t * t * (q + count * pt), 1e-300), 0.0)
    est = light * wgt[..., None]
    np.add.at(acc, owner, thr * est.sum(1))
    return state


def reference_directions(elevations_deg=(1.0, 3.0, 6.0, 10.0, 15.0, 22.0, 30.0, 40.0, 52.0, 65.0, 78.0, 89.0),
                         n_azimuth: int = 24) -> np.ndarray:
    """Unit directions above the horizon: the given elevations x n_azimuth azimuths
    (288 by default), azimuth 0 towards +x, in Blender's z-up frame."""
    el = np.radians(np.asarray(elevations_deg, float))[:, None]
    az = (np.arange(n_azimuth) + 0.5) * 2 * math.pi / n_azimuth
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) + 0 * az], -1).reshape(-1, 3)


def compare(tables_radiance_rgb: np.ndarray, reference_rgb: np.ndarray) -> float:
    """Relative RMSE over directions and channels: sqrt(mean (a - b)^2) / sqrt(mean b^2)."""
    a = np.asarray(tables_radiance_rgb, float)
    b = np.asarray(reference_rgb, float)
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))
