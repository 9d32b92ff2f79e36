"""Light propagation volumes (Kaplanyan and Dachsbacher 2010) in numpy: injection,
geometry volume, propagation, lookup.

A volume is an n^3 grid of cubic cells of side h (m) from ``origin`` (cell i's centre at
origin + (i + 1/2) h), each holding the 2-band SH coefficients (4, C) of an intensity
distribution I(w) (W/sr per channel) of light travelling in direction w (core/numerics/sh.py).
Arrays are indexed [x, y, z, coefficient, channel].

- Injection: a surfel of flux Phi (W) and normal n emits I(w) = Phi / pi max(0, n . w):
  (Phi / pi) lobe(n) added to the cell holding x + h/2 n (the half-cell offset keeps a
  surface's light out of the cells behind it).
- Geometry volume: (n+1)^3 cells offset half a cell (centre g at origin + g h), SH of a
  blocking potential B(w) = (A / h^2) max(0, -n . w) of each surfel of area A (m^2) in its
  nearest cell: it blocks light arriving at its front side. B is evaluated clamped to [0, 1].
- Propagation, one iteration: each cell gathers from each of its 6 neighbours s (the light
  moving along the axis a from s into it) through its five faces f not shared with s: with
  w_f the direction from s's centre to the centre of f, dW_f its solid angle (sh.FACE_*),
  n_f the face's outward normal,

      Phi_f = dW_f I_s(w_f) (1 - B(w_f)),   I += (Phi_f / pi) lobe(n_f),

  B read from the geometry volume at the face between s and the cell (the mean of its four
  nearest geometry cells), not on the first iteration (the injected light starts at the
  surfaces that block). ``clamp`` replaces a negative I_s(w_f) by 0 (2-band SH go negative
  behind a lobe; clamping adds flux). Unclamped in empty space the stencil conserves flux:
  the 30 faces of the 6 neighbours partition the sphere (6 x 2 pi / 3 = 4 pi), the band-0
  part integrates exactly and the band-1 parts cancel by symmetry.
- In-medium variant (Billeter, Sintorn and Assarsson 2012, simplified to one cell per step):
  per iteration the gathered light is attenuated by T = exp(-sigma_t h) and the lost part
  times the albedo re-enters the cell as scattered light with the phase function's SH
  (band 0 kept, band 1 times g: Henyey-Greenstein's Funk-Hecke coefficients).
- The result is the sum of the injected grid and every iteration's gathered grid; the
  radiance of a cell is I / h^2 (W/(m^2 sr)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import sh

#: the six propagation directions (axis, sign)
DIRECTIONS = tuple((a, s) for a in range(3) for s in (1, -1))


@dataclass(frozen=True)
class LPVGrid:
    """The placement of a volume: ``origin`` (3,) m, cell side ``h`` m, ``n`` cells per side."""

    origin: np.ndarray
    h: float
    n: int

    @classmethod
    def around(cls, lo, hi, n: int, margin_cells: float = 1.0) -> LPVGrid:
        """A cubic grid of n cells holding the box [lo, hi] (its longest side plus
        ``margin_cells`` cells on each side), centred on it."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        side = float((hi - lo).max())
        h = side / (n - 2.0 * margin_cells)
        centre = 0.5 * (lo + hi)
        return cls(centre - 0.5 * n * h, h, int(n))

    def cell_of(self, x: np.ndarray) -> np.ndarray:
        return np.floor((x - self.origin) / self.h).astype(np.int64)

    def inside(self, idx: np.ndarray) -> np.ndarray:
        return np.all((idx >= 0) & (idx < self.n), axis=-1)

    def centres(self) -> np.ndarray:
        """(n, n, n, 3) cell centres, indexed [x, y, z]."""
        ax = (np.arange(self.n) + 0.5) * self.h
        x, y, z = np.meshgrid(ax, ax, ax, indexing="ij")
        return self.origin + np.stack([x, y, z], -1)


def inject(grid: LPVGrid, position, normal, flux) -> np.ndarray:
    """The intensity SH (n, n, n, 4, C) of surfels (K, 3) positions and normals, (K, C)
    flux (W), each moved half a cell along its normal."""
    c = flux.shape[-1]
    out = np.zeros((grid.n,) * 3 + (4, c))
    idx = grid.cell_of(position + 0.5 * grid.h * normal)
    ok = grid.inside(idx) & np.any(flux > 0, axis=-1)
    coef = sh.cosine_lobe(normal[ok])[:, :, None] * (flux[ok] / np.pi)[:, None, :]
    i = idx[ok]
    np.add.at(out, (i[:, 0], i[:, 1], i[:, 2]), coef)
    return out


def geometry_volume(grid: LPVGrid, position, normal, area) -> np.ndarray:
    """The blocking potential SH (n+1, n+1, n+1, 4) of surfels (K, 3) with areas (K,) m^2."""
    out = np.zeros((grid.n + 1,) * 3 + (4,))
    idx = np.floor((position - grid.origin) / grid.h + 0.5).astype(np.int64)
    ok = np.all((idx >= 0) & (idx <= grid.n), axis=-1) & (area > 0)
    coef = sh.cosine_lobe(-normal[ok]) * (area[ok] / grid.h**2)[:, None]
    i = idx[ok]
    np.add.at(out, (i[:, 0], i[:, 1], i[:, 2]), coef)
    return out


def _shift(a: np.ndarray, axis: int, sign: int) -> np.ndarray:
    """out[..., i] = a[..., i - sign e_axis] over the last three axes, zero outside."""
    out = np.zeros_like(a)
    lead = a.ndim - 3
    src = [slice(None)] * a.ndim
    dst = [slice(None)] * a.ndim
    if sign > 0:
        src[lead + axis], dst[lead + axis] = slice(0, -1), slice(1, None)
    else:
        src[lead + axis], dst[lead + axis] = slice(1, None), slice(0, -1)
    out[tuple(dst)] = a[tuple(src)]
    return out


def faces(axis: int, sign: int):
    """The five faces of a cell gathering along +/- axis: (w_f, n_f, dW_f) each, w_f the unit
    direction from the source centre to the face centre, n_f the face's outward normal."""
    e = np.eye(3)
    d = sign * e[axis]
    out = [(d, d, sh.FACE_OPPOSITE)]
    for b in range(3):
        if b != axis:
            for s in (1, -1):
                w = d + 0.5 * s * e[b]
                out.append((w / np.linalg.norm(w), s * e[b], sh.FACE_SIDE))
    return out


def face_occlusion(gv: np.ndarray, axis: int, sign: int) -> np.ndarray:
    """(n, n, n, 4) blocking SH at the face each cell shares with its source neighbour
    (the cell minus sign e_axis): the mean of the four geometry cells around that face."""
    n = gv.shape[0] - 1
    g = gv
    for b in range(3):
        if b != axis:  # mean of the two geometry cells either side along b
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[b], hi[b] = slice(0, n), slice(1, n + 1)
            g = 0.5 * (g[tuple(lo)] + g[tuple(hi)])
    sl = [slice(None)] * 3
    sl[axis] = slice(0, n) if sign > 0 else slice(1, n + 1)
    return g[tuple(sl)]


def _stencil(axis: int, sign: int):
    """(Y(w_f) (5, 4), dW_f / pi lobe(n_f) (5, 4)) of the five faces gathering along +/- axis."""
    fs = faces(axis, sign)
    return (np.stack([sh.basis(w) for w, _, _ in fs]),
            np.stack([dw / np.pi * sh.cosine_lobe(nf) for _, nf, dw in fs]))


def _gather(src: np.ndarray, occlusion, clamp: bool) -> np.ndarray:
    """propagate_once on coefficient-major arrays: src (4, C, n, n, n), occlusion None or
    per direction the face blocking SH (4, n, n, n)."""
    out = np.zeros_like(src)
    for k, (axis, sign) in enumerate(DIRECTIONS):
        y, emit = _stencil(axis, sign)
        s = _shift(src, axis, sign)
        for f in range(5):
            i = s[0] * y[f, 0] + s[1] * y[f, 1] + s[2] * y[f, 2] + s[3] * y[f, 3]
            if clamp:
                np.maximum(i, 0.0, out=i)
            if occlusion is not None:
                o = occlusion[k]
                b = o[0] * y[f, 0] + o[1] * y[f, 1] + o[2] * y[f, 2] + o[3] * y[f, 3]
                i *= 1.0 - np.clip(b, 0.0, 1.0)
            for c in range(4):
                if emit[f, c] != 0.0:
                    out[c] += emit[f, c] * i
    return out


def _coefficient_major(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(a, (3, 4), (0, 1)))


def _cell_major(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(a, (0, 1), (3, 4)))


def _face_occlusions(gv: np.ndarray):
    return [np.ascontiguousarray(np.moveaxis(face_occlusion(gv, a, s), 3, 0)) for a, s in DIRECTIONS]


def propagate_once(src: np.ndarray, gv: np.ndarray | None, clamp: bool) -> np.ndarray:
    """One gathering iteration of intensity SH (n, n, n, 4, C) (see the module docstring);
    gv None: no occlusion. (Element-wise sums over the 4 coefficients on contiguous
    coefficient planes: small matrix products through BLAS thrash on a loaded machine.)"""
    occ = None if gv is None else _face_occlusions(gv)
    return _cell_major(_gather(_coefficient_major(src), occ, clamp))


def scatter_in_medium(g_sh: np.ndarray, sigma_t: np.ndarray, albedo: np.ndarray, g: float, h: float) -> np.ndarray:
    """Billeter et al.'s in-medium step over one cell: light (n, n, n, 4, C) attenuated by
    T = exp(-sigma_t h) (sigma_t (n, n, n, C) 1/m) plus the lost part times the albedo
    re-emitted with the phase function's SH (band 1 times g)."""
    t = np.exp(-sigma_t * h)[..., None, :]
    lost = (1.0 - t) * albedo[..., None, :] * g_sh
    lost[..., 1:, :] *= g
    return g_sh * t + lost


def propagate(injected: np.ndarray, iterations: int, gv: np.ndarray | None = None, clamp: bool = False,
              medium=None, flux_log: list | None = None) -> np.ndarray:
    """The accumulated volume: injected + the sum of ``iterations`` gathering steps (the
    geometry volume skipped on the first); medium: None or (sigma_t, albedo, g, h) for the
    in-medium variant. flux_log, when given, receives each iteration's total flux (C,)."""
    occ = None if gv is None else _face_occlusions(gv)
    cur = _coefficient_major(injected)
    acc = cur.copy()
    if medium is not None:
        sigma_t, albedo, g, h = medium
        t = np.moveaxis(np.exp(-sigma_t * h), 3, 0)[None]  # (1, C, n, n, n)
        a = np.moveaxis(albedo, 3, 0)[None]
        keep = t + (1.0 - t) * a * np.array([1.0, g, g, g])[:, None, None, None, None]
    for k in range(int(iterations)):
        cur = _gather(cur, occ if k > 0 else None, clamp)
        if medium is not None:
            cur = cur * keep
        if flux_log is not None:
            flux_log.append(np.sqrt(4.0 * np.pi) * cur[0].sum(axis=(1, 2, 3)))
        acc += cur
    return _cell_major(acc)


def total_flux(g_sh: np.ndarray) -> np.ndarray:
    """The flux (C,) W the volume's intensities carry: sum over cells of int I dw."""
    return sh.integral(g_sh).sum(axis=(0, 1, 2))


def sample(grid: LPVGrid, g_sh: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Trilinear lookup (K, 4, C) of the volume at world points x (K, 3) (zero outside,
    fading over the outer half cell)."""
    n = grid.n
    u = (x - grid.origin) / grid.h - 0.5
    padded = np.pad(g_sh, ((1, 1), (1, 1), (1, 1), (0, 0), (0, 0)))
    u = np.clip(u + 1.0, 0.0, n + 1 - 1e-6)
    i0 = np.floor(u).astype(np.int64)
    f = u - i0
    i1 = np.minimum(i0 + 1, n + 1)
    out = 0.0
    for cx in (0, 1):
        wx = f[:, 0] if cx else 1 - f[:, 0]
        ix = i1[:, 0] if cx else i0[:, 0]
        for cy in (0, 1):
            wy = f[:, 1] if cy else 1 - f[:, 1]
            iy = i1[:, 1] if cy else i0[:, 1]
            for cz in (0, 1):
                wz = f[:, 2] if cz else 1 - f[:, 2]
                iz = i1[:, 2] if cz else i0[:, 2]
                out = out + (wx * wy * wz)[:, None, None] * padded[ix, iy, iz]
    return out
