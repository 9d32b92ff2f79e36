"""Bruneton's precomputation (his model.cc): all tables of an atmosphere built in order
(transmittance, direct irradiance, single scattering, then per order the scattering density,
indirect irradiance and multiple scattering), and their disk cache in the project's cache
folder. The functions each step evaluates are in ``bruneton.py``; who builds (numpy here,
compute shaders in gpu_shaders/sky_precomputed.py) is a ``TableBuilder`` the caller passes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..cache import cache_dir
from .atmosphere import (
    Atmosphere,
    SpectralAtmosphere,
    rayleigh_phase,
)
from .bruneton import (
    Tables,
    TableSizes,
    compute_direct_irradiance,
    compute_indirect_irradiance,
    compute_multiple_scattering,
    compute_scattering_density,
    compute_single_scattering,
    compute_transmittance_table,
    irradiance_texel_params,
    scattering_texel_params,
)

# --------------------------------------------------------------------------- precomputation


def _chunked(fn, arrays, n_out: int, chunk: int):
    """Apply fn to flat chunks of the same-shaped arrays; returns n_out arrays (..., n)."""
    shape = arrays[0].shape
    flat = [np.ravel(a) for a in arrays]
    outs = None
    for s in range(0, flat[0].size, chunk):
        res = fn(*[a[s:s + chunk] for a in flat])
        res = res if isinstance(res, tuple) else (res,)
        if outs is None:
            outs = [np.empty((flat[0].size, x.shape[-1]), np.float32) for x in res]
        for o, x in zip(outs, res):
            o[s:s + chunk] = x
    return [o.reshape(*shape, -1) for o in outs][:n_out]


def precompute(atm: SpectralAtmosphere, sizes: TableSizes, orders: int = 4, progress=None,
               log_mu_s: bool = True) -> Tables:
    """Build all tables (Bruneton's Precompute, in numpy):
    1. transmittance; 2. direct irradiance (kept apart: the irradiance table holds only
    indirect light); 3. single scattering; 4. for each order n = 2..N: the scattering
    density J_n from order n - 1 and the ground lit by order n - 2, the indirect irradiance
    of order n - 1 (added to the irradiance table), and the multiple scattering of order n
    (added to the combined table divided by the Rayleigh phase function at the texel's nu).
    ``log_mu_s`` (default, as the GPU builder's): the transport reads the density
    geometrically between mu_s columns (bruneton.get_scattering_log_mu_s): near and below
    the horizon a linear read keeps part of the brighter column and made the multiple
    scattering of twilight too bright. False gives Bruneton's linear read."""
    t0 = time.perf_counter()
    steps = 3 + 3 * max(orders - 1, 0)
    done = [0]

    def tick():
        done[0] += 1
        if progress:
            progress(done[0] / steps)

    T = compute_transmittance_table(atm, sizes)
    tick()
    r_e, mu_s_e = irradiance_texel_params(atm, sizes)
    delta_irr = compute_direct_irradiance(atm, T, r_e, mu_s_e, sizes).astype(np.float32)
    irradiance = np.zeros_like(delta_irr)
    tick()
    r, mu, mu_s, nu, ground = scattering_texel_params(atm, sizes)
    single_r, single_m = _chunked(lambda *a: compute_single_scattering(atm, T, *a, sizes),
                                  [r, mu, mu_s, nu, ground], 2, 8192)
    scattering = single_r.copy()
    tick()
    delta_multiple = None
    for order in range(2, orders + 1):
        J = _chunked(lambda *a, m=delta_multiple, e=delta_irr, o=order:
                     compute_scattering_density(atm, T, single_r, single_m, m, e, *a, o, sizes),
                     [r, mu, mu_s, nu], 1, 2048)[0]
        tick()
        delta_irr = _chunked(lambda *a, m=delta_multiple, o=order:
                             compute_indirect_irradiance(atm, single_r, single_m, m, *a, o - 1, sizes),
                             [r_e, mu_s_e], 1, 4096)[0]
        irradiance += delta_irr
        tick()
        delta_multiple = _chunked(lambda *a, j=J: compute_multiple_scattering(atm, T, j, *a, sizes, log_mu_s),
                                  [r, mu, mu_s, nu, ground], 1, 8192)[0]
        scattering += delta_multiple / rayleigh_phase(nu)[..., None]
        tick()
    return Tables(T, scattering.astype(np.float32), single_m.astype(np.float32), irradiance.astype(np.float32),
                  sizes, np.asarray(atm.wavelengths), time.perf_counter() - t0,
                  single_rayleigh=single_r.astype(np.float32))


# --------------------------------------------------------------------------- cache


def table_dir() -> Path:
    """Tables go in the project's one cache folder (core/cache.py), sky_precomputed/."""
    return cache_dir() / "sky_precomputed"


@dataclass(frozen=True)
class TableBuilder:
    """Who builds the tables: ``build(atm, sizes, orders, progress) -> Tables``, named for
    the cache key and the report. The numpy core uses NUMPY_BUILDER; the GPU family passes
    its own (the core never reaches for the GPU)."""

    name: str
    build: Callable[..., Tables]


NUMPY_BUILDER = TableBuilder("numpy", precompute)


def table_key(atmosphere: Atmosphere, wavelengths, sizes: TableSizes, orders: int, builder: str) -> str:
    import hashlib
    import json

    s = asdict(sizes)
    if s["mu_s_elevations"] is None:
        del s["mu_s_elevations"]  # the tables of Bruneton's mapping keep their key
    else:
        s["mu_s_elevations"] = [float(e) for e in s["mu_s_elevations"]]
    blob = json.dumps({"atm": asdict(atmosphere), "wl": [float(w) for w in wavelengths], "sizes": s,
                       "orders": orders, "builder": builder, "version": 4}, sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()[:20]


def cache_path(atmosphere: Atmosphere, wavelengths, sizes: TableSizes, orders: int, builder: str) -> Path:
    """Where the tables of these parameters, built by ``builder`` (its name), are cached."""
    return table_dir() / f"{table_key(atmosphere, wavelengths, sizes, orders, builder)}.npz"


def load_or_build(atmosphere: Atmosphere, wavelengths, sizes: TableSizes, orders: int,
                  builder: TableBuilder | None = None, use_cache: bool = True, progress=None) -> tuple[Tables, bool]:
    """Tables for these parameters from the disk cache, else built (and cached) by
    ``builder`` (default: numpy). Returns (tables, loaded_from_cache)."""
    builder = builder or NUMPY_BUILDER
    path = cache_path(atmosphere, wavelengths, sizes, orders, builder.name)
    if use_cache and path.is_file():
        try:
            z = np.load(path)
            return Tables(z["transmittance"], z["scattering"], z["single_mie"], z["irradiance"], sizes,
                          z["wavelengths"], float(z["seconds"]), builder.name, z["single_rayleigh"]), True
        except (OSError, KeyError, ValueError):
            pass  # a damaged cache file is rebuilt
    atm = atmosphere.validate().spectral(wavelengths)
    tables = builder.build(atm, sizes, orders, progress)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, transmittance=tables.transmittance, scattering=tables.scattering,
                            single_mie=tables.single_mie, irradiance=tables.irradiance,
                            single_rayleigh=tables.single_rayleigh,
                            wavelengths=tables.wavelengths, seconds=tables.seconds)
        tmp.replace(path)
    return tables, False
