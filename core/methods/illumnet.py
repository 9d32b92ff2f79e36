"""``illumnet``: multiple scattering by illumination networks (Szirmay-Kalos, Sbert,
Umenhoffer 2005; methods.md section 10).

1. Particles (core/numerics/particle_fit.py): the media as about ``particles`` Gaussian
   particles on a cubic lattice reproducing the grid's optical depth (``source=grid``), or
   one per sprite of Wang clouds filling the media's boxes (``source=wang``: core/methods/
   wang.py's placement, ``particles`` sprites per box up to 400, opacity ``wang_opacity``).
2. The network (core/numerics/illumination_network.py): ``directions`` Fibonacci directions,
   for each particle and direction the next visible particle along a line bundle; built
   once per medium and cached by the media's hash and the network's parameters (a light
   change reuses it; ``NETWORK_CACHE`` keeps the last few).
3. Per light change: the irradiance S_i of every light at every particle (a sun: the
   transmittance through the particles along a bundle in the sun's direction; a point or
   spot light: a ``light_steps`` midpoint march of the grid's optical depth from the
   particle to the light, the distance clamped at the particle's radius), then the
   iteration (``transport``: "sweep" solves each line exactly per iteration by pointer
   jumping, "hop" is the paper's one-neighbour Jacobi step) until the relative change over
   4 iterations is under ``tolerance`` or ``iterations`` ran. With ``warm_start`` it starts
   from the last solution of the same network (the frame-to-frame carry-over of the paper:
   a moved light converges from the old light's solution); ``extrapolate`` jumps to the
   geometric limit once two block changes shrink alike; the GPU family iterates where one
   timed iteration says it is faster (``iteration_device=auto``; numpy's BLAS on llvmpipe).
   The phase matrix is HG of the g' whose normalised matrix keeps the medium's mean cosine
   (``phase_fit=mean_cosine``; the plain HG of g keeps 0.94 of g = 0.8 at 16 directions).
4. Drawing: each particle a camera-facing billboard of half-size R carrying its Gaussian
   (the ``GAUSSIAN`` sprite, alpha = 1 - exp(-o_k sprite)), emitting the source function
   toward the camera: the single-scattered part exactly (HG of the angle between the
   light's travel direction and the view), the multiply scattered part albedo sum_d'
   P(d', d) I(i, d') dw interpolated at the direction toward the camera between the 4
   nearest network directions (illumination_network.interpolation_weights); sorted back
   to front over the backdrop (core/numerics/billboards.py, the billboard pass on the GPU).
   With ``self_shadow`` each particle carries the mean light over its lines rather than the
   light at its entry: the direct light times f = a / tau, and the scattered light the mean
   radiance f I + (1 - f) J of a slab with its own source J (``inside_radiance``).

Not modelled: opaque meshes in the transport (they are drawn behind, lit without shadows),
the world's light on the medium, emission.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import replace

import numpy as np

from ..numerics import billboards as splatting
from ..numerics import illumination_network as nw
from ..numerics import particle_fit
from ..numerics.marching import light_segment, optical_depth
from ..numerics.phase import henyey_greenstein
from .contract import MethodSpec, Param, StabilityCase

#: the particle sprite: the Gaussian exp(-r^2 CUT^2 / 2) inside the unit disc of the quad
_C = (np.arange(32) + 0.5) / 32 * 2.0 - 1.0
_R2 = _C[None, :] ** 2 + _C[:, None] ** 2
GAUSSIAN = splatting.single_sprite(np.where(_R2 < 1.0, np.exp(-0.5 * particle_fit.CUT**2 * _R2), 0.0))
#: networks kept (by media hash and network parameters)
NETWORK_CACHE_SIZE = 4
NETWORK_CACHE: OrderedDict = OrderedDict()
#: the last solution per network key (the warm start)
LAST_SOLUTION: dict = {}
#: claimed ranges
MIN_DIRECTIONS, MIN_PARTICLES, GPU_MAX_PARTICLES = 16, 100, 20_000
#: a discrete phase matrix keeping a mean cosine further than this from g is under-resolved
G_TOLERANCE = 0.15
#: the error (over the path tracer's noise) a claimed case is within (method-done.md item 4);
#: no scattering case measured is (tools/illumnet_stability.py, docs/illumnet/stability_errors.md:
#: 9-48% on cloud, 31-38% on a box of optical depth 5), so check() warns on every scattering medium
CLAIMED_ERROR = 0.05

NETWORK_PARAMS = ("particles", "directions", "seed", "source", "wang_opacity", "phase_fit")


def media_key(scene) -> str:
    """The media's hash (lights, meshes and camera left out)."""
    return replace(scene, lights=(), meshes=()).fingerprint(camera=False)


def make_particles(scene, params) -> particle_fit.Particles:
    if params["source"] == "wang":
        from . import wang

        count = int(np.clip(params["particles"], 5, 400))
        clouds = [wang.fill(lo, hi, count, int(params["seed"]) + 7919 * k)
                  for k, (lo, hi) in enumerate(wang.cloud_boxes(scene))]
        sig_s = sum(np.asarray(m.sigma_s) for m in scene.media)
        sig_t = sum(np.asarray(m.sigma_t) for m in scene.media)
        albedo = np.where(sig_t > 0, sig_s / np.maximum(sig_t, 1e-30), 0.0)
        return particle_fit.from_wang(clouds, float(params["wang_opacity"]), albedo,
                                      particle_fit.scattering_g(scene))
    return particle_fit.from_grid(scene, int(params["particles"]))


def line_depth(parts) -> float:
    """The 95th percentile of the particles' line optical depth m / h^2 = sigma_t h (0: none)."""
    if len(parts) == 0 or parts.spacing <= 0:
        return 0.0
    return float(np.percentile(np.asarray(parts.mass, float) / parts.spacing**2, 95))


def network(scene, params):
    """(particles, network, key, seconds to build (0 when cached))."""
    key = (media_key(scene), *(params[k] for k in NETWORK_PARAMS))
    hit = NETWORK_CACHE.get(key)
    if hit is not None:
        NETWORK_CACHE.move_to_end(key)
        return hit[0], hit[1], key, 0.0
    start = time.perf_counter()
    parts = make_particles(scene, params)
    net = nw.build(parts, int(params["directions"]), int(params["seed"]), params["phase_fit"])
    seconds = time.perf_counter() - start
    NETWORK_CACHE[key] = (parts, net)
    while len(NETWORK_CACHE) > NETWORK_CACHE_SIZE:
        NETWORK_CACHE.popitem(last=False)
    return parts, net, key, seconds


def light_terms(scene, parts, net, params):
    """[(travel directions (N, 3) or (1, 3), irradiance S (N, 3)), ...] per light."""
    out = []
    # a march gives the light at the particle's centre, about its mean over the particle; the
    # network takes the light at the particle's entry (what a = 1 - exp(-tau) intercepts), so the
    # march's value enters as centre / f (f = a / tau the entry-to-mean factor, source_mean)
    f = source_mean(parts, net, bool(params["self_shadow"]))
    for k, light in enumerate(scene.lights):
        if light.kind == "sun" and params["light_transmittance"] == "bundle":
            t = nw.sun_transmittance(parts, net, light.direction, int(params["seed"]) + k)
            out.append((np.asarray(light.direction, float)[None], t[:, None] * np.asarray(light.irradiance, float)))
            continue
        to_light, dist, e, ta, tb = light_segment(scene, parts.position, light)
        tau = optical_depth(scene.extinction, parts.position, to_light, ta, np.maximum(tb, ta),
                            int(params["light_steps"]))
        clamp = np.minimum(1.0, (np.where(np.isfinite(dist), dist, np.inf) / np.maximum(parts.radius, 1e-12)) ** 2)
        travel = np.asarray(light.direction, float)[None] if light.kind == "sun" else -to_light
        out.append((travel, e * (clamp / f)[:, None] * np.exp(-tau)))
    return out


def solve_state(scene, params, stepper_for=None):
    """The prepared state and its info: particles, network, direct light and the solution.
    ``stepper_for(net, albedo, q_direct, jumps)`` gives the GPU's block stepper (None: numpy)."""
    parts, net, key, build_seconds = network(scene, params)
    t0 = time.perf_counter()
    terms = light_terms(scene, parts, net, params)
    q_direct, s_total = nw.direct_source(net, parts, terms)
    t1 = time.perf_counter()
    jumps = net.sweep_jumps if params["transport"] == "sweep" else 0
    start = LAST_SOLUTION.get(key) if params["warm_start"] else None
    stepper, device, trial = None, "cpu", None  # numpy unless the GPU family passes its stepper
    known = DEVICE_CHOICE.get(key + (jumps,)) if params["iteration_device"] == "auto" else None
    if stepper_for is not None and params["iteration_device"] != "cpu" and (known is None or known[0] == "gpu"):
        stepper = stepper_for(net, parts.albedo, q_direct, jumps)
        device = "gpu"
        if params["iteration_device"] == "auto":
            device, trial = faster_device(key + (jumps,), net, parts.albedo, q_direct, jumps, stepper)
            stepper = stepper if device == "gpu" else None
    sol = nw.iterate(net, parts.albedo, q_direct, int(params["iterations"]), float(params["tolerance"]), jumps,
                     start=start, stepper=stepper, extrapolate=bool(params["extrapolate"]))
    t2 = time.perf_counter()
    LAST_SOLUTION[key] = sol.I
    bal = nw.energy(net, parts, sol.I, q_direct, s_total)
    inj = float(np.sum(bal["injected"]))
    info = {"particles": len(parts), "directions": net.d, "network_seconds": build_seconds,
            "network_cached": build_seconds == 0.0, "direct_seconds": t1 - t0, "iterate_seconds": t2 - t1,
            "iterations": sol.iterations, "extrapolations": sum(1 for h in sol.history if len(h) == 3),
            "change": sol.change, "converged": sol.change < float(params["tolerance"]),
            "warm_start": start is not None, "jumps": jumps, "g": net.g,
            "g_effective": nw.effective_g(net.directions, net.P), "g_matrix": net.g_matrix, "longest_line": net.longest_line,
            "iteration_device": device, "device_trial": trial or (known[1] if known else None),
            "energy_residual": (inj - float(np.sum(bal["absorbed"] + bal["escaped"]))) / inj if inj > 0 else 0.0}
    state = {"particles": parts, "network": net, "terms": terms, "I": sol.I, "self_shadow": bool(params["self_shadow"])}
    return state, info


#: the faster iteration device per network (key + jumps): (device, trial seconds per iteration)
DEVICE_CHOICE: dict = {}


def faster_device(key, net, albedo, q_direct, jumps, gpu_stepper):
    """("gpu" or "cpu", {"gpu": s, "cpu": s} per iteration) for this network size: one timed
    iteration on each (the GPU's after one untimed, which uploads its textures and compiles),
    measured once per network and kept in DEVICE_CHOICE (iteration_device=auto)."""
    hit = DEVICE_CHOICE.get(key)
    if hit is not None:
        return hit
    x = np.zeros((net.n, net.d, 3))
    gpu_stepper(x, 1)
    t = time.perf_counter()
    gpu_stepper(x, 1)
    g = time.perf_counter() - t
    t = time.perf_counter()
    nw.step(net, albedo, x, q_direct, jumps)
    c = time.perf_counter() - t
    DEVICE_CHOICE[key] = ("gpu" if g < c else "cpu", {"gpu": g, "cpu": c})
    return DEVICE_CHOICE[key]


def prepare(scene, params, progress=None):
    return solve_state(scene, params)


def particle_colours(scene, state) -> np.ndarray:
    """(N, 3) source function toward the scene's camera (module docstring, item 4)."""
    parts, net, I = state["particles"], state["network"], state["I"]
    if len(parts) == 0:
        return np.zeros((0, 3))
    toward = scene.camera.position - parts.position
    toward /= np.maximum(np.linalg.norm(toward, axis=-1, keepdims=True), 1e-12)
    inside = bool(state.get("self_shadow", False))
    f = source_mean(parts, net, inside)[:, None]
    j = np.zeros((len(parts), 3))
    for travel, s in state["terms"]:
        j += s * henyey_greenstein(np.sum(np.broadcast_to(travel, toward.shape) * toward, axis=-1), net.g)[:, None]
    j *= f
    if state.get("single_only", False):  # the single-scattered part alone (tools/illumnet_accuracy.py)
        return parts.albedo * j
    mean_i = inside_radiance(parts, net, I, state["terms"], f) if inside else I
    ms = np.matmul(np.ascontiguousarray(mean_i.transpose(0, 2, 1)), net.P * net.dw).transpose(0, 2, 1)  # (N, D, 3)
    idx, w = nw.interpolation_weights(net.directions, toward)
    j += np.einsum("nk,nkc->nc", w, np.take_along_axis(ms, idx[:, :, None], axis=1))
    return parts.albedo * j


def source_mean(parts, net, on: bool) -> np.ndarray:
    """(N,) f = a / tau, the mean over a particle's line of light entering it and attenuated
    by it (tau = m / A its line optical depth; 1 when off or tau = 0)."""
    tau = np.asarray(parts.mass, float) / net.area
    if not on:
        return np.ones(len(tau))
    return np.where(tau > 1e-9, net.a / np.maximum(tau, 1e-12), 1.0)


def inside_radiance(parts, net, I, terms, f) -> np.ndarray:
    """(N, D, 3) the mean radiance over each particle's lines (``self_shadow``): what enters,
    attenuated (f I), plus what the particle scatters itself ((1 - f) J): a uniform slab of
    line optical depth tau with source J has mean radiance f I + (1 - f) J along a line. J,
    the particle's source on the network directions, solves J = albedo (K (f I + (1 - f) J)
    + f S w) per particle (K the phase matrix times dw, S w the direct light's column), by
    K's eigenvectors: J = b (1 - c K)^-1, b = albedo f (I K + S w), c = albedo (1 - f)."""
    kmat = net.P * net.dw
    sw = np.zeros(I.shape)
    g_m = net.g if math.isnan(net.g_matrix) else net.g_matrix
    for travel, s in terms:
        col = nw.phase_column(net.directions, travel, g_m)
        sw += np.broadcast_to(col, (net.n, net.d))[:, :, None] * s[:, None, :]
    alb = parts.albedo[:, None, :]
    b = alb * f[:, :, None] * (np.matmul(I.transpose(0, 2, 1), kmat).transpose(0, 2, 1) + sw)
    c = (parts.albedo * (1.0 - f))[:, None, :]  # (N, 1, 3)
    lam, vec = np.linalg.eig(kmat)
    inv = np.linalg.inv(vec)
    bt = np.matmul(b.transpose(0, 2, 1).astype(complex), vec)  # (N, 3, D) in K's eigenbasis
    bt /= 1.0 - c.transpose(0, 2, 1) * lam[None, None, :]
    J = np.real(np.matmul(bt, inv)).transpose(0, 2, 1)
    return f[:, :, None] * I + (1.0 - f[:, :, None]) * J


def billboards_for_view(scene, state) -> splatting.Billboards:
    parts = state["particles"]
    return splatting.Billboards.facing(scene.camera, parts.position, parts.radius, particle_colours(scene, state),
                                       parts.opacity, 0)


DRAW = {"soft": "none", "scale": 1.0, "power": 2.0, "alpha_mode": "optical_depth"}


def render(scene, params, progress=None, state=None):
    from .billboards import backdrop

    if state is None:
        state = prepare(scene, params)[0]
    bb = billboards_for_view(scene, state)
    depth, behind = backdrop(scene)
    premult = splatting.splat(scene.camera, bb, GAUSSIAN, depth, progress=progress, **DRAW)
    return splatting.composite(premult, behind), {"billboards": len(bb)}


def check(scene, params):
    warnings = []
    if scene.meshes:
        warnings.append(f"illumnet leaves opaque meshes out of the light transport ({len(scene.meshes)} mesh(es): "
                        "no shadows on or from them)")
    if np.any(scene.background > 0):
        warnings.append("illumnet ignores the world's light on the medium (it is only seen behind it)")
    d, n = int(params["directions"]), int(params["particles"])
    if d < MIN_DIRECTIONS:
        warnings.append(f"illumnet.directions={d}: under {MIN_DIRECTIONS} directions the multiple scattering "
                        "shows ray effects (streaks along the directions)")
    if params["source"] == "grid" and n < MIN_PARTICLES:
        warnings.append(f"illumnet.particles={n}: under {MIN_PARTICLES} particles the medium is not resolved")
    g = particle_fit.scattering_g(scene)
    dirs = nw.fibonacci_directions(d)
    g_m = nw.matched_g(dirs, g) if params["phase_fit"] == "mean_cosine" else g
    g_d = nw.effective_g(dirs, nw.phase_matrix(dirs, g_m))
    if abs(g_d - g) > G_TOLERANCE:
        warnings.append(f"illumnet: {d} directions resolve HG g={g:.2f} as a discrete phase matrix with mean "
                        f"cosine {g_d:.2f} (claimed within {G_TOLERANCE}); phase_fit=mean_cosine or more "
                        "directions keep g")
    if len({round(float(m.g), 6) for m in scene.media}) > 1:
        warnings.append(f"illumnet uses one phase function for all media: HG g={g:.2f} (the scattering-weighted mean)")
    if not scene.lights:
        warnings.append("illumnet: the scene has no lights: the medium is dark")
    if any(float(np.max(m.sigma_s)) > 0 for m in scene.media):
        warnings.append(f"illumnet is not claimed within {CLAIMED_ERROR:.0%} of the path tracer on a scattering medium "
                        "(measured 9-48% on cloud and 31-38% on a box of optical depth 5, docs/illumnet/stability_errors.md: "
                        "the particles smooth the medium's edges and density)")
    return warnings


def _stability():
    from ..model import builtin_scenes
    from ..model.lights import PointLight
    from ..model.media import BoxDensity, Medium
    from ..model.scene import Scene

    cases = []
    cloud = builtin_scenes.build("cloud", 16, 16)
    base = {"particles": 1000, "directions": 64}
    # the cloud's g = 0.8 is resolved from about 64 directions; fewer keep less of it
    for d in (6, 16, 64, 128, 256):
        cases.append(StabilityCase(f"cloud, directions={d}", cloud, {**base, "directions": d, "particles": 500,
                                                                     "warm_start": False}, False))
    for n in (100, 1000, 20_000, 50_000):
        cases.append(StabilityCase(f"cloud, particles={n}", cloud,
                                   {**base, "particles": n, "directions": 64 if n <= 20_000 else 16,
                                    "iterations": 16}, False))
    small = builtin_scenes.build("smoke", 16, 16)
    lo, hi = np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0])
    for a in (0.0, 0.5, 0.99, 1.0):  # optical depth 5 across a 1 m box, g 0.3
        med = Medium(BoxDensity(lo, hi), sigma_s=5.0 * a, sigma_a=5.0 * (1 - a), g=0.3)
        sc = Scene(small.camera, small.lights, (med,), name=f"box albedo {a}")
        cases.append(StabilityCase(f"box albedo={a:g}", sc, {"particles": 500, "directions": 32}, a == 0.0))
    lo, hi = cloud.bounds()
    inside = Scene(cloud.camera, (PointLight(0.5 * (lo + hi), (5.0, 5.0, 5.0)),), cloud.media,
                   name="point light inside the cloud")
    cases.append(StabilityCase("point light inside the cloud", inside, base, False))
    cases.append(StabilityCase("Wang particles in the cloud's box", cloud, {"source": "wang", "particles": 200}, False))
    return cases


METHOD = MethodSpec(
    name="illumnet",
    summary="Multiple scattering: illumination networks over the medium as particles, drawn as billboards",
    render=render,
    previewable=True,  # a view change redraws the billboards only: 0.15 s at 160x90 (the first frame solves)
    prepare=prepare,
    parameters=(
        Param("particles", 2000, "particles the medium is made of (about; Wang source: sprites per box, 5-400)",
              min=1, max=50_000, cost=+1),
        Param("directions", 64, "network directions (Fibonacci sphere)", min=1, max=256, cost=+1),
        Param("iterations", 200, "most iterations per light change", min=1, max=100_000, cost=+1),
        Param("tolerance", 1e-3, "stop when the relative change over 4 iterations is under this", min=0.0, max=1.0,
              cost=-1),
        Param("transport", "hop", "per iteration: hop (one neighbour, the paper's Jacobi) or sweep (each line "
              "solved by pointer jumping: fewer iterations, each log2(line) passes dearer)", choices=("hop", "sweep")),
        Param("warm_start", True, "start from the last solution of the same network (carried over frames)"),
        Param("light_steps", 64, "samples of the grid's optical depth from a particle toward a light (a sun too "
              "with light_transmittance=march)", min=1, max=4096, cost=+1),
        Param("light_transmittance", "bundle", "a sun's light at the particles: march (the grid's optical depth "
              "from each particle's centre) or bundle (the particles before it on a line bundle along the sun)",
              choices=("march", "bundle")),
        Param("seed", 0, "seed of the line bundles' turns and offsets (and Wang's placement)", min=0, max=2**31 - 1),
        Param("source", "grid", "particles from the density grid or as Wang sprites filling the media's boxes",
              choices=("grid", "wang")),
        Param("wang_opacity", 0.6, "centre opacity of a Wang sprite (source=wang)", min=0.0, max=0.99),
        Param("extrapolate", True, "jump to the geometric limit of the iteration when two successive block "
              "changes shrink by the same ratio (Lyusternik's extrapolation)"),
        Param("iteration_device", "auto", "where the GPU family iterates: gpu, cpu (numpy) or auto (the faster "
              "of one timed iteration each, measured once per network size)", choices=("auto", "gpu", "cpu")),
        Param("self_shadow", True, "draw each particle's direct light as its mean over the particle's line "
              "(a / tau) instead of its value at the particle's entry"),
        Param("phase_fit", "mean_cosine", "the discrete phase matrix: HG of the medium's g (none) or of the g' whose "
              "normalised matrix keeps the mean cosine g (mean_cosine)", choices=("none", "mean_cosine")),
    ),
    state_params=("particles", "directions", "iterations", "tolerance", "transport", "warm_start", "light_steps",
                  "seed", "source", "wang_opacity", "phase_fit", "self_shadow", "iteration_device",
                  "extrapolate", "light_transmittance"),
    check=check,
    role="multiple",
    reference="reference",
    sweep=tuple({"particles": n, "directions": 16} for n in (500, 2000, 8000, 20_000)),
    stability=_stability,
    gpu_tolerance=0.01,
)
