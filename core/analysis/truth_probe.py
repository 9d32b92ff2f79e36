"""auto's run-time measurement of candidates against the traced full solution.

With the gap measured (gap_probe.py) auto holds, on the probe image (at most
``own_probe.PROBE_WIDTH`` px wide), a short path trace of all orders with its noise. Any
candidate, single or multiple scattering, rendered there with the caller's renderer (the GPU
family where there is one) is then measured against it (gap_probe.error_of): its relative RMSE
against all orders e_m, beyond the trace's noise, with a standard deviation sigma.

A measurement with few samples is noisy where the higher orders are large (a 5% error under a
trace noise of 15% is not resolved), so it is combined with the model's prediction e_p, in log
space, by their inverse variances:

    log e = (log e_p / s_p^2 + log e_m / s_m^2) / (1 / s_p^2 + 1 / s_m^2),   s_m = sigma / e_m

s_p = PREDICTION_SIGMA, the model's spread (its predicted gaps were off by a mean |log ratio|
0.27 over the 116 held-out variants of s4-s8; a normal spread of 0.34 has that mean). Where the
measurement does not resolve the error (e_m < 2 sigma) it bounds it: e = min(e_p, e_m + 2 sigma).

Candidates are measured fastest first while they are predicted no slower than the pick,
their per-scene cost (map builds) and their frame on the probe image are predicted under
own_probe.PROBE_SCENE_SECONDS and PROBE_FRAME_SECONDS, and the probe's time
(own_probe.PROBE_SECONDS) lasts. The slow settings left unmeasured keep their predictions,
raised by their method's factor where its measured settings came out worse than predicted
(``method_factors``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .gap_probe import GapProbe, Measured, error_of
from .own_probe import PROBE_SECONDS, affordable_renders, probe_scene

#: the spread of the model's predicted errors, in log (module docstring)
PREDICTION_SIGMA = 0.34
#: a candidate whose frame on the probe image is predicted slower than this is not probed
PROBE_FRAME_SECONDS = 2.0
#: raise a method's unmeasured settings by its measured factor (method_factors); off only to
#: judge it (cli.py auto-validate --method-factors off)
METHOD_FACTORS = True


def method_factors(preds: list, measured: dict) -> dict:
    """method -> the factor its unmeasured settings' predictions are raised by on this scene:
    the median over its measured settings that resolve their error (e_m >= 2 sigma) of e_m / e_p,
    where that is over 1. The model's misprediction of a method on a scene comes mostly from what
    its settings share (the fraction k of the higher orders the method misses on this layout: the
    street's VPLs were predicted 3-5x too accurate at every count), so a method that measures
    worse than predicted is assumed worse in the settings the probe could not afford (the slow
    ones) too; one that measures better is not assumed better, since a cheap setting's luck does
    not carry to its slow siblings."""
    logs: dict = {}
    for p in preds:
        m = measured.get(p.key)
        if m is not None and m.error >= 2.0 * m.sigma and p.error > 0:
            logs.setdefault(p.method, []).append(math.log(m.error / p.error))
    return {k: math.exp(float(np.median(v))) for k, v in logs.items() if np.median(v) > 0}


def combine(predicted: float, m: Measured) -> float:
    """The error auto decides with: the prediction and the measurement by their spreads."""
    if m.error < 2.0 * m.sigma:
        return min(predicted, m.error + 2.0 * m.sigma)
    s_m = m.sigma / m.error
    wp, wm = 1.0 / PREDICTION_SIGMA**2, 1.0 / max(s_m, 1e-6) ** 2
    return math.exp((wp * math.log(max(predicted, 1e-9)) + wm * math.log(m.error)) / (wp + wm))


@dataclass
class TruthProbe:
    """What was measured on one scene: Measured by candidate key, the wall seconds, the devices
    that rendered, and the candidates left unmeasured (why)."""

    measured: dict = field(default_factory=dict)
    seconds: float = 0.0
    devices: set = field(default_factory=set)
    skipped: dict = field(default_factory=dict)

    def apply(self, preds: list) -> list:
        """The predictions with the measurements in (Prediction.with_measured), and the
        unmeasured settings of a method that measures worse than predicted raised by its
        factor (``method_factors``)."""
        up = method_factors(preds, self.measured) if METHOD_FACTORS else {}
        return [p.with_measured(combine(p.error, self.measured[p.key])) if p.key in self.measured
                else replace(p, error=p.error * up[p.method]) if p.method in up else p for p in preds]

    def describe(self) -> str:
        if not self.measured:
            return "No candidate measured" + (f" ({'; '.join(self.skipped.values())})" if self.skipped else "")
        n = len(self.measured)
        dev = "/".join(sorted(self.devices)) or "?"
        out = (f"{n} setting{'' if n == 1 else 's'} measured on the scene against the trace "
               f"({self.seconds:.2g} s, {dev})")
        return out + (f", {len(self.skipped)} left predicted" if self.skipped else "")

    def to_json(self) -> dict:
        return {"measured": {k: {"error": m.error, "sigma": m.sigma} for k, m in self.measured.items()},
                "seconds": self.seconds, "devices": sorted(self.devices), "skipped": self.skipped}


def measure(scene, preds: list, render, truth: GapProbe, probe: TruthProbe | None = None,
            seconds: float = PROBE_SECONDS) -> TruthProbe:
    """Measure ``preds`` (fastest first) on ``scene``'s probe image against ``truth``, adding to
    ``probe`` (a new one when None). render(scene, method, params) -> (image, device) or None
    when the method did not render itself (a fallback drew it): then it is skipped."""
    probe = TruthProbe() if probe is None else probe
    small = probe_scene(scene)
    # the model's frame times go as the pixels: a frame on the probe image costs this fraction
    shrink = (small.camera.width * small.camera.height) / (scene.camera.width * scene.camera.height)
    t0 = time.perf_counter()

    def too_slow(p):
        frame = p.seconds * shrink
        return f"its frame on the probe image is predicted {frame:.2g} s" if frame > PROBE_FRAME_SECONDS else None

    todo = [p for p in preds if p.key not in probe.measured]
    for p, image in affordable_renders(small, todo, render, probe, seconds, t0, too_slow):
        probe.measured[p.key] = error_of(truth, image)
    probe.seconds += time.perf_counter() - t0
    return probe
