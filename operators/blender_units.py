"""Blender's light and volume units against the core's radiometry.

(Initial values; to be proven by renders against the project's references: see the
README's section on units.)

- Sun: Strength S (W/m^2) is the irradiance on a surface facing the sun.
- Point and spot: Power P (W) -> radiant intensity I = P / (4 pi) W/sr.
- World: Background colour times strength is the constant radiance W/(m^2 sr).
- Principled Volume: core/media.py principled_coefficients.
"""

import math

#: W/sr of intensity per W of Blender point/spot power
POINT_INTENSITY_PER_WATT = 1.0 / (4.0 * math.pi)
#: W/m^2 of irradiance per unit of sun strength
SUN_IRRADIANCE_PER_STRENGTH = 1.0


def point_power_to_intensity(power_w: float) -> float:
    return power_w * POINT_INTENSITY_PER_WATT


def point_intensity_to_power(intensity: float) -> float:
    return intensity / POINT_INTENSITY_PER_WATT
