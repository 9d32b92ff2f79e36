"""OpenVDB files and Blender Volume objects to the core's VoxelGrid.

Blender bundles the ``openvdb`` module; in the bpy wheel it is importable only after
``bpy.utils.expose_bundled_modules()``. ``copyToArray`` fills an array whose axis 0 is x,
so the dense block is transposed to the core's (z, y, x) layout.

A grid whose dense float32 copy would exceed the memory budget is read in slabs and
block-averaged (downsampled) with a warning; NaN, infinite and negative voxels are set to 0
with a warning that counts them.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.model.media import VoxelGrid, sanitize_density

DEFAULT_BUDGET_BYTES = 512 * 1024 * 1024
FLOAT_GRID_TYPES = ("FloatGrid", "DoubleGrid")


@dataclass
class LoadedVolume:
    grid: VoxelGrid
    name: str
    warnings: list[str] = field(default_factory=list)
    source_shape_xyz: tuple = ()
    downsample: int = 1


def openvdb_module():
    import bpy

    bpy.utils.expose_bundled_modules()
    import openvdb

    return openvdb


def _transform_matrix(transform) -> np.ndarray:
    """4x4 index-to-world matrix of a linear OpenVDB transform."""
    origin = np.array(transform.indexToWorld((0.0, 0.0, 0.0)), float)
    m = np.eye(4)
    for axis in range(3):
        e = [0.0, 0.0, 0.0]
        e[axis] = 1.0
        m[:3, axis] = np.array(transform.indexToWorld(tuple(e)), float) - origin
    m[:3, 3] = origin
    return m


def _dense_block(grid, lo, shape_xyz, factor: int, dtype) -> np.ndarray:
    """The active bounding box as float32 (nz, ny, nx), block-averaged by ``factor``."""
    nx, ny, nz = shape_xyz
    if factor == 1:
        arr = np.zeros((nx, ny, nz), dtype)
        grid.copyToArray(arr, ijk=tuple(int(v) for v in lo))
        return np.ascontiguousarray(arr.transpose(2, 1, 0), dtype=np.float32)
    rx, ry, rz = (math.ceil(n / factor) for n in shape_xyz)
    out = np.zeros((rz, ry, rx), np.float32)
    slab = np.zeros((factor, ry * factor, rz * factor), dtype)
    for bx in range(rx):
        slab[:] = 0
        grid.copyToArray(slab, ijk=(int(lo[0]) + bx * factor, int(lo[1]), int(lo[2])))
        # NaN stays NaN through the mean and is repaired (and counted) by sanitize_density.
        blocks = slab.reshape(factor, ry, factor, rz, factor).mean(axis=(0, 2, 4))
        out[:, :, bx] = blocks.T
    return out


def read_vdb(path, grid_name: str = "density", budget_bytes: int = DEFAULT_BUDGET_BYTES) -> LoadedVolume:
    """Load one Float or Double grid of a .vdb file into a VoxelGrid (world metres)."""
    path = Path(path)
    if not budget_bytes > 0:
        raise InputError(f"the memory budget must be more than 0 MiB, got {budget_bytes / 2**20:g}")
    if not path.exists():
        raise InputError(f"no such file: '{path}'")
    if path.is_dir():
        raise InputError(f"'{path}' is a folder, not a VDB file")
    openvdb = openvdb_module()
    try:
        grids, _meta = openvdb.readAll(str(path))
    except Exception as exc:  # noqa: BLE001 (openvdb raises its own IOError/ValueError/RuntimeError types)
        raise InputError(f"'{path}' is not a readable OpenVDB file ({exc})") from None
    try:
        return _load_grid(path, grids, grid_name, budget_bytes)
    finally:
        del grids  # release nanobind instances before exit


def _load_grid(path, grids, grid_name, budget_bytes) -> LoadedVolume:
    described = [f"{g.name} ({type(g).__name__})" for g in grids]
    floats = [g for g in grids if type(g).__name__ in FLOAT_GRID_TYPES]
    if not floats:
        raise InputError(f"'{path.name}' has no Float or Double grid (found: {', '.join(described) or 'no grids'})")
    chosen = next((g for g in floats if g.name == grid_name), None)
    if chosen is None:
        raise InputError(f"'{path.name}' has no float grid named '{grid_name}' "
                         f"(float grids: {', '.join(g.name for g in floats)})")
    if chosen.activeVoxelCount() == 0 or chosen.empty():
        raise InputError(f"grid '{grid_name}' in '{path.name}' is empty (no active voxels)")
    warnings = []
    if chosen.gridClass not in ("fog volume", "unknown"):
        warnings.append(f"grid '{grid_name}' is a {chosen.gridClass}; its values are used as density")
    lo, hi = (np.array(v) for v in chosen.evalActiveVoxelBoundingBox())
    shape_xyz = tuple(int(v) for v in hi - lo + 1)
    n_voxels = int(np.prod(shape_xyz, dtype=np.int64))
    factor = 1
    if n_voxels * 4 > budget_bytes:
        factor = math.ceil((n_voxels * 4 / budget_bytes) ** (1.0 / 3.0))
        while math.prod(math.ceil(n / factor) for n in shape_xyz) * 4 > budget_bytes:
            factor += 1
        warnings.append(f"grid '{grid_name}' ({'x'.join(map(str, shape_xyz))} voxels, "
                        f"{n_voxels * 4 / 2**20:.0f} MiB as float32) exceeds the memory budget of "
                        f"{budget_bytes / 2**20:.0f} MiB: downsampled {factor}x per axis")
    dtype = np.float64 if type(chosen).__name__ == "DoubleGrid" else np.float32
    dense = _dense_block(chosen, lo, shape_xyz, factor, dtype)
    dense, report = sanitize_density(dense)
    warnings += [f"grid '{grid_name}': {m}" for m in report.messages()]
    try:
        m_vdb = _transform_matrix(chosen.transform)
    except Exception as exc:  # noqa: BLE001 (any failure of openvdb's transform API is the file's)
        raise InputError(f"grid '{grid_name}' has a transform this reader cannot use ({exc})") from None
    # Our index (i, j, k) is the centre of block lo + factor * (i, j, k) ... + factor - 1.
    block = np.eye(4)
    block[:3, :3] *= factor
    block[:3, 3] = lo + (factor - 1) / 2.0
    grid = VoxelGrid.from_array(dense, m_vdb @ block)
    return LoadedVolume(grid, grid_name, warnings, shape_xyz, factor)


def write_vdb(path, data_zyx: np.ndarray, index_to_world=None, name: str = "density",
              double: bool = False) -> Path:
    """Write a dense (nz, ny, nx) array as a fog-volume grid (tests, exports)."""
    openvdb = openvdb_module()
    grid = openvdb.DoubleGrid() if double else openvdb.FloatGrid()
    grid.copyFromArray(np.ascontiguousarray(np.asarray(data_zyx).transpose(2, 1, 0),
                                            dtype=np.float64 if double else np.float32))
    grid.name = name
    grid.gridClass = openvdb.GridClass.FOG_VOLUME if hasattr(openvdb, "GridClass") else "fog volume"
    m = np.eye(4) if index_to_world is None else np.asarray(index_to_world, float)
    grid.transform = openvdb.createLinearTransform(m.T.tolist())
    openvdb.write(str(path), grids=[grid])
    del grid
    return Path(path)


def read_volume_object(obj, depsgraph, grid_name: str = "density",
                       budget_bytes: int = DEFAULT_BUDGET_BYTES) -> LoadedVolume:
    """A Blender Volume object (also one evaluated by Geometry Nodes), in world space."""
    if obj is None or obj.type != "VOLUME":
        raise InputError("the active object is not a Volume object")
    volume = obj.evaluated_get(depsgraph).data
    volume.grids.load()
    if len(volume.grids) == 0:
        raise InputError(f"volume '{obj.name}' has no grids (is its file missing?)")
    fd, tmp = tempfile.mkstemp(suffix=".vdb", prefix="pm_volume_")
    os.close(fd)
    try:
        if not volume.grids.save(tmp):
            raise InputError(f"volume '{obj.name}' could not be saved for reading")
        loaded = read_vdb(tmp, grid_name, budget_bytes)
    finally:
        os.unlink(tmp)
    world = np.array(obj.matrix_world, float)
    loaded.grid = VoxelGrid(loaded.grid.data, world @ loaded.grid.index_to_world)
    return loaded
