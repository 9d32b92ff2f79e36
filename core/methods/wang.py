"""``wang``: billboard clouds after Wang (2003, Microsoft Flight Simulator).

Artists place boxes; each box is filled with ``sprites`` (5-400) textured sprites from the
procedural 4x4 sheet (core/model/sprites.py), placed uniformly in the ellipsoid inscribed
in the box, half-size s_k = ``sprite_size`` x the box's smallest half-extent x U(0.7, 1.3).
Shading is artistic, as in Wang's system and FlightGear's 3D clouds: with n the sprite's
offset from the box centre in units of the half-extents (normalised), l the unit vector
toward the sun and h the sprite's height in the box (0 at the bottom, 1 at the top),

    shade = min(mix(dark, 1, smoothstep(-0.3, 0.3, n . l)), mix(base, 1, h)),
    colour = shade E_sun / pi + ambient x world radiance      (W/(m^2 sr)),

each sprite drawn with alpha = ``opacity`` x the sprite's texel alpha. Sprites face the
camera's position (normal toward the camera, up = world z made perpendicular), but within
``lock_distance`` of the camera the facing is locked to the image plane (blended by
smoothstep(lock, 2 lock, distance)): a point-facing sprite the camera passes close by
would spin; an image-plane one does not turn when the camera moves. All sprites of all
clouds are sorted back to front together (core/numerics/billboards.py draw_order).

Clouds whose centre is farther than ``impostor_distance`` are drawn from impostors: the
cloud rendered once into an ``impostor_size``^2 texture by a camera at the current eye
looking at its centre, whose frame just holds the cloud's bounding sphere (radius R), and
that texture drawn on one quad of half-size R through the centre, perpendicular to that
view; exact from the eye it was made from. It is refreshed when the direction from the
cloud to the camera has turned by more than ``impostor_angle`` or the distance changed by
more than 10% (``ImpostorCache``; the refresh count is in the result's info).

The boxes are the media's supports (a Blender scene's cloud boxes; a built-in scene's
medium), or ``cloud_boxes``: a box with zero volume gets no sprites, with a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.sprites import sprite_sheet
from ..numerics import billboards as splatting
from .contract import MethodSpec, Param, StabilityCase

SHEET = sprite_sheet(64)
WORLD_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Cloud:
    """One filled box: lo, hi (3,) m; sprite centres (n, 3) m, half-sizes (n,) m, sprite
    tiles (n,)."""

    lo: np.ndarray
    hi: np.ndarray
    centres: np.ndarray
    sizes: np.ndarray
    sprites: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def radius(self) -> float:
        """Radius (m) of a sphere about the centre holding every sprite quad."""
        if len(self.centres) == 0:
            return 0.0
        return float(np.max(np.linalg.norm(self.centres - self.centre, axis=-1) + math.sqrt(2) * self.sizes))


#: a box thinner than this (m) along any axis has zero volume: it gets no sprites
MIN_EXTENT = 1e-6


def degenerate(lo, hi) -> bool:
    return bool(np.min(np.asarray(hi, float) - np.asarray(lo, float)) <= MIN_EXTENT)


def fill(lo, hi, count: int, seed: int, sprite_size: float = 0.5, tiles: int = 16) -> Cloud:
    """``count`` sprites in the ellipsoid inscribed in the box [lo, hi] (none in a box of zero
    volume)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if not (5 <= int(count) <= 400):
        raise InputError(f"wang.sprites takes 5 to 400 sprites per box, got {count}")
    if degenerate(lo, hi):
        return Cloud(lo, hi, np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))
    rng = np.random.default_rng(seed)
    half = 0.5 * (hi - lo)
    sizes = sprite_size * float(half.min()) * rng.uniform(0.7, 1.3, count)
    pts = np.zeros((0, 3))
    while len(pts) < count:
        p = rng.uniform(-1, 1, (4 * count, 3))
        pts = np.vstack([pts, p[np.sum(p * p, axis=-1) <= 1.0]])
    centres = 0.5 * (lo + hi) + pts[:count] * half
    return Cloud(lo, hi, centres, sizes, rng.integers(0, tiles, count))


def smoothstep(e0, e1, x):
    t = np.clip((np.asarray(x, float) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def sun_of(scene):
    """(unit vector toward the first sun, its irradiance (3,) W/m^2); straight up and
    pi (shade as radiance) without a sun."""
    for light in scene.lights:
        if light.kind == "sun":
            return -light.direction, light.irradiance
    return WORLD_UP.copy(), np.full(3, np.pi)


def shade(cloud: Cloud, to_sun, dark: float, base: float) -> np.ndarray:
    """The artistic shade (n,) of the module docstring."""
    half = np.maximum(0.5 * (cloud.hi - cloud.lo), 1e-12)
    n = (cloud.centres - cloud.centre) / half
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    sun_term = dark + (1.0 - dark) * smoothstep(-0.3, 0.3, n @ np.asarray(to_sun, float))
    h = np.clip((cloud.centres[:, 2] - cloud.lo[2]) / max(cloud.hi[2] - cloud.lo[2], 1e-12), 0.0, 1.0)
    return np.minimum(sun_term, base + (1.0 - base) * h)


def facing_axes(camera, x: np.ndarray, lock_distance: float):
    """Unit (right, up) axes (n, 3) of sprites at x (n, 3): facing the camera's position,
    locked to the image plane within lock_distance (module docstring)."""
    o, fwd = splatting.view_frame(camera)
    to_cam = o - x
    dist = np.linalg.norm(to_cam, axis=-1, keepdims=True)
    n_point = to_cam / np.maximum(dist, 1e-12)
    w = smoothstep(lock_distance, 2.0 * lock_distance, dist) if lock_distance > 0 else np.ones_like(dist)
    n = w * n_point + (1.0 - w) * (-fwd)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    rot = camera.to_world[:3, :3]
    cam_up = rot[:, 1] / np.linalg.norm(rot[:, 1])
    up = WORLD_UP - (n @ WORLD_UP)[:, None] * n
    bad = np.linalg.norm(up, axis=-1) < 1e-6  # facing straight up or down
    up[bad] = cam_up - (n[bad] @ cam_up)[:, None] * n[bad]
    up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-12)
    right = np.cross(up, n)
    return right, up


def sprite_billboards(camera, cloud: Cloud, colour: np.ndarray, opacity: float, lock_distance: float):
    right, up = facing_axes(camera, cloud.centres, lock_distance)
    s = cloud.sizes[:, None]
    return splatting.Billboards(cloud.centres, right * s, up * s, colour, np.full(len(cloud.centres), opacity),
                                cloud.sprites)


def concat(parts) -> splatting.Billboards:
    parts = list(parts)
    if not parts:
        z = np.zeros((0, 3))
        return splatting.Billboards(z, z, z, z, np.zeros(0), np.zeros(0, np.int64))
    return splatting.Billboards(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                                  ("position", "axis_u", "axis_v", "color", "opacity", "sprite")))


# --------------------------------------------------------------------------- impostors

@dataclass
class Impostor:
    """A cloud's texture (S, S, 4) premultiplied, row 0 at the bottom, made from ``eye``;
    drawn on the quad centre +- axis_u +- axis_v."""

    eye: np.ndarray
    direction: np.ndarray
    distance: float
    image: np.ndarray
    centre: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray


@dataclass
class ImpostorCache:
    """Impostors by cloud index; ``refreshes`` counts the textures rendered."""

    angle: float
    size: int
    items: dict = field(default_factory=dict)
    refreshes: int = 0

    def stale(self, k: int, eye: np.ndarray, centre: np.ndarray) -> bool:
        imp = self.items.get(k)
        if imp is None:
            return True
        v = eye - centre
        d = float(np.linalg.norm(v))
        cos = float(np.clip(v @ imp.direction / max(d, 1e-12), -1.0, 1.0))
        return math.acos(cos) > self.angle or not (0.9 <= d / imp.distance <= 1.1)

    def get(self, k: int, camera, cloud: Cloud, colour, opacity, lock_distance, splatter) -> Impostor:
        eye = camera.position
        if self.stale(k, eye, cloud.centre):
            self.items[k] = make_impostor(camera, cloud, colour, opacity, lock_distance, self.size, splatter)
            self.refreshes += 1
        return self.items[k]


def make_impostor(camera, cloud: Cloud, colour, opacity, lock_distance, size: int, splatter) -> Impostor:
    """Render ``cloud`` alone into a size^2 texture from the camera's eye (module docstring)."""
    from ..model.camera import Camera

    eye, c = camera.position, cloud.centre
    v = eye - c
    d = float(np.linalg.norm(v))
    r = cloud.radius
    fov = 2.0 * math.atan(r / d)
    cam = Camera.look_at(eye, c, fov, size, size, clip_start=max(camera.clip_start, 1e-3),
                         clip_end=camera.clip_end)
    bb = sprite_billboards(cam, cloud, colour, opacity, lock_distance)
    img = splatter(cam, [(bb, SHEET)])
    rot = cam.to_world[:3, :3]
    return Impostor(eye.copy(), v / d, d, np.ascontiguousarray(img[::-1], np.float32), c.copy(),
                    r * rot[:, 0] / np.linalg.norm(rot[:, 0]), r * rot[:, 1] / np.linalg.norm(rot[:, 1]))


# --------------------------------------------------------------------------- boxes

def random_boxes(n: int, seed: int, spread: float = 10.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """n cloud boxes (lo, hi) scattered over a field: centres uniform in |x|, |y| <= spread m,
    z in [3, 5] m; 2-5 m wide and deep, 1-2.5 m tall."""
    if n < 1:
        raise InputError(f"clouds need at least 1 box, got {n}")
    rng = np.random.default_rng(seed)
    c = np.c_[rng.uniform(-spread, spread, (n, 2)), rng.uniform(3.0, 5.0, n)]
    half = 0.5 * np.c_[rng.uniform(2.0, 5.0, (n, 2)), rng.uniform(1.0, 2.5, n)]
    return [(c[k] - half[k], c[k] + half[k]) for k in range(n)]


def boxes_scene(boxes, camera, sun_elevation_deg: float = 40.0, sun_azimuth_deg: float = 150.0,
                irradiance: float = 3.0, background=(0.2, 0.3, 0.5)):
    """A Scene whose media are the boxes (thin fog, a box's support is the box) under a sun:
    what ``wang`` fills (core/model/builtin_scenes.py sun_direction for the sun)."""
    from ..model.builtin_scenes import sun_direction
    from ..model.lights import SunLight
    from ..model.media import BoxDensity, Medium
    from ..model.scene import Scene

    media = tuple(Medium(BoxDensity(np.asarray(lo, float), np.asarray(hi, float), 1.0), 0.1, 0.0, name=f"cloud{k}")
                  for k, (lo, hi) in enumerate(boxes))
    sun = SunLight(sun_direction(sun_elevation_deg, sun_azimuth_deg), irradiance)
    return Scene(camera, (sun,), media, background=np.asarray(background, float), name="clouds")


# --------------------------------------------------------------------------- the method

def cloud_boxes(scene) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each medium's support box (its bounds for analytic media)."""
    out = []
    for m in scene.media:
        b = m.density.support()
        out.append(b if b is not None else m.bounds())
    return out


def prepare_boxes(boxes, params):
    """The state of clouds filling ``boxes`` [(lo, hi), ...]: box k seeded seed + 7919 k."""
    clouds = [fill(lo, hi, int(params["sprites"]), int(params["seed"]) + 7919 * k, float(params["sprite_size"]))
              for k, (lo, hi) in enumerate(boxes)]
    return clouds_state(clouds, params), {"sprites": int(sum(len(c.centres) for c in clouds))}


def clouds_state(clouds, params) -> dict:
    """What ``render`` takes: the clouds and an empty impostor cache."""
    return {"clouds": list(clouds), "impostors": ImpostorCache(float(params["impostor_angle"]),
                                                               int(params["impostor_size"]))}


def prepare(scene, params, progress=None):
    return prepare_boxes(cloud_boxes(scene), params)


def numpy_splatter(settings=None):
    """draw(camera, [(billboards, sheet), ...]) -> premultiplied image: the groups merged
    into one back-to-front order, drawn in runs of one sheet each."""
    settings = dict(settings or {"soft": "none"})
    depth = settings.pop("depth", None)

    def draw(camera, groups):
        return draw_groups(camera, groups, lambda cam, bb, sheet, order, over: splatting.splat(
            cam, bb, sheet, depth, order=order, over=over, **settings))

    return draw


def draw_groups(camera, groups, draw_run):
    """Merge billboard groups (each with its own sheet) into one back-to-front order and
    call draw_run(camera, merged, sheet, run indices, over) per run of one sheet."""
    bbs = [g[0] for g in groups]
    merged = concat(bbs)
    which = np.concatenate([np.full(len(b), i) for i, b in enumerate(bbs)]) if bbs else np.zeros(0, int)
    order = splatting.draw_order(camera, merged)
    image = None
    start = 0
    while start < len(order):
        g = which[order[start]]
        stop = start
        while stop < len(order) and which[order[stop]] == g:
            stop += 1
        local = merged.take(order[start:stop])
        # the run's own billboards keep their sprite index into the group's sheet
        image = draw_run(camera, local, groups[g][1], np.arange(stop - start), image)
        start = stop
    if image is None:
        image = np.zeros((camera.height, camera.width, 4), np.float32)
    return image


def frame_groups(scene, params, state, splatter_for_impostors):
    """The billboard groups of a frame: near clouds' sprites (sprite sheet) and far
    clouds' impostor quads (an atlas of their textures)."""
    cam = scene.camera
    to_sun, e_sun = sun_of(scene)
    dark, base = float(params["dark_shade"]), float(params["base_shade"])
    opacity, lock = float(params["opacity"]), float(params["lock_distance"])
    ambient = float(params["ambient"]) * scene.background
    cache: ImpostorCache = state["impostors"]
    far_dist = float(params["impostor_distance"])
    near, impostors = [], []
    for k, cloud in enumerate(state["clouds"]):
        if len(cloud.centres) == 0:
            continue
        colour = shade(cloud, to_sun, dark, base)[:, None] * (e_sun / np.pi) + ambient
        d = float(np.linalg.norm(cam.position - cloud.centre))
        if far_dist > 0 and d > far_dist and d > 1.5 * cloud.radius:
            impostors.append(cache.get(k, cam, cloud, colour, opacity, lock, splatter_for_impostors))
        else:
            near.append(sprite_billboards(cam, cloud, colour, opacity, lock))
    groups = [(concat(near), SHEET)] if near else []
    if impostors:
        s = cache.size
        atlas = splatting.SpriteSheet(np.concatenate([i.image for i in impostors], axis=1), (len(impostors), 1))
        quads = splatting.Billboards(np.array([i.centre for i in impostors]), np.array([i.axis_u for i in impostors]),
                                     np.array([i.axis_v for i in impostors]), np.ones((len(impostors), 3)),
                                     np.ones(len(impostors)), np.arange(len(impostors)))
        assert atlas.tile_size == (s, s)
        groups.append((quads, atlas))
    return groups, {"impostors": len(impostors), "impostor_refreshes": cache.refreshes,
                    "sprites_drawn": int(sum(len(b) for b in near))}


def draw_settings(params) -> dict:
    return {"soft": params["soft"], "scale": float(params["soft_scale"]), "power": 2.0, "alpha_mode": "opacity"}


def render(scene, params, progress=None, state=None):
    from .billboards import backdrop

    depth, behind = backdrop(scene)
    groups, info = frame_groups(scene, params, state, numpy_splatter())
    premult = numpy_splatter({**draw_settings(params), "depth": depth})(scene.camera, groups)
    return splatting.composite(premult, behind), info


def check(scene, params):
    warnings = []
    for k, (lo, hi) in enumerate(cloud_boxes(scene)):
        if degenerate(lo, hi):
            warnings.append(f"wang: cloud box {k} has zero volume ({np.round(hi - lo, 9).tolist()} m): no sprites")
    if scene.meshes:
        warnings.append("wang lights opaque meshes without shadows (the clouds' shading is artistic)")
    return warnings


def _stability():
    from dataclasses import replace

    from ..model import builtin_scenes
    from ..model.camera import Camera
    from ..model.media import BoxDensity, Medium

    cloud = builtin_scenes.build("cloud", 32, 32)
    inside = replace(cloud, camera=Camera.look_at((0.0, 0.0, 1.2), (0.0, 1.0, 1.2), np.radians(60), 32, 32))
    flat = Medium(BoxDensity(np.array([-1.0, -1.0, 1.0]), np.array([1.0, 1.0, 1.0 + 1e-9]), 1.0), 1.0, 0.0)
    zero = replace(cloud, media=(cloud.media[0], flat))
    return [
        StabilityCase("cloud, 60 sprites", cloud, {}),
        StabilityCase("cloud, 400 sprites", cloud, {"sprites": 400}),
        StabilityCase("camera inside the cloud", inside, {"sprites": 200}),
        StabilityCase("a box of zero volume", zero, {}, False),
        StabilityCase("3 sprites (refused)", cloud, {"sprites": 3}, False),
    ]


METHOD = MethodSpec(
    name="wang",
    summary="Wang's billboard clouds: boxes filled with sprites, artistic shading, impostors far away",
    render=render,
    previewable=True,
    prepare=prepare,
    state_params=("sprites", "seed", "sprite_size", "impostor_angle", "impostor_size"),
    parameters=(
        Param("sprites", 60, "sprites per cloud box", min=5, max=400, cost=+1),
        Param("seed", 1, "seed of the sprites' placement, sizes and tiles", min=0, max=2**31 - 1),
        Param("sprite_size", 0.5, "sprite half-size as a fraction of the box's smallest half-extent",
              min=0.01, max=4.0),
        Param("opacity", 0.6, "opacity of a sprite's densest texel", min=0.0, max=1.0),
        Param("dark_shade", 0.55, "shade of the side away from the sun", min=0.0, max=1.0),
        Param("base_shade", 0.45, "shade at the bottom of a cloud (the vertical gradient)", min=0.0, max=1.0),
        Param("ambient", 0.5, "fraction of the world's radiance added to every sprite", min=0.0, max=10.0),
        Param("lock_distance", 2.0, "within this distance sprites keep the image plane's facing", unit="m",
              min=0.0, max=1e6),
        Param("impostor_distance", 30.0, "clouds farther than this are drawn from impostors (0: never)", unit="m",
              min=0.0, max=1e7),
        # 5 degrees, written as the float32 a Blender property gives back
        Param("impostor_angle", 0.08726646, "view-angle change that refreshes an impostor", unit="rad",
              min=0.0, max=math.pi),
        Param("impostor_size", 128, "impostor texture size", unit="px", min=8, max=4096),
        Param("soft", "linear", "soft-particle fade against the opaque scene's depth (none: a hard depth test)",
              choices=splatting.SOFT_MODES),
        Param("soft_scale", 4.0, "soft-particle fade: 1 / the depth gap (m) over which alpha fades in",
              unit="1/m", min=1e-3, max=1e6),
    ),
    check=check,
    role="single",
    reference="single_reference",
    sweep=({"sprites": 20}, {"sprites": 60}, {"sprites": 200}),
    stability=_stability,
    gpu_tolerance=0.01,
)
