"""``analytic``: the closed-form airlight of Sun, Ramamoorthi, Narasimhan and Nayar (2005)
for a homogeneous medium, isotropic phase and isotropic point lights (methods.md, 4).

For a camera ray entering the medium box at v (the camera itself when it is inside) and
leaving it, or meeting an opaque surface, after D_vp metres, and a point light of
intensity I (W/sr) at distance D from v, at angle gamma from the ray:

    h = D sin gamma,  u = sigma_t h,  v1 = pi/4 + atan((D_vp - D cos gamma) / h) / 2,
    L_air = sigma_s I / (2 pi h) exp(-sigma_t D cos gamma) [F(u, v1) - F(u, gamma / 2)]

which is the paper's A0 [F(A1, v1) - F(A1, gamma/2)] with A0 = sigma_s sigma_t I
exp(-T_sv cos gamma) / (2 pi T_sv sin gamma), written with distances so that sigma_t -> 0
stays finite. F comes from the warped 128^2 table (core/numerics/airlight_table.py).

Spot lights: the cone masks the airlight integral. The smooth edge is replaced by the hard
cone where Blender's falloff is one half (cos of the half angle + blend (1 - cos) / 2: exact
for blend = 0); the ray meets that convex cone over one interval [t_a, t_b] of [0, D_vp]
(``cone_span``), and the bracket runs between its angles, F(u, v(t_b)) - F(u, v(t_a)),
v(t) = pi/4 + atan((t - D cos gamma) / h) / 2 (v(0) = gamma / 2), the crossings found as
distances s = t - D cos gamma from the ray's closest point to the light (accurate relative
to h, the ray's distance to the apex, where the 1/h peak magnifies any error).

The validity rule, shared by numpy and GLSL (both call ``check`` first; the pixel rule is
``uses_table`` here and in gpu_shaders/analytic.glsl):
- anisotropic phase (g != 0), a heterogeneous medium (anything but one BoxDensity), several
  media, sun (or other non-point) lights, or a point or spot light outside the medium box
  -> MethodRangeError,
  and the pipeline renders ``raymarch`` instead and says so;
- per pixel and light: the table serves when cos gamma >= 0 and u <= U_MAX. Otherwise
  (gamma > 90 degrees, where the bracket cancels and exp(T_sv |cos gamma|) magnifies the
  table's error, about 6e-8 exp(2 T_sv) relative near 180 degrees in float32; or u beyond
  the table) the same bracket is integrated by 32-point Gauss-Legendre on a log scale with
  one combined exponent (airlight_table.bracket_quadrature), which has no cancellation.

Behind the medium: the background, or an opaque diffuse surface, times exp(-sigma_t D_vp).
The surface reflects the point lights attenuated along their path inside the box and,
with ``surface_scattering`` (the default), the light the fog scatters onto it, the
paper's diffuse surface term (core/numerics/surface_table.py, the G0 table):

    albedo / pi sum_l [I / r^2 exp(-T_sp) max(0, n . l) + sigma_s I / (2 pi r) G0(T_sp, theta_s)],

T_sp = sigma_t r_in (r_in: the part of the light ray inside the box), theta_s = acos(n . l).
A spot light reflects only directly (its falloff at the surface point): G0 and G_n are built
for an isotropic light, and weighting them by the falloff at the surface point was further
from single_reference than leaving them out (street with the lamp a 80 deg spot pointing
down, 12x9: 15.2% against 10.2%), so the fog's light from a spot onto surfaces is missing
(check() says so).
A mesh with ``specular`` k_s > 0 adds the paper's specular term, a Phong lobe of exponent
n_exp (from the mesh's roughness, specular_table.exponent) around the mirror direction r of
the view ray (core/numerics/specular_table.py, one G_n table per exponent):

    k_s (n_exp + 2) / (2 pi) sum_l [I / r^2 exp(-T_sp) max(0, r . l)^n_exp [n . l > 0]
                                    + sigma_s I / (2 pi r) G_n(T_sp, acos(r . l))].

G0 assumes the surface point sees fog to infinity in every direction of its hemisphere;
other surfaces and the box's faces cut those rays short (near corners, and where the box
ends close by, the term is an overestimate).
Opaque meshes do not shadow the lights (check() says so on a scene with meshes).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import MethodRangeError
from ..model.lights import PointLight, SpotLight
from ..model.media import BoxDensity
from ..numerics import airlight_table as table
from ..numerics import specular_table, surface_table
from ..numerics.marching import light_segment, report, row_chunks, surface_hit
from .contract import MethodSpec, Param, StabilityCase
from .raymarch import LIGHT_STEPS, STEPS, mesh_shadow_warning

#: the closed form has no parameters of its own: these are passed on to the ``raymarch``
#: fallback when the scene is outside the model
PARAMETERS = (
    Param("surface_scattering", True, "add the light the fog scatters onto surfaces (Sun et al. 2005's "
          "diffuse surface term, G0 table)"),
    replace(STEPS, doc="camera-ray samples of the raymarch fallback (outside the model)"),
    replace(LIGHT_STEPS, doc="light-ray samples of the raymarch fallback (outside the model)"),
)


def out_of_range(scene) -> list[str]:
    """Why the closed form does not apply to this scene (empty when it does)."""
    why = []
    if len(scene.media) != 1:
        why.append(f"it needs exactly one medium, the scene has {len(scene.media)}")
        return why
    med = scene.media[0]
    if not med.homogeneous:
        why.append(f"the medium is heterogeneous ({med.density.kind})")
    if med.g != 0.0:
        why.append(f"the phase function is anisotropic (g = {med.g:g})")
    lo, hi = med.bounds()
    for k, light in enumerate(scene.lights):
        if type(light) not in (PointLight, SpotLight):
            why.append(f"light {k} is a {light.kind} light (only point and spot lights)")
        elif np.any(light.position < lo) or np.any(light.position > hi):
            why.append(f"{light.kind} light {k} is outside the medium box")
    return why


def uses_table(cos_gamma, u):
    """The pixel rule: True where F comes from the table, False where the bracket is
    integrated by quadrature (gamma > 90 degrees or u > U_MAX)."""
    return (cos_gamma >= 0.0) & (u <= table.U_MAX)


def mask_cosine(light) -> float:
    """cos of the hard cone that stands for a spot's smooth edge: where the falloff is 1/2."""
    cos_half = float(np.cos(0.5 * light.spot_size))
    return cos_half + 0.5 * (1.0 - cos_half) * float(light.blend)


def cone_span(w, d, s0, s1, axis, cos_m):
    """(a, b) (N,): the part of each ray segment f + s d, s in [s0, s1], inside the cone
    {x : (x - apex) . axis >= cos_m |x - apex|} (cos_m >= 0: convex, so one interval), with
    w = f - apex (N, 3); b <= a when the segment misses it. The crossings solve
    ((w + s d) . a)^2 = cos_m^2 |w + s d|^2; the sub-intervals between them are tested at
    their midpoints. ``airlight`` puts f at the foot of the perpendicular from the light
    (w . d = 0, |w| = h), where the roots are accurate relative to h even in float32."""
    c2 = cos_m * cos_m
    da, wa = d @ axis, w @ axis
    A = da * da - c2
    B = 2.0 * (wa * da - c2 * np.sum(w * d, axis=-1))
    C = wa * wa - c2 * np.sum(w * w, axis=-1)
    root = np.sqrt(np.maximum(B * B - 4.0 * A * C, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        flat = np.abs(A) < 1e-12
        r1 = np.where(flat, -C / np.where(B != 0, B, 1.0), (-B - root) / np.where(flat, 1.0, 2.0 * A))
        r2 = np.where(flat, r1, (-B + root) / np.where(flat, 1.0, 2.0 * A))
    r1 = np.clip(np.nan_to_num(r1, nan=s0), s0, s1)
    r2 = np.clip(np.nan_to_num(r2, nan=s0), s0, s1)
    edges = np.sort(np.stack([s0, r1, r2, s1], axis=-1), axis=-1)
    mid = 0.5 * (edges[:, 1:] + edges[:, :-1])
    x = w[:, None, :] + mid[..., None] * d[:, None, :]
    inside = (x @ axis) >= cos_m * np.linalg.norm(x, axis=-1)
    inside &= edges[:, 1:] > edges[:, :-1]
    a = np.min(np.where(inside, edges[:, :-1], np.inf), axis=-1)
    b = np.max(np.where(inside, edges[:, 1:], -np.inf), axis=-1)
    none = ~inside.any(axis=-1)
    return np.where(none, s0, a), np.where(none, s0, b)


def airlight(v, d, d_vp, light_pos, intensity, sigma_s, sigma_t, cone=None):
    """Single-scattered radiance (N, 3) W/(m^2 sr) of one point light along rays from v
    (N, 3) in unit directions d (N, 3) over d_vp (N,) metres of medium; with ``cone`` =
    (axis, cos_m) (a spot's) only over the part inside that cone (cone_span)."""
    w = light_pos - v
    dist = np.maximum(np.linalg.norm(w, axis=-1), 1e-6)
    cos_g = np.sum(w * d, axis=-1) / dist
    sin_g = np.maximum(np.linalg.norm(np.cross(d, w), axis=-1) / dist, 1e-7)
    h = dist * sin_g
    gamma = np.arctan2(sin_g, cos_g)
    # s = t - D cos gamma: distance along the ray from the foot of the perpendicular
    s0, s1 = -dist * cos_g, d_vp - dist * cos_g
    s_a, s_b = (s0, s1) if cone is None else cone_span(d * (dist * cos_g)[:, None] - w, d, s0, s1, *cone)
    start = s_a > s0  # a spot's cone cuts the start of the ray
    q = s_b / h
    v1 = 0.25 * np.pi + 0.5 * np.arctan(q)
    q_a = s_a / h
    v0 = np.where(start, 0.25 * np.pi + 0.5 * np.arctan(q_a), 0.5 * gamma)
    u = sigma_t[None, :] * h[:, None]  # (N, 3)
    tc = sigma_t[None, :] * (dist * cos_g)[:, None]
    from_table = np.exp(-tc) * np.maximum(
        table.lookup(u, v1[:, None]).astype(float) - table.lookup(u, v0[:, None]).astype(float), 0.0)
    use = uses_table(cos_g[:, None], u)
    bracket = from_table
    if not use.all():
        psi0 = np.where(start, 0.5 * np.arctan2(1.0, q_a), 0.5 * np.arctan2(sin_g, -cos_g))
        psi1 = 0.5 * np.arctan2(1.0, q)
        quad = table.bracket_quadrature(tc, u, psi0[:, None], psi1[:, None])
        bracket = np.where(use, from_table, quad)
    live = d_vp > 0 if cone is None else (d_vp > 0) & (s_b > s_a)
    bracket = np.where(live[:, None], bracket, 0.0)
    return sigma_s[None, :] * intensity[None, :] / (2.0 * np.pi * h[:, None]) * bracket


def light_airlight(v, d, d_vp, light, sigma_s, sigma_t):
    """``airlight`` of a point light, or of a spot light masked by its cone."""
    cone = (light.direction, mask_cosine(light)) if isinstance(light, SpotLight) else None
    return airlight(v, d, d_vp, light.position, light.intensity, sigma_s, sigma_t, cone)


def surface_irradiance(p, normal, light, sigma_s, sigma_t, r_in, scattered: bool):
    """Irradiance (K, 3) W/m^2 at surface points p (K, 3) with unit normals (K, 3) from one
    point light: direct, attenuated over r_in (K,) metres of fog, plus (``scattered``) the
    single-scattered sigma_s I / (2 pi r) G0(sigma_t r_in, theta_s)."""
    to_light, dist, e = light.incident(p)
    cos = np.sum(normal * to_light, axis=-1)
    t_sp = sigma_t[None, :] * r_in[:, None]
    out = e * np.exp(-t_sp) * np.maximum(cos, 0.0)[:, None]
    if scattered and not isinstance(light, SpotLight):  # G0 is the isotropic light's
        theta = np.arccos(np.clip(cos, -1.0, 1.0))
        g0 = surface_table.lookup(t_sp, np.broadcast_to(theta[:, None], t_sp.shape)).astype(float)
        r = np.maximum(dist, 1e-6)
        out += sigma_s[None, :] * light.intensity[None, :] / (2.0 * np.pi * r[:, None]) * g0
    return out


def specular_radiance(p, normal, d, light, sigma_s, sigma_t, r_in, n_exp: float, scattered: bool):
    """Phong-lobe radiance (K, 3) W/(m^2 sr) per unit k_s reflected toward the camera at
    surface points p (K, 3) seen along unit d (K, 3): the direct light and (``scattered``) the
    fog's, k_s (n + 2) / (2 pi) [E exp(-T_sp) max(0, r . l)^n + sigma_s I / (2 pi r) G_n]."""
    to_light, dist, e = light.incident(p)
    refl = d - 2.0 * np.sum(d * normal, axis=-1, keepdims=True) * normal
    cos_r = np.clip(np.sum(refl * to_light, axis=-1), -1.0, 1.0)
    lit = np.sum(normal * to_light, axis=-1) > 0.0
    t_sp = sigma_t[None, :] * r_in[:, None]
    out = e * np.exp(-t_sp) * np.where(lit, np.maximum(cos_r, 0.0) ** n_exp, 0.0)[:, None]
    if scattered and not isinstance(light, SpotLight):  # G_n is the isotropic light's
        theta = np.broadcast_to(np.arccos(cos_r)[:, None], t_sp.shape)
        gn = specular_table.lookup(t_sp, theta, n_exp).astype(float)
        out += sigma_s[None, :] * light.intensity[None, :] / (2.0 * np.pi * np.maximum(dist, 1e-6)[:, None]) * gn
    return (n_exp + 2.0) / (2.0 * np.pi) * out


def shade_rays(scene, o, d, scattered: bool = True):
    """(radiance (N, 3), transmittance (N, 3)) of rays (N, 3)."""
    med = scene.media[0]
    sigma_t = med.density.density * med.sigma_t
    sigma_s = med.density.density * med.sigma_s
    t_hit, normal, albedo, mesh = surface_hit(scene, o, d, with_mesh=True)
    t0, t1 = scene.medium_interval(o, d, t_far=t_hit)
    d_vp = np.maximum(t1 - t0, 0.0)
    v = o + np.maximum(t0, 0.0)[:, None] * d
    L = np.zeros(o.shape)
    for light in scene.lights:
        L += light_airlight(v, d, d_vp, light, sigma_s, sigma_t)
    T = np.exp(-sigma_t[None, :] * d_vp[:, None])
    behind = np.broadcast_to(scene.background, o.shape).copy()
    hit = np.isfinite(t_hit)
    if hit.any():
        p = o[hit] + t_hit[hit, None] * d[hit]
        s = np.zeros(p.shape)
        spec = np.zeros(p.shape)
        for light in scene.lights:
            _, _, _, ta, tb = light_segment(scene, p, light)
            r_in = np.maximum(tb - ta, 0.0)
            s += surface_irradiance(p, normal[hit], light, sigma_s, sigma_t, r_in, scattered)
            for k, m in enumerate(scene.meshes):
                on = mesh[hit] == k
                if m.specular > 0.0 and on.any():
                    n_exp = specular_table.table_key(specular_table.exponent(m.roughness))
                    spec[on] += m.specular * specular_radiance(p[on], normal[hit][on], d[hit][on], light, sigma_s,
                                                               sigma_t, r_in[on], n_exp, scattered)
        behind[hit] = albedo[hit] / np.pi * s + spec
    return L + T * behind, T


def render(scene, params, progress=None):
    why = out_of_range(scene)
    if why:
        raise MethodRangeError("; ".join(why))
    cam = scene.camera
    o, d = cam.rays()
    img = np.zeros((cam.height, cam.width, 4), np.float32)
    for rows in row_chunks(cam.height, cam.width, 64 * max(1, len(scene.lights))):
        h = rows.stop - rows.start
        L, T = shade_rays(scene, o[rows].reshape(-1, 3), d[rows].reshape(-1, 3), bool(params.get("surface_scattering", True)))
        img[rows, :, :3] = L.reshape(h, cam.width, 3)
        img[rows, :, 3] = 1.0 - T.mean(axis=-1).reshape(h, cam.width)
        report(progress, rows.stop / cam.height)
    return img


def check(scene, params):
    why = out_of_range(scene)
    if why:
        raise MethodRangeError("; ".join(why))
    warnings = mesh_shadow_warning(scene, "analytic")
    if any(isinstance(lt, SpotLight) and lt.blend > 0 for lt in scene.lights):
        warnings.append("analytic masks the airlight with a hard cone where the spot's falloff is 1/2: "
                        "its smooth edge (blend > 0) becomes a hard one")
    if scene.meshes and params.get("surface_scattering", True):
        warnings.append("analytic's surface term assumes fog to infinity over each surface's hemisphere: "
                        "near corners and close to the fog box's faces it overestimates")
        if any(isinstance(lt, SpotLight) for lt in scene.lights):
            warnings.append("analytic has no surface term for spot lights: the light the fog scatters from a "
                            "spot's cone onto surfaces is missing (street with a spot pointing down: 10% from "
                            "single_reference)")
        if any(m.specular > 0.0 for m in scene.meshes):
            warnings.append("analytic's specular term integrates the Phong lobe over the whole sphere: where "
                            "the lobe dips below the horizon (grazing views, rough surfaces) it overestimates")
    return warnings


def behind_camera_scene(t_sv: float, gamma_deg: float, width: int = 16, height: int = 16):
    """Fog of sigma_t = 0.1 1/m holding the camera, one point light at optical distance
    t_sv from it, at angle gamma from the view axis (the cancellation regime when > 90)."""
    from ..model.camera import Camera
    from ..model.media import Medium
    from ..model.scene import Scene

    sigma_t = 0.1
    dist = t_sv / sigma_t
    half = dist + 20.0
    fog = Medium(BoxDensity((-half, -half, -half), (half, half, half)), sigma_s=0.08, sigma_a=0.02)
    g = np.radians(gamma_deg)
    light = PointLight((0.0, dist * np.cos(g), dist * np.sin(g)), 50.0)
    cam = Camera.look_at((0, 0, 0), (0, 1, 0), np.radians(30), width, height)
    return Scene(cam, (light,), (fog,), name=f"fog T_sv={t_sv:g} gamma={gamma_deg:g}")


def wet_street(width: int = 128, height: int = 96, specular: float = 0.3, roughness: float = 0.4):
    """``street`` with a wet ground: a Phong lobe of reflectance ``specular`` and the exponent
    of ``roughness`` (0.4: n_exp = 19, the paper's G20) over its diffuse albedo."""
    from ..model import builtin_scenes
    from ..model.scene import Scene

    base = builtin_scenes.build("street", width, height)
    meshes = tuple(replace(m, specular=specular, roughness=roughness) if m.name == "ground" else m
                   for m in base.meshes)
    return Scene(base.camera, base.lights, base.media, meshes, name="wet_street",
                 description="street with a specular (wet) ground")


def replace_media(scene, media):
    from ..model.scene import Scene

    return Scene(scene.camera, scene.lights, media, scene.meshes, name=scene.name)


def _stability():
    from ..model import builtin_scenes
    from ..model.media import Medium
    from ..model.scene import Scene

    cases = []
    for t_sv in (1.0, 5.7, 10.0, 20.0, 50.0):
        for gamma in (60.0, 120.0, 170.0, 179.9):
            cases.append(StabilityCase(f"T_sv={t_sv:g}, gamma={gamma:g}deg", behind_camera_scene(t_sv, gamma), {}))
    base = builtin_scenes.build("fog_point", 16, 12)
    for tau in (10.0, 100.0):
        # optical depth tau across the 20 m fog box
        fog = Medium(BoxDensity((-10, -10, -2), (10, 10, 8)), sigma_s=0.8 * tau / 20, sigma_a=0.2 * tau / 20)
        cases.append(StabilityCase(f"optical depth {tau:g}", Scene(base.camera, base.lights, (fog,)), {}))
    on_axis = Scene(base.camera, (PointLight(base.camera.position + [0, 3.0, 0], 30.0),), base.media)
    cases.append(StabilityCase("light on the central view ray", on_axis, {}))
    # (a light exactly at the eye has infinite airlight, 1/D: 1 cm is the near-singular case)
    near_eye = Scene(base.camera, (PointLight(base.camera.position + [0.0, 0.006, 0.008], 30.0),), base.media)
    cases.append(StabilityCase("light 1 cm from the camera", near_eye, {}))
    # the surface term (street: every case has meshes, so the shadow warning marks them
    # outside the claimed range; the cases check the term stays finite and measured)
    street = builtin_scenes.build("street", 16, 12)
    for tau in (0.01, 1.0, 20.0):
        # optical depth tau along the view from the camera to the wall (13 m)
        fog = Medium(street.media[0].density, sigma_s=0.8 * tau / 13.0, sigma_a=0.2 * tau / 13.0)
        cases.append(StabilityCase(f"street, optical depth {tau:g} to the wall", replace_media(street, (fog,)), {},
                                   inside_range=False))
    lamp = street.lights[0]
    for label, pos in (("lamp 1 cm before the wall (grazing)", (0.0, 6.99, 3.2)),
                       ("lamp 1 cm above the ground (grazing)", (0.0, 3.0, 0.01)),
                       ("lamp behind the wall", (0.0, 9.0, 3.2))):
        sc = Scene(street.camera, (PointLight(pos, lamp.intensity),), street.media, street.meshes, name=label)
        cases.append(StabilityCase(f"street, {label}", sc, {}, inside_range=False))
    # the specular term's exponents: roughness 0.8 -> 1 (the lowest), 0.4 -> 19, 0.2236 -> 200
    # (the highest), 0.05 -> clamped to 200 (beyond the range the table is claimed for)
    for rough, label in ((0.8, "exponent 1"), (0.4, "exponent 19"), (0.2236, "exponent 200"),
                         (0.05, "roughness 0.05, exponent clamped to 200")):
        cases.append(StabilityCase(f"wet street, {label}", wet_street(16, 12, roughness=rough), {},
                                   inside_range=False))
    wet = wet_street(16, 12)
    grazing = Scene(wet.camera, (PointLight((0.0, 3.0, 0.01), lamp.intensity),), wet.media, wet.meshes,
                    name="wet street, lamp 1 cm above the ground")
    cases.append(StabilityCase("wet street, lamp 1 cm above the wet ground (grazing)", grazing, {},
                               inside_range=False))
    # spot cones (no meshes: inside the range with a hard cone; a smooth edge is approximated)
    first = base.lights[0]
    for blend, size in ((0.0, 2.5), (0.15, 1.0), (0.0, np.pi)):
        spot = SpotLight(first.position, first.intensity, direction=(1.0, 0.0, 0.0), spot_size=size, blend=blend)
        cases.append(StabilityCase(f"spot, cone {np.degrees(size):.0f} deg, blend {blend:g}",
                                   Scene(base.camera, (spot, base.lights[1]), base.media), {},
                                   inside_range=blend == 0.0))
    at_eye = SpotLight(base.camera.position + [0.0, 0.006, 0.008], 30.0, direction=(0.0, 1.0, 0.0), spot_size=1.0,
                       blend=0.0)
    cases.append(StabilityCase("spot 1 cm from the camera, pointing along the view", Scene(base.camera, (at_eye,),
                                                                                          base.media), {}))
    aniso = Scene(base.camera, base.lights, (Medium(base.media[0].density, 0.08, 0.02, g=0.5),))
    cases.append(StabilityCase("anisotropic (falls back to raymarch)", aniso, {"steps": 16, "light_steps": 4},
                               inside_range=False))
    return cases


METHOD = MethodSpec(
    name="analytic",
    summary="Analytic single scattering of Sun et al. 2005 (homogeneous, isotropic, point lights)",
    render=render,
    parameters=PARAMETERS,
    check=check,
    role="single",
    previewable=True,
    reference="single_reference",
    reference_params={"surface_scattering": True},  # the referee learns the surface term too
    fallback="raymarch",
    sweep=({},),
    stability=_stability,
)
