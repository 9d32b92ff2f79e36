"""The world's light scattered into the medium, as a set of directional samples.

A world of radiance L(w) lights a medium point x with in-scattered radiance

    S(x, v) = sigma_s(x) integral over the sphere of p(w . v) L(w) T(x, w) dw,

T the transmittance toward the world. On K spherical-Fibonacci directions w_k (equal
solid angles 4 pi / K) this is a sum of K directional lights, each arriving from w_k with
irradiance E_k = L(w_k) 4 pi / K; every method that lights with SunLights (raymarch,
single_reference) then marches T toward each of them. The quadrature error is the
phase function's: over random view directions its worst case, measured here by
``phase_quadrature_error``, is 0.2 % (g = 0.2), 3.4 % (g = 0.5), 81 % (g = 0.8) at K = 32
and 0.1 %, 1.0 %, 26 % at K = 64; ``directions_for`` picks K from the media's largest |g|.

``WorldSampleLight`` is a SunLight whose kind says where it came from: the path tracer
(core/references/path_reference.py) already lights with the world on escape and skips them, and the
Blender export writes the world itself instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..numerics.phase import henyey_greenstein
from .lights import SunLight


@dataclass(frozen=True)
class WorldSampleLight(SunLight):
    """One world direction: light travelling along ``direction`` with irradiance
    L(-direction) x 4 pi / K (W/m^2)."""

    kind = "world_sample"


def fibonacci_directions(k: int) -> np.ndarray:
    """K unit vectors (K, 3) of a spherical Fibonacci set (equal areas, z from 1 to -1)."""
    i = np.arange(int(k)) + 0.5
    z = 1.0 - 2.0 * i / k
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def phase_quadrature_error(k: int, g: float, n_views: int = 2000, seed: int = 0) -> float:
    """max over random view directions |sum_k p(w_k . v) 4 pi / K - 1| (HG of g)."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n_views, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    w = fibonacci_directions(k)
    s = (henyey_greenstein(v @ w.T, g) * (4.0 * np.pi / k)).sum(axis=1)
    return float(np.abs(s - 1.0).max())


def directions_for(max_abs_g: float) -> int:
    """K for the media's largest |g|: 32 up to 0.3, 64 up to 0.6, else 128."""
    g = float(max_abs_g) - 1e-6  # Blender stores g in float32: 0.3 is 0.30000001
    return 32 if g <= 0.3 else 64 if g <= 0.6 else 128


def world_sample_lights(radiance, k: int) -> list[WorldSampleLight]:
    """K directional lights standing for a world of radiance ``radiance``: an RGB constant
    or a function of unit directions (K, 3) -> (K, 3) (W/(m^2 sr)), the direction being
    where the light comes from."""
    w = fibonacci_directions(k)
    rad = radiance(w) if callable(radiance) else np.broadcast_to(np.asarray(radiance, float), w.shape)
    e = np.asarray(rad, float) * (4.0 * np.pi / k)
    return [WorldSampleLight(-w[i], e[i]) for i in range(k) if np.any(e[i] > 0)]


@dataclass(frozen=True)
class EnvironmentMap:
    """An equirectangular world image seen behind the medium: ``image`` (H, W, 3) radiance
    W/(m^2 sr), row 0 at the top, in Cycles' layout (core/sky/common.py: u = 0.5 -
    atan2(d_y, d_x) / (2 pi) across from the left, v = 1 - acos(d_z) / pi up from the
    bottom), sampled bilinearly at pixel centres (Cycles' Linear interpolation), wrapping
    in u and clamped in v. gpu_shaders/raymarch.glsl samples it the same way."""

    image: np.ndarray

    def __post_init__(self):
        img = np.ascontiguousarray(self.image, dtype=np.float32)
        if img.ndim != 3 or img.shape[2] != 3 or min(img.shape[:2]) < 1:
            raise SceneError(f"an environment image must be (H, W, 3), got shape {img.shape}")
        if not np.all(np.isfinite(img)) or np.any(img < 0):
            raise SceneError("environment radiance must be finite and >= 0")
        object.__setattr__(self, "image", img)

    def radiance(self, d: np.ndarray) -> np.ndarray:
        d = np.asarray(d, float)
        h, w = self.image.shape[:2]
        n = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
        u = np.mod(0.5 - np.arctan2(n[..., 1], n[..., 0]) / (2.0 * np.pi), 1.0)
        row = np.arccos(np.clip(n[..., 2], -1.0, 1.0)) / np.pi * h - 0.5
        col = u * w - 0.5
        r0, c0 = np.floor(row), np.floor(col)
        fr, fc = (row - r0)[..., None], (col - c0)[..., None]
        r0 = r0.astype(np.int64)
        c0 = c0.astype(np.int64)
        ra, rb = np.clip(r0, 0, h - 1), np.clip(r0 + 1, 0, h - 1)
        ca, cb = np.mod(c0, w), np.mod(c0 + 1, w)
        img = self.image.astype(float)
        top = img[ra, ca] * (1 - fc) + img[ra, cb] * fc
        bottom = img[rb, ca] * (1 - fc) + img[rb, cb] * fc
        return top * (1 - fr) + bottom * fr
