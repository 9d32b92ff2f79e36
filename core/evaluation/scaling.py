"""Scaling studies: how a method's frame time grows with what it is given.

A study times one method while one quantity x changes (pixels, a cost parameter such as
steps or slices, the grid's voxel count, the number of lights) and fits a power law
t = c x^b by least squares on log t against log x, over the points with x >= ``fit_from``
(below that, fixed costs such as dispatch, readback and Python dominate and flatten the
curve). b near 1 is linear scaling; the report lists every b.

The fetch-rate efficiency of a marcher: with empty-space skipping and early termination
off, a ray that crosses the medium box makes exactly ``steps x (1 + lights x light_steps)``
density fetches, so fetches / seconds measured against the probe's peak
(gpu_shaders/throughput.py) is the fraction of the machine the march uses.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Study:
    """One method against one quantity: ``points`` [(x, seconds)], the fitted exponent."""

    method: str
    quantity: str
    device: str
    points: list = field(default_factory=list)
    fit_from: float = 0.0
    notes: list = field(default_factory=list)

    @property
    def exponent(self) -> float | None:
        return fit_exponent(self.points, self.fit_from)

    @property
    def exponent_all_points(self) -> float | None:
        """b over every point, for a study that reached fewer than two points above
        ``fit_from`` (a budget stopped it): fixed costs bias it low; None otherwise."""
        return fit_exponent(self.points) if self.exponent is None else None

    def exponent_text(self) -> str:
        """'0.98'; '0.45*' when only the all-points fit exists; '-' with fewer than two points."""
        if self.exponent is not None:
            return f"{self.exponent:.2f}"
        return "-" if self.exponent_all_points is None else f"{self.exponent_all_points:.2f}*"

    def to_json(self) -> dict:
        return {**asdict(self), "exponent": self.exponent, "exponent_all_points": self.exponent_all_points}


def fit_exponent(points, fit_from: float = 0.0) -> float | None:
    """b of t = c x^b, least squares in log-log over the points with x >= fit_from (None
    with fewer than two such points or a non-positive value)."""
    pts = [(float(x), float(t)) for x, t in points if x >= fit_from and x > 0 and t > 0]
    if len(pts) < 2 or len({x for x, _ in pts}) < 2:
        return None
    lx, lt = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, lt, 1)[0])


def march_fetches(pixels_in_medium: int, steps: int, lights: int, light_steps: int) -> int:
    """Density fetches of a full march (no skipping, no termination):
    pixels x steps x (1 + lights x light_steps)."""
    return int(pixels_in_medium) * int(steps) * (1 + int(lights) * int(light_steps))


def report_text(studies: list[Study], meta: dict, efficiency: list[dict]) -> str:
    lines = ["# Scaling: frame time against what a method is given", "",
             ("Each study times one method (median wall time per frame after a warm-up, GPU "
              "times with the readback) while one quantity changes, and fits t = c x^b on the "
              "points at or above `fit from` (fixed costs flatten the small sizes). b = 1 is "
              "linear; the chart draws every study on log-log axes. `b*`: the study reached fewer "
              "than two points above `fit from` (its time budget stopped it), so b is fitted over all "
              "its points, where fixed costs bias it low."), ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    lines += ["| method | quantity | device | fit from | exponent b | points (x: seconds) | notes |",
              "|---|---|---|---|---|---|---|"]
    for s in studies:
        pts = ", ".join(f"{x:g}: {t:.3g}" for x, t in s.points)
        b = s.exponent_text()
        lines.append(f"| {s.method} | {s.quantity} | {s.device} | {s.fit_from:g} | {b} | {pts} | {'; '.join(s.notes)} |")
    if efficiency:
        lines += ["", "## Fetch rate against the probe's peak", "",
                  "| method | scene | size | steps / light steps | fetches | seconds | fetches/s | of peak |",
                  "|---|---|---|---|---|---|---|---|"]
        for e in efficiency:
            lines.append(f"| {e['method']} | {e['scene']} | {e['width']}x{e['height']} | {e['steps']}/{e['light_steps']} | "
                         f"{e['fetches']:.3g} | {e['seconds']:.3g} | {e['fetches_per_second']:.3g} | "
                         f"{100 * e['fraction_of_peak']:.0f}% |")
    return "\n".join(lines) + "\n"


def draw_chart(studies: list[Study], path) -> Path:
    """One log-log panel per quantity, a line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    quantities = list(dict.fromkeys(s.quantity for s in studies)) or ["(no studies)"]
    cols = min(3, len(quantities))
    rows = math.ceil(len(quantities) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.8 * rows), squeeze=False)
    for ax, q in zip(axes.flat, quantities):
        for s in (s for s in studies if s.quantity == q and s.points):
            b = "" if s.exponent_text() == "-" else f" (b = {s.exponent_text()})"
            ax.plot([p[0] for p in s.points], [p[1] for p in s.points], marker="o", ms=3,
                    label=f"{s.method} ({s.device}){b}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(q, fontsize=9)
        ax.set_ylabel("seconds per frame", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(quantities):]:
        ax.axis("off")
    fig.suptitle("Scaling: frame time against pixels, cost parameters, grid size and lights")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
