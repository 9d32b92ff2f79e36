"""Precomputed scattering: the analytic case, the brute-force reference, GPU vs numpy
tables, the disk cache, aerial perspective, guard rails."""

import math

import numpy as np
import pytest
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.methods import sky_precomputed as SP
from participating_media.core.references import sky_reference as R
from participating_media.core.sky import atmosphere as A
from participating_media.core.sky import bruneton as SPB
from participating_media.core.sky import bruneton_tables as SPT
from participating_media.core.sky import common as sky_common
from participating_media.operators import pipeline

NO_OZONE = A.Atmosphere(ozone_dobson=0.0)


def analytic_zenith(atm):
    """sky.md: vertical ray from the ground, sun at the zenith, no ozone:
    L = E_sun exp(-tau_R - tau_M) (tau_R p_R(1) + tau_M,s p_M(1)), tau = beta H (1 - exp(-h_top / H))."""
    a = atm.atmosphere
    top = a.top_radius - a.bottom_radius
    fR = a.rayleigh_scale_height * (1 - math.exp(-top / a.rayleigh_scale_height))
    fM = a.mie_scale_height * (1 - math.exp(-top / a.mie_scale_height))
    tR, tMe, tMs = atm.rayleigh_scattering * fR, atm.mie_extinction * fM, atm.mie_scattering * fM
    return atm.solar_irradiance * np.exp(-tR - tMe) * (tR * A.rayleigh_phase(1.0) + tMs * A.mie_phase(a.mie_g, 1.0))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    import os

    old = os.environ.get("PM_CACHE")
    path = tmp_path_factory.mktemp("pm_cache")
    os.environ["PM_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("PM_CACHE", None)
    else:
        os.environ["PM_CACHE"] = old


def test_registered():
    spec = methods.get("precomputed")
    assert spec.kind == "sky" and spec.role == "sky" and spec.sweep
    from participating_media import gpu_shaders

    assert gpu_shaders.implementation("precomputed").method == "precomputed"


def test_tables_single_scattering_matches_the_analytic_case():
    atm = NO_OZONE.spectral(A.WAVELENGTHS_3)
    tables = SPT.precompute(atm, SPB.TableSizes.reduced(), orders=1)
    L = SPB.sky_radiance(atm, tables, np.array([0, 0, atm.bottom]), np.array([[0, 0, 1.0]]), np.array([0, 0, 1.0]))
    assert np.allclose(L[0], analytic_zenith(atm), rtol=1e-4)


def test_reference_single_scattering_matches_the_analytic_case():
    atm = NO_OZONE.spectral(A.WAVELENGTHS_3)
    sun_T = R.SunTransmittance(atm, n_r=32, n_mu=65, nodes=128)  # the zenith is a grid column
    ref = R.reference_radiance(atm, 0.0, np.array([[0, 0, 1.0]]), np.array([0, 0, 1.0]), orders=1, sun_T=sun_T)
    assert np.allclose(ref[0], analytic_zenith(atm), rtol=5e-3)


def test_reference_multiple_scattering_adds_light_and_converges_in_orders():
    atm = NO_OZONE.spectral((440.0,))
    sun_T = R.SunTransmittance(atm, n_r=32, n_mu=128, nodes=96)
    dirs = R.reference_directions((10.0, 45.0), 4)
    sun = sky_common.sun_direction(math.radians(30), 0.0)
    L1 = R.reference_radiance(atm, 0.0, dirs, sun, orders=1, sun_T=sun_T, nodes=48)
    L4 = R.reference_radiance(atm, 0.0, dirs, sun, orders=4, paths=64, sun_T=sun_T, nodes=48)
    ratio = L4 / L1
    # blue sky: higher orders add roughly 10..60% at 440 nm
    assert np.all(ratio > 1.05) and np.all(ratio < 2.0), ratio.ravel()


def test_tables_multiple_orders_add_light():
    atm = A.Atmosphere().spectral(A.WAVELENGTHS_3)
    sz = SPB.TableSizes.reduced()
    t1 = SPT.precompute(atm, sz, orders=1)
    t3 = SPT.precompute(atm, sz, orders=3)
    d = R.reference_directions((10.0, 45.0), 4)
    sun = sky_common.sun_direction(math.radians(30), 0.0)
    L1 = SPB.view_radiance(atm, t1, 0.0, d, sun)
    L3 = SPB.view_radiance(atm, t3, 0.0, d, sun)
    assert np.all(L3 > L1) and np.all(t3.irradiance.max() > 0) and t1.irradiance.max() == 0


def _builders_agree(g, c, atm, sz, names, label, below=((-0.02, -1, 0.005),)):
    """GPU tables g against numpy tables c: each named table within 0.5% relative RMSE, and
    the multiple scattering of the columns whose sun is below each (mu_s cut, its elevation
    in deg, tolerance) on its own: the twilight columns are 1e-3..1e-1 of the day's values
    (deep twilight far less), invisible in the whole table's RMSE."""
    for name in names:
        a, b = getattr(g, name), getattr(c, name)
        rel = float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))
        print(f"GPU vs numpy {name} {label}: relative RMSE {rel:.2e}")
        assert rel < 0.005, (name, rel)
    mu_s = SPB.scattering_texel_params(atm, sz)[2]
    for cut, deg, tol in below:
        a, b = (t.scattering[mu_s < cut] - t.single_rayleigh[mu_s < cut] for t in (g, c))
        rel = float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))
        print(f"GPU vs numpy multiple scattering {label}, sun below {deg} deg: relative RMSE {rel:.2e}")
        assert rel < tol, (deg, rel)


@pytest.mark.parametrize("log_mu_s", [True, False])
def test_gpu_tables_match_numpy(gpu, log_mu_s):
    """Both builders, with the transport's density read geometric in mu_s (the default)
    and linear (Bruneton's); the two reads must also differ, or the option did nothing."""
    from participating_media.gpu_shaders import sky_precomputed as G

    # two passes of 4 channels; the sun angles the method's tables cover (to 114 deg)
    atm = A.Atmosphere().with_(max_sun_zenith_angle=SP.TABLE_MAX_SUN_ZENITH).spectral(
        A.WAVELENGTHS_3 + (500.0, 600.0))
    sz = SPB.TableSizes.reduced()
    g = G.precompute(atm, sz, orders=3, log_mu_s=log_mu_s)
    c = SPT.precompute(atm, sz, orders=3, log_mu_s=log_mu_s)
    _builders_agree(g, c, atm, sz, ("transmittance", "scattering", "single_mie", "irradiance"),
                    f"(log_mu_s={log_mu_s})")
    other = G.precompute(atm, sz, orders=3, log_mu_s=not log_mu_s)
    diff = float(np.abs(other.scattering - g.scattering).max() / np.abs(g.scattering).max())
    print(f"log vs linear read: max difference {diff:.2e} of the table's maximum")
    assert diff > 1e-4


#: the twilight tables' mapping as measured in session 5 (README "Skies": not used by the
#: method, as it did not help at -12 deg)
TWILIGHT_MU_S_ELEVATIONS = (-35.0, 10.0)


def test_twilight_tables_gpu_match_numpy(gpu):
    """Tables with the twilight mu_s mapping (uniform in sun elevation, issue 20): both
    builders agree on a reduced table, the multiple scattering of the twilight columns
    included, and the mapping is what the tables are read with."""
    from dataclasses import replace

    from participating_media.core.sky import sun_sky as SS
    from participating_media.gpu_shaders import sky_precomputed as G

    atm = A.Atmosphere().with_(max_sun_zenith_angle=SP.TABLE_MAX_SUN_ZENITH).spectral(
        A.WAVELENGTHS_3 + (500.0, 600.0))
    e0, e1 = TWILIGHT_MU_S_ELEVATIONS
    sz = replace(SPB.TableSizes.reduced(), mu_s_elevations=(e0, e1))
    cols = SS.texel_mu_s(atm, sz)
    assert np.allclose(np.degrees(np.arcsin(cols)), np.linspace(e0, e1, sz.mu_s))
    mu_s = np.sin(np.radians([e0 - 5.0, e0, -12.0, e1, e1 + 5.0]))
    assert np.allclose(SPB.mu_s_unit(atm, mu_s, sz), [0.0, 0.0, (-12.0 - e0) / (e1 - e0), 1.0, 1.0])  # clamped
    x = np.linspace(0.0, 1.0, 7)
    assert np.allclose(SPB.mu_s_unit(atm, SPB.mu_s_from_unit(atm, x, sz), sz), x)
    g = G.precompute(atm, sz, orders=3)
    c = SPT.precompute(atm, sz, orders=3)
    # and deep twilight on its own (sun -35..-10 deg, 1e-6.. of the day's values): llvmpipe's
    # asin is refined in the GLSL mapping; unrefined it moved the grid's blend between
    # columns by a few per cent (tests/test_sky_gpu_sun.py at -12 deg: 2.6% mean, 14% max)
    _builders_agree(g, c, atm, sz, ("transmittance", "scattering", "single_mie", "irradiance", "single_rayleigh"),
                    "(twilight mapping)", ((-0.02, -1, 0.005), (-0.17, -10, 0.01)))
    # the same atmosphere's day tables hold other suns in their columns
    day = SPT.precompute(atm, SPB.TableSizes.reduced(), orders=1)
    assert not np.allclose(day.single_rayleigh, c.single_rayleigh, rtol=0.05)


def test_twilight_mapping_leaves_the_day_tables_key():
    """The mu_s mapping option (TableSizes.mu_s_elevations) is left out of the cache key when
    unset: the medium GPU tables every slow sky test uses keep their name (the name of table
    version 4, issue 20's sphere-integral band; version 3's was 9ad9c36a88c38e8a9820)."""
    from dataclasses import replace

    p = SP.METHOD.params({"orders": 8})
    a, w, sz = SP.atmosphere_from_params(p), SP.wavelengths_for(p), SP.sizes_for(p)
    assert sz.mu_s_elevations is None
    assert SPT.table_key(a, w, sz, 8, "gpu") == "eb00b116db20db28e1d6"
    assert SPT.table_key(a, w, replace(sz, mu_s_elevations=(-35.0, 10.0)), 8, "gpu") != "eb00b116db20db28e1d6"


def test_cache_round_trip(cache):
    p = {"tables": "reduced", "wavelengths": 3, "orders": 2, "width": 16}
    pipeline.STATES.clear()  # tables an earlier test prepared in this process
    a = pipeline.render(None, "precomputed", "cpu", p)
    b = pipeline.render(None, "precomputed", "cpu", dict(p, sun_elevation=0.3))  # another sun, same tables
    assert a.one_time["tables_cached"] is False and a.one_time["state_reused"] is False
    assert b.one_time == {"state_reused": True}  # the tables of a live in memory
    pipeline.STATES.clear()
    c = pipeline.render(None, "precomputed", "cpu", p)
    assert c.one_time["tables_cached"] is True  # from the disk cache
    assert np.array_equal(a.image, c.image)
    assert list((cache / "sky_precomputed").glob("*.npz"))


def test_sky_texture_units_and_layout(cache):
    p = {"tables": "reduced", "wavelengths": 3, "orders": 2, "width": 64, "sun_elevation": math.radians(30),
         "sun_rotation": math.radians(70), "sun_disc": True}
    res = pipeline.render(None, "precomputed", "cpu", p)
    img = res.image
    assert img.shape == (32, 64, 4) and np.all(np.isfinite(img)) and np.all(img >= 0)
    # the sun's disc (radiance ~ 1e7 W/(m^2 sr) per channel) lands on its pixel only if
    # a pixel centre is inside it; the sky near the zenith is of order 1..10 W/(m^2 sr)
    zen = img[0, :, :3].mean()
    assert 0.3 < zen < 30


def test_aerial_perspective_for_a_distant_object():
    atm = A.Atmosphere().spectral(A.WAVELENGTHS_3)
    tables = SPT.precompute(atm, SPB.TableSizes.reduced(), orders=2)
    cam = np.array([0.0, 0.0, atm.bottom + 100.0])
    sun = sky_common.sun_direction(math.radians(40), 0.0)
    pts = cam + np.array([[d, 0.0, 0.0] for d in (100.0, 2e3, 10e3, 40e3)])
    L, T = SPB.aerial_perspective(atm, tables, cam, pts, sun)
    assert np.all(np.diff(T[:, 1]) < 0) and np.all(np.diff(L[:, 1]) > 0)  # more haze further away
    assert T[0, 1] > 0.99 and L[0, 1] < 0.05 * L[-1, 1]
    # transmittance over a 40 km horizontal path near the ground, ~ exp(-sigma_t(h=100 m) d)
    sig = atm.extinction_from_densities(atm.densities(np.array([100.0])))[0]
    assert T[-1, 1] == pytest.approx(math.exp(-sig[1] * 40e3), rel=0.1)


def test_bad_inputs_raise():
    for kw in ({"wavelengths": 7}, {"orders": 0}, {"altitude": -5.0}, {"tables": "huge"},
               {"ground_albedo": 2.0}, {"sun_elevation": 3.0}):
        with pytest.raises(InputError):
            SP.check(None, SP.METHOD.params(kw))


def test_guard_warnings(tmp_path, monkeypatch):
    from participating_media.core.sky import bruneton_tables as SPT

    monkeypatch.setattr(SPT, "table_dir", lambda: tmp_path)  # an empty cache: the twilight tables are not built
    p = SP.METHOD.params({"sun_elevation": math.radians(-8)})
    w = SP.check(None, p)  # twilight: claimed; the one-time build of its tables said before it is taken
    assert len(w) == 1 and "twilight tables, not built yet" in w[0] and "29 min" in w[0], w
    SPT.cache_path(SP.atmosphere_from_params(p), SP.wavelengths_for(p), SP.twilight_sizes(p), int(p["orders"]),
                   "gpu").write_bytes(b"")
    assert SP.check(None, p) == []  # cached: nothing to say
    assert SP.check(None, SP.METHOD.params({"sun_elevation": math.radians(-3)})) == []  # the day tables
    w = SP.check(None, SP.METHOD.params({"sun_elevation": math.radians(-15)}))  # deep twilight: measured
    assert len(w) == 1 and "deep twilight" in w[0] and "6.3%" in w[0], w
    w = SP.check(None, SP.METHOD.params({"sun_elevation": math.radians(-25)}))
    assert any("below astronomical twilight" in x for x in w)
    # a viewer above the atmosphere is handled exactly (rays start at its top): a note, no warning
    p = SP.METHOD.params({"altitude": 100e3, "tables": "reduced", "wavelengths": 3, "orders": 1, "width": 8})
    assert SP.check(None, p) == []
    assert "above the atmosphere" in SP.render(None, p)[1]["note"]
    w = SP.check(None, SP.METHOD.params({"aerosol_density": 500.0}))
    assert any("orders" in x for x in w)


def test_stability_marks_agree_with_check():
    for c in SP.METHOD.stability():
        warned = bool(SP.check(None, SP.METHOD.params(c.params)))
        if not c.inside_range:
            assert warned, c.label


def test_stability_points_are_finite(cache):
    cases = [c for c in SP.METHOD.stability() if "elevation" in c.label or "altitude" in c.label]
    assert any(not c.inside_range for c in SP.METHOD.stability())
    for c in cases:
        p = dict(c.params, wavelengths=3, orders=2)
        res = pipeline.render(None, "precomputed", "cpu", p)
        assert np.all(np.isfinite(res.image)) and np.all(res.image >= 0), c.label
        if not c.inside_range:
            assert res.warnings, c.label


@pytest.mark.slow
def test_stability_sweep_all_points(cache):
    for c in SP.METHOD.stability():
        res = pipeline.render(None, "precomputed", "cpu", dict(c.params, wavelengths=3))
        assert np.all(np.isfinite(res.image)) and np.all(res.image >= 0), c.label


# ----------------------------------------------------------------------------- vs reference

CASES = [(65.0, 0.0, 0.02), (65.0, 10e3, 0.02), (88.0, 0.0, 0.05), (88.0, 10e3, 0.05)]


@pytest.fixture(scope="module")
def reference_setup():
    atm = A.Atmosphere().spectral(A.WAVELENGTHS_15)
    return atm, R.SunTransmittance(atm)


@pytest.mark.slow
@pytest.mark.parametrize("zenith, altitude, tol", CASES)
def test_precomputed_matches_brute_force_reference(zenith, altitude, tol, reference_setup, cache):
    """15 wavelengths within 2% (day) / 5% (sunset) relative RMSE of the reference over
    192 directions above the horizon (about 10 minutes a case here); the 3-wavelength
    error is printed beside it. Medium
    tables, 8 orders (the reference: 20), built on the GPU when there is one (the GPU and
    numpy tables agree to ~0.2%, test_gpu_tables_match_numpy)."""
    from participating_media.gpu_shaders import runtime

    if runtime.ensure_context().available:
        from participating_media.gpu_shaders.sky_precomputed import GPU_BUILDER as builder
    else:
        builder = SPT.NUMPY_BUILDER
    atm15, sun_T = reference_setup
    dirs = R.reference_directions(n_azimuth=16)
    sun = np.array([math.sin(math.radians(zenith)), 0.0, math.cos(math.radians(zenith))])
    # 768 paths a direction: the reference's own noise is then ~1.1% relative RMSE (at 256
    # paths it was 1.9%, measured from two independent runs), well under the tolerance.
    ref = A.spectrum_to_rgb(A.WAVELENGTHS_15, R.reference_radiance(atm15, altitude, dirs, sun, orders=20,
                                                                   paths=768, sun_T=sun_T))
    sizes = SP.sizes_for({"tables": "medium"})
    errs = {}
    for n, wl in ((15, A.WAVELENGTHS_15), (3, A.WAVELENGTHS_3)):
        tables, _ = SPT.load_or_build(A.Atmosphere(), wl, sizes, 8, builder)
        atm = A.Atmosphere().spectral(wl)
        errs[n] = R.compare(A.spectrum_to_rgb(wl, SPB.view_radiance(atm, tables, altitude, dirs, sun)), ref)
    print(f"sun zenith {zenith} deg, altitude {altitude / 1000:g} km: rel RMSE 15 wl {errs[15]:.4f}, 3 wl {errs[3]:.4f}")
    assert errs[15] < tol


def _two_piece_zenith_nodes(atm, r, n):
    """The sphere integral's zenith rule before issue 20's band: n / 2 Gauss-Legendre nodes
    on each side of the horizon."""
    x, w = np.polynomial.legendre.leggauss(max(n // 2, 1))
    mu_h = -SPB.safe_sqrt(1.0 - (atm.bottom / r) ** 2)
    return [(a + 0.5 * (b - a) * (xi + 1.0), 0.5 * (b - a) * wi) for a, b in ((-1.0, mu_h), (mu_h, 1.0))
            for xi, wi in zip(x, w)]


def test_twilight_scattering_density_matches_a_dense_sphere_integral(monkeypatch):
    """Issue 20: a point in the Earth's shadow sees light only along rays grazing its horizon
    towards the sun. J of order 2 at the sky-ward texels of a twilight mu_s column (sun at
    -9.5 deg, reduced tables' single scattering) with the medium tables' 10 sphere samples,
    against 40 zenith nodes a side: the band piece keeps it within 10% at each wavelength
    (measured 1.007 / 1.065 / 1.084x at 680 / 550 / 440 nm), where the two-piece rule (the old
    sphere_zenith_nodes, copied above) gave 1.13 / 1.57 / 1.80x."""
    atm = A.Atmosphere().with_(max_sun_zenith_angle=SP.TABLE_MAX_SUN_ZENITH).spectral(A.WAVELENGTHS_3)
    sz = SPB.TableSizes.reduced()
    T = SPB.compute_transmittance_table(atm, sz)
    r, mu, mu_s, nu, ground = SPB.scattering_texel_params(atm, sz)
    sel = np.zeros(r.shape, bool)
    col = (np.arange(sz.nu * sz.mu_s) % sz.mu_s) == 1
    sel[1::2, sz.mu // 2:, :] = col
    assert -10.0 < math.degrees(math.asin(float(mu_s[sel][0]))) < -9.0
    args = [a[sel] for a in (r, mu, mu_s, nu, ground)]
    sr, sm = (x.astype(np.float32) for x in SPB.compute_single_scattering(atm, T, *(a for a in (r, mu, mu_s, nu,
                                                                                                 ground)), sz))
    E = np.zeros((sz.irradiance_h, sz.irradiance_w, 3), np.float32)
    s10 = SPB.TableSizes(**{**sz.__dict__, "sphere_samples": 10})

    def density(rule, n=None):
        monkeypatch.setattr(SPB, "sphere_zenith_nodes", (lambda a, rr, k: rule(a, rr, n)) if n else rule)
        return SPB.compute_scattering_density(atm, T, sr, sm, None, E, *args[:4], 2, s10).sum(0)

    band = SPB.sphere_zenith_nodes
    dense = density(_two_piece_zenith_nodes, 80)
    ours = density(band) / dense
    old = density(_two_piece_zenith_nodes) / dense
    print(f"J of order 2 at sun -9.5 deg / dense: band {np.round(ours, 3)}, two pieces {np.round(old, 3)}")
    assert np.all(np.abs(ours - 1.0) < 0.10), ours
    assert np.max(np.abs(old - 1.0)) > 0.2, old  # the case still tells the two rules apart
