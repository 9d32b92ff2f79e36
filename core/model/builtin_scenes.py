"""Built-in scenes, deterministic (fixed seeds), in metres and 1/m.

| scene | medium | lights | camera |
|---|---|---|---|
| fog_point | homogeneous box 20 x 20 x 10 m around the camera, sigma_s 0.08, sigma_a 0.02 (albedo 0.8), isotropic | 2 isotropic point lights, 30 W/sr (warm) and 20 W/sr (cool) | inside the fog, 60 deg |
| smoke | 64^3 procedural plume, voxel 1/32 m (2 m cube), Principled Color 0.9, density scale 6 (albedo 0.9), g 0.2 | sun, 3 W/m^2, elevation 35 deg | 3.6 m away, 40 deg |
| shafts | homogeneous box 4 x 4 x 3 m, sigma_s 0.3, sigma_a 0.05, g 0.3, below a slatted plate (5 bars) | sun, 5 W/m^2, 60 deg elevation through the slats | side view, 50 deg |
| street | homogeneous box 20 x 22 x 10 m around the camera, sigma_s 0.1, sigma_a 0.025 (albedo 0.8), isotropic, over a ground plane (albedo 0.3) and before a wall (albedo 0.6) | 1 isotropic point light (street lamp), (80, 56, 28) W/sr, 3.2 m up, 1.5 m before the wall | inside the fog, 60 deg |
| smoke_detail | 128^3 plume with the detail of real smoke: fractal noise looked up through a domain warp, ridged wisps and holes; voxel 1/64 m (2 m cube), albedo 0.9, density scale 8, g 0.2 | the smoke's sun | the smoke's camera |
| cloud | 64^3 puff of overlapping balls with noise, voxel 1/24 m, density scale 12 (peak optical depth about 25), albedo 0.99, g 0.8 | sun, 4 W/m^2 | 5 m away, 35 deg |
| smoke_occluded | the smoke plume | the smoke's sun, partly blocked by a vertical plate 1.5 m from the plume toward the sun (1.6 x 1.4 m, 5 cm thick, albedo 0.5) | the smoke's camera |
| room | closed room 6 x 6 x 3 m inside (walls 10 cm boxes, white 0.7 with a red left and a green right wall), two boxes on the floor, a 2 x 1.2 m window in the back wall; thin isotropic fog filling it, sigma_s 0.03, sigma_a 0.005 | sun, 4 W/m^2, elevation 35 deg, through the window | inside by the front wall, 70 deg |

Every builder takes the image size; the rest is fixed so caches and tests can rely on it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..errors import InputError
from ..numerics import noise
from .camera import Camera
from .geometry import Mesh
from .lights import PointLight, SunLight
from .media import BoxDensity, Medium, VoxelGrid
from .scene import Scene


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Direction light travels for a sun at the given elevation and azimuth (degrees,
    azimuth from +Y toward +X, Blender's Sky Texture convention)."""
    e, r = np.radians(elevation_deg), np.radians(azimuth_deg)
    toward_sun = np.array([np.cos(e) * np.sin(r), np.cos(e) * np.cos(r), np.sin(e)])
    return -toward_sun


def value_noise(shape_zyx, cells: int, seed: int, octaves: int = 3) -> np.ndarray:
    """Fractal value noise in [0, 1] on a grid of ``shape_zyx``: random lattice values,
    trilinearly upsampled, octaves summed with halving amplitude."""
    rng = np.random.default_rng(seed)
    nz, ny, nx = shape_zyx
    total = np.zeros(shape_zyx)
    amp_sum = 0.0
    for o in range(octaves):
        c = cells * 2**o
        lattice = rng.random((c + 1, c + 1, c + 1))
        z, y, x = (np.linspace(0, c, n, endpoint=False) for n in (nz, ny, nx))
        iz, iy, ix = (np.minimum(v.astype(int), c - 1) for v in (z, y, x))
        fz, fy, fx = z - iz, y - iy, x - ix
        fz, fy, fx = (f * f * (3 - 2 * f) for f in (fz, fy, fx))  # smooth interpolation
        acc = 0.0
        for dz, wz in ((0, 1 - fz), (1, fz)):
            for dy, wy in ((0, 1 - fy), (1, fy)):
                for dx, wx in ((0, 1 - fx), (1, fx)):
                    v = lattice[np.ix_(iz + dz, iy + dy, ix + dx)]
                    acc = acc + v * wz[:, None, None] * wy[None, :, None] * wx[None, None, :]
        amp = 0.5**o
        total += amp * acc
        amp_sum += amp
    return total / amp_sum


def grid_medium(density_zyx: np.ndarray, extent: float, name: str, **principled) -> Medium:
    """A cubic grid ``extent`` metres wide, centred on the z axis and standing on z = 0,
    with Principled Volume inputs (color, density_scale, anisotropy)."""
    n = density_zyx.shape[0]
    voxel = extent / n
    m = np.eye(4) * voxel
    m[3, 3] = 1.0
    m[:3, 3] = (-0.5 * extent + 0.5 * voxel, -0.5 * extent + 0.5 * voxel, 0.5 * voxel)
    return Medium.from_principled(VoxelGrid.from_array(density_zyx, m), name=name, **principled)


def fog_point(width: int = 128, height: int = 96) -> Scene:
    """Homogeneous isotropic fog holding the camera, lit by two point lights: the setting
    of Sun et al.'s analytic model."""
    fog = Medium(BoxDensity((-10, -10, -2), (10, 10, 8)), sigma_s=0.08, sigma_a=0.02, g=0.0, name="fog")
    lights = (PointLight((-1.5, 3.0, 1.2), (30.0, 24.0, 18.0)),
              PointLight((2.0, 6.0, 2.5), (12.0, 16.0, 20.0)))
    cam = Camera.look_at((0.0, -4.0, 1.5), (0.0, 4.0, 1.5), np.radians(60), width, height)
    return Scene(cam, lights, (fog,), name="fog_point",
                 description="homogeneous fog around the camera, two isotropic point lights")


def quad(corners, albedo, name: str) -> Mesh:
    """A planar quad of 4 corners (in order around it) as two triangles."""
    return Mesh(np.asarray(corners, float), np.array([(0, 1, 2), (0, 2, 3)]), albedo, name)


def street(width: int = 128, height: int = 96) -> Scene:
    """A street lamp in fog above a ground plane, 1.5 m before a wall: the glow on the wall
    (single-scattered light reaching the surface) is Sun et al. 2005's surface term."""
    fog = Medium(BoxDensity((-10, -10, -1), (10, 12, 9)), sigma_s=0.1, sigma_a=0.025, g=0.0, name="fog")
    ground = quad([(-10, -10, 0), (10, -10, 0), (10, 12, 0), (-10, 12, 0)], (0.3, 0.3, 0.3), "ground")
    wall = quad([(-10, 7, 0), (10, 7, 0), (10, 7, 9), (-10, 7, 9)], (0.6, 0.55, 0.5), "wall")
    lamp = PointLight((0.0, 5.5, 3.2), (80.0, 56.0, 28.0))
    cam = Camera.look_at((0.0, -6.0, 1.7), (0.0, 6.0, 2.6), np.radians(60), width, height)
    return Scene(cam, (lamp,), (fog,), (ground, wall), name="street",
                 description="street lamp in homogeneous fog over a ground plane, before a wall")


def smoke_density(n: int = 64) -> np.ndarray:
    """A rising plume on an n^3 grid (z up), peak about 1."""
    z, y, x = np.meshgrid(*(np.linspace(0, 1, n),) * 3, indexing="ij")
    noise = value_noise((n, n, n), 4, seed=7)
    # The plume axis sways with height; its radius grows as it rises.
    cx = 0.5 + 0.12 * np.sin(4.0 * z)
    cy = 0.5 + 0.08 * np.cos(3.0 * z)
    radius = 0.10 + 0.22 * z
    r = np.sqrt((x - cx) ** 2 + (y - cy) ** 2) / radius
    core = np.clip(1.0 - r**2, 0.0, 1.0)
    fade = np.clip(z / 0.08, 0, 1) * np.clip((1.0 - z) / 0.15, 0, 1)
    d = core * fade * np.clip(1.6 * noise - 0.3, 0.0, None)
    return (d / d.max()).astype(np.float32)


def smoke(width: int = 128, height: int = 128) -> Scene:
    """A procedural heterogeneous plume of 64^3 voxels, albedo 0.9, lit by a sun."""
    med = grid_medium(smoke_density(64), 2.0, "smoke", color=0.9, density_scale=6.0, anisotropy=0.2)
    sun = SunLight(sun_direction(35.0, 60.0), 3.0)
    cam = Camera.look_at((0.0, -3.6, 1.1), (0.0, 0.0, 1.0), np.radians(40), width, height)
    return Scene(cam, (sun,), (med,), name="smoke", description="procedural plume, 64^3, albedo 0.9, sun")


def upsample_linear(a: np.ndarray, n: int) -> np.ndarray:
    """Separable linear resampling of a cell-centred (m, m, m) array to (n, n, n)."""
    m = a.shape[0]
    src = np.clip((np.arange(n) + 0.5) * m / n - 0.5, 0, m - 1)
    i0 = np.floor(src).astype(int)
    i1 = np.minimum(i0 + 1, m - 1)
    f = src - i0
    for axis in range(3):
        shape = [1, 1, 1]
        shape[axis] = n
        fa = f.reshape(shape)
        a = np.take(a, i0, axis=axis) * (1 - fa) + np.take(a, i1, axis=axis) * fa
    return a


def cell_points(n: int) -> np.ndarray:
    """(n, n, n, 3) cell centres (x, y, z) of the unit cube, indexed [z, y, x]."""
    ax = (np.arange(n) + 0.5) / n
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    return np.stack([x, y, z], -1)


@lru_cache(maxsize=2)
def smoke_detail_density(n: int = 128) -> np.ndarray:
    """The smoke plume's shape with the detail of real smoke on an n^3 grid, about 1 at
    its dense parts: everything is looked up at q = p + 0.12 w(p), w a smooth random
    vector field (domain warping: curls and sheared filaments); inside the plume,
    fractal value noise at 8 cells per side thresholded into holes, times ridged noise
    (1 - |2 n - 1|)^3 for wisps. ~3 s at 128^3, cached per process (read-only)."""
    warp = np.stack([upsample_linear(noise.value_noise(cell_points(32) * 3.0, seed=s, octaves=2) - 0.5, n)
                     for s in (21, 37, 53)], -1)
    q = cell_points(n) + 0.12 * warp
    qx, qy, qz = q[..., 0], q[..., 1], q[..., 2]
    cx = 0.5 + 0.12 * np.sin(4.0 * qz)
    cy = 0.5 + 0.08 * np.cos(3.0 * qz)
    r = np.sqrt((qx - cx) ** 2 + (qy - cy) ** 2) / (0.10 + 0.22 * qz)
    envelope = np.clip(1.0 - r**2, 0.0, 1.0) * np.clip(qz / 0.08, 0, 1) * np.clip((1.0 - qz) / 0.15, 0, 1)
    live = envelope > 0  # noise only where the plume is: a third of the cost
    detail = np.zeros(envelope.shape)
    wisps = np.zeros(envelope.shape)
    detail[live] = noise.value_noise(q[live] * 8.0, seed=71, octaves=3)
    wisps[live] = (1.0 - np.abs(2.0 * noise.value_noise(q[live] * 5.0 + 2.0 * warp[live], seed=89, octaves=2) - 1.0)) ** 3
    d = envelope * np.clip(2.4 * detail - 0.95, 0.0, None) * (0.35 + 0.65 * wisps)
    d = np.clip(d / np.percentile(d[d > 0], 99.5), 0.0, 1.5).astype(np.float32)
    d.setflags(write=False)
    return d


def smoke_detail(width: int = 128, height: int = 128) -> Scene:
    """The smoke plume at 128^3 with the wisps and holes of real smoke (smoke_detail_density)."""
    base = smoke(width, height)
    med = grid_medium(smoke_detail_density(128), 2.0, "smoke_detail", color=0.9, density_scale=8.0, anisotropy=0.2)
    return Scene(base.camera, base.lights, (med,), name="smoke_detail",
                 description="detailed plume, 128^3 (domain-warped noise, wisps, holes), albedo 0.9, sun")


def shafts(width: int = 128, height: int = 96) -> Scene:
    """Fog below a slatted plate: the sun through the slats draws light shafts."""
    fog = Medium(BoxDensity((-2, -2, 0), (2, 2, 3)), sigma_s=0.3, sigma_a=0.05, g=0.3, name="haze")
    bars = [Mesh.box((-2.0 + 0.8 * i, -2.0, 3.0), (-2.0 + 0.8 * i + 0.45, 2.0, 3.1), albedo=0.4, name=f"slat{i}")
            for i in range(5)]
    sun = SunLight(sun_direction(60.0, 90.0), 5.0)
    cam = Camera.look_at((0.0, -6.0, 1.5), (0.0, 0.0, 1.6), np.radians(50), width, height)
    return Scene(cam, (sun,), (fog,), tuple(bars), name="shafts",
                 description="homogeneous haze under a slatted plate, sun shafts")


def cloud_density(n: int = 64) -> np.ndarray:
    """A cumulus-like puff of overlapping balls eroded by noise on an n^3 grid, peak 1."""
    z, y, x = np.meshgrid(*(np.linspace(0, 1, n),) * 3, indexing="ij")
    balls = [((0.5, 0.5, 0.42), 0.30), ((0.32, 0.45, 0.38), 0.20), ((0.68, 0.55, 0.40), 0.22),
             ((0.50, 0.40, 0.62), 0.20), ((0.42, 0.62, 0.55), 0.18)]
    shape = np.zeros((n, n, n))
    for (bx, by, bz), r in balls:
        q = ((x - bx) ** 2 + (y - by) ** 2 + (z - bz) ** 2) / r**2
        shape = np.maximum(shape, np.clip(1.0 - q, 0.0, 1.0))
    noise = value_noise((n, n, n), 6, seed=11)
    d = np.clip(shape * 1.6 - 0.45 * noise, 0.0, 1.0) * (z > 0.18)
    d = np.clip(d * 2.0, 0.0, 1.0)  # dense core, soft edge
    return d.astype(np.float32)


def cloud(width: int = 96, height: int = 96) -> Scene:
    """A dense cloud: albedo 0.99, strongly forward-scattering (g = 0.8)."""
    med = grid_medium(cloud_density(64), 2.6, "cloud", color=0.99, density_scale=12.0, anisotropy=0.8)
    sun = SunLight(sun_direction(40.0, 120.0), 4.0)
    cam = Camera.look_at((0.0, -5.0, 1.4), (0.0, 0.0, 1.2), np.radians(35), width, height)
    return Scene(cam, (sun,), (med,), name="cloud", description="dense cloud, albedo 0.99, HG g 0.8, sun")


def oriented_plate(centre, u, v, half_u: float, half_v: float, thickness: float, albedo=0.5, name="plate") -> Mesh:
    """A box mesh centred at ``centre`` (m) with edges along the unit vectors u, v and
    their normal: 2 half_u x 2 half_v x thickness metres."""
    c, u, v = (np.asarray(a, float) for a in (centre, u, v))
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    w = np.cross(u, v)
    unit = Mesh.box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    local = unit.vertices * np.array([half_u, half_v, 0.5 * thickness])
    return Mesh(c + local @ np.stack([u, v, w]), unit.faces, albedo, name)


def smoke_occluded(width: int = 128, height: int = 128) -> Scene:
    """The smoke plume with a vertical plate between the sun and one side of the plume:
    a sharp opaque shadow across a heterogeneous medium (the case of transmittance
    function maps multiplied with an opaque shadow map)."""
    base = smoke(width, height)
    sun = base.lights[0]
    toward = -sun.direction
    h = np.array([toward[0], toward[1], 0.0]) / np.linalg.norm(toward[:2])  # the sun's azimuth
    side = np.cross((0.0, 0.0, 1.0), h)
    plate = oriented_plate(1.5 * h + 0.5 * side + np.array([0.0, 0.0, 1.5]), side, (0.0, 0.0, 1.0), 0.8, 0.7, 0.05,
                           albedo=0.5, name="plate")
    return Scene(base.camera, base.lights, base.media, (plate,), name="smoke_occluded",
                 description="the smoke plume half shadowed by a plate between it and the sun")


def room(width: int = 96, height: int = 72) -> Scene:
    """A closed box room lit only through a window: the sun patch on the floor and its
    light bounced off the red (x = -3) and green (x = +3) walls, in thin fog (the case of
    light propagation volumes: indirect light, and light leaking through 10 cm walls)."""
    t = 0.1  # wall thickness, metres
    white, red, green = (0.7, 0.7, 0.7), (0.7, 0.1, 0.1), (0.1, 0.7, 0.1)
    box = Mesh.box
    walls = [box((-3 - t, -3 - t, -t), (3 + t, 3 + t, 0.0), white, "floor"),
             box((-3 - t, -3 - t, 3.0), (3 + t, 3 + t, 3 + t), white, "ceiling"),
             box((-3 - t, -3 - t, 0.0), (-3.0, 3 + t, 3.0), red, "wall_left"),
             box((3.0, -3 - t, 0.0), (3 + t, 3 + t, 3.0), green, "wall_right"),
             box((-3.0, -3 - t, 0.0), (3.0, -3.0, 3.0), white, "wall_front"),
             # the back wall (y = 3) around the window x in [-1, 1], z in [1.2, 2.4]
             box((-3.0, 3.0, 0.0), (-1.0, 3 + t, 3.0), white, "wall_back_left"),
             box((1.0, 3.0, 0.0), (3.0, 3 + t, 3.0), white, "wall_back_right"),
             box((-1.0, 3.0, 0.0), (1.0, 3 + t, 1.2), white, "wall_back_sill"),
             box((-1.0, 3.0, 2.4), (1.0, 3 + t, 3.0), white, "wall_back_lintel"),
             box((-1.9, 0.2, 0.0), (-1.1, 1.0, 0.8), white, "box_tall"),
             box((0.9, -0.6, 0.0), (1.7, 0.2, 0.5), white, "box_low")]
    fog = Medium(BoxDensity((-3, -3, 0), (3, 3, 3)), sigma_s=0.03, sigma_a=0.005, g=0.0, name="fog")
    sun = SunLight(sun_direction(35.0, 15.0), 4.0)
    cam = Camera.look_at((0.0, -2.7, 1.6), (0.0, 3.0, 1.0), np.radians(70), width, height)
    return Scene(cam, (sun,), (fog,), tuple(walls), name="room",
                 description="closed room lit by the sun through a window, red and green walls, thin fog")


BUILTIN = {"fog_point": fog_point, "smoke": smoke, "shafts": shafts, "cloud": cloud, "smoke_occluded": smoke_occluded,
           "street": street, "smoke_detail": smoke_detail, "room": room}


def build(name: str, width: int | None = None, height: int | None = None) -> Scene:
    """A built-in scene by name, optionally at another image size."""
    if name not in BUILTIN:
        raise InputError(f"unknown scene '{name}'; built-in scenes: {', '.join(BUILTIN)}")
    scene = BUILTIN[name]()
    if width or height:
        cam = scene.camera
        w = width or round((height * cam.width) / cam.height)
        h = height or round((width * cam.height) / cam.width)
        scene = scene.with_resolution(w, h)
    return scene
