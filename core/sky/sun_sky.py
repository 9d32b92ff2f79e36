"""The sky for one sun direction (issue 20): single scattering by quadrature for that sun,
multiple scattering from the 4D tables.

The 4D scattering table S(r, mu, mu_s, nu) serves every sun at once, and at a low sun its
16 (medium) texels in mu_s are too few: single scattering changes by orders of magnitude
across a few degrees of sun elevation near the horizon (measured: 12.9% RMS, up to 103%,
against the converged integral at sun zenith 88 deg). A texture for one sun, seen from one
altitude, only needs the radiance as a function of two angles, the view zenith cosine mu
and the azimuth phi from the sun, and the scattering without its phase functions is
smooth in both. So:

- single scattering (Rayleigh and Mie, without the phases) is integrated for this sun on a
  grid (the requested view elevations x ``n_phi`` azimuths from 0 to pi), by Bruneton's
  single-scattering integral (bruneton.compute_single_scattering: transmittance from the
  2D table, which resolves the sun's angle finely, and ``steps`` nodes along each ray):
      S_R(mu, phi) = E_sun beta_R int_0^d rho_R T(x, x_t) T_sun(x_t) dt,   likewise S_M;
- multiple scattering (orders 2..N) is read from the 4D tables once per grid point: the
  combined table minus its single Rayleigh part, times p_R, between the two mu_s texel
  columns around the sun at the same view zenith and azimuth from the sun, blended
  geometrically (multiple_log_mu_s: a blend at fixed nu mixes unlike geometries; the
  twilight glow falls by orders of magnitude per texel), and
  for rays that hit the ground the ground's reflected light and the aerial perspective as
  view_radiance does;
- each pixel interpolates the grid linearly in phi (its row is a grid elevation) and
  applies the phase functions at its own nu = w . s, so the Mie forward peak is exact:
      L = S_R p_R(nu) + S_M p_M(nu) + L_multiple.

The sun's angle never passes through a table dimension here, so the same code works for
a sun below the horizon (twilight: the Earth's shadow is in T_sun, which is zero where the
sun is below a point's horizon).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .atmosphere import SpectralAtmosphere, mie_phase, rayleigh_phase
from .bruneton import (
    Tables,
    clamp_cosine,
    clamp_radius,
    distance_to_nearest_boundary,
    exp_segment,
    get_scattering,
    get_transmittance_to_sun,
    mu_s_from_unit,
    ray_intersects_ground,
    ray_nodes,
    scattering_uvwz,
    view_radiance,
)

#: Nodes along each ray of the single-scattering quadrature and azimuths of the grid:
#: chosen by measurement against core/references/sky_single_quadrature.py (see
#: tests/test_sky_sunset.py): 128 nodes and 33 azimuths keep it within 0.4% RMS (3.1%
#: max) at sun zenith 30-92 deg; the grid costs well under a second for 512 rows.
DEFAULT_STEPS = 128
DEFAULT_N_PHI = 33


def single_scattering(atm: SpectralAtmosphere, T_table: np.ndarray, sizes, r, mu, mu_s, nu, ground, steps: int):
    """(S_R, S_M) (..., n): single scattering without the phase functions along rays
    (r, mu) for a sun at (mu_s, nu), on ``steps`` nodes (bruneton.ray_nodes, clustered at
    the ray's lowest point):
        S_k = E_sun beta_k int_0^d rho_k(t) exp(-tau(0, t)) T_sun(r_t, mu_s,t) dt,
    tau(0, t) accumulated along the ray itself, exactly for exponential profiles
    (bruneton.exp_segment of sigma_t between nodes), not as a ratio of two transmittance
    table entries (that ratio is what limited near-horizon views to ~7% at 376 nm);
    T_sun from the 2D transmittance table with the disc's visible fraction
    (bruneton.get_transmittance_to_sun); the integral piecewise exponential too."""
    dmax = distance_to_nearest_boundary(atm, r, mu, ground)
    nodes = ray_nodes(r, mu, dmax, steps)
    tau = 0.0
    acc = 0.0
    prev = None
    for d in nodes:
        r_d = clamp_radius(atm, np.sqrt(d * d + 2.0 * r * mu * d + r * r))
        mu_s_d = clamp_cosine((r * mu_s + d * nu) / r_d)
        dens = atm.densities(r_d - atm.bottom)
        sig = atm.extinction_from_densities(dens)
        if prev is not None:
            tau = tau + exp_segment(prev[0], sig, (d - prev[2])[..., None])
        Ts = np.exp(-tau) * get_transmittance_to_sun(atm, T_table, r_d, mu_s_d, sizes)
        f = np.concatenate([Ts * dens[0][..., None], Ts * dens[1][..., None]], -1)
        if prev is not None:
            acc = acc + exp_segment(prev[1], f, (d - prev[2])[..., None])
        prev = (sig, f, d)
    nl = len(atm.wavelengths)
    k = atm.solar_irradiance
    return acc[..., :nl] * k * atm.rayleigh_scattering, acc[..., nl:] * k * atm.mie_scattering


def multiple_only(tables: Tables) -> Tables:
    """The tables with single scattering taken out: combined minus single Rayleigh, no
    single Mie (view_radiance of these gives orders 2..N, and the ground's light)."""
    if tables.single_rayleigh is None:
        raise ValueError("these tables have no single_rayleigh table (built before issue 20); rebuild them")
    mult = np.maximum(tables.scattering - tables.single_rayleigh, 0.0)
    return replace(tables, scattering=mult, single_mie=np.zeros_like(tables.single_mie))


def texel_mu_s(atm: SpectralAtmosphere, sizes) -> np.ndarray:
    """mu_s at the centres of the scattering table's mu_s texels (the tables' mapping,
    bruneton.mu_s_from_unit)."""
    n = sizes.mu_s
    x = np.arange(n) / (n - 1)  # unit_from_coord at the texel centres
    return np.clip(mu_s_from_unit(atm, x, sizes), -1.0, 1.0)


def azimuth_cosine(mu, mu_s, nu):
    """cos phi, the azimuth between view and sun about the zenith, from the three cosines:
        nu = mu mu_s + cos(phi) sqrt(1 - mu^2) sqrt(1 - mu_s^2),
    1 where the azimuth is undefined (view or sun at the zenith or nadir)."""
    s = np.sqrt(np.maximum(1.0 - np.asarray(mu) ** 2, 0.0)) * math.sqrt(max(1.0 - mu_s * mu_s, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 1e-9, np.clip((nu - mu * mu_s) / np.where(s > 1e-9, s, 1.0), -1.0, 1.0), 1.0)


def nu_at(mu, mu_s, cos_phi):
    """nu of the direction (mu, phi) for a sun at mu_s (azimuth_cosine's inverse)."""
    return clamp_cosine(mu * mu_s + cos_phi * np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
                        * np.sqrt(np.maximum(1.0 - mu_s * mu_s, 0.0)))


def multiple_log_mu_s(atm: SpectralAtmosphere, mult: Tables, r, mu, mu_s: float, nu) -> np.ndarray:
    """The multiple-scattering radiance (phase included, rays to the sky) at one sun mu_s,
    from the two texel columns mu_s,0 and mu_s,1 around it, each read at the same view
    zenith and the same azimuth from the sun (nu_j = nu_at(mu, mu_s,j, cos phi)), then
    blended geometrically,
        M = M_0^(1 - f) M_1^f,   M_j = S(r, mu, mu_s,j, nu_j) p_R(nu_j),
    (linearly where either is 0) and linearly in the other dimensions.

    Why the same azimuth: the medium tables' top mu_s columns are the sun at zenith angles
    57 and 0 deg; at mu_s = 1 every nu texel holds the one nu = mu (nu is clamped to the
    values possible for mu, mu_s), so a blend at fixed nu mixes a sky 57 deg away from the
    sun with the sky at the zenith sun's nu = mu (measured at sun zenith 30 deg: orders
    2..8 30% too bright towards the sun, 25% too dark away from it; the full sky 4.8% RMS
    from the path tracer, 1.1% at the same azimuth). Why geometric: below the horizon the
    glow falls by orders of magnitude from one texel to the next (16 texels over 0-114
    deg); a linear blend there keeps a fraction of the brighter texel (measured: the
    twilight sky at -18 deg thousands of times too bright)."""
    sizes = mult.sizes
    ground = np.zeros(np.shape(r), bool)
    u_mu_s = scattering_uvwz(atm, np.asarray(r), np.asarray(mu), np.full(np.shape(r), mu_s), np.asarray(nu),
                             ground, sizes)[1]
    x = np.clip(np.asarray(u_mu_s) * sizes.mu_s - 0.5, 0.0, sizes.mu_s - 1.0)
    j0 = np.minimum(np.floor(x).astype(int), sizes.mu_s - 2)
    f = (x - j0)[..., None]
    cols = texel_mu_s(atm, sizes)
    if mu_s < cols[1]:
        # deep twilight (the sun below the second column, about -15 deg): extrapolate
        # geometrically in the sun's zenith angle from columns 1 and 2 (issue 20: the
        # brute-force reference falls at a steady rate in angle, ~0.5 decades a degree in
        # green from -10 to -18 deg; the blend towards the edge column, in the texture's
        # coordinate, falls at half that)
        j0 = np.ones_like(j0)
        th1, th2 = math.acos(cols[1]), math.acos(cols[2])
        f = np.full(f.shape, (math.acos(max(mu_s, cols[0])) - th1) / (th2 - th1))
    elif cols[int(j0.flat[0]) + 1] <= 0.0:
        # twilight between two columns below the horizon: the fraction in the sun's zenith
        # angle, not in the texture's coordinate (issue 20: the guided order-2 reference at
        # -12 deg is within 6-22% of the geometric blend in angle of its own values at the
        # -10.0 / -14.9 deg columns, and 1.36-1.69x the blend in the texture's coordinate)
        j = int(j0.flat[0])
        ta, tb = math.acos(cols[j]), math.acos(cols[j + 1])
        f = np.full(f.shape, (math.acos(mu_s) - ta) / (tb - ta))
    cos_phi = azimuth_cosine(mu, mu_s, nu)
    nu0, nu1 = nu_at(mu, cols[j0], cos_phi), nu_at(mu, cols[j0 + 1], cos_phi)
    m0 = get_scattering(atm, mult.scattering, r, mu, cols[j0], nu0, ground, sizes) * rayleigh_phase(nu0)[..., None]
    m1 = get_scattering(atm, mult.scattering, r, mu, cols[j0 + 1], nu1, ground, sizes) * rayleigh_phase(nu1)[..., None]
    both = (m0 > 0) & (m1 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        geo = np.exp((1.0 - f) * np.log(np.where(both, m0, 1.0)) + f * np.log(np.where(both, m1, 1.0)))
    return np.where(both, geo, np.maximum(m0 * (1.0 - f) + m1 * f, 0.0))


def grid_directions(mu_rows, phis, sun) -> np.ndarray:
    """Unit directions (rows, n_phi, 3) at zenith cosines mu_rows and azimuths phis (rad)
    measured from the sun's azimuth."""
    sun_az = math.atan2(sun[1], sun[0]) if abs(sun[0]) + abs(sun[1]) > 0 else 0.0
    mu = np.asarray(mu_rows, float)[:, None]
    st = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    az = sun_az + np.asarray(phis, float)[None, :] + 0.0 * mu
    return np.stack([st * np.cos(az), st * np.sin(az), np.broadcast_to(mu, az.shape)], -1)


def ground_multiple(atm: SpectralAtmosphere, mult: Tables, altitude: float, dirs, sun) -> np.ndarray:
    """L_mult (..., n) for grid directions dirs (..., 3): for rays that hit the ground, what
    view_radiance of the multiple-only tables gives there (the ground's reflected light and
    the aerial perspective's orders 2..N); 0 for rays to the sky (multiple_log_mu_s)."""
    dirs = np.asarray(dirs, float)
    r = atm.bottom + altitude
    ground = ray_intersects_ground(atm, np.full(dirs.shape[:-1], r), dirs[..., 2])
    out = np.zeros((*dirs.shape[:-1], len(atm.wavelengths)))
    if ground.any():
        out[ground] = view_radiance(atm, mult, altitude, dirs[ground], sun)
    return out


def sky_grid(atm: SpectralAtmosphere, tables: Tables, altitude: float, mu_rows, sun, steps: int = DEFAULT_STEPS,
             n_phi: int = DEFAULT_N_PHI, mult_tables: Tables | None = None):
    """(S_R, S_M, L_mult), each (rows, n_phi, n): single scattering without the phases and
    the multiple-scattering (plus ground) radiance on the grid of view zenith cosines
    ``mu_rows`` x azimuths phi_j = pi j / (n_phi - 1) from the sun. The viewer is at
    ``altitude`` (inside the atmosphere). The numpy grid; gpu_shaders/sky_sun_grid.py
    computes the same on the GPU (radiance_rows takes either)."""
    r = atm.bottom + altitude
    phis = np.linspace(0.0, math.pi, n_phi)
    dirs = grid_directions(mu_rows, phis, sun)
    mu = dirs[..., 2]
    nu = np.clip(dirs @ sun, -1.0, 1.0)
    rr = np.full(mu.shape, r)
    ground = ray_intersects_ground(atm, rr, mu)
    S_R, S_M = single_scattering(atm, tables.transmittance, tables.sizes, rr, mu,
                                 np.full(mu.shape, float(sun[2])), nu, ground, steps)
    mult = mult_tables if mult_tables is not None else multiple_only(tables)
    L_mult = ground_multiple(atm, mult, altitude, dirs, sun)
    sky = ~ground
    if sky.any():
        L_mult[sky] = multiple_log_mu_s(atm, mult, rr[sky], mu[sky], float(sun[2]), nu[sky])
    return S_R, S_M, L_mult


def interpolate_phi(grid: np.ndarray, phi) -> np.ndarray:
    """grid (rows, n_phi, n) at azimuths phi (rows, W) in [0, pi] (linear): (rows, W, n)."""
    n_phi = grid.shape[1]
    x = np.clip(np.asarray(phi, float) / math.pi * (n_phi - 1), 0.0, n_phi - 1)
    i0 = np.minimum(np.floor(x).astype(np.int64), n_phi - 2)
    f = (x - i0)[..., None]
    rows = np.arange(grid.shape[0])[:, None]
    return grid[rows, i0] * (1.0 - f) + grid[rows, i0 + 1] * f


def assemble(atm: SpectralAtmosphere, S_R, S_M, L_mult, dirs, sun) -> np.ndarray:
    """Per pixel: the grids interpolated at its azimuth from the sun, the phases at its own
    nu: L = S_R p_R(nu) + S_M p_M(nu) + L_mult, (rows, W, n); L_mult may be None."""
    sun_az = math.atan2(sun[1], sun[0]) if abs(sun[0]) + abs(sun[1]) > 0 else 0.0
    phi = np.abs(np.angle(np.exp(1j * (np.arctan2(dirs[..., 1], dirs[..., 0]) - sun_az))))
    nu = np.clip(dirs @ sun, -1.0, 1.0)
    L = (interpolate_phi(S_R, phi) * rayleigh_phase(nu)[..., None]
         + interpolate_phi(S_M, phi) * mie_phase(atm.atmosphere.mie_g, nu)[..., None])
    return L if L_mult is None else L + interpolate_phi(L_mult, phi)


def radiance_rows(atm: SpectralAtmosphere, tables: Tables, altitude: float, dirs, sun, steps: int = DEFAULT_STEPS,
                  n_phi: int = DEFAULT_N_PHI, mult_tables: Tables | None = None, grid=None) -> np.ndarray:
    """Spectral radiance (rows, W, n) for directions dirs (rows, W, 3) whose rows share one
    zenith cosine (an equirectangular texture's rows, or any such set): the grid for this
    sun, interpolated in azimuth, phases applied per direction (module docstring).
    ``grid`` computes the grid (sky_grid's signature; default sky_grid, numpy)."""
    dirs = np.asarray(dirs, float)
    sun = np.asarray(sun, float)
    S_R, S_M, L_mult = (grid or sky_grid)(atm, tables, altitude, dirs[:, 0, 2], sun, steps, n_phi, mult_tables)
    return assemble(atm, S_R, S_M, L_mult, dirs, sun)


def single_rows(atm: SpectralAtmosphere, transmittance: np.ndarray, sizes, altitude: float, dirs, sun,
                steps: int = DEFAULT_STEPS, n_phi: int = DEFAULT_N_PHI) -> np.ndarray:
    """Single scattering alone (rows, W, n), as radiance_rows computes it, from the 2D
    transmittance table only (for the test against the converged quadrature)."""
    dirs = np.asarray(dirs, float)
    sun = np.asarray(sun, float)
    r = atm.bottom + altitude
    phis = np.linspace(0.0, math.pi, n_phi)
    g = grid_directions(dirs[:, 0, 2], phis, sun)
    mu = g[..., 2]
    rr = np.full(mu.shape, r)
    S_R, S_M = single_scattering(atm, transmittance, sizes, rr, mu, np.full(mu.shape, float(sun[2])),
                                 np.clip(g @ sun, -1, 1), ray_intersects_ground(atm, rr, mu), steps)
    return assemble(atm, S_R, S_M, None, dirs, sun)
