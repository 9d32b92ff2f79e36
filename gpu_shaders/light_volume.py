"""The light-transmittance volumes of core/numerics/light_volume.py on the GPU: one R16F 3D
texture (linear filtering, the light slots stacked along z) and the per-light rows that
gpu_shaders/light_volume.glsl reads (layout there), in a uniform block: on llvmpipe a row
read from a texture is a gather per invocation (setting up the lookup along a 256x256
frame's rays from 8 texel reads cost 6 ms of CPU), a uniform read is one load."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.numerics.light_volume import CubeVolume, LightVolume
from . import runtime
from .scene_block import FIRST_FREE_SLOT

VOLUME_SLOT = FIRST_FREE_SLOT + 4  # raymarch binds macro, blue_tile, surface_albedo, environment at + 0..3
ROWS_UBO_SLOT = 1  # the scene block is uniform buffer 0


def lookup_kinds(volumes) -> tuple[bool, bool, bool, int]:
    """(march, cube, along, lights): whether some light has no volume (its light march), a
    cube (a point light) or one volume (a sun or spot), and the number of lights: what
    light_volume.glsl compiles in."""
    return (any(v is None for v in volumes), any(isinstance(v, CubeVolume) for v in volumes),
            any(isinstance(v, LightVolume) for v in volumes), len(volumes))


def orthographic(volumes) -> bool:
    """Whether every sun's or spot's volume is orthographic (suns only): light_volume.glsl's
    lookup along a ray then needs no perspective divide (w = 1 exactly)."""
    return all(v.projection.kind != "perspective" for v in volumes if isinstance(v, LightVolume))


def add_resources(info, kinds, ortho: bool = False) -> None:
    """The sampler and uniform block of light_volume.glsl, and its defines (``kinds`` from
    lookup_kinds, ``ortho`` from orthographic)."""
    info.sampler(VOLUME_SLOT, "FLOAT_3D", "light_volume")
    info.uniform_buf(ROWS_UBO_SLOT, "vec4", f"lv_rows[{MAX_ROWS}]")
    info.define("LIGHT_VOLUME", "1")
    for name, on in zip(("LV_HAS_MARCH", "LV_HAS_CUBE", "LV_HAS_ALONG"), kinds):
        info.define(name, "1" if on else "0")
    info.define("LV_LIGHTS", str(int(kinds[3])))
    info.define("LV_ORTHO", "1" if ortho else "0")


#: the texture format of the volumes
FORMAT = "R16F"
HEADER = 8  # common/scene_types.glsl MAX_LIGHTS: one header row per light
MAX_ROWS = HEADER + 7 * 6 * HEADER  # every light a point light's cube of six entries


def faces(volumes) -> list:
    """Every LightVolume in slot order: a light's own, or its cube's six faces."""
    out = []
    for vol in volumes:
        if isinstance(vol, CubeVolume):
            out += list(vol.faces)
        elif vol is not None:
            out.append(vol)
    return out


def rows(volumes) -> np.ndarray:
    """(HEADER + 7 entries, 4) float32 rows (see light_volume.glsl): per light a header
    (first entry or -1, 1 for a cube), then 7 texels per entry (one light volume: a sun's,
    a spot's, or one cube face)."""
    if len(volumes) > HEADER:
        raise InputError(f"the GPU light volumes hold at most {HEADER} lights, got {len(volumes)}")
    entries = faces(volumes)
    out = np.zeros((HEADER + 7 * max(1, len(entries)), 4), np.float32)
    out[:HEADER, 0] = -1.0
    e = 0
    for k, vol in enumerate(volumes):
        if vol is None:
            continue
        out[k] = (e, 1.0 if isinstance(vol, CubeVolume) else 0.0, 0.0, 0.0)
        e += 6 if isinstance(vol, CubeVolume) else 1
    for slot, vol in enumerate(entries):
        lp, r = vol.projection, HEADER + 7 * slot
        out[r:r + 4] = lp.view_proj.T  # columns
        out[r + 4] = lp.depth_row()
        out[r + 5] = (slot, vol.z0, vol.z1, vol.slices)
        out[r + 6] = (lp.texel, 1.0 if lp.kind == "perspective" else 0.0, vol.slice_width, len(entries))
    return out


@dataclass
class VolumeUploads:
    """The 3D texture of every light's volume, the rows, the slices per slot, slot count."""

    texture: object
    rows: object  # GPUUniformBuf of MAX_ROWS vec4
    slices: int
    slots: int
    kinds: tuple  # lookup_kinds
    ortho: bool = False  # orthographic


def upload(volumes) -> VolumeUploads:
    mapped: list[LightVolume] = faces(volumes)
    if not mapped:
        data = np.ones((1, 1, 1), np.float32)
        slices = 1
    else:
        sizes = {v.data.shape for v in mapped}
        assert len(sizes) == 1, sizes  # one light_map_size and light_slices for all lights
        slices = mapped[0].slices
        data = np.concatenate([v.data for v in mapped], axis=0)  # (slots S, size, size): z, y, x
    # transmittance in [0, 1] as half floats (11-bit mantissa, under 5e-4 relative): half the
    # memory of R32F, and the frame's lookups miss the cache less (cloud 256^2, a 256^2 x 128
    # grid: 28 -> 26 ms CPU per frame; images within 2e-6 relative RMSE of R32F)
    tex = runtime.texture_3d(data, FORMAT)
    table = np.zeros((MAX_ROWS, 4), np.float32)
    r = rows(volumes)
    table[:len(r)] = r
    return VolumeUploads(tex, runtime.uniform_buffer(table.ravel()), slices, max(1, len(mapped)),
                         lookup_kinds(volumes), orthographic(volumes))


def bind(shader, up: VolumeUploads) -> None:
    shader.uniform_sampler("light_volume", up.texture)
    shader.uniform_block("lv_rows", up.rows)
