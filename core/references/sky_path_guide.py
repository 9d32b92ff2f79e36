"""A guide for the sky path tracer's vertices and directions in deep twilight (issue 20).

With the sun 18 degrees below the horizon, orders 3 and up are over half of the sky seen from
the ground, and the path tracer's estimate of them (next-event estimation of the sunlit
atmosphere from every vertex, ``sky_shell_sampling``) was heavy-tailed: of 2048 paths along
one direction, the 10 largest held 57-98% of the sum. The next-event estimate at a vertex is
not the tail (at the vertices of the largest paths it is within a factor 2 of its own mean);
the tail is the path before it: the vertex x1 on the view ray, its direction and the vertex x2
on that ray must together reach the few points that see the sunlit shell (x2 at 20-60 km, 300
-1200 km towards the sun), which the phase lobe and a vertex chosen by scattering weight find
rarely.

This guide holds, for the atmosphere (the problem is spherically symmetric, so nothing here
depends on the sun's direction):

- ``J(r, mu_s)``: the single-scattered light arriving at a point, averaged over directions
  (1 / 4 pi int L_1 dw), i.e. the source of order 3 at that point with an isotropic phase,
  on a grid of altitudes x sun elevations (dense in twilight);
- ``G(r, mu_s, cell)``: for each direction cell (elevation about the local horizon x azimuth
  from the sun's) the light of order 2 arriving from it, approximated as
  sum_k wt_k T_k sigma_s,k J(r_k, mu_s,k) along the cell's centre ray.

The path tracer (``reference_radiance(..., guide=PathGuide(atm))``) then picks each vertex
partly in proportion to wt T sigma_s J along the ray, and each direction partly from the
cells in proportion to phase x G (dilated, so a band narrower than a cell is kept), mixed with
the phase lobe; the weights use the mixtures' densities (unbiased for any guide). Everything
here is mean over three wavelengths: it only steers the draws.
"""

from __future__ import annotations

import math

import numpy as np

from ..sky.atmosphere import SpectralAtmosphere, mie_phase, rayleigh_phase
from . import sky_reference as R
from .sky_shell_sampling import sun_frame

_EL_EDGES_DEG = np.concatenate([[-90.0, -50.0, -30.0, -20.0, -15.0], np.arange(-10.0, 10.01, 1.0),
                                [15.0, 20.0, 30.0, 50.0, 90.0]])
_SUN_ROWS_DEG = np.concatenate([[-90.0, -60.0, -45.0, -35.0], np.arange(-28.0, 16.1, 2.0), [25.0, 40.0, 60.0, 90.0]])


class PathGuide:
    """J (n_r, n_rows) and G (n_r, n_rows, cells) for ``atm``'s atmosphere; see the module."""

    def __init__(self, atm: SpectralAtmosphere, n_r: int = 12, n_azimuth: int = 24, nodes: int = 16,
                 wavelengths=(440.0, 550.0, 680.0), sun_rows_deg=None, el_edges_deg=None,
                 sun_T_sizes: tuple[int, int, int] = (48, 512, 96)):
        if n_r < 2 or n_azimuth < 4 or nodes < 2:
            raise ValueError(f"the path guide needs n_r >= 2, n_azimuth >= 4, nodes >= 2, got {n_r}, {n_azimuth}, "
                             f"{nodes}")
        a3 = atm.atmosphere.spectral(wavelengths)
        self.atm = a3
        sun_T = R.SunTransmittance(a3, *sun_T_sizes)
        self.top_h = a3.top - a3.bottom
        self.s = np.linspace(0.0, 1.0, n_r)
        self.h = self.top_h * self.s**2
        self.rows = np.radians(np.asarray(_SUN_ROWS_DEG if sun_rows_deg is None else sun_rows_deg, float))
        self.el_e = np.radians(np.asarray(_EL_EDGES_DEG if el_edges_deg is None else el_edges_deg, float))
        if np.any(np.diff(self.rows) <= 0) or np.any(np.diff(self.el_e) <= 0):
            raise ValueError("the path guide's sun rows and elevation edges must increase")
        self.az_e = np.linspace(-math.pi, math.pi, n_azimuth + 1)
        self.n_az = n_azimuth
        self.n_el = len(self.el_e) - 1
        el_c = 0.5 * (self.el_e[1:] + self.el_e[:-1])
        az_c = 0.5 * (self.az_e[1:] + self.az_e[:-1])
        self.omega = ((np.sin(self.el_e[1:]) - np.sin(self.el_e[:-1]))[:, None] * np.diff(self.az_e)[None, :]).ravel()
        EL, AZ = np.meshgrid(el_c, az_c, indexing="ij")
        EL, AZ = EL.ravel(), AZ.ravel()
        # local frame: up = z, east = towards the sun's azimuth = x, north = y
        self.cell_dirs = np.stack([np.cos(EL) * np.cos(AZ), np.cos(EL) * np.sin(AZ), np.sin(EL)], -1)
        C = len(EL)
        nr, nrow = len(self.h), len(self.rows)
        x = np.stack([np.zeros(nr), np.zeros(nr), a3.bottom + self.h], -1)
        X = np.repeat(x, C, 0)
        D = np.tile(self.cell_dirs, (nr, 1))
        geo = R.march(a3, X, D, nodes)
        _, wt, p, r, dens, tau, _, _ = geo
        J = np.zeros((nr, nrow, len(wavelengths)))
        for j, e in enumerate(self.rows):
            sun = np.array([math.cos(e), 0.0, math.sin(e)])
            L1 = R._sun_light_along(a3, sun_T, sun, D, *geo[1:]).reshape(nr, C, -1)
            J[:, j] = np.sum(L1 * self.omega[None, :, None], 1) / (4 * math.pi)
        self.J = J.mean(-1)                                                          # (n_r, rows)
        self._logJ = np.log(np.maximum(self.J, 1e-300))
        # G: order 2 arriving along each cell's ray, from J at its nodes
        T = np.exp(-tau)
        rR, rM, _ = dens
        sig = rR[..., None] * a3.rayleigh_scattering + rM[..., None] * a3.mie_scattering
        wts = (wt * np.mean(T * sig, -1))                                            # (nr*C, N)
        G = np.zeros((nr, nrow, C))
        for j, e in enumerate(self.rows):
            sun = np.array([math.cos(e), 0.0, math.sin(e)])
            mu_s = np.sum(p * sun, -1) / r
            G[:, j] = np.sum(wts * self.j_at(r, mu_s), 1).reshape(nr, C)
        self.G = G
        self._logG = np.log(np.maximum(G, 1e-300))

    # ------------------------------------------------------------------ lookups
    def _index(self, r, mu_s):
        h = np.clip(np.asarray(r, float) - self.atm.bottom, 0.0, self.top_h)
        si = np.sqrt(h / self.top_h) * (len(self.s) - 1)
        e = np.arcsin(np.clip(mu_s, -1.0, 1.0))
        ti = np.interp(e, self.rows, np.arange(len(self.rows)))
        i0 = np.clip(np.floor(si).astype(int), 0, len(self.s) - 2)
        j0 = np.clip(np.floor(ti).astype(int), 0, len(self.rows) - 2)
        return i0, j0, si - i0, ti - j0

    def j_at(self, r, mu_s):
        """J (mean over the guide's wavelengths) at radii r and sun cosines mu_s, geometric
        between the grid's nodes."""
        i0, j0, fi, fj = self._index(r, mu_s)
        L = self._logJ
        v = ((L[i0, j0] * (1 - fj) + L[i0, j0 + 1] * fj) * (1 - fi)
             + (L[i0 + 1, j0] * (1 - fj) + L[i0 + 1, j0 + 1] * fj) * fi)
        return np.exp(v)

    def g_at(self, r, mu_s):
        """G (P, cells) at vertices of radii r (P,) and sun cosines mu_s (P,)."""
        i0, j0, fi, fj = self._index(r, mu_s)
        L = self._logG
        fi, fj = fi[:, None], fj[:, None]
        v = ((L[i0, j0] * (1 - fj) + L[i0, j0 + 1] * fj) * (1 - fi)
             + (L[i0 + 1, j0] * (1 - fj) + L[i0 + 1, j0 + 1] * fj) * fi)
        return np.exp(v)

    # ------------------------------------------------------------------ directions
    def cells(self, x, d, sR, sM, g):
        """Cell probabilities (P, cells) at vertices x (P, 3) for paths arriving along d:
        phase (mean over wavelengths of the vertex's sR, sM (P, n)) x G, dilated (the
        largest of each cell's neighbours), times the cells' solid angles; plus the frame."""
        up, east, north = sun_frame(x, self.sun)
        r = np.linalg.norm(x, axis=-1)
        mu_s = np.sum(up * self.sun, -1)
        Gc = self.g_at(r, mu_s)
        cd = self.cell_dirs
        w = cd[:, 0][None, :, None] * east[:, None] + cd[:, 1][None, :, None] * north[:, None] \
            + cd[:, 2][None, :, None] * up[:, None]
        mu = np.clip(np.sum(d[:, None] * w, -1), -1.0, 1.0)
        a = (sR.mean(-1) / np.maximum((sR + sM).mean(-1), 1e-300))[:, None]
        f = a * rayleigh_phase(mu) + (1 - a) * mie_phase(g, mu)
        dens = (f * Gc).reshape(len(x), self.n_el, self.n_az)
        dp = np.pad(dens, ((0, 0), (1, 1), (0, 0)))
        dp = np.concatenate([dp[..., -1:], dp, dp[..., :1]], -1)
        dil = np.max([dp[:, i:i + self.n_el, j:j + self.n_az] for i in range(3) for j in range(3)], 0)
        val = dil.reshape(len(x), -1) * self.omega[None]
        tot = val.sum(1, keepdims=True)
        prob = np.where(tot > 0, val / np.maximum(tot, 1e-300), 0.0)
        return prob, (up, east, north), tot[:, 0] > 0

    def for_sun(self, sun):
        """This guide with the sun direction set (the frame of the cells)."""
        out = object.__new__(PathGuide)
        out.__dict__.update(self.__dict__)
        out.sun = np.asarray(sun, float)
        return out

    def sample(self, rng, prob, frame):
        """One direction per vertex from the cells (P, 3)."""
        up, east, north = frame
        P = len(prob)
        cdf = np.cumsum(prob, 1)
        u = rng.random(P) * np.maximum(cdf[:, -1], 1e-300)
        ci = np.minimum(np.sum(cdf < u[:, None], 1), prob.shape[1] - 1)
        ei, ai = np.divmod(ci, self.n_az)
        se = np.sin(self.el_e[ei]) + (np.sin(self.el_e[ei + 1]) - np.sin(self.el_e[ei])) * rng.random(P)
        az = self.az_e[ai] + (self.az_e[ai + 1] - self.az_e[ai]) * rng.random(P)
        ce = np.sqrt(np.maximum(1.0 - se * se, 0.0))
        w = (ce * np.cos(az))[:, None] * east + (ce * np.sin(az))[:, None] * north + se[:, None] * up
        return w / np.linalg.norm(w, axis=-1, keepdims=True)

    def pdf(self, w, prob, frame):
        """Density over directions (per sr) of directions w (P, K, 3) under the cells prob."""
        up, east, north = frame
        se = np.clip(np.sum(w * up[:, None], -1), -1.0, 1.0)
        az = np.arctan2(np.sum(w * north[:, None], -1), np.sum(w * east[:, None], -1))
        ei = np.clip(np.searchsorted(np.sin(self.el_e), se, side="right") - 1, 0, self.n_el - 1)
        ai = np.clip(np.searchsorted(self.az_e, az, side="right") - 1, 0, self.n_az - 1)
        cell = ei * self.n_az + ai
        return np.take_along_axis(prob, cell, 1) / self.omega[cell]
