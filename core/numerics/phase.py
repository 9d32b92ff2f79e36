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

    def eval(self, cos_theta):
        return henyey_greenstein(cos_theta, self.g)

    def sample(self, u):
        return sample_henyey_greenstein(u, self.g)

    def pdf(self, cos_theta):
        return self.eval(cos_theta)
