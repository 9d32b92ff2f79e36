"""Two-band real spherical harmonics (4 coefficients) for light propagation volumes.

Basis, in the order (Y00, Y1x, Y1y, Y1z) (the signs of the usual real basis dropped: every
function here projects and evaluates with the same basis, so they cancel):

    Y00 = 1 / (2 sqrt(pi)) = 0.282095,   Y1 = sqrt(3 / (4 pi)) = 0.488603,
    Y(w) = (Y00, Y1 w_x, Y1 w_y, Y1 w_z).

A function f(w) = sum_i c_i Y_i(w); the integral of a product of two is the dot product of
their coefficients, and the integral of f alone is 4 pi Y00 c_0 = sqrt(4 pi) c_0.

The clamped cosine lobe max(0, n . w) projects to (c0, c1 n) with c0 = sqrt(pi) / 2 =
0.886227 and c1 = sqrt(pi / 3) = 1.023327 (its integral, pi, is exact in band 0).

Face solid angles of the propagation stencil (a cell gathering from a neighbour one cell
away, seen from the neighbour's centre): the face opposite the source subtends
4 asin(1 / 10) = 0.4006696846 sr, each of the four side faces
(2 pi / 3 - 0.4006696846) / 4 = 0.4234313544 sr.
"""

from __future__ import annotations

import numpy as np

Y00 = 0.5 / np.sqrt(np.pi)
Y1 = np.sqrt(3.0 / (4.0 * np.pi))
COS_C0 = np.sqrt(np.pi) / 2.0
COS_C1 = np.sqrt(np.pi / 3.0)

#: solid angle (sr) of the face opposite the source, and of each side face
FACE_OPPOSITE = 4.0 * np.arcsin(0.1)
FACE_SIDE = (2.0 * np.pi / 3.0 - FACE_OPPOSITE) / 4.0


def basis(w: np.ndarray) -> np.ndarray:
    """Y(w) (..., 4) of unit directions w (..., 3)."""
    w = np.asarray(w, float)
    return np.concatenate([np.full(w.shape[:-1] + (1,), Y00), Y1 * w], axis=-1)


def project_delta(w: np.ndarray) -> np.ndarray:
    """Coefficients (..., 4) of a unit-integral delta toward w: Y(w)."""
    return basis(w)


def cosine_lobe(n: np.ndarray) -> np.ndarray:
    """Coefficients (..., 4) of the clamped cosine lobe max(0, n . w) about unit n."""
    n = np.asarray(n, float)
    return np.concatenate([np.full(n.shape[:-1] + (1,), COS_C0), COS_C1 * n], axis=-1)


def evaluate(coeffs: np.ndarray, w: np.ndarray) -> np.ndarray:
    """f(w) for coefficients (..., 4, C) (C colour channels) and directions w (..., 3):
    (..., C)."""
    return np.einsum("...i,...ic->...c", basis(w), coeffs)


def integral(coeffs: np.ndarray) -> np.ndarray:
    """The integral over the sphere of f: sqrt(4 pi) c_0 (..., C) for coeffs (..., 4, C)."""
    return np.sqrt(4.0 * np.pi) * coeffs[..., 0, :]


def irradiance(coeffs: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Irradiance on a surface of unit normal n (..., 3) from a radiance field L of light
    travelling in direction w (coefficients (..., 4, C)):

        E = int L(w) max(0, -n . w) dw = sum_i L_i lobe_i(-n).
    """
    return np.einsum("...i,...ic->...c", cosine_lobe(-np.asarray(n, float)), coeffs)


def phase_convolved(coeffs: np.ndarray, d: np.ndarray, g: float) -> np.ndarray:
    """int p_HG(w . d) L(w) dw for the light scattered toward d (..., 3) (Funk-Hecke: the
    Henyey-Greenstein phase function's band l coefficient is g^l): L_0 Y00 + g L_1 . Y1 d."""
    b = basis(d)
    b[..., 1:] *= g
    return np.einsum("...i,...ic->...c", b, coeffs)
