"""The raster path of the GPU layer: offscreen float render targets, depth test, blending,
batches from numpy vertex arrays, instanced draws, readback.

Shared by every rasterising method (shadow maps today; slices, billboards and light
propagation volumes later). Conventions, checked on llvmpipe (tests/test_raster.py):

- A target is a ``GPUFrameBuffer`` with float colour attachments (``RGBA32F``, ``R32F``,
  ...) and optionally a ``DEPTH_COMPONENT32F`` depth attachment.
- Window coordinates are OpenGL's: texel (i, j) covers [i, i+1] x [j, j+1], its centre at
  (i + 0.5, j + 0.5), row j = 0 at the BOTTOM; NDC (x, y) in [-1, 1] maps to
  ((x + 1) / 2 * w, (y + 1) / 2 * h) of the viewport. Depth is (z_ndc + 1) / 2.
- Readback keeps GL's row order (row 0 = bottom); ``runtime.read_image`` flips for images.
- Blend modes (Blender's ``gpu.state.blend_set``), as the fixed pipeline computes them
  with s the fragment's colour and d the target's:
  ``NONE`` d = s; ``PREMULT_OVER`` d = s + (1 - s.a) d (premultiplied over, Blender's
  ALPHA_PREMULT); ``ADD`` d = s + d (ADDITIVE_PREMULT); ``MULTIPLY`` d = s d.
  There is no min/max blend in Blender's API: a minimum (maximum) of one value per texel is
  the depth test ``LESS`` (``GREATER``) on the depth attachment, with the value written as
  depth or carried to a colour attachment by the winning fragment.

All gpu calls must run on the main thread, inside a context (runtime.ensure_context()).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gpu
import numpy as np

BLEND = {"NONE": "NONE", "PREMULT_OVER": "ALPHA_PREMULT", "ADD": "ADDITIVE_PREMULT", "MULTIPLY": "MULTIPLY"}
DEPTH_TESTS = ("NONE", "ALWAYS", "LESS", "LESS_EQUAL", "GREATER", "GREATER_EQUAL")
CHANNELS = {"RGBA32F": 4, "RGBA16F": 4, "RG32F": 2, "R32F": 1, "R16F": 1}


@dataclass
class RenderTarget:
    """An offscreen framebuffer: colour textures (one per format) and an optional depth
    texture, all width x height."""

    width: int
    height: int
    formats: tuple
    colors: list = field(default_factory=list)
    depth: object = None
    framebuffer: object = None

    def clear(self, color=(0.0, 0.0, 0.0, 0.0), depth: float = 1.0) -> None:
        """Every colour attachment to ``color`` (RGBA, extra channels ignored) and the
        depth attachment to ``depth``."""
        with self.framebuffer.bind():
            if self.depth is not None:
                self.framebuffer.clear(color=tuple(color), depth=float(depth))
            else:
                self.framebuffer.clear(color=tuple(color))

    def draw(self, shader, batch, *, blend: str = "NONE", depth_test: str = "LESS",
             depth_write: bool = True, instances: int = 0, viewport=None, uniforms=None,
             elements=None) -> None:
        """Draw ``batch`` with ``shader`` into this target.

        blend: a key of BLEND; depth_test: one of DEPTH_TESTS ('NONE' without a depth
        attachment); instances: 0 for one plain draw, n > 0 for n instances
        (gl_InstanceID = 0..n-1); viewport: (x, y, w, h) in texels, default the whole
        target; uniforms: a callable(shader) that sets uniforms after binding; elements:
        (first, count) to draw only those vertices of a non-indexed batch (one primitive
        range of a batch holding many, e.g. one slice of a stack), None for all."""
        if blend not in BLEND:
            raise ValueError(f"blend must be one of {', '.join(BLEND)}, got '{blend}'")
        if depth_test not in DEPTH_TESTS:
            raise ValueError(f"depth_test must be one of {', '.join(DEPTH_TESTS)}, got '{depth_test}'")
        with self.framebuffer.bind():
            gpu.state.viewport_set(*(viewport or (0, 0, self.width, self.height)))
            gpu.state.blend_set(BLEND[blend])
            gpu.state.depth_test_set(depth_test if self.depth is not None else "NONE")
            gpu.state.depth_mask_set(bool(depth_write and self.depth is not None))
            gpu.state.face_culling_set("NONE")
            try:
                shader.bind()
                if uniforms is not None:
                    uniforms(shader)
                if elements is not None:
                    batch.draw_range(shader, elem_start=int(elements[0]), elem_count=int(elements[1]))
                elif instances > 0:
                    batch.draw_instanced(shader, instance_start=0, instance_count=int(instances))
                else:
                    batch.draw(shader)
            finally:
                gpu.state.blend_set("NONE")
                gpu.state.depth_test_set("NONE")
                gpu.state.depth_mask_set(False)

    def read_color(self, slot: int = 0) -> np.ndarray:
        """Colour attachment ``slot`` as float32 (height, width, channels), row 0 at the
        bottom (GL order)."""
        c = CHANNELS[self.formats[slot]]
        a = np.asarray(self.colors[slot].read(), dtype=np.float32)
        return a.reshape(self.height, self.width, c).copy()

    def read_depth(self) -> np.ndarray:
        """The depth attachment as float32 (height, width) window depth in [0, 1], row 0 at
        the bottom."""
        if self.depth is None:
            raise ValueError("this render target has no depth attachment")
        return np.asarray(self.depth.read(), dtype=np.float32).reshape(self.height, self.width).copy()


def render_target(width: int, height: int, formats=("RGBA32F",), depth: bool = True) -> RenderTarget:
    """A cleared-later offscreen target: one colour texture per format, plus a
    DEPTH_COMPONENT32F depth texture when ``depth``."""
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise ValueError(f"render target size {width}x{height} must be at least 1x1")
    for f in formats:
        if f not in CHANNELS:
            raise ValueError(f"colour format must be one of {', '.join(CHANNELS)}, got '{f}'")
    colors = [gpu.types.GPUTexture((width, height), format=f) for f in formats]
    depth_tex = gpu.types.GPUTexture((width, height), format="DEPTH_COMPONENT32F") if depth else None
    fb = gpu.types.GPUFrameBuffer(depth_slot=depth_tex, color_slots=tuple(colors))
    return RenderTarget(width, height, tuple(formats), colors, depth_tex, fb)


def vertex_batch(shader, attributes: dict, indices=None, primitive: str = "TRIS"):
    """A GPUBatch from numpy arrays: ``attributes`` maps each vertex_in name of the shader
    to an (n, k) float array (k = 1..4); ``indices`` (m, 3) int for indexed triangles."""
    from gpu_extras.batch import batch_for_shader

    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in attributes.items()}
    n = {len(v) for v in data.values()}
    if len(n) != 1:
        raise ValueError(f"vertex attributes differ in length: { {k: len(v) for k, v in data.items()} }")
    if indices is not None:
        idx = np.ascontiguousarray(indices, dtype=np.int32)
        return batch_for_shader(shader, primitive, data, indices=idx)
    return batch_for_shader(shader, primitive, data)


def matrix_uniform(m: np.ndarray) -> list:
    """A 4x4 matrix as the flat column-major list ``shader.uniform_float`` takes."""
    return np.asarray(m, np.float32).T.ravel().tolist()


def _flat_info():
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC3", "pos")
    info.vertex_in(1, "VEC4", "color")
    info.push_constant("MAT4", "view_proj")
    info.sampler(0, "FLOAT_2D", "instance_offsets")
    iface = gpu.types.GPUStageInterfaceInfo("pm_flat_iface")
    iface.smooth("VEC4", "v_color")
    info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "frag_color")
    info.vertex_source(
        "void main()\n{\n"
        "  /* instance k is shifted by texel k of instance_offsets (world metres) */\n"
        "  vec3 shift = texelFetch(instance_offsets, ivec2(gl_InstanceID, 0), 0).xyz;\n"
        "  v_color = color;\n"
        "  gl_Position = view_proj * vec4(pos + shift, 1.0);\n}\n")
    info.fragment_source("void main()\n{\n  frag_color = v_color;\n}\n")
    return info


def flat_shader():
    """A shader drawing triangles of per-vertex colour: vertex_in ``pos`` (vec3) and
    ``color`` (vec4); push constant ``view_proj`` (mat4, world -> clip); sampler
    ``instance_offsets`` (RGBA32F, 1 x n: instance k is moved by texel k's xyz)."""
    from . import runtime

    return runtime.cached_shader("raster_flat", _flat_info)


def instance_offsets(offsets) -> object:
    """The 1 x n RGBA32F texture ``flat_shader`` reads per instance, from (n, 3) offsets."""
    from . import runtime

    off = np.zeros((max(1, len(offsets)), 4), np.float32)
    off[: len(offsets), :3] = np.asarray(offsets, np.float32).reshape(-1, 3)
    return runtime.texture_1d_rows(off)
