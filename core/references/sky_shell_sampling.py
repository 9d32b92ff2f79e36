"""Next-event estimation of points in the sunlit atmosphere, for the sky's path tracer in
twilight (issue 20).

With the sun below the horizon, the only light left is scattered once in the sunlit upper
atmosphere far towards the sun and then again (and again) towards the viewer. A path
tracer that picks each scattering direction from the phase function finds that thin shell
on a tiny share of its draws: its estimate is heavy-tailed. Here, from every vertex x of a
path, points y of the atmosphere are drawn directly with a density close to the light they
scatter, sigma_s(y) T_sun(y) (mean over wavelengths), and connected to x:

    L_nee = f_x(w, x->y) T(x, y) [beta_R rho_R(y) p_R(nu) + beta_M rho_M(y) p_M(nu)] E_sun T_sun(y)
            / |x - y|^2 / (q_x(x->y) / |x - y|^2 + M p_y(y)),

the balance heuristic between these M draws and the direction the path tracer draws
itself (density q_x over directions, whose whole ray is summed: as a density of points
q_x / t^2), so the near-singular 1/|x - y|^2 stays bounded: the nodes of the direction's
ray are weighted by q_x / t^2 / (q_x / t^2 + M p_y) (``mis_weights``). Both strategies
together are unbiased: every point y the draws can give has p_y > 0 where the light is,
and the direction's ray covers the rest with weight 1.

The draw of y: only points within an angle theta_max = acos(r_b / r_x) + acos(r_b / r_top)
of x (seen from the planet's centre) can see x, so y's direction from the centre is drawn
in that cap, from a grid of cells (theta x psi about x's zenith, psi from the sun's
azimuth) weighted by the light W(mu_s) a unit solid angle of the atmosphere holds in that
direction (the mean of W at the cell's corners and centre, times the cell's solid angle),
uniformly inside the cell; then its radius from the atmosphere's column at that mu_s
(bins of the sun transmittance table, probability proportional to
mean(sigma_s T_sun) r^2 dr, uniform in r inside a bin).
"""

from __future__ import annotations

import math

import numpy as np

from ..sky.atmosphere import SpectralAtmosphere, mie_phase, rayleigh_phase
from .sky_single_quadrature import _panels


def sun_frame(x, sun):
    """At points x (P, 3): the local zenith, the horizontal unit vector towards the sun's
    azimuth and the one 90 deg from it (each (P, 3)); with the sun at the zenith any
    horizontal pair."""
    up = x / np.linalg.norm(x, axis=-1, keepdims=True)
    east = sun[None, :] - np.sum(up * sun, -1, keepdims=True) * up
    ln = np.linalg.norm(east, axis=-1, keepdims=True)
    fallback = np.where(np.abs(up[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    fallback = fallback - np.sum(up * fallback, -1, keepdims=True) * up
    fallback = fallback / np.linalg.norm(fallback, axis=-1, keepdims=True)
    east = np.where(ln > 1e-9, east / np.maximum(ln, 1e-300), fallback)
    return up, east, np.cross(up, east)


class ShellSampler:
    """Draws points y of the atmosphere from vertices x with density (per unit volume)
    ``pdf`` close to mean(sigma_s T_sun) within the cap visible from x. ``sun_T`` is the
    path tracer's SunTransmittance (its r nodes and mu_s rows are the column bins here)."""

    def __init__(self, atm: SpectralAtmosphere, sun_T, sun, n_theta: int = 32, n_psi: int = 48):
        if n_theta < 2 or n_psi < 4:
            raise ValueError(f"shell sampling needs n_theta >= 2 and n_psi >= 4, got {n_theta}, {n_psi}")
        self.atm = atm
        self.sun = np.asarray(sun, float)
        self.n_theta, self.n_psi = int(n_theta), int(n_psi)
        h = np.asarray(sun_T.h, float)
        self.h_edges = h
        self.dh = np.diff(h)
        hm = 0.5 * (h[1:] + h[:-1])
        rm = atm.bottom + hm
        rR, rM, _ = atm.densities(hm)
        sig = rR[:, None] * atm.rayleigh_scattering + rM[:, None] * atm.mie_scattering      # (B, n)
        self.theta_rows = np.asarray(sun_T.theta, float)
        mu_rows = np.cos(self.theta_rows)
        Ts = sun_T(np.broadcast_to(rm[None, :], (len(mu_rows), len(rm))),
                   np.broadcast_to(mu_rows[:, None], (len(mu_rows), len(rm))))               # (M, B, n)
        w = np.mean(sig[None] * Ts, -1) * (rm * rm * self.dh)[None, :]                         # (M, B)
        # Dilated (the largest of each entry's 3 x 3 neighbours): wherever the sun's light
        # reaches between the table's nodes, the density is not 0 and not far below it.
        wp = np.pad(w, 1)
        w = np.max([wp[i:i + w.shape[0], j:j + w.shape[1]] for i in range(3) for j in range(3)], axis=0)
        self.row_w = w.sum(1)                                                                  # light per sr
        safe = np.where(self.row_w > 0, self.row_w, 1.0)
        self.bin_p = w / safe[:, None]                                                          # P(bin | row)
        self.bin_cdf = np.cumsum(self.bin_p, 1)

    # ------------------------------------------------------------------ geometry
    def _frame(self, x):
        return sun_frame(x, self.sun)

    def _row(self, mu_s):
        t = np.arccos(np.clip(mu_s, -1.0, 1.0)) / math.pi * (len(self.theta_rows) - 1)
        return np.clip(np.rint(t).astype(int), 0, len(self.theta_rows) - 1)

    def _theta_max(self, x):
        rx = np.minimum(np.linalg.norm(x, axis=-1), self.atm.top)
        b = self.atm.bottom
        return np.arccos(np.clip(b / rx, -1.0, 1.0)) + math.acos(b / self.atm.top)

    def cells(self, x):
        """The cap's cell probabilities for vertices x (P, 3): (P, n_theta, n_psi), plus the
        frame, theta_max and the cell edges (cos theta edges (P, n_theta + 1))."""
        up, east, north = self._frame(x)
        tmax = self._theta_max(x)
        mu_x = np.clip(np.sum(up * self.sun, -1), -1.0, 1.0)
        sx = np.sqrt(1.0 - mu_x * mu_x)
        fr = np.linspace(0.0, 1.0, 2 * self.n_theta + 1)
        th = tmax[:, None] * fr[None, :]                                       # edges and centres
        ps = np.linspace(0.0, 2 * math.pi, 2 * self.n_psi + 1)
        mus = (np.cos(th)[:, :, None] * mu_x[:, None, None]
               + np.sin(th)[:, :, None] * np.cos(ps)[None, None, :] * sx[:, None, None])
        W = self.row_w[self._row(mus)]                                         # (P, 2nt+1, 2np+1)
        corners = W[:, 0::2, 0::2]
        centre = W[:, 1::2, 1::2]
        # the largest of the cell's corners and centre, floored at 1e-3 of the mean: no cell
        # that holds any light gets a density far below it
        wc = np.max([corners[:, :-1, :-1], corners[:, 1:, :-1], corners[:, :-1, 1:], corners[:, 1:, 1:], centre], 0)
        wc = np.maximum(wc, 1e-3 * wc.mean((1, 2), keepdims=True))
        ct = np.cos(th[:, 0::2])                                               # (P, nt+1)
        omega = (ct[:, :-1] - ct[:, 1:])[:, :, None] * (2 * math.pi / self.n_psi)
        cw = wc * omega
        tot = cw.sum((1, 2), keepdims=True)
        prob = np.where(tot > 0, cw / np.where(tot > 0, tot, 1.0), 0.0)
        return prob, omega, ct, (up, east, north), tmax

    # ------------------------------------------------------------------ sampling
    def sample(self, rng, x, count: int):
        """``count`` points y per vertex x (P, 3): y (P, count, 3) and their densities
        (P, count) per unit volume (0 where the cap holds no light), plus the cell state
        ``pdf`` needs."""
        prob, omega, ct, (up, east, north), tmax = self.cells(x)
        P = len(x)
        flat = prob.reshape(P, -1)
        cdf = np.cumsum(flat, 1)
        u = rng.random((P, count)) * cdf[:, -1:]
        idx = np.minimum(np.array([np.searchsorted(cdf[i], u[i], side="right") for i in range(P)]),
                         flat.shape[1] - 1)
        it, ip = np.divmod(idx, self.n_psi)
        rows = np.arange(P)[:, None]
        c0, c1 = ct[rows, it], ct[rows, it + 1]
        cos_t = c0 + (c1 - c0) * rng.random((P, count))
        psi = (ip + rng.random((P, count))) * (2 * math.pi / self.n_psi)
        sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
        om = (cos_t[..., None] * up[:, None] + (sin_t * np.cos(psi))[..., None] * east[:, None]
              + (sin_t * np.sin(psi))[..., None] * north[:, None])
        mu_s = om @ self.sun
        row = self._row(mu_s)
        cb = self.bin_cdf[row]
        u = rng.random((P, count))[..., None] * cb[..., -1:]
        b = np.minimum(np.sum(cb < u, -1), len(self.dh) - 1)
        h = self.h_edges[b] + self.dh[b] * rng.random((P, count))
        r = self.atm.bottom + h
        y = om * r[..., None]
        state = (prob, omega, ct, (up, east, north), tmax)
        return y, self.pdf(y, state), state

    def pdf(self, y, state):
        """Density per unit volume of points y (P, K, 3) from the vertices whose cell state
        is ``state``: P(cell) / Omega(cell) x P(bin | row) / dh / r^2."""
        prob, omega, _, (up, east, north), tmax = state
        P = y.shape[0]
        r = np.linalg.norm(y, axis=-1)
        om = y / r[..., None]
        cos_t = np.clip(np.sum(om * up[:, None], -1), -1.0, 1.0)
        theta = np.arccos(cos_t)
        psi = np.mod(np.arctan2(np.sum(om * north[:, None], -1), np.sum(om * east[:, None], -1)), 2 * math.pi)
        frac = theta / np.maximum(tmax, 1e-12)[:, None]
        inside = (frac < 1.0) & (r >= self.atm.bottom) & (r <= self.atm.top)
        it = np.clip((frac * self.n_theta).astype(int), 0, self.n_theta - 1)
        ip = np.clip((psi / (2 * math.pi) * self.n_psi).astype(int), 0, self.n_psi - 1)
        rows = np.arange(P)[:, None]
        p_cell = prob[rows, it, ip] / np.maximum(omega[rows, it, 0], 1e-300)
        row = self._row(om @ self.sun)
        b = np.clip(np.searchsorted(self.h_edges, r - self.atm.bottom, side="right") - 1, 0, len(self.dh) - 1)
        p_r = self.bin_p[row, b] / self.dh[b]
        return np.where(inside, p_cell * p_r / np.maximum(r * r, 1e-300), 0.0)


def segment_transmittance(atm: SpectralAtmosphere, x, y, panels: int = 4, order: int = 8) -> np.ndarray:
    """T(x, y) (..., n) along the straight segments from points x to points y (..., 3), both
    inside the atmosphere: 0 where the segment passes below the ground, else exp(-tau) with
    tau a composite Gauss-Legendre rule on each side of the segment's lowest point."""
    d = y - x
    L = np.linalg.norm(d, axis=-1)
    u = d / np.maximum(L, 1e-300)[..., None]
    b = np.sum(x * u, -1)
    t_c = np.clip(-b, 0.0, L)
    r_c2 = np.sum((x + t_c[..., None] * u) ** 2, -1)
    tau = 0.0
    for a, e in ((t_c, np.zeros_like(L)), (t_c, L)):
        t, w = _panels(a, e, panels, order)
        rr = np.sqrt(np.maximum(np.sum(x * x, -1)[..., None] + 2 * b[..., None] * t + t * t, 0.0))
        sig = atm.extinction_from_densities(atm.densities(rr - atm.bottom))
        tau = tau + np.sum(np.abs(w)[..., None] * sig, -2)
    return np.where((r_c2 < atm.bottom**2 * (1 - 1e-12))[..., None], 0.0, np.exp(-tau))


def scattered_sun_at(atm: SpectralAtmosphere, sun_T, sun, y, d):
    """The sun's light scattered at points y (..., 3) into the direction -d (travelling
    back along d), per unit length: [beta_R rho_R p_R(d . s) + beta_M rho_M p_M(d . s)]
    E_sun T_sun(y) (..., n)."""
    r = np.linalg.norm(y, axis=-1)
    nu = np.clip(np.sum(d * sun, -1), -1.0, 1.0)
    rR, rM, _ = atm.densities(r - atm.bottom)
    ph = (rR[..., None] * atm.rayleigh_scattering * rayleigh_phase(nu)[..., None]
          + rM[..., None] * atm.mie_scattering * mie_phase(atm.atmosphere.mie_g, nu)[..., None])
    return ph * sun_T(r, np.sum(y * sun, -1) / r) * atm.solar_irradiance
