"""``precomputed``: the sky from Bruneton's precomputed scattering tables (Bruneton and
Neyret 2008; Bruneton 2017), multiple orders, in W/(m^2 sr) per linear Rec.709 channel.

The method's parameters describe an atmosphere (Earth's, scaled) and the tables' sizes,
wavelengths and orders; ``prepare`` gets the tables (disk cache or a build by the
TableBuilder it is given: numpy here, the GPU family's otherwise), ``render`` reads the
equirectangular texture from them (core/sky/bruneton.py view_radiance).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..sky import common as sky_common
from ..sky.atmosphere import (
    WAVELENGTHS_3,
    WAVELENGTHS_15,
    Atmosphere,
    spectrum_to_rgb,
)
from ..sky.bruneton import Tables, TableSizes, get_transmittance_to_sun, view_radiance
from ..sky.bruneton_tables import NUMPY_BUILDER, TableBuilder, load_or_build
from ..sky.sun_disc import sun_disc_radiance
from ..sky.sun_sky import assemble, multiple_only, sky_grid
from .contract import MethodSpec, Param, StabilityCase

# --------------------------------------------------------------------------- the method


#: Lowest sun the method claims: astronomical twilight (elevation -18 deg).
MIN_SUN_ELEVATION = math.radians(-18.0)
#: The tables cover sun zenith angles to 114 deg (elevation -24 deg), beyond the 102 deg of
#: Bruneton's demo: at twilight the points along a view ray see the sun lower than the
#: viewer does (about 1 deg per 111 km towards the anti-sun side), and the multiple-
#: scattering glow they scatter must come from the tables, not from their edge.
TABLE_MAX_SUN_ZENITH = math.radians(114.0)


def atmosphere_from_params(params: dict) -> Atmosphere:
    """The atmosphere the method parameters describe (Earth, scaled by the density knobs)."""
    a = Atmosphere()
    return a.with_(rayleigh_coefficient=a.rayleigh_coefficient * float(params["air_density"]),
                   mie_angstrom_beta=a.mie_angstrom_beta * float(params["aerosol_density"]),
                   ozone_dobson=a.ozone_dobson * float(params["ozone_density"]),
                   ground_albedo=float(params["ground_albedo"]),
                   max_sun_zenith_angle=TABLE_MAX_SUN_ZENITH)


def wavelengths_for(params: dict):
    n = int(params["wavelengths"])
    if n == 3:
        return WAVELENGTHS_3
    if n == 15:
        return WAVELENGTHS_15
    raise InputError(f"wavelengths must be 3 or 15, got {n}")


def sizes_for(params: dict) -> TableSizes:
    q = params["tables"]
    if q == "full":
        return TableSizes()
    if q == "reduced":
        return TableSizes.reduced()
    if q == "medium":
        return TableSizes(128, 32, 16, 64, 16, 8, 64, 16, 250, 30, 10, 16)
    raise InputError(f"tables must be 'full', 'medium' or 'reduced', got '{q}'")


def _validate(params: dict) -> None:
    sky_common.check_angles(params)
    sky_common.texture_size(params)
    wavelengths_for(params)
    sizes_for(params)
    o = int(params["orders"])
    if not 1 <= o <= 50:
        raise InputError(f"orders must be within 1..50, got {o}")
    alt = float(params["altitude"])
    if not (math.isfinite(alt) and 0.0 <= alt <= 1e6):
        raise InputError(f"altitude must be within 0..1000 km, got {alt:g} m")
    for k in ("air_density", "aerosol_density", "ozone_density", "exposure"):
        v = float(params[k])
        if not (math.isfinite(v) and 0.0 <= v <= 1000.0):
            raise InputError(f"{k} must be within 0..1000, got {v:g}")
    if not 0.0 <= float(params["ground_albedo"]) <= 1.0:
        raise InputError("ground_albedo must be within 0..1")


#: Vertical optical depth at 440 nm above which the default orders leave out too much
#: light: the method suits optically thin atmospheres (about 20 orders for thick haze).
THICK_OPTICAL_DEPTH = 1.0


def vertical_optical_depth_440(atm: Atmosphere) -> float:
    return (atm.rayleigh_coefficient * 0.44**-4 * atm.rayleigh_scale_height
            + atm.mie_angstrom_beta * 0.44**-atm.mie_angstrom_alpha)


#: Below this sun elevation (deg) the twilight sky is warned with its measured error (issue 20,
#: session 7, the twilight tables: 2.8% at -12 deg and 6.3% at -18 deg against the session-6
#: twilight reference; the day tables gave 8.4% and 37%).
DEEP_TWILIGHT_DEG = -10.0


def check(scene, params: dict) -> list[str]:
    _validate(params)
    w = []
    atm = atmosphere_from_params(params)
    elev = float(params["sun_elevation"])
    if elev < MIN_SUN_ELEVATION - 1e-9:
        w.append(f"precomputed: sun elevation {math.degrees(elev):.3g} deg is below astronomical twilight (-18 deg); "
                 f"not measured there, multiple scattering is read at the twilight tables' edge "
                 f"({TWILIGHT_MU_S_ELEVATIONS[0]:.0f} deg) below it, and there is no airglow or starlight")
    elif elev < math.radians(DEEP_TWILIGHT_DEG):
        w.append(f"precomputed: sun elevation {math.degrees(elev):.3g} deg is deep twilight: against the brute-force "
                 "reference 2.8% RMS at -12 deg and 6.3% at -18 deg (376 nm 1.3x, the zenith 1.3x), 1% at -6 deg")
    if (uses_twilight_tables(params) and params["tables"] != "reduced" and bool(params["cache"])
            and not twilight_tables_cached(params)):
        w.append(f"precomputed: a sun below {-TWILIGHT_TABLES_DEG:g} deg under the horizon reads the twilight tables, "
                 f"not built yet: the first render builds them once ({TWILIGHT_BUILD_SECONDS / 60:.0f} min measured "
                 "on a software GPU for the medium tables, longer on the numpy core), then reads them from the cache")
    if params["evaluation"] == "tables" and elev < math.radians(10.0):
        w.append("precomputed: evaluation=tables at a low sun reads the 4D tables' coarse sun-angle dimension "
                 "(about 12% RMS off at sun elevation 2 deg); evaluation=per_sun is accurate there")
    # Vertical optical depth at 440 nm: beta_R H_R + beta_M (the Angstrom beta is the
    # Mie optical depth at alpha = 0).
    dens = vertical_optical_depth_440(atm)
    if dens > THICK_OPTICAL_DEPTH and int(params["orders"]) < 20:
        w.append(f"precomputed: vertical optical depth {dens:.3g} at 440 nm is thick; "
                 f"{params['orders']} orders leave out multiple scattering (about 20 are needed)")
    if (int(params["wavelengths"]) == 3 and float(params["ozone_density"]) > 0
            and float(params["sun_elevation"]) < math.radians(10)):
        w.append("precomputed: 3 wavelengths undersample ozone absorption (skies at a low sun turn violet); "
                 "use 15 for accuracy")
    return w


#: The twilight tables (issue 20): the same sizes as the day tables but their 16 mu_s columns
#: uniform in sun elevation from -35 to 10 deg, 3 deg apart (TableSizes.mu_s_elevations;
#: the day tables' columns are at -24 / -14.9 / -10.0 / -6.7 deg below the horizon). The
#: per-sun sky reads its orders 2..N from them for a sun below TWILIGHT_TABLES_DEG.
TWILIGHT_MU_S_ELEVATIONS = (-35.0, 10.0)
TWILIGHT_TABLES_DEG = -5.0


#: ... and more quadrature nodes than the day tables' medium sizes (30 along a ray; sphere_samples
#: 10, three zenith pieces of 5 nodes x 20 azimuths): in the Earth's shadow a point sees light only in a thin band of directions
#: grazing its horizon towards the sun, and along a ray the sunlit stretch is short. Order 2
#: alone (orders=2, medium twilight tables) against the guided order-2 reference at -18 / -12 /
#: -6 deg: 22% / 19% / 8.9% with 30 and 10, 15% / 12% / 5.3% with 120 and 10, 9.0% / 4.7% /
#: 5.1% with 120 and 20 (reference noise 11% / 5.6% / 2.0%). Not for the reduced (test) sizes.
TWILIGHT_SCATTERING_SAMPLES = 120
TWILIGHT_SPHERE_SAMPLES = 20


def twilight_sizes(params: dict) -> TableSizes:
    s = replace(sizes_for(params), mu_s_elevations=TWILIGHT_MU_S_ELEVATIONS)
    if params["tables"] == "reduced":
        return s
    return replace(s, scattering_samples=max(s.scattering_samples, TWILIGHT_SCATTERING_SAMPLES),
                   sphere_samples=max(s.sphere_samples, TWILIGHT_SPHERE_SAMPLES))


#: the twilight tables' one-time build as measured: medium sizes, 8 orders, 15 wavelengths, the
#: GPU builder on this machine's software GPU (llvmpipe), load 4-5 (the day tables: 825 s)
TWILIGHT_BUILD_SECONDS = 1738.0


def twilight_tables_cached(params: dict) -> bool:
    """Whether the twilight tables of these parameters are in the cache (either builder's)."""
    from ..sky.bruneton_tables import cache_path

    args = (atmosphere_from_params(params), wavelengths_for(params), twilight_sizes(params), int(params["orders"]))
    return any(cache_path(*args, b).is_file() for b in ("gpu", "numpy"))


def uses_twilight_tables(params: dict) -> bool:
    """True when the sky of these parameters reads multiple scattering from the twilight
    tables: evaluation per_sun, a viewer inside the atmosphere, the sun below
    TWILIGHT_TABLES_DEG."""
    atm = atmosphere_from_params(params)
    return (params["evaluation"] == "per_sun" and float(params["altitude"]) < atm.top_radius - atm.bottom_radius
            and float(params["sun_elevation"]) < math.radians(TWILIGHT_TABLES_DEG))


def tables_for(params: dict, builder: TableBuilder | None = None, progress=None,
               twilight: bool = False) -> tuple[Tables, dict]:
    """The tables the parameters ask for (cache or build) and what it cost; ``twilight``:
    the twilight tables of the same atmosphere (twilight_sizes)."""
    builder = builder or NUMPY_BUILDER
    sizes = twilight_sizes(params) if twilight else sizes_for(params)
    tables, cached = load_or_build(atmosphere_from_params(params), wavelengths_for(params), sizes,
                                   int(params["orders"]), builder, bool(params["cache"]), progress)
    key = "twilight_" if twilight else ""
    return tables, {f"{key}tables_cached": cached, f"{key}tables_builder": builder.name,
                    f"{key}table_build_seconds": tables.seconds}


def multiple_tables_for(params: dict, tables: Tables, progress=None) -> tuple[Tables, dict]:
    """The tables the per-sun sky reads orders 2..N from: ``tables`` (the day tables,
    prepare's state) or, for a sun below TWILIGHT_TABLES_DEG, the twilight tables from the
    loader prepare attached (same builder; loaded or built once, then kept on the state),
    else loaded or built by numpy. The info says what that cost (a one-time build)."""
    if not uses_twilight_tables(params):
        return tables, {}
    if tables.twilight is None:
        tables.twilight = _twilight_loader(params, None)
    return tables.twilight(progress)


def _twilight_loader(params: dict, builder: TableBuilder | None):
    kept = {}

    def load(progress=None):
        if "tables" not in kept:
            t, info = tables_for(params, builder, progress, twilight=True)
            kept["tables"] = t
            return t, info
        return kept["tables"], {"twilight_tables_cached": True}

    return load


def prepare(scene, params: dict, progress=None, builder: TableBuilder | None = None):
    """(state, info): the tables of the atmosphere the parameters describe (they depend on
    TABLE_PARAMETERS only), and how they were had (cache hit, builder, build seconds). The
    state carries a loader of the twilight tables of the same atmosphere and builder, which
    a sun below TWILIGHT_TABLES_DEG calls once (multiple_tables_for)."""
    tables, info = tables_for(params, builder, progress)
    tables.twilight = _twilight_loader(params, builder)
    return tables, info


def render(scene, params: dict, progress=None, state=None, grid=None):
    """Equirectangular (H, W, 4) sky texture in W/(m^2 sr) per channel (linear Rec.709).
    ``state`` is ``prepare``'s (tables, info) for these parameters; ``grid`` the per-sun
    grid's evaluator (sun_sky.sky_grid's signature: numpy by default, the GPU family's)."""
    tables = state if state is not None else prepare(scene, params)[0]
    _, info = multiple_tables_for(params, tables, progress)  # the twilight tables' one-time cost, if any
    atm = atmosphere_from_params(params).spectral(tables.wavelengths)
    L = spectral_sky(params, tables, grid)
    rgb = spectrum_to_rgb(tables.wavelengths, L) * float(params["exposure"])
    if progress:
        progress(1.0)
    bad = ~np.isfinite(rgb) | (rgb < 0)
    info["negative_clamped"] = int(bad.sum())
    info["sun_irradiance_rgb"] = sun_irradiance_from_tables(params, tables).tolist()
    if float(params["altitude"]) > atm.top - atm.bottom:  # handled exactly: not a range warning
        info["note"] = "the viewer is above the atmosphere; rays start at its top boundary"
    return sky_common.rgba(np.where(bad, 0.0, rgb)), info


def spectral_sky(params: dict, tables: Tables, grid=None) -> np.ndarray:
    """The equirectangular texture's spectral radiance (H, W, n) in W/(m^2 sr nm) at the
    tables' wavelengths, the sun's disc included when asked (before the exposure)."""
    w, h = sky_common.texture_size(params)
    atm = atmosphere_from_params(params).spectral(tables.wavelengths)
    sun = sky_common.sun_direction(params["sun_elevation"], params["sun_rotation"])
    dirs = sky_common.equirect_directions(w, h)
    L = spectral_radiance(params, tables, dirs, sun, grid)
    if params["sun_disc"]:
        L = L + sun_disc_radiance(atm, tables, float(params["altitude"]), dirs, sun)
    return L


def spectral_texture(params: dict, tables: Tables, wavelengths_nm) -> np.ndarray:
    """Spectral radiance (H, W, k) in W/(m^2 sr nm), times the exposure, at the requested
    wavelengths: linear interpolation between the tables' wavelengths (the radiance is
    computed at those; a wavelength outside their span is refused)."""
    wl = np.asarray(tables.wavelengths, float)
    want = np.asarray(wavelengths_nm, float)
    lo, hi = float(wl.min()), float(wl.max())
    bad = [f"{x:g}" for x in want if not (np.isfinite(x) and lo - 1e-9 <= x <= hi + 1e-9)]
    if bad:
        raise InputError(f"spectral wavelengths {', '.join(bad)} nm are outside the tables' {lo:.1f}..{hi:.1f} nm "
                         f"({len(wl)} wavelengths)")
    order = np.argsort(wl)
    L = spectral_sky(params, tables)[..., order]
    W = np.stack([np.interp(want, wl[order], np.eye(len(wl))[i]) for i in range(len(wl))])  # (n, k)
    return (L @ W) * float(params["exposure"])


def spectral_radiance(params: dict, tables: Tables, dirs, sun, grid=None) -> np.ndarray:
    """Spectral radiance (H, W, n) of the sky without the sun's disc along ``dirs`` (H, W, 3),
    whose rows share a zenith angle (an equirectangular texture's rows). ``evaluation``
    per_sun (default): single scattering integrated for this sun, multiple scattering from
    the tables (core/sky/sun_sky.py); ``tables``: everything read from the 4D tables
    (bruneton.view_radiance), as before issue 20. A viewer above the atmosphere always
    reads the tables (its rays start at the top boundary). ``grid``: who computes the
    per-sun grid (sun_sky.sky_grid's signature; numpy by default); it is computed once for
    all rows, and the pixels are assembled from it 64 rows at a time."""
    atm = atmosphere_from_params(params).spectral(tables.wavelengths)
    alt = float(params["altitude"])
    h = dirs.shape[0]
    if params["evaluation"] == "per_sun" and alt < atm.top - atm.bottom:
        mult = multiple_only(multiple_tables_for(params, tables)[0])
        S_R, S_M, L_mult = (grid or sky_grid)(atm, tables, alt, dirs[:, 0, 2], sun, mult_tables=mult)
        return np.concatenate([assemble(atm, S_R[i:i + 64], S_M[i:i + 64], L_mult[i:i + 64], dirs[i:i + 64], sun)
                               for i in range(0, h, 64)])
    return np.concatenate([view_radiance(atm, tables, alt, dirs[i:i + 64], sun) for i in range(0, h, 64)])


def sun_irradiance_from_tables(params: dict, tables: Tables) -> np.ndarray:
    """The sun's irradiance (W/m^2 per channel) on a surface facing it at the viewer."""
    atm = atmosphere_from_params(params).spectral(tables.wavelengths)
    r = atm.bottom + min(float(params["altitude"]), atm.top - atm.bottom)
    sun = sky_common.sun_direction(params["sun_elevation"], params["sun_rotation"])
    T = get_transmittance_to_sun(atm, tables.transmittance, np.array([r]), np.array([sun[2]]), tables.sizes)[0]
    return np.maximum(spectrum_to_rgb(tables.wavelengths, atm.solar_irradiance * T), 0.0) * float(params["exposure"])


def _stability() -> list[StabilityCase]:
    cases = []
    base = {"width": 32, "tables": "reduced"}
    for e in (-25.0, -18.0, -12.0, -6.0, 0.0, 2.0, 5.0, 30.0, 90.0):
        cases.append(StabilityCase(f"elevation={e:g}deg", None, dict(base, sun_elevation=math.radians(e)),
                                   inside_range=e >= DEEP_TWILIGHT_DEG))
    cases.append(StabilityCase("elevation=2deg, evaluation=tables", None,
                               dict(base, sun_elevation=math.radians(2.0), evaluation="tables"), inside_range=False))
    for alt in (0.0, 10e3, 50e3, 100e3):
        cases.append(StabilityCase(f"altitude={alt / 1000:g}km", None, dict(base, altitude=alt), inside_range=True))
    for o in (1, 2, 4, 10, 20):
        cases.append(StabilityCase(f"orders={o}", None, dict(base, orders=o), inside_range=True))
    for dens, orders in ((1.0, 4), (30.0, 4), (300.0, 4), (300.0, 20)):
        tau = vertical_optical_depth_440(atmosphere_from_params(dict(METHOD_DEFAULTS, aerosol_density=dens)))
        cases.append(StabilityCase(f"aerosol_density={dens:g}, orders={orders}", None,
                                   dict(base, aerosol_density=dens, orders=orders),
                                   inside_range=tau <= THICK_OPTICAL_DEPTH or orders >= 20))
    return cases


# Medium tables by default: full-size 15-wavelength tables take about 23 minutes to build on
# a software GPU (medium: about a minute) for a sky within ~2% of the brute-force reference.
#: The parameters the tables depend on (the rest only read them).
TABLE_PARAMETERS = (
    Param("wavelengths", 15, "wavelengths the tables hold (3: RGB-like, 15: spectral)", choices=(3, 15), cost=+1),
    Param("orders", 4, "scattering orders summed into the tables", min=1, max=50, cost=+1),
    Param("tables", "medium", "table sizes (built once per atmosphere, then cached on disk)",
          choices=("reduced", "medium", "full"), cost=+1),
    Param("air_density", 1.0, "Rayleigh scattering as a multiple of Earth's", min=0.0, max=1000.0),
    Param("aerosol_density", 1.0, "aerosol (Mie) density as a multiple of Earth's", min=0.0, max=1000.0),
    Param("ozone_density", 1.0, "ozone as a multiple of Earth's", min=0.0, max=1000.0),
    Param("ground_albedo", 0.1, "Lambertian albedo of the ground", min=0.0, max=1.0),
    Param("cache", True, "keep the tables on disk (in the project's cache folder)"),
)

METHOD_PARAMETERS = (
    sky_common.SUN_ELEVATION,
    sky_common.SUN_ROTATION,
    Param("altitude", 0.0, "viewer altitude above the ground", unit="m", min=0.0, max=1e6),
    sky_common.WIDTH,
    sky_common.HEIGHT,
    *TABLE_PARAMETERS,
    Param("evaluation", "per_sun", "per_sun: single scattering integrated for this sun (accurate at sunset and "
          "twilight), multiple from the tables; tables: all from the 4D tables", choices=("per_sun", "tables")),
    Param("sun_disc", False, "draw the sun's limb-darkened disc (solar spectrum times the transmittance)"),
    sky_common.EXPOSURE,
)
METHOD_DEFAULTS = {p.name: p.default for p in METHOD_PARAMETERS}

METHOD = MethodSpec(
    name="precomputed",
    summary="Bruneton 2017 precomputed scattering, multiple orders, W/(m^2 sr)",
    render=render,
    parameters=METHOD_PARAMETERS,
    check=check,
    role="sky",
    kind="sky",
    prepare=prepare,
    state_params=tuple(p.name for p in TABLE_PARAMETERS),
    gpu_tolerance=5e-3,
    sweep=({"tables": "reduced", "wavelengths": 3, "orders": 2, "width": 256},
           {"tables": "medium", "wavelengths": 3, "orders": 4, "width": 512},
           {"tables": "full", "wavelengths": 3, "orders": 4, "width": 1024},
           {"tables": "full", "wavelengths": 15, "orders": 4, "width": 1024}),
    stability=_stability,
)
