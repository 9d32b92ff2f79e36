"""The GPU's peak rates, measured in a few hundred milliseconds (``cli.py info --probe``).

A benchmark states its efficiency as a fraction of these peaks on the machine it ran on:

- ``fetches_per_second``: trilinear R32F 3D-texture fetches, ``size**2`` invocations with
  ``count`` independent fetches each from a 64^3 grid of noise (cache-friendly, as a
  march's neighbouring rays are);
- ``flops_per_second``: 2 x 4 x ``count`` x ``size**2`` (four fused multiply-adds per
  loop round, 2 flops each).

Each rate is the best of ``repeats`` timed dispatches after a warm-up one; a dispatch ends
at the readback of its (small) result, which is included, as it is in every render.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from . import runtime

#: side of the dispatch grid; count x size^2 stays far above llvmpipe's per-call overhead
SIZE = 256
#: loop rounds per invocation (below runtime.LOOP_BUDGET)
COUNT = 256


@dataclass(frozen=True)
class Throughput:
    fetches_per_second: float
    flops_per_second: float
    seconds: float
    device: str

    def to_json(self) -> dict:
        return asdict(self)


def _create_info():
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    info.sampler(0, "FLOAT_3D", "grid")
    info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
    info.push_constant("INT", "mode")
    info.push_constant("INT", "count")
    info.push_constant("INT", "size")
    info.local_group_size(8, 8)
    info.compute_source(runtime.glsl("throughput.glsl"))
    return info


def _best_time(shader, out, mode: int, count: int, size: int, repeats: int) -> float:
    shader.bind()
    shader.uniform_int("mode", mode)
    shader.uniform_int("count", count)
    shader.uniform_int("size", size)
    shader.image("result", out)
    best = float("inf")
    for k in range(repeats + 1):
        t = time.perf_counter()
        runtime.dispatch(shader, size, size)
        runtime.read_image(out, size, size)
        if k:  # the first dispatch is the warm-up
            best = min(best, time.perf_counter() - t)
    return best


def measure(size: int = SIZE, count: int = COUNT, repeats: int = 3) -> Throughput:
    """Peak fetch and ALU rates of this process's GPU context (ensure_context first)."""
    status = runtime.ensure_context()
    if not status.available:
        from ..core.errors import InputError

        raise InputError(f"no GPU to probe: {status.reason}")
    t0 = time.perf_counter()
    grid = runtime.texture_3d(np.random.default_rng(0).random((64, 64, 64), np.float32))
    shader = runtime.cached_shader("throughput", _create_info)
    shader.bind()
    shader.uniform_sampler("grid", grid)
    out = runtime.output_image(size, size)
    invocations = size * size
    fetch = _best_time(shader, out, 0, count, size, repeats)
    alu = _best_time(shader, out, 1, count, size, repeats)
    return Throughput(fetches_per_second=invocations * count / fetch,
                      flops_per_second=invocations * count * 8 / alu,
                      seconds=time.perf_counter() - t0, device="gpu")
