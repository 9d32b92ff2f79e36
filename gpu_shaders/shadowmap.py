"""GPU family ``shadowmap``: shadow maps rasterised (gpu_shaders/shadow_map_raster.py),
then the camera march in a compute shader (gpu_shaders/shadowmap.glsl, core/methods/shadowmap.py
sample for sample, float32)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gpu
import numpy as np

from ..core.methods.shadowmap import MAX_BOX_SHADOWS, box_shadows_apply, occluder_rows
from ..core.numerics import shadow_maps
from . import runtime, shadow_map_raster
from .family import GPUImplementation
from .raymarch import OFFSET_CODE, add_march_resources, albedo_texture, blue_texture, define_media, media_signature
from .scene_block import (
    FIRST_FREE_SLOT,
    SceneUploads,
    add_scene_resources,
    density_cost,
    scene_resources,
    upload_static,
)

STEPPING_CODE = {"uniform": 0, "shadow": 1}


def _create_info(provider: str = "shadowmap", signature=None, traced: bool = False, search: bool = False,
                 boxes: bool = False):
    """The march shader; provider "dsm" / "tfm" adds dsm.glsl's / tfm.glsl's light_arrival;
    with a media signature (raymarch.media_signature) the media are unrolled, as raymarch
    does (on llvmpipe every branch of a per-sample if-chain costs as if taken); ``traced``
    and ``search`` compile the shadow map's traced edges and the march's edge search
    (defines TRACED_EDGES, EDGE_SEARCH)."""
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    add_march_resources(info)  # slots FIRST_FREE_SLOT + 1, + 2
    info.sampler(FIRST_FREE_SLOT + 3, "FLOAT_2D", "shadow_atlas")
    info.sampler(FIRST_FREE_SLOT + 4, "FLOAT_2D", "shadow_lights")
    info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
    info.image(1, "RGBA32F", "FLOAT_2D", "state_l", qualifiers={"READ", "WRITE"})
    info.image(2, "RGBA32F", "FLOAT_2D", "state_t", qualifiers={"READ", "WRITE"})
    for name in ("steps", "light_steps", "pcf", "edge_search", "stepping", "offset_mode", "seed", "map_size", "i_begin", "i_end"):
        info.push_constant("INT", name)
    info.push_constant("FLOAT", "threshold")
    info.push_constant("FLOAT", "bias")
    provider_glsl = ""
    if provider == "dsm":
        info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "dsm_nodes")
        info.push_constant("INT", "nodes")
        info.push_constant("INT", "bilinear")
        provider_glsl = runtime.glsl("dsm.glsl")
    if provider == "tfm":
        info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "tfm_coeffs")
        for name in ("tfm_size", "tfm_projection", "bilinear"):
            info.push_constant("INT", name)
        provider_glsl = runtime.glsl("tfm.glsl")
    if signature is not None:
        define_media(info, signature)
    if traced:
        info.sampler(FIRST_FREE_SLOT + 5, "FLOAT_2D", "occluders")
        info.define("TRACED_EDGES")
    if search:
        info.define("EDGE_SEARCH")
    if boxes:
        info.define("BOX_SHADOWS")
        info.define("MAX_BOX_SHADOWS", str(MAX_BOX_SHADOWS))
    info.local_group_size(8, 8)
    info.compute_source(runtime.glsl("common/scene.glsl", "common/phase.glsl", "common/march.glsl",
                                     "shadow_lights.glsl") + "\n" + provider_glsl + "\n" + runtime.glsl("shadowmap.glsl"))
    return info


def shader_for(scene, provider: str = "shadowmap", params=None):
    """The compiled march shader for this scene's media kinds and provider (cached); for the
    shadow-map provider, the variant of ``params``' edges and edge_search."""
    sig = media_signature(scene)
    traced = search = boxes = False
    if provider == "shadowmap" and params is not None:
        traced = params.get("edges", "filtered") != "filtered" and bool(scene.meshes)
        search = int(params.get("edge_search", 0)) > 0 and bool(scene.meshes)  # without meshes every V is 1
        boxes = box_shadows_apply(scene, params)
    return runtime.cached_shader(("shadowmap", provider, traced, search, boxes) + sig,
                                 lambda: _create_info(provider, sig, traced, search, boxes))


def light_rows(projections) -> np.ndarray:
    """(6 n, 4) rows of the shadow_lights texture (see shadowmap.glsl)."""
    rows = np.zeros((6 * max(1, len(projections)), 4), np.float32)
    slot = 0
    for k, lp in enumerate(projections):
        if lp is None:
            rows[6 * k + 5] = (-1, 0, 0, 0)
            continue
        rows[6 * k:6 * k + 4] = lp.view_proj.T  # columns
        rows[6 * k + 4] = lp.depth_row()
        rows[6 * k + 5] = (slot, lp.texel, 1.0 if lp.kind == "perspective" else 0.0, 0.0)
        slot += 1
    return rows


def samples_per_pass(scene, params) -> int:
    f = density_cost(scene)
    het = sum(not m.homogeneous for m in scene.media)
    pcf = max(1, int(params["pcf"])) ** 2 * 4
    search = int(params.get("edge_search", 0)) if scene.meshes else 0
    if search:  # the visibility at both ends and the sample, and the bisections
        pcf *= 3 + 2 * search
    per_light = 1 + pcf + int(params["light_steps"]) * het * (1 + f) + len(scene.media)
    per_sample = 2 + f + len(scene.lights) * per_light
    return max(1, runtime.LOOP_BUDGET // per_sample)


@dataclass
class ShadowUploads:
    """What a frame of the shadow methods reuses: the scene's textures, the meshes' albedo,
    the blue-noise tile, the light rows, the map the provider reads (the rasterised shadow
    atlas, a deep-shadow node atlas ...) and the projections; ``textures`` are a provider's
    own, bound by name; ``keep`` what must stay alive with them."""

    scene: SceneUploads
    albedo: object
    blue: object
    lights: object
    map_texture: object
    projections: tuple
    textures: dict = field(default_factory=dict)
    keep: tuple = ()


def uploads(scene, projections, map_texture, textures=None, keep=()) -> ShadowUploads:
    """The uploads every shadow provider shares, around its own map."""
    return ShadowUploads(upload_static(scene), albedo_texture(scene), blue_texture(),
                         runtime.texture_1d_rows(light_rows(projections)), map_texture, tuple(projections),
                         dict(textures or {}), tuple(keep))


def prepare(scene, params, progress=None):
    """(ShadowUploads, info): the shadow maps rasterised on the GPU, and the scene's
    textures: everything but the camera."""
    t = time.perf_counter()
    size = int(params["map_size"])
    projections = tuple(shadow_maps.light_projection(scene, light, size) for light in scene.lights)
    atlas = shadow_map_raster.build(scene, projections)
    textures = {"occluders": runtime.texture_1d_rows(occluder_rows(scene.meshes))} \
        if params.get("edges", "filtered") != "filtered" and scene.meshes else {}
    return (uploads(scene, projections, atlas.texture, textures, keep=(atlas,)),
            {"map_seconds": round(time.perf_counter() - t, 6)})


def dispatch(scene, params, out, state=None):
    state = state or prepare(scene, params)[0]
    return march(shader_for(scene, params=params), scene, params, state, out, samples_per_pass(scene, params))


def _optional(setter, name: str, value) -> None:
    """Set a uniform the compiler may have dropped (light_steps when every medium is a box
    in closed form, pcf and bias when the provider has no shadow map): Blender raises
    ValueError for a uniform the program does not have."""
    try:
        setter(name, value)
    except ValueError:
        pass


def march(shader, scene, params, state: ShadowUploads, out, per_pass, uniforms=None, textures=None):
    """Bind the scene, the light rows, the provider's map (as shadow_atlas) and textures and
    run the march passes into ``out``; ``uniforms`` (integers) and ``textures`` are a
    provider's own for this frame."""
    cam = scene.camera
    res = scene_resources(scene, state.scene)
    steps = int(params["steps"])
    passes = (runtime.output_image(cam.width, cam.height), runtime.output_image(cam.width, cam.height)) \
        if per_pass < steps else (out, out)
    shader.bind()
    res.bind(shader)
    shader.uniform_sampler("blue_tile", state.blue)
    shader.uniform_sampler("surface_albedo", state.albedo)
    shader.uniform_sampler("shadow_atlas", state.map_texture)
    shader.uniform_sampler("shadow_lights", state.lights)
    for name, tex in {**state.textures, **(textures or {})}.items():
        shader.uniform_sampler(name, tex)
    shader.uniform_int("steps", steps)
    _optional(shader.uniform_int, "light_steps", int(params["light_steps"]))
    shader.uniform_int("stepping", STEPPING_CODE[params["stepping"]])
    shader.uniform_int("offset_mode", OFFSET_CODE[params["offset"]])
    shader.uniform_int("seed", int(params["seed"]))
    shader.uniform_int("map_size", int(params["map_size"]))
    shader.uniform_float("threshold", float(params["threshold"]))
    if "pcf" in params:  # the shadow-map provider's
        _optional(shader.uniform_int, "pcf", int(params["pcf"]))
        _optional(shader.uniform_float, "bias", float(params["bias"]))
    _optional(shader.uniform_int, "edge_search", int(params.get("edge_search", 0)))
    for name, value in (uniforms or {}).items():
        shader.uniform_int(name, int(value))
    shader.image("result", out)
    shader.image("state_l", passes[0])
    shader.image("state_t", passes[1])
    for begin in range(0, steps, per_pass):
        shader.uniform_int("i_begin", begin)
        shader.uniform_int("i_end", min(steps, begin + per_pass))
        runtime.dispatch(shader, cam.width, cam.height)
    return (res, state, passes)


def render(scene, params, progress=None, state=None):
    """(H, W, 4) float32 image, row 0 at the top."""
    return runtime.render_with(dispatch, scene, params, state)


GPU = GPUImplementation("shadowmap", render=render, prepare=prepare, dispatch=dispatch)
