"""The per-sun sky's grid on the GPU (issue 20): core/sky/sun_sky.py sky_grid as one compute
kernel (KERNEL_SUN_GRID in gpu_shaders/sky_precomputed.glsl), four wavelengths per pass.

For each grid point (row i of view zenith cosines, azimuth phi_j = pi j / (n_phi - 1) from
the sun) the kernel integrates single scattering without the phase functions,
    S_k = E_sun beta_k int_0^d rho_k(t) exp(-tau(0, t)) T_sun(r_t, mu_s,t) dt   (k = R, M),
on the same clustered nodes and exponential segments as the numpy core, and reads orders
2..N for rays to the sky from the multiple-only table (two mu_s columns at the same
azimuth, blended geometrically). Rays to the ground take their multiple-scattering and
ground light from the numpy core (sun_sky.ground_multiple: a few rows, table lookups);
the pixels are assembled from the grid by the core (sun_sky.assemble). ``grid`` has
sun_sky.sky_grid's signature, so core/methods/sky_precomputed.py render takes it as is.
"""

from __future__ import annotations

import gpu
import numpy as np

from ..core.sky.bruneton import ray_intersects_ground
from ..core.sky.sun_sky import DEFAULT_N_PHI, DEFAULT_STEPS, ground_multiple, multiple_only
from . import runtime
from .sky_atmosphere_block import TYPES, read_texture, tex2d, uniform_block

_LOCAL = (8, 8, 1)


def _create_info():
    info = gpu.types.GPUShaderCreateInfo()
    info.typedef_source(TYPES)
    info.uniform_buf(0, "AtmosphereData", "atm")
    info.sampler(0, "FLOAT_2D", "transmittance_tex")
    info.sampler(1, "FLOAT_3D", "multiple_tex")
    info.sampler(2, "FLOAT_2D", "rows_tex")
    for slot, name in enumerate(("out_image", "out_image2", "out_image3")):
        info.image(slot, "RGBA32F", "FLOAT_2D", name, qualifiers={"WRITE"})
    info.push_constant("FLOAT", "viewer_r")
    info.push_constant("FLOAT", "sun_mu_s")
    info.push_constant("INT", "steps")
    info.push_constant("INT", "n_phi")
    info.push_constant("INT", "n_rows")
    info.define("KERNEL_SUN_GRID")
    info.define("USE_TRANSMITTANCE")
    info.local_group_size(*_LOCAL)
    info.compute_source(runtime.glsl("sky_precomputed.glsl"))
    return info


def _shader():
    return runtime.cached_shader("sky_precomputed_SUN_GRID", _create_info)


def _pad4(a: np.ndarray, sl: slice) -> np.ndarray:
    """Channels sl of a (..., n) array padded to 4 (a pass's RGBA)."""
    part = a[..., sl]
    out = np.zeros((*a.shape[:-1], 4), np.float32)
    out[..., : part.shape[-1]] = part
    return out


def sky_grid(atm, tables, altitude: float, mu_rows, sun, steps: int = DEFAULT_STEPS, n_phi: int = DEFAULT_N_PHI,
             mult_tables=None):
    """(S_R, S_M, L_mult), each (rows, n_phi, n) float64: sun_sky.sky_grid computed on the
    GPU (float32 arithmetic), the ground rays' L_mult by the numpy core."""
    runtime.ensure_context()
    mu_rows = np.asarray(mu_rows, float)
    sun = np.asarray(sun, float)
    mult = mult_tables if mult_tables is not None else multiple_only(tables)
    # the uniform block's table sizes and mu_s mapping are the multiple-only table's: the
    # twilight tables (core/methods/sky_precomputed.py) differ from the day tables in their
    # mu_s mapping only, so the transmittance sizes are the same
    sizes = mult.sizes
    if (sizes.transmittance_w, sizes.transmittance_h) != (tables.sizes.transmittance_w, tables.sizes.transmittance_h):
        raise ValueError("the multiple-only tables' transmittance sizes differ from the tables'")
    nl = len(atm.wavelengths)
    rows = len(mu_rows)
    R, MU, X = sizes.scattering_shape
    out = [np.zeros((rows, n_phi, nl)) for _ in range(3)]
    rows_tex = runtime.texture_1d_rows(np.stack([mu_rows, 0 * mu_rows, 0 * mu_rows, 0 * mu_rows], -1))
    sh = _shader()
    groups = [(n_phi + _LOCAL[0] - 1) // _LOCAL[0], (rows + _LOCAL[1] - 1) // _LOCAL[1], 1]
    for start in range(0, nl, 4):
        sl = slice(start, min(start + 4, nl))
        k = sl.stop - sl.start
        ubo = runtime.uniform_buffer(uniform_block(atm, sizes, sl))
        T = runtime.texture_2d(_pad4(tables.transmittance, sl))
        M = gpu.types.GPUTexture((X, MU, R), format="RGBA32F",
                                 data=gpu.types.Buffer("FLOAT", R * MU * X * 4, _pad4(mult.scattering, sl).ravel()))
        imgs = [tex2d(n_phi, rows) for _ in range(3)]
        sh.bind()
        sh.uniform_block("atm", ubo)
        sh.uniform_sampler("transmittance_tex", T)
        sh.uniform_sampler("multiple_tex", M)
        sh.uniform_sampler("rows_tex", rows_tex)
        for name, tex in zip(("out_image", "out_image2", "out_image3"), imgs):
            sh.image(name, tex)
        sh.uniform_float("viewer_r", float(atm.bottom + altitude))
        sh.uniform_float("sun_mu_s", float(sun[2]))
        sh.uniform_int("steps", int(steps))
        sh.uniform_int("n_phi", int(n_phi))
        sh.uniform_int("n_rows", rows)
        gpu.compute.dispatch(sh, *groups)
        for o, tex in zip(out, imgs):
            o[..., sl] = read_texture(tex, (rows, n_phi))[..., :k]
    # rays to the ground: the ground's light and the aerial perspective (numpy, few rows)
    ground_rows = ray_intersects_ground(atm, np.full(rows, atm.bottom + altitude), mu_rows)
    if ground_rows.any():
        from ..core.sky.sun_sky import grid_directions

        phis = np.linspace(0.0, np.pi, n_phi)
        dirs = grid_directions(mu_rows[ground_rows], phis, sun)
        out[2][ground_rows] = ground_multiple(atm, mult, altitude, dirs, sun)
    return tuple(out)
