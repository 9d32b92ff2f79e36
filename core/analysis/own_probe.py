"""auto's run-time probe: the own error of single-scattering candidates, measured on the scene.

The model (auto_model.py) predicts a single-scattering setting's own error (its relative RMSE
against ``single_reference``) from the training scenes' rows. On a scene unlike them that
can be off by several times either way: coarse steps on a dense grid measured 23% where 4%
was predicted (the fourth held-out set), and cheap settings are predicted 1.5-2.2x over
what they measure on average. The own error is the one part of a prediction that can be
measured cheaply at run time, since it needs no multiple-scattering reference: the probe
renders the candidates on the scene itself, at most ``PROBE_WIDTH`` pixels wide, with the
renderer the caller passes (the GPU family where there is one), and measures each against
the most accurate single-scattering candidate, the proxy for single_reference:

    e_own(c) = rel_rmse(I_c, I_proxy)   over the proxy's medium mask (metrics.rel_rmse)

and auto predicts e = e_own (1 - gap) + gap with the model's gap (Prediction.with_own).
The proxy keeps its predicted own error. Multiple-scattering candidates (measured against
the full solution, which the probe does not have) keep their predictions.

What a probe cannot see: own errors that grow with the image size (aliasing of fine detail
at the full resolution) are measured at the probe's; at the validation's sizes (16-32 px)
the probe is the render itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..evaluation import metrics

#: the probe renders at most this wide (the scene's aspect kept)
PROBE_WIDTH = 32
#: wall-clock seconds one scene's probe may take (shader compiles included); candidates not
#: reached keep their predictions and are named in ``skipped``
PROBE_SECONDS = 10.0
#: a candidate whose per-scene cost (its map build, Prediction.scene_seconds) is predicted over
#: this is not probed: deep shadow and transmittance function maps take 2-28 s to build in numpy
#: (analytic's 1.4 s on fog_point is a first frame, not a build: under it)
PROBE_SCENE_SECONDS = 2.0


@dataclass
class Probe:
    """What was measured on one scene: own errors by candidate key, the proxy's key, the
    wall seconds, the devices that rendered, and the candidates left unmeasured (why)."""

    own: dict = field(default_factory=dict)
    proxy: str | None = None
    seconds: float = 0.0
    devices: set = field(default_factory=set)
    skipped: dict = field(default_factory=dict)
    image: np.ndarray | None = field(default=None, repr=False)  # the proxy's probe image

    def apply(self, preds: list) -> list:
        """The predictions with the measured own errors in (Prediction.with_own)."""
        return [p.with_own(self.own[p.key]) if p.key in self.own and p.gap is not None else p for p in preds]

    def describe(self) -> str:
        if not self.own:
            return "No own error measured" + (f" ({'; '.join(self.skipped.values())})" if self.skipped else "")
        dev = "/".join(sorted(self.devices)) or "?"
        n = len(self.own) - 1
        out = (f"Own errors of {n} single-scattering setting{'' if n == 1 else 's'} measured on the scene against "
               f"{self.proxy} ({self.seconds:.2g} s, {dev})")
        return out + (f", {len(self.skipped)} left predicted" if self.skipped else "")

    def to_json(self) -> dict:
        return {"own": self.own, "proxy": self.proxy, "seconds": self.seconds, "devices": sorted(self.devices),
                "skipped": self.skipped}


def probe_scene(scene, width: int = PROBE_WIDTH):
    """The scene at most ``width`` pixels wide (its aspect kept)."""
    cam = scene.camera
    if cam.width <= width:
        return scene
    return scene.with_resolution(width, max(1, round(cam.height * width / cam.width)))


def proxy_of(preds: list):
    """The single-scattering prediction with the least predicted own error (the faster on a tie)."""
    single = [p for p in preds if p.own is not None and p.gap is not None]
    return min(single, key=lambda p: (p.own, p.seconds)) if single else None


def measure(scene, preds: list, render, probe: Probe | None = None, proxy=None,
            seconds: float = PROBE_SECONDS) -> Probe:
    """Measure the own error of the single-scattering predictions ``preds`` (fastest first)
    on ``scene``'s probe against ``proxy`` (a Prediction; proxy_of(preds) when None), adding
    to ``probe`` (a new one when None; its proxy, once measured, is kept).

    render(scene, method, params) -> (image (H, W, 4) scene-linear, device) or None when the
    method did not render itself (a fallback drew it): then it is skipped."""
    probe = Probe() if probe is None else probe
    small = probe_scene(scene)
    t0 = time.perf_counter()
    if probe.proxy is None:
        proxy = proxy_of(preds) if proxy is None else proxy
        if proxy is None:
            return probe
        out = render(small, proxy.method, proxy.params)
        if out is None:
            probe.skipped[proxy.key] = f"the proxy {proxy.key} did not render itself"
            return probe
        probe.proxy, probe.image = proxy.key, np.asarray(out[0])
        probe.own[proxy.key] = float(proxy.own)
        probe.devices.add(out[1])
    mask = metrics.medium_mask(probe.image)
    todo = [p for p in preds if p.own is not None and p.gap is not None and p.key not in probe.own]
    for p, image in affordable_renders(small, todo, render, probe, seconds, t0):
        probe.own[p.key] = metrics.rel_rmse(image, probe.image, mask)
    probe.seconds += time.perf_counter() - t0
    return probe


def affordable_renders(small, preds: list, render, probe, seconds: float, t0: float, too_slow=None):
    """(prediction, image) for each of ``preds``, fastest first, rendered on the probe scene
    ``small`` while the probe can afford it: its per-scene cost under PROBE_SCENE_SECONDS, not
    ``too_slow(p)`` (a reason, or None), the probe's time (``probe.seconds`` plus the time since
    ``t0``) under ``seconds``, and the method rendered itself. Why a candidate was not rendered
    goes to ``probe.skipped``, the device that rendered to ``probe.devices``."""
    for p in sorted(preds, key=lambda p: p.seconds):
        k = p.key
        reason = f"its per-scene cost is predicted {p.scene_seconds:.2g} s" if p.scene_seconds > PROBE_SCENE_SECONDS \
            else (too_slow(p) if too_slow is not None else None)
        spent = probe.seconds + time.perf_counter() - t0
        if reason is None and spent > seconds:
            reason = f"probe time {spent:.2g} s over {seconds:g} s"
        out = None if reason is not None else render(small, p.method, p.params)
        if out is None:
            probe.skipped[k] = reason or "it did not render itself here (a fallback, or not on this device)"
            continue
        probe.devices.add(out[1])
        probe.skipped.pop(k, None)
        yield p, np.asarray(out[0])
