"""Shared pieces of every ray marcher: sample positions, chunking, optical depth.

Sample i of N on [t0, t1] sits at t0 + (i + offset) * dt with dt = (t1 - t0) / N; offset
0.5 is the midpoint rule. The GLSL marchers place their samples with the same formula
(gpu_shaders/common/march.glsl), so GPU and numpy images compare pixel by pixel.
"""

from __future__ import annotations

from typing import Callable, Iterator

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


def report(progress: Progress | None, fraction: float) -> None:
    if progress is not None:
        progress(min(1.0, max(0.0, fraction)))
