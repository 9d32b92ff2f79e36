"""Which objects Cycles renders, and the media their volumes become.

Render visibility (what Cycles renders, not what the viewport shows):
- an object renders when ``hide_render`` is off and it sits in at least one collection of
  the view layer that is not excluded and whose chain of collections has no
  ``hide_render``; the viewport-only switches (the eye icon ``hide_get``, the monitor icon
  ``hide_viewport``) do not matter;
- instances (Geometry Nodes output such as Mesh to Volume on a mesh object, collection
  instances) come from ``depsgraph.object_instances`` and render when their parent does;
- ray visibility: a light whose ``visible_volume_scatter`` is off lights no medium (it is
  skipped); a volume invisible to camera or shadow rays is reported (the methods cannot
  hide a medium from some rays only).

The viewport depsgraph of the bpy module does not evaluate an object hidden in the viewport
(monitor icon); such an object is read from its original data, and one with modifiers is
reported.

Volumes (``volume_media``): every float grid of the evaluated Volume is read
(``vdb_io``), resampled onto the lattice of the largest one, and the material's node graph
(``volume_material``) is evaluated per voxel. In Object render space Cycles multiplies
every coefficient by 1 / |M (1, 1, 1) / sqrt(3)| with M the object's 3x3 transform
(Cycles' object_volume_density); World space leaves them as they are. The step size Cycles
derives from the space only matters to its biased ray marcher, not to its default unbiased
integrator. Per-voxel coefficients whose colour varies from voxel to voxel become several
media sharing the lattice (``media_from_coefficients``): a sum of media is exact, since
extinction and in-scattering add, and every closure has the same phase.

Measured with Cycles in bpy 5.2.3 (tests/test_blender_scenes_cycles.py): a Volume without
a material (Blender's own Import OpenVDB makes one; so does Mesh to Volume without Set
Material) renders as Cycles' default volume, which is a Principled Volume with its
defaults reading the grid ``density`` (Color 0.5, Density 1, black Absorption, g 0): the
same image to the last digit as that material written out. (In a scene with no light and
no world at all, Cycles renders such a volume fully transparent; nothing is lit there
anyway.)
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np

from ..core.errors import InputError
from ..core.model.media import Medium, VoxelGrid
from .vdb_io import DEFAULT_BUDGET_BYTES, openvdb_module
from .volume_material import volume_coefficients


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], float)


# --------------------------------------------------------------------------- visibility


def _collection_paths(layer_collection, obj, chain=()):
    """Yield, for each layer collection holding ``obj``, the chain of layer collections
    from the scene's root down to it."""
    chain = chain + (layer_collection,)
    if obj.name in layer_collection.collection.objects:
        yield chain
    for child in layer_collection.children:
        yield from _collection_paths(child, obj, chain)


def render_visible(obj, view_layer) -> tuple[bool, str]:
    """(renders, why not) for an original object in ``view_layer``, as Cycles decides."""
    if obj.hide_render:
        return False, "hidden for render (hide_render)"
    reasons = []
    for chain in _collection_paths(view_layer.layer_collection, obj):
        excluded = next((lc for lc in chain if lc.exclude), None)
        hidden = next((lc for lc in chain if lc.collection.hide_render), None)
        if excluded is None and hidden is None:
            return True, ""
        reasons.append(f"collection '{(excluded or hidden).name}' is "
                       + ("excluded from the view layer" if excluded else "hidden for render"))
    return False, "; ".join(reasons) or "not in the view layer"


# --------------------------------------------------------------------------- grids


def object_space_density_scale(matrix_world) -> float:
    """Cycles' Object-space density factor 1 / |M (1,1,1)/sqrt(3)| (M the 3x3 part)."""
    m = np.asarray(matrix_world, float)[:3, :3]
    return 1.0 / float(np.linalg.norm(m @ (np.ones(3) / math.sqrt(3.0))))


def read_volume_grids(volume_data, where: str, budget_bytes: int, warnings: list[str]):
    """Every float grid of an (evaluated) Volume datablock, in the volume's own object
    space: (lattice VoxelGrid of the largest grid, {name: array on its padded lattice})."""
    from .vdb_io import _load_grid

    volume_data.grids.load()
    names = [g.name for g in volume_data.grids if g.data_type in ("FLOAT", "DOUBLE")]
    others = [f"{g.name} ({g.data_type.lower()})" for g in volume_data.grids if g.data_type not in ("FLOAT", "DOUBLE")]
    if others:
        warnings.append(f"{where}: grids {', '.join(others)} are not float grids; not read")
    if not names:
        return None, {}
    fd, tmp = tempfile.mkstemp(suffix=".vdb", prefix="pm_volume_")
    os.close(fd)
    loaded = {}
    try:
        if not volume_data.grids.save(tmp):
            warnings.append(f"{where}: its grids could not be saved for reading; skipped")
            return None, {}
        openvdb = openvdb_module()
        grids, _meta = openvdb.readAll(tmp)
        try:
            from pathlib import Path

            for name in names:
                try:
                    lv = _load_grid(Path(tmp), grids, name, budget_bytes)
                except InputError as exc:  # an empty grid reads as absent, with its reason
                    warnings.append(f"{where}: grid '{name}': {exc}")
                    continue
                warnings += [f"{where}: {w}" for w in lv.warnings]
                loaded[name] = lv.grid
        finally:
            del grids
    finally:
        os.unlink(tmp)
    if not loaded:
        return None, {}
    lattice = max(loaded.values(), key=lambda g: g.data.size)
    arrays = {}
    for name, g in loaded.items():
        same = g.data.shape == lattice.data.shape and np.allclose(g.index_to_world, lattice.index_to_world)
        arrays[name] = g.data if same else _resampled(g, lattice)
    return lattice, arrays


def _resampled(grid: VoxelGrid, lattice: VoxelGrid) -> np.ndarray:
    """``grid`` sampled trilinearly at the voxel centres of ``lattice``, one z slab at a
    time (float32, the lattice's shape)."""
    nz, ny, nx = lattice.data.shape
    j, i = np.mgrid[:ny, :nx]
    out = np.empty((nz, ny, nx), np.float32)
    m = lattice.index_to_world
    for k in range(nz):
        idx = np.stack([i, j, np.full_like(i, k)], axis=-1).astype(float)
        out[k] = grid.sample(idx @ m[:3, :3].T + m[:3, 3])
    return out


# --------------------------------------------------------------------------- media


def _separable(x: np.ndarray):
    """x (N, 3) as a(N) c(3) when it is one field times one colour, else None."""
    total = x.sum(axis=0)
    k = int(np.argmax(total))
    if total[k] <= 0:
        return None
    a = x[:, k]
    c = total / total[k]
    if np.max(np.abs(x - a[:, None] * c)) <= 1e-6 * max(float(np.max(np.abs(x))), 1e-30):
        return a, c
    return None


def media_from_coefficients(sigma_s, sigma_a, g: float, index_to_world, name: str,
                            grids: dict | None = None, emission=None, phase_function=None) -> list[Medium]:
    """Per-voxel sigma_s, sigma_a (nz, ny, nx, 3) on a padded lattice -> media whose sum is
    exactly them: one medium when both are one field times one colour each and the fields
    are proportional, else a scattering and an absorbing medium, else one medium per
    channel and kind (at most 6). A field proportional to one of ``grids`` (name -> array)
    is that grid itself, its factor moved into the coefficients (Density = grid x 4 reads as
    the grid with sigma 4, not as a grid of 4s). ``emission`` (nz, ny, nx, 3), W/(m^3 sr):
    carried by that one medium when it is one colour times a field proportional to its
    density, else by emitting media of its own (no extinction), one or one per channel."""
    shape = sigma_s.shape[:3]
    s = sigma_s.reshape(-1, 3)
    a = sigma_a.reshape(-1, 3)
    parts = []  # (field (N,), sigma_s (3,), sigma_a (3,))
    fs, fa = _separable(s), _separable(a)
    if fs is not None and fa is not None:
        ratio = _proportional(fs[0], fa[0])
        if ratio is not None:
            parts.append((fs[0], fs[1], fa[1] * ratio))
        else:
            parts += [(fs[0], fs[1], np.zeros(3)), (fa[0], np.zeros(3), fa[1])]
    else:
        for arr, is_scatter, fit in ((s, True, fs), (a, False, fa)):
            if not np.any(arr > 0):
                continue
            if fit is not None:
                parts.append((fit[0], fit[1], np.zeros(3)) if is_scatter else (fit[0], np.zeros(3), fit[1]))
                continue
            for c in range(3):
                if np.any(arr[:, c] > 0):
                    e = np.eye(3)[c]
                    parts.append((arr[:, c], e, np.zeros(3)) if is_scatter else (arr[:, c], np.zeros(3), e))
    parts = [(f, ss, sa, np.zeros(3)) for f, ss, sa in parts if np.any(f > 0)]
    e = None if emission is None else np.asarray(emission, float).reshape(-1, 3)
    if e is not None and np.any(e > 0):
        fe = _separable(e)
        ratio = _proportional(parts[0][0], fe[0]) if fe is not None and len(parts) == 1 else None
        if ratio is not None:
            parts[0] = (*parts[0][:3], fe[1] * ratio)
        elif fe is not None:
            parts.append((fe[0], np.zeros(3), np.zeros(3), fe[1]))
        else:
            parts += [(e[:, c], np.zeros(3), np.zeros(3), np.eye(3)[c]) for c in range(3) if np.any(e[:, c] > 0)]
    media = []
    for n, (field, ss, sa, em) in enumerate(parts):
        if not np.any(field > 0):
            continue
        for base in (grids or {}).values():
            k = _proportional(np.asarray(base, float).reshape(-1), field)
            if k is not None and k > 0 and np.all(np.asarray(base) >= 0):
                field, ss, sa, em = np.asarray(base, float).reshape(-1), ss * k, sa * k, em * k
                break
        grid = VoxelGrid(np.maximum(field, 0.0).reshape(shape).astype(np.float32), index_to_world)
        suffix = "" if len(parts) == 1 else f"#{n}"
        media.append(Medium(grid, ss, sa, g, name + suffix, emission=em, phase_function=phase_function))
    return media


def _proportional(a: np.ndarray, b: np.ndarray):
    """k with b = k a everywhere (to 1e-6 relative), else None."""
    sa = float(a.sum())
    if sa <= 0:
        return 0.0 if not np.any(b) else None
    k = float(b.sum()) / sa
    if np.max(np.abs(b - k * a)) <= 1e-6 * max(float(np.max(np.abs(b))), 1e-30):
        return k
    return None


def default_volume(arrays: dict, where: str, warnings: list[str]):
    """Cycles' default volume: Principled Volume defaults on the grid ``density``
    (sigma_s = 0.5 d, sigma_a = 0.5 d, g = 0), or None when there is no such grid."""
    from .volume_material import VolumeCoefficients

    grid = arrays.get("density")
    if grid is None:
        warnings.append(f"{where} has no material and no float grid named 'density' for Cycles' default volume "
                        f"to read (grids: {', '.join(sorted(arrays)) or 'none'}); skipped")
        return None
    warnings.append(f"{where} has no material: read as Cycles' default volume (a Principled Volume with its "
                    "defaults on the grid 'density': Color 0.5, Density 1)")
    d = np.maximum(np.asarray(grid, float), 0.0)[..., None]
    half = 0.5 * d * np.ones(3)
    return VolumeCoefficients(half, half.copy(), np.zeros_like(half), 0.0, True)


def volume_media(volume_data, material, matrix_world, name: str, budget_bytes: int = DEFAULT_BUDGET_BYTES,
                 warnings: list[str] | None = None) -> list[Medium]:
    """The media of one (evaluated) Volume datablock placed by ``matrix_world``."""
    warnings = [] if warnings is None else warnings
    where = f"volume '{name}'"
    lattice, arrays = read_volume_grids(volume_data, where, budget_bytes, warnings)
    if lattice is None:
        warnings.append(f"{where} has no readable float grid (is its file missing?); skipped")
        return []
    if material is None:
        coeff = default_volume(arrays, where, warnings)
        if coeff is None:
            return []
    else:
        coeff = volume_coefficients(material, arrays, lattice.data.shape, f"{where} material '{material.name}'",
                                    warnings)
    if coeff is None:
        warnings.append(f"{where}: material '{material.name}' has nothing on its Volume output; skipped")
        return []
    m = np.asarray(matrix_world, float)
    scale = 1.0
    if getattr(volume_data.render, "space", "OBJECT") == "OBJECT":
        scale = object_space_density_scale(m)
    sigma_s = np.array(coeff.sigma_s, float) * scale
    sigma_a = np.array(coeff.sigma_a, float) * scale
    # Cycles scales emission by the same object density (svm_node_principled_volume's weight)
    emission = np.broadcast_to(np.asarray(coeff.emission, float) * scale, sigma_s.shape).copy()
    if np.any(emission > 0):
        emission = _emission_inside_data(emission, arrays, where, warnings)
    for arr in (sigma_s, sigma_a, emission):  # the padding stays empty: the medium ends with the data
        arr[0], arr[-1], arr[:, 0], arr[:, -1], arr[:, :, 0], arr[:, :, -1] = 0, 0, 0, 0, 0, 0
    media = media_from_coefficients(sigma_s, sigma_a, coeff.g, m @ lattice.index_to_world, name, arrays,
                                    emission, coeff.phase_function)
    if len(media) > 1:
        warnings.append(f"{where}: its colour or emission varies per voxel, so it is read as {len(media)} media on one lattice "
                        "(exact; slower, and the GPU path takes at most 4 media)")
    if not media:
        warnings.append(f"{where}: its material gives no scattering, absorption or emission anywhere; skipped")
    return media


def _emission_inside_data(emission, arrays: dict, where: str, warnings: list[str]):
    """Emission only where some grid is non-zero: Cycles shades a Volume object inside the
    mesh it builds around the grids' active voxels, which a dense array no longer knows;
    an emission that does not vanish where every grid does is cut there, with a note."""
    inside = np.zeros(emission.shape[:3], bool)
    for grid in arrays.values():
        inside |= np.asarray(grid) != 0
    if np.any(emission[~inside] > 0):
        warnings.append(f"{where}: its emission does not vanish outside the grids' data; it is kept only where "
                        "some grid is non-zero (Cycles emits inside the grids' active voxels)")
        emission = np.where(inside[..., None], emission, 0.0)
    return emission
