"""``absorption_reference``: the converged emission-absorption image, ground truth for
``absorption``.

Midpoint quadrature whose step is halved until the largest pixel change is below ``tol``
(absolute, on L = 1 - T in [0, 1]). The midpoint rule converges as h^2, so the change
between the last two passes, divided by 3 (Richardson), estimates the remaining error;
it is reported as ``error_estimate``. A scene whose media emit (core/methods/absorption.py
emission_image) converges the same way on its whole image, the change taken relative to
its brightest pixel (at least 1).
"""

from __future__ import annotations

import numpy as np

from ..errors import MethodRangeError
from ..methods.absorption import emission_image, emits, image_from_transmittance, transmittance_image
from ..methods.contract import MethodSpec, Param
from ..numerics.marching import report


def start_steps(scene) -> int:
    """About two samples per voxel (or per 1/64 of the bounds) along the box diagonal."""
    lo, hi = scene.bounds()
    return int(np.clip(2.0 * np.linalg.norm(hi - lo) / scene.min_feature_size(), 16, 4096))


def render(scene, params, progress=None):
    tol, max_steps = float(params["tol"]), int(params["max_steps"])
    steps = min(start_steps(scene), max_steps)
    # an emitting scene: the whole image, its change relative to its brightest pixel (>= 1)
    image = (lambda n: emission_image(scene, n)[0]) if emits(scene) else (lambda n: transmittance_image(scene, n))
    prev = image(steps)
    change = np.inf
    while steps * 2 <= max_steps:
        steps *= 2
        cur = image(steps)
        change = float(np.abs(cur - prev).max()) / max(1.0, float(np.abs(cur[..., :3]).max()))
        prev = cur
        report(progress, steps / max_steps)
        if change < tol:
            break
    if not change < tol:
        raise MethodRangeError(
            f"absorption reference did not converge to {tol} within {max_steps} steps (last change {change:.2e})")
    info = {"steps": steps, "error_estimate": change / 3.0}
    if emits(scene):  # the film separates the background with T (operators/film.py)
        img, extra = emission_image(scene, steps)
        return img, {**info, **extra}
    return image_from_transmittance(prev), info


METHOD = MethodSpec(
    name="absorption_reference",
    models=('emission', 'phase_functions'),
    summary="Converged emission-absorption quadrature (ground truth of 'absorption')",
    render=render,
    parameters=(
        Param("tol", 1e-4, "largest change of L = 1 - T between two step halvings that counts as converged",
              min=1e-9, max=1.0, cost=-1),
        Param("max_steps", 8192, "most samples per camera ray before giving up", min=2, max=1_000_000, cost=+1),
    ),
    role="emission",
    is_reference=True,
)
