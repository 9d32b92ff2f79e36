"""GPU family ``lpv``: the propagation as compute shaders over 3D images, ping-pong
(gpu_shaders/lpv.glsl, core/numerics/lpv_propagation.py step for step in float32), and
the direct light by the ``shadowmap`` family's march (shadow maps rasterised on the GPU).

The numpy core's prepared state (RSMs, injection, the RSM's geometry volume) is built once
for both devices (``uses_core_state``); the camera's part of the geometry volume and the
indirect gather along the camera rays (core/methods/lpv.py indirect_rays) run in numpy on
the GPU's propagated volume, read back (32^3 x 12 floats). Not yet on the GPU: the RSM
rasterisation and the indirect gather.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gpu
import numpy as np

from ..core.methods import lpv as core_lpv
from . import runtime
from . import shadowmap as gpu_shadowmap
from .family import GPUImplementation

LOCAL = 4


def _create_info():
    info = gpu.types.GPUShaderCreateInfo()
    for slot, name in enumerate(("src_r", "src_g", "src_b", "geometry", "keep_r", "keep_g", "keep_b")):
        info.sampler(slot, "FLOAT_3D", name)
    for slot, name in enumerate(("dst_r", "dst_g", "dst_b")):
        info.image(slot, "RGBA32F", "FLOAT_3D", name, qualifiers={"WRITE"})
    for slot, name in enumerate(("acc_r", "acc_g", "acc_b")):
        info.image(3 + slot, "RGBA32F", "FLOAT_3D", name, qualifiers={"READ", "WRITE"})
    for name in ("n", "use_geometry", "clamp_negative", "use_medium"):
        info.push_constant("INT", name)
    info.local_group_size(LOCAL, LOCAL, LOCAL)
    info.compute_source(runtime.glsl("lpv.glsl"))
    return info


def shader():
    return runtime.cached_shader(("lpv_propagate",), _create_info)


def _texture(data_xyz4: np.ndarray):
    """A writable RGBA32F 3D texture of an (nx, ny, nz, 4) array indexed [x, y, z]."""
    a = np.ascontiguousarray(np.transpose(data_xyz4, (2, 1, 0, 3)), dtype=np.float32)
    nz, ny, nx, _ = a.shape
    return gpu.types.GPUTexture((nx, ny, nz), format="RGBA32F", data=gpu.types.Buffer("FLOAT", a.size, a.ravel()))


def _read(texture, n: int) -> np.ndarray:
    a = np.asarray(texture.read(), dtype=np.float32).reshape(n, n, n, 4)  # [z, y, x]
    return np.transpose(a, (2, 1, 0, 3))


def propagate(injected: np.ndarray, iterations: int, gv=None, clamp: bool = False, medium=None,
              timings: dict | None = None) -> np.ndarray:
    """lpv_propagation.propagate on the GPU: the accumulated volume (n, n, n, 4, 3).
    timings, when given, gets "dispatch_seconds": from the first dispatch to the end of
    the first channel's readback (which waits for the dispatches)."""
    n = injected.shape[0]
    sh_ = shader()
    chans = [injected[..., c] for c in range(3)]
    ping = [_texture(ch) for ch in chans]
    pong = [_texture(np.zeros_like(ch)) for ch in chans]
    acc = [_texture(ch) for ch in chans]
    geometry = _texture(gv if gv is not None else np.zeros((1, 1, 1, 4)))
    if medium is not None:
        sigma_t, albedo, g, h = medium
        t = np.exp(-sigma_t * h)
        keep = t[..., None, :] + (1.0 - t[..., None, :]) * albedo[..., None, :] * np.array([1.0, g, g, g])[:, None]
        keeps = [_texture(keep[..., c]) for c in range(3)]
    else:
        keeps = [geometry] * 3
    groups = (n + LOCAL - 1) // LOCAL
    sh_.bind()
    sh_.uniform_int("n", n)
    sh_.uniform_int("clamp_negative", int(bool(clamp)))
    sh_.uniform_int("use_medium", int(medium is not None))
    for c, name in enumerate("rgb"):
        sh_.uniform_sampler(f"keep_{name}", keeps[c])
        sh_.image(f"acc_{name}", acc[c])
    sh_.uniform_sampler("geometry", geometry)
    t0 = time.perf_counter()
    for k in range(int(iterations)):
        sh_.uniform_int("use_geometry", int(gv is not None and k > 0))
        for c, name in enumerate("rgb"):
            sh_.uniform_sampler(f"src_{name}", ping[c])
            sh_.image(f"dst_{name}", pong[c])
        gpu.compute.dispatch(sh_, groups, groups, groups)
        ping, pong = pong, ping
    first = _read(acc[0], n)
    if timings is not None:
        timings["dispatch_seconds"] = time.perf_counter() - t0
    return np.stack([first] + [_read(a, n) for a in acc[1:]], -1).astype(np.float64)


@dataclass
class LPVUploads:
    core: core_lpv.LPVState
    shadow: object


def prepare(scene, params, progress=None, core_state=None):
    """(LPVUploads, info): the numpy core's state and the shadowmap family's uploads."""
    t = time.perf_counter()
    core = core_state if core_state is not None else core_lpv.prepare(scene, params)[0]
    shadow, info = gpu_shadowmap.prepare(scene, {**params, "stepping": "uniform"})
    return LPVUploads(core, shadow), {**info, "gpu_prepare_seconds": round(time.perf_counter() - t, 6)}


def render(scene, params, progress=None, state=None):
    state = state if state is not None else prepare(scene, params)[0]
    t = time.perf_counter()
    vols = core_lpv.cascades(scene, state.core, params, propagate=propagate)
    t_prop = time.perf_counter() - t
    direct = gpu_shadowmap.render(scene, {**params, "stepping": "uniform"}, None, state.shadow)
    img = direct.copy()
    img[..., :3] += core_lpv.indirect_image(scene, vols, params, progress)
    return img, core_lpv.info_of(vols, t_prop, state.core)


GPU = GPUImplementation("lpv", render=render, prepare=prepare, uses_core_state=True)
