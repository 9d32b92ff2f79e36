"""GPU family of ``illumnet``: the network's iteration as compute passes over one texel per
(particle, direction), ping-pong (illumnet.glsl: scatter, init, ``jumps`` pointer jumps,
final; the numpy core is core/numerics/illumination_network.py ``step``, in float32 here),
and the particles drawn by the instanced billboard pass (billboard_pass.py).

The particles, the network and the direct light come from the numpy core (built once per
medium, cached by the media's hash); each block of 4 iterations is read back for the same
convergence test as the numpy core's (illumination_network.iterate), so both devices stop
after the same iterations. Claimed up to GPU_MAX_PARTICLES particles (a larger network is
refused, and the pipeline falls back to the numpy core with a warning).
"""

from __future__ import annotations

import gpu
import numpy as np

from ..core.errors import InputError
from ..core.methods import illumnet as core
from ..core.methods.billboards import backdrop
from ..core.numerics import billboards as splatting
from . import billboard_pass, runtime
from .family import GPUImplementation

#: particles per row of the particle texture
PART_COLUMNS = 4096
#: most texels along a row of the entry textures
ROW_TEXELS = 4096
LOCAL = 8
PASSES = {
    "SCATTER": (("src", "phase", "part", "qdir"), ("dst",)),
    "INIT": (("src", "link"), ("dst", "dst_ptr")),
    "JUMP": (("src", "src_ptr"), ("dst", "dst_ptr")),
    "FINAL": (("src", "src_ptr", "prev_i"), ("dst",)),
}


def _info(name: str):
    samplers, images = PASSES[name]
    info = gpu.types.GPUShaderCreateInfo()
    for slot, s in enumerate(samplers):
        info.sampler(slot, "FLOAT_2D", s)
    for slot, s in enumerate(images):
        info.image(slot, "RGBA32F", "FLOAT_2D", s, qualifiers={"WRITE"})
    for c in ("D", "P", "N"):
        info.push_constant("INT", c)
    info.define(f"PASS_{name}")
    info.define("PART_COLUMNS", str(PART_COLUMNS))
    info.local_group_size(LOCAL, LOCAL, 1)
    info.compute_source(runtime.glsl("illumnet.glsl"))
    return info


def shader(name: str):
    return runtime.cached_shader(("illumnet", name), lambda: _info(name))


class Layout:
    """Entry e = i D + d of (n + 1) particles (the last the sentinel) at texel
    ((i % p) D + d, i // p) of a width x height texture."""

    def __init__(self, n: int, d: int):
        self.n, self.d = n, d
        self.p = max(1, ROW_TEXELS // d)
        self.width = self.p * d
        self.height = -(-(n + 1) // self.p)

    def pack(self, per_entry: np.ndarray) -> np.ndarray:
        """(n + 1, d, 4) -> (height, width, 4) texels."""
        out = np.zeros((self.height * self.p, self.d, 4), np.float32)
        out[: len(per_entry)] = per_entry
        return out.reshape(self.height, self.p * self.d, 4)

    def unpack(self, texels: np.ndarray) -> np.ndarray:
        return texels.reshape(self.height * self.p, self.d, 4)[: self.n + 1]


def _rgba(x3: np.ndarray, w=0.0) -> np.ndarray:
    out = np.zeros(x3.shape[:-1] + (4,), np.float32)
    out[..., :3] = x3
    out[..., 3] = w
    return out


def _writable(data: np.ndarray):
    a = np.ascontiguousarray(data, np.float32)
    h, w, _ = a.shape
    return gpu.types.GPUTexture((w, h), format="RGBA32F", data=gpu.types.Buffer("FLOAT", a.size, a.ravel()))


def _read(tex, lay: Layout) -> np.ndarray:
    return np.asarray(tex.read(), np.float32).reshape(lay.height, lay.width, 4)


def stepper_for(net, albedo, q_direct, jumps):
    """The block stepper illumination_network.iterate takes: k iterations on the GPU."""
    n, d = net.n, net.d
    if n > core.GPU_MAX_PARTICLES:
        raise InputError(f"illumnet's GPU family is claimed up to {core.GPU_MAX_PARTICLES} particles, got {n}")
    runtime.ensure_context()
    lay = Layout(n, d)
    ext = np.zeros((n + 1, d, 3))
    q = ext.copy()
    q[:n] = q_direct
    qdir = runtime.texture_2d(lay.pack(_rgba(q)))
    prev = np.where(net.prev < 0, n, net.prev)
    flat_prev = np.concatenate([prev * d + np.arange(d), np.full((1, d), n) * d + np.arange(d)])
    c0 = np.zeros((n + 1, d))
    c0[:n] = np.where(net.prev < 0, 0.0, 1.0 - np.r_[net.a, 0.0][prev])
    link = np.zeros((n + 1, d, 4), np.float32)
    link[..., 0], link[..., 1] = flat_prev, c0
    link_tex = runtime.texture_2d(lay.pack(link))
    part = np.zeros((-(-(n + 1) // PART_COLUMNS) * PART_COLUMNS, 4), np.float32)
    part[:n, :3] = net.a[:, None] * albedo
    part_tex = runtime.texture_2d(part.reshape(-1, PART_COLUMNS, 4))
    cols = -(-d // 4)
    padded = np.zeros((d, 4 * cols), np.float32)
    padded[:, :d] = net.P * net.dw
    phase = padded.reshape(d, cols, 4)  # texel (x = m, y = d') = P[d', 4 m .. 4 m + 3] dw
    phase_tex = runtime.texture_2d(phase)
    zeros = lay.pack(np.zeros((n + 1, d, 4), np.float32))
    tex = {k: _writable(zeros) for k in ("i0", "i1", "q", "bc0", "bc1", "ptr0", "ptr1")}
    held = {"array": None, "slot": "i0"}

    def run(sh, samplers, images):
        sh.bind()
        sh.uniform_int("D", d)
        sh.uniform_int("P", lay.p)
        sh.uniform_int("N", n)
        for k, v in samplers.items():
            sh.uniform_sampler(k, v)
        for k, v in images.items():
            sh.image(k, v)
        runtime.dispatch(sh, lay.width, lay.height, LOCAL)

    def step_block(I, k):
        cur = held["slot"]
        if held["array"] is not I:
            tex[cur] = _writable(lay.pack(_rgba(np.concatenate([I, np.zeros((1, d, 3))]))))
        for _ in range(k):
            nxt = "i1" if cur == "i0" else "i0"
            run(shader("SCATTER"), {"src": tex[cur], "phase": phase_tex, "part": part_tex, "qdir": qdir},
                {"dst": tex["q"]})
            run(shader("INIT"), {"src": tex["q"], "link": link_tex}, {"dst": tex["bc0"], "dst_ptr": tex["ptr0"]})
            a, b = ("bc0", "ptr0"), ("bc1", "ptr1")
            for _ in range(int(jumps)):
                run(shader("JUMP"), {"src": tex[a[0]], "src_ptr": tex[a[1]]}, {"dst": tex[b[0]], "dst_ptr": tex[b[1]]})
                a, b = b, a
            run(shader("FINAL"), {"src": tex[a[0]], "src_ptr": tex[a[1]], "prev_i": tex[cur]}, {"dst": tex[nxt]})
            cur = nxt
        out = lay.unpack(_read(tex[cur], lay))[:n, :, :3].astype(np.float64)
        held["array"], held["slot"] = out, cur
        return out

    return step_block


def prepare(scene, params, progress=None):
    runtime.ensure_context()
    return core.solve_state(scene, params, stepper_for)


def render(scene, params, progress=None, state=None):
    bb = core.billboards_for_view(scene, state)
    premult = billboard_pass.render(scene.camera, bb, core.GAUSSIAN, scene.meshes, **core.DRAW)
    _, behind = backdrop(scene)
    return splatting.composite(premult, behind), {"billboards": len(bb)}


GPU = GPUImplementation("illumnet", render=render, prepare=prepare)
