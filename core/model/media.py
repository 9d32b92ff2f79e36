"""Participating media: density fields and their optical coefficients.

A medium is a density field d(x) (dimensionless, >= 0) times RGB coefficients per unit
density: sigma_s(x) = d(x) * sigma_s, sigma_a(x) = d(x) * sigma_a (1/m), with a
Henyey-Greenstein phase function of asymmetry g.

Blender's Principled Volume maps its inputs the same way (``from_principled``), so a
scene read from Blender means the same to Cycles and to this project.

Density fields:
- ``BoxDensity``: constant density inside an axis-aligned box (a homogeneous medium).
- ``SphereDensity``: a ball with an optional smooth falloff towards its surface.
- ``NoiseDensity``: fractal value noise (core/numerics/noise.py, hashed, identical in GLSL) in a box.
- ``VoxelGrid``: a dense grid sampled trilinearly, voxel centres at integer indices, with a
  4x4 index-to-world transform. Sampling clamps to the edge exactly as OpenGL's
  CLAMP_TO_EDGE + LINEAR filtering does, and every grid carries one voxel of zero padding,
  so density falls to zero over one voxel beyond the data, as in OpenVDB and Cycles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..errors import InputError, SceneError

# --------------------------------------------------------------------------- density fields


@dataclass(frozen=True)
class PackedDensity:
    """A density field as numbers, the way the GPU scene block stores it
    (gpu_shaders/common/scene_types.glsl MediumData): its scalar density and falloff, four
    kind-specific numbers, the world-to-index matrix and the grid's size (identity and 1s
    for analytic fields)."""

    value: float = 0.0
    falloff: float = 0.0
    extra: tuple = (0.0, 0.0, 0.0, 0.0)
    world_to_index: np.ndarray = field(default_factory=lambda: np.eye(4))
    grid_shape: tuple = (1, 1, 1)


class DensityField(Protocol):
    """What every density field gives the methods (a small interface, as pbrt-v4's and
    Mitsuba's media are; the marchers, the macro grid and the GPU block use only this):

    kind: "box", "sphere", "noise" or "grid" (the GPU variant's KIND code).
    bounds(): world AABB (lo, hi) of its domain (metres).
    sample(x): density (dimensionless, >= 0) at world points x (..., 3).
    max_density: a majorant of sample() everywhere.
    constant: True when the density is one value inside its box (a homogeneous medium).
    feature_size: the length (metres) a march must resolve (a voxel), None when smooth.
    support(): the AABB outside which the density is exactly 0, None when it is 0 everywhere.
    cell_bound(lo, hi): an upper bound of the density over each box [lo, hi] (..., 3).
    voxels: the (nz, ny, nx) float32 data a GPU uploads, None for analytic fields.
    sample_cost: loop iterations of one GPU sample (noise loops over octaves and corners).
    packed(): its numbers for the GPU scene block (PackedDensity).
    """

    kind: str
    constant: bool
    feature_size: float | None
    voxels: np.ndarray | None
    sample_cost: int

    def bounds(self) -> tuple[np.ndarray, np.ndarray]: ...

    def sample(self, x: np.ndarray) -> np.ndarray: ...

    @property
    def max_density(self) -> float: ...

    def support(self): ...

    def cell_bound(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray: ...

    def packed(self) -> PackedDensity: ...


class _AnalyticField:
    """The parts the analytic fields share: no voxels, one GPU sample per density call,
    their bounds as support, and a constant bound over the boxes their bounds overlap."""

    constant = False
    feature_size = None
    voxels = None
    sample_cost = 1

    @property
    def max_density(self) -> float:
        return float(self.density)

    def support(self):
        return self.bounds()

    def cell_bound(self, lo, hi):
        blo, bhi = self.bounds()
        return np.where(_overlap(lo, hi, blo, bhi), self.max_density, 0.0)

    def packed(self) -> PackedDensity:
        return PackedDensity(float(getattr(self, "density", 0.0)), float(getattr(self, "falloff", 0.0)))


@dataclass(frozen=True)
class BoxDensity(_AnalyticField):
    """Constant ``density`` inside the axis-aligned box [lo, hi] (metres)."""

    lo: np.ndarray
    hi: np.ndarray
    density: float = 1.0

    kind = "box"
    constant = True

    def __post_init__(self):
        lo, hi = _box_bounds(self.lo, self.hi, "box")
        _check_scalar_density(self.density)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def bounds(self):
        return self.lo, self.hi

    def sample(self, x: np.ndarray) -> np.ndarray:
        return np.where(_inside_box(np.asarray(x, float), self.lo, self.hi), self.density, 0.0)


@dataclass(frozen=True)
class SphereDensity(_AnalyticField):
    """A ball of radius ``radius`` (m) at ``center``: density * (1 - (r/R)^2)^falloff.

    falloff = 0 is a homogeneous ball; falloff = 2 is a smooth puff.
    """

    center: np.ndarray
    radius: float
    density: float = 1.0
    falloff: float = 0.0

    kind = "sphere"

    def __post_init__(self):
        c = np.asarray(self.center, float)
        if c.shape != (3,) or not np.all(np.isfinite(c)) or not self.radius > 0:
            raise SceneError("a density sphere needs a finite centre and a positive radius")
        _check_scalar_density(self.density)
        if self.falloff < 0:
            raise SceneError("sphere falloff must be >= 0")
        object.__setattr__(self, "center", c)

    def bounds(self):
        return self.center - self.radius, self.center + self.radius

    def sample(self, x: np.ndarray) -> np.ndarray:
        q = np.sum((np.asarray(x, float) - self.center) ** 2, axis=-1) / self.radius**2
        base = np.clip(1.0 - q, 0.0, 1.0)
        shape = base**self.falloff if self.falloff > 0 else (q <= 1.0).astype(float)
        return self.density * shape

    def cell_bound(self, lo, hi):
        """The density bound where the box's nearest point to the centre is in the ball."""
        near = np.clip(self.center, lo, hi)
        inside = np.sum((near - self.center) ** 2, axis=-1) <= self.radius**2 * (1 + 1e-9)
        return np.where(inside, self.max_density, 0.0)

    def packed(self) -> PackedDensity:
        return PackedDensity(float(self.density), float(self.falloff), (*self.center, self.radius))


@dataclass(frozen=True)
class NoiseDensity(_AnalyticField):
    """Fractal value noise in the box [lo, hi] (metres):
    density * clamp((n(x) - cutoff) / (1 - cutoff), 0, 1), n = core/numerics/noise.py value_noise of
    (x - lo) / cell, ``octaves`` octaves, lattice hashed from ``seed``."""

    lo: np.ndarray
    hi: np.ndarray
    density: float = 1.0
    cell: float = 0.25
    seed: int = 0
    octaves: int = 3
    cutoff: float = 0.4

    kind = "noise"

    def __post_init__(self):
        lo, hi = _box_bounds(self.lo, self.hi, "noise box")
        _check_scalar_density(self.density)
        if not self.cell > 0 or not (1 <= int(self.octaves) <= 6) or not (0.0 <= self.cutoff < 1.0):
            raise SceneError("noise density needs cell > 0, 1 <= octaves <= 6 and 0 <= cutoff < 1")
        if not (0 <= int(self.seed) < 2**24):
            raise SceneError("noise seed must be in [0, 2^24)")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "octaves", int(self.octaves))

    def bounds(self):
        return self.lo, self.hi

    def sample(self, x: np.ndarray) -> np.ndarray:
        from ..numerics.noise import value_noise

        x = np.asarray(x, float)
        inside = _inside_box(x, self.lo, self.hi)
        n = value_noise((x - self.lo) / self.cell, self.seed, self.octaves)
        shaped = np.clip((n - self.cutoff) / (1.0 - self.cutoff), 0.0, 1.0)
        return np.where(inside, self.density * shaped, 0.0)

    @property
    def sample_cost(self) -> int:
        return 1 + 15 * self.octaves  # per octave: 8 lattice corners and their interpolation

    def cell_bound(self, lo, hi):
        """Value noise is, per octave, a convex combination of its lattice corners, so the
        largest lattice value over the box's corners bounds it (core/numerics/noise.py)."""
        from ..numerics.noise import _lattice

        shape = lo.shape[:-1]
        acc = np.zeros(shape)
        amp_sum = 0.0
        for o in range(self.octaves):
            f = 2.0**o / self.cell
            a = np.floor((lo - self.lo) * f).astype(np.int64) - 1
            b = np.floor((hi - self.lo) * f).astype(np.int64) + 2
            flat_a, flat_b = a.reshape(-1, 3), b.reshape(-1, 3)
            best = np.zeros(len(flat_a))
            for n in range(len(flat_a)):
                rx, ry, rz = (np.arange(flat_a[n, k], flat_b[n, k] + 1) for k in range(3))
                gx, gy, gz = np.meshgrid(rx, ry, rz, indexing="ij")
                best[n] = _lattice(gx, gy, gz, self.seed + o).max()
            acc += 0.5**o * best.reshape(shape)
            amp_sum += 0.5**o
        n_max = acc / amp_sum
        bound = self.density * np.clip((n_max - self.cutoff) / (1.0 - self.cutoff), 0.0, 1.0)
        blo, bhi = self.bounds()
        return np.where(_overlap(lo, hi, blo, bhi), bound, 0.0)

    def packed(self) -> PackedDensity:
        return PackedDensity(float(self.density), 0.0, (self.cell, self.seed, self.octaves, self.cutoff))


@dataclass(frozen=True)
class DensityReport:
    """What ``sanitize_density`` repaired."""

    nonfinite: int = 0
    negative: int = 0

    def messages(self) -> list[str]:
        out = []
        if self.nonfinite:
            out.append(f"{self.nonfinite} NaN or infinite voxels set to 0")
        if self.negative:
            out.append(f"{self.negative} negative voxels clamped to 0")
        return out


def sanitize_density(data: np.ndarray) -> tuple[np.ndarray, DensityReport]:
    """Return a float32 copy with NaN/inf set to 0 and negatives clamped to 0."""
    a = np.array(data, dtype=np.float32, copy=True)
    bad = ~np.isfinite(a)
    n_bad = int(bad.sum())
    a[bad] = 0.0
    neg = a < 0
    n_neg = int(neg.sum())
    a[neg] = 0.0
    return a, DensityReport(n_bad, n_neg)


@dataclass(frozen=True)
class VoxelGrid:
    """Dense density grid.

    data: float32 array (nz, ny, nx), already padded (use ``from_array``), >= 0 and finite.
    index_to_world: 4x4 affine matrix taking (i, j, k, 1) (x, y, z voxel indices into
    ``data[k, j, i]``) to world metres.
    """

    data: np.ndarray = field(repr=False)
    index_to_world: np.ndarray = field(repr=False)

    kind = "grid"
    constant = False
    sample_cost = 1

    def __post_init__(self):
        d = np.ascontiguousarray(self.data, dtype=np.float32)
        if d.ndim != 3 or min(d.shape) < 1:
            raise SceneError(f"a voxel grid must be a non-empty 3D array, got shape {d.shape}")
        if not np.all(np.isfinite(d)) or np.any(d < 0):
            raise SceneError("voxel densities must be finite and >= 0 (use sanitize_density)")
        m = np.asarray(self.index_to_world, float)
        if m.shape != (4, 4) or abs(np.linalg.det(m[:3, :3])) < 1e-30:
            raise SceneError("a voxel grid transform must be an invertible 4x4 matrix")
        object.__setattr__(self, "data", d)
        object.__setattr__(self, "index_to_world", m)
        object.__setattr__(self, "_world_to_index", np.linalg.inv(m))
        object.__setattr__(self, "_max", float(d.max()))

    @classmethod
    def from_array(cls, data_zyx, index_to_world=None, pad: bool = True) -> VoxelGrid:
        """Build from an unpadded (nz, ny, nx) array; adds one voxel of zeros around it
        and shifts the transform so that original voxel (i, j, k) stays where it was."""
        d = np.asarray(data_zyx, dtype=np.float32)
        m = np.eye(4) if index_to_world is None else np.asarray(index_to_world, float)
        if pad:
            d = np.pad(d, 1)
            shift = np.eye(4)
            shift[:3, 3] = -1.0
            m = m @ shift
        return cls(d, m)

    @property
    def shape_xyz(self) -> tuple[int, int, int]:
        nz, ny, nx = self.data.shape
        return nx, ny, nz

    @property
    def world_to_index(self) -> np.ndarray:
        return self._world_to_index

    @property
    def max_density(self) -> float:
        return self._max

    @property
    def voxel_size(self) -> float:
        """Smallest voxel edge length (metres)."""
        return float(np.min(np.linalg.norm(self.index_to_world[:3, :3], axis=0)))

    @property
    def feature_size(self) -> float:
        return self.voxel_size

    @property
    def voxels(self) -> np.ndarray:
        return self.data

    def support(self):
        """The box of the non-zero voxels grown by one voxel (the reach of trilinear
        filtering); None when every voxel is 0."""
        nz = np.argwhere(self.data > 0)  # (k, (z, y, x))
        if len(nz) == 0:
            return None
        i_lo, i_hi = nz.min(axis=0)[::-1] - 1.0, nz.max(axis=0)[::-1] + 1.0
        corners = np.array(np.meshgrid(*zip(i_lo, i_hi), indexing="ij")).reshape(3, -1).T
        w = corners @ self.index_to_world[:3, :3].T + self.index_to_world[:3, 3]
        return w.min(axis=0), w.max(axis=0)

    def cell_bound(self, lo, hi):
        """The largest voxel over each box's index-space footprint, one voxel of margin on
        both sides (trilinear footprints, and float32 rounding of cell indices on the GPU)."""
        nz, ny, nx = self.data.shape
        m = self._world_to_index
        shape = lo.shape[:-1]
        corners = []
        for cx in (0, 1):
            for cy in (0, 1):
                for cz in (0, 1):
                    c = np.where(np.array([cx, cy, cz], bool), hi, lo)
                    corners.append(c @ m[:3, :3].T + m[:3, 3])
        corners = np.stack(corners, 0)
        hi_idx = np.array([nx - 1, ny - 1, nz - 1])
        ilo = np.clip(np.floor(corners.min(0)).astype(np.int64) - 1, 0, hi_idx).reshape(-1, 3)
        ihi = np.clip(np.floor(corners.max(0)).astype(np.int64) + 1, 0, hi_idx).reshape(-1, 3)
        out = np.zeros(len(ilo), np.float32)
        for n in range(len(out)):  # a few thousand cells: a loop is fast enough
            a, b = ilo[n], ihi[n]
            out[n] = self.data[a[2]:b[2] + 1, a[1]:b[1] + 1, a[0]:b[0] + 1].max()
        return out.reshape(shape)

    def packed(self) -> PackedDensity:
        return PackedDensity(world_to_index=self._world_to_index, grid_shape=self.shape_xyz)

    def block_averaged(self, k: int) -> VoxelGrid:
        """The grid k times coarser per axis: each new voxel the mean of a k^3 block of the
        unpadded voxels (the coarser mip level a renderer uses when the full one does not
        fit), same world placement: new index i sits at old index k i + (k - 1) / 2."""
        k = int(k)
        if k < 1:
            raise InputError(f"a block size must be at least 1, got {k}")
        inner = self.data[1:-1, 1:-1, 1:-1] if min(self.data.shape) > 2 else self.data
        nz, ny, nx = (-(-n // k) * k for n in inner.shape)
        full = np.zeros((nz, ny, nx), np.float32)
        full[: inner.shape[0], : inner.shape[1], : inner.shape[2]] = inner
        coarse = full.reshape(nz // k, k, ny // k, k, nx // k, k).mean(axis=(1, 3, 5), dtype=np.float64)
        # padded index 1 is the first inner voxel; the block of k starting there is centred at 1 + (k - 1) / 2
        start = 1.0 if inner is not self.data else 0.0
        m = np.eye(4)
        m[:3, :3] *= k
        m[:3, 3] = start + (k - 1) / 2.0
        return VoxelGrid.from_array(coarse.astype(np.float32), self.index_to_world @ m)

    def bounds(self):
        """World AABB of the grid's domain: index box [-0.5, n - 0.5] on each axis."""
        n = np.array(self.shape_xyz, float)
        corners = np.array(np.meshgrid(*[[-0.5, s - 0.5] for s in n], indexing="ij"))
        corners = corners.reshape(3, -1).T
        w = corners @ self.index_to_world[:3, :3].T + self.index_to_world[:3, 3]
        return w.min(axis=0), w.max(axis=0)

    def sample(self, x: np.ndarray) -> np.ndarray:
        """Trilinear density at world points x (..., 3)."""
        return trilinear(self.data, affine_points(self._world_to_index, x))


def affine_points(m: np.ndarray, x) -> np.ndarray:
    """m (4x4 affine) applied to points x (..., 3) with multiply-adds, not a matmul: a
    (N, 3) @ (3, 3) product goes through BLAS threads, which on a busy 2-core machine was
    measured 20x slower than the arithmetic it stands for."""
    x = np.asarray(x, float)
    lin = m[:3, :3]
    if np.all(lin == np.diag(np.diag(lin))):
        return x * np.diag(lin) + m[:3, 3]
    return x[..., 0:1] * lin[:, 0] + x[..., 1:2] * lin[:, 1] + x[..., 2:3] * lin[:, 2] + m[:3, 3]


def trilinear(data: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of ``data[k, j, i]`` at index coordinates p (..., 3) = (i, j, k),
    clamping indices to the edge (OpenGL CLAMP_TO_EDGE, LINEAR)."""
    nz, ny, nx = data.shape
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    i0 = np.floor(p).astype(np.int64)
    f = (p - i0).astype(np.float32)
    hi = np.array([nx - 1, ny - 1, nz - 1])
    a = np.clip(i0, 0, hi)
    b = np.clip(i0 + 1, 0, hi)
    flat = data.ravel()
    sy, sz = nx, nx * ny
    fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
    out = np.zeros(len(p), np.float32)
    for zi, wz in ((a[:, 2], 1 - fz), (b[:, 2], fz)):
        for yi, wy in ((a[:, 1], 1 - fy), (b[:, 1], fy)):
            row = zi * sz + yi * sy
            out += wz * wy * ((1 - fx) * flat[row + a[:, 0]] + fx * flat[row + b[:, 0]])
    return out.reshape(shape)


def _box_bounds(lo, hi, what: str):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise SceneError(f"{what} bounds must satisfy lo < hi, got {lo} {hi}")
    return lo, hi


def _inside_box(x: np.ndarray, lo, hi) -> np.ndarray:
    return np.all((x >= lo) & (x <= hi), axis=-1)


def _overlap(lo, hi, blo, bhi) -> np.ndarray:
    """Whether each box [lo, hi] (..., 3) overlaps the box [blo, bhi]."""
    return np.all((hi >= blo) & (lo <= bhi), axis=-1)


def _check_scalar_density(v):
    if not np.isfinite(v) or v < 0:
        raise SceneError(f"density must be finite and >= 0, got {v}")


# --------------------------------------------------------------------------- media


def _rgb_coefficient(value, what: str, unit: str = "1/m") -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what} must be finite, got {a.tolist()}")
    if np.any(a < 0):
        raise InputError(f"{what} must be >= 0 ({unit}), got {a.tolist()}")
    return a


@dataclass(frozen=True)
class Medium:
    """A density field with RGB coefficients per unit density (1/m) and HG asymmetry g.

    emission: RGB radiance emitted per unit length per unit density, W/(m^3 sr) (Cycles'
    volume emission: a ray gains integral T(t) d(t) emission dt); None (the default, and
    what an all-zero emission becomes) for a medium that does not emit, so the cache keys
    of the media without emission stay what they were.
    """

    density: DensityField
    sigma_s: np.ndarray
    sigma_a: np.ndarray
    g: float = 0.0
    name: str = "medium"
    emission: np.ndarray | None = field(default=None, metadata={"fingerprint_omit_default": True})
    #: a phase function other than HG(g) (core/numerics/phase.py: Rayleigh, Draine, Mie,
    #: FournierForand); None is HG(g). With one set, g is its mean cosine, the HG lobe the
    #: methods that take only HG use in its place.
    phase_function: object = field(default=None, metadata={"fingerprint_omit_default": True})

    def __post_init__(self):
        object.__setattr__(self, "sigma_s", _rgb_coefficient(self.sigma_s, "sigma_s"))
        object.__setattr__(self, "sigma_a", _rgb_coefficient(self.sigma_a, "sigma_a"))
        if self.emission is not None:
            e = _rgb_coefficient(self.emission, "emission", "W/(m^3 sr)")
            object.__setattr__(self, "emission", e if np.any(e > 0) else None)
        if self.phase_function is not None:
            object.__setattr__(self, "g", float(self.phase_function.g))
        if not (-1.0 < float(self.g) < 1.0):
            raise InputError(f"Henyey-Greenstein g must be in (-1, 1), got {self.g}")

    @classmethod
    def from_principled(cls, density, color=(1, 1, 1), density_scale=1.0,
                        absorption_color=(0, 0, 0), anisotropy=0.0, name="medium"):
        """Blender's Principled Volume: sigma_s = Color * Density,
        sigma_a = (1 - Color) (1 - sqrt(AbsorptionColor)) * Density, as Cycles'
        svm_node_principled_volume computes it."""
        sigma_s, sigma_a = principled_coefficients(color, density_scale, absorption_color)
        return cls(density, sigma_s, sigma_a, float(anisotropy), name)

    @property
    def sigma_t(self) -> np.ndarray:
        return self.sigma_s + self.sigma_a

    @property
    def emits(self) -> bool:
        return self.emission is not None

    @property
    def emission_rgb(self) -> np.ndarray:
        """The emission (3,) in W/(m^3 sr) per unit density, zeros when it does not emit."""
        return np.zeros(3) if self.emission is None else self.emission

    @property
    def phase(self):
        """The medium's phase function (core/numerics/phase.py PhaseFunction)."""
        from ..numerics.phase import HenyeyGreenstein

        return HenyeyGreenstein(self.g) if self.phase_function is None else self.phase_function

    @property
    def albedo(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.sigma_t > 0, self.sigma_s / self.sigma_t, 0.0)

    def bounds(self):
        return self.density.bounds()

    @property
    def homogeneous(self) -> bool:
        return bool(self.density.constant)

    def extinction(self, x: np.ndarray) -> np.ndarray:
        """sigma_t at world points x (..., 3) -> (..., 3) in 1/m."""
        return self.density.sample(x)[..., None] * self.sigma_t


def principled_coefficients(color, density, absorption_color=(0, 0, 0)):
    """Principled Volume inputs -> (sigma_s, sigma_a) in 1/m per unit of the density field."""
    color = np.clip(np.broadcast_to(np.asarray(color, float), (3,)), 0.0, None)
    absorption_color = np.clip(np.broadcast_to(np.asarray(absorption_color, float), (3,)), 0.0, None)
    d = float(density)
    if not np.isfinite(d) or d < 0:
        raise InputError(f"Principled Volume density must be finite and >= 0, got {density}")
    sigma_s = color * d
    sigma_a = np.maximum(1.0 - color, 0.0) * np.maximum(1.0 - np.sqrt(absorption_color), 0.0) * d
    return sigma_s, sigma_a
