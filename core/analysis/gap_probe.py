"""auto's run-time gap: what single scattering leaves out, measured on the scene by a short path trace.

The budget is against all orders, so every prediction hangs on the gap, the relative RMSE of
single scattering against the full solution: a single-scattering setting is predicted at
e = e_own (1 - gap) + gap and a multiple-scattering one at k gap (auto_model.py). The model
predicts the gap from the training scenes (mean |log(predicted / measured)| 0.27 over the
116 held-out variants of s4-s8, off by 1.7x on a low sun with g 0.5, 2x on thin shafts with g
0.6), and a gap off by a quarter cannot tell a setting that meets the budget by a hair from
one that misses it.

The path tracer's hybrid mode (core/references/path_reference.py) already splits the image
into the converged single-scattering quadrature S (single_reference) and the traced higher
orders M, so a few samples per pixel on the probe image (at most ``own_probe.PROBE_WIDTH``
wide) measure the gap itself, with the trace's own noise n (its estimate of the relative RMSE
of S + M against the exact image) removed in quadrature, as the validation removes the
reference's:

    gap = sqrt(max(0, rel_rmse(S, S + M)^2 - n^2))     over the medium's pixels

Tracing stops once n < NOISE_FRACTION x gap (the gap then known to a few per cent), n <
NOISE_FLOOR (a gap under the smallest budget), MAX_SPP, or GAP_SECONDS. Measured over the
116 variants (tools/gap_pt_study.py): 32 spp at the variants' size is within a few per cent
of the 2048-spp gap in 0.05-0.6 s.

The same trace measures a candidate's error against all orders (``error_of``), from its probe
image c: with S exact and F^ = S + M^ the trace (M^ unbiased for the higher orders M, per-pixel
variance s^2), over the medium's pixels and channels,

    ||c - F||^2 = ||c - S||^2 - 2 <c - S, M> + ||M||^2
    e^2 = (||c - F^||^2 - sum s^2) / (||F^||^2 - sum s^2)

every term of the expansion unbiased with M^ for M: the trace's noise enters only linearly
through <c - S, M^> and, shared by all candidates, through ||M^||^2 - sum s^2 (the gap). Its
standard deviation, from the same variances, says whether a measurement can decide a budget
(``Measured.sigma``).

What it cannot see: the gap at a larger size than the probe's (the higher orders are smooth,
so it changes little with resolution; single scattering's fine detail does not enter it), and a
candidate's errors that grow with the image size (aliasing of fine detail).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..evaluation import metrics
from ..references import path_reference
from .own_probe import PROBE_WIDTH, probe_scene

#: samples per pixel of one trace; traces are added (other seeds) until a stop rule holds
PASS_SPP = 32
#: the most samples per pixel in all
MAX_SPP = 1024
#: wall-clock seconds after which no further trace is added (the first always runs)
GAP_SECONDS = 3.0
#: stop once the trace's noise is under this fraction of the measured gap ...
NOISE_FRACTION = 0.5
#: ... or under this (relative RMSE): the gap is then known to be below a 1% budget or well above it
NOISE_FLOOR = 0.003
#: the first seed of the probe's traces (the validation's references use 0 and 1)
SEED = 977


@dataclass(frozen=True)
class GapProbe:
    """gap: relative RMSE of single scattering against all orders, beyond the trace's noise;
    raw: before the noise was removed; noise: the trace's relative RMSE (its estimate); spp:
    samples per pixel traced; seconds: wall time; width, height: the probe image's pixels;
    predicted: the model's gap for the same scene (None when the model has none)."""

    gap: float
    raw: float
    noise: float
    spp: int
    seconds: float
    width: int
    height: int
    predicted: float | None = None
    #: the probe image's single scattering S, the trace F^ = S + M^ and its per-pixel variance
    #: (H, W, 3) and the medium mask (H, W): what error_of measures candidates with
    single: np.ndarray | None = field(default=None, repr=False, compare=False)
    full: np.ndarray | None = field(default=None, repr=False, compare=False)
    var: np.ndarray | None = field(default=None, repr=False, compare=False)
    mask: np.ndarray | None = field(default=None, repr=False, compare=False)

    def describe(self) -> str:
        pred = "" if self.predicted is None else f"; the model predicted {100 * self.predicted:.2g}%"
        return (f"The higher orders measured on the scene: single scattering is {100 * self.gap:.2g}% from all "
                f"orders (path traced at {self.spp} spp on {self.width}x{self.height} px, noise "
                f"{100 * self.noise:.2g}% removed, {self.seconds:.2g} s{pred})")

    def to_json(self) -> dict:
        return {"gap": self.gap, "raw": self.raw, "noise": self.noise, "spp": self.spp, "seconds": self.seconds,
                "size": [self.width, self.height], "predicted": self.predicted}


@dataclass(frozen=True)
class Measured:
    """A candidate's relative RMSE against all orders on the probe image (error_of): error, and
    sigma its standard deviation from the trace's noise."""

    error: float
    sigma: float


def _terms(single, full, var, mask, image=None) -> tuple:
    """(||c - F^||^2 - sum s^2, ||F^||^2 - sum s^2, the variance of the first) over the mask,
    c = image (S when None: the first is then ||M^||^2 - sum s^2, the gap's)."""
    F, v = full[..., :3][mask], var[mask]
    c = single[..., :3][mask] if image is None else np.asarray(image, np.float64)[..., :3][mask]
    r = c - F  # = (c - S) - M^
    sv = float(v.sum())
    den = max(float((F * F).sum()) - sv, 0.5 * float((F * F).sum()), 1e-30)  # 1e-30: a black image
    # with M^ = M + noise of variance s^2 per element (Gaussian), the variance of |r|^2 - sum s^2
    # is about sum 4 (c - F)^2 s^2 + 2 s^4
    return float((r * r).sum()) - sv, den, float((4.0 * r * r * v + 2.0 * v * v).sum())


def error_of(probe: GapProbe, image) -> Measured:
    """``image`` (the candidate on the probe scene, H x W x 3+) against the traced full solution:
    the relative RMSE beyond the trace's noise (module docstring) and its standard deviation."""
    num, den, var_num = _terms(probe.single, probe.full, probe.var, probe.mask, image)
    e2 = max(0.0, num / den)
    e = math.sqrt(e2)
    sigma_e2 = math.sqrt(var_num) / den
    # e = sqrt(e^2): d e = d e^2 / (2 e), bounded by sqrt(sigma) where e is near 0
    sigma = sigma_e2 / (2.0 * e) if e > 0 and sigma_e2 < e2 else math.sqrt(sigma_e2)
    return Measured(e, sigma)


def _done(gap: float, noise: float, spp: int, spent: float, seconds: float) -> bool:
    return noise < NOISE_FLOOR or noise < NOISE_FRACTION * gap or spp >= MAX_SPP or spent >= seconds


def measure(scene, seconds: float = GAP_SECONDS, width: int = PROBE_WIDTH, predicted: float | None = None) -> GapProbe:
    """Trace the higher orders of ``scene`` at most ``width`` px wide and measure the gap (module
    docstring); ``predicted``: the model's gap, for the report."""
    small = probe_scene(scene, width)
    cam = small.camera
    t0 = time.perf_counter()
    if path_reference.majorant(small) <= 0:  # nothing scatters: single scattering is all there is
        return GapProbe(0.0, 0.0, 0.0, 0, time.perf_counter() - t0, cam.width, cam.height, predicted)
    params = dict(path_reference.METHOD.defaults, spp=PASS_SPP, target_noise=0.0, min_spp=2)
    single, _ = path_reference.single_part(small, float(params["single_tol"]))  # the trace's own S
    total = var = mask = None
    spp = k = 0
    while True:
        img, info = path_reference.render(small, dict(params, seed=SEED + k))
        w = float(info["spp"])
        rgb, se2 = np.asarray(img, np.float64)[..., :3], np.asarray(info["stderr"], np.float64) ** 2
        if total is None:  # alpha is deterministic (a march, not traced): the mask of the first trace
            total, var, alpha = rgb, se2, img[..., 3]
            mask = path_reference.medium_mask(alpha)
            mask = mask if mask.any() else np.ones(mask.shape, bool)
        else:  # the mean of the traces, weighted by their samples; its standard error
            total = (total * spp + rgb * w) / (spp + w)
            var = (var * spp**2 + se2 * w**2) / (spp + w) ** 2
        spp, k = spp + int(w), k + 1
        noise = path_reference.noise_level(total.reshape(-1, 3), np.sqrt(var).reshape(-1, 3), mask.reshape(-1))
        full = np.concatenate([total, alpha[..., None]], axis=-1)
        num, den, _ = _terms(single, full, var, mask)
        gap = math.sqrt(max(0.0, num / den))
        if _done(gap, noise, spp, time.perf_counter() - t0, seconds):
            raw = metrics.rel_rmse(single, full, mask)
            return GapProbe(gap, float(raw), float(noise), spp, time.perf_counter() - t0, cam.width, cam.height,
                            predicted, np.asarray(single, np.float64), full, var, mask)
