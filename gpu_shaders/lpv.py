"""GPU family ``lpv``: the propagation as compute shaders over 3D images, ping-pong
(gpu_shaders/lpv.glsl, core/numerics/lpv_propagation.py step for step in float32), every
cascade and colour channel in one dispatch per iteration, read back once at the end, and
the direct light by the ``shadowmap`` family's march (shadow maps rasterised on the GPU).

The suns' reflective shadow maps are rasterised on the GPU (gpu_shaders/rsm.py, the numpy
core's prepare with that RSM and no numpy shadow maps), and so is the camera's depth buffer
(gpu_shaders/rsm.py depth_surfels); the injection and the geometry volumes run in numpy on
those surfels; the camera_side test is lpv.glsl's LPV_CAMERA_SIDE kernel. The indirect gather along the camera
rays (core/methods/lpv.py indirect_rays) is lpv.glsl's LPV_GATHER kernel over the propagated
volumes: propagate_many reads them back once and the gather uploads them again as its
samplers (n^3 x 12 floats per cascade, well under a millisecond at 32^3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gpu
import numpy as np

from ..core.methods import lpv as core_lpv
from ..core.numerics import lpv_propagation as lpv
from . import rsm as gpu_rsm
from . import runtime
from . import shadowmap as gpu_shadowmap
from .family import GPUImplementation
from .raymarch import add_march_resources
from .scene_block import FIRST_FREE_SLOT, add_scene_resources, scene_resources

#: workgroup size (x, y, z): x along the images' rows (llvmpipe's 8-wide SIMD runs along
#: them); 16x4x1 spent the least CPU of 4x4x4, 8x4x2, 8x8x1, 16x2x2, 32x2x1 (README)
LOCAL = (16, 4, 1)


def _create_info():
    # the volumes read per neighbour are images (imageLoad): through samplers llvmpipe's
    # texelFetch cost 2.5x the whole dispatch's CPU time (README). Blender's GL backend binds
    # 8 images at most (a 9th reads and writes nothing), so the three channels' sums share
    # one image (channel c at x in [c n, (c + 1) n)) and the medium's factors, fetched once
    # per cell, stay samplers.
    info = gpu.types.GPUShaderCreateInfo()
    for slot, name in enumerate(("keep_r", "keep_g", "keep_b")):
        info.sampler(slot, "FLOAT_3D", name)
    images = [(name, {"READ"}) for name in ("src_r", "src_g", "src_b", "occlusion")] + \
        [(name, {"WRITE"}) for name in ("dst_r", "dst_g", "dst_b")] + [("acc", {"READ", "WRITE"})]
    for slot, (name, qualifiers) in enumerate(images):
        info.image(slot, "RGBA32F", "FLOAT_3D", name, qualifiers=qualifiers)
    for name in ("n", "cascades", "use_geometry", "clamp_negative", "use_medium"):
        info.push_constant("INT", name)
    info.local_group_size(*LOCAL)
    info.compute_source(runtime.glsl("lpv.glsl"))
    return info


def shader():
    return runtime.cached_shader(("lpv_propagate", LOCAL), _create_info)


def _texture(data_xyz4: np.ndarray):
    """A writable RGBA32F 3D texture of an (nx, ny, nz, 4) array indexed [x, y, z]."""
    a = np.ascontiguousarray(np.transpose(data_xyz4, (2, 1, 0, 3)), dtype=np.float32)
    nz, ny, nx, _ = a.shape
    return gpu.types.GPUTexture((nx, ny, nz), format="RGBA32F", data=gpu.types.Buffer("FLOAT", a.size, a.ravel()))


def _read(texture, shape_xyz: tuple) -> np.ndarray:
    nx, ny, nz = shape_xyz
    a = np.asarray(texture.read(), dtype=np.float32).reshape(nz, ny, nx, 4)
    return np.transpose(a, (2, 1, 0, 3))


def _keep(medium) -> np.ndarray:
    """The in-medium step's per-cell factors (n, n, n, 4, 3) (lpv_propagation.propagate)."""
    sigma_t, albedo, g, h = medium
    t = np.exp(-sigma_t * h)
    return t[..., None, :] + (1.0 - t[..., None, :]) * albedo[..., None, :] * np.array([1.0, g, g, g])[:, None]


def _occlusion(gv: np.ndarray) -> np.ndarray:
    """(6 n, n, n, 4): the six directions' face blocking SH side by side along x."""
    return np.concatenate([lpv.face_occlusion(gv, a, s) for a, s in lpv.DIRECTIONS], axis=0)


def propagate_many(items, iterations: int, clamp: bool = False, timings: dict | None = None) -> list[np.ndarray]:
    """lpv_propagation.propagate of several volumes of one size at once: items a list of
    (injected (n, n, n, 4, 3), gv (n+1, n+1, n+1, 4) or None, medium or None), every gv
    None or none, every medium None or none. All volumes are stacked along z in one set of
    3D images, one dispatch per iteration, read back once at the end. timings, when given,
    gets "dispatch_seconds": from the first dispatch to the end of the readback (which waits
    for the dispatches)."""
    injected = [np.asarray(i[0]) for i in items]
    n, k = injected[0].shape[0], len(items)
    use_gv = items[0][1] is not None
    use_medium = items[0][2] is not None
    if any(i.shape[:3] != (n, n, n) for i in injected) or any((it[1] is not None) != use_gv for it in items) \
            or any((it[2] is not None) != use_medium for it in items):
        raise ValueError("lpv propagate_many: the volumes differ in size, geometry or medium")
    stacked = np.concatenate(injected, axis=2)  # (n, n, k n, 4, 3)
    ping = [_texture(stacked[..., c]) for c in range(3)]
    pong = [_texture(np.zeros_like(stacked[..., c])) for c in range(3)]
    acc = _texture(np.concatenate([stacked[..., c] for c in range(3)], axis=0))  # (3 n, n, k n, 4)
    dummy = _texture(np.zeros((1, 1, 1, 4)))
    occlusion = _texture(np.concatenate([_occlusion(it[1]) for it in items], axis=2)) if use_gv else dummy
    if use_medium:
        keep = np.concatenate([_keep(it[2]) for it in items], axis=2)
        keeps = [_texture(keep[..., c]) for c in range(3)]
    else:
        keeps = [dummy] * 3
    groups = [(size + l - 1) // l for size, l in zip((n, n, k * n), LOCAL)]
    sh_ = shader()
    sh_.bind()
    sh_.uniform_int("n", n)
    sh_.uniform_int("cascades", k)
    sh_.uniform_int("clamp_negative", int(bool(clamp)))
    sh_.uniform_int("use_medium", int(use_medium))
    for c, name in enumerate("rgb"):
        sh_.uniform_sampler(f"keep_{name}", keeps[c])
    sh_.image("acc", acc)
    sh_.image("occlusion", occlusion)
    t0 = time.perf_counter()
    for it in range(int(iterations)):
        sh_.uniform_int("use_geometry", int(use_gv and it > 0))
        for c, name in enumerate("rgb"):
            sh_.image(f"src_{name}", ping[c])
            sh_.image(f"dst_{name}", pong[c])
        gpu.compute.dispatch(sh_, *groups)
        ping, pong = pong, ping
    summed = _read(acc, (3 * n, n, k * n))
    if timings is not None:
        timings["dispatch_seconds"] = time.perf_counter() - t0
    out = np.stack([summed[c * n:(c + 1) * n] for c in range(3)], -1).astype(np.float64)
    return [out[:, :, j * n:(j + 1) * n] for j in range(k)]


def propagate(injected: np.ndarray, iterations: int, gv=None, clamp: bool = False, medium=None,
              timings: dict | None = None) -> np.ndarray:
    """lpv_propagation.propagate on the GPU: the accumulated volume (n, n, n, 4, 3)."""
    return propagate_many([(injected, gv, medium)], iterations, clamp, timings)[0]


def _gather_info():
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    info.sampler(FIRST_FREE_SLOT, "FLOAT_2D", "pixel_off")
    add_march_resources(info)  # blue_tile, surface_albedo at FIRST_FREE_SLOT + 1, + 2
    for k, name in enumerate(("sh_r", "sh_g", "sh_b")):
        info.sampler(FIRST_FREE_SLOT + 3 + k, "FLOAT_3D", name)
    info.sampler(FIRST_FREE_SLOT + 6, "FLOAT_2D", "cascade_info")
    info.image(0, "RGBA32F", "FLOAT_2D", "out_img", qualifiers={"WRITE"})
    for name in ("steps", "cascades", "n"):
        info.push_constant("INT", name)
    for name in ("threshold", "surface_offset", "blend_start", "blend_width"):
        info.push_constant("FLOAT", name)
    info.define("LPV_GATHER", "1")
    info.local_group_size(8, 8)
    info.compute_source(runtime.glsl("common/scene.glsl", "common/phase.glsl", "common/march.glsl", "lpv.glsl"))
    return info


def gather(scene, vols: list, params, shadow) -> np.ndarray:
    """(H, W, 3) indirect radiance, row 0 at the top: core_lpv.indirect_image on the GPU over
    the propagated cascades ``vols`` (core_lpv.Cascade, one size); ``shadow`` the shadowmap
    family's uploads (the scene's textures, the meshes' albedo)."""
    from ..core.numerics.noise import pixel_offsets

    cam = scene.camera
    n, k = vols[0].grid.n, len(vols)
    if any(v.grid.n != n for v in vols):
        raise ValueError("lpv gather: the cascades differ in size")
    stacked = np.concatenate([v.volume for v in vols], axis=2)  # (n, n, k n, 4, 3)
    sh_tex = [_texture(stacked[..., c]) for c in range(3)]
    info_rows = np.array([[*v.grid.origin, v.grid.h] for v in vols], np.float32)
    off = pixel_offsets(params["offset"], cam.width, cam.height, int(params["seed"]), cam.tile_origin,
                        cam.full_size[0]).astype(np.float32)
    off4 = np.repeat(off[::-1, :, None], 4, axis=2)  # GL row 0 at the bottom
    shader = runtime.cached_shader(("lpv_gather",), _gather_info)
    res = scene_resources(scene, shadow.scene)
    out = runtime.output_image(cam.width, cam.height)
    shader.bind()
    res.bind(shader)
    shader.uniform_sampler("pixel_off", runtime.texture_2d(off4))
    shader.uniform_sampler("blue_tile", shadow.blue)
    shader.uniform_sampler("surface_albedo", shadow.albedo)
    for c, name in enumerate(("sh_r", "sh_g", "sh_b")):
        shader.uniform_sampler(name, sh_tex[c])
    shader.uniform_sampler("cascade_info", runtime.texture_1d_rows(info_rows))
    shader.image("out_img", out)
    shader.uniform_int("steps", int(params["steps"]))
    shader.uniform_int("cascades", k)
    shader.uniform_int("n", n)
    shader.uniform_float("threshold", float(params["threshold"]))
    shader.uniform_float("surface_offset", float(vols[0].grid.h))
    shader.uniform_float("blend_start", float(core_lpv.BLEND_START))
    shader.uniform_float("blend_width", float(core_lpv.BLEND_WIDTH))
    runtime.dispatch(shader, cam.width, cam.height)
    img = runtime.read_image(out, cam.width, cam.height)
    del res
    return img[..., :3].astype(np.float64)


#: surfels per texture row of the camera_side test
ROW_SURFELS = 1024


def _camera_side_info():
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    for k, name in enumerate(("surfel_pos", "surfel_nrm", "view_points")):
        info.sampler(FIRST_FREE_SLOT + k, "FLOAT_2D", name)
    info.image(0, "RGBA32F", "FLOAT_2D", "kept", qualifiers={"WRITE"})
    for name in ("surfels", "viewpoints"):
        info.push_constant("INT", name)
    info.push_constant("FLOAT", "half_offset")
    info.define("LPV_CAMERA_SIDE", "1")
    info.define("ROW_SURFELS", str(ROW_SURFELS))
    info.local_group_size(64, 1)
    info.compute_source(runtime.glsl("common/scene.glsl", "lpv.glsl"))
    return info


def _rows(a: np.ndarray) -> np.ndarray:
    """(K, 3) as (rows, ROW_SURFELS, 4) float32, element k at [k // ROW_SURFELS, k % ROW_SURFELS]."""
    rows = max(1, -(-len(a) // ROW_SURFELS))
    out = np.zeros((rows * ROW_SURFELS, 4), np.float32)
    out[: len(a), :3] = a
    return out.reshape(rows, ROW_SURFELS, 4)


def camera_side(scene, x: np.ndarray, normal: np.ndarray, h: float, uploads=None) -> np.ndarray:
    """core_lpv.camera_side on the GPU: (K,) whether a viewpoint in front of each surfel sees
    the point half a cell ``h`` along its normal; ``uploads`` the scene's (SceneUploads) or
    None to upload them."""
    if not len(x):
        return np.zeros(0, bool)
    views = core_lpv.viewpoints(scene)
    pos, nrm = _rows(x), _rows(normal)
    rows = pos.shape[0]
    shader = runtime.cached_shader(("lpv_camera_side", ROW_SURFELS), _camera_side_info)
    res = scene_resources(scene, uploads)
    out = gpu.types.GPUTexture((ROW_SURFELS, rows), format="RGBA32F")
    shader.bind()
    res.bind(shader)
    shader.uniform_sampler("surfel_pos", runtime.texture_2d(pos))
    shader.uniform_sampler("surfel_nrm", runtime.texture_2d(nrm))
    shader.uniform_sampler("view_points", runtime.texture_1d_rows(np.c_[views, np.zeros(len(views))]))
    shader.image("kept", out)
    shader.uniform_int("surfels", len(x))
    shader.uniform_int("viewpoints", len(views))
    shader.uniform_float("half_offset", float(h))
    gpu.compute.dispatch(shader, ROW_SURFELS // 64, rows, 1)
    kept = np.asarray(out.read(), dtype=np.float32).reshape(rows * ROW_SURFELS, 4)[: len(x), 0]
    del res
    return kept > 0.5


@dataclass
class LPVUploads:
    core: core_lpv.LPVState
    shadow: object


def prepare(scene, params, progress=None):
    """(LPVUploads, info): the numpy core's state over the rasterised RSMs (no numpy shadow
    maps) and the shadowmap family's uploads."""
    t = time.perf_counter()
    core, info_core = core_lpv.prepare(scene, params, rsm_build=gpu_rsm.build, with_maps=False)
    t_core = time.perf_counter() - t
    shadow, info = gpu_shadowmap.prepare(scene, {**params, "stepping": "uniform"})
    return LPVUploads(core, shadow), {**info, "surfels": info_core["surfels"], "rsm_prepare_seconds": round(t_core, 6),
                                      "gpu_prepare_seconds": round(time.perf_counter() - t, 6)}


def render(scene, params, progress=None, state=None):
    state = state if state is not None else prepare(scene, params)[0]
    t = time.perf_counter()
    vols = core_lpv.cascades(scene, state.core, params, propagate_many=propagate_many,
                             camera_side=lambda *a: camera_side(*a, uploads=state.shadow.scene),
                             depth_surfels=gpu_rsm.depth_surfels)
    t_prop = time.perf_counter() - t
    direct = gpu_shadowmap.render(scene, {**params, "stepping": "uniform"}, None, state.shadow)
    img = direct.copy()
    img[..., :3] += gather(scene, vols, params, state.shadow)
    return img, core_lpv.info_of(vols, t_prop, state.core)


GPU = GPUImplementation("lpv", render=render, prepare=prepare)
