"""Blender's light and volume units against the core's radiometry (measured).

(Being measured: see tests/test_cycles.py.)
"""

import math

import numpy as np

#: W/sr of intensity per W of Blender point/spot power
POINT_INTENSITY_PER_WATT = 1.0 / (4.0 * math.pi)
#: W/m^2 of irradiance per unit of sun strength
SUN_IRRADIANCE_PER_STRENGTH = 1.0
#: W/(m^2 sr) of radiance per unit of world colour x strength
WORLD_RADIANCE_PER_UNIT = 1.0


def point_power_to_intensity(power_w):
    """Blender point/spot Power (W) -> radiant intensity (W/sr)."""
    return np.asarray(power_w, float) * POINT_INTENSITY_PER_WATT if np.ndim(power_w) else power_w * POINT_INTENSITY_PER_WATT


def point_intensity_to_power(intensity):
    """Radiant intensity (W/sr) -> Blender point/spot Power (W)."""
    return np.asarray(intensity, float) / POINT_INTENSITY_PER_WATT if np.ndim(intensity) else intensity / POINT_INTENSITY_PER_WATT


def sun_strength_to_irradiance(strength):
    return np.asarray(strength, float) * SUN_IRRADIANCE_PER_STRENGTH


def sun_irradiance_to_strength(irradiance):
    return np.asarray(irradiance, float) / SUN_IRRADIANCE_PER_STRENGTH


def world_color_to_radiance(color, strength=1.0):
    return np.asarray(color, float) * float(strength) * WORLD_RADIANCE_PER_UNIT


def radiance_to_world_color(radiance):
    """Constant radiance -> Background colour at strength 1."""
    return tuple(float(v) for v in np.asarray(radiance, float) / WORLD_RADIANCE_PER_UNIT)
