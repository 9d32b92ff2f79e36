"""A medium as N particles (position, radius, opacity, albedo, HG g) that reproduce its
optical depth, for the illumination network (core/methods/illumnet.py).

From a density grid (any scene's media): the media's tight box is cut into cubic cells of
side h, h chosen so that about N cells are occupied (mean sigma_t > 0); each occupied cell
becomes one particle at its centre carrying the cell's extinction "mass"

    m_k = mean_cell(sigma_t) h^3        (m^2, an extinction cross-section; grey: the mean
                                         over RGB, the albedo keeps the colour)

spread by an isotropic Gaussian kernel of standard deviation s = KERNEL h truncated at
radius R = CUT s (the particle's radius). A Gaussian's projection along any direction is
the 2D Gaussian of the same s, so the optical depth of a ray passing particle k at impact
distance b is

    tau_k(b) = o_k exp(-b^2 / (2 s^2)),  o_k = m_k / (2 pi s^2 (1 - exp(-CUT^2 / 2)))  (b < R)

(o_k is the particle's centre optical depth, ``opacity``). The kernels of a cubic lattice
with s = 0.6 h sum to a constant up to a ripple of 2 exp(-2 pi^2 0.36) ~ 0.2%, so the sum
over particles of tau_k(b_k) is the grid's optical depth smoothed over s, in every
direction (tests/test_illumnet.py compares them along random rays).

From a Wang cloud (core/methods/wang.py ``Cloud``): one particle per sprite at its centre,
R = the sprite's half-size, o = -ln(1 - opacity) (the sprite's opacity at its centre).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .marching import tight_bounds

#: kernel standard deviation in lattice cells
KERNEL = 0.6
#: the kernel is cut at CUT standard deviations (the particle's radius R = CUT s)
CUT = 3.0
#: fraction of a projected kernel's mass inside its radius
INSIDE = 1.0 - float(np.exp(-0.5 * CUT * CUT))
#: most cells examined while choosing h (the refusal of absurd N comes first)
MAX_CELLS = 8_000_000


@dataclass(frozen=True)
class Particles:
    """n particles: position (n, 3) m; radius (n,) m (R = CUT s); opacity (n,) centre optical
    depth o; mass (n,) m^2 (the extinction cross-section m = o 2 pi s^2 INSIDE); albedo
    (n, 3); g: the HG asymmetry (one for all); spacing: the lattice side h (m), the mean
    distance between neighbours."""

    position: np.ndarray
    radius: np.ndarray
    opacity: np.ndarray
    mass: np.ndarray
    albedo: np.ndarray
    g: float
    spacing: float

    def __len__(self) -> int:
        return len(self.position)

    @property
    def sigma(self) -> np.ndarray:
        return self.radius / CUT

    def optical_depth(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(rays,) optical depth along full lines o + t d (unit d) through every particle."""
        o, d = np.atleast_2d(o), np.atleast_2d(d)
        out = np.zeros(len(o))
        for start in range(0, len(self), 4096):
            p = self.position[start:start + 4096]
            s = self.sigma[start:start + 4096]
            rel = p[None] - o[:, None]
            t = np.einsum("rkc,rc->rk", rel, d)
            b2 = np.sum(rel * rel, axis=-1) - t * t
            w = np.exp(-0.5 * b2 / (s * s)) * (b2 < (CUT * s) ** 2)
            out += w @ self.opacity[start:start + 4096]
        return out


def cell_means(scene, centres: np.ndarray, h: float, sub: int = 2):
    """(sigma_t (n, 3), sigma_s (n, 3)) in 1/m, averaged over sub^3 points of each cell of side
    h (m) centred at ``centres``: the cells' mean coefficients (particles and billboards)."""
    offs = ((np.arange(sub) + 0.5) / sub - 0.5) * h
    grid = np.stack(np.meshgrid(offs, offs, offs, indexing="ij"), axis=-1).reshape(-1, 3)
    sig_t = np.zeros((len(centres), 3))
    sig_s = np.zeros((len(centres), 3))
    for off in grid:
        x = centres + off
        for m in scene.media:
            dens = m.density.sample(x)
            sig_t += dens[:, None] * m.sigma_t / len(grid)
            sig_s += dens[:, None] * m.sigma_s / len(grid)
    return sig_t, sig_s


def _lattice(lo, hi, h: float) -> np.ndarray:
    counts = np.maximum(np.ceil((hi - lo) / h - 1e-9).astype(int), 1)
    if int(np.prod(counts)) > MAX_CELLS:
        raise InputError(f"particles: a lattice of {int(np.prod(counts))} cells is over {MAX_CELLS}")
    centre = 0.5 * (lo + hi)
    axes = [centre[i] + (np.arange(counts[i]) - 0.5 * (counts[i] - 1)) * h for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _peak(density) -> float:
    v = density.max_density
    return float(v() if callable(v) else v)


def scattering_g(scene) -> float:
    """The HG g of the particles: the media's g weighted by their peak scattering."""
    if not scene.media:
        return 0.0
    w = np.array([float(np.mean(m.sigma_s)) * max(_peak(m.density), 1e-30) for m in scene.media])
    g = np.array([float(m.g) for m in scene.media])
    return float(np.sum(w * g) / np.sum(w)) if np.sum(w) > 0 else float(g[0])


def from_grid(scene, n: int) -> Particles:
    """About ``n`` particles on the occupied cells of a cubic lattice (module docstring)."""
    n = int(n)
    if n < 1:
        raise InputError(f"particles: n takes at least 1 particle, got {n}")
    lo, hi = tight_bounds(scene)
    ext = np.maximum(hi - lo, 0.0)
    vol = float(np.prod(np.maximum(ext, 1e-9)))
    if ext.max() <= 0 or not scene.media:
        return _empty(0.0)
    # occupied fraction from a coarse probe lattice, then h from the count, refined up to five times
    h = float(ext.max()) / 32.0
    for _ in range(5):
        centres = _lattice(lo, hi, h)
        occupied = int(np.count_nonzero(cell_means(scene, centres, h)[0].mean(axis=1) > 0))
        frac = max(occupied, 1) * h**3 / vol
        h_new = (frac * vol / n) ** (1.0 / 3.0)
        if abs(h_new / h - 1.0) < 0.02:
            break
        h = h_new
    centres = _lattice(lo, hi, h)
    sig_t, sig_s = cell_means(scene, centres, h)
    grey = sig_t.mean(axis=1)
    keep = grey > 0
    centres, sig_t, sig_s, grey = centres[keep], sig_t[keep], sig_s[keep], grey[keep]
    with np.errstate(invalid="ignore", divide="ignore"):
        albedo = np.clip(np.where(sig_t > 0, sig_s / sig_t, 0.0), 0.0, 1.0)
    s = KERNEL * h
    mass = grey * h**3
    opacity = mass / (2.0 * np.pi * s * s * INSIDE)
    return Particles(centres, np.full(len(centres), CUT * s), opacity, mass, albedo, scattering_g(scene), h)


def from_wang(clouds, opacity: float, albedo=(1.0, 1.0, 1.0), g: float = 0.0) -> Particles:
    """One particle per sprite of ``clouds`` (wang Cloud objects): R = the sprite's half-size,
    centre optical depth -ln(1 - opacity)."""
    if not 0.0 <= float(opacity) < 1.0:
        raise InputError(f"particles: a Wang sprite's opacity must be in [0, 1), got {opacity}")
    pos = np.concatenate([c.centres for c in clouds]) if clouds else np.zeros((0, 3))
    rad = np.concatenate([c.sizes for c in clouds]) if clouds else np.zeros(0)
    o = np.full(len(pos), -np.log1p(-float(opacity)))
    s = rad / CUT
    mass = o * 2.0 * np.pi * s * s * INSIDE
    spacing = float(np.median(rad)) / (CUT * KERNEL) if len(rad) else 0.0
    alb = np.broadcast_to(np.asarray(albedo, float), (len(pos), 3)).copy()
    return Particles(pos, rad, o, mass, alb, float(g), spacing)


def _empty(g: float) -> Particles:
    z = np.zeros((0, 3))
    return Particles(z, np.zeros(0), np.zeros(0), np.zeros(0), z.copy(), g, 0.0)
