"""The billboard splatting core: textured quads composited back to front, premultiplied,
with the soft-particle fade against the scene's linear depth (numpy; the GPU pass
``gpu_shaders/billboard_pass.py`` draws the same quads in the same order).

A billboard k is a planar quad centred at ``position[k]`` (m) spanned by the half-axes
``axis_u[k]`` and ``axis_v[k]`` (m: a camera-facing quad of half-size r has r times the
camera's right and up vectors). A point of it is p + u axis_u + v axis_v, (u, v) in
[-1, 1]^2, and it reads its sprite at texture coordinates ((u + 1) / 2, (v + 1) / 2) of
tile ``sprite[k]`` of a ``SpriteSheet``.

Per pixel it covers, with s the sprite's premultiplied RGBA (bilinear, texel centres at
i + 1/2, clamped to the tile so neighbouring sprites never bleed), c = ``color[k]`` (RGB
radiance of the opaque sprite) and o = ``opacity[k]``:

    mode "opacity":        a = o s.a,                     rgb = c s.rgb o
    mode "optical_depth":  a = 1 - exp(-o s.a) (o is the billboard's optical depth tau),
                           rgb = c a

then the soft-particle factor F multiplies both (premultiplied), and the pixel is
composited over what is behind it: C = (rgb, a) + (1 - a) C (Blender's ALPHA_PREMULT).
F against the scene's linear depth z_s (view-axis metres, inf where no opaque surface)
and the fragment's own view depth z_p, with D = saturate((z_s - z_p) scale):

    soft "none":     F = 1 if z_p < z_s else 0   (a hard depth test)
    soft "linear":   F = D                       (Lorach 2007, the linear ramp)
    soft "contrast": F = C_p(D), C_p(x) = 0.5 (2x)^p for x < 1/2, 1 - 0.5 (2 - 2x)^p
                     otherwise (Lorach's contrast curve, p = ``power``, about 2)

The result over an empty image is premultiplied (C, A) with A = 1 - prod(1 - a): over a
backdrop B the image is C + (1 - A) B, alpha = A (the project's alpha = 1 - T).

Draw order (``draw_order``): back to front by the view depth of the centre, ties kept in
input order (a stable sort); billboards with a corner nearer than the near plane or
beyond the far plane, or of zero area, are not drawn at all (the GPU pass skips exactly
the same ones, so partially clipped quads never differ between the two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

SOFT_MODES = ("none", "linear", "contrast")
ALPHA_MODES = ("opacity", "optical_depth")


@dataclass(frozen=True)
class SpriteSheet:
    """Sprites as tiles of one premultiplied RGBA float32 image ``pixels`` (H, W, 4),
    ``tiles`` = (columns, rows) of equal tiles. Row 0 of ``pixels`` is v = 0 (the bottom
    of a sprite, as Blender stores image rows); tile k is column k % columns, row
    k // columns counted from row 0."""

    pixels: np.ndarray
    tiles: tuple = (1, 1)

    def __post_init__(self):
        px = np.ascontiguousarray(self.pixels, dtype=np.float32)
        if px.ndim != 3 or px.shape[2] != 4:
            raise InputError(f"a sprite sheet is an (H, W, 4) RGBA image, got shape {px.shape}")
        tx, ty = (int(t) for t in self.tiles)
        if tx < 1 or ty < 1 or px.shape[1] % tx or px.shape[0] % ty:
            raise InputError(f"a {px.shape[1]}x{px.shape[0]} sheet does not split into {tx}x{ty} tiles")
        if not np.all(np.isfinite(px)):
            raise InputError("a sprite sheet must be finite")
        object.__setattr__(self, "pixels", px)
        object.__setattr__(self, "tiles", (tx, ty))

    @property
    def count(self) -> int:
        return self.tiles[0] * self.tiles[1]

    @property
    def tile_size(self) -> tuple[int, int]:
        """(width, height) of one tile in texels."""
        return self.pixels.shape[1] // self.tiles[0], self.pixels.shape[0] // self.tiles[1]

    def sample(self, tile: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear premultiplied RGBA (..., 4) at texture coordinates (u, v) in [0, 1] of
        one tile, clamped to the tile's texel centres."""
        tw, th = self.tile_size
        x0, y0 = (tile % self.tiles[0]) * tw, (tile // self.tiles[0]) * th
        x = np.clip(u * tw - 0.5, 0.0, tw - 1.0)
        y = np.clip(v * th - 0.5, 0.0, th - 1.0)
        i, j = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        fx, fy = (x - i)[..., None], (y - j)[..., None]
        i1, j1 = np.minimum(i + 1, tw - 1), np.minimum(j + 1, th - 1)
        p = self.pixels
        top = p[y0 + j, x0 + i] * (1 - fx) + p[y0 + j, x0 + i1] * fx
        bot = p[y0 + j1, x0 + i] * (1 - fx) + p[y0 + j1, x0 + i1] * fx
        return top * (1 - fy) + bot * fy


def single_sprite(weight: np.ndarray) -> SpriteSheet:
    """A one-tile sheet of grey premultiplied texels (w, w, w, w) from a (h, w) weight."""
    w = np.asarray(weight, np.float32)
    return SpriteSheet(np.repeat(w[..., None], 4, axis=-1), (1, 1))


def tent_sprite(size: int = 32) -> SpriteSheet:
    """The separable tent (1 - |u|)(1 - |v|) on [-1, 1]^2, sampled at texel centres: one
    quad per lattice cell of spacing h with half-size h sums to 1 over the plane (a
    partition of unity), so optical depths spread over it add up to the medium's."""
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    t = 1.0 - np.abs(c)
    return single_sprite(np.outer(t, t))


@dataclass(frozen=True)
class Billboards:
    """n quads (see the module docstring). position, axis_u, axis_v: (n, 3) metres;
    color: (n, 3) RGB radiance; opacity: (n,) opacity (or optical depth, by the alpha
    mode); sprite: (n,) tile index."""

    position: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    color: np.ndarray
    opacity: np.ndarray
    sprite: np.ndarray

    def __post_init__(self):
        n = len(np.asarray(self.position).reshape(-1, 3))
        for name, k in (("position", 3), ("axis_u", 3), ("axis_v", 3), ("color", 3)):
            a = np.asarray(getattr(self, name), np.float64).reshape(-1, k)
            if len(a) != n:
                raise InputError(f"billboards: {name} has {len(a)} rows for {n} billboards")
            if not np.all(np.isfinite(a)):
                raise InputError(f"billboards: {name} must be finite")
            object.__setattr__(self, name, a)
        op = np.asarray(self.opacity, np.float64).reshape(-1)
        spr = np.asarray(self.sprite).reshape(-1).astype(np.int64)
        if len(op) != n or len(spr) != n:
            raise InputError(f"billboards: opacity and sprite need {n} entries")
        if not np.all(np.isfinite(op)) or np.any(op < 0):
            raise InputError("billboards: opacity must be finite and >= 0")
        if np.any(self.color < 0):
            raise InputError("billboards: color must be >= 0")
        object.__setattr__(self, "opacity", op)
        object.__setattr__(self, "sprite", spr)

    def __len__(self) -> int:
        return len(self.position)

    @classmethod
    def facing(cls, camera, position, half_size, color, opacity, sprite=0) -> Billboards:
        """Camera-facing quads: parallel to the image plane, half-size ``half_size`` (m)."""
        rot = camera.to_world[:3, :3]
        right = rot[:, 0] / np.linalg.norm(rot[:, 0])
        up = rot[:, 1] / np.linalg.norm(rot[:, 1])
        pos = np.asarray(position, float).reshape(-1, 3)
        r = np.broadcast_to(np.asarray(half_size, float).reshape(-1), (len(pos),))[:, None]
        n = len(pos)
        return cls(pos, r * right, r * up, np.broadcast_to(np.asarray(color, float).reshape(-1, 3), (n, 3)),
                   np.broadcast_to(np.asarray(opacity, float).reshape(-1), (n,)),
                   np.broadcast_to(np.asarray(sprite).reshape(-1), (n,)))

    def take(self, idx) -> Billboards:
        return Billboards(self.position[idx], self.axis_u[idx], self.axis_v[idx], self.color[idx],
                          self.opacity[idx], self.sprite[idx])


def view_frame(camera) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, unit forward vector): view depth z = forward . (x - position)."""
    rot = camera.to_world[:3, :3]
    return camera.position, -rot[:, 2] / np.linalg.norm(rot[:, 2])


def clip_planes(camera) -> tuple[float, float]:
    """(near, far) view depths the billboards must lie between (the GPU's clip planes)."""
    return max(float(camera.clip_start), 1e-3), min(float(camera.clip_end), 1.0e5)


def draw_order(camera, bb: Billboards) -> np.ndarray:
    """Indices of the billboards that are drawn, back to front (stable)."""
    if len(bb) == 0:
        return np.zeros(0, np.int64)
    o, fwd = view_frame(camera)
    near, far = clip_planes(camera)
    z = (bb.position - o) @ fwd
    zu, zv = np.abs(bb.axis_u @ fwd), np.abs(bb.axis_v @ fwd)
    area = np.linalg.norm(np.cross(bb.axis_u, bb.axis_v), axis=-1)
    ok = (z - zu - zv > near) & (z + zu + zv < far) & (area > 0)
    idx = np.flatnonzero(ok)
    return idx[np.argsort(-z[idx], kind="stable")]


def soft_factor(gap: np.ndarray, soft: str, scale: float, power: float) -> np.ndarray:
    """F of the module docstring from gap = z_scene - z_particle (m)."""
    if soft == "none":
        return (gap > 0).astype(np.float64)
    with np.errstate(invalid="ignore"):
        d = np.clip(gap * scale, 0.0, 1.0)
    d = np.where(np.isnan(d), 1.0, d)  # inf * 0 scale: nothing to fade against
    if soft == "linear":
        return d
    lo = 0.5 * np.power(2.0 * d, power)
    hi = 1.0 - 0.5 * np.power(2.0 * (1.0 - d), power)
    return np.where(d < 0.5, lo, hi)


def check_modes(soft: str, alpha_mode: str) -> None:
    if soft not in SOFT_MODES:
        raise InputError(f"soft must be one of {', '.join(SOFT_MODES)}, got '{soft}'")
    if alpha_mode not in ALPHA_MODES:
        raise InputError(f"alpha mode must be one of {', '.join(ALPHA_MODES)}, got '{alpha_mode}'")


def splat(camera, bb: Billboards, sheet: SpriteSheet, scene_depth=None, *, soft: str = "linear",
          scale: float = 1.0, power: float = 2.0, alpha_mode: str = "opacity",
          order=None, progress=None, over=None) -> np.ndarray:
    """The premultiplied image (H, W, 4) float32 of the billboards over an empty (0, 0, 0, 0)
    image (or over the premultiplied image ``over``), row 0 at the top. scene_depth: (H, W)
    linear view depth of the opaque scene (m, inf where empty) or None (nothing opaque);
    order: the draw order (default ``draw_order``)."""
    check_modes(soft, alpha_mode)
    h, w = camera.height, camera.width
    out = np.zeros((h, w, 4)) if over is None else np.array(over, np.float64, copy=True)
    idx = draw_order(camera, bb) if order is None else np.asarray(order, np.int64)
    if len(idx) == 0:
        return out.astype(np.float32)
    if np.any(bb.sprite[idx] < 0) or np.any(bb.sprite[idx] >= sheet.count):
        raise InputError(f"billboards: sprite indices must be in [0, {sheet.count - 1}]")
    depth = np.full((h, w), np.inf) if scene_depth is None else np.asarray(scene_depth, float)
    for count, (k, rows, cols, u, v, t, inside) in enumerate(covered_pixels(camera, bb, idx)):
        s = sheet.sample(int(bb.sprite[k]), 0.5 * (u + 1.0), 0.5 * (v + 1.0))
        op = bb.opacity[k]
        if alpha_mode == "opacity":
            alpha = op * s[..., 3]
            rgb = bb.color[k] * s[..., :3] * op
        else:
            alpha = 1.0 - np.exp(-op * s[..., 3])
            rgb = bb.color[k] * alpha[..., None]
        with np.errstate(invalid="ignore"):
            f = soft_factor(depth[rows, cols] - t, soft, scale, power) * inside
        alpha, rgb = alpha * f, rgb * f[..., None]
        tile = out[rows, cols]
        tile *= (1.0 - alpha)[..., None]
        tile[..., :3] += rgb
        tile[..., 3] += alpha
        if progress is not None and count % 4096 == 0:
            progress(count / len(idx))
    return out.astype(np.float32)


def covered_pixels(camera, bb: Billboards, idx):
    """For each billboard k of ``idx`` in turn whose pixel box is not empty: (k, row slice,
    column slice, u, v, view depth t, inside) over that box, (u, v) its quad coordinates
    where the pixel centre's ray meets its plane."""
    h, w = camera.height, camera.width
    o, _ = view_frame(camera)
    m = camera.pixel_to_direction()
    x0, y0 = camera.tile_origin
    # pixel directions with d . forward = 1, so a ray parameter is the view depth itself
    px = np.arange(x0, x0 + w) + 0.5
    py = np.arange(y0, y0 + h) + 0.5
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    for k in idx:
        p, a, b = bb.position[k], bb.axis_u[k], bb.axis_v[k]
        xy = _project(p + corners[:, :1] * a + corners[:, 1:] * b, o, m)
        c0 = max(int(np.floor(xy[:, 0].min() - x0 - 0.5)), 0)
        c1 = min(int(np.ceil(xy[:, 0].max() - x0 + 0.5)), w)
        r0 = max(int(np.floor(xy[:, 1].min() - y0 - 0.5)), 0)
        r1 = min(int(np.ceil(xy[:, 1].max() - y0 + 0.5)), h)
        if c1 <= c0 or r1 <= r0:
            continue
        gx, gy = np.meshgrid(px[c0:c1], py[r0:r1])
        d = gx[..., None] * m[:, 0] + gy[..., None] * m[:, 1] + m[:, 2]
        n = np.cross(a, b)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = float(n @ (p - o)) / (d @ n)
        rel = o + t[..., None] * d - p
        u = rel @ a / float(a @ a)
        v = rel @ b / float(b @ b)
        inside = (np.abs(u) < 1) & (np.abs(v) < 1) & (t > 0)
        if inside.any():
            yield k, slice(r0, r1), slice(c0, c1), u, v, t, inside


def overlap_count(camera, bb: Billboards) -> np.ndarray:
    """(H, W) how many drawn billboards cover each pixel centre (the depth complexity, the
    transparency bounces a ray tracer needs to pass them all)."""
    out = np.zeros((camera.height, camera.width), np.int64)
    for _, rows, cols, _, _, _, inside in covered_pixels(camera, bb, draw_order(camera, bb)):
        out[rows, cols] += inside
    return out


def _project(pts, o, m) -> np.ndarray:
    """World points (k, 3) to full-image pixel coordinates (k, 2), row from the top."""
    q = (pts - o) @ np.linalg.inv(m).T
    return q[:, :2] / q[:, 2:3]


def composite(premultiplied: np.ndarray, backdrop: np.ndarray) -> np.ndarray:
    """The project's image from a premultiplied (C, A) and the radiance B (H, W, 3) behind:
    RGB = C + (1 - A) B, alpha = A."""
    img = np.array(premultiplied, np.float32, copy=True)
    img[..., :3] += (1.0 - img[..., 3:4]) * np.asarray(backdrop, np.float32)
    return img


def linear_depth(camera, t_hit: np.ndarray, d: np.ndarray) -> np.ndarray:
    """View-axis depth (m) of ray hits at distance t_hit along unit directions d."""
    _, fwd = view_frame(camera)
    return t_hit * (d @ fwd)


@dataclass(frozen=True)
class ParticleState:
    """A particle system at one time: position (n, 3) m, alive (n,), opacity (n,) (0 when
    not alive), size (n,) m half-size, sprite (n,)."""

    position: np.ndarray
    alive: np.ndarray
    opacity: np.ndarray
    size: np.ndarray
    sprite: np.ndarray


@dataclass(frozen=True)
class ParticleSystem:
    """Billboards that live: particle k is born at ``birth[k]`` (s) at ``position[k]``, moves
    at ``velocity[k]`` (m/s) and dies ``lifetime[k]`` seconds later. Alive at time t when
    0 <= age = t - birth < lifetime; its opacity fades in and out over its life,

        opacity(t) = opacity_k sin(pi age / lifetime)   (0 outside its life),

    so particles appear and vanish without popping. ``emit`` makes a seeded one."""

    position: np.ndarray
    velocity: np.ndarray
    birth: np.ndarray
    lifetime: np.ndarray
    size: np.ndarray
    opacity: np.ndarray
    sprite: np.ndarray

    @classmethod
    def emit(cls, n: int, seed: int, lo, hi, speed: float = 0.2, lifetime=(1.0, 4.0), size=(0.05, 0.2),
             opacity=(0.3, 0.9), sprites: int = 1, duration: float = 4.0) -> ParticleSystem:
        """n particles born uniformly in the box [lo, hi] over [0, duration) s, moving in
        random directions at up to ``speed`` m/s (with an upward drift of speed / 2)."""
        if n < 0:
            raise InputError(f"a particle system needs n >= 0 particles, got {n}")
        rng = np.random.default_rng(seed)
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        v = rng.normal(size=(n, 3))
        v *= (speed * rng.random((n, 1))) / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
        v[:, 2] += 0.5 * speed
        return cls(rng.uniform(lo, hi, (n, 3)), v, rng.uniform(0.0, duration, n),
                   rng.uniform(*lifetime, n), rng.uniform(*size, n), rng.uniform(*opacity, n),
                   rng.integers(0, max(1, sprites), n))

    def state(self, t: float) -> ParticleState:
        age = float(t) - self.birth
        alive = (age >= 0) & (age < self.lifetime)
        op = np.where(alive, self.opacity * np.sin(np.pi * np.clip(age / self.lifetime, 0, 1)), 0.0)
        pos = self.position + np.maximum(age, 0.0)[:, None] * self.velocity
        return ParticleState(pos, alive, op, self.size, self.sprite)

    def billboards(self, camera, t: float, color=(1.0, 1.0, 1.0)) -> Billboards:
        """The particles alive at time t as camera-facing billboards."""
        s = self.state(t)
        k = np.flatnonzero(s.alive)
        return Billboards.facing(camera, s.position[k], s.size[k], color, s.opacity[k], s.sprite[k])
