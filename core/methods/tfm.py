"""``tfm``: transmittance function mapping (Delalandre, Gautron, Marvie, Francois 2011;
methods.md, 8), times an opaque shadow map.

Per light texel (texel-centre ray, ``tfm_size`` texels per side, the sun's or spot's
projection of core/numerics/shadow_maps.py) the medium's transmittance between the texel's near
and far medium depth d_near, d_far (tightened to where the extinction, sampled at
``samples`` depths over the media's depth range, is non-zero, one sample of margin) is
stored as the first K = 16 coefficients of a cosine series in s = (d - d_near) /
(d_far - d_near), basis phi_0 = 1, phi_k = sqrt(2) cos(pi k s):

- projection "transmittance": c_k = integral_0^1 T(s) phi_k(s) ds, T(s) = sum w_k c_k phi_k;
- projection "extinction" (Fourier opacity mapping, Jansen and Bavoil 2010): c_k of the
  extinction per unit s, kappa L (L = d_far - d_near), integrated in closed form,
  tau(s) = w_0 c_0 s + sum_{k>=1} w_k c_k sqrt(2) sin(pi k s) / (pi k), T = exp(-tau).

The integrals are midpoint sums over ``samples`` points; T at them is the midpoint
optical depth of the sampled kappa (channel mean of sigma_t). Windows w_k: "none" (1),
"hann" (0.5 (1 + cos(pi k / K))), "lanczos" (sinc(k / K)), "fejer" (1 - k / K). Every
reconstruction is clamped to [0, 1]; before d_near T = 1, beyond d_far T(1). The Fejer
kernel is non-negative, so with the extinction projection the reconstructed kappa is >= 0
and T never increases with depth (exactly, for the midpoint sums are a non-negative
measure); the other combinations can ring upward (measured, tests/test_tfm.py, and
``projection_errors``). The default is the measured best, extinction with no window
(smoke_occluded 32x32: 0.45% relative RMSE against single_reference; Fejer 1.4%, Hann
0.59%, Lanczos 0.52%; the transmittance projection 0.45-2.5%; cloud 1.0% against 5.7-16%
windowed); check() warns where it rings (a thin dense layer).

The light reaching a camera sample: E V T_tfm, V the opaque shadow map (``map_size``,
``bias``, ``pcf`` as in core/methods/shadowmap.py), T_tfm the reconstruction at the sample's light
depth in the texel holding it (or bilinear over the four nearest, ``bilinear``). Point
lights: marched, unshadowed (warned). gpu_shaders/tfm.py: the shadow map rasterised, the
coefficients in 4 RGBA32F layers plus a fifth with (d_near, d_far), shadowmap.glsl's march.
"""

from __future__ import annotations

import time

import numpy as np

from ..numerics import shadow_maps
from ..numerics.transmittance_functions import (  # noqa: F401 (re-exported: the method's maps)
    PROJECTIONS,
    WINDOWS,
    K,
    TransmittanceMap,
    basis,
    build_map,
    lookup,
    projection_errors,
    reconstruct,
    window,
)
from .contract import MethodSpec, Param, StabilityCase
from .raymarch import MARCH_PARAMETERS
from .shadowmap import (
    BIAS,
    MAP_SIZE,
    PCF,
    STEPPING_PARAM,
    march_image,
    medium_transmittance,
    point_light_sampling_warnings,
)

MIN_CLAIMED_SIZE = 16
PARAMETERS = (
    *MARCH_PARAMETERS[:2],
    MAP_SIZE,
    BIAS,
    PCF,
    Param("tfm_size", 128, "transmittance-function map texels per side", min=4, max=1024, cost=+1),
    Param("samples", 256, "extinction samples along each texel's light ray", min=8, max=4096, cost=+1),
    Param("projection", "extinction", "what the 16 cosine coefficients hold: the transmittance, or the extinction "
          "(integrated to the optical depth and exponentiated)", choices=PROJECTIONS),
    Param("window", "none", "window on the coefficients against ringing (fejer: monotone with extinction)",
          choices=WINDOWS),
    Param("bilinear", True, "interpolate between the four nearest texels"),
    STEPPING_PARAM,
    *MARCH_PARAMETERS[2:],
)
#: the parameters the maps depend on
MAP_KEYS = ("map_size", "tfm_size", "samples")


# --------------------------------------------------------------------------- method


def prepare(scene, params, progress=None):
    """(per light (LightProjection of the opaque map, its depth map, TransmittanceMap) or
    None for a point light; info): the maps do not depend on the camera."""
    t = time.perf_counter()
    opaque = shadow_maps.build(scene, int(params["map_size"]))
    maps = [None if lp is None else (lp, depth, build_map(scene, lp, int(params["tfm_size"]), int(params["samples"])))
            for lp, depth in zip(opaque.projections, opaque.maps)]
    return maps, {"map_seconds": round(time.perf_counter() - t, 6)}


def render(scene, params, progress=None, state=None):
    maps = state if state is not None else prepare(scene, params)[0]
    win = window(params["window"])
    from ..numerics.marching import light_segment

    def arrival(k, x, off, normal):
        to_light, _, e, ta, tb = light_segment(scene, x, scene.lights[k])
        if maps[k] is None:
            return to_light, e * medium_transmittance(scene, x, to_light, ta, tb, int(params["light_steps"]), off)
        lp, depth, tm = maps[k]
        q = x if normal is None else x + normal * lp.bias_metres(1.0, x)[:, None]
        v = shadow_maps.lookup(depth, lp, q, float(params["bias"]), int(params["pcf"]))
        t = lookup(tm, x, params["projection"], win, bool(params["bilinear"]))
        return to_light, e * (v * t)[:, None]

    return march_image(scene, [None if m is None else m[0] for m in maps], arrival, params, progress)


def check(scene, params):
    from ..numerics.marching import resolution_warnings

    warnings = point_light_sampling_warnings(scene, "tfm")
    points = [k for k, light in enumerate(scene.lights) if light.kind == "point"]
    if points:
        warnings.append(f"tfm has no map for point lights (light(s) {', '.join(map(str, points))}): "
                        "their light is marched and not shadowed by meshes")
    chroma = [m.name for m in scene.media if float(m.sigma_t.max() - m.sigma_t.min()) > 1e-6 * float(m.sigma_t.max())]
    if chroma:
        warnings.append(f"tfm stores one transmittance per texel (the channel mean of sigma_t); medium "
                        f"{', '.join(chroma)} has a coloured extinction")
    if not (params["projection"] == "extinction" and params["window"] == "fejer"):
        thin = [m.name for m in scene.media if _thin_dense(scene, m)]
        if thin:
            warnings.append(f"tfm: medium {', '.join(thin)} is a thin dense layer: the {params['projection']} series "
                            f"with the {params['window']} window rings there (transmittance can rise with depth; "
                            "projection=extinction window=fejer is monotone)")
    if int(params["tfm_size"]) < MIN_CLAIMED_SIZE:
        warnings.append(f"tfm_size={params['tfm_size']} is coarse (< {MIN_CLAIMED_SIZE}): the medium's shadow "
                        "edges blur over a texel; expect errors above 5%")
    warnings += resolution_warnings(scene, int(params["steps"]))
    if not scene.lights:
        warnings.append("the scene has no lights: only the attenuated background is drawn")
    return warnings


def _thin_dense(scene, med) -> bool:
    """A homogeneous box thinner than 1/16 of the media's diagonal with optical depth > 2
    across it: 16 cosine terms cannot follow its edge (the stability case that rings)."""
    if not med.homogeneous:
        return False
    lo, hi = scene.bounds()
    size = med.density.hi - med.density.lo
    thick = float(size.min())
    return thick < float(np.linalg.norm(hi - lo)) / 16 and med.density.density * float(med.sigma_t.mean()) * thick > 2


def _stability():
    from ..model import builtin_scenes
    from ..model.media import BoxDensity, Medium
    from ..model.scene import Scene

    smoke = builtin_scenes.build("smoke_occluded", 20, 20)
    cases = [StabilityCase(f"{p}/{w}", smoke, {"projection": p, "window": w, "tfm_size": 32}, True)
             for p in PROJECTIONS for w in ("none", "fejer")]
    # a thin dense layer over the plume, across the sun's rays: optical depth 3 in 5 cm
    layer = Medium(BoxDensity((-1, -1, 1.9), (1, 1, 1.95)), sigma_s=54.0, sigma_a=6.0, g=0.0, name="layer")
    sc = Scene(smoke.camera, smoke.lights, smoke.media + (layer,), smoke.meshes, name="thin layer over smoke")
    cases += [StabilityCase(f"thin dense layer, {p}/{w}", sc, {"projection": p, "window": w, "tfm_size": 32},
                            p == "extinction" and w == "fejer")
              for p, w in (("transmittance", "none"), ("extinction", "none"), ("extinction", "fejer"))]
    cases.append(StabilityCase("tfm_size=4", smoke, {"tfm_size": 4}, False))
    return cases


METHOD = MethodSpec(
    name="tfm",
    summary="Single scattering with transmittance function maps (16 DCT coefficients per light texel) "
            "times an opaque shadow map",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="single",
    reference="single_reference",
    prepare=prepare,
    state_params=MAP_KEYS,
    sweep=tuple({"steps": n, "tfm_size": s, "samples": m, "map_size": o} for n, s, m, o in
                ((32, 32, 64, 256), (64, 64, 128, 512), (128, 128, 256, 1024), (256, 256, 256, 2048))),
    stability=_stability,
)
