"""Grids beyond the GPU budget: the coarsest level that fits (gpu_shaders/grid_budget.py),
and a sparse 512^3 VDB from import to image (slow)."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core.model import builtin_scenes
from participating_media.core.model.media import VoxelGrid


def test_block_averaging_keeps_the_mass_and_the_placement():
    rng = np.random.default_rng(3)
    data = rng.random((20, 18, 22)).astype(np.float32)
    m = np.diag([0.1, 0.2, 0.15, 1.0])
    m[:3, 3] = (1.0, -2.0, 0.5)
    fine = VoxelGrid.from_array(data, m)
    coarse = fine.block_averaged(2)
    assert coarse.shape_xyz == (11 + 2, 9 + 2, 10 + 2)
    # the mass (density x voxel volume) is the same
    vol = lambda g: abs(np.linalg.det(g.index_to_world[:3, :3]))
    assert np.isclose(coarse.data.sum() * vol(coarse), fine.data.sum() * vol(fine), rtol=1e-5)
    # coarse voxel 0 (padded index 1) sits at the centre of fine voxels 0 and 1
    centre = coarse.index_to_world @ np.array([1.0, 1.0, 1.0, 1.0])
    fine_centre = fine.index_to_world @ np.array([1.5, 1.5, 1.5, 1.0])
    np.testing.assert_allclose(centre, fine_centre)
    assert np.isclose(coarse.data[1, 1, 1], data[:2, :2, :2].mean(), rtol=1e-5)


def test_a_grid_beyond_the_gpu_budget_renders_its_coarser_level_and_says_so(gpu, monkeypatch):
    from participating_media.gpu_shaders import grid_budget, runtime
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("smoke", 32)
    monkeypatch.setattr(runtime, "MAX_TEXTURE_3D_VOXELS", 40_000)  # smoke's 66^3 is 287,496
    p = {"steps": 48, "light_steps": 8}
    g = pipeline.render(scene, "raymarch", "gpu", p)
    assert g.device == "gpu"
    assert any("exceeds the GPU budget" in w and "2x coarser" in w for w in g.warnings), g.warnings
    coarse_scene, _ = grid_budget.fit_scene(scene, 40_000)
    assert coarse_scene.media[0].density.data.size <= 40_000
    cpu_coarse = pipeline.render(coarse_scene, "raymarch", "cpu", p)
    cpu_full = pipeline.render(scene, "raymarch", "cpu", p)
    assert not any("GPU budget" in w for w in cpu_full.warnings)  # numpy keeps the full grid
    mask = cpu_full.image[..., 3] > 1e-3
    # the GPU drew the coarse level (not the full grid), and the coarse level is close to the full one
    assert rel_rmse(g.image, cpu_coarse.image, mask) < 5e-3
    assert 5e-3 < rel_rmse(cpu_coarse.image, cpu_full.image, mask) < 0.15


@pytest.mark.slow
def test_a_sparse_512_cubed_vdb_imports_and_renders(gpu, tmp_path):
    """A 512^3 bounding box holding a few dense blobs (sparse: ~2% active): it imports within
    the memory budget at full resolution, and raymarch renders it on the GPU from the
    coarser level that fits, saying so."""
    import time

    from participating_media.operators import pipeline
    from participating_media.operators.vdb_io import openvdb_module, read_vdb

    vdb = openvdb_module()
    grid = vdb.FloatGrid()
    grid.name = "density"
    grid.gridClass = vdb.GridClass.FOG_VOLUME
    rng = np.random.default_rng(5)
    blob = np.clip(1.0 - np.linalg.norm(np.mgrid[-1:1:64j, -1:1:64j, -1:1:64j], axis=0), 0, None).astype(np.float32)
    for corner in [(0, 0, 0), (448, 448, 448)] + [tuple(rng.integers(0, 448, 3)) for _ in range(6)]:
        grid.copyFromArray(blob, ijk=tuple(int(c) for c in corner), tolerance=0.0)
    grid.transform = vdb.createLinearTransform(voxelSize=2.0 / 512)
    path = tmp_path / "sparse512.vdb"
    vdb.write(str(path), grids=[grid])
    t = time.perf_counter()
    loaded = read_vdb(path)
    import_seconds = time.perf_counter() - t
    assert loaded.downsample == 1 and min(loaded.source_shape_xyz) >= 500  # full resolution
    from participating_media.core.model.framing import framed_scene
    from participating_media.core.model.media import Medium

    scene = framed_scene([Medium.from_principled(loaded.grid, color=0.8, density_scale=20.0)], 256, 256)
    t = time.perf_counter()
    result = pipeline.render(scene, "raymarch", "gpu", {"steps": 128, "light_steps": 16})
    first_seconds = time.perf_counter() - t
    t = time.perf_counter()
    again = pipeline.render(scene, "raymarch", "gpu", {"steps": 128, "light_steps": 16})
    print(f"\n512^3 sparse VDB: import {import_seconds:.1f} s, first GPU frame {first_seconds:.1f} s "
          f"(coarse level and upload included), next frame {time.perf_counter() - t:.1f} s at 256x256")
    assert result.device == "gpu" and again.device == "gpu"
    assert any("2x coarser" in w for w in result.warnings), result.warnings
    assert np.isfinite(result.image).all() and (result.image[..., 3] > 0.01).sum() > 500
