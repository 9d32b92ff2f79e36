"""The specular surface term of Sun et al. 2005: the G_n table (G20 in the paper) for a
Phong lobe of exponent n, its direct quadrature and the roughness -> exponent mapping.

The BRDF (times the cosine of incidence) of a specular surface of reflectance k_s is the
normalised Phong lobe around the mirror direction r of the view ray:

    f(w, v) (n . w) = k_s (n_exp + 2) / (2 pi) max(0, r . w)^n_exp   for n . w > 0,

so a point light of intensity I (W/sr) at distance D, seen along l, reflects directly
k_s (n_exp + 2) / (2 pi) I / D^2 exp(-T_sp) max(0, r . l)^n_exp (W/(m^2 sr)). The light the
fog scatters toward the surface point arrives from every direction w with the airlight of a
ray to infinity, sigma_s I / (2 pi D) S(T_sp, gamma), S = exp(-T cos gamma) / sin gamma
[F(T sin gamma, pi/2) - F(T sin gamma, gamma/2)] (core/numerics/surface_table.py), gamma the
angle between w and l. Its reflection is

    L_spec = k_s (n_exp + 2) / (2 pi) sigma_s I / (2 pi D) G_n(T_sp, theta_r),

    G_n(T, theta_r) = integral_{sphere} S(T, gamma) max(0, r . w)^n_exp dw,

theta_r = acos(r . l) (radians, 0..pi). As in the paper the lobe is integrated over the whole
sphere: where it dips below the surface's horizon (grazing views, low exponents) the model
counts light from behind the surface and overestimates; single_reference's referee clips the
hemisphere. With n_exp = 1 and the hemisphere of the normal in place of the lobe's, G_1 is
G0 (a test).

Direct quadrature (``g_n``): in polar coordinates (gamma, psi) around l, sin gamma cancels
the 1/sin gamma of S, the bracket is surface_table's one-exponent xi integral, and the lobe's
ring integral 2 integral_0^psi_max (a + b cos psi)^n dpsi (a = cos gamma cos theta_r,
b = sin gamma sin theta_r) runs where the lobe exceeds EPS = 1e-12 of its peak
(cos beta_max = EPS^(1/n)); gamma runs over [theta_r - beta_max, theta_r + beta_max], split
at theta_r and where the ring stops being whole, by composite 16-point Gauss-Legendre.

The table (``build(n_exp)``, one per exponent, cached) holds ln(G_n e^T) on N_T x N_THETA nodes
warped toward T = 0 and theta_r = 0 (where the lobe meets the 1/gamma peak toward the light):

    T = T_MAX s^2, s = i / (N_T - 1);   theta_r = pi t^2, t = j / (N_THETA - 1),

read bilinearly in (s, t) in float32 (``lookup``), as gpu_shaders/analytic.glsl
``surface_gn`` does; beyond T_MAX the shape is held and exp(-T) stays exact.

Roughness mapping (``exponent``): Blender's alpha = roughness^2, the Blinn-Phong exponent of
the same width 2 / alpha^2 - 2 (Walter et al. 2007), and a quarter of it for the Phong lobe
around r (the half vector turns by half the angle: cos^m(x / 2) ~ cos^(m / 4)(x)):
n_exp = 1 / (2 alpha^2) - 1 / 2, clamped to [EXP_MIN, EXP_MAX] = [1, 200], the claimed range.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

from .surface_table import _gauss

N_T = 64
N_THETA = 128
T_MAX = 20.0
EXP_MIN, EXP_MAX = 1.0, 200.0
EPS = 1e-12


def exponent(roughness) -> np.ndarray:
    """Phong exponent of a Blender roughness (see the module docstring), in [1, 200]."""
    alpha = np.maximum(np.asarray(roughness, float) ** 2, 1e-6)
    return np.clip(0.5 / alpha**2 - 0.5, EXP_MIN, EXP_MAX)


def table_key(n_exp: float) -> float:
    """The exponent a table is built for (4 significant digits: nearby exponents share one)."""
    n = float(np.clip(n_exp, EXP_MIN, EXP_MAX))
    return float(f"{n:.4g}")


def _bracket(t_sp: float, gam: np.ndarray, segments: int) -> np.ndarray:
    """exp(-T cos gamma) [F(T sin gamma, pi/2) - F(T sin gamma, gamma/2)] as the xi integral."""
    xi, wx = _gauss(0.5 * gam, np.full_like(gam, 0.5 * np.pi), segments)
    with np.errstate(over="ignore", divide="ignore"):
        return np.sum(wx * np.exp(-t_sp * np.cos(gam[..., None] - xi) / np.cos(xi)), axis=-1)


def lobe_ring(gam, theta_r, n_exp: float, segments: int = 2) -> np.ndarray:
    """integral_0^{2 pi} max(0, cos gamma cos theta_r + sin gamma sin theta_r cos psi)^n dpsi,
    where the lobe exceeds EPS of its peak (gamma, theta_r broadcast; radians)."""
    gam = np.asarray(gam, float)
    a = np.cos(gam) * np.cos(theta_r)
    b = np.sin(gam) * np.sin(theta_r)
    c_min = EPS ** (1.0 / n_exp)
    with np.errstate(invalid="ignore", divide="ignore"):
        psi_max = np.arccos(np.clip((c_min - a) / np.where(b > 1e-300, b, 1.0), -1.0, 1.0))
    psi_max = np.where(b > 1e-300, psi_max, np.where(a >= c_min, np.pi, 0.0))
    psi, w = _gauss(np.zeros_like(psi_max), psi_max, segments)
    c = np.maximum(a[..., None] + b[..., None] * np.cos(psi), 0.0)
    return 2.0 * np.sum(w * c**n_exp, axis=-1)


def _gamma_edges(theta_r, n_exp: float) -> np.ndarray:
    """(..., 4) sorted gamma limits of the lobe's support around theta_r (...), with the cuts
    at theta_r and at beta_max - theta_r inside it (clamped to the support when outside:
    those pieces have zero length)."""
    theta_r = np.asarray(theta_r, float)
    beta = float(np.arccos(EPS ** (1.0 / n_exp)))
    lo, hi = np.maximum(0.0, theta_r - beta), np.minimum(np.pi, theta_r + beta)
    cuts = [np.clip(c, lo, hi) for c in (theta_r, beta - theta_r)]
    return np.sort(np.stack([lo, *cuts, hi], axis=-1), axis=-1)


def g_n_row(t_sp: float, theta_r, n_exp: float, segments: int = 4) -> np.ndarray:
    """G_n(T_sp, theta_r) (...) for many theta_r at one T_sp by direct quadrature (float64)."""
    theta_r = np.asarray(theta_r, float)
    edges = _gamma_edges(theta_r, float(n_exp))
    total = np.zeros(theta_r.shape)
    for a, b in itertools.pairwise(np.moveaxis(edges, -1, 0)):
        gam, wg = _gauss(a, b, segments)
        ring = lobe_ring(gam, theta_r[..., None], float(n_exp))
        total += np.sum(wg * ring * _bracket(float(t_sp), gam, segments), axis=-1)
    return total


def g_n(t_sp: float, theta_r: float, n_exp: float, segments: int = 4) -> float:
    """G_n(T_sp, theta_r) by direct quadrature (float64); see the module docstring."""
    return float(g_n_row(t_sp, np.array([float(theta_r)]), n_exp, segments)[0])


def node_t(s):
    return T_MAX * np.asarray(s, float) ** 2


def node_theta(t):
    return np.pi * np.asarray(t, float) ** 2


@functools.lru_cache(maxsize=8)
def build(n_exp: float, segments: int = 2) -> np.ndarray:
    """float32 (N_T, N_THETA): ln(G_n exp(T)) for exponent ``table_key(n_exp)``; row i = T node,
    column j = theta_r node. Two Gauss-Legendre segments per piece (the nodes agree with four
    to 9e-5 relative at n = 1, 1e-5 at n = 20: well below the interpolation's error) keep a
    table at about 3 s on an idle core."""
    n = table_key(n_exp)
    ts = node_t(np.arange(N_T) / (N_T - 1))
    th = node_theta(np.arange(N_THETA) / (N_THETA - 1))
    # G_n > 0 everywhere (the lobe's support always meets gamma < pi, where S > 0)
    tab = np.array([np.log(np.maximum(g_n_row(t, th, n, segments), 1e-300)) + t for t in ts])
    return tab.astype(np.float32)


def lookup(t_sp, theta_r, n_exp: float) -> np.ndarray:
    """G_n (float32) from the table of ``table_key(n_exp)``: bilinear in (s = sqrt(T / T_MAX),
    t = sqrt(theta_r / pi)) on ln(G_n e^T), T clamped to [0, T_MAX] for the table; the float32
    arithmetic of gpu_shaders/analytic.glsl surface_gn."""
    tab = build(table_key(n_exp))
    f32 = np.float32
    t = np.asarray(t_sp, f32)
    tc = np.clip(t, f32(0), f32(T_MAX))
    th = np.clip(np.asarray(theta_r, f32), f32(0), f32(np.pi))
    x = np.sqrt(tc / f32(T_MAX)) * f32(N_T - 1)
    y = np.sqrt(th / f32(np.pi)) * f32(N_THETA - 1)
    i = np.clip(np.floor(x), 0, N_T - 2).astype(np.int64)
    j = np.clip(np.floor(y), 0, N_THETA - 2).astype(np.int64)
    fx, fy = (x - i).astype(f32), (y - j).astype(f32)
    low = tab[i, j] * (f32(1) - fx) + tab[i + 1, j] * fx
    high = tab[i, j + 1] * (f32(1) - fx) + tab[i + 1, j + 1] * fx
    return np.exp(low * (f32(1) - fy) + high * fy - t)
