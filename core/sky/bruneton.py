"""Precomputed atmospheric scattering (Bruneton and Neyret 2008; Bruneton's 2017
reimplementation): tables of transmittance, single scattering (Rayleigh and Mie), indirect
irradiance and multiple scattering by orders, then sky and aerial-perspective radiance read
from them.

Geometry. A planet of radius r_b (``bottom``) under an atmosphere to r_t (``top``). A point
is described by its distance r to the planet's centre; a view ray by mu = cos(view zenith
angle); the sun by mu_s = cos(sun zenith angle) and nu = cos(angle between view and sun).
H = sqrt(r_t^2 - r_b^2) is the distance to the top boundary along the horizon from the
ground, rho = sqrt(r^2 - r_b^2) the same from radius r.

Along a ray from (r, mu), the point at distance d has radius
    r_d = sqrt(d^2 + 2 r mu d + r^2)                               (1)
and the ray leaves the atmosphere at d_top = -r mu + sqrt(r^2 (mu^2 - 1) + r_t^2)  (2)
or hits the ground at d_bot = -r mu - sqrt(r^2 (mu^2 - 1) + r_b^2) when
mu < 0 and r^2 (mu^2 - 1) + r_b^2 >= 0.                           (3)

Tables (Bruneton 2017 layout and parameterisation; sizes in ``TableSizes``):
- transmittance T(r, mu) to the top boundary, 256 x 64: x_mu = (d_top - d_min) / (d_max -
  d_min) with d_min = r_t - r, d_max = rho + H; x_r = rho / H.
- scattering S(r, mu, mu_s, nu), 32 (r) x 128 (mu) x 32 (mu_s) x 8 (nu), stored as a 3D
  texture (R, MU, NU * MU_S): u_r = rho / H; u_mu splits at the horizon (rays hitting the
  ground in the lower half, by distance to the ground; the others in the upper half, by
  distance to the top); u_mu_s from the distance to the top from the ground in the sun's
  direction, limited by the largest sun zenith angle; u_nu = (nu + 1) / 2. The combined
  table holds Rayleigh single scattering plus all multiple orders divided by the Rayleigh
  phase function; single Mie scattering has its own table. Phase functions are applied
  when the tables are read.
- indirect irradiance E(r, mu_s) at a horizontal surface, 64 x 16.

Units: the solar spectral irradiance is in W/(m^2 nm), so tables and radiances are
spectral, W/(m^2 sr nm); ``render`` converts the spectrum to linear Rec.709 with
CIE 1931 (atmosphere.spectrum_to_rgb), so the texture is radiance in W/(m^2 sr) per
channel (Y = 1 means 683 cd/m^2).

This module holds the functions, each with its equation, as Bruneton's functions.glsl
does: geometry, texture parameterisations, transmittance, single and multiple scattering,
irradiance, and the sky and aerial-perspective lookups. ``bruneton_tables`` builds and
caches the tables (his model.cc), ``core/methods/sky_precomputed.py`` is the method.
Everything here is numpy (float64 arithmetic, tables stored as float32); the GPU family
gpu_shaders/sky_precomputed.py builds the same tables with compute shaders.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .atmosphere import (
    SpectralAtmosphere,
    mie_phase,
    rayleigh_phase,
)

# --------------------------------------------------------------------------- sizes


@dataclass(frozen=True)
class TableSizes:
    """Table resolutions and quadrature sample counts (Bruneton's defaults)."""

    transmittance_w: int = 256   # mu
    transmittance_h: int = 64    # r
    r: int = 32
    mu: int = 128
    mu_s: int = 32
    nu: int = 8
    irradiance_w: int = 64       # mu_s
    irradiance_h: int = 16       # r
    transmittance_samples: int = 500
    scattering_samples: int = 50     # along a ray (single and multiple scattering)
    sphere_samples: int = 16         # zenith steps of the sphere integral (azimuth: twice)
    irradiance_samples: int = 32     # zenith steps over the sphere (hemisphere: half)
    #: None: Bruneton's mu_s mapping (all suns, dense near the zenith). (e0, e1) in degrees:
    #: the twilight tables' mapping, uniform in sun elevation from e0 to e1 (clamped outside;
    #: issue 20, mu_s_unit). Left out of the cache key when None.
    mu_s_elevations: tuple[float, float] | None = None

    @staticmethod
    def reduced() -> TableSizes:
        """Small tables for tests (minutes -> seconds)."""
        return TableSizes(64, 16, 8, 32, 8, 4, 32, 8, 100, 20, 6, 8)

    @property
    def scattering_shape(self) -> tuple[int, int, int]:
        """3D texture shape (depth R, height MU, width NU * MU_S)."""
        return self.r, self.mu, self.nu * self.mu_s


@dataclass
class Tables:
    """Precomputed tables, channel-last, float32. transmittance (H, W, n); scattering and
    single_mie (R, MU, NU * MU_S, n); irradiance (H, W, n). single_rayleigh (same shape as
    scattering) is single Rayleigh scattering alone, so that scattering - single_rayleigh
    is the multiple-scattering part (the per-sun sky, core/sky/sun_sky.py, computes the
    single part itself)."""

    transmittance: np.ndarray
    scattering: np.ndarray
    single_mie: np.ndarray
    irradiance: np.ndarray
    sizes: TableSizes
    wavelengths: np.ndarray
    seconds: float = 0.0
    builder: str = "numpy"
    single_rayleigh: np.ndarray | None = None
    #: the twilight tables of the same atmosphere (core/methods/sky_precomputed.py), a
    #: loader set by the method's prepare (so they come from the same builder), called
    #: once on the first sun below the switch; None: the method loads or builds them itself
    twilight: object = None


# --------------------------------------------------------------------------- geometry


def safe_sqrt(a):
    return np.sqrt(np.maximum(a, 0.0))


def clamp_cosine(mu):
    return np.clip(mu, -1.0, 1.0)


def clamp_radius(atm: SpectralAtmosphere, r):
    return np.clip(r, atm.bottom, atm.top)


def distance_to_top(atm, r, mu):
    """Eq. (2): d_top = -r mu + sqrt(r^2 (mu^2 - 1) + r_t^2)."""
    return np.maximum(-r * mu + safe_sqrt(r * r * (mu * mu - 1.0) + atm.top**2), 0.0)


def distance_to_bottom(atm, r, mu):
    """d_bot = -r mu - sqrt(r^2 (mu^2 - 1) + r_b^2)."""
    return np.maximum(-r * mu - safe_sqrt(r * r * (mu * mu - 1.0) + atm.bottom**2), 0.0)


def ray_intersects_ground(atm, r, mu):
    """Eq. (3)."""
    return (mu < 0.0) & (r * r * (mu * mu - 1.0) + atm.bottom**2 >= 0.0)


def distance_to_nearest_boundary(atm, r, mu, ground):
    return np.where(ground, distance_to_bottom(atm, r, mu), distance_to_top(atm, r, mu))


def coord_from_unit(x, n: int):
    """Texel-centre mapping: [0, 1] -> [0.5 / n, 1 - 0.5 / n]."""
    return 0.5 / n + x * (1.0 - 1.0 / n)


def unit_from_coord(u, n: int):
    return (u - 0.5 / n) / (1.0 - 1.0 / n)


def _H(atm):
    return math.sqrt(atm.top**2 - atm.bottom**2)


# --------------------------------------------------------------------------- sampling


def sample2d(tex: np.ndarray, u, v) -> np.ndarray:
    """Bilinear lookup with clamp-to-edge, as a GL sampler: tex (H, W, n), u across W,
    v across H, both in [0, 1] with texel centres at (i + 0.5) / size."""
    h, w, _ = tex.shape
    x = np.asarray(u, float) * w - 0.5
    y = np.asarray(v, float) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    return ((tex[ya, xa] * (1 - fx) + tex[ya, xb] * fx) * (1 - fy)
            + (tex[yb, xa] * (1 - fx) + tex[yb, xb] * fx) * fy)


def sample3d(tex: np.ndarray, u, v, w) -> np.ndarray:
    """Trilinear lookup with clamp-to-edge: tex (D, H, W, n); u across W, v across H, w
    across D."""
    d, h, wd, n = tex.shape
    flat = tex.reshape(-1, n)
    coords = []
    for c, size in ((u, wd), (v, h), (w, d)):
        x = np.asarray(c, float) * size - 0.5
        x0 = np.floor(x)
        f = x - x0
        x0 = x0.astype(np.int64)
        coords.append((np.clip(x0, 0, size - 1), np.clip(x0 + 1, 0, size - 1), f[..., None]))
    (xa, xb, fx), (ya, yb, fy), (za, zb, fz) = coords
    out = 0.0
    for zi, wz in ((za, 1 - fz), (zb, fz)):
        for yi, wy in ((ya, 1 - fy), (yb, fy)):
            base = (zi * h + yi) * wd
            out = out + (flat[base + xa] * (1 - fx) + flat[base + xb] * fx) * (wy * wz)
    return out


# --------------------------------------------------------------------------- quadrature


def ray_nodes(r, mu, d_max, n: int) -> list:
    """n + 1 distances along the ray (r, mu) covering [0, d_max] (arrays shaped like r).

    The densities fall off exponentially with altitude (scale heights down to 1.2 km over
    a 60 km atmosphere), so equal steps waste most samples: the ray is split at its lowest
    point t_c = clamp(-r mu, 0, d_max) and each side gets n / 2 intervals clustered
    quadratically towards t_c (d = t_c (1 - (1 - s)^2) before it, t_c + (d_max - t_c) s^2
    after). Upward rays have t_c = 0: the first side is empty."""
    r = np.asarray(r, float)
    mu = np.asarray(mu, float)
    d_max = np.asarray(d_max, float)
    t_c = np.clip(-r * mu, 0.0, d_max)
    h = max(n // 2, 1)
    s = np.linspace(0.0, 1.0, h + 1)
    return [t_c * (1.0 - (1.0 - si) ** 2) for si in s] + [t_c + (d_max - t_c) * si**2 for si in s[1:]]


def exp_segment(fa, fb, dt):
    """int_a^b f for an f that varies exponentially between its end values fa, fb >= 0:
    dt (fb - fa) / ln(fb / fa) (exact for exponential profiles, the usual case here);
    the trapezoid rule dt (fa + fb) / 2 where that is undefined (a zero or equal ends)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = fb / fa
        ok = (fa > 1e-30) & (fb > 1e-30) & (np.abs(ratio - 1.0) > 1e-4)
        e = np.where(ok, (fb - fa) / np.log(np.where(ok, ratio, 2.0)), 0.5 * (fa + fb))
    return e * dt


def integrate_along(nodes: list, integrand) -> np.ndarray:
    """sum over consecutive nodes of exp_segment(f(d_i), f(d_i+1), d_i+1 - d_i), with
    f = integrand(d) evaluated once per node."""
    total = 0.0
    f_prev = integrand(nodes[0])
    for a, b in itertools.pairwise(nodes):
        f = integrand(b)
        dt = b - a
        total = total + exp_segment(f_prev, f, dt[..., None] if np.ndim(f) > np.ndim(dt) else dt)
        f_prev = f
    return total


# --------------------------------------------------------------------------- transmittance


def optical_lengths_to_top(atm: SpectralAtmosphere, r, mu, samples: int):
    """Integral of each density along the ray to the top boundary (m), piecewise
    exponential (exp_segment) on ``ray_nodes``: L_k = int_0^d_top rho_k(r_d - r_b) dd, r_d by eq. (1).
    Returns (L_R, L_M, L_O) shaped like r."""
    r = np.asarray(r, float)
    mu = np.asarray(mu, float)

    def dens(d):
        return np.stack(atm.densities(np.sqrt(d * d + 2.0 * r * mu * d + r * r) - atm.bottom), -1)

    out = integrate_along(ray_nodes(r, mu, distance_to_top(atm, r, mu), samples), dens)
    return out[..., 0], out[..., 1], out[..., 2]


def transmittance_to_top_exact(atm: SpectralAtmosphere, r, mu, samples: int = 500) -> np.ndarray:
    """T(r, mu) = exp(-(beta_R L_R + beta_M,ext L_M + beta_O L_O)), shape (..., n)."""
    LR, LM, LO = optical_lengths_to_top(atm, r, mu, samples)
    return np.exp(-(LR[..., None] * atm.rayleigh_scattering + LM[..., None] * atm.mie_extinction
                    + LO[..., None] * atm.ozone_absorption))


def transmittance_uv(atm, r, mu, sizes: TableSizes):
    """(u, v) of the transmittance table for (r, mu)."""
    H = _H(atm)
    rho = safe_sqrt(r * r - atm.bottom**2)
    d = distance_to_top(atm, r, mu)
    d_min = atm.top - r
    d_max = rho + H
    x_mu = (d - d_min) / (d_max - d_min)
    x_r = rho / H
    return coord_from_unit(x_mu, sizes.transmittance_w), coord_from_unit(x_r, sizes.transmittance_h)


def transmittance_r_mu(atm, u, v, sizes: TableSizes):
    """Inverse of transmittance_uv: (r, mu) at a texel."""
    H = _H(atm)
    x_mu = unit_from_coord(u, sizes.transmittance_w)
    x_r = unit_from_coord(v, sizes.transmittance_h)
    rho = H * x_r
    r = np.sqrt(rho * rho + atm.bottom**2)
    d_min = atm.top - r
    d_max = rho + H
    d = d_min + x_mu * (d_max - d_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.where(d == 0.0, 1.0, (H * H - rho * rho - d * d) / (2.0 * r * d))
    return r, clamp_cosine(mu)


def compute_transmittance_table(atm: SpectralAtmosphere, sizes: TableSizes) -> np.ndarray:
    """T(r, mu) at every texel of the transmittance table: (H, W, n) float32."""
    j, i = np.meshgrid(np.arange(sizes.transmittance_h), np.arange(sizes.transmittance_w), indexing="ij")
    r, mu = transmittance_r_mu(atm, (i + 0.5) / sizes.transmittance_w, (j + 0.5) / sizes.transmittance_h, sizes)
    return transmittance_to_top_exact(atm, r, mu, sizes.transmittance_samples).astype(np.float32)


def get_transmittance_to_top(atm, T, r, mu, sizes):
    u, v = transmittance_uv(atm, r, mu, sizes)
    return sample2d(T, u, v)


def get_transmittance(atm, T, r, mu, d, ground, sizes):
    """Transmittance between the point (r, mu) and the point at distance d on its ray:
    T(r, mu) / T(r_d, mu_d), or, for rays hitting the ground, the ratio along the reversed
    ray T(r_d, -mu_d) / T(r, -mu) (the table only covers rays reaching the top)."""
    r_d = clamp_radius(atm, np.sqrt(d * d + 2.0 * r * mu * d + r * r))
    mu_d = clamp_cosine((r * mu + d) / r_d)
    g = np.asarray(ground)[..., None]
    a = get_transmittance_to_top(atm, T, r_d, -mu_d, sizes) / np.maximum(get_transmittance_to_top(atm, T, r, -mu, sizes), 1e-30)
    b = get_transmittance_to_top(atm, T, r, mu, sizes) / np.maximum(get_transmittance_to_top(atm, T, r_d, mu_d, sizes), 1e-30)
    return np.minimum(np.where(g, a, b), 1.0)


def get_transmittance_to_sun(atm, T, r, mu_s, sizes):
    """T to the top towards the sun times the visible fraction of the sun's disc above the
    horizon: smoothstep(-sin_h alpha_s, sin_h alpha_s, mu_s - cos_h), sin_h = r_b / r."""
    sin_h = atm.bottom / r
    cos_h = -safe_sqrt(1.0 - sin_h * sin_h)
    a = atm.atmosphere.sun_angular_radius * sin_h
    t = np.clip((mu_s - cos_h + a) / (2 * a), 0.0, 1.0)
    return get_transmittance_to_top(atm, T, r, mu_s, sizes) * (t * t * (3 - 2 * t))[..., None]


# --------------------------------------------------------------------------- scattering parameterisation


def scattering_uvwz(atm, r, mu, mu_s, nu, ground, sizes: TableSizes):
    """(u_nu, u_mu_s, u_mu, u_r) for (r, mu, mu_s, nu); see the module docstring."""
    H = _H(atm)
    rho = safe_sqrt(r * r - atm.bottom**2)
    u_r = coord_from_unit(rho / H, sizes.r)
    r_mu = r * mu
    disc = r_mu * r_mu - r * r + atm.bottom**2
    half = sizes.mu // 2
    with np.errstate(divide="ignore", invalid="ignore"):
        # Rays hitting the ground: by the distance to the ground, in the lower half.
        d = -r_mu - safe_sqrt(disc)
        d_min = r - atm.bottom
        d_max = rho
        xg = np.where(d_max == d_min, 0.0, (d - d_min) / (d_max - d_min))
        u_ground = 0.5 - 0.5 * coord_from_unit(xg, half)
        # Other rays: by the distance to the top, in the upper half.
        d = -r_mu + safe_sqrt(disc + H * H)
        d_min = atm.top - r
        d_max = rho + H
        u_sky = 0.5 + 0.5 * coord_from_unit((d - d_min) / (d_max - d_min), half)
    u_mu = np.where(ground, u_ground, u_sky)
    u_mu_s = coord_from_unit(mu_s_unit(atm, mu_s, sizes), sizes.mu_s)
    u_nu = (nu + 1.0) / 2.0
    return u_nu, u_mu_s, u_mu, u_r


def mu_s_unit(atm, mu_s, sizes: TableSizes):
    """x in [0, 1] of the scattering table's mu_s dimension for the sun cosine mu_s.
    Bruneton's (sizes.mu_s_elevations None): from the distance to the top from the ground
    in the sun's direction, limited by the largest sun zenith angle. The twilight tables'
    ((e0, e1) degrees): uniform in the sun's elevation, x = (asin(mu_s) - e0) / (e1 - e0),
    clamped to [0, 1] (a sun outside e0..e1 reads the edge column)."""
    if sizes.mu_s_elevations is not None:
        e0, e1 = (math.radians(e) for e in sizes.mu_s_elevations)
        return np.clip((np.arcsin(clamp_cosine(mu_s)) - e0) / (e1 - e0), 0.0, 1.0)
    H = _H(atm)
    d = distance_to_top(atm, atm.bottom, mu_s)
    d_min = atm.top - atm.bottom
    d_max = H
    a = (d - d_min) / (d_max - d_min)
    mu_s_min = math.cos(atm.atmosphere.max_sun_zenith_angle)
    A = (distance_to_top(atm, atm.bottom, np.float64(mu_s_min)) - d_min) / (d_max - d_min)
    return np.maximum(1.0 - a / A, 0.0) / (1.0 + a)


def mu_s_from_unit(atm, x_mu_s, sizes: TableSizes):
    """mu_s_unit's inverse: the sun cosine at x in [0, 1]."""
    if sizes.mu_s_elevations is not None:
        e0, e1 = (math.radians(e) for e in sizes.mu_s_elevations)
        return np.sin(e0 + np.asarray(x_mu_s, float) * (e1 - e0))
    H = _H(atm)
    d_min = atm.top - atm.bottom
    d_max = H
    mu_s_min = math.cos(atm.atmosphere.max_sun_zenith_angle)
    A = (float(distance_to_top(atm, atm.bottom, np.float64(mu_s_min))) - d_min) / (d_max - d_min)
    a = (A - x_mu_s * A) / (1.0 + x_mu_s * A)
    d = d_min + np.minimum(a, A) * (d_max - d_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d == 0.0, 1.0, clamp_cosine((H * H - d * d) / (2.0 * atm.bottom * d)))


def scattering_texel_params(atm, sizes: TableSizes):
    """(r, mu, mu_s, nu, ground) at the centre of every texel of the 3D scattering texture,
    each of shape (R, MU, NU * MU_S). nu is clamped to the values possible for mu, mu_s."""
    R, MU, X = sizes.scattering_shape
    z, y, x = np.meshgrid(np.arange(R) + 0.5, np.arange(MU) + 0.5, np.arange(X) + 0.5, indexing="ij")
    frag_nu = np.floor(x / sizes.mu_s)
    frag_mu_s = np.mod(x, sizes.mu_s)
    u_nu = frag_nu / (sizes.nu - 1)
    u_mu_s = frag_mu_s / sizes.mu_s
    u_mu = y / MU
    u_r = z / R
    H = _H(atm)
    rho = H * unit_from_coord(u_r, sizes.r)
    r = np.sqrt(rho * rho + atm.bottom**2)
    half = sizes.mu // 2
    ground = u_mu < 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        d_min = r - atm.bottom
        d_max = rho
        d = d_min + (d_max - d_min) * unit_from_coord(1.0 - 2.0 * u_mu, half)
        mu_g = np.where(d == 0.0, -1.0, clamp_cosine(-(rho * rho + d * d) / (2.0 * r * d)))
        d_min = atm.top - r
        d_max = rho + H
        d = d_min + (d_max - d_min) * unit_from_coord(2.0 * u_mu - 1.0, half)
        mu_t = np.where(d == 0.0, 1.0, clamp_cosine((H * H - rho * rho - d * d) / (2.0 * r * d)))
    mu = np.where(ground, mu_g, mu_t)
    mu_s = mu_s_from_unit(atm, unit_from_coord(u_mu_s, sizes.mu_s), sizes)
    nu = clamp_cosine(u_nu * 2.0 - 1.0)
    s = np.sqrt((1.0 - mu * mu) * (1.0 - mu_s * mu_s))
    nu = np.clip(nu, mu * mu_s - s, mu * mu_s + s)
    return r, mu, mu_s, nu, ground


def get_scattering(atm, tex, r, mu, mu_s, nu, ground, sizes: TableSizes):
    """S(r, mu, mu_s, nu) from a 3D scattering texture: trilinear in (mu_s, mu, r) within
    the two nu slices around nu, then linear between the slices."""
    u_nu, u_mu_s, u_mu, u_r = scattering_uvwz(atm, r, mu, mu_s, nu, ground, sizes)
    tx = u_nu * (sizes.nu - 1)
    t0 = np.floor(tx)
    f = (tx - t0)[..., None]
    a = sample3d(tex, (t0 + u_mu_s) / sizes.nu, u_mu, u_r)
    b = sample3d(tex, (t0 + 1.0 + u_mu_s) / sizes.nu, u_mu, u_r)
    return a * (1.0 - f) + b * f


def get_scattering_log_mu_s(atm, tex, r, mu, mu_s, nu, ground, sizes: TableSizes):
    """S(r, mu, mu_s, nu) as get_scattering, but between the two mu_s texel columns around
    mu_s blended geometrically (S_0^(1 - f) S_1^f; linearly where either is 0). Near and
    below the horizon the scattering falls by orders of magnitude from one mu_s column to
    the next, and a linear blend keeps a fraction of the brighter one: read along a ray
    whose points see the sun at ever lower angles (the transport of each order), it made
    the multiple scattering of a sunset and twilight too bright."""
    u_nu, u_mu_s, u_mu, u_r = scattering_uvwz(atm, r, mu, mu_s, nu, ground, sizes)
    n = sizes.mu_s
    x = np.asarray(u_mu_s) * n - 0.5
    j0 = np.clip(np.floor(x), 0, n - 2)
    f = np.clip(x - j0, 0.0, 1.0)[..., None]
    tx = u_nu * (sizes.nu - 1)
    t0 = np.floor(tx)
    g = (tx - t0)[..., None]
    cols = []
    for j in (j0, j0 + 1.0):
        uc = (j + 0.5) / n
        a = sample3d(tex, (t0 + uc) / sizes.nu, u_mu, u_r)
        b = sample3d(tex, (t0 + 1.0 + uc) / sizes.nu, u_mu, u_r)
        cols.append(a * (1.0 - g) + b * g)
    s0, s1 = cols
    both = (s0 > 0) & (s1 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        geo = np.exp((1.0 - f) * np.log(np.where(both, s0, 1.0)) + f * np.log(np.where(both, s1, 1.0)))
    return np.where(both, geo, s0 * (1.0 - f) + s1 * f)


# --------------------------------------------------------------------------- single scattering


def compute_single_scattering(atm, T, r, mu, mu_s, nu, ground, sizes: TableSizes):
    """Single scattering without the phase functions:
        S_R = E_sun beta_R int_0^d rho_R(r_d) T(r, mu, d) T_sun(r_d, mu_s_d) dd,
    likewise S_M with beta_M; r_d by eq. (1), mu_s_d = (r mu_s + d nu) / r_d; trapezoid
    rule with ``scattering_samples`` intervals. Returns (S_R, S_M), each (..., n)."""
    dmax = distance_to_nearest_boundary(atm, r, mu, ground)

    def f(d):
        r_d = clamp_radius(atm, np.sqrt(d * d + 2.0 * r * mu * d + r * r))
        mu_s_d = clamp_cosine((r * mu_s + d * nu) / r_d)
        t = get_transmittance(atm, T, r, mu, d, ground, sizes) * get_transmittance_to_sun(atm, T, r_d, mu_s_d, sizes)
        rho_r, rho_m, _ = atm.densities(r_d - atm.bottom)
        return np.concatenate([t * rho_r[..., None], t * rho_m[..., None]], -1)

    both = integrate_along(ray_nodes(r, mu, dmax, sizes.scattering_samples), f)
    nl = len(atm.wavelengths)
    sum_r, sum_m = both[..., :nl], both[..., nl:]
    k = atm.solar_irradiance
    return sum_r * k * atm.rayleigh_scattering, sum_m * k * atm.mie_scattering


# --------------------------------------------------------------------------- irradiance


def irradiance_uv(atm, r, mu_s, sizes):
    x_r = (r - atm.bottom) / (atm.top - atm.bottom)
    x_mu_s = mu_s * 0.5 + 0.5
    return coord_from_unit(x_mu_s, sizes.irradiance_w), coord_from_unit(x_r, sizes.irradiance_h)


def irradiance_texel_params(atm, sizes):
    j, i = np.meshgrid(np.arange(sizes.irradiance_h) + 0.5, np.arange(sizes.irradiance_w) + 0.5, indexing="ij")
    x_mu_s = unit_from_coord(i / sizes.irradiance_w, sizes.irradiance_w)
    x_r = unit_from_coord(j / sizes.irradiance_h, sizes.irradiance_h)
    return atm.bottom + x_r * (atm.top - atm.bottom), clamp_cosine(2.0 * x_mu_s - 1.0)


def get_irradiance(atm, E, r, mu_s, sizes):
    u, v = irradiance_uv(atm, r, mu_s, sizes)
    return sample2d(E, u, v)


def compute_direct_irradiance(atm, T, r, mu_s, sizes):
    """E_direct = E_sun T(r, mu_s) c(mu_s): c is the mean cosine over the sun's disc,
    0 below -alpha_s, mu_s above alpha_s, (mu_s + alpha_s)^2 / (4 alpha_s) between."""
    a = atm.atmosphere.sun_angular_radius
    c = np.where(mu_s < -a, 0.0, np.where(mu_s > a, mu_s, (mu_s + a) ** 2 / (4 * a)))
    return atm.solar_irradiance * get_transmittance_to_top(atm, T, r, mu_s, sizes) * c[..., None]


def _scattering_of_order(atm, single_r, single_m, multiple, r, mu, mu_s, nu, ground, order, sizes):
    """Radiance scattered ``order`` times arriving at r from direction mu: single
    scattering with its phase functions (order 1), else the multiple-scattering table of
    that order (phase already inside)."""
    if order == 1:
        return (get_scattering(atm, single_r, r, mu, mu_s, nu, ground, sizes) * rayleigh_phase(nu)[..., None]
                + get_scattering(atm, single_m, r, mu, mu_s, nu, ground, sizes)
                * mie_phase(atm.atmosphere.mie_g, nu)[..., None])
    return get_scattering(atm, multiple, r, mu, mu_s, nu, ground, sizes)


def compute_indirect_irradiance(atm, single_r, single_m, multiple, r, mu_s, order, sizes):
    """E_indirect(r, mu_s) = int_{upper hemisphere} L_order(r, omega) omega_z d omega,
    midpoint rule with irradiance_samples / 2 zenith and 2 irradiance_samples azimuth
    steps; the view is taken in the plane x-z of the sun, omega_s = (sqrt(1-mu_s^2), 0, mu_s)."""
    n = sizes.irradiance_samples
    dphi = math.pi / n
    dtheta = math.pi / n
    sx = safe_sqrt(1.0 - mu_s * mu_s)
    out = 0.0
    for j in range(n // 2):
        theta = (j + 0.5) * dtheta
        ct, st = math.cos(theta), math.sin(theta)
        for i in range(2 * n):
            phi = (i + 0.5) * dphi
            wx, wz = math.cos(phi) * st, ct
            nu = wx * sx + wz * mu_s
            L = _scattering_of_order(atm, single_r, single_m, multiple, r, np.full_like(r, wz), mu_s, nu,
                                     np.zeros(r.shape, bool), order, sizes)
            out = out + L * (wz * st * dtheta * dphi)
    return out


# --------------------------------------------------------------------------- multiple scattering


#: Width in mu of the band just above the horizon that the sphere integral's zenith rule
#: gives its own Gauss-Legendre nodes (sphere_zenith_nodes).
HORIZON_BAND = 0.05


def sphere_zenith_nodes(atm, r, n: int):
    """Zenith quadrature for the sphere integral at radius r: Gauss-Legendre in mu = cos
    theta with n / 2 nodes on each of three pieces: below the horizon
    mu_h = -sqrt(1 - (r_b / r)^2) (rays to the ground), the band [mu_h, mu_h + HORIZON_BAND]
    just above it, and the rest of the sky.
    The incident radiance jumps at the horizon (sky above, ground below) and peaks just
    above it, which a uniform midpoint rule in theta (Bruneton's) misses: with 10 steps it
    lost about 5% of the second order, with 16 about 2% (measured against the brute-force
    reference). In twilight the peak is all there is: a point in the Earth's shadow sees
    light only along rays that graze its horizon towards the sun and reach the sunlit
    upper atmosphere, a band a few hundredths wide in mu. Two pieces (n / 2 nodes above
    the horizon, the first ~3 deg above it) put one node in that band: measured on the
    medium tables' single scattering at the sun -10.0 and -14.9 deg columns, J of order 2
    was 2.25x / 1.17x a dense 64 x 128 integral at 376 nm and 0.98x / 0.26x at 815 nm; the
    band piece brings it to 0.95-0.97x / 0.90-0.97x (issue 20). Returns a list of (mu,
    weight) pairs, arrays shaped like r; the weights include d mu (so no sin theta factor)."""
    h = max(n // 2, 1)
    x, w = np.polynomial.legendre.leggauss(h)
    mu_h = -safe_sqrt(1.0 - (atm.bottom / r) ** 2)
    mu_b = mu_h + HORIZON_BAND
    out = []
    for a, b in ((-1.0, mu_h), (mu_h, mu_b), (mu_b, 1.0)):
        half = 0.5 * (b - a)
        out += [(a + half * (xi + 1.0), half * wi) for xi, wi in zip(x, w)]
    return out


def compute_scattering_density(atm, T, single_r, single_m, multiple, irradiance, r, mu, mu_s, nu, order, sizes):
    """J_n(r, mu, mu_s, nu): radiance scattered once more at r towards omega, from the
    radiance L_{n-1} arriving from every direction omega_i and the ground:
        J = int_sphere [L_{n-1}(r, omega_i) + T_g (a / pi) E_{n-2}(ground)]
            (beta_R rho_R p_R(omega . omega_i) + beta_M rho_M p_M(omega . omega_i)) d omega_i,
    where the ground term applies to directions hitting the ground at distance d_g (T_g
    the transmittance to it, a the albedo, E_{n-2} its irradiance of order n - 2 at normal
    n_g). omega = (sqrt(1 - mu^2), 0, mu); omega_s in the x-y-z frame with omega_s.z = mu_s
    and omega . omega_s = nu. Zenith: sphere_zenith_nodes (3 sphere_samples / 2 nodes: below
    the horizon, a band just above it, the rest); azimuth: midpoint rule with 2 sphere_samples steps."""
    ns = sizes.sphere_samples
    dphi = math.pi / ns
    wx0 = safe_sqrt(1.0 - mu * mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        sx = np.where(wx0 == 0.0, 0.0, (nu - mu * mu_s) / wx0)
    sy = safe_sqrt(1.0 - sx * sx - mu_s * mu_s)
    rho_r, rho_m, _ = atm.densities(r - atm.bottom)
    beta_r = rho_r[..., None] * atm.rayleigh_scattering
    beta_m = rho_m[..., None] * atm.mie_scattering
    albedo = atm.ground_albedo
    out = 0.0
    for ct, wmu in sphere_zenith_nodes(atm, r, ns):
        st = safe_sqrt(1.0 - ct * ct)
        ground = ray_intersects_ground(atm, r, ct)
        d_g = np.where(ground, distance_to_bottom(atm, r, ct), 0.0)
        T_g = np.where(ground[..., None], get_transmittance(atm, T, r, ct, d_g, ground, sizes), 0.0)
        for m in range(2 * ns):
            phi = (m + 0.5) * dphi
            wix, wiy, wiz = math.cos(phi) * st, math.sin(phi) * st, ct
            d_omega = wmu * dphi
            nu1 = sx * wix + sy * wiy + mu_s * wiz
            L = _scattering_of_order(atm, single_r, single_m, multiple, r, wiz, mu_s, nu1,
                                     ground, order - 1, sizes)
            if ground.any():
                # ground normal at the hit point: (r z + d_g omega_i) / |.|; its cosine with the sun
                gx, gy, gz = d_g * wix, d_g * wiy, r + d_g * wiz
                gn = np.sqrt(gx * gx + gy * gy + gz * gz)
                mu_g = clamp_cosine((gx * sx + gy * sy + gz * mu_s) / np.where(gn > 0, gn, 1.0))
                E = get_irradiance(atm, irradiance, np.full_like(r, atm.bottom), mu_g, sizes)
                L = L + np.where(ground[..., None], T_g * albedo * (1.0 / math.pi) * E, 0.0)
            nu2 = wx0 * wix + mu * wiz
            out = out + L * (beta_r * rayleigh_phase(nu2)[..., None]
                             + beta_m * mie_phase(atm.atmosphere.mie_g, nu2)[..., None]) * d_omega[..., None]
    return out


def compute_multiple_scattering(atm, T, density, r, mu, mu_s, nu, ground, sizes, log_mu_s: bool = False):
    """L_n(r, mu, mu_s, nu) = int_0^d J_n(r_d, mu_d, mu_s_d, nu) T(r, mu, d) dd along the
    ray (piecewise exponential on ``ray_nodes``), with mu_d = (r mu + d) / r_d and mu_s_d = (r mu_s + d nu) / r_d.
    ``log_mu_s``: J read with get_scattering_log_mu_s (geometric in mu_s) instead of
    get_scattering (Bruneton's linear texture read)."""
    dmax = distance_to_nearest_boundary(atm, r, mu, ground)
    read = get_scattering_log_mu_s if log_mu_s else get_scattering

    def f(d):
        r_i = clamp_radius(atm, np.sqrt(d * d + 2.0 * r * mu * d + r * r))
        mu_i = clamp_cosine((r * mu + d) / r_i)
        mu_s_i = clamp_cosine((r * mu_s + d * nu) / r_i)
        J = read(atm, density, r_i, mu_i, mu_s_i, nu, ground, sizes)
        return J * get_transmittance(atm, T, r, mu, d, ground, sizes)

    return integrate_along(ray_nodes(r, mu, dmax, sizes.scattering_samples), f)


# --------------------------------------------------------------------------- rendering


def get_combined_scattering(atm, tables: Tables, r, mu, mu_s, nu, ground):
    s = tables.sizes
    return (get_scattering(atm, tables.scattering, r, mu, mu_s, nu, ground, s),
            get_scattering(atm, tables.single_mie, r, mu, mu_s, nu, ground, s))


def sky_radiance(atm, tables: Tables, camera, view, sun):
    """Spectral radiance of the sky (W/(m^2 sr nm)) seen from ``camera`` (a point (3,),
    metres from the planet's centre) along unit ``view`` directions (..., 3), without the
    sun's disc and without the ground behind (rays to the ground stop there):
        L = S_comb(r, mu, mu_s, nu) p_R(nu) + S_M(r, mu, mu_s, nu) p_M(nu).
    A camera above the top is moved along the ray to the top boundary (or sees nothing)."""
    camera = np.asarray(camera, float)
    view = np.asarray(view, float)
    r = np.full(view.shape[:-1], np.linalg.norm(camera))
    rmu = view @ camera
    d_top = -rmu - safe_sqrt(rmu * rmu - r * r + atm.top**2)
    space = r > atm.top
    miss = space & ~(d_top > 0)
    move = space & (d_top > 0)
    cam = np.where(move[..., None], camera + view * d_top[..., None], camera)
    r = np.where(move, atm.top, r)
    rmu = np.where(move, rmu + d_top, rmu)
    r = np.minimum(r, atm.top)
    mu = clamp_cosine(rmu / r)
    mu_s = clamp_cosine((cam @ sun) / r)
    nu = clamp_cosine(view @ sun)
    ground = ray_intersects_ground(atm, r, mu)
    S, M = get_combined_scattering(atm, tables, r, mu, mu_s, nu, ground)
    L = S * rayleigh_phase(nu)[..., None] + M * mie_phase(atm.atmosphere.mie_g, nu)[..., None]
    return np.where(miss[..., None], 0.0, L)


def aerial_perspective(atm, tables: Tables, camera, point, sun):
    """Light scattered towards ``camera`` between it and a distant object at ``point``
    (metres, planet-centred, both inside the atmosphere), and the transmittance between:
        L_in = [S(x) - T(x, p) S(p)] phases,   with S from the tables at both ends,
    returns (in-scattered spectral radiance (..., n), transmittance (..., n)). The object's
    own radiance L_o reaches the camera as T L_o + L_in."""
    camera = np.asarray(camera, float)
    point = np.asarray(point, float)
    s = tables.sizes
    v = point - camera
    d = np.linalg.norm(v, axis=-1)
    view = v / np.maximum(d, 1e-9)[..., None]
    r = np.full(d.shape, min(float(np.linalg.norm(camera)), atm.top))
    mu = clamp_cosine((view @ camera) / r)
    mu_s = clamp_cosine((camera @ sun) / r)
    nu = clamp_cosine(view @ sun)
    ground = ray_intersects_ground(atm, r, mu)
    T = get_transmittance(atm, tables.transmittance, r, mu, d, ground, s)
    S, M = get_combined_scattering(atm, tables, r, mu, mu_s, nu, ground)
    r_p = clamp_radius(atm, np.sqrt(d * d + 2.0 * r * mu * d + r * r))
    mu_p = clamp_cosine((r * mu + d) / r_p)
    mu_s_p = clamp_cosine((r * mu_s + d * nu) / r_p)
    S_p, M_p = get_combined_scattering(atm, tables, r_p, mu_p, mu_s_p, nu, ground)
    S = np.maximum(S - T * S_p, 0.0)
    M = np.maximum(M - T * M_p, 0.0)
    # Bruneton's guard: the difference of single Mie scattering is unreliable for a sun
    # below the horizon; fade it out with smoothstep(0, 0.01, mu_s).
    t = np.clip(mu_s / 0.01, 0.0, 1.0)
    M = M * (t * t * (3 - 2 * t))[..., None]
    L = S * rayleigh_phase(nu)[..., None] + M * mie_phase(atm.atmosphere.mie_g, nu)[..., None]
    return L, T


def sun_and_sky_irradiance(atm, tables: Tables, point, normal, sun):
    """(sun, sky) spectral irradiance (W/(m^2 nm)) on a surface at ``point`` with unit
    ``normal``: E_sun T_sun(r, mu_s) max(n . s, 0), and the indirect table E(r, mu_s)
    scaled by (1 + n . z) / 2 for a tilted surface."""
    point = np.asarray(point, float)
    r = np.linalg.norm(point, axis=-1)
    up = point / r[..., None]
    mu_s = clamp_cosine(np.sum(up * sun, -1))
    s = tables.sizes
    sky = get_irradiance(atm, tables.irradiance, r, mu_s, s) * ((1.0 + np.sum(normal * up, -1)) / 2)[..., None]
    sun_e = (atm.solar_irradiance * get_transmittance_to_sun(atm, tables.transmittance, r, mu_s, s)
             * np.maximum(np.sum(normal * sun, -1), 0.0)[..., None])
    return sun_e, sky


def view_radiance(atm, tables: Tables, altitude: float, dirs, sun, sun_disc: bool = False):
    """Spectral radiance (..., n) seen from ``altitude`` (m) above the ground along unit
    directions: the sky, and for rays that hit the ground the Lambertian ground
        L = T L_ground + L_in,   L_ground = (a / pi)(E_sun + E_sky) at the hit point,
    plus the sun's disc (radiance E_sun / (pi alpha_s^2) times T to the top) if asked."""
    cam = np.array([0.0, 0.0, atm.bottom + altitude])
    dirs = np.asarray(dirs, float)
    L = sky_radiance(atm, tables, cam, dirs, sun)
    r = min(float(cam[2]), atm.top)
    mu = dirs[..., 2]
    ground = ray_intersects_ground(atm, np.full(mu.shape, r), mu) & (cam[2] <= atm.top)
    if ground.any():
        g = np.nonzero(ground)
        dg = distance_to_bottom(atm, r, mu[g])
        p = cam + dirs[g] * dg[..., None]
        n = p / np.linalg.norm(p, axis=-1, keepdims=True)
        L_in, T = aerial_perspective(atm, tables, cam, p, sun)
        e_sun, e_sky = sun_and_sky_irradiance(atm, tables, p, n, sun)
        L[g] = T * (atm.ground_albedo / math.pi) * (e_sun + e_sky) + L_in
    if sun_disc:
        a = atm.atmosphere.sun_angular_radius
        inside = (dirs @ sun > math.cos(a)) & ~ground
        if inside.any():
            rr = np.full(mu.shape, r)[inside]
            Tt = get_transmittance_to_top(atm, tables.transmittance, rr, mu[inside], tables.sizes)
            L[inside] += atm.solar_irradiance / (math.pi * a * a) * Tt
    return L
