"""What is written to the Image and the EXR: Blender's film, opaque or transparent.

A method's RenderResult keeps the project's contract: RGB = L_m + V * B, alpha = 1 - mean T,
where L_m is the radiance the medium (and any opaque surface, attenuated) sends to the
camera, B the constant world radiance (Scene.background) and V (H, W, 3) the per-channel
*background visibility*: the camera ray's transmittance T where it escapes to the world and
0 where it ends on an opaque surface.

Like Cycles, the written image follows ``scene.render.film_transparent``:

- opaque film: RGB = L_m + V * B (the method's RGB, background included), alpha = 1;
- transparent film: premultiplied RGB = L_m (no background seen directly; the world still
  lights the medium where the method scatters it), alpha = 1 - mean V, and V itself as an
  extra EXR layer ``Transmittance.{R,G,B}``, since a coloured medium cannot be composited
  with one alpha: over a background B', the opaque image is RGB + V * B'.

How V is obtained, exactly, for each method:

- from ``result.info["transmittance"]`` (the method's own per-channel T of the camera ray
  up to the first surface; single_reference and the path tracer return it), times the
  escape mask of the camera rays (Scene.opaque_hit);
- ``cycles`` composites the background itself with the mean transmittance (see
  operators/cycles_reference.py), so V = 1 - alpha in every channel;
- ``absorption`` and ``absorption_reference`` draw no world at all (their RGB is the
  emission 1 - T per channel): L_m = RGB, V = (1 - RGB) times the escape mask, exactly, and
  their opaque film adds V * B (the world seen through the medium, as Blender would show it);
- every other method is linear in B with B entering only as V * B, deterministically
  (same samples whatever B): two more renders with B = 0 and B = 1 on the same device give
  L_m = I(0) and V = I(1) - I(0).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

#: methods whose background is composited with the grey mean transmittance (1 - alpha)
GREY_COMPOSITE = ("cycles",)
#: methods whose image is the emission 1 - T per channel, without the world
EMISSION_ONLY = ("absorption", "absorption_reference")
TRANSMITTANCE_CHANNELS = ("Transmittance.R", "Transmittance.G", "Transmittance.B")


@dataclass
class Film:
    """image: (H, W, 4) float32 as written (premultiplied when transparent);
    transmittance: (H, W, 3) float32 background visibility V (transparent film only)."""

    image: np.ndarray
    transparent: bool
    transmittance: np.ndarray | None = None

    def exr_channels(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """The EXR's pixels and channel names: RGBA, plus the transmittance layer."""
        if self.transmittance is None:
            return self.image, ("R", "G", "B", "A")
        return (np.concatenate([self.image, self.transmittance], axis=-1).astype(np.float32),
                ("R", "G", "B", "A") + TRANSMITTANCE_CHANNELS)


def escape_mask(scene) -> np.ndarray:
    """(H, W) True where the camera ray reaches the world (no opaque surface in the way)."""
    if not scene.meshes:
        return np.ones((scene.camera.height, scene.camera.width), bool)
    o, d = scene.camera.rays()
    t_hit, _ = scene.opaque_hit(o, d)
    return ~np.isfinite(t_hit)


def separate_background(scene, result, render=None) -> tuple[np.ndarray, np.ndarray]:
    """(L_m (H, W, 3), V (H, W, 3)), both float32, such that result RGB = L_m + V * B.

    render(scene, method, device, params) -> RenderResult re-renders (default
    operators.pipeline.render) for methods that need the two-background construction."""
    rgb = result.image[..., :3].astype(np.float64)
    bg = np.asarray(scene.background, float)
    if getattr(scene, "environment", None) is not None:  # an environment image: B per pixel
        bg = scene.background_radiance(scene.camera.rays()[1])
    T = result.info.get("transmittance")
    if isinstance(T, np.ndarray) and T.shape == rgb.shape:
        V = T.astype(np.float64) * escape_mask(scene)[..., None]
        return (rgb - V * bg).astype(np.float32), V.astype(np.float32)
    if result.method in EMISSION_ONLY:
        V = np.clip(1.0 - rgb, 0.0, 1.0) * escape_mask(scene)[..., None]
        return rgb.astype(np.float32), V.astype(np.float32)
    if result.method in GREY_COMPOSITE:
        V = np.repeat(1.0 - result.image[..., 3:4].astype(np.float64), 3, axis=-1)
        return (rgb - V * bg).astype(np.float32), V.astype(np.float32)
    if render is None:
        from .pipeline import render
    black = render(replace(scene, background=np.zeros(3), environment=None), result.method, result.device,
                   result.params)
    white = render(replace(scene, background=np.ones(3), environment=None), result.method, result.device,
                   result.params)
    L = black.image[..., :3].astype(np.float64)
    V = np.clip(white.image[..., :3].astype(np.float64) - L, 0.0, 1.0)
    return L.astype(np.float32), V.astype(np.float32)


def make_film(scene, result, transparent: bool, render=None) -> tuple[Film, list[str]]:
    """The Film to write for ``result`` and any warning about it."""
    warnings: list[str] = []
    h, w = result.image.shape[:2]
    if not transparent:
        img = result.image.astype(np.float32, copy=True)
        has_env = getattr(scene, "environment", None) is not None
        if result.method in EMISSION_ONLY and (has_env or np.any(np.asarray(scene.background) > 0)):
            L, V = separate_background(scene, result, render)
            world = scene.background_radiance(scene.camera.rays()[1]) if has_env else scene.background
            img[..., :3] = L + V * np.asarray(world, np.float32)
        img[..., 3] = 1.0
        return Film(img, False), warnings
    L, V = separate_background(scene, result, render)
    neg = L < 0
    if neg.any():  # the path tracer's directly seen background is noisy; its mean is V * B
        warnings.append(f"transparent film: {int(neg.sum())} values below 0 after removing the background "
                        "(the method's noise) set to 0")
        L = np.maximum(L, 0.0)
    img = np.empty((h, w, 4), np.float32)
    img[..., :3] = L
    img[..., 3] = 1.0 - V.mean(axis=-1)
    return Film(img, True, V), warnings


def composite_over(film: Film, background) -> np.ndarray:
    """The transparent film over a constant background: RGB + V * B, alpha 1 (what the
    opaque film holds when B is the scene's world)."""
    out = film.image.astype(np.float64, copy=True)
    out[..., :3] += film.transmittance * np.asarray(background, float)
    out[..., 3] = 1.0
    return out.astype(np.float32)
