"""The GPU layer: probing, context, shader cache, textures, dispatch and readback.

Blender's ``gpu`` module needs a GPU context. In the UI one exists; in background mode
(``blender -b`` or the bpy wheel) ``gpu.init()`` creates one, but it can segfault when EGL
has no vendor library, so ``probe()`` first tries it in a child process and only then
calls it here. Without a GPU every method falls back to its numpy core and says why.

All gpu calls must run on the main thread. Readback is zero-copy
(``np.asarray(texture.read())``), never ``Buffer.to_list()``.

Set ``PM_DEVICE=cpu`` in the environment to act as if there were no GPU.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SHADER_DIR = Path(__file__).resolve().parent

#: Largest 3D texture side and total voxel count the project uploads (bytes = 4 * count).
MAX_TEXTURE_3D_VOXELS = 512**3 // 2

#: Loop iterations one shader invocation may run per dispatch. llvmpipe silently ends loops
#: near 65535 iterations (nested loops counting together; failures seen from about 35000),
#: so long marches are split into several dispatches of at most this many iterations.
LOOP_BUDGET = 12000


@dataclass(frozen=True)
class GPUStatus:
    available: bool
    backend: str = ""
    renderer: str = ""
    version: str = ""
    reason: str = ""

    def describe(self) -> str:
        if self.available:
            return f"{self.backend} on {self.renderer} ({self.version})"
        return f"no GPU: {self.reason}"


_PROBE_CODE = r"""
import json, sys
import bpy, gpu
if bpy.app.background:
    gpu.init()
print("PM_PROBE " + json.dumps({"backend": gpu.platform.backend_type_get(),
    "renderer": gpu.platform.renderer_get(), "version": gpu.platform.version_get(),
    "compute": bool(gpu.capabilities.compute_shader_support_get())}))
sys.stdout.flush()
"""

_status: GPUStatus | None = None
_context_ready = False


def _probe_command() -> list[str]:
    import bpy

    binary = bpy.app.binary_path
    # Inside the Blender executable sys.executable is its bundled Python, which cannot
    # import bpy on its own: run the Blender binary itself in background mode.
    if binary and Path(binary).name.lower().startswith("blender"):
        return [binary, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", _PROBE_CODE]
    return [sys.executable, "-c", _PROBE_CODE]


def probe(timeout: float = 120.0) -> GPUStatus:
    """Find out, once per process, whether a GPU context can be made here."""
    global _status
    if _status is not None:
        return _status
    if os.environ.get("PM_DEVICE", "").lower() == "cpu":
        _status = GPUStatus(False, reason="PM_DEVICE=cpu is set")
        return _status
    try:
        import bpy
        import gpu
    except ImportError as exc:
        _status = GPUStatus(False, reason=f"Blender's gpu module is not importable ({exc})")
        return _status
    import bpy

    if not bpy.app.background:
        import gpu

        _status = GPUStatus(True, gpu.platform.backend_type_get(), gpu.platform.renderer_get(),
                            gpu.platform.version_get())
        return _status
    try:
        proc = subprocess.run(_probe_command(), capture_output=True, text=True, timeout=timeout, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        _status = GPUStatus(False, reason=f"the GPU probe could not run ({exc})")
        return _status
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("PM_PROBE ")), None)
    if line is None:
        how = f"signal {-proc.returncode}" if proc.returncode < 0 else f"exit code {proc.returncode}"
        tail = (proc.stderr.strip().splitlines() or [""])[-1][:200]
        _status = GPUStatus(False, reason=f"gpu.init() failed in a probe process ({how}) {tail}".strip())
        return _status
    info = json.loads(line[len("PM_PROBE "):])
    if not info["compute"]:
        _status = GPUStatus(False, reason=f"{info['renderer']} has no compute shaders")
        return _status
    _status = GPUStatus(True, info["backend"], info["renderer"], info["version"])
    return _status


def ensure_context() -> GPUStatus:
    """Probe, then create the in-process context (background mode). Safe to call often."""
    global _context_ready
    status = probe()
    if status.available and not _context_ready:
        import bpy
        import gpu

        if bpy.app.background:
            gpu.init()
        _context_ready = True
    return status


# --------------------------------------------------------------------------- shaders

_shader_cache: dict = {}


def glsl(*names: str) -> str:
    """Concatenate GLSL files from gpu_shaders/ (e.g. "common/camera.glsl")."""
    parts = []
    for n in names:
        path = SHADER_DIR / n
        parts.append(f"// ---- {n}\n" + path.read_text())
    return "\n".join(parts)


def cached_shader(key, build):
    """Compile once per process: ``build()`` returns a GPUShaderCreateInfo."""
    if key not in _shader_cache:
        import gpu

        _shader_cache[key] = gpu.shader.create_from_info(build())
    return _shader_cache[key]


def compiled_shader_count() -> int:
    return len(_shader_cache)


# --------------------------------------------------------------------------- resources


#: Bytes of input textures kept on the GPU between renders (least recently used go first).
UPLOAD_CACHE_BYTES = 1 << 30


@dataclass
class UploadCounters:
    """What the texture uploads of this process cost: ``uploads`` textures created from
    numpy data (``bytes`` in total), ``hits`` served from the cache. Tests and the
    benchmark read these to show that an unchanged scene uploads nothing twice."""

    uploads: int = 0
    bytes: int = 0
    hits: int = 0


UPLOADS = UploadCounters()
_texture_cache: OrderedDict[tuple, tuple] = OrderedDict()


def _buffer(array: np.ndarray):
    import gpu

    a = np.ascontiguousarray(array, dtype=np.float32).ravel()
    return gpu.types.Buffer("FLOAT", a.size, a)


def _cached_texture(size: tuple, fmt: str, data: np.ndarray):
    """A read-only GPUTexture of ``data``, created once per content: the key is the
    texture's size, format and a BLAKE2 digest of the float32 bytes (about 1 GB/s, so a
    128^3 grid costs ~8 ms against its upload), so a second render of an unchanged scene
    uploads nothing. Every caller only samples these textures, never writes them."""
    import gpu

    a = np.ascontiguousarray(data, dtype=np.float32)
    key = (size, fmt, hashlib.blake2b(memoryview(a).cast("B"), digest_size=16).digest())
    hit = _texture_cache.get(key)
    if hit is not None:
        _texture_cache.move_to_end(key)
        UPLOADS.hits += 1
        return hit[0]
    texture = gpu.types.GPUTexture(size, format=fmt, data=_buffer(a))
    UPLOADS.uploads += 1
    UPLOADS.bytes += a.nbytes
    _texture_cache[key] = (texture, a.nbytes)
    total = sum(n for _, n in _texture_cache.values())
    while total > UPLOAD_CACHE_BYTES and len(_texture_cache) > 1:
        _, (_, n) = _texture_cache.popitem(last=False)
        total -= n
    return texture


def texture_3d(data_zyx: np.ndarray, fmt: str = "R32F"):
    """R32F (or ``fmt``, e.g. R16F) 3D texture from a (nz, ny, nx) array: texel (x, y, z) =
    data[z, y, x] (cached by content, _cached_texture)."""
    nz, ny, nx = data_zyx.shape
    if data_zyx.size > MAX_TEXTURE_3D_VOXELS:
        from ..core.errors import InputError

        raise InputError(f"a {nx}x{ny}x{nz} grid exceeds the GPU budget of {MAX_TEXTURE_3D_VOXELS} voxels")
    return _cached_texture((nx, ny, nz), fmt, data_zyx)


def texture_2d(data_hw4: np.ndarray):
    """RGBA32F 2D texture from an (h, w, 4) array; row 0 is texel row y = 0 (cached by
    content, _cached_texture)."""
    h, w, c = data_hw4.shape
    assert c == 4
    return _cached_texture((w, h), "RGBA32F", data_hw4)


def texture_1d_rows(rows: np.ndarray):
    """Pack an (n, 4) float array as an (1, n) RGBA32F 2D texture (a small lookup table)."""
    rows = np.asarray(rows, np.float32).reshape(1, -1, 4) if len(rows) else np.zeros((1, 1, 4), np.float32)
    return texture_2d(rows)


def output_image(width: int, height: int):
    import gpu

    return gpu.types.GPUTexture((width, height), format="RGBA32F")


def image_texture(image_hw4: np.ndarray):
    """A new (uncached: it changes every frame) RGBA32F texture of an (h, w, 4) image with
    row 0 at the TOP (the project's convention), flipped to GL orientation; the inverse
    of ``read_image``."""
    import gpu

    h, w, c = image_hw4.shape
    assert c == 4
    return gpu.types.GPUTexture((w, h), format="RGBA32F", data=_buffer(np.ascontiguousarray(image_hw4[::-1])))


def uniform_buffer(floats: np.ndarray):
    import gpu

    return gpu.types.GPUUniformBuf(_buffer(floats))


def dispatch(shader, width: int, height: int, local: int = 8) -> None:
    import gpu

    gpu.compute.dispatch(shader, (width + local - 1) // local, (height + local - 1) // local, 1)


def render_with(dispatch_into, scene, params, state=None) -> np.ndarray:
    """A family's image: ``dispatch_into(scene, params, out, state)`` fills a fresh RGBA32F
    texture (and returns what must stay alive until the readback), then it is read back
    with row 0 at the top."""
    cam = scene.camera
    out = output_image(cam.width, cam.height)
    keep = dispatch_into(scene, params, out, state)
    image = read_image(out, cam.width, cam.height)
    del keep
    return image


def read_image(texture, width: int, height: int) -> np.ndarray:
    """Read an RGBA32F texture back as (height, width, 4) with row 0 at the TOP (the
    project's image convention; GL row 0 is the bottom)."""
    a = np.asarray(texture.read(), dtype=np.float32).reshape(height, width, 4)
    return a[::-1].copy()


class Std140:
    """Build a std140 uniform block from vec4s and mat4s only (no padding surprises)."""

    def __init__(self):
        self._parts: list[np.ndarray] = []

    def vec4(self, *v) -> Std140:
        a = np.zeros(4, np.float32)
        flat = np.concatenate([np.ravel(np.asarray(x, np.float32)) for x in v]) if v else a[:0]
        a[: len(flat)] = flat
        self._parts.append(a)
        return self

    def mat4(self, m) -> Std140:
        # GLSL mat4 is column-major: write columns.
        self._parts.append(np.asarray(m, np.float32).T.ravel())
        return self

    def zeros(self, n_vec4: int) -> Std140:
        self._parts.append(np.zeros(4 * n_vec4, np.float32))
        return self

    def array(self) -> np.ndarray:
        return np.concatenate(self._parts) if self._parts else np.zeros(4, np.float32)
