"""The Blender World: what is seen behind the medium and the light it scatters into it.

Read from the World's node tree as Cycles evaluates it (Background Color x Strength, in
W/(m^2 sr): operators/blender_units.py):

- a constant Color: the background is that radiance, and it lights the medium through
  K equal-solid-angle directional samples (core/model/world_light.py);
- an Environment Texture (equirectangular, its Vector unlinked: the world direction, as
  the extension's own Generate Sky wires it) into Color: the image (downsampled to at
  most 256 x 128) is integrated over the K Voronoi cells of the sample directions, each
  cell becoming one directional light of irradiance sum L dOmega arriving from the cell's
  radiance-weighted mean direction (energy exact; the direction error is the cell's
  spread). The full image is seen behind the medium (Scene.environment, an
  EnvironmentMap: raymarch and absorption draw it; the other methods see black);
- anything else: read as black, named in a warning.

Pixel layout as core/sky_common.py (Cycles' direction_to_equirectangular): u = 0.5 -
atan2(d_y, d_x) / (2 pi), v = 1 - acos(d_z) / pi.
"""

from __future__ import annotations

import numpy as np

from ..core.evaluation.metrics import LUMA
from ..core.model.world_light import (
    EnvironmentMap,
    WorldSampleLight,
    directions_for,
    fibonacci_directions,
    phase_quadrature_error,
)
from ..core.sky.common import equirect_directions
from . import blender_units

MAX_TEXTURE = (256, 128)


def _image_array(image) -> np.ndarray:
    """(H, W, 3) float radiance of a bpy Image, row 0 at the top."""
    w, h = image.size
    px = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(h, w, image.channels)[::-1, :, :3].astype(float)


def _downsample(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    f = 1
    while w // f > MAX_TEXTURE[0] or h // f > MAX_TEXTURE[1]:
        f *= 2
    if f == 1:
        return img
    h2, w2 = h // f, w // f
    return img[:h2 * f, :w2 * f].reshape(h2, f, w2, f, 3).mean(axis=(1, 3))


def texture_lights(img: np.ndarray, k: int) -> list[WorldSampleLight]:
    """Directional lights integrating an equirectangular radiance image (H, W, 3) over
    the Voronoi cells of K Fibonacci directions (see the module docstring)."""
    img = _downsample(np.asarray(img, float))
    h, w = img.shape[:2]
    d = equirect_directions(w, h).reshape(-1, 3)
    theta = np.pi * (np.arange(h) + 0.5) / h
    domega = np.repeat((2 * np.pi / w) * (np.pi / h) * np.sin(theta), w)
    lum = img.reshape(-1, 3) @ LUMA
    dirs = fibonacci_directions(k)
    cell = np.argmax(d @ dirs.T, axis=1)
    lights = []
    for c in range(k):
        sel = cell == c
        if not sel.any():
            continue
        e = (img.reshape(-1, 3)[sel] * domega[sel, None]).sum(axis=0)
        if not np.any(e > 0):
            continue
        wsum = (d[sel] * (lum[sel] * domega[sel])[:, None]).sum(axis=0)
        comes_from = wsum / np.linalg.norm(wsum) if np.linalg.norm(wsum) > 0 else dirs[c]
        lights.append(WorldSampleLight(-comes_from, e))
    return lights


def read_world(bl_scene, max_abs_g: float, warnings: list[str], lighting: bool = True):
    """(background RGB seen behind the medium, world sample lights, environment): the
    environment is an EnvironmentMap (core/model/world_light.py) of an Environment Texture
    seen behind the medium, or None; with ``lighting`` False, no samples and no environment
    (the constant world is only seen behind the medium), said in a warning."""
    world = bl_scene.world
    if world is None:
        return np.zeros(3), [], None
    nt = world.node_tree
    if nt is None:
        color = np.array(world.color, float)
        return color, _constant_lights(color, max_abs_g, warnings, lighting), None
    out = next((n for n in nt.nodes if n.type == "OUTPUT_WORLD" and n.is_active_output), None)
    out = out or next((n for n in nt.nodes if n.type == "OUTPUT_WORLD"), None)
    if out is None or not out.inputs["Surface"].is_linked:
        return np.zeros(3), [], None
    bg = out.inputs["Surface"].links[0].from_node
    if bg.type != "BACKGROUND" or bg.inputs["Strength"].is_linked:
        warnings.append(f"world '{world.name}': node '{bg.name}' ({bg.bl_idname}) feeding the World Output is not "
                        "understood; the world is read as black (not seen, lighting nothing)")
        return np.zeros(3), [], None
    strength = float(bg.inputs["Strength"].default_value)
    color_in = bg.inputs["Color"]
    if not color_in.is_linked:
        color = blender_units.world_color_to_radiance(color_in.default_value[:3], strength)
        return color, _constant_lights(color, max_abs_g, warnings, lighting), None
    tex = color_in.links[0].from_node
    if tex.type != "TEX_ENVIRONMENT" or tex.image is None or tex.projection != "EQUIRECTANGULAR" \
            or tex.inputs["Vector"].is_linked:
        warnings.append(f"world '{world.name}': node '{tex.name}' ({tex.bl_idname}) driving the Background colour is "
                        "not understood (an equirectangular Environment Texture with its Vector unlinked is); "
                        "the world is read as black")
        return np.zeros(3), [], None
    if tex.image.colorspace_settings.name not in ("Non-Color", "Linear Rec.709", "Linear"):
        warnings.append(f"world '{world.name}': image '{tex.image.name}' is in colour space "
                        f"'{tex.image.colorspace_settings.name}'; its pixels are read as linear radiance")
    if not lighting:
        warnings.append(f"world '{world.name}': the Environment Texture '{tex.image.name}' neither lights the medium "
                        "(world_lighting is off) nor is seen behind it (read as black)")
        return np.zeros(3), [], None
    k = directions_for(max_abs_g)
    radiance = _image_array(tex.image) * strength
    lights = texture_lights(radiance, k)
    warnings.append(f"world '{world.name}': the Environment Texture '{tex.image.name}' lights the medium through "
                    f"{k} integrated directions and is seen behind it (raymarch and absorption; the other methods "
                    "see black behind the medium)")
    return np.zeros(3), lights, EnvironmentMap(radiance)


def _constant_lights(color, max_abs_g: float, warnings: list[str], lighting: bool = True):
    if not np.any(np.asarray(color) > 0):
        return []
    if not lighting:
        warnings.append("the world is seen behind the medium but not scattered into it (Cycles scatters it; "
                        "scene_from_blender(world_lighting=True) or cli.py render --blend --world-lighting "
                        "scatters it through directional samples, on the numpy core and the GPU raymarch)")
        return []
    k = directions_for(max_abs_g)
    err = phase_quadrature_error(k, max_abs_g)
    warnings.append(f"the world's constant light is scattered into the medium through {k} directional samples "
                    f"(phase quadrature error up to {100 * err:.1f}% at |g| = {max_abs_g:.2f})")
    from ..core.model.world_light import world_sample_lights

    return world_sample_lights(color, k)
