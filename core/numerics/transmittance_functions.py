"""Transmittance function maps (Delalandre et al. 2011; methods.md, 8): per light texel the
first K = 16 cosine coefficients of the medium's transmittance (or extinction) between the
texel's near and far medium depth, their windows, reconstruction and lookup. The method
(``tfm``, core/methods/tfm.py) and raymarch's light-transmittance provider
(core/numerics/light_volume.py) both build on this; the equations are in
core/methods/tfm.py's docstring.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import deep_shadow, shadow_maps

K = 16
PROJECTIONS = ("transmittance", "extinction")
WINDOWS = ("none", "hann", "lanczos", "fejer")


def window(name: str) -> np.ndarray:
    k = np.arange(K)
    if name == "hann":
        return 0.5 * (1.0 + np.cos(np.pi * k / K))
    if name == "lanczos":
        return np.sinc(k / K)
    if name == "fejer":
        return 1.0 - k / K
    return np.ones(K)


def basis(s: np.ndarray) -> np.ndarray:
    """phi_k(s) (..., K)."""
    k = np.arange(K)
    phi = np.sqrt(2.0) * np.cos(np.pi * k * np.asarray(s)[..., None])
    phi[..., 0] = 1.0
    return phi


def reconstruct(c: np.ndarray, s: np.ndarray, projection: str, win: np.ndarray) -> np.ndarray:
    """T at s (...,) from coefficients c (..., K), clamped to [0, 1] (s clamped to [0, 1])."""
    s = np.clip(s, 0.0, 1.0)
    cw = c * win
    if projection == "transmittance":
        return np.clip(np.sum(cw * basis(s), axis=-1), 0.0, 1.0)
    k = np.arange(1, K)
    sines = np.sqrt(2.0) * np.sin(np.pi * k * s[..., None]) / (np.pi * k)
    tau = cw[..., 0] * s + np.sum(cw[..., 1:] * sines, axis=-1)
    return np.clip(np.exp(-tau), 0.0, 1.0)


@dataclass(frozen=True)
class TransmittanceMap:
    """One light's TFM: coefficients (size, size, K) of both projections, (d_near, d_far)
    (size, size, 2) with d_far <= d_near where the texel ray meets no medium."""

    projection_matrix: object
    size: int
    coeffs: dict
    depths: np.ndarray
    exact: tuple  # (s (M,), T (size^2, M)) the per-texel transmittance the series stand for


def kappa_at(scene, o, d, z0, rate, z):
    """Channel-mean extinction (R, q) at linear depths z (R, q) along rays o + t d whose
    origins sit at depth z0 (R,), depth growing by ``rate`` (R,) per metre."""
    t = (z - z0[:, None]) / rate[:, None]
    return scene.extinction(o[:, None, :] + t[..., None] * d[:, None, :]).mean(axis=-1)


def build_map(scene, lp, size: int, samples: int, chunk: int = 8192) -> TransmittanceMap:
    """The TFM of one light: ``lp`` resized to ``size`` texels (same frustum)."""
    from dataclasses import replace

    lp = replace(lp, size=int(size), texel=lp.texel * lp.size / int(size))
    n = lp.size
    z_near, z_far = deep_shadow.media_depth_range(scene, lp)
    span = max(z_far - z_near, 1e-9)
    m = int(samples)
    sg = (np.arange(m) + 0.5) / m  # midpoints in s
    coef = {p: np.zeros((n * n, K)) for p in PROJECTIONS}
    depths = np.zeros((n * n, 2))
    exact = np.ones((n * n, m))
    phi = basis(sg)  # (m, K)
    for a in range(0, n * n, chunk):
        idx = np.arange(a, min(n * n, a + chunk))
        o, d, rate = deep_shadow.texel_rays(lp, 1, idx)
        o, d, rate = o[:, 0], d[:, 0], rate[:, 0]
        z0 = lp.depth(o)
        zc = z_near + span * (np.arange(m + 1)) / m  # coarse grid for the tight bounds
        kc = kappa_at(scene, o, d, z0, rate, np.broadcast_to(zc, (len(idx), m + 1)))
        nz = kc > 0
        has = nz.any(axis=1)
        first = np.where(has, nz.argmax(axis=1), 0)
        last = np.where(has, m - nz[:, ::-1].argmax(axis=1), 0)
        dn = zc[np.maximum(first - 1, 0)]
        df = zc[np.minimum(last + 1, m)]
        length = np.where(has, df - dn, 0.0)
        zs = dn[:, None] + length[:, None] * sg[None, :]
        kap = np.where(has[:, None], kappa_at(scene, o, d, z0, rate, zs), 0.0) * length[:, None]  # per unit s
        ds = 1.0 / m
        tau = np.cumsum(kap, axis=1) * ds - 0.5 * kap * ds  # midpoint optical depth at each sample
        t_exact = np.exp(-tau)
        coef["transmittance"][idx] = (t_exact * ds) @ phi
        coef["extinction"][idx] = (kap * ds) @ phi
        depths[idx] = np.stack([dn, np.where(has, df, dn - 1.0)], axis=1)
        exact[idx] = t_exact
    return TransmittanceMap(lp, n, {p: c.reshape(n, n, K) for p, c in coef.items()}, depths.reshape(n, n, 2),
                            (sg, exact))


def projection_errors(tm: TransmittanceMap) -> dict:
    """RMS and max error of each projection and window against the exact per-texel
    transmittance at the sample points of the texels that meet the medium, and the
    largest rise of T above its running minimum over depth ("max_rise", 0 when monotone)."""
    sg, exact = tm.exact
    has = (tm.depths[..., 1] > tm.depths[..., 0]).ravel()
    out = {}
    for p in PROJECTIONS:
        c = tm.coeffs[p].reshape(-1, K)[has]
        for w in WINDOWS:
            rec = reconstruct(c[:, None, :], np.broadcast_to(sg, (len(c), len(sg))), p, window(w))
            err = rec - exact[has]
            out[f"{p}/{w}"] = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(np.abs(err).max()),
                               "max_rise": float((rec - np.minimum.accumulate(rec, axis=1)).max())}
    return out


def lookup(tm: TransmittanceMap, x: np.ndarray, projection: str, win: np.ndarray, bilinear: bool) -> np.ndarray:
    """T_tfm (K,) at world points x (K, 3); 1 outside the map."""
    lp, n = tm.projection_matrix, tm.size
    win_xy = lp.window(x)
    z = lp.depth(x)
    cf = tm.coeffs[projection].reshape(n * n, K)
    dp = tm.depths.reshape(n * n, 2)

    def at(i, j):
        inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        k = np.clip(j, 0, n - 1) * n + np.clip(i, 0, n - 1)
        dn, df = dp[k, 0], dp[k, 1]
        has = df > dn
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(has, (z - dn) / np.where(has, df - dn, 1.0), 0.0)
        t = reconstruct(cf[k], s, projection, win)
        t = np.where(z <= dn, 1.0, t)
        return np.where(inside & has, t, 1.0)

    return shadow_maps.texel_filter(at, win_xy, bilinear)
