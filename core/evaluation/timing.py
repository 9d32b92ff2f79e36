"""Wall time per frame, with one-time costs reported apart.

A frame is timed as the wall time of one call of ``render()`` (for the GPU path that call
includes the readback of the image to numpy, see operators/pipeline.py, so the time is not
just the time to queue commands). The first call of a configuration pays one-time costs:
preparing the per-scene state and compiling shaders, which the result reports in
RenderResult.one_time (``prepare_seconds``, ``shaders_compiled``, table builds such as
``table_build_seconds``; later frames reuse the state: ``state_reused``). ``time_frames`` therefore
runs ``warmup`` calls first and times ``repeats`` more; the frame time is their median and
``one_time_seconds`` = first call - frame time (>= 0).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable, Iterator


def one_time_info(one_time: dict) -> dict:
    """The numeric one-time costs of a RenderResult.one_time: shader compiles and seconds."""
    out = {}
    if one_time.get("shaders_compiled"):
        out["shaders_compiled"] = int(one_time["shaders_compiled"])
    for k, v in one_time.items():
        if k.endswith("_seconds") and isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = float(v)
    return out


def time_frames(render: Callable[[], object], warmup: int = 1, repeats: int = 1, repeat_seconds: float | None = None):
    """Call ``render`` (-> RenderResult) warmup + repeats times.

    repeat_seconds: stop repeating once the timed frames together took this long (at least
    one is timed), so a slow frame is not rendered ``repeats`` times; ``repeats`` in the
    timing is how many were timed.

    Returns (the last result, timing dict): seconds (median frame wall time after the
    warm-up), first_seconds (the first call), one_time_seconds, warmup, repeats and the
    one-time costs the first call reported.
    """
    warmup, repeats = max(0, int(warmup)), max(1, int(repeats))
    walls, first_info = [], None
    result = None
    for i in range(warmup + repeats):
        if repeat_seconds is not None and i > warmup and sum(walls[warmup:]) >= repeat_seconds:
            break
        t = time.perf_counter()
        result = render()
        walls.append(time.perf_counter() - t)
        if first_info is None:
            first_info = dict(getattr(result, "one_time", {}) or {})
    frame = statistics.median(walls[warmup:])
    timing = {"seconds": frame, "first_seconds": walls[0], "one_time_seconds": max(0.0, walls[0] - frame) if warmup else 0.0,
              "warmup": warmup, "repeats": len(walls) - warmup, **one_time_info(first_info or {})}
    return result, timing


class Budget:
    """The run's time budget, shared out as it goes: each slot (one scene x method sweep, or
    one Cycles curve) may spend the remaining budget over the remaining slots, so cheap
    slots leave time to later ones. Time spent computing references is not counted (the
    budget is what a run with the references cached costs). A sweep stops before a point
    when the slot's time so far plus its last point's would exceed the slot's share (the
    sweep runs cheapest first, so the next point costs at least as much); the first point
    of a slot always runs."""

    def __init__(self, seconds: float | None, slots: float):
        self.seconds, self.slots_left, self.spent = seconds, max(1, slots), 0.0

    def share(self, weight: float = 1.0) -> float:
        """What a slot of ``weight`` (slots count their weights) may spend now."""
        if self.seconds is None:
            return float("inf")
        return max(0.0, self.seconds - self.spent) * min(weight, self.slots_left) / max(1, self.slots_left)

    def close_slot(self, weight: float = 1.0) -> None:
        self.slots_left = max(1, self.slots_left - weight)

    @staticmethod
    def fits(share: float, elapsed: float, predicted: float, done: int, least: int = 1) -> bool:
        """Whether the next point of a slot may start: always for the first ``least`` points,
        else when the slot's time so far plus the next point's predicted time stays in its share."""
        return done < least or elapsed + predicted <= share

    def slot(self, items: Iterable, on_stop: Callable[[int, float], None] | None = None,
             weight: float = 1.0) -> Iterator:
        """Yield one slot's items (sweep points, cheapest first) while they fit its share: the
        next starts when the time so far plus the last item's stays within it (the first always
        starts); on_stop(index, share) is called where it stops. The slot's wall time is added
        to ``spent`` and the slot closed when the loop ends. A slot of ``weight`` w gets w
        times an ordinary slot's share (the budget was made with the weights summed)."""
        share, t0, last = self.share(weight), time.perf_counter(), 0.0
        try:
            for i, item in enumerate(items):
                if not self.fits(share, time.perf_counter() - t0, last, i):
                    if on_stop:
                        on_stop(i, share)
                    return
                t = time.perf_counter()
                yield item
                last = time.perf_counter() - t
        finally:
            self.spent += time.perf_counter() - t0
            self.close_slot(weight)

