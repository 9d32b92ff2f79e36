"""The procedural sprite sheet of Wang's billboard clouds: 4x4 tiles of 16 noise puffs.

Tile k (column k % 4, row k // 4, row 0 at the bottom as Blender stores images) holds a
grey premultiplied puff (w, w, w, w): a few soft blobs inside the tile's inscribed disc,
modulated by fractal value noise, times a rim falloff that is exactly 0 from the disc's
edge outwards,

    w(x) = clip(sum_j exp(-|x - c_j|^2 / (2 s_j^2)) (0.4 + 0.8 n(x)), 0, 1) (1 - r^2/e^2)^2 [r < e],

with r the distance from the tile centre in half-tile units, e = 1 - 2 / size, n the noise in [0, 1]. The rim
makes every sprite transparent at its border, so bilinear filtering never reads a
neighbour and the quad's exact edge never shows. Seeded and deterministic.
"""

from __future__ import annotations

import numpy as np

from ..numerics.billboards import SpriteSheet
from .builtin_scenes import value_noise

TILES = (4, 4)


def puff(size: int, seed: int) -> np.ndarray:
    """One (size, size) puff weight in [0, 1], 0 outside the inscribed disc."""
    rng = np.random.default_rng(seed)
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    y, x = np.meshgrid(c, c, indexing="ij")
    r2 = x * x + y * y
    blobs = np.zeros((size, size))
    for _ in range(int(rng.integers(3, 7))):
        cx, cy = rng.uniform(-0.35, 0.35, 2)
        s = rng.uniform(0.18, 0.35)
        blobs += rng.uniform(0.6, 1.0) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
    noise = value_noise((1, size, size), 4, seed=int(rng.integers(1 << 30)), octaves=3)[0]
    # the disc ends 2 texels inside the tile: the outermost texel centres are exactly 0
    edge2 = (1.0 - 2.0 / size) ** 2
    rim = np.where(r2 < edge2, (1.0 - r2 / edge2) ** 2, 0.0)
    w = np.clip(blobs * (0.4 + 0.8 * noise), 0.0, 1.0) * rim
    return w / max(float(w.max()), 1e-12)


def sprite_sheet(size: int = 64, seed: int = 2003) -> SpriteSheet:
    """The 4x4 sheet, each tile ``size`` texels square: (4 size, 4 size, 4) float32."""
    if not 4 <= int(size) <= 1024:
        raise ValueError(f"sprite size must be in [4, 1024] texels, got {size}")
    size = int(size)
    tx, ty = TILES
    pixels = np.zeros((ty * size, tx * size, 4), np.float32)
    for k in range(tx * ty):
        w = puff(size, seed * 31 + k)
        col, row = k % tx, k // tx
        pixels[row * size:(row + 1) * size, col * size:(col + 1) * size] = w[..., None]
    return SpriteSheet(pixels, TILES)
