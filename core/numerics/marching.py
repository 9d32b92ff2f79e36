"""Shared pieces of every ray marcher: sample positions, chunking, optical depth.

Sample i of N on [t0, t1] sits at t0 + (i + offset) * dt with dt = (t1 - t0) / N; offset
0.5 is the midpoint rule. The GLSL marchers place their samples with the same formula
(gpu_shaders/common/march.glsl), so GPU and numpy images compare pixel by pixel.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

#: how many density samples one numpy chunk may hold (keeps memory near 100 MB)
CHUNK_SAMPLES = 1 << 21


class Cancelled(Exception):
    """Raised by a progress callback to stop a long computation."""


Progress = Callable[[float], None]


def row_chunks(height: int, width: int, samples_per_pixel: int) -> Iterator[slice]:
    """Row slices so that each chunk holds about CHUNK_SAMPLES samples."""
    rows = max(1, CHUNK_SAMPLES // max(1, width * samples_per_pixel))
    for r in range(0, height, rows):
        yield slice(r, min(height, r + rows))


def march_camera(cam, params: dict, samples_per_pixel: int, march, progress=None) -> np.ndarray:
    """The (H, W, 4) image of a camera march: ``march(o, d, off)`` gives the radiance and
    transmittance (N, 3) of rays o, d (N, 3) with pixel offsets off (N,) (noise.pixel_offsets
    per the ``offset`` and ``seed`` parameters, at the full image's pixels for a crop), run
    over row chunks of about CHUNK_SAMPLES samples; alpha = 1 - mean T."""
    from .noise import pixel_offsets

    o, d = cam.rays()
    off = pixel_offsets(params["offset"], cam.width, cam.height, int(params["seed"]), cam.tile_origin,
                        cam.full_size[0]).astype(float)
    img = np.zeros((cam.height, cam.width, 4), np.float32)
    for rows in row_chunks(cam.height, cam.width, samples_per_pixel):
        L, T = march(o[rows].reshape(-1, 3), d[rows].reshape(-1, 3), off[rows].ravel())
        h = rows.stop - rows.start
        img[rows, :, :3] = L.reshape(h, cam.width, 3)
        img[rows, :, 3] = 1.0 - T.mean(axis=-1).reshape(h, cam.width)
        report(progress, rows.stop / cam.height)
    return img


def sample_distances(t0: np.ndarray, t1: np.ndarray, steps: int, offset=0.5):
    """Distances (..., steps) and step lengths (...) for ``steps`` samples on [t0, t1].
    Empty intervals (t1 <= t0) get dt = 0. offset: scalar or (...) array in [0, 1)."""
    length = np.maximum(t1 - t0, 0.0)
    dt = length / steps
    off = np.asarray(offset, float)
    if off.ndim:
        off = off[..., None]
    t = t0[..., None] + (np.arange(steps) + off) * dt[..., None]
    return t, dt


def optical_depth(extinction: Callable[[np.ndarray], np.ndarray], o, d, t0, t1, steps: int,
                  offset=0.5) -> np.ndarray:
    """Midpoint-rule optical depth (..., 3) of sigma_t along rays between t0 and t1."""
    t, dt = sample_distances(t0, t1, steps, offset)
    x = o[..., None, :] + t[..., None] * d[..., None, :]
    return extinction(x).sum(axis=-2) * dt[..., None]


def emitted(media, dens: np.ndarray) -> np.ndarray | None:
    """The media's emission at the samples, sum_m d_m(x) e_m (..., 3) in W/(m^3 sr), from
    their densities dens (M, ...); None when no medium emits. A march adds it to the
    in-scattered radiance: L += T (S + e) (1 - exp(-sigma_t dt)) / sigma_t."""
    if not any(m.emits for m in media):
        return None
    return sum(dens[i][..., None] * m.emission_rgb for i, m in enumerate(media) if m.emits)


def report(progress: Progress | None, fraction: float) -> None:
    if progress is not None:
        progress(min(1.0, max(0.0, fraction)))


# --------------------------------------------------------------------------- shared ray pieces
# Used by the references (single_reference, path_reference): the opaque surface a ray hits,
# with its normal, and the part of a light ray that lies inside the media.


def _nearest_triangle(scene, o: np.ndarray, d: np.ndarray):
    """(t (N,), triangle (N,) or -1, triangles (F, 3, 3), owner (F,)): the nearest opaque hit,
    testing each mesh's triangles only on the rays that meet its bounding box."""
    from ..model.geometry import intersect_aabb, intersect_triangles, scene_triangles

    tris, owner = scene_triangles(scene.meshes)
    n = len(o)
    t_best = np.full(n, np.inf)
    k_best = np.full(n, -1, np.int64)
    start = 0
    for mesh in scene.meshes:
        mt = mesh.triangles()
        count = len(mt)
        if count:
            lo, hi = mt.reshape(-1, 3).min(axis=0), mt.reshape(-1, 3).max(axis=0)
            pad = 1e-9 * max(1.0, float(np.abs(mt).max()))
            t0, t1 = intersect_aabb(o, d, lo - pad, hi + pad)
            near = np.flatnonzero((t1 >= np.maximum(t0, 0.0)) & (t0 < t_best))
            if near.size:
                t, k = intersect_triangles(o[near], d[near], mt)
                better = (k >= 0) & (t < t_best[near])
                t_best[near[better]] = t[better]
                k_best[near[better]] = k[better] + start
        start += count
    return t_best, k_best, tris, owner


def surface_hit(scene, o: np.ndarray, d: np.ndarray, with_mesh: bool = False):
    """Nearest opaque hit of rays (N, 3): (t (N,) inf on a miss, unit geometric normal
    (N, 3) turned toward the ray's origin, diffuse albedo (N, 3)), and with ``with_mesh``
    the index (N,) of the mesh hit in scene.meshes (-1 on a miss)."""
    n = len(o)
    normal = np.zeros((n, 3))
    albedo = np.zeros((n, 3))
    mesh = np.full(n, -1, np.int64)
    if not scene.meshes:
        return (np.full(n, np.inf), normal, albedo) + ((mesh,) if with_mesh else ())
    t, k, tris, owner = _nearest_triangle(scene, o, d)
    hit = k >= 0
    if hit.any():
        tri = tris[k[hit]]
        nn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nn /= np.linalg.norm(nn, axis=-1, keepdims=True)
        # two-sided surfaces: the normal faces the side the ray comes from
        nn *= -np.sign(np.sum(nn * d[hit], axis=-1, keepdims=True) + 1e-300)
        normal[hit] = nn
        mesh[hit] = owner[k[hit]]
        albedo[hit] = np.stack([scene.meshes[i].albedo for i in mesh[hit]])
    return (t, normal, albedo) + ((mesh,) if with_mesh else ())


def light_segment(scene, x: np.ndarray, light, bounds=None):
    """For points x (N, 3) and one light: (unit direction to the light (N, 3), distance to
    it (N,) (inf for a sun), E (N, 3) W/m^2 before attenuation, and the interval
    [ta, tb] (N,) of the light ray inside the media's bounding box (or ``bounds`` = (lo, hi)),
    tb <= ta when empty)."""
    from ..model.geometry import intersect_aabb

    to_light, dist, e = light.incident(x)
    to_light = np.ascontiguousarray(to_light, float)
    lo, hi = scene.bounds() if bounds is None else bounds
    t0, t1 = intersect_aabb(x, to_light, lo, hi)
    return to_light, np.asarray(dist, float), np.asarray(e, float), np.maximum(t0, 0.0), np.minimum(t1, dist)


def occluded(scene, x: np.ndarray, w: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Whether an opaque mesh blocks the segment from x (N, 3) along w (N, 3) before dist (N,)."""
    if not scene.meshes:
        return np.zeros(len(x), bool)
    t, _, _, _ = _nearest_triangle(scene, x, w)
    return t < dist * (1.0 - 1e-9)


def tight_bounds(scene):
    """World AABB (lo, hi) outside which every medium's density is exactly 0 (the union of
    their supports: for a voxel grid the box of its non-zero voxels grown by one voxel, else
    the medium's bounds). Free flights outside it would be null collisions only, so the
    tracer starts and ends its flights there."""
    boxes = [b for b in (m.density.support() for m in scene.media) if b is not None]
    if not boxes:
        return scene.bounds()
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


#: below this many samples per ray, or above this optical depth per step, a midpoint march
#: is flagged as under-resolved (stability sweep: 16-130% error at 1-4 steps on smoke,
#: 6% at optical depth 12 per step; under 5% from 8 steps and 2.7 per step)
MIN_STEPS = 8
MAX_STEP_OPTICAL_DEPTH = 4.0


def resolution_warnings(scene, steps: int, what: str = "steps", min_steps: int = MIN_STEPS,
                        path_fraction: float = 1.0, exact_when_homogeneous: bool = False) -> list[str]:
    """Warnings when ``steps`` samples cannot resolve the media: fewer than ``min_steps``,
    or more than MAX_STEP_OPTICAL_DEPTH of optical depth per step along ``path_fraction``
    of the media box's diagonal at the densest extinction.

    exact_when_homogeneous: the quantity marched is exact for constant density (optical
    depth through boxes), so homogeneous media never warn."""
    if exact_when_homogeneous and all(m.homogeneous for m in scene.media):
        return []
    if steps < min_steps:
        return [f"{what}={steps} is under-resolved (< {min_steps}): expect errors above 5%"]
    lo, hi = scene.bounds()
    peak = max(m.density.max_density * float(np.max(m.sigma_t)) for m in scene.media)
    per_step = peak * path_fraction * float(np.linalg.norm(hi - lo)) / steps
    if per_step > MAX_STEP_OPTICAL_DEPTH:
        return [(f"{what}={steps} spans up to optical depth {per_step:.3g} per step "
                 f"(> {MAX_STEP_OPTICAL_DEPTH:g}): under-resolved, use more {what}")]
    return []
