"""Phase functions (1/sr).

Convention: cos_theta is the cosine between the direction light travels before the
scattering event and the direction it travels after it. For a camera ray with unit
direction d and light arriving along w_l (pointing from the light to the point),
cos_theta = dot(w_l, -d). g > 0 scatters forward.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

ISOTROPIC = 1.0 / (4.0 * np.pi)


def henyey_greenstein(cos_theta, g: float):
    """HG phase: (1 - g^2) / (4 pi (1 + g^2 - 2 g cos_theta)^(3/2)). g = 0 is isotropic."""
    g = float(g)
    if g == 0.0:
        return np.full_like(np.asarray(cos_theta, float), ISOTROPIC)
    denom = 1.0 + g * g - 2.0 * g * np.asarray(cos_theta, float)
    return (1.0 - g * g) / (4.0 * np.pi * denom * np.sqrt(denom))


def sample_henyey_greenstein(u, g: float):
    """Inverse-CDF sample of cos_theta for HG from uniforms u in [0, 1)."""
    u = np.asarray(u, float)
    if abs(g) < 1e-4:
        return 1.0 - 2.0 * u
    s = (1.0 - g * g) / (1.0 - g + 2.0 * g * u)
    return np.clip((1.0 + g * g - s * s) / (2.0 * g), -1.0, 1.0)


def rotate_direction(d, cos_t, phi):
    """Unit directions at angle acos(cos_t) from unit d (N, 3), azimuth phi."""
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    # Duff et al. 2017 branchless orthonormal basis
    sign = np.where(d[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + d[:, 2])
    b = d[:, 0] * d[:, 1] * a
    t1 = np.stack([1.0 + sign * d[:, 0] ** 2 * a, sign * b, -sign * d[:, 0]], axis=-1)
    t2 = np.stack([b, sign + d[:, 1] ** 2 * a, -d[:, 1]], axis=-1)
    out = (sin_t * np.cos(phi))[:, None] * t1 + (sin_t * np.sin(phi))[:, None] * t2 + cos_t[:, None] * d
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


class PhaseFunction(Protocol):
    """What a phase function gives the integrators (cos_theta as in this module's
    convention): eval(cos) the value (1/sr), sample(u) a cos_theta drawn from uniforms
    u in [0, 1), pdf(cos) the density of that sampling (1/sr)."""

    def eval(self, cos_theta): ...

    def sample(self, u): ...

    def pdf(self, cos_theta): ...


@dataclass(frozen=True)
class HenyeyGreenstein:
    """The Henyey-Greenstein phase function of asymmetry g (Blender's Anisotropy),
    sampled exactly by inverting its CDF, so pdf = eval."""

    g: float = 0.0

    @property
    def code(self):
        """Its numbers for the GPU (gpu_shaders/common/phase.glsl phase_eval): kind 0, g."""
        return 0, float(self.g), 0.0, 0.0

    def eval(self, cos_theta):
        return henyey_greenstein(cos_theta, self.g)

    def sample(self, u):
        return sample_henyey_greenstein(u, self.g)

    def pdf(self, cos_theta):
        return self.eval(cos_theta)


# --------------------------------------------------------------------------- Blender 5's other phases
# Cycles' Volume Scatter / Volume Coefficients phase options (kernel/closure/volume_util.h),
# each normalised over the sphere (tests/test_phase_functions.py). ``code`` gives the GPU its
# four numbers (gpu_shaders/common/phase.glsl phase_eval: the kind, then its parameters).

PHASE_HG, PHASE_RAYLEIGH, PHASE_DRAINE, PHASE_MIE, PHASE_FOURNIER_FORAND = 0, 1, 2, 3, 4


def rayleigh(cos_theta):
    """Rayleigh: 3 / (16 pi) (1 + cos^2)."""
    c = np.asarray(cos_theta, float)
    return 3.0 / (16.0 * np.pi) * (1.0 + c * c)


def draine(cos_theta, g: float, alpha: float):
    """Draine (2003): HG(g) (1 + alpha cos^2) / (1 + alpha (1 + 2 g^2) / 3); alpha = 0 is HG,
    g = 0 with alpha = 1 is Rayleigh."""
    c = np.asarray(cos_theta, float)
    return henyey_greenstein(c, g) * (1.0 + alpha * c * c) / (1.0 + alpha * (1.0 + 2.0 * g * g) / 3.0)


def mie_parameters(diameter_um: float) -> tuple[float, float, float, float]:
    """(g_HG, g_D, alpha, w_D) of Jendersie and d'Eon's (2023) fit of water droplets of
    diameter d (micrometres) as (1 - w_D) HG(g_HG) + w_D Draine(g_D, alpha), the four
    ranges of Cycles' phase_mie_fitted_parameters (their Eqs. 7-22)."""
    d = max(float(diameter_um), 0.0)
    if d <= 0.1:
        return 13.8 * d * d, 1.1456 * d * np.sin(9.29044 * d), 250.0, 0.252977 - 312.983 * d**4.3
    ln = np.log(d)
    if d < 1.5:
        a = (ln - 0.238604) * (ln + 1.00667)
        b = 0.507522 - 0.15677 * ln
        c = 1.19692 * np.cos(a / b) + 1.37932 * ln + 0.0625835
        return (0.862 - 0.143 * ln * ln, 0.379685 * np.cos(c) + 0.344213, 250.0,
                0.146209 * np.cos(3.38707 * ln + 2.11193) + 0.316072 + 0.0778917 * ln)
    if d < 5.0:
        lln = np.log(ln)
        return (0.0604931 * lln + 0.940256, 0.500411 - 0.081287 / (-2.0 * ln + np.tan(ln) + 1.27551),
                7.30354 * ln + 6.31675, 0.026914 * (ln - np.cos(5.68947 * (lln - 0.0292149))) + 0.3764)
    return (np.exp(-0.0990567 / (d - 1.67154)), np.exp(-2.20679 / (d + 3.91029) - 0.428934),
            np.exp(3.62489 - 8.29288 / (d + 5.52825)), np.exp(-0.599085 / (d - 0.641583) - 0.665888))


def fournier_forand(cos_theta, backscatter: float, ior: float):
    """Fournier-Forand (1999) for particles of relative index n = ``ior`` and backscatter
    fraction B, as Cycles writes it: with delta(theta) = 4 sin^2(theta/2) / (3 (n - 1)^2),
    the slope v = -ln(2 B (delta_90 - 1) + 1) / ln(delta_90),

        p = [v (1 - delta) - (1 - delta^v) + (delta (1 - delta^v) - v (1 - delta)) / sin^2(theta/2)]
            / (4 pi (1 - delta)^2 delta^v) + (delta_180^-v - 1) / (delta_180 - 1) (3 cos^2 - 1) / (16 pi)."""
    c = np.clip(np.asarray(cos_theta, float), -1.0, 1.0)
    n, v, k = _ff_coefficients(backscatter, ior)
    s2 = np.maximum(0.5 * (1.0 - c), 1e-12)
    delta = 4.0 * s2 / (3.0 * (n - 1.0) ** 2)
    dv = delta**v
    md, mdv = 1.0 - delta, 1.0 - dv
    near = np.abs(md) < 1e-3
    with np.errstate(all="ignore"):
        full = (v * md - mdv + (delta * mdv - v * md) / s2) / (4.0 * np.pi * md * md * dv)
        taylor = v * ((v - 1.0) - (v + 1.0) / s2) / (8.0 * np.pi) \
            + v * (v + 1.0) * md * (2.0 * (v - 1.0) - (2.0 * v + 1.0) / s2) / (24.0 * np.pi)
    p = np.where(near, taylor, full) + k / (16.0 * np.pi) * (3.0 * c * c - 1.0)
    return np.where(np.abs(c) >= 1.0, 0.0, p)


def _ff_coefficients(backscatter: float, ior: float):
    d90 = 4.0 * 0.5 / (3.0 * (ior - 1.0) ** 2)
    d180 = 4.0 / (3.0 * (ior - 1.0) ** 2)
    v = -np.log(2.0 * backscatter * (d90 - 1.0) + 1.0) / np.log(d90)
    return float(ior), float(v), float((d180**-v - 1.0) / (d180 - 1.0))


class _TabulatedSampling:
    """Sampling by the inverse of the phase's CDF in cos_theta, tabulated on TABLE points
    (trapezoids; peaked phases get points packed toward cos = 1), so pdf = eval to the
    table's accuracy (tests/test_phase_functions.py measures the sampled mean cosine)."""

    TABLE = 4096

    def _table(self):
        cached = getattr(self, "_cdf", None)
        if cached is None:
            s = np.linspace(0.0, 1.0, self.TABLE)
            c = 1.0 - 2.0 * s**3  # dense near the forward peak, cos from 1 down to -1
            c = c[::-1]
            p = 2.0 * np.pi * self.eval(c)
            cdf = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(c))])
            cached = (c, cdf / cdf[-1])
            object.__setattr__(self, "_cdf", cached)
        return cached

    def sample(self, u):
        c, cdf = self._table()
        return np.interp(np.asarray(u, float), cdf, c)

    def pdf(self, cos_theta):
        return self.eval(cos_theta)


@dataclass(frozen=True)
class Rayleigh:
    """Rayleigh scattering, sampled exactly: the CDF (mu + mu^3 / 3 + 4 / 3) / (8 / 3) = u
    is the depressed cubic mu^3 + 3 mu + 4 - 8 u = 0, solved by Cardano's formula."""

    @property
    def g(self) -> float:
        return 0.0

    @property
    def code(self):
        return PHASE_RAYLEIGH, 0.0, 0.0, 0.0

    def eval(self, cos_theta):
        return rayleigh(cos_theta)

    def sample(self, u):
        q = 4.0 - 8.0 * np.asarray(u, float)
        r = np.sqrt(0.25 * q * q + 1.0)
        return np.clip(np.cbrt(-0.5 * q + r) + np.cbrt(-0.5 * q - r), -1.0, 1.0)

    def pdf(self, cos_theta):
        return self.eval(cos_theta)


@dataclass(frozen=True)
class Draine(_TabulatedSampling):
    """Draine's phase of asymmetry parameter g and alpha (Blender's Anisotropy and Alpha)."""

    g_param: float
    alpha: float

    @property
    def g(self) -> float:
        """Mean cosine, Draine (2003) Eq. 6: g (1 + alpha (3 + 2 g^2) / 5) / (1 + alpha (1 + 2 g^2) / 3)."""
        g, a = self.g_param, self.alpha
        return float(g * (1.0 + a * (3.0 + 2.0 * g * g) / 5.0) / (1.0 + a * (1.0 + 2.0 * g * g) / 3.0))

    @property
    def code(self):
        return PHASE_DRAINE, float(self.g_param), float(self.alpha), 0.0

    def eval(self, cos_theta):
        return draine(cos_theta, self.g_param, self.alpha)


@dataclass(frozen=True)
class Mie(_TabulatedSampling):
    """Water droplets of ``diameter`` micrometres (Blender's Diameter): mie_parameters' mix
    (1 - w_D) HG(g_HG) + w_D Draine(g_D, alpha)."""

    diameter: float

    @property
    def parameters(self):
        return mie_parameters(self.diameter)

    @property
    def g(self) -> float:
        g_hg, g_d, alpha, w = self.parameters
        return float((1.0 - w) * g_hg + w * Draine(g_d, alpha).g)

    @property
    def code(self):
        """The fit's numbers for the GPU: (3 + w_D, g_HG, g_D, alpha) (0 <= w_D < 1)."""
        g_hg, g_d, alpha, w = self.parameters
        return PHASE_MIE + min(max(float(w), 0.0), 0.999999), float(g_hg), float(g_d), float(alpha)

    def eval(self, cos_theta):
        g_hg, g_d, alpha, w = self.parameters
        return (1.0 - w) * henyey_greenstein(cos_theta, g_hg) + w * draine(cos_theta, g_d, alpha)


@dataclass(frozen=True)
class FournierForand(_TabulatedSampling):
    """Fournier-Forand of backscatter fraction B and particle index of refraction n
    (Blender's Backscatter and IOR)."""

    backscatter: float
    ior: float

    @property
    def g(self) -> float:
        x = np.concatenate([np.geomspace(1e-14, 1e-3, 4000), np.linspace(1e-3, 2.0, 4000)[1:]])  # 1 - cos
        p = self.eval(1.0 - x)
        return float(np.trapezoid(p * (1.0 - x), x) / np.trapezoid(p, x))

    @property
    def code(self):
        """(4, n, v, (delta_180^-v - 1) / (delta_180 - 1)) for the GPU."""
        return (PHASE_FOURNIER_FORAND, *_ff_coefficients(self.backscatter, self.ior))

    def eval(self, cos_theta):
        return fournier_forand(cos_theta, self.backscatter, self.ior)
