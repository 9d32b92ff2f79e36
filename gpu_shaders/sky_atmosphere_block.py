"""The atmosphere's uniform block and the RGBA32F textures shared by the sky's compute
kernels: the table builds (gpu_shaders/sky_precomputed.py) and the per-sun grid
(gpu_shaders/sky_sun_grid.py). Four wavelengths per pass, one per RGBA channel; ``sl`` picks
them. The layout is AtmosphereData in TYPES, std140."""

from __future__ import annotations

import math

import gpu
import numpy as np

from ..core.errors import InputError
from . import runtime

TYPES = """
struct AtmosphereData {
  vec4 radii;      /* bottom, top, H = sqrt(top^2 - bottom^2), mu_s_min (m) */
  vec4 phase;      /* mie g, sun angular radius; twilight mu_s mapping e0, e1 (rad; 0, 0: Bruneton's) */
  vec4 profiles[9];/* Rayleigh, Mie, ozone: 3 vec4 each (see the GLSL) */
  vec4 rayleigh;   /* beta_R at the pass's 4 wavelengths (1/m) */
  vec4 mie_scattering;
  vec4 mie_extinction;
  vec4 ozone;
  vec4 solar;      /* W/(m^2 nm) */
  vec4 albedo;
  vec4 sizes0;     /* transmittance w, h; irradiance w, h */
  vec4 sizes1;     /* R, MU, MU_S, NU */
  vec4 samples;    /* transmittance, scattering, sphere, irradiance */
  vec4 quad[16];   /* Gauss-Legendre nodes (x) and weights (y) on [-1, 1], sphere / 2 of them */
};
"""


def _profile_vec4s(p) -> list:
    lo, up = p.lower, p.upper
    return [(lo.width, lo.exp_term, lo.exp_scale, lo.linear_term),
            (lo.constant_term, up.exp_term, up.exp_scale, up.linear_term),
            (up.constant_term, 0.0, 0.0, 0.0)]


def uniform_block(atm, sizes, sl: slice) -> np.ndarray:
    a = atm.atmosphere

    def pad(v):
        out = np.zeros(4)
        vals = np.asarray(v, float)[sl]
        out[: len(vals)] = vals
        return out

    b = runtime.Std140()
    b.vec4(a.bottom_radius, a.top_radius, math.sqrt(a.top_radius**2 - a.bottom_radius**2),
           math.cos(a.max_sun_zenith_angle))
    e = sizes.mu_s_elevations
    b.vec4(a.mie_g, a.sun_angular_radius, *((math.radians(e[0]), math.radians(e[1])) if e else (0.0, 0.0)))
    for prof in (a.rayleigh_density, a.mie_density, a.ozone_density):
        for v in _profile_vec4s(prof):
            b.vec4(v)
    for v in (atm.rayleigh_scattering, atm.mie_scattering, atm.mie_extinction, atm.ozone_absorption,
              atm.solar_irradiance, atm.ground_albedo):
        b.vec4(pad(v))
    b.vec4(sizes.transmittance_w, sizes.transmittance_h, sizes.irradiance_w, sizes.irradiance_h)
    b.vec4(sizes.r, sizes.mu, sizes.mu_s, sizes.nu)
    b.vec4(sizes.transmittance_samples, sizes.scattering_samples, sizes.sphere_samples, sizes.irradiance_samples)
    h = max(sizes.sphere_samples // 2, 1)
    if h > 16:
        raise InputError("the GPU build takes at most 32 sphere samples")
    x, w = np.polynomial.legendre.leggauss(h)
    for i in range(16):
        b.vec4((x[i], w[i]) if i < h else (0.0, 0.0))
    return b.array()


def tex2d(w, h):
    return gpu.types.GPUTexture((w, h), format="RGBA32F")


def tex3d(nx, ny, nz):
    return gpu.types.GPUTexture((nx, ny, nz), format="RGBA32F")


def read_texture(tex, shape) -> np.ndarray:
    return np.asarray(tex.read(), dtype=np.float32).reshape(*shape, 4).copy()
