"""Light sources: sun (directional), point and spot.

Each light answers, for points x, the direction toward the light, the distance to it and
the radiant quantity arriving at x before any attenuation by the medium:
irradiance E(x) in W/m^2 on a surface facing the light.

Blender's unit conventions (sun strength, point power) are converted in
``operators/scene_from_blender.py``; the core speaks radiometry only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError


def _rgb(value, what: str) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise SceneError(f"{what} must be finite and non-negative, got {a.tolist()}")
    return a


def _unit(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(a)
    if a.shape != (3,) or not np.isfinite(n) or n == 0:
        raise SceneError(f"{what} must be a non-zero 3-vector")
    return a / n


@dataclass(frozen=True)
class SunLight:
    """Directional light.

    direction: unit vector along which the light travels (from the sun into the scene).
    irradiance: RGB irradiance on a surface facing the sun, W/m^2.
    """

    direction: np.ndarray
    irradiance: np.ndarray

    kind = "sun"

    def __post_init__(self):
        object.__setattr__(self, "direction", _unit(self.direction, "sun direction"))
        object.__setattr__(self, "irradiance", _rgb(self.irradiance, "sun irradiance"))

    def incident(self, x: np.ndarray):
        """For points x (..., 3): (unit direction to the light, distance, E (..., 3))."""
        shape = np.shape(x)[:-1]
        to_light = np.broadcast_to(-self.direction, shape + (3,))
        dist = np.full(shape, np.inf)
        return to_light, dist, np.broadcast_to(self.irradiance, shape + (3,))


@dataclass(frozen=True)
class PointLight:
    """Isotropic point light.

    position: metres. intensity: RGB radiant intensity, W/sr (power = 4 pi intensity).
    """

    position: np.ndarray
    intensity: np.ndarray

    kind = "point"

    def __post_init__(self):
        p = np.asarray(self.position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SceneError("point light position must be a finite 3-vector")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "intensity", _rgb(self.intensity, "point light intensity"))

    @classmethod
    def from_power(cls, position, power_w) -> PointLight:
        """From radiant power (W, RGB or scalar) emitted uniformly over 4 pi sr."""
        return cls(position, np.asarray(power_w, float) / (4.0 * np.pi))

    def _falloff(self, to_light_unit: np.ndarray) -> np.ndarray:
        return np.ones(to_light_unit.shape[:-1])

    def incident(self, x: np.ndarray):
        v = self.position - np.asarray(x, float)
        dist = np.linalg.norm(v, axis=-1)
        safe = np.maximum(dist, 1e-12)
        to_light = v / safe[..., None]
        e = self.intensity * (self._falloff(to_light) / (safe * safe))[..., None]
        return to_light, dist, e


@dataclass(frozen=True)
class SpotLight(PointLight):
    """Point light restricted to a cone, with Blender's smooth edge.

    direction: unit axis of the cone (along which light travels).
    spot_size: full cone angle (radians). blend: 0..1 softness of the edge.
    """

    direction: np.ndarray = (0.0, 0.0, -1.0)
    spot_size: float = np.pi / 4
    blend: float = 0.15

    kind = "spot"

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "direction", _unit(self.direction, "spot direction"))
        if not (0.0 < self.spot_size <= np.pi):
            raise SceneError(f"spot size {self.spot_size} rad is outside (0, pi]")
        if not (0.0 <= self.blend <= 1.0):
            raise SceneError(f"spot blend {self.blend} is outside [0, 1]")

    def _falloff(self, to_light_unit: np.ndarray) -> np.ndarray:
        # Cycles' spot_attenuation: zero outside the cone, smoothstep over the blend band.
        cos_half = np.cos(0.5 * self.spot_size)
        t = (-to_light_unit) @ self.direction - cos_half
        smooth = (1.0 - cos_half) * self.blend
        if smooth > 0:
            s = np.clip(t / smooth, 0.0, 1.0)
            return np.where(t > 0, s * s * (3.0 - 2.0 * s), 0.0)
        return (t > 0).astype(float)


Light = SunLight | PointLight | SpotLight
