"""Grids larger than the GPU budget: the coarsest mip level that fits, said in a warning.

``runtime.MAX_TEXTURE_3D_VOXELS`` bounds what one 3D texture may hold (bytes = 4 x voxels).
A medium whose grid exceeds it is rendered on the GPU from its block-averaged level
(VoxelGrid.block_averaged: k = 2, 4, ... until it fits), and the render says so; the numpy
core keeps the full grid. The coarse level of a grid is computed once per process (a 512^3
grid takes a few seconds to average) and kept while the grid lives.
"""

from __future__ import annotations

import dataclasses

from . import runtime

_coarse: dict = {}  # id(grid) -> (grid, coarse grid, k); the grid is held so its id stays unique


def coarse_level(grid, max_voxels: int):
    """(grid itself or its coarsest-needed block average, k) so that it holds at most
    ``max_voxels`` voxels."""
    if grid.data.size <= max_voxels:
        return grid, 1
    hit = _coarse.get(id(grid))
    if hit is not None and hit[0] is grid:
        return hit[1], hit[2]
    k = 2
    while True:
        coarse = grid.block_averaged(k)
        if coarse.data.size <= max_voxels:
            break
        k *= 2
    if len(_coarse) >= 2:  # the last two large grids (a scene and its edit)
        _coarse.pop(next(iter(_coarse)))
    _coarse[id(grid)] = (grid, coarse, k)
    return coarse, k


def fit_scene(scene, max_voxels: int | None = None):
    """(scene with every grid within the GPU budget, warnings naming what was coarsened)."""
    if scene is None:  # a sky: no media
        return scene, []
    limit = runtime.MAX_TEXTURE_3D_VOXELS if max_voxels is None else max_voxels
    media, warnings = [], []
    for med in scene.media:
        voxels = getattr(med.density, "voxels", None)
        if voxels is None or voxels.size <= limit:
            media.append(med)
            continue
        coarse, k = coarse_level(med.density, limit)
        nx, ny, nz = med.density.shape_xyz
        cx, cy, cz = coarse.shape_xyz
        warnings.append(f"medium '{med.name}': its {nx}x{ny}x{nz} grid exceeds the GPU budget of "
                        f"{limit} voxels ({4 * limit / 2**20:.0f} MiB); the GPU renders its {k}x coarser "
                        f"level ({cx}x{cy}x{cz}), the numpy core the full grid")
        media.append(dataclasses.replace(med, density=coarse))
    if not warnings:
        return scene, []
    return dataclasses.replace(scene, media=tuple(media)), warnings
