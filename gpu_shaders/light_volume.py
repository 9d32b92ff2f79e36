"""The light-transmittance volumes of core/numerics/light_volume.py on the GPU: one R32F 3D
texture (linear filtering, the light slots stacked along z) and the per-light rows that
gpu_shaders/light_volume.glsl reads (layout there)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.numerics.light_volume import LightVolume
from . import runtime
from .scene_block import FIRST_FREE_SLOT

VOLUME_SLOT = FIRST_FREE_SLOT + 4  # raymarch binds macro, blue_tile, surface_albedo, environment at + 0..3
ROWS_SLOT = FIRST_FREE_SLOT + 5


def add_resources(info) -> None:
    """The samplers of light_volume.glsl, and its define."""
    info.sampler(VOLUME_SLOT, "FLOAT_3D", "light_volume")
    info.sampler(ROWS_SLOT, "FLOAT_2D", "light_volume_rows")
    info.define("LIGHT_VOLUME", "1")


def rows(volumes) -> np.ndarray:
    """(7 n, 4) float32 rows, 7 per light (see light_volume.glsl); slot -1: no volume."""
    out = np.zeros((7 * max(1, len(volumes)), 4), np.float32)
    slots = sum(v is not None for v in volumes)
    slot = 0
    for k, vol in enumerate(volumes):
        if vol is None:
            out[7 * k + 5] = (-1, 0, 0, 0)
            continue
        lp = vol.projection
        out[7 * k:7 * k + 4] = lp.view_proj.T  # columns
        out[7 * k + 4] = lp.depth_row()
        out[7 * k + 5] = (slot, vol.z0, vol.z1, vol.slices)
        out[7 * k + 6] = (lp.texel, 1.0 if lp.kind == "perspective" else 0.0, vol.slice_width, slots)
        slot += 1
    return out


@dataclass
class VolumeUploads:
    """The 3D texture of every light's volume, the rows, the slices per slot, slot count."""

    texture: object
    rows: object
    slices: int
    slots: int


def upload(volumes) -> VolumeUploads:
    mapped: list[LightVolume] = [v for v in volumes if v is not None]
    if not mapped:
        data = np.ones((1, 1, 1), np.float32)
        slices = 1
    else:
        sizes = {v.data.shape for v in mapped}
        assert len(sizes) == 1, sizes  # one light_map_size and light_slices for all lights
        slices = mapped[0].slices
        data = np.concatenate([v.data for v in mapped], axis=0)  # (slots S, size, size): z, y, x
    tex = runtime.texture_3d(data)
    return VolumeUploads(tex, runtime.texture_1d_rows(rows(volumes)), slices, max(1, len(mapped)))


def bind(shader, up: VolumeUploads) -> None:
    shader.uniform_sampler("light_volume", up.texture)
    shader.uniform_sampler("light_volume_rows", up.rows)
