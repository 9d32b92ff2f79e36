"""Skies at sunset and twilight (issue 20): the per-sun single scattering against a
table-free converged quadrature, twilight, the limb-darkened sun disc; the full sky against
the brute-force path tracer (slow)."""

import itertools
import math

import numpy as np
import pytest
from participating_media.core.methods import sky_precomputed as SP
from participating_media.core.references import sky_path_guide as PG
from participating_media.core.references import sky_reference as R
from participating_media.core.references import sky_single_quadrature as Q
from participating_media.core.references import sky_twilight_reference as TW
from participating_media.core.sky import atmosphere as A
from participating_media.core.sky import bruneton as SPB
from participating_media.core.sky import sun_disc as SD
from participating_media.core.sky import sun_sky as SS
from participating_media.operators import pipeline

ELEVATIONS = (0.5, 1, 2, 3, 5, 7, 10, 15, 20, 30, 45, 60, 75, 90)
AZIMUTHS = (0, 7.5, 15, 30, 45, 60, 90, 135, 180)  # from the sun's azimuth; most are off the phi grid


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PM_CACHE", str(tmp_path))
    pipeline.STATES.clear()
    yield tmp_path
    pipeline.STATES.clear()


def sun_at_zenith(zenith_deg):
    z = math.radians(zenith_deg)
    return np.array([math.sin(z), 0.0, math.cos(z)])


def grid(elevations=ELEVATIONS, azimuths=AZIMUTHS):
    el = np.radians(np.asarray(elevations, float))[:, None]
    az = np.radians(np.asarray(azimuths, float))[None, :]
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) + 0 * az], -1)


def relative_errors(value, ref):
    """Per-sample relative error, with a floor of 1e-4 of the wavelength's brightest sample
    (beneath the Earth's shadow the single-scattering sky is exactly 0 at some wavelengths)."""
    floor = 1e-4 * ref.max(axis=tuple(range(ref.ndim - 1)), keepdims=True)
    return (value - ref) / np.maximum(ref, floor)


def test_quadrature_is_exact_on_the_analytic_case_and_converges():
    atm = A.Atmosphere(ozone_dobson=0.0).spectral(A.WAVELENGTHS_3)
    a = atm.atmosphere
    top = a.top_radius - a.bottom_radius
    fR = a.rayleigh_scale_height * (1 - math.exp(-top / a.rayleigh_scale_height))
    fM = a.mie_scale_height * (1 - math.exp(-top / a.mie_scale_height))
    tR, tMe, tMs = atm.rayleigh_scattering * fR, atm.mie_extinction * fM, atm.mie_scattering * fM
    exact = atm.solar_irradiance * np.exp(-tR - tMe) * (tR * A.rayleigh_phase(1.0) + tMs * A.mie_phase(a.mie_g, 1.0))
    L = Q.single_scattering(atm, 0.0, np.array([[0, 0, 1.0]]), np.array([0, 0, 1.0]))
    assert np.allclose(L[0], exact, rtol=1e-9)
    # a low sun, near-horizon views: doubling the nodes changes nothing that matters
    atm = A.Atmosphere().spectral(A.WAVELENGTHS_15)
    _, change = Q.converged_single_scattering(atm, 0.0, grid((0.5, 5.0), (0, 180)).reshape(-1, 3), sun_at_zenith(92))
    assert change < 5e-4


@pytest.mark.parametrize("zenith", [30.0, 65.0, 88.0, 92.0])
def test_per_sun_single_scattering_matches_the_converged_quadrature(zenith):
    """Done when: within 1% RMS and 5% max of the converged integral over view elevations
    0.5-90 deg, azimuths 0-180 deg from the sun and the 15 default wavelengths whose bins
    cover 380-750 nm (376-752 nm), at default settings (medium tables' transmittance)."""
    params = SP.METHOD.params({})
    sizes = SP.sizes_for(params)
    atm = SP.atmosphere_from_params(params).spectral(SP.wavelengths_for(params))
    T = SPB.compute_transmittance_table(atm, sizes)
    dirs = grid()
    sun = sun_at_zenith(zenith)
    ref, change = Q.converged_single_scattering(atm, 0.0, dirs.reshape(-1, 3), sun)
    assert change < 5e-4
    ref = ref.reshape(*dirs.shape[:2], -1)
    ours = SS.single_rows(atm, T, sizes, 0.0, dirs, sun)
    sel = (atm.wavelengths > 375) & (atm.wavelengths < 755)
    rel = relative_errors(ours[..., sel], ref[..., sel])
    rms, worst = float(np.sqrt(np.mean(rel**2))), float(np.abs(rel).max())
    print(f"sun zenith {zenith:g} deg: per-sun single scattering {rms:.2%} RMS, {worst:.2%} max")
    assert rms < 0.01 and worst < 0.05


def test_per_sun_sky_is_the_tables_sky_with_the_sun_on_a_texel_column(cache):
    """With the sun on a mu_s texel column of the tables (reduced: elevation 19.3 deg) both
    evaluations read the same multiple scattering and the tables' single scattering is
    accurate at a day sun: they agree. Between columns they differ by design (the per-sun
    path blends the columns at the same azimuth from the sun, the 4D lookup at the same
    nu; the slow test against the path tracer says which is right)."""
    params = SP.METHOD.params({"tables": "reduced", "wavelengths": 3})
    atm = SP.atmosphere_from_params(params).spectral(SP.wavelengths_for(params))
    elevation = math.asin(float(SS.texel_mu_s(atm, SP.sizes_for(params))[-2]))
    assert 0.3 < elevation < 0.4
    p = {"tables": "reduced", "wavelengths": 3, "orders": 2, "width": 64, "sun_elevation": elevation}
    a = pipeline.render(None, "precomputed", "cpu", p).image
    b = pipeline.render(None, "precomputed", "cpu", dict(p, evaluation="tables")).image
    up = a[:15, :, :3]
    rel = float(np.sqrt(np.mean((up - b[:15, :, :3]) ** 2)) / np.sqrt(np.mean(up**2)))
    assert rel < 0.03, rel


def test_twilight_is_finite_non_negative_and_darker_with_depth(cache):
    means = []
    for e in (0.0, -6.0, -12.0, -18.0):
        p = {"tables": "reduced", "wavelengths": 3, "orders": 4, "width": 64, "sun_elevation": math.radians(e)}
        res = pipeline.render(None, "precomputed", "cpu", p)
        img = res.image[..., :3]
        assert np.all(np.isfinite(img)) and np.all(img >= 0), e
        # deep twilight (below -10 deg) is warned as approximate, with the measured errors
        expect = {"3 wavelengths"} | ({"deep twilight"} if e < SP.DEEP_TWILIGHT_DEG else set())
        assert all(any(x in w for x in expect) for w in res.warnings), res.warnings
        assert (e < SP.DEEP_TWILIGHT_DEG) == any("deep twilight" in w for w in res.warnings), res.warnings
        means.append(float(img[:16].mean()))
    assert all(b < 0.5 * a for a, b in itertools.pairwise(means)), means
    assert means[-1] > 0  # the glow of multiple scattering, not black


def test_deep_twilight_order_2_is_dark_where_no_sunlit_air_is_seen(cache):
    """-18 deg: order 2 (orders=2) of the per-sun sky, read from the twilight tables (16 mu_s
    columns 3 deg apart; here reduced: 8 columns, 6.4 deg apart), towards the anti-sun
    horizon and at the zenith, against the sunward horizon (green). No point of an anti-sun
    view ray near the horizon sees sunlit air below the 60 km top: the guided order-2
    reference there is 0 within its noise (1e-12 of the sunward 1.1e-7), and 0.004 of it at
    the zenith (15 wavelengths, two seeds). The day tables' columns (-24, -14.9 deg; the
    sun at -18 extrapolated in angle) gave 0.13 and 0.021 (3 wavelengths, reduced), the
    twilight tables 8e-4 and 0.0024."""
    params = SP.METHOD.params({"tables": "reduced", "wavelengths": 3, "orders": 2,
                               "sun_elevation": math.radians(-18.0)})
    assert SP.uses_twilight_tables(params)
    tables, _ = SP.tables_for(params, twilight=True)  # one table: its transmittance is the day tables'
    atm = SP.atmosphere_from_params(params).spectral(tables.wavelengths)
    mu_rows = np.sin(np.radians([1.0, 85.0]))
    L_mult = SS.sky_grid(atm, tables, 0.0, mu_rows, sun_at_zenith(108.0), mult_tables=SS.multiple_only(tables))[2]
    phi = np.radians([[22.5, 157.5], [22.5, 157.5]])
    g = A.spectrum_to_rgb(atm.wavelengths, SS.interpolate_phi(L_mult, phi))[..., 1]
    print(f"-18 deg, order 2 (green): anti-sun / sunward horizon {g[0, 1] / g[0, 0]:.2e}, "
          f"zenith / sunward horizon {g[1, 0] / g[0, 0]:.2e}")
    assert g[0, 0] > 0
    assert abs(g[0, 1]) < 0.01 * g[0, 0] and abs(g[1, 0]) < 0.01 * g[0, 0]


def test_earths_shadow_rises_opposite_the_sun(cache):
    """Civil twilight: the anti-sun sky near the horizon (in the Earth's shadow) is darker
    than the sky at the same elevation towards the sun."""
    p = {"tables": "reduced", "wavelengths": 3, "orders": 4, "width": 128, "sun_elevation": math.radians(-4),
         "sun_rotation": 0.0}
    img = pipeline.render(None, "precomputed", "cpu", p).image[..., 1]
    from participating_media.core.sky import common

    sun = common.sun_direction(math.radians(-4), 0.0)
    toward = common.direction_to_pixel(np.array([sun[0], sun[1], 0.05]), 128, 64)
    away = common.direction_to_pixel(np.array([-sun[0], -sun[1], 0.05]), 128, 64)
    assert img[away] < 0.5 * img[toward]


def test_sun_disc_delivers_the_transmitted_irradiance_and_is_limb_darkened():
    atm = A.Atmosphere().spectral(A.WAVELENGTHS_3)
    sizes = SPB.TableSizes.reduced()
    tables = SPB.Tables(SPB.compute_transmittance_table(atm, sizes), None, None, None, sizes, atm.wavelengths)
    sun = sun_at_zenith(40.0)
    a = atm.atmosphere.sun_angular_radius
    # directions on a fine polar grid about the sun: sum L dOmega over the disc
    n = 400
    rho = (np.arange(n) + 0.5) / n * a * 1.01
    phi = (np.arange(64) + 0.5) / 64 * 2 * math.pi
    u = np.cross(sun, [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(sun, u)
    d = (np.cos(rho)[:, None, None] * sun + np.sin(rho)[:, None, None]
         * (np.cos(phi)[None, :, None] * u + np.sin(phi)[None, :, None] * v))
    L = SD.sun_disc_radiance(atm, tables, 0.0, d, sun)
    E = np.sum(L * (np.sin(rho) * (a * 1.01 / n) * (2 * math.pi / 64))[:, None, None], axis=(0, 1))
    T = SPB.get_transmittance_to_top(atm, tables.transmittance, np.array([atm.bottom]), np.array([sun[2]]), sizes)[0]
    assert np.allclose(E, atm.solar_irradiance * T, rtol=5e-3)
    assert np.all(L[0, 0] > 2.5 * L[-5, 0])  # centre against limb (0.3 + ... at m -> 0)
    # the method draws it on its pixel, orders of magnitude above the sky
    res = SP.render(None, SP.METHOD.params({"tables": "reduced", "wavelengths": 3, "orders": 1, "width": 2048,
                                            "sun_elevation": math.radians(20), "sun_disc": True}))[0]
    assert res[..., 1].max() > 1e5


# ----------------------------------------------------------------------------- vs reference (slow)


def _mirror_mean(x):
    """The mean of each direction and its mirror image about the sun's vertical plane
    (azimuth a and 360 - a on the 8-azimuth grid below: index j and 7 - j): the exact sky
    is symmetric there, so this halves the path tracer's variance for nothing."""
    y = x.reshape(6, 8, -1)
    return (0.5 * (y + y[:, ::-1])).reshape(x.shape)


def _vs_reference(zenith, paths=384, **reference):
    """Relative RMSE (RGB) of the per-sun sky (8 orders, medium tables, GPU-built when there
    is a GPU) against the path tracer (20 orders, Russian roulette from order 4, mean of two
    seeds of ``paths`` paths a direction, each direction averaged with its mirror image)
    over 6 elevations (1-85 deg) x 8 azimuths at the ground; prints it with the tables-only
    evaluation and the reference's own noise (half the two mirror-averaged seeds' difference).
    ``reference``: more settings of the path tracer (the twilight estimators)."""
    from participating_media.gpu_shaders import runtime

    params = SP.METHOD.params({"orders": 8, "sun_elevation": math.radians(90.0 - zenith)})
    if runtime.ensure_context().available:
        from participating_media.gpu_shaders.sky_precomputed import GPU_BUILDER as builder
    else:
        from participating_media.core.sky.bruneton_tables import NUMPY_BUILDER as builder
    tables, _ = SP.prepare(None, params, builder=builder)
    mult = SS.multiple_only(SP.multiple_tables_for(params, tables)[0])  # the twilight tables below -8 deg
    atm = SP.atmosphere_from_params(params).spectral(tables.wavelengths)
    el = np.radians([1.0, 4.0, 10.0, 25.0, 50.0, 85.0])[:, None]
    az = ((np.arange(8) + 0.5) / 8 * 2 * math.pi)[None, :]
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) + 0 * az], -1)
    sun = sun_at_zenith(zenith)
    sun_T = R.SunTransmittance(atm, n_r=128, n_mu=512, nodes=256)
    refs = [_mirror_mean(R.reference_radiance(atm, 0.0, dirs.reshape(-1, 3), sun, orders=20, paths=paths,
                                              sun_T=sun_T, seed=s, roulette_from=4, **reference)) for s in (1, 2)]

    def rgb(x):
        return A.spectrum_to_rgb(atm.wavelengths, x)

    ref = rgb(0.5 * (refs[0] + refs[1]))
    noise = R.compare(rgb(refs[0]), rgb(refs[1])) / 2
    ours = rgb(SS.radiance_rows(atm, tables, 0.0, dirs, sun, mult_tables=mult).reshape(-1, len(atm.wavelengths)))
    old = rgb(SPB.view_radiance(atm, tables, 0.0, dirs.reshape(-1, 3), sun))
    err = R.compare(ours, ref)
    which = "twilight" if SP.uses_twilight_tables(params) else "day"
    print(f"sun zenith {zenith:g} deg: per-sun ({which} tables) {err:.4f}, tables {R.compare(old, ref):.4f} rel RMSE against the "
          f"path tracer (its noise ~{noise:.4f})")
    return err


@pytest.mark.slow
@pytest.mark.parametrize("zenith", [30.0, 65.0, 88.0, 92.0])
def test_full_sky_matches_brute_force_at_the_ground(zenith):
    """Done when: the full sky (8 orders, medium tables, per-sun single scattering) within
    3% relative RMSE of the path tracer (20 orders) at the ground."""
    assert _vs_reference(zenith) < 0.03


#: the twilight reference (session 6): paths guided towards the sunlit atmosphere (sky_path_guide),
#: next-event estimation of it at every vertex, 1024 paths a seed: noise of the two-seed mean 0.5%
#: at -6 deg, 0.7% at -12, 2.3-2.8% at -18 (README, Skies)
_TWILIGHT_REFERENCE = {"paths": 1024, "nee": 4, "guide": PG.PathGuide}


@pytest.mark.slow
@pytest.mark.parametrize("elevation", [-6.0, -12.0, -18.0])
def test_twilight_matches_brute_force(elevation):
    """Done when: twilight within 10% of the path tracer, here the twilight estimator: paths
    guided towards the sunlit atmosphere with next-event estimation of it (the plain path
    tracer is heavy-tailed below -6 deg)."""
    assert _vs_reference(90.0 - elevation, **_TWILIGHT_REFERENCE) < 0.10


def test_cli_sky_writes_spectral_layers(tmp_path):
    from helpers import run_cli
    from participating_media.operators.image_io import exr_channel_names, read_exr

    out = tmp_path / "sunset.exr"
    env = dict(__import__("os").environ, PM_CACHE=str(tmp_path / "cache"))
    args = ("sky", "--model", "precomputed", "--sun-elevation", "3", "--width", "32", "--out", out,
            "--param", "tables=reduced", "--param", "orders=2", "--device", "cpu")
    proc = run_cli(*args, "--spectral", "440,550,687.5", env=env)
    assert proc.returncode == 0, proc.stderr
    names = exr_channel_names(out)
    assert names == ("R", "G", "B", "A", "Spectral.440nm", "Spectral.550nm", "Spectral.687_5nm")
    img = read_exr(out)
    sp = img[..., 4:]
    assert np.all(np.isfinite(sp)) and np.all(sp >= 0) and sp[:8].mean() > 0
    # the layers are the method's own spectrum, interpolated: recompute one in-process
    params = SP.METHOD.params({"tables": "reduced", "orders": 2, "width": 32, "sun_elevation": math.radians(3)})
    import os

    old = os.environ.get("PM_CACHE")
    os.environ["PM_CACHE"] = str(tmp_path / "cache")
    try:
        tables = SP.prepare(None, params)[0]
    finally:
        os.environ.pop("PM_CACHE") if old is None else os.environ.__setitem__("PM_CACHE", old)
    want = SP.spectral_texture(params, tables, [550.0])[..., 0]
    assert np.allclose(sp[..., 1], want, rtol=1e-5, atol=1e-9)
    for bad, msg in (("300", "outside the tables"), ("abc", "separated by commas"), ("550,550", "distinct")):
        proc = run_cli(*args, "--spectral", bad, env=env)
        assert proc.returncode == 2 and msg in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    proc = run_cli("sky", "--model", "preetham", "--out", out, "--spectral", "550", env=env)
    assert proc.returncode == 2 and "needs --model precomputed" in proc.stderr


def test_reference_roulette_is_unbiased_and_cuts_the_rays():
    """Russian roulette in the path tracer (roulette_from): the same sky within the two
    estimates' noise, from fewer rays (counted through the marches); bad settings refused."""
    atm = A.Atmosphere().spectral((440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=16, n_mu=128, nodes=48)
    dirs = R.reference_directions((3.0, 30.0), 4)
    sun = sun_at_zenith(80.0)
    calls = []
    march = R.march

    def counting(atm_, x, d, nodes=96):
        calls.append(len(x))
        return march(atm_, x, d, nodes)

    def runs(**kw):
        calls.clear()
        L = [R.reference_radiance(atm, 0.0, dirs, sun, orders=12, paths=128, nodes=16, sun_T=sun_T, seed=s, **kw)
             for s in (1, 2)]
        return 0.5 * (L[0] + L[1]), 0.5 * np.abs(L[0] - L[1]), sum(calls)

    R.march = counting
    try:
        a, na, rays_a = runs()
        b, nb, rays_b = runs(roulette_from=3)
    finally:
        R.march = march
    assert np.sqrt(np.mean((a - b) ** 2)) < 4 * np.sqrt(np.mean(na**2 + nb**2))
    assert np.all(b > 0) and rays_b < 0.5 * rays_a, (rays_a, rays_b)
    with pytest.raises(ValueError, match="roulette"):
        R.reference_radiance(atm, 0.0, dirs, sun, orders=4, paths=4, sun_T=sun_T, roulette_from=1)


def test_log_mu_s_read_is_geometric_between_columns_and_exact_on_them():
    """The transport of each order reads the scattering density between two mu_s columns
    geometrically: on a table that falls exponentially from column to column the read is
    the exponential's value (a linear read is too bright), on a column it is the texel."""
    atm = A.Atmosphere().spectral(A.WAVELENGTHS_3)
    sizes = SPB.TableSizes.reduced()
    R_, MU, X = sizes.scattering_shape
    col = np.arange(X) % sizes.mu_s
    tex = np.broadcast_to(np.exp(3.0 * col)[None, None, :, None], (R_, MU, X, 3)).astype(np.float64).copy()
    cols = SS.texel_mu_s(atm, sizes)
    r = np.full(5, atm.bottom + 1000.0)
    mu = np.full(5, 0.3)
    nu = np.full(5, 0.1)
    ground = np.zeros(5, bool)
    # on the columns: both reads give the texel (in mu_s; nu/mu/r are constant here)
    on = SPB.get_scattering_log_mu_s(atm, tex, r[:3], mu[:3], cols[[2, 4, 5]], nu[:3], ground[:3], sizes)
    assert np.allclose(on[:, 0], np.exp(3.0 * np.array([2, 4, 5])), rtol=1e-9)
    # half-way in the texture coordinate between columns 4 and 5: the geometric mean
    u = (np.array([4.5]) + 0.5) / sizes.mu_s
    n = sizes.mu_s
    x = u * n - 0.5
    # invert scattering_uvwz's mu_s mapping numerically on a fine grid
    grid_mu_s = np.linspace(cols[5], cols[4], 20001)
    uu = SPB.scattering_uvwz(atm, np.full(grid_mu_s.shape, r[0]), np.full(grid_mu_s.shape, 0.3), grid_mu_s,
                             np.full(grid_mu_s.shape, 0.1), np.zeros(grid_mu_s.shape, bool), sizes)[1]
    ms = grid_mu_s[np.argmin(np.abs(uu - u[0]))]
    geo = SPB.get_scattering_log_mu_s(atm, tex, r[:1], mu[:1], np.array([ms]), nu[:1], ground[:1], sizes)[0, 0]
    lin = SPB.get_scattering(atm, tex, r[:1], mu[:1], np.array([ms]), nu[:1], ground[:1], sizes)[0, 0]
    assert abs(geo / math.exp(3.0 * x[0]) - 1) < 2e-3
    assert lin > 1.5 * geo


@pytest.mark.parametrize("zenith", [80.0, 97.0])
def test_reference_band_sampling_is_unbiased(zenith):
    """The path tracer's band towards the sun (``band``: a share of the scattering
    directions drawn from it, weighted over the mixture's density) gives the same sky as
    the phase lobe alone within the two estimates' noise, by day and in twilight; bad
    settings are refused."""
    atm = A.Atmosphere().spectral((440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=16, n_mu=128, nodes=48)
    dirs = R.reference_directions((3.0, 30.0), 4)
    sun = sun_at_zenith(zenith)

    def runs(**kw):
        L = [R.reference_radiance(atm, 0.0, dirs, sun, orders=3, paths=256, nodes=16, sun_T=sun_T, seed=s, **kw)
             for s in (1, 2)]
        return 0.5 * (L[0] + L[1]), 0.5 * np.abs(L[0] - L[1])

    single = R.reference_radiance(atm, 0.0, dirs, sun, orders=1, nodes=16, sun_T=sun_T)
    a, na = runs()
    b, nb = runs(band=0.5, band_degrees=(90.0, -20.0, 30.0))
    ma, mb = a - single, b - single  # the orders the sampling changes
    assert np.sqrt(np.mean((ma - mb) ** 2)) < 4 * np.sqrt(np.mean(na**2 + nb**2)), (ma.mean(), mb.mean())
    assert np.all(mb > 0) and abs(mb.mean() / ma.mean() - 1) < 0.2
    with pytest.raises(ValueError, match="band"):
        R.reference_radiance(atm, 0.0, dirs, sun, orders=2, paths=4, sun_T=sun_T, band=1.0)
    with pytest.raises(ValueError, match="band"):
        R.reference_radiance(atm, 0.0, dirs, sun, orders=2, paths=4, sun_T=sun_T, band=0.5,
                             band_degrees=(30.0, 10.0, -10.0))


def test_shell_sampler_density_is_normalised_and_matches_its_draws():
    """The twilight path tracer's draws of points in the sunlit atmosphere (sky_shell_sampling):
    the density integrates to 1 over the cap a vertex can see (uniform-volume Monte Carlo),
    every drawn point the sun lights has a positive density, no draw leaves the cap, and the one-vertex
    estimate of the shell's light equals the phase-lobe estimate (uniform directions, each
    ray summed) within their noise, at -12 deg from 30 km up."""
    from participating_media.core.references import sky_shell_sampling as S

    atm = A.Atmosphere().spectral((440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=32, n_mu=256, nodes=64)
    sun = sun_at_zenith(102.0)
    sh = S.ShellSampler(atm, sun_T, sun)
    rng = np.random.default_rng(3)
    x = np.array([[0.0, 0.0, atm.bottom + 30e3]])
    state = sh.cells(x)
    tmax = state[-1][0]
    # uniform points in the shell's part of the cap: volume (2 pi (1 - cos tmax)) (r_t^3 - r_b^3) / 3
    N = 200000
    c = 1.0 - (1.0 - math.cos(tmax)) * rng.random(N)
    ps = 2 * math.pi * rng.random(N)
    r = np.cbrt(atm.bottom**3 + (atm.top**3 - atm.bottom**3) * rng.random(N))
    om = np.stack([np.sqrt(1 - c * c) * np.cos(ps), np.sqrt(1 - c * c) * np.sin(ps), c], -1)
    vol = 2 * math.pi * (1 - math.cos(tmax)) * (atm.top**3 - atm.bottom**3) / 3
    pd = sh.pdf((om * r[:, None])[None], state)[0]
    assert abs(pd.mean() * vol - 1.0) < 0.03, pd.mean() * vol
    y, p_y, _ = sh.sample(rng, np.repeat(x, 4000, 0), 4)
    # a draw in a cell's dark corner may have density 0: then it holds no light either
    lit = sun_T(np.linalg.norm(y, axis=-1), y @ sun / np.linalg.norm(y, axis=-1)).max(-1) > 0
    assert np.all(p_y[lit] > 0) and lit.mean() > 0.9, lit.mean()
    th = np.arccos(np.clip(y[..., 2] / np.linalg.norm(y, axis=-1), -1, 1))
    assert th.max() <= tmax * (1 + 1e-9)
    # one vertex, isotropic phase: int T(x, y) sigma_s p E T_sun / t^2 dV / (4 pi), two ways
    xs = np.repeat(x, 4000, 0)
    seg = y - xs[:, None]
    t = np.linalg.norm(seg, axis=-1)
    dy = seg / t[..., None]
    nee = (S.segment_transmittance(atm, xs[:, None], y) * S.scattered_sun_at(atm, sun_T, sun, y, dy)
           / np.maximum(t * t * p_y * 4 * math.pi, 1e-300)[..., None])
    nee = np.where((p_y > 0)[..., None], nee, 0.0).reshape(-1, 3)
    u = 2 * rng.random(20000) - 1
    ph = 2 * math.pi * rng.random(20000)
    d = np.stack([np.sqrt(1 - u * u) * np.cos(ph), np.sqrt(1 - u * u) * np.sin(ph), u], -1)
    xd = np.repeat(x, 20000, 0)
    _, wt, p, rr, dens, tau, te, _ = R.march(atm, xd, d, 48)
    lobe = R._sun_light_along(atm, sun_T, sun, d, wt, p, rr, dens, tau, te, np.zeros(20000, bool))
    a, sa = nee.mean(0), nee.std(0) / math.sqrt(len(nee))
    b, sb = lobe.mean(0), lobe.std(0) / math.sqrt(len(lobe))
    assert np.all(np.abs(a - b) < 4 * np.hypot(sa, sb)), (a, sa, b, sb)
    assert np.all(sa / a < 0.8 * sb / b), (sa / a, sb / b)  # and the less noisy of the two, from fewer rays
    with pytest.raises(ValueError, match="shell sampling"):
        S.ShellSampler(atm, sun_T, sun, n_theta=1)


def _orders_2_to_4(atm, dirs, sun, sun_T, single, paths, **kw):
    """Orders 2..4 of the path tracer (mean over ``dirs``) from three seeds: their mean and its
    standard error, (n,) each."""
    L = np.array([R.reference_radiance(atm, 0.0, dirs, sun, orders=4, paths=paths, nodes=24, sun_T=sun_T,
                                       seed=s, **kw) - single for s in (1, 2, 3)]).mean(1)  # (seed, n)
    return L.mean(0), L.std(0, ddof=1) / math.sqrt(len(L))


@pytest.mark.parametrize("zenith", [80.0, 96.0])
def test_reference_next_event_estimation_is_unbiased(zenith):
    """The path tracer with next-event estimation of the sunlit atmosphere (``nee``) and
    order 2 from its own paths (``order2_paths``) gives the same orders 2.. as the plain
    path tracer where that one converges (day and -6 deg), within the two estimates' noise
    (seed spread); bad settings are refused."""
    atm = A.Atmosphere().spectral((440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=32, n_mu=256, nodes=64)
    dirs = R.reference_directions((3.0, 30.0), 4)
    sun = sun_at_zenith(zenith)
    single = R.reference_radiance(atm, 0.0, dirs, sun, orders=1, nodes=24, sun_T=sun_T)

    def runs(paths, **kw):
        return _orders_2_to_4(atm, dirs, sun, sun_T, single, paths, **kw)

    a, sa = runs(256)
    b, sb = runs(48, nee=2, order2_paths=96)
    assert np.all(b > 0) and np.all(np.abs(a - b) < 4 * np.hypot(sa, sb) + 0.02 * a), (a, sa, b, sb)
    for kw in ({"nee": -1}, {"nee": 2, "band": 0.5}, {"order2_paths": -1}):
        with pytest.raises(ValueError, match="nee|order2_paths"):
            R.reference_radiance(atm, 0.0, dirs, sun, orders=2, paths=4, sun_T=sun_T, **kw)


@pytest.mark.parametrize("zenith", [80.0, 96.0])
def test_guided_order2_matches_the_plain_path_tracer(zenith):
    """Order 2 by guided direction sampling (sky_twilight_reference) against the plain path
    tracer's order 2 (phase-lobe directions) where that one converges, by day and at -6 deg:
    the same within the two estimates' seed spread; bad settings are refused."""

    atm = A.Atmosphere().spectral((440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=32, n_mu=256, nodes=64)
    dirs = R.reference_directions((3.0, 30.0), 2)
    sun = sun_at_zenith(zenith)
    single = R.reference_radiance(atm, 0.0, dirs, sun, orders=1, nodes=16, sun_T=sun_T)
    plain = np.array([R.reference_radiance(atm, 0.0, dirs, sun, orders=2, paths=4096, nodes=16, sun_T=sun_T, seed=s)
                      - single for s in (1, 2, 3)]).mean(1)
    guided = np.array([TW.guided_order2(atm, 0.0, dirs, sun, sun_T, vertices=6, directions=16, nodes=16,
                                        guide_nodes=8, n_azimuth=12, seed=s) for s in (1, 2, 3)]).mean(1)
    a, sa = plain.mean(0), plain.std(0, ddof=1) / math.sqrt(3)
    b, sb = guided.mean(0), guided.std(0, ddof=1) / math.sqrt(3)
    assert np.all(np.abs(a - b) < 4 * np.hypot(sa, sb) + 0.02 * a), (a, sa, b, sb)
    with pytest.raises(ValueError, match="guided order 2"):
        TW.guided_order2(atm, 0.0, dirs, sun, sun_T, lobe=0.0)
    with pytest.raises(ValueError, match="choose one"):
        R.reference_radiance(atm, 0.0, dirs, sun, orders=3, paths=4, sun_T=sun_T, order2_paths=4, order2=TW.guided_order2)


@pytest.mark.parametrize("zenith", [80.0, 96.0])
def test_reference_path_guide_is_unbiased(zenith):
    """The path tracer guided in deep twilight (``guide``: vertices drawn partly by the guide's
    order-2 source along the ray, directions partly from its cells, sky_path_guide) gives the
    same orders 2.. as the plain path tracer where that one converges (day and -6 deg), within
    the estimates' seed spread (at -6 deg the plain path tracer needs ~1000 paths: with 256 its
    red is ~10% low, a tail next-event estimation alone shows too); bad settings are refused."""

    atm = A.Atmosphere().spectral((440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=32, n_mu=256, nodes=64)
    dirs = R.reference_directions((3.0, 30.0), 2)
    sun = sun_at_zenith(zenith)
    guide = PG.PathGuide(atm, n_r=6, n_azimuth=12, nodes=8, sun_T_sizes=(16, 128, 32))
    single = R.reference_radiance(atm, 0.0, dirs, sun, orders=1, nodes=24, sun_T=sun_T)

    def runs(paths, **kw):
        return _orders_2_to_4(atm, dirs, sun, sun_T, single, paths, **kw)

    a, sa = runs(1024)
    b, sb = runs(64, nee=2, guide=guide)
    assert np.all(b > 0) and np.all(np.abs(a - b) < 4 * np.hypot(sa, sb) + 0.02 * a), (a, sa, b, sb)
    for kw in ({"guide": guide}, {"nee": 2, "guide": guide, "guide_share": 1.0},
               {"nee": 2, "guide": guide, "guide_vertex": -0.1}):
        with pytest.raises(ValueError, match="path guide"):
            R.reference_radiance(atm, 0.0, dirs, sun, orders=2, paths=4, sun_T=sun_T, **kw)
    with pytest.raises(ValueError, match="path guide"):
        PG.PathGuide(atm, n_r=1)
    # a factory (as the slow test passes the class) is built for the call's atmosphere
    made = []
    R.reference_radiance(atm, 0.0, dirs[:1], sun, orders=3, paths=2, nodes=8, sun_T=sun_T, nee=1,
                         guide=lambda a: made.append(a) or guide)
    assert len(made) == 1 and made[0] is atm


def test_reference_sun_transmittance_is_exact_near_the_earths_shadow():
    """The path tracer's sun transmittance table (angles from the ray grazing the ground,
    read log-linearly) against a direct optical-depth quadrature of a point sun, where twilight's
    light comes from: 0-60 km, the sun 0-5 deg above the grazing ray, where T falls by decades
    per tenth of a degree (a table uniform in angle read linearly was 400x too bright at 376 nm,
    20 km, 0.2 deg above it); exactly 0 below it."""
    atm = A.Atmosphere().spectral((376.0, 440.0, 550.0, 680.0))
    sun_T = R.SunTransmittance(atm, n_r=64, n_mu=256, nodes=96)
    rng = np.random.default_rng(0)
    r = atm.bottom + 60e3 * rng.random(2000) ** 2
    th_h = 0.5 * math.pi + np.arccos(atm.bottom / r)
    x = np.radians(5.0) * rng.random(2000) ** 2
    exact = np.exp(-Q.optical_depth_to_top(atm, r, np.cos(th_h - x), panels=32, order=8))
    T = sun_T(r, np.cos(th_h - x))
    ok = exact > 1e-200
    rel = np.abs(T[ok] / exact[ok] - 1)
    assert np.median(rel) < 2e-3 and rel.max() < 0.05, (np.median(rel), rel.max())
    assert np.all(sun_T(r, np.cos(th_h + 1e-5)) == 0.0)
    with pytest.raises(ValueError, match="transmittance table"):
        R.SunTransmittance(atm, n_r=1)
