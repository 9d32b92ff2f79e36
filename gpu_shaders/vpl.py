"""GPU family ``vpl``: raymarch's GPU family for the direct term (the same call the numpy core
makes to core/methods/raymarch.py), plus gpu_shaders/vpl.glsl's gather of the numpy core's VPL
set (its prepared state: the same VPLs on both devices), in dispatches of at most
``runtime.LOOP_BUDGET`` loop iterations per invocation, accumulated in two RGBA32F images.
The blur (core/numerics/vpl_gather.py geometry_blur) runs on the read-back image, as the numpy
core runs it."""

from __future__ import annotations

import time
from dataclasses import dataclass

import gpu
import numpy as np

from ..core.methods import vpl as core_vpl
from ..core.numerics import vpl_gather
from . import raymarch as gpu_raymarch
from . import runtime
from .family import GPUImplementation
from .scene_block import FIRST_FREE_SLOT, add_scene_resources, density_cost, scene_resources

#: VPLs per texture row (3 texels each: textures are at most 16384 texels wide)
ROW_VPLS = 1024


def _create_info():
    info = gpu.types.GPUShaderCreateInfo()
    add_scene_resources(info)
    info.sampler(FIRST_FREE_SLOT, "FLOAT_2D", "vpl_data")
    gpu_raymarch.add_march_resources(info)  # march.glsl's samplers (light_transmittance's file)
    info.sampler(FIRST_FREE_SLOT + 3, "FLOAT_2D", "vpl_range")
    info.image(0, "RGBA32F", "FLOAT_2D", "acc_l", qualifiers={"READ", "WRITE"})
    info.image(1, "RGBA32F", "FLOAT_2D", "acc_d", qualifiers={"READ", "WRITE"})
    for name in ("gather_steps", "tr_steps", "k_begin", "k_count", "groups", "first_pass", "light_steps"):
        info.push_constant("INT", name)
    for name in ("cell", "comp_f", "clamp_mfp", "threshold"):
        info.push_constant("FLOAT", name)
    info.define("ROW_VPLS", str(ROW_VPLS))
    info.local_group_size(8, 8)
    info.compute_source(runtime.glsl("common/scene.glsl", "common/phase.glsl", "common/march.glsl", "vpl.glsl"))
    return info


def vpl_rows(vpls, clamp: float, groups: int):
    """(VPL texels (rows, 3 ROW_VPLS, 4): VPL k in row k // ROW_VPLS, group ranges (1, groups, 4), order): the VPLs sorted by
    interleaving group (vpl_gather.vpl_groups), floor2 = max(r_c, R_FLOOR)^2 per VPL."""
    k = len(vpls)
    grp = vpl_gather.vpl_groups(k, groups)
    order = np.argsort(grp, kind="stable")
    rc = np.where(vpls.sigma_t > 0, clamp / np.maximum(vpls.sigma_t, 1e-30), 0.0)
    floor2 = np.maximum(rc, vpl_gather.R_FLOOR) ** 2
    n_rows = max(1, -(-k // ROW_VPLS))
    rows = np.zeros((n_rows * ROW_VPLS, 3, 4), np.float32)
    if k:
        rows[:k, 0, :3], rows[:k, 0, 3] = vpls.position[order], vpls.g[order]
        rows[:k, 1, :3], rows[:k, 1, 3] = vpls.flux[order], floor2[order]
        rows[:k, 2, :3] = vpls.w_in[order]
    counts = np.bincount(grp, minlength=groups) if k else np.zeros(groups, np.int64)
    ranges = np.zeros((groups, 4), np.float32)
    ranges[:, 1] = np.cumsum(counts)
    ranges[:, 0] = ranges[:, 1] - counts
    return rows.reshape(n_rows, 3 * ROW_VPLS, 4), ranges.reshape(1, groups, 4), counts


@dataclass
class VPLUploads:
    """The raymarch uploads (direct term), the VPL set (numpy's) and its textures per
    (clamp, groups, isotropic_from) in ``textures``."""

    march: object
    vpls: object
    textures: dict


def prepare(scene, params, progress=None, core_state=None):
    """(VPLUploads, info): the numpy core's VPLs (``core_state``, the pipeline's prepared state
    of core/methods/vpl.py) and raymarch's uploads."""
    state = core_state if core_state is not None else core_vpl.prepare(scene, params)[0]
    march = gpu_raymarch.prepare(scene, core_vpl.raymarch_params(params))[0]
    return VPLUploads(march, state["vpls"], {}), {}


def _textures(state, clamp, groups, isotropic_from):
    key = (clamp, groups, isotropic_from)
    if key not in state.textures:
        rows, ranges, counts = vpl_rows(vpl_gather.emitting(state.vpls, isotropic_from), clamp, groups)
        state.textures[key] = (runtime.texture_2d(rows), runtime.texture_2d(ranges), int(counts.max(initial=0)))
    return state.textures[key]


def per_dispatch(scene, params) -> int:
    """VPLs one dispatch gathers per sample within the loop budget."""
    f = density_cost(scene)
    g = int(params["gather_steps"])
    per_vpl = 2 + vpl_gather.transmittance_steps(scene, params) * (1 + f) + len(scene.media)
    first = (len(scene.lights) * (1 + int(params["light_steps"]) * (1 + f)) + len(scene.media) * (1 + f)
             + len(vpl_gather.PROBES) * (1 + f))  # the homogeneity probes
    return max(1, (runtime.LOOP_BUDGET // g - first) // per_vpl)


def gather(scene, params, state):
    """(indirect (H, W, 3), mean scattering depth (H, W)) read back, row 0 at the top."""
    cam = scene.camera
    groups = int(params["interleave"]) ** 2
    clamp = float(params["clamp"])
    data, ranges, largest = _textures(state, clamp, groups, int(params["isotropic_from"]))
    shader = runtime.cached_shader(("vpl",), _create_info)
    res = scene_resources(scene, state.march.scene)
    acc_l = runtime.output_image(cam.width, cam.height)
    acc_d = runtime.output_image(cam.width, cam.height)
    shader.bind()
    res.bind(shader)
    shader.uniform_sampler("vpl_data", data)
    shader.uniform_sampler("vpl_range", ranges)
    shader.uniform_sampler("blue_tile", state.march.blue)
    shader.uniform_sampler("surface_albedo", state.march.albedo)
    shader.image("acc_l", acc_l)
    shader.image("acc_d", acc_d)
    shader.uniform_int("gather_steps", int(params["gather_steps"]))
    shader.uniform_int("tr_steps", vpl_gather.transmittance_steps(scene, params))
    shader.uniform_int("groups", groups)
    shader.uniform_int("light_steps", int(params["light_steps"]))
    shader.uniform_float("cell", vpl_gather.cell_size(scene, params))
    comp = float(vpl_gather.clamp_loss(clamp)) if params["compensate"] and clamp > 0 else 0.0
    shader.uniform_float("comp_f", comp)
    shader.uniform_float("clamp_mfp", clamp)
    shader.uniform_float("threshold", float(params["threshold"]))
    chunk = per_dispatch(scene, params)
    for k, begin in enumerate(range(0, max(1, largest), chunk)):
        shader.uniform_int("k_begin", begin)
        shader.uniform_int("k_count", chunk)
        shader.uniform_int("first_pass", 1 if k == 0 else 0)
        runtime.dispatch(shader, cam.width, cam.height)
    a = runtime.read_image(acc_l, cam.width, cam.height)
    b = runtime.read_image(acc_d, cam.width, cam.height)
    del res
    depth = np.where(b[..., 0] > 0, a[..., 3] / np.where(b[..., 0] > 0, b[..., 0], 1.0), 0.0)
    return a[..., :3].astype(np.float64), depth


def render(scene, params, progress=None, state=None):
    """(H, W, 4) float32 image, row 0 at the top, and its info."""
    state = state or prepare(scene, params)[0]
    start = time.perf_counter()
    direct = gpu_raymarch.render(scene, core_vpl.raymarch_params(params), None, state.march)
    t_direct = time.perf_counter() - start
    low = core_vpl.indirect_scene(scene, params)
    indirect, depth = gather(low, params, state)
    t_gather = time.perf_counter() - start - t_direct
    return core_vpl.finish(direct, indirect, depth, params, state.vpls,
                           {"direct_seconds": t_direct, "gather_seconds": t_gather}, scene, low)


GPU = GPUImplementation("vpl", render=render, prepare=prepare, uses_core_state=True)
