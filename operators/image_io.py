"""Images on disk (OpenEXR, scene-linear float) and as Blender Images.

EXRs are written with OpenImageIO, bundled with Blender, so pixel values are stored
exactly as computed (no view transform, no colour-space conversion).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import InputError

GENERATED_TAG = "participating_media_generated"


def _oiio():
    import bpy

    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio

    return oiio


def write_exr(path, image: np.ndarray) -> Path:
    """Write (H, W, C) float32, row 0 at the top, as a 32-bit float EXR (RGBA for C = 4)."""
    oiio = _oiio()
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise InputError(f"output must be an .exr file, got '{path}'")
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.ascontiguousarray(image, dtype=np.float32)
    h, w, c = img.shape
    spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
    spec.channelnames = ("R", "G", "B", "A")[:c] if c <= 4 else tuple(f"C{i}" for i in range(c))
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), spec):
        raise InputError(f"cannot write '{path}': {oiio.geterror()}")
    ok = out.write_image(img)
    out.close()
    if not ok:
        raise InputError(f"cannot write '{path}': {oiio.geterror()}")
    return path


def read_exr(path) -> np.ndarray:
    """Read an EXR as float32 (H, W, C), row 0 at the top."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"cannot read '{path}': {oiio.geterror()}")
    try:
        data = inp.read_image(format=oiio.FLOAT)
    finally:
        inp.close()
    if data is None:
        raise InputError(f"cannot read '{path}'")
    return np.asarray(data, dtype=np.float32)


def to_blender_image(name: str, image: np.ndarray, colorspace: str = "Linear Rec.709"):
    """Store a float image in bpy.data.images. An existing image of that name is reused
    only if this project made it; a user's image is never overwritten."""
    import bpy

    h, w, c = image.shape
    img = bpy.data.images.get(name)
    if img is not None and not img.get(GENERATED_TAG):
        base, k = name, 1
        while bpy.data.images.get(name) is not None:
            name = f"{base}.pm{k:03d}"
            k += 1
        img = None
    if img is not None and (img.size[0] != w or img.size[1] != h):
        img.scale(w, h)
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
        img[GENERATED_TAG] = True
    img.colorspace_settings.name = colorspace
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :c] = image[..., :4]
    img.pixels.foreach_set(rgba[::-1].ravel())  # Blender's row 0 is the bottom
    img.update()
    return img
