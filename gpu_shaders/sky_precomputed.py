"""GPU family ``sky_precomputed``: Bruneton's table builds as compute shaders
(gpu_shaders/sky_precomputed.glsl), four wavelengths per pass (one per RGBA channel).

``precompute(atm, sizes, orders)`` returns the same Tables (core/sky/bruneton.py) the numpy
``precompute`` builds. Per pass the GPU runs transmittance, direct irradiance, single
scattering and, for each order n = 2..N, scattering density, indirect irradiance and
multiple scattering; the per-order deltas are read back and summed on the CPU (the
combined table adds delta / p_R(nu) with nu of each texel, as in numpy). ``render`` gives
the sky texture: tables from the GPU (or the disk cache); the per-sun grid on the GPU
(gpu_shaders/sky_sun_grid.py), the pixels assembled from it by the numpy core.
"""

from __future__ import annotations

import time

import gpu
import numpy as np

from ..core.methods import sky_precomputed as core
from ..core.sky.atmosphere import rayleigh_phase
from ..core.sky.bruneton import HORIZON_BAND, Tables, scattering_texel_params
from ..core.sky.bruneton_tables import TableBuilder
from . import runtime
from .family import GPUImplementation
from .sky_atmosphere_block import TYPES, read_texture, tex2d, tex3d, uniform_block
from .sky_sun_grid import sky_grid

_KERNELS = {
    # name: (samplers [(slot, type, name)], images [(slot, type, name)], local size, uses order)
    "TRANSMITTANCE": ([], [(0, "FLOAT_2D", "out_image")], (8, 8, 1), False),
    "DIRECT_IRRADIANCE": ([(0, "FLOAT_2D", "transmittance_tex")], [(0, "FLOAT_2D", "out_image")], (8, 8, 1), False),
    "SINGLE": ([(0, "FLOAT_2D", "transmittance_tex")],
               [(0, "FLOAT_3D", "out_image"), (1, "FLOAT_3D", "out_image2")], (4, 4, 4), False),
    "DENSITY": ([(0, "FLOAT_2D", "transmittance_tex"), (1, "FLOAT_3D", "single_rayleigh_tex"),
                 (2, "FLOAT_3D", "single_mie_tex"), (3, "FLOAT_3D", "multiple_tex"), (4, "FLOAT_2D", "irradiance_tex")],
                [(0, "FLOAT_3D", "out_image")], (4, 4, 4), True),
    "INDIRECT_IRRADIANCE": ([(1, "FLOAT_3D", "single_rayleigh_tex"), (2, "FLOAT_3D", "single_mie_tex"),
                             (3, "FLOAT_3D", "multiple_tex")], [(0, "FLOAT_2D", "out_image")], (8, 8, 1), True),
    "MULTIPLE": ([(0, "FLOAT_2D", "transmittance_tex"), (5, "FLOAT_3D", "density_tex")],
                 [(0, "FLOAT_3D", "out_image")], (4, 4, 4), False),
}


def _create_info(kernel: str, log_mu_s: bool = False):
    samplers, images, local, uses_order = _KERNELS[kernel]
    info = gpu.types.GPUShaderCreateInfo()
    info.typedef_source(TYPES)
    info.uniform_buf(0, "AtmosphereData", "atm")
    for slot, kind, name in samplers:
        info.sampler(slot, kind, name)
    for slot, kind, name in images:
        info.image(slot, "RGBA32F", kind, name, qualifiers={"WRITE"})
    if uses_order:
        info.push_constant("INT", "order")
    info.define(f"KERNEL_{kernel}")
    if any(n == "transmittance_tex" for _, _, n in samplers):
        info.define("USE_TRANSMITTANCE")
    if log_mu_s:
        info.define("LOG_MU_S")
    info.define("HORIZON_BAND", f"{float(HORIZON_BAND)!r}")  # the sphere integral's band (bruneton.py)
    info.local_group_size(*local)
    info.compute_source(runtime.glsl("sky_precomputed.glsl"))
    return info


def _shader(kernel: str, log_mu_s: bool = False):
    suffix = "_LOG_MU_S" if log_mu_s else ""
    return runtime.cached_shader(f"sky_precomputed_{kernel}{suffix}", lambda: _create_info(kernel, log_mu_s))


def _run(kernel, ubo, size, samplers=None, images=None, order=None, log_mu_s=False):
    sh = _shader(kernel, log_mu_s)
    sh.bind()
    sh.uniform_block("atm", ubo)
    for name, tex in (samplers or {}).items():
        sh.uniform_sampler(name, tex)
    for name, tex in (images or {}).items():
        sh.image(name, tex)
    if order is not None:
        sh.uniform_int("order", order)
    local = _KERNELS[kernel][2]
    groups = [max((n + l - 1) // l, 1) for n, l in zip(size, local)]
    gpu.compute.dispatch(sh, *groups)


def precompute(atm, sizes, orders: int = 4, progress=None, log_mu_s: bool = True) -> Tables:
    """Build the tables on the GPU; same layout and meaning as the numpy precompute (core/sky/bruneton_tables.py),
    ``log_mu_s`` included (the MULTIPLE kernel's density read, geometric between mu_s columns)."""
    runtime.ensure_context()
    t0 = time.perf_counter()
    nl = len(atm.wavelengths)
    R, MU, X = sizes.scattering_shape
    tw, th, ew, eh = sizes.transmittance_w, sizes.transmittance_h, sizes.irradiance_w, sizes.irradiance_h
    T_all = np.zeros((th, tw, nl), np.float32)
    S_all = np.zeros((R, MU, X, nl), np.float32)
    M_all = np.zeros((R, MU, X, nl), np.float32)
    SR_all = np.zeros((R, MU, X, nl), np.float32)
    E_all = np.zeros((eh, ew, nl), np.float32)
    nu = scattering_texel_params(atm, sizes)[3]
    inv_phase = (1.0 / rayleigh_phase(nu)).astype(np.float32)[..., None]
    for start in range(0, nl, 4):
        sl = slice(start, min(start + 4, nl))
        k = sl.stop - sl.start
        ubo = runtime.uniform_buffer(uniform_block(atm, sizes, sl))
        T = tex2d(tw, th)
        _run("TRANSMITTANCE", ubo, (tw, th, 1), images={"out_image": T})
        irr = [tex2d(ew, eh), tex2d(ew, eh)]
        _run("DIRECT_IRRADIANCE", ubo, (ew, eh, 1), {"transmittance_tex": T}, {"out_image": irr[0]})
        sr, sm = tex3d(X, MU, R), tex3d(X, MU, R)
        _run("SINGLE", ubo, (X, MU, R), {"transmittance_tex": T}, {"out_image": sr, "out_image2": sm})
        scattering = read_texture(sr, (R, MU, X)).astype(np.float64)
        SR_all[..., sl] = scattering[..., :k]
        irradiance = np.zeros((eh, ew, 4))
        density, multiple = tex3d(X, MU, R), tex3d(X, MU, R)
        cur = 0
        for order in range(2, orders + 1):
            _run("DENSITY", ubo, (X, MU, R),
                 {"transmittance_tex": T, "single_rayleigh_tex": sr, "single_mie_tex": sm,
                  "multiple_tex": multiple, "irradiance_tex": irr[cur]}, {"out_image": density}, order)
            _run("INDIRECT_IRRADIANCE", ubo, (ew, eh, 1),
                 {"single_rayleigh_tex": sr, "single_mie_tex": sm, "multiple_tex": multiple},
                 {"out_image": irr[1 - cur]}, order - 1)
            cur = 1 - cur
            irradiance += read_texture(irr[cur], (eh, ew))
            _run("MULTIPLE", ubo, (X, MU, R), {"transmittance_tex": T, "density_tex": density},
                 {"out_image": multiple}, log_mu_s=log_mu_s)
            scattering += read_texture(multiple, (R, MU, X)) * inv_phase
        T_all[..., sl] = read_texture(T, (th, tw))[..., :k]
        S_all[..., sl] = scattering[..., :k]
        M_all[..., sl] = read_texture(sm, (R, MU, X))[..., :k]
        E_all[..., sl] = irradiance[..., :k]
    return Tables(T_all, S_all, M_all, E_all, sizes, np.asarray(atm.wavelengths),
                  time.perf_counter() - t0, "gpu", SR_all)


#: the core's table cache and lookups, with the tables built here
GPU_BUILDER = TableBuilder("gpu", precompute)


def prepare(scene, params, progress=None):
    """(tables, info): the tables from the disk cache, or built on the GPU."""
    return core.prepare(scene, params, progress, builder=GPU_BUILDER)


def render(scene, params, progress=None, state=None):
    """The sky texture from GPU-built tables; with ``evaluation=per_sun`` its grid (single
    scattering for this sun, orders 2..N from the tables) is computed on the GPU too
    (gpu_shaders/sky_sun_grid.py), the pixels assembled from it by the numpy core."""
    return core.render(scene, params, progress, state if state is not None else prepare(scene, params)[0],
                       grid=sky_grid)


GPU = GPUImplementation("precomputed", render=render, prepare=prepare)
