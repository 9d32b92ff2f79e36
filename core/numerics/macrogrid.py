"""A coarse grid of the largest extinction per cell, for empty-space skipping.

The media's bounding box is cut into cells of about ``cell_voxels`` voxels (or 1/16 of the
box where no grid sets the scale). Each cell stores an upper bound of the total extinction
max_c sigma_t (1/m) anywhere in it, conservative for trilinear sampling (a grid cell's bound
covers every voxel whose interpolation footprint reaches it). A marcher may skip a sample
whose cell holds exactly 0: the density there is exactly 0, so skipping changes nothing
(core/methods/raymarch.py and gpu_shaders/common/march.glsl use it so; the skip test checks it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class MacroGrid:
    """data: float32 (nz, ny, nx) bounds of max sigma_t per cell (1/m);
    lo: world corner (metres); cell: cell size per axis (metres)."""

    data: np.ndarray = field(repr=False)
    lo: np.ndarray
    cell: np.ndarray

    @property
    def shape_xyz(self):
        nz, ny, nx = self.data.shape
        return nx, ny, nz

    def cell_index(self, x: np.ndarray) -> np.ndarray:
        """Integer cell (i, j, k) of world points x (..., 3), clamped to the grid. The GLSL
        computes the same floor((x - lo) / cell)."""
        n = np.array(self.shape_xyz)
        return np.clip(np.floor((np.asarray(x, float) - self.lo) / self.cell).astype(np.int64), 0, n - 1)

    def lookup(self, x: np.ndarray) -> np.ndarray:
        """The bound (...) at world points x (..., 3)."""
        i = self.cell_index(x)
        return self.data[i[..., 2], i[..., 1], i[..., 0]]

    def occupied(self, x: np.ndarray) -> np.ndarray:
        return self.lookup(x) > 0.0


def _cell_boxes(lo, cell, shape_xyz):
    nx, ny, nz = shape_xyz
    idx = np.stack(np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij"), -1)[..., ::-1]
    clo = lo + idx * cell
    return clo, clo + cell  # (nz, ny, nx, 3) each


def build(scene, cell_voxels: int = 4, max_cells: int = 32) -> MacroGrid:
    """The macro grid of a scene's media (max sigma_t over RGB, 1/m)."""
    lo, hi = scene.bounds()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ext = hi - lo
    size = scene.min_feature_size() * cell_voxels
    # Grow the cells slightly so the box edges fall inside the last cell.
    n = np.clip(np.ceil(ext / size).astype(int), 1, max_cells)
    cell = ext / n * (1.0 + 1e-6)
    clo, chi = _cell_boxes(lo, cell, tuple(n))
    # Slightly grown cells: the GPU computes cell indices in float32.
    glo, ghi = clo - 1e-4 * cell, chi + 1e-4 * cell
    bound = np.zeros(clo.shape[:-1], np.float32)
    for med in scene.media:
        # an emitting medium is occupied even where it does not extinguish
        st = max(float(np.max(med.sigma_t)), float(np.max(med.emission_rgb)))
        bound += (med.density.cell_bound(glo, ghi) * st).astype(np.float32)
    return MacroGrid(bound, lo, cell)
