"""The per-sun sky on the GPU (issue 20): gpu_shaders/sky_sun_grid.py against the numpy grid
(core/sky/sun_sky.py sky_grid) on the same tables, and the GPU texture against the numpy
texture with the device asserted."""

import math
from dataclasses import replace

import numpy as np
import pytest
from participating_media.core.methods import sky_precomputed as SP
from participating_media.core.sky import common
from participating_media.core.sky import sun_sky as SS
from participating_media.core.sky.bruneton_tables import NUMPY_BUILDER, load_or_build
from participating_media.operators import pipeline


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PM_CACHE", str(tmp_path))
    pipeline.STATES.clear()
    yield tmp_path
    pipeline.STATES.clear()


def _tables(params):
    tables, _ = SP.tables_for(params, NUMPY_BUILDER)
    return tables, SP.atmosphere_from_params(params).spectral(tables.wavelengths)


@pytest.mark.parametrize("elevation,twilight_tables", [(2.0, False), (-8.0, False), (-10.0, False), (-12.0, True)])
def test_gpu_grid_matches_numpy(gpu, cache, elevation, twilight_tables):
    """Every grid value (single Rayleigh and Mie, orders 2..N, ground rows included) within
    0.5% mean and 1% max of numpy's (float32 against float64); 15 wavelengths: four passes.
    -8 and -10 deg on the day tables (the deep-twilight extrapolation), -12 as the method
    reads it: single scattering with the day tables, orders 2..N from tables with the
    twilight mu_s mapping (TableSizes.mu_s_elevations; the kernel's mapping is the
    multiple-only tables')."""
    from participating_media.gpu_shaders import sky_sun_grid as G

    params = SP.METHOD.params({"tables": "reduced", "wavelengths": 15, "orders": 3})
    tables, atm = _tables(params)
    mult = SS.multiple_only(tables)
    if twilight_tables:
        sizes = replace(SP.sizes_for(params), mu_s_elevations=(-35.0, 10.0))
        mult = SS.multiple_only(load_or_build(SP.atmosphere_from_params(params), SP.wavelengths_for(params), sizes,
                                              3)[0])
    sun = common.sun_direction(math.radians(elevation), 0.7)
    mu_rows = common.equirect_directions(64, 32)[:, 0, 2]
    ours = G.sky_grid(atm, tables, 0.0, mu_rows, sun, mult_tables=mult)
    want = SS.sky_grid(atm, tables, 0.0, mu_rows, sun, mult_tables=mult)
    for name, a, b in zip(("S_R", "S_M", "L_mult"), ours, want):
        assert a.shape == b.shape and np.all(np.isfinite(a)) and np.all(a >= 0), name
        # relative to a floor of 1e-3 of the wavelength's brightest value: in the Earth's
        # shadow single scattering falls to ~1e-6 of it, where float32 decides the last
        # digits of the sun's visibility (measured: 4e-6 of the brightest, absolute)
        floor = 1e-3 * b.max(axis=(0, 1), keepdims=True)
        rel = np.abs(a - b) / np.maximum(b, floor)
        print(f"sun elevation {elevation:g} deg, {name}: GPU vs numpy {rel.mean():.2e} mean, {rel.max():.2e} max")
        assert rel.mean() < 0.005 and rel.max() < 0.01, name
    assert ours[0][-1].max() == 0.0  # a viewer on the ground: no single scattering below it


def test_gpu_texture_matches_numpy(gpu, cache):
    """The texture through the pipeline on the GPU (device asserted) against numpy's from
    the same tables, a viewer at 2 km (so rays below the horizon scatter too)."""
    from participating_media.gpu_shaders import sky_precomputed as G

    p = {"tables": "reduced", "wavelengths": 3, "orders": 2, "width": 64, "sun_elevation": math.radians(3.0),
         "altitude": 2000.0}
    res = pipeline.render(None, "precomputed", "gpu", p)
    assert res.device == "gpu"
    params = SP.METHOD.params(p)
    tables = G.prepare(None, params)[0]  # the GPU-built tables the pipeline used (from the cache)
    want = SP.render(None, params, state=tables)[0][..., :3]
    got = res.image[..., :3]
    rel = np.abs(got - want) / np.maximum(want, 1e-6 * want.max())
    print(f"GPU texture vs numpy: {rel.mean():.2e} mean, {rel.max():.2e} max")
    assert rel.mean() < 0.005 and rel.max() < 0.01
