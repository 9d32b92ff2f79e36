"""How far is an image from ground truth? Used by ``cli.py render --compare``, the
benchmark and (through ``compare_result``) the Blender Render operator's report.

The reference of a method is ``MethodSpec.reference``; a reference is measured against
its own converged setting. References are computed on the CPU through pipeline.render and cached on disk (see
core/evaluation/benchmark.py for the folder, the key and the two-seed noise floor).
"""

from __future__ import annotations

import numpy as np

from ..core import methods
from ..core.evaluation import benchmark
from ..core.evaluation import metrics as M
from ..core.numerics.marching import report


def reference_for(method: str) -> str | None:
    """The name of ``method``'s reference (MethodSpec.reference; a reference is measured
    against its own converged setting), or None when it has none."""
    return methods.reference_of(methods.get(method))


def measuring_params(method: str, scene) -> dict:
    """What ``method``'s reference runs with to measure it on ``scene``: the method's
    MethodSpec.reference_params when the scene is inside its range, else nothing (its
    fallback is what runs, and is measured as such)."""
    from ..core.errors import MethodRangeError

    spec = methods.get(method)
    if not spec.reference_params:
        return {}
    try:
        if spec.check is not None:
            spec.check(scene, spec.defaults)
    except MethodRangeError:
        return {}
    return dict(spec.reference_params)


def reference_params(name: str, quality: str = "standard") -> dict:
    """The parameters reference ``name`` runs with at ``quality`` (its quality_params)."""
    return dict(methods.get(name).quality_params.get(quality, {}))


def is_cached(scene, name: str, quality: str = "standard", extra: dict | None = None) -> bool:
    params = methods.get(name).params({**reference_params(name, quality), **(extra or {})})
    return benchmark.load_reference(benchmark.cache_key(scene, name, params)) is not None


def reference_image(scene, name: str, quality: str = "standard", progress=None, use_cache: bool = True,
                    extra: dict | None = None):
    """(image (H, W, 4), info, noise floor, cached?) of reference ``name`` for ``scene``,
    with ``extra`` parameters (measuring_params) over its quality's.

    A stochastic reference is the mean of two seeds (core/evaluation/benchmark.py); its floor is
    rel_rmse(a, b) / 2. A deterministic one reports info["error_estimate"] as its floor.
    """
    from . import pipeline

    params = methods.get(name).params({**reference_params(name, quality), **(extra or {})})
    key = benchmark.cache_key(scene, name, params)
    if use_cache:
        hit = benchmark.load_reference(key)
        if hit is not None:
            image, info = hit
            return image, info, float(info.get("noise_floor", 0.0)), True
    if methods.get(name).stochastic:
        runs = []
        for i, seed in enumerate(benchmark.SEEDS):
            p = dict(params, seed=seed, spp=max(2, int(params["spp"]) // 2))
            if "target_noise" in p:
                p["target_noise"] = float(p["target_noise"]) * np.sqrt(2.0)

            def sub(f, i=i):
                report(progress, (i + f) / len(benchmark.SEEDS))

            runs.append(pipeline.render(scene, name, "cpu", p, progress=sub if progress else None))
        a, b = runs[0].image, runs[1].image
        image = 0.5 * (a + b)
        floor = M.rel_rmse(a, b, M.medium_mask(image)) / 2.0
        info = {"seeds": list(benchmark.SEEDS), "seconds": sum(r.seconds for r in runs),
                "spp": sum(int(r.info.get("spp", 0)) for r in runs), "noise_floor": floor,
                "noise_estimate": float(np.sqrt(sum(r.info.get("noise", 0.0) ** 2 for r in runs)) / 2.0)}
        if all(isinstance(r.info.get("stderr"), np.ndarray) for r in runs):
            info["stderr"] = 0.5 * np.sqrt(runs[0].info["stderr"] ** 2 + runs[1].info["stderr"] ** 2)
        warnings = runs[0].warnings + runs[1].warnings
    else:
        r = pipeline.render(scene, name, "cpu", params, progress=progress)
        image = r.image
        floor = float(r.info.get("error_estimate", 0.0))
        info = {k: v for k, v in r.info.items()}
        info.update({"seconds": r.seconds, "noise_floor": floor})
        warnings = r.warnings
    info["warnings"] = list(warnings)
    if not np.any(image[..., :3] > 0):
        info["warnings"].append(f"the {name} image is black: nothing to compare with")
    if use_cache:
        benchmark.store_reference(key, image, info, {"scene": scene.name, "method": name,
                                                     "params": params, "fingerprint": scene.fingerprint()})
    return image, info, floor, False


def compare_result(scene, result, quality: str = "standard", progress=None, with_flip: bool = True) -> dict:
    """Metrics of a RenderResult against its method's reference, as a JSON-ready dict
    with the reference's name, its noise floor and whether it came from the cache."""
    method = result.info.get("requested_method", result.method)
    # auto's budget is against its own reference (the full solution), not the chosen method's
    name = reference_for(method) if methods.get(method).choose is not None else (
        reference_for(result.method) or reference_for(method))
    if name is None:
        return {"reference": None, "note": f"method '{result.method}' has no reference to compare with"}
    extra = measuring_params(result.method, scene) if reference_for(result.method) == name else {}
    ref, _, floor, cached = reference_image(scene, name, quality, progress, extra=extra)
    out = {"reference": name, "reference_cached": cached, **M.compare(result.image, ref, floor=floor, with_flip=with_flip)}
    if name == result.method:
        out["note"] = f"{name} compared with its own cached setting ({quality})"
    return out
