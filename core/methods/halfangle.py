"""``halfangle``: half-angle slicing with light propagation (Kniss et al. 2002, 2003; methods.md, 2).

For each sun (one light buffer each, their scattered light summed): with v the camera's
viewing direction and l the unit direction toward the sun, the slices are perpendicular to
(core/numerics/slices.py half_angle_axis)

    h = normalize(v + l)   when v . l >= 0  (eye buffer composited back to front),
    h = normalize(-v + l)  otherwise        (flipped: front to back),

at depths z_k = h . (x - eye) with spacing d, and are processed from the light's side
(largest z first). A light buffer (``light_buffer``^2 texels, orthographic along l over the
media box, RGB: chromatic attenuation) holds the transmittance T_L of the light reaching
the current slice. Each slice is first drawn into the eye buffer reading the light buffer
(bilinear, clamped to the edge), then into the light buffer:

    eye:   D = d / |r . h|,  a = 1 - exp(-sigma_t D),
           s = sum_m dens_m sigma_s,m p_m(r . l) E T_L(x) exp(-sigma_L(x) D_L / 2) (1 - exp(-sigma_t D)) / sigma_t,
           back to front C <- C (1 - a) + s, T <- T (1 - a);  front to back C <- C + T s, T <- T (1 - a)
    light: T_L <- blur(T_L) exp(-sigma_L D_L),  D_L = d / (h . l) = d / cos(theta'/2),

(the factor exp(-sigma_L D_L / 2): the sample sits in the middle of its own slice's slab,
which the light buffer has not attenuated yet), theta' the angle between the two vectors sliced on (v and l, or -v and l after the flip);
r the pixel's ray, x = eye + t r its point on the slice, t = z_k / (r . h). The spacing
correction thus uses the spacing each ray actually crosses (for the central ray of the
view, d / cos(theta'/2)).

The forward-scattering blur (Kniss 2003; ``blur``): light scattered within a cone of half
angle ``blur_angle`` about l is kept in the light buffer rather than removed, spread over
the cone: each light-buffer texel averages 7 bilinear taps of the previous buffer, its own
and 6 on a circle of radius rho / sqrt(2) (the RMS radius of a disc of radius
rho = D_L tan(blur_angle)), and the light-buffer extinction is

    sigma_L = sigma_t - F sigma_s,   F = the HG fraction scattered within the cone
                                       = 1 - (1 - g^2) / (2 g) [(1 + g^2 - 2 g cos c)^(-1/2) - 1 / (1 + g)].

Without the blur, sigma_L = sigma_t (single scattering with the light buffer's shadows).
Behind the medium: the background, or opaque surfaces lit by a light march (slicing's
behind_radiance); slices are clipped by the opaque hit and the near plane.

gpu_shaders/halfangle.py draws the same slices in the same order (eye target with MULTIPLY
and ADD blends, light buffer ping-pong between two RGBA32F targets).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MethodRangeError
from ..model.lights import SunLight
from ..numerics import slices
from ..numerics.marching import report, resolution_warnings
from .contract import MethodSpec, Param, StabilityCase
from .raymarch import step_weight
from .slicing import behind_radiance, forward_axis, near_depth, thin_medium_warning

#: the blur's taps: the texel itself and 6 on a circle, as multiples of rho / sqrt(2)
BLUR_TAPS = np.array([(0.0, 0.0)] + [(np.cos(k * np.pi / 3), np.sin(k * np.pi / 3)) for k in range(6)])

#: fewest slices claimed (stability sweep on smoke at 16 px, no blur: 28.6% from single_reference at 8,
#: 1.4% at 32; at 16, 1.1% at a view-light angle of 20 deg but 5.8% at 90)
MIN_SLICES = 32

PARAMETERS = (
    Param("slices", 128, "number of half-angle slices through the media box", min=1, max=8192, cost=+1),
    Param("light_buffer", 256, "light buffer size (texels per side)", min=8, max=4096, cost=+1),
    Param("blur", True, "forward-scattering blur of the light buffer within a cone (Kniss 2003)"),
    Param("blur_angle", 0.7, "half angle of the forward-scattering cone (0.7 rad = 40 deg)", unit="rad",
          min=0.0, max=float(np.radians(80.0))),
    Param("light_steps", 32, "samples of the light march to opaque surfaces behind the medium", min=1,
          max=100_000, cost=+1),
)


def cone_fraction(g: float, half_angle: float) -> float:
    """F: the fraction of Henyey-Greenstein scattering (asymmetry g) within ``half_angle``
    (rad) of the forward direction (isotropic: (1 - cos c) / 2)."""
    mu = np.cos(half_angle)
    if abs(g) < 1e-6:
        return float(0.5 * (1.0 - mu))
    below = (1.0 - g * g) / (2.0 * g) * ((1.0 + g * g - 2.0 * g * mu) ** -0.5 - 1.0 / (1.0 + g))
    return float(1.0 - below)


@dataclass(frozen=True)
class LightFrame:
    """The light buffer's orthographic frame: l toward the light, (u, w) across it; texel
    (i, j) (row j) centred at (u0 + (i + 1/2) su) u + (w0 + (j + 1/2) sw) w (+ any multiple of l)."""

    l: np.ndarray
    u: np.ndarray
    w: np.ndarray
    u0: float
    w0: float
    su: float
    sw: float
    n: int

    def coords(self, x: np.ndarray):
        """Continuous texel coordinates (gx, gy) of points x (..., 3), texel centres at integers."""
        return (x @ self.u - self.u0) / self.su - 0.5, (x @ self.w - self.w0) / self.sw - 0.5

    def texel_points(self) -> np.ndarray:
        """(n, n, 3) points of the texel centres on the plane l . x = 0, [row j, column i]."""
        c = np.arange(self.n) + 0.5
        pu = self.u0 + c * self.su
        pw = self.w0 + c * self.sw
        return pw[:, None, None] * self.w + pu[None, :, None] * self.u


def light_frame(lo, hi, to_light, n: int) -> LightFrame:
    """The frame of a light buffer of n^2 texels covering the box [lo, hi] (grown by a margin) seen along l."""
    l_ = np.asarray(to_light, float) / np.linalg.norm(to_light)
    a = np.eye(3)[int(np.argmin(np.abs(l_)))]
    u = np.cross(l_, a)
    u /= np.linalg.norm(u)
    w = np.cross(l_, u)
    c = slices.box_corners(*slices.grown_box(lo, hi, 0.02))
    pu, pw = c @ u, c @ w
    return LightFrame(l_, u, w, float(pu.min()), float(pw.min()), float(np.ptp(pu)) / n, float(np.ptp(pw)) / n, n)


def bilinear(buf: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """buf (n, n, 3) [row, column] at continuous texel coordinates (centres at integers),
    clamped to the edge (as gpu_shaders/halfangle.glsl reads it with texelFetch)."""
    n = buf.shape[0]
    gx = np.clip(gx, 0.0, n - 1.0)
    gy = np.clip(gy, 0.0, n - 1.0)
    i0 = np.minimum(np.floor(gx).astype(int), n - 2) if n > 1 else np.zeros_like(gx, int)
    j0 = np.minimum(np.floor(gy).astype(int), n - 2) if n > 1 else np.zeros_like(gy, int)
    fx, fy = (gx - i0)[..., None], (gy - j0)[..., None]
    i1, j1 = np.minimum(i0 + 1, n - 1), np.minimum(j0 + 1, n - 1)
    return ((buf[j0, i0] * (1 - fx) + buf[j0, i1] * fx) * (1 - fy)
            + (buf[j1, i0] * (1 - fx) + buf[j1, i1] * fx) * fy)


def blurred(buf: np.ndarray, ru: float, rw: float) -> np.ndarray:
    """The 7-tap blur of buf (n, n, 3): taps at the texel and 6 around it, at (ru, rw)
    texels along the two axes (rho / sqrt(2) over the texel sizes)."""
    n = buf.shape[0]
    gy, gx = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    acc = np.zeros_like(buf)
    for cx, cy in BLUR_TAPS:
        acc += bilinear(buf, gx + cx * ru, gy + cy * rw)
    return acc / len(BLUR_TAPS)


def suns(scene):
    return [light for light in scene.lights if isinstance(light, SunLight)]


def light_extinction_scale(scene, params) -> list[float]:
    """Per medium, F: the part of sigma_s the light buffer keeps (0 without the blur)."""
    if not params["blur"]:
        return [0.0] * len(scene.media)
    return [cone_fraction(float(m.g), float(params["blur_angle"])) for m in scene.media]


def _densities(scene, x):
    return np.stack([m.density.sample(x) for m in scene.media])


def sun_pass(scene, light, params, o, r, t_hit, progress=None, done=0.0, share=1.0):
    """(C (N, 3), T (N, 3)): the eye buffer of one sun's half-angle slicing (rays o, r (N, 3))."""
    cam = scene.camera
    lo, hi = scene.bounds()
    v, eye = forward_axis(cam), cam.position
    to_light = -np.asarray(light.direction, float)
    h, flipped, cos_half = slices.half_angle_axis(v, to_light)
    z, d = slices.slice_depths(lo, hi, h, eye, int(params["slices"]))
    frame = light_frame(lo, hi, to_light, int(params["light_buffer"]))
    F = light_extinction_scale(scene, params)
    near_gl = 0.5 * near_depth(scene)
    cos_r = r @ h
    cos_v = r @ v
    cos_phase = r @ frame.l
    E = np.asarray(light.irradiance, float)
    texels = frame.texel_points()
    d_light = d / float(h @ frame.l)
    rho = d_light * np.tan(float(params["blur_angle"])) / np.sqrt(2.0)
    C = np.zeros(o.shape)
    T = np.ones(o.shape)
    L = np.ones((frame.n, frame.n, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        for n_done, k in enumerate(range(len(z) - 1, -1, -1)):  # from the light's side
            # eye buffer, reading the light buffer
            t = (z[k] - (o - eye) @ h) / cos_r
            ok = (np.abs(cos_r) > 1e-9) & (t * cos_v >= near_gl) & (t >= cam.clip_start) & (t <= cam.clip_end)
            ok &= t < t_hit
            x = o + np.where(ok, t, 0.0)[:, None] * r
            ok &= np.all((x >= lo) & (x <= hi), axis=-1)
            idx = np.flatnonzero(ok)
            if idx.size:
                xi = x[idx]
                dens = _densities(scene, xi)
                sig_t = np.zeros(xi.shape)
                sig_lx = np.zeros(xi.shape)
                coef = np.zeros(xi.shape)
                for m, med in enumerate(scene.media):
                    sig_t += dens[m][:, None] * med.sigma_t
                    sig_lx += dens[m][:, None] * (med.sigma_t - F[m] * med.sigma_s)
                    coef += (dens[m] * med.phase.eval(cos_phase[idx]))[:, None] * med.sigma_s
                step = d / np.abs(cos_r[idx])
                keep = np.exp(-sig_t * step[:, None])
                gx, gy = frame.coords(xi)
                # the sample sits mid-slab: half of its own slab's attenuation toward the light
                s = coef * E * bilinear(L, gx, gy) * np.exp(-0.5 * sig_lx * d_light) * step_weight(sig_t, step[:, None])
                if flipped:
                    C[idx] += T[idx] * s
                else:
                    C[idx] = C[idx] * keep + s
                T[idx] *= keep
            # light buffer: the slice's points along each texel's light line
            y = texels + ((z[k] + h @ eye - texels @ h) / (h @ frame.l))[..., None] * frame.l
            inside = np.all((y >= lo) & (y <= hi), axis=-1)
            sig_l = np.zeros(y.shape)
            if inside.any():
                dl = _densities(scene, y[inside])
                acc = np.zeros((int(inside.sum()), 3))
                for m, med in enumerate(scene.media):
                    acc += dl[m][:, None] * (med.sigma_t - F[m] * med.sigma_s)
                sig_l[inside] = acc
            if params["blur"] and rho > 0:
                L = blurred(L, rho / frame.su, rho / frame.sw)
            L = L * np.exp(-sig_l * d_light)
            report(progress, done + share * (n_done + 1) / max(1, len(z)))
    return C, T, {"flipped": flipped, "cos_half_angle": cos_half, "slice_spacing": d}


def render(scene, params, progress=None):
    cam = scene.camera
    o, r = (a.reshape(-1, 3) for a in cam.rays())
    behind, t_hit = behind_radiance(scene, o, r, int(params["light_steps"]))
    lights = suns(scene)
    C = np.zeros(o.shape)
    T = None
    info = {}
    for i, light in enumerate(lights):
        c, t, info_l = sun_pass(scene, light, params, o, r, t_hit, progress, i / len(lights), 1.0 / len(lights))
        C += c
        T = t if T is None else T  # the first sun's slices give the camera rays' transmittance
        info = info or info_l
    img = np.empty((cam.height, cam.width, 4), np.float32)
    img[..., :3] = (C + T * behind).reshape(cam.height, cam.width, 3)
    img[..., 3] = (1.0 - T.mean(axis=-1)).reshape(cam.height, cam.width)
    return img, info


def check(scene, params):
    lights = scene.lights
    if not lights:
        raise MethodRangeError("halfangle needs a sun to slice toward; the scene has no lights")
    others = [light for light in lights if not isinstance(light, SunLight)]
    if others:
        raise MethodRangeError(f"halfangle propagates sun light only (a light buffer per sun); the scene has "
                               f"{len(others)} point or spot light(s)")
    count = int(params["slices"])
    lo, hi = scene.bounds()
    v = forward_axis(scene.camera)
    warnings = [w.replace("steps", "slices") for w in resolution_warnings(scene, count, "slices", MIN_SLICES)]
    h, _, _ = slices.half_angle_axis(v, -np.asarray(lights[0].direction, float))
    _, d = slices.slice_depths(lo, hi, h, scene.camera.position, count)
    frame = light_frame(lo, hi, -np.asarray(lights[0].direction, float), int(params["light_buffer"]))
    # a medium thinner than two light-buffer texels has its own shadow unresolved (a 2 cm slab
    # at 512 slices and 64^2 texels: 11.6% from single_reference)
    warnings += thin_medium_warning(scene, max(d, frame.su, frame.sw), count, "halfangle")
    if int(params["light_buffer"]) < 64:
        warnings.append(f"halfangle: a light buffer of {params['light_buffer']}^2 texels blurs the shadows "
                        "(claimed from 64)")
    if scene.meshes:
        warnings.append(f"halfangle ignores shadows of opaque meshes on light rays ({len(scene.meshes)} mesh(es))")
    return warnings


def view_light_scene(base, angle_deg: float):
    """``base`` with its sun turned so that the angle between the view direction and the
    direction toward the sun is ``angle_deg`` (0: the sun straight behind the medium)."""
    import dataclasses

    v = forward_axis(base.camera)
    up = base.camera.to_world[:3, 1] / np.linalg.norm(base.camera.to_world[:3, 1])
    a = np.radians(angle_deg)
    to_sun = np.cos(a) * v + np.sin(a) * up
    sun = base.lights[0]
    return dataclasses.replace(base, lights=(SunLight(direction=-to_sun, irradiance=sun.irradiance),),
                               name=f"{base.name} view-light {angle_deg:g} deg")


def stability_cases():
    """Slice counts 8 to 512, view-light angles 0 to 180 degrees (90 exactly: v . l = 0, the
    last angle before the flip), the camera inside a fog box, a very thin medium, a point light."""
    from ..model import builtin_scenes
    from ..model.lights import PointLight
    from . import get
    from .slicing import stability_cases as slicing_cases

    spec = get("halfangle")
    base = builtin_scenes.build("smoke", 24, 24)

    def claimed(scene, p):
        try:
            return not spec.check(scene, spec.params(p))
        except MethodRangeError:
            return False

    small = {"light_buffer": 64}  # the numpy light pass costs light_buffer^2 density reads per slice
    cases = [StabilityCase(c.label, c.scene, {**small, **c.params}, claimed(c.scene, {**small, **c.params}))
             for c in slicing_cases("slicing")]
    for angle in (0.0, 45.0, 89.0, 90.0, 91.0, 135.0, 180.0):
        sc = view_light_scene(base, angle)
        cases.append(StabilityCase(f"view-light angle {angle:g} deg", sc, small, claimed(sc, small)))
    import dataclasses

    lamp = dataclasses.replace(base, lights=(PointLight(position=np.array([2.0, -2.0, 3.0]),
                                                        intensity=np.array([5.0, 5.0, 5.0])),))
    cases.append(StabilityCase("point light (falls back to slicing)", lamp, small, claimed(lamp, small)))
    cases.append(StabilityCase("light_buffer=16", base, {"light_buffer": 16}, claimed(base, {"light_buffer": 16})))
    return cases


METHOD = MethodSpec(
    name="halfangle",
    summary="Half-angle slicing (Kniss et al.): eye and light buffers, chromatic attenuation, forward-scattering blur",
    render=render,
    parameters=PARAMETERS,
    check=check,
    # with the blur (the default) it approximates more than one bounce: measured against the path tracer
    role="multiple",
    reference="reference",
    fallback="slicing",
    sweep=tuple({"slices": n, "light_buffer": b} for n, b in ((16, 64), (32, 128), (64, 128), (128, 256),
                                                              (256, 256), (512, 512))),
    stability=stability_cases,
    gpu_tolerance=0.01,
)
