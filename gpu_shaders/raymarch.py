"""GPU family ``raymarch`` (compute shader): see gpu_shaders/raymarch.glsl and
core/methods/raymarch.py (same samples, float32)."""

from __future__ import annotations

from dataclasses import dataclass

import gpu
import numpy as np

from ..core.errors import InputError
from ..core.methods.raymarch import light_volumes
from ..core.model.geometry import scene_triangles
from ..core.numerics import equiangular, macrogrid, noise
from . import light_volume, runtime
from .family import GPUImplementation
from .scene_block import (
    FIRST_FREE_SLOT,
    KIND_CODES,
    SceneUploads,
    add_scene_resources,
    density_cost,
    scene_resources,
    upload_static,
)

OFFSET_CODE = {"midpoint": 0, "white": 1, "blue": 2, "ign": 3}


def add_march_resources(info) -> None:
    """Samplers of common/march.glsl: blue-noise tile and per-triangle albedo."""
    info.sampler(FIRST_FREE_SLOT + 1, "FLOAT_2D", "blue_tile")
    info.sampler(FIRST_FREE_SLOT + 2, "FLOAT_2D", "surface_albedo")


def media_signature(scene) -> tuple:
    """The media kinds a shader variant is compiled for (DensityField.kind per medium)."""
    return tuple(m.density.kind for m in scene.media)


def define_media(info, signature) -> None:
    """Compile common/march.glsl for these media kinds (the media unrolled, no per-sample
    branch): the defines MEDIA_COUNT and MEDIUM<m>_KIND."""
    info.define("MEDIA_COUNT", str(len(signature)))
    for m, kind in enumerate(signature):
        info.define(f"MEDIUM{m}_KIND", str(KIND_CODES[kind]))


def phase_signature(scene) -> tuple:
    """Each medium's phase kind (floor of its PhaseFunction.code's first entry)."""
    return tuple(int(np.floor(m.phase.code[0])) for m in scene.media)


def define_phases(info, phases) -> None:
    """Compile common/march.glsl scatter_coef for these phase kinds (PHASE_KINDS,
    PHASE<m>_KIND): the phase's if-chain folded away."""
    info.define("PHASE_KINDS", "1")
    for m, kind in enumerate(phases):
        info.define(f"PHASE{m}_KIND", str(kind))


@dataclass(frozen=True)
class Variant:
    """What raymarch.glsl compiles in or out for a scene (the defines at its top); the
    default compiles everything in."""

    meshes: bool = True  # HAS_MESHES: the opaque hit and the surface shading
    environment: bool = True  # HAS_ENVIRONMENT: the world's image behind the media
    single_pass: bool = False  # SINGLE_PASS: one dispatch, no state images
    emission: bool = True  # HAS_EMISSION
    suns: int = 0  # SUN_LIGHTS: every light a sun, this many (0: not so)
    ortho: bool = False  # light_volume.glsl LV_ORTHO
    grey: bool = False  # GREY_MEDIA: every medium's sigma_s and sigma_a grey


#: at most this many suns get the per-ray set-up (SUN_LIGHTS; its arrays are unrolled)
MAX_SUN_LIGHTS = 8


def variant_of(scene, plan, volumes=None) -> Variant:
    """The Variant a scene's frame needs (``plan``: pass_plan; ``volumes``: VolumeUploads)."""
    from ..core.model.lights import SunLight

    suns = len(scene.lights) if scene.media and 0 < len(scene.lights) <= MAX_SUN_LIGHTS \
        and all(type(light) is SunLight for light in scene.lights) else 0
    return Variant(meshes=len(scene_triangles(scene.meshes)[0]) > 0, environment=scene.environment is not None,
                   single_pass=len(plan) == 1, emission=any(np.any(np.asarray(m.emission_rgb) != 0) for m in scene.media),
                   suns=suns, ortho=bool(volumes is not None and volumes.ortho),
                   grey=all(np.all(np.asarray(c) == np.asarray(c).flat[0]) for m in scene.media
                            for c in (m.sigma_s, m.sigma_a)))


def _create_info(signature=None, volume=False, phases=None, equiangular_lights: bool = True,
                 variant: Variant = Variant()):
    """volume: False, or light_volume.lookup_kinds of the scene's volumes;
    equiangular_lights: whether some light is sampled equiangularly (else compiled out);
    variant: what else is compiled in (Variant)."""
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    info.sampler(FIRST_FREE_SLOT, "FLOAT_3D", "macro")
    add_march_resources(info)
    info.sampler(FIRST_FREE_SLOT + 3, "FLOAT_2D", "environment")
    info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "occupied")  # light_volume.py VOLUME_SLOT is + 4
    info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
    info.image(1, "RGBA32F", "FLOAT_2D", "state_l", qualifiers={"READ", "WRITE"})
    info.image(2, "RGBA32F", "FLOAT_2D", "state_t", qualifiers={"READ", "WRITE"})
    info.image(3, "RGBA32F", "FLOAT_2D", "state_e", qualifiers={"READ", "WRITE"})
    for name in ("steps", "light_steps", "offset_mode", "seed", "skip", "i_begin", "i_end", "equi_mask",
                 "phase_light", "first_pass", "last_pass"):
        info.push_constant("INT", name)
    info.push_constant("FLOAT", "threshold")
    info.push_constant("IVEC2", "rect_origin")
    for name in ("macro_lo", "macro_cell", "macro_dims"):
        info.push_constant("VEC4", name)
    info.local_group_size(8, 8)
    info.define("HAS_EQUIANGULAR", "1" if equiangular_lights else "0")
    info.define("HAS_MESHES", "1" if variant.meshes else "0")
    info.define("HAS_ENVIRONMENT", "1" if variant.environment else "0")
    info.define("SINGLE_PASS", "1" if variant.single_pass else "0")
    info.define("HAS_EMISSION", "1" if variant.emission else "0")
    # the per-ray sun set-up needs the phase kinds compiled in (common/march.glsl phase_factors)
    suns = variant.suns if signature and phases is not None else 0
    info.define("SUN_LIGHTS", str(suns))
    info.define("GREY_MEDIA", "1" if variant.grey and signature else "0")
    if signature is not None:
        define_media(info, signature)
    if signature is not None and phases is not None:
        define_phases(info, phases)
    provider = ("light_volume.glsl",) if volume else ()
    if volume:
        light_volume.add_resources(info, volume, variant.ortho)
    info.compute_source(runtime.glsl("common/scene.glsl", "common/phase.glsl", "common/march.glsl", *provider,
                                     "raymarch.glsl"))
    return info


def blue_texture():
    """The blue-noise offset tile (core/numerics/noise.py) as a texture."""
    tile = noise.blue_noise_tile()
    rgba = np.zeros(tile.shape + (4,), np.float32)
    rgba[..., 0] = tile
    return runtime.texture_2d(rgba)


def albedo_texture(scene):
    tris, owner = scene_triangles(scene.meshes)
    rows = np.zeros((max(1, len(tris)), 4), np.float32)
    for k, i in enumerate(owner):
        rows[k, :3] = scene.meshes[i].albedo
    return runtime.texture_1d_rows(rows)


def environment_texture(scene):
    """The scene's EnvironmentMap image (core/model/world_light.py) as an RGBA32F texture,
    row 0 at texel row 0 (the top of the image); a 1x1 black texture without one."""
    img = np.zeros((1, 1, 3), np.float32) if scene.environment is None else scene.environment.image
    rgba = np.zeros(img.shape[:2] + (4,), np.float32)
    rgba[..., :3] = img
    return runtime.texture_2d(rgba)


def occupied_box(grid: macrogrid.MacroGrid) -> np.ndarray:
    """(2, 4) float32 rows: the corners of the box around the macro grid's cells that hold
    medium (grown by a thousandth of a cell), or an empty box (lo > hi) when none does.
    Every sample outside it lies in an empty cell, where the density is exactly 0."""
    full = np.argwhere(grid.data > 0)  # (z, y, x)
    rows = np.zeros((2, 4), np.float32)
    if len(full) == 0:
        rows[0, :3], rows[1, :3] = 1.0, -1.0
        return rows
    lo = grid.lo + full.min(0)[::-1] * grid.cell
    hi = grid.lo + (full.max(0)[::-1] + 1) * grid.cell
    rows[0, :3], rows[1, :3] = lo - 1e-3 * grid.cell, hi + 1e-3 * grid.cell
    return rows


def screen_rect(camera, box: np.ndarray, margin: int = 2) -> tuple[int, int, int, int]:
    """(x0, y0, w, h) in invocation coordinates (GL rows, a crop's own pixels): the pixels
    whose centre rays can meet the box (occupied_box rows), from the box's 8 corners
    projected through the camera (core/model/camera.py pixel_to_direction) and ``margin``
    pixels more each side; the whole image when a corner is not in front of the camera."""
    w, h = camera.width, camera.height
    lo, hi = box[0, :3].astype(float), box[1, :3].astype(float)
    if np.any(lo > hi):
        return 0, 0, 0, 0
    corners = np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])
    v = np.linalg.solve(camera.pixel_to_direction(), (corners - camera.position).T).T  # (px s, py s, s)
    if not np.all(v[:, 2] > 1e-9):
        return 0, 0, w, h
    px, py = v[:, 0] / v[:, 2], v[:, 1] / v[:, 2]
    tx, ty = camera.tile_origin
    c0 = max(0, int(np.ceil(px.min() - 0.5)) - margin - tx)
    c1 = min(w - 1, int(np.floor(px.max() - 0.5)) + margin - tx)
    r0 = max(0, int(np.ceil(py.min() - 0.5)) - margin - ty)  # rows from the top
    r1 = min(h - 1, int(np.floor(py.max() - 0.5)) + margin - ty)
    if c1 < c0 or r1 < r0:
        return 0, 0, 0, 0
    return c0, h - 1 - r1, c1 - c0 + 1, r1 - r0 + 1


@dataclass
class MarchUploads:
    """What a raymarch frame reuses: the scene's textures, the macro grid of the media
    (core/numerics/macrogrid.py) as a texture, the meshes' albedo and the blue-noise tile."""

    scene: SceneUploads
    macro_texture: object
    macro: macrogrid.MacroGrid
    albedo: object
    blue: object
    volumes: object = None  # light_volume.VolumeUploads (light_transmittance dsm / tfm)
    mapped: tuple = ()  # per light: whether its transmittance is looked up
    occupied: object = None  # occupied_box as a (2 x 1) texture
    box: np.ndarray = None  # occupied_box


def prepare(scene, params, progress=None):
    """(MarchUploads, info): everything but the camera, uploaded once. The macro grid is
    built whether or not ``skip`` is on (the shader reads it only when it is); the light
    volumes of ``light_transmittance`` by the numpy core (the same grids), uploaded."""
    import time

    grid = macrogrid.build(scene)
    t = time.perf_counter()
    vols = light_volumes(scene, params)
    info = {}
    ups = None
    if params["light_transmittance"] != "march":
        ups = light_volume.upload(vols)
        info["map_seconds"] = round(time.perf_counter() - t, 6)
    return MarchUploads(upload_static(scene), runtime.texture_3d(grid.data), grid, albedo_texture(scene),
                        blue_texture(), ups, tuple(v is not None for v in vols),
                        runtime.texture_1d_rows(occupied_box(grid)), occupied_box(grid)), info


def samples_per_pass(scene, params, lights: int | None = None, equiangular_phase: bool = False,
                     mapped: tuple = ()) -> int:
    """Samples of one pass within the loop budget: an evenly spaced sample costs a density
    read and a light march per light it serves (``lights``, default all); an equiangular
    sample up to SUB_CAP + 1 density reads (the gap's midpoints and the sample) and one
    light march."""
    f = density_cost(scene)
    n = len(scene.lights) if lights is None else lights
    # a light looked up in its volume costs one fetch instead of a light march
    light_cost = 2 if mapped and all(mapped) else int(params["light_steps"]) * (1 + f)
    if equiangular_phase:
        per_sample = 3 + (equiangular.SUB_CAP + 1) * (1 + f) + light_cost
    else:
        per_sample = 2 + f + n * (1 + light_cost)
    return max(1, runtime.LOOP_BUDGET // per_sample)


def pass_plan(scene, params, mapped: tuple = (), equi=None) -> list[tuple[int, int, int]]:
    """(phase_light, i_begin, i_end) of every dispatch: the evenly spaced march (-1), then
    the equiangular samples of each light that has them (core/numerics/equiangular.py)."""
    steps = int(params["steps"])
    equi = equiangular.equiangular_lights(scene, params["light_sampling"]) if equi is None else equi
    even = samples_per_pass(scene, params, lights=len(equi) - sum(equi), mapped=mapped)
    plan = [(-1, b, min(steps, b + even)) for b in range(0, steps, even)]
    per = samples_per_pass(scene, params, equiangular_phase=True, mapped=mapped)
    for light, e in enumerate(equi):
        if e:
            plan += [(light, b, min(steps, b + per)) for b in range(0, steps, per)]
    return plan


def equi_mask(scene, params, equi=None) -> int:
    """Bit l: light l sampled equiangularly (``equi``: equiangular_lights, found if None)."""
    equi = equiangular.equiangular_lights(scene, params["light_sampling"]) if equi is None else equi
    if any(e for e in equi[31:]):  # the mask is a 32-bit int
        raise InputError("the GPU raymarch samples only the first 31 lights equiangularly; "
                         "use light_sampling=even or the numpy core")
    return sum(1 << k for k, e in enumerate(equi) if e)


def dispatch(scene, params, out, state=None):
    """Run the shader into the RGBA32F texture ``out`` (GL orientation, row 0 at the bottom)."""
    state = state or prepare(scene, params)[0]
    cam = scene.camera
    signature = media_signature(scene)
    phases = phase_signature(scene)
    # lookup_kinds, or False: no volumes, or no lights to look up (a zero-size array in GLSL)
    volume = state.volumes.kinds if state.volumes is not None and state.volumes.kinds[3] > 0 else False
    equi = equiangular.equiangular_lights(scene, params["light_sampling"])  # once a frame (it reads the bounds)
    mask = equi_mask(scene, params, equi)
    plan = pass_plan(scene, params, state.mapped if volume else (), equi)
    variant = variant_of(scene, plan, state.volumes if volume else None)
    shader = runtime.cached_shader(("raymarch", volume, phases, mask != 0, variant) + signature,
                                   lambda: _create_info(signature, volume, phases, mask != 0, variant))
    res = scene_resources(scene, state.scene, area_points=True)
    grid = state.macro
    steps = int(params["steps"])
    passes = tuple(runtime.output_image(cam.width, cam.height) for _ in range(3)) if len(plan) > 1 \
        else (out, out, out)
    shader.bind()
    res.bind(shader)
    shader.uniform_sampler("macro", state.macro_texture)
    shader.uniform_sampler("occupied", state.occupied)
    shader.uniform_sampler("blue_tile", state.blue)
    shader.uniform_sampler("surface_albedo", state.albedo)
    if volume:
        light_volume.bind(shader, state.volumes)
    shader.uniform_int("steps", steps)
    if not volume or volume[0]:  # compiled out when every light is looked up
        shader.uniform_int("light_steps", int(params["light_steps"]))
    shader.uniform_int("offset_mode", OFFSET_CODE[params["offset"]])
    shader.uniform_int("seed", int(params["seed"]))
    shader.uniform_int("skip", 1 if params["skip"] else 0)
    shader.uniform_float("threshold", float(params["threshold"]))
    shader.uniform_float("macro_lo", (*grid.lo, 0.0))
    shader.uniform_float("macro_cell", (*grid.cell, 0.0))
    shader.uniform_float("macro_dims", (*grid.shape_xyz, 0.0))
    shader.image("result", out)
    shader.image("state_l", passes[0])
    shader.image("state_t", passes[1])
    shader.image("state_e", passes[2])
    if mask:  # compiled out without equiangular lights
        shader.uniform_int("equi_mask", mask)
    env = environment_texture(scene)  # per frame: the prepared state does not depend on the world
    shader.uniform_sampler("environment", env)
    # Pixels whose rays miss the occupied box see no medium (L = 0, T = 1): without meshes
    # and a world image they show the background with alpha 0, so only the rectangle around
    # the box's projection is dispatched (the rest is cleared to that).
    rect = (0, 0, cam.width, cam.height)
    if params["skip"] and not variant.meshes and not variant.environment:
        rect = screen_rect(cam, state.box)
        if rect[2:] != (cam.width, cam.height):
            out.clear(format="FLOAT", value=(*np.asarray(scene.background, np.float32)[:3].tolist(), 0.0))
    shader.uniform_int("rect_origin", rect[:2])
    for k, (phase, begin, end) in enumerate(plan):
        shader.uniform_int("phase_light", phase)
        shader.uniform_int("i_begin", begin)
        shader.uniform_int("i_end", end)
        if not variant.single_pass:
            shader.uniform_int("first_pass", 1 if k == 0 else 0)
            shader.uniform_int("last_pass", 1 if k == len(plan) - 1 else 0)
        if rect[2] > 0 and rect[3] > 0:
            runtime.dispatch(shader, rect[2], rect[3])
    return (res, state, passes, env)  # keep alive until the caller reads the result


def render(scene, params, progress=None, state=None):
    """(H, W, 4) float32 image, row 0 at the top."""
    return runtime.render_with(dispatch, scene, params, state)


GPU = GPUImplementation("raymarch", render=render, prepare=prepare, dispatch=dispatch, tiles=True)
