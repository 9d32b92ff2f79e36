"""What happens at a real collision of a delta-tracked path, shared by the path tracer
(core/references/path_reference.py) and the VPL light paths (vpl_generation.py)."""

from __future__ import annotations

import numpy as np


def pick_scattering_medium(ss: np.ndarray, mean_t: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Choose, at R real collisions, the medium that scatters, in proportion to its
    channel-mean sigma_s; return (pick (R,), path weight (R, 3)).

    ss: (media, R, 3) sigma_s of each medium there (1/m); mean_t: (R,) the channel-mean
    total sigma_t the collision was sampled with. The weight is sigma_s,pick / (mean_t p_pick),
    the scattering albedo of the collision divided by the pick's probability (0 where no
    medium scatters). One medium draws no random number."""
    ms = ss.mean(axis=-1)
    tot = ms.sum(axis=0)
    n = ss.shape[1]
    if len(ss) == 1:
        pick = np.zeros(n, np.int64)
    else:
        cdf = np.cumsum(ms, axis=0) / np.maximum(tot, 1e-300)
        pick = np.minimum((rng.random(n) >= cdf).sum(axis=0), len(ss) - 1)
    ri = np.arange(n)
    p_i = ms[pick, ri] / np.maximum(tot, 1e-300)
    w = ss[pick, ri] / np.maximum(mean_t * p_i, 1e-300)[:, None]
    w[tot <= 0] = 0.0
    return pick, w
