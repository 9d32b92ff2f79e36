"""Long GPU renders in pieces on the main thread, so the UI keeps drawing and Esc works.

gpu calls must stay on the main thread, so a long GPU render cannot go to a worker thread
as a CPU render does (operators/modal_job.py). Instead the image is cut into tiles
(core/model/camera.py ``Camera.crop``: a tile shoots the full image's rays and hashes the
full image's pixel indices, so every tile pixel is bit for bit the one-shot's pixel) and a
modal operator renders one tile per window-manager timer tick, returning to the event loop
in between (``handle_event``: the same code the timer calls, testable without a UI).
The prepared state (uploads, macro grid) is made once and reused by every tile: the
pipeline's ``STATES`` key leaves the camera out.

A render is one or three *passes*: the scene's own background, then, for a transparent
film of a method whose world must be separated by two more renders (operators/film.py
``separate_background``), backgrounds 0 and 1. Nothing is written while the pieces run;
cancelling drops the buffers, so the previous Image and EXR stay as they were.

Each piece is sized from the GPU time estimate (core/memory.py: pixels x samples per
pixel x seconds per sample) to take about TARGET_PIECE_SECONDS.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..core import memory
from ..core.errors import InputError
from ..core.methods import RenderResult, split_output
from . import pipeline
from .film import EMISSION_ONLY, GREY_COMPOSITE, make_film

#: wanted wall time of one piece (s): the longest the UI waits between two redraws
TARGET_PIECE_SECONDS = 0.25
#: tile sides (pixels), multiples of the shaders' 8 x 8 work groups
MIN_TILE, MAX_TILE = 32, 1024


def tile_side(samples_per_pixel: int, target_seconds: float | None = None,
              seconds_per_sample: float | None = None) -> int:
    """The side s (pixels, a multiple of 8 in [MIN_TILE, MAX_TILE]) of square tiles taking
    about ``target_seconds`` (TARGET_PIECE_SECONDS): s^2 x samples per pixel x seconds per
    sample (core/memory.py, the GPU's) = target."""
    target = TARGET_PIECE_SECONDS if target_seconds is None else target_seconds
    per_sample = memory.SECONDS_PER_SAMPLE["gpu"] if seconds_per_sample is None else seconds_per_sample
    side = math.sqrt(target / (max(1, int(samples_per_pixel)) * per_sample))
    return int(min(MAX_TILE, max(MIN_TILE, 8 * round(side / 8))))


def plan_tiles(width: int, height: int, side: int) -> list[tuple[int, int, int, int]]:
    """(x0, y0, w, h) tiles covering width x height, row by row from the top; the last
    column and row are narrower when the side does not divide the size."""
    return [(x, y, min(side, width - x), min(side, height - y))
            for y in range(0, height, side) for x in range(0, width, side)]


def background_passes(method: str, transparent: bool) -> tuple:
    """The backgrounds to render: None (the scene's own), and 0 and 1 when the film is
    transparent and the method's world is separated by two renders (operators/film.py)."""
    if transparent and method not in EMISSION_ONLY + GREY_COMPOSITE:
        return (None, 0.0, 1.0)
    return (None,)


def tiled_method(scene, method: str, params: dict, device: str = "auto") -> str | None:
    """The method (``method`` or its fallback) a tiled GPU render would run, or None when
    the render cannot be tiled here: the CPU asked for, no GPU, or a GPU family that does
    not honour cropped cameras (GPUImplementation.tiles)."""
    if device == "cpu":
        return None
    spec, _p, _w, _requested = pipeline.resolve(scene, method, params)
    impl, _why = pipeline.gpu_implementation(spec)
    return spec.name if impl is not None and impl.tiles else None


class TiledRender:
    """One render cut into pieces (pass, tile), rendered one per ``step()``.

    scene, method, params: as pipeline.render; device: 'gpu' (the method's GPU family, a
    DeviceError when a tile fails) or 'cpu' (its numpy core); backgrounds:
    ``background_passes``; side: the tile side (pixels; ``tile_side`` of the method's
    samples per pixel when None). The method is resolved (check, fallback) here and its
    state prepared once, by the first step (pipeline.STATES, so a later one-shot render
    reuses it too); every step then only renders its tile. After the last step ``results()`` gives one
    RenderResult per pass, each the image the one-shot render gives, bit for bit (the
    output guard runs once over the whole image)."""

    def __init__(self, scene, method: str, params: dict | None = None, backgrounds=(None,),
                 side: int | None = None, device: str = "gpu"):
        if device not in ("gpu", "cpu"):
            raise InputError(f"a tiled render runs on 'gpu' or 'cpu', not '{device}'")
        cam = scene.camera
        self.spec, self.params, self.warnings, requested = pipeline.resolve(scene, method, params)
        self.info = {"requested_method": requested} if requested else {}
        self.device = device
        if device == "gpu":
            impl, why = pipeline.gpu_implementation(self.spec)
            if impl is None or not impl.tiles:
                raise pipeline.DeviceError(f"{self.spec.name} cannot render tiles on the GPU: "
                                           f"{why or 'its GPU family does not take cropped cameras'}")
            from ..gpu_shaders import grid_budget

            scene, coarsened = grid_budget.fit_scene(scene)
            self.warnings += coarsened
        else:
            impl = self.spec
        self._impl = impl
        self._state, self._prepared, self.one_time = None, False, {}
        if side is None:
            side = tile_side(memory.samples_per_pixel(self.params, len(scene.lights)))
        self.side = int(side)
        self.width, self.height = cam.width, cam.height
        self.scenes = [scene if bg is None else replace(scene, background=np.full(3, float(bg)))
                       for bg in backgrounds]
        self.tiles = plan_tiles(cam.width, cam.height, self.side)
        self.pieces = [(p, t) for p in range(len(self.scenes)) for t in self.tiles]
        self.next = 0
        self.cancelled = False
        self.piece_seconds: list[float] = []  # wall time of each step
        self._raw: list = [None] * len(self.scenes)
        self._meta: list = [None] * len(self.scenes)  # per pass: frame seconds, per-pixel info arrays

    @property
    def done(self) -> bool:
        return self.cancelled or self.next >= len(self.pieces)

    @property
    def fraction(self) -> float:
        return self.next / len(self.pieces)

    def describe(self) -> str:
        passes = f" x {len(self.scenes)} passes" if len(self.scenes) > 1 else ""
        return f"{len(self.tiles)} tiles of {self.side} px{passes}"

    def _render_tile(self, tile_scene):
        """(image, info) of the method on one tile, with the prepared state."""
        if not self._prepared and self._impl.prepare is not None:  # the first step: uploads, tables
            self._state, self.one_time = pipeline.STATES.get(self.device, self.spec, self._impl.prepare,
                                                             self.scenes[0], self.params)
        self._prepared = True
        if self._impl.prepare is not None:
            out = self._impl.render(tile_scene, self.params, None, self._state)
        else:
            out = self._impl.render(tile_scene, self.params, None)
        return split_output(out)

    def step(self) -> bool:
        """Render the next piece into its pass's image; True once every piece is done."""
        if self.done:
            return True
        t = time.perf_counter()
        p, (x, y, w, h) = self.pieces[self.next]
        scene = self.scenes[p]
        tile = replace(scene, camera=scene.camera.crop(x, y, w, h))
        if self.device == "gpu":
            from ..gpu_shaders import runtime

            compiled = runtime.compiled_shader_count()
            try:
                image, info = self._render_tile(tile)
            except Exception as exc:  # said as pipeline.render says it with device="gpu"
                raise pipeline.DeviceError(f"{self.spec.name}: the GPU path failed on a tile "
                                           f"({type(exc).__name__}: {exc})") from exc
            if runtime.compiled_shader_count() > compiled:
                self.one_time["shaders_compiled"] = runtime.compiled_shader_count() - compiled
        else:
            image, info = self._render_tile(tile)
        seconds = time.perf_counter() - t
        if self._raw[p] is None:
            self._raw[p] = np.zeros((self.height, self.width, 4), np.float32)
            self._meta[p] = {"seconds": 0.0, "arrays": {}, "info": info}
        meta = self._meta[p]
        self._raw[p][y:y + h, x:x + w] = image
        meta["seconds"] += seconds
        for k, v in info.items():  # per-pixel info (a method's transmittance) is a tile too
            if isinstance(v, np.ndarray) and v.shape[:2] == (h, w):
                full = meta["arrays"].setdefault(k, np.zeros((self.height, self.width) + v.shape[2:], v.dtype))
                full[y:y + h, x:x + w] = v
        self.next += 1
        self.piece_seconds.append(time.perf_counter() - t)
        return self.done

    def cancel(self) -> None:
        """Stop: the partial images are dropped (nothing was written anywhere)."""
        self.cancelled = True
        self._raw = [None] * len(self.scenes)
        self._meta = [None] * len(self.scenes)

    def run(self) -> list[RenderResult]:
        """Every remaining piece now (scripts, tests, benchmarks), then ``results()``."""
        while not self.step():
            pass
        return self.results()

    def film(self, results: list[RenderResult], transparent: bool):
        """(Film, warnings) of the first pass (operators/film.py make_film), taking the
        background passes from ``results`` instead of rendering them again."""
        by_background = {tuple(np.asarray(s.background, float)): r for s, r in zip(self.scenes[1:], results[1:])}

        def render(scene_, method, device, params):
            done = by_background.get(tuple(np.asarray(scene_.background, float)))
            # a pass background_passes did not foresee is rendered now, in one piece
            return done if done is not None else pipeline.render(scene_, method, device, params)

        return make_film(self.scenes[0], results[0], transparent, render)

    def results(self) -> list[RenderResult]:
        """One RenderResult per pass, assembled from its tiles; seconds: the sum of the
        tiles' frame times."""
        if self.cancelled or self.next < len(self.pieces):
            raise RuntimeError("the tiled render was cancelled or has pieces left")
        out = []
        for raw, meta in zip(self._raw, self._meta):
            warnings = list(self.warnings)
            image = pipeline.guard_image(raw, warnings)
            info = {k: v for k, v in meta["info"].items() if not isinstance(v, np.ndarray)}
            one_time = dict(self.one_time)
            one_time.update(info.pop("one_time", {}))
            info.update(meta["arrays"])
            info.update(self.info, tiles=len(self.tiles), tile_side=self.side)
            out.append(RenderResult(image, self.spec.name, self.device, meta["seconds"], dict(self.params),
                                    warnings, info, one_time))
        return out


def handle_event(task: TiledRender, event_type: str) -> str:
    """What the modal operator does with one event: 'ESC' cancels the task ('CANCELLED');
    'TIMER' renders one piece ('FINISHED' after the last, else 'RUNNING'); any other event
    is not ours ('PASS_THROUGH': the UI keeps working while the render runs)."""
    if event_type == "ESC":
        task.cancel()
        return "CANCELLED"
    if event_type != "TIMER":
        return "PASS_THROUGH"
    return "FINISHED" if task.step() else "RUNNING"
