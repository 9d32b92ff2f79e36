"""Image error metrics against a reference, over the pixels the medium covers.

Every metric compares scene-linear RGB (channels 0..2 of (H, W, 4) images) on the mask

    M = {pixels where the reference's alpha > ALPHA_MASK}      (alpha = 1 - T of the camera ray)

so empty background does not dilute the error. With a mask of no pixels the metrics fall
back to the whole image (and ``coverage`` says 0).

- rel_rmse = sqrt(mean_M |a - r|^2) / sqrt(mean_M |r|^2) (over pixels and channels);
- p95 = the 95th percentile over M of the per-pixel relative error
  |lum(a) - lum(r)| / max(lum(r), floor), floor = FLOOR_FRACTION * mean_M lum(r), so that
  nearly black pixels do not make it explode;
- bias = mean_M lum(a) / mean_M lum(r) - 1 (signed; > 0 means too bright);
- flip = mean over M of HDR-FLIP (the ``flip-evaluator`` package, Andersson et al. 2021),
  None with a note when the package is missing or fails;
- noise floor: a stochastic reference rendered with two seeds, a and b, has its own error
  against the exact image of rel_rmse(a, b) / sqrt(2) (independent errors add in quadrature).
  ``score`` never puts a method below that floor: a method cannot be measured to be closer to
  the truth than the reference's noise.

lum = Rec. 709 luminance (0.2126, 0.7152, 0.0722), the project's linear RGB primaries.
"""

from __future__ import annotations

import math

import numpy as np

ALPHA_MASK = 1e-3
FLOOR_FRACTION = 0.01
LUMA = np.array([0.2126, 0.7152, 0.0722])


def medium_mask(reference: np.ndarray) -> np.ndarray:
    """The pixels the medium covers: reference alpha > ALPHA_MASK (H, W) bool."""
    return np.asarray(reference)[..., 3] > ALPHA_MASK


def _rgb(img) -> np.ndarray:
    return np.asarray(img, np.float64)[..., :3]


def _mask(reference, mask):
    m = medium_mask(reference) if mask is None else np.asarray(mask, bool)
    return m if m.any() else np.ones(m.shape, bool)


def rel_rmse(image, reference, mask=None) -> float:
    m = _mask(reference, mask)
    a, r = _rgb(image)[m], _rgb(reference)[m]
    den = float(np.sqrt(np.mean(r * r)))
    num = float(np.sqrt(np.mean((a - r) ** 2)))
    return num / den if den > 0 else (0.0 if num == 0 else float("inf"))


def relative_error_map(image, reference, mask=None) -> np.ndarray:
    """Per-pixel |lum(a) - lum(r)| / max(lum(r), floor) on the mask (1-D array)."""
    m = _mask(reference, mask)
    la, lr = _rgb(image)[m] @ LUMA, _rgb(reference)[m] @ LUMA
    floor = max(FLOOR_FRACTION * float(np.mean(lr)), 1e-12)
    return np.abs(la - lr) / np.maximum(lr, floor)


def p95(image, reference, mask=None) -> float:
    return float(np.percentile(relative_error_map(image, reference, mask), 95))


def bias(image, reference, mask=None) -> float:
    m = _mask(reference, mask)
    la, lr = float(np.mean(_rgb(image)[m] @ LUMA)), float(np.mean(_rgb(reference)[m] @ LUMA))
    return la / lr - 1.0 if lr > 0 else (0.0 if la == 0 else float("inf"))


def flip(image, reference, mask=None) -> tuple[float | None, str | None]:
    """(mean HDR-FLIP over the mask, None) or (None, why it could not be computed)."""
    try:
        import flip_evaluator
    except ImportError as exc:
        return None, f"HDR-FLIP unavailable: the flip-evaluator package is not installed ({exc})"
    m = _mask(reference, mask)
    ref = np.ascontiguousarray(np.clip(_rgb(reference), 0, None), np.float32)
    test = np.ascontiguousarray(np.clip(np.nan_to_num(_rgb(image)), 0, None), np.float32)
    if not np.any(ref > 0):
        return None, "HDR-FLIP undefined: the reference is black"
    try:
        err, _, _ = flip_evaluator.evaluate(ref, test, "HDR", inputsRGB=False, applyMagma=False,
                                            computeMeanError=False)
    except Exception as exc:  # noqa: BLE001 -- the package's C++ core raises plain RuntimeErrors
        return None, f"HDR-FLIP failed: {exc}"
    return float(np.asarray(err)[..., 0][m].mean()), None


def noise_floor(reference_a, reference_b, mask=None) -> float:
    """The relative RMSE of one seed of a stochastic reference against the exact image,
    from two independent seeds: rel_rmse(a, b) / sqrt(2)."""
    return rel_rmse(reference_a, reference_b, _mask(reference_a, mask)) / np.sqrt(2.0)


def remove_noise_floor(error: float, floor: float) -> float:
    """The error of an image against a noisy reference with the reference's own noise removed
    in quadrature (independent errors add in squares), scored no lower than that noise:
    max(floor, sqrt(error^2 - floor^2)), which is the floor up to error = sqrt(2) floor."""
    return max(float(floor), math.sqrt(max(0.0, float(error) ** 2 - float(floor) ** 2)))


def compare(image, reference, mask=None, floor: float = 0.0, with_flip: bool = True,
            remove_floor: bool = False) -> dict:
    """All metrics of ``image`` against ``reference`` as a dict (JSON-ready floats).

    floor: the reference's noise floor (relative RMSE); ``rel_rmse_scored`` =
    max(rel_rmse, floor), or with ``remove_floor`` (a stochastic reference, whose noise is
    independent of the image's error) the error with the floor removed in quadrature
    (remove_noise_floor); ``at_noise_floor`` says whether the scored error is the floor.
    """
    m = _mask(reference, mask)
    out = {"rel_rmse": rel_rmse(image, reference, m), "p95": p95(image, reference, m),
           "bias": bias(image, reference, m), "coverage": float(medium_mask(reference).mean())}
    out["noise_floor"] = float(floor)
    if remove_floor:
        out["rel_rmse_scored"] = remove_noise_floor(out["rel_rmse"], floor)
        out["floor_removed"] = True
        out["at_noise_floor"] = bool(out["rel_rmse"] <= math.sqrt(2.0) * float(floor))
    else:
        out["rel_rmse_scored"] = max(out["rel_rmse"], float(floor))
        out["at_noise_floor"] = bool(out["rel_rmse"] <= float(floor))
    if with_flip:
        value, note = flip(image, reference, m)
        out["flip"] = value
        if note:
            out["flip_note"] = note
    else:
        out["flip"] = None
    return out


#: radiance (W/(m^2 sr)) above which a finite pixel counts as out of range in stability
#: sweeps: far above anything the built-in scenes can produce (their sources give < 10).
MAX_RADIANCE = 1.0e4


def output_counts(image) -> dict:
    """Counts of bad values in an (H, W, 4) output: NaN, +-inf, finite negative, and out of range
    (finite RGB above MAX_RADIANCE, or alpha outside [0, 1])."""
    a = np.asarray(image, np.float64)
    rgb, alpha = a[..., :3], a[..., 3]
    finite = np.isfinite(a)
    with np.errstate(invalid="ignore"):
        oor = int(np.sum(np.isfinite(rgb) & (rgb > MAX_RADIANCE)))
        oor += int(np.sum(np.isfinite(alpha) & ((alpha < -1e-6) | (alpha > 1.0 + 1e-6))))
        neg = int(np.sum(finite & (a < 0)))
    return {"nan": int(np.isnan(a).sum()), "inf": int(np.isinf(a).sum()), "negative": neg,
            "out_of_range": oor}


def _area_weights(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) overlap fractions of output cells over input cells on [0, 1] (rows sum to 1)."""
    edges_in = np.linspace(0.0, 1.0, n_in + 1)
    edges_out = np.linspace(0.0, 1.0, n_out + 1)
    lo = np.maximum(edges_out[:-1, None], edges_in[None, :-1])
    hi = np.minimum(edges_out[1:, None], edges_in[None, 1:])
    w = np.clip(hi - lo, 0.0, None)
    return w / w.sum(axis=1, keepdims=True)


def box_downsample(image, height: int, width: int) -> np.ndarray:
    """``image`` (H, W, C) box-filtered to (height, width): each output pixel is the area-
    weighted mean of the input pixels it covers (exact block means when the sizes divide).
    How a large render is measured against a reference computed at a smaller size."""
    a = np.asarray(image, np.float64)
    if a.ndim != 3:
        raise ValueError(f"box_downsample takes an (H, W, C) image, got shape {a.shape}")
    h, w = a.shape[:2]
    if height > h or width > w or height < 1 or width < 1:
        raise ValueError(f"box_downsample only shrinks: {h}x{w} -> {height}x{width}")
    if (height, width) == (h, w):
        return a.astype(np.float32)
    wy, wx = _area_weights(h, height), _area_weights(w, width)
    return np.einsum("yi,ijc,xj->yxc", wy, a, wx).astype(np.float32)


def rms_difference(image, other, norm_reference, mask=None) -> float:
    """sqrt(mean_M |image - other|^2) / sqrt(mean_M |norm_reference|^2): a difference of two
    images relative to a third's size (the resampling floor of a reduced-size reference)."""
    m = _mask(norm_reference, mask)
    d = _rgb(image)[m] - _rgb(other)[m]
    r = _rgb(norm_reference)[m]
    den = float(np.sqrt(np.mean(r * r)))
    return float(np.sqrt(np.mean(d * d))) / den if den > 0 else float("inf")
