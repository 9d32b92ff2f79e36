"""Pack a core Scene into the ``SceneData`` uniform block and its textures.

Mirrors gpu_shaders/common/scene_types.glsl field by field. Sampler slots 0-3 hold the
media's grids (a 1x1x1 zero texture where a medium is not a grid), slot 4 the opaque
triangles; families use slots from FIRST_FREE_SLOT on and uniform block slot 1 for their
own parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from ..core.model.geometry import scene_triangles
from ..core.model.lights import SpotLight, SunLight
from . import runtime

MAX_MEDIA = 4
#: a world's directional samples (core/model/world_light.py: up to 128) and area lights
#: cells (core/model/area_lights.py) fit: 160 x 64 bytes keeps the block under GL's 16 KiB
MAX_LIGHTS = 160
FIRST_FREE_SLOT = 5
#: DensityField.kind -> the KIND_* codes of common/scene_types.glsl
KIND_CODES = {"box": 0, "sphere": 1, "grid": 2, "noise": 3}


def add_scene_resources(info) -> None:
    """Declare the scene block and samplers on a GPUShaderCreateInfo."""
    info.typedef_source(runtime.glsl("common/scene_types.glsl"))
    info.uniform_buf(0, "SceneData", "scene")
    for slot in range(MAX_MEDIA):
        info.sampler(slot, "FLOAT_3D", f"grid{slot}")
    info.sampler(4, "FLOAT_2D", "triangles")


def scene_block(scene, area_points: bool = False) -> np.ndarray:
    """The SceneData block as float32 (std140). area_points: the family draws
    core/model/area_lights.py's cosine points (LIGHT_AREA_POINT, the normal in ``direction``);
    the others refuse them."""
    if len(scene.media) > MAX_MEDIA:
        raise InputError(f"the GPU path takes at most {MAX_MEDIA} media, the scene has {len(scene.media)}")
    drawn = ("sun", "point", "spot", "world_sample") + (("area_point",) if area_points else ())
    odd = [light.kind for light in scene.lights if getattr(light, "kind", "") not in drawn]
    if odd:  # e.g. core/model/area_lights.py's cosine points: the numpy core draws them
        raise InputError(f"the GPU path draws sun, point and spot lights only, not {odd[0]} lights")
    if len(scene.lights) > MAX_LIGHTS:
        raise InputError(f"the GPU path takes at most {MAX_LIGHTS} lights, the scene has {len(scene.lights)}")
    cam = scene.camera
    m = cam.pixel_to_direction()
    lo, hi = scene.bounds()
    n_tris = sum(len(mesh.faces) for mesh in scene.meshes)
    b = runtime.Std140()
    b.vec4(cam.position).vec4(m[:, 0]).vec4(m[:, 1]).vec4(m[:, 2])
    b.vec4(cam.width, cam.height, cam.clip_start, cam.clip_end)
    b.vec4(scene.background).vec4(len(scene.media), len(scene.lights), n_tris).vec4(lo).vec4(hi)
    for med in scene.media:
        dens = med.density
        rec = dens.packed()
        b.vec4(KIND_CODES[dens.kind], med.g, rec.value, rec.falloff).vec4(med.sigma_s).vec4(med.sigma_a)
        mlo, mhi = dens.bounds()
        b.vec4(mlo).vec4(mhi).vec4(*rec.extra)
        b.mat4(rec.world_to_index).vec4(*rec.grid_shape).vec4(med.emission_rgb).vec4(*med.phase.code)
    b.zeros(13 * (MAX_MEDIA - len(scene.media)))  # MediumData is 13 vec4s
    for light in scene.lights:
        if isinstance(light, SunLight):
            b.vec4(0).vec4().vec4(light.direction).vec4(light.irradiance)
        elif isinstance(light, SpotLight):
            cos_half = np.cos(0.5 * light.spot_size)
            b.vec4(2, cos_half, (1 - cos_half) * light.blend).vec4(light.position)
            b.vec4(light.direction).vec4(light.intensity)
        elif getattr(light, "kind", "") == "area_point":
            b.vec4(3).vec4(light.position).vec4(light.normal).vec4(light.intensity)
        else:
            b.vec4(1).vec4(light.position).vec4().vec4(light.intensity)
    b.zeros(4 * (MAX_LIGHTS - len(scene.lights)))
    b.vec4(*cam.tile_origin, *cam.full_size)  # a crop (Camera.crop) shades the full image's pixels
    return b.array()


@dataclass
class SceneUploads:
    """The scene's textures (grids, opaque triangles): uploaded once per prepared state
    and reused by every frame; the camera lives in the per-frame block."""

    grids: list = field(default_factory=list)
    triangles: object = None


def upload_static(scene) -> SceneUploads:
    """Upload what does not change with the camera: each grid medium's 3D texture (a
    1x1x1 zero texture in the other slots) and the triangles of the opaque meshes."""
    empty = None
    grids = []
    for slot in range(MAX_MEDIA):
        med = scene.media[slot] if slot < len(scene.media) else None
        if med is not None and med.density.voxels is not None:
            grids.append(runtime.texture_3d(med.density.voxels))
        else:
            empty = empty or runtime.texture_3d(np.zeros((1, 1, 1), np.float32))
            grids.append(empty)
    tris, _ = scene_triangles(scene.meshes)
    rows = np.zeros((max(1, 3 * len(tris)), 4), np.float32)
    rows[: 3 * len(tris), :3] = tris.reshape(-1, 3)
    return SceneUploads(grids, runtime.texture_1d_rows(rows))


@dataclass
class SceneResources:
    """The scene as one frame's shaders see it: the per-frame block (camera included) and
    the uploads. Keep it alive while shaders use it."""

    ubo: object
    uploads: SceneUploads

    def bind(self, shader) -> None:
        shader.uniform_block("scene", self.ubo)
        for slot, tex in enumerate(self.uploads.grids):
            shader.uniform_sampler(f"grid{slot}", tex)
        shader.uniform_sampler("triangles", self.uploads.triangles)


def scene_resources(scene, uploads: SceneUploads | None = None, area_points: bool = False) -> SceneResources:
    """This frame's block over ``uploads`` (uploaded now when None)."""
    return SceneResources(runtime.uniform_buffer(scene_block(scene, area_points)), uploads or upload_static(scene))


def density_cost(scene) -> int:
    """Loop iterations of one extinction() call (noise fields loop over octaves and corners)."""
    return sum(m.density.sample_cost for m in scene.media)
