"""The cost and error model ``auto`` chooses with, fitted from measured benchmark rows.

Data, not code: ``auto_model.json`` beside this file holds the training rows, one per
benchmark record (scene x method x quality setting): the scene's features
(scene_features.analyse, as the vector FEATURES), the frame time and pixel count, the
error against the full solution (the path tracer ``reference``, all orders;
core/evaluation/benchmark.error_against) and against the method's own reference. ``cli.py
auto-fit BENCH.json`` refits it from a ``cli.py bench`` document; a method joins ``auto`` by
having rows there, with no code here.

Errors are taken beyond the references' noise: a row's error e against a reference of noise
floor f counts as sqrt(e^2 - f^2) (in quadrature), and a row at the floor (e <= f: its error
is unknown below it) as f / 2 (``beyond_floor``).

Prediction for a new scene, per candidate (method, parameters) with rows, from weights
w_i = 1 / (d_i^2 + 1e-3) over its rows, d_i the distance between feature vectors scaled by
each feature's spread over the training scenes (at least ``MIN_SPREAD`` of the feature's
range, so a scene unlike all of them does not hang on one feature). Version 3 weighs each
quantity by the features it depends on (the model's ``kernel``):

- *layout* weights (the ``GEOMETRY`` features at full weight, the others at
  ``OTHER_WEIGHT``): for what the layout sets (a point light inside the medium, meshes
  shadowing it, a grid or a constant density) and the optical depth and albedo do not,
  because the multiple_scattering feature s already carries those: the gap's calibration
  c, a multiple-scattering method's share of the higher orders, and time;
- *own* weights (every feature but ``OWN_IGNORES``): for a single-scattering method's own
  error, which the albedo does not change (at a fixed extinction it scales the
  single-scattering image by one factor everywhere);
- the plain weights (every feature) for the rest.

Per candidate:

- error, a method measured against the full solution (multiple scattering: vpl, lpv,
  halfangle, ...): k gap, k the layout-weighted geometric mean of its rows' error_j / gap_j
  (the fraction of the higher orders it gets wrong) and gap this scene's predicted gap;
- error, a method measured against another reference (absorption): the weighted geometric
  mean of its rows' errors against the full solution;
- error, a method measured against ``single_reference`` (single scattering): it misses the
  higher orders, so e = e_own (1 - gap) + gap, e_own the own-weighted geometric mean of its
  own errors (against single_reference) and gap the predicted relative RMSE of single
  scattering against all orders: in version 4 gap = g_m = c s / (1 + c s), s the scene's
  multiple_scattering feature and c the layout-weighted geometric mean, over the training
  scenes, of c_j = gap_j / (s_j (1 - gap_j)) (gap_j: their measured single_reference
  against reference). So a darker or thinner variant of a scene gets a smaller gap through
  s, with the calibration of its layout. Version 5 (the model's ``gap.combine``, "linear")
  adds the light surfaces reflect, which the medium's albedo does not scale away: gap =
  1 - (1 - g_m)(1 - g_s), g_s the scene's surface_gap feature (scene_features.surface_bounce,
  0 without meshes), and c_j calibrated on the medium's part of gap_j, 1 - (1 - gap_j) /
  (1 - g_s,j) (at least MEDIUM_FLOOR gap_j; ``medium_part``). surface_gap is carried in the
  rows' feature vectors but left out of every distance (``DISTANCE_IGNORES``);
- seconds: the frame a user waits for after changing the medium: the layout-weighted median
  of its rows' (seconds x pixels / row pixels + scene_seconds) x lights / row lights (the
  scaling study's exponents are about 1 in both), scene_seconds the row's per-scene
  one-time cost (map builds, uploads; ``scene_seconds``) without the once-per-session
  warm-up (shader compiles): so a deep shadow map's build on a new grid is counted;
- ``distance``: the distance to the nearest training scene, so the *why* says how far
  the prediction reaches.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

MODEL_PATH = Path(__file__).with_name("auto_model.json")

#: the feature vector (log1p of optical depths: they span 0.01 to 100)
FEATURES = ("log_camera_tau", "log_camera_tau_p90", "log_light_tau", "albedo", "g", "multiple_scattering",
            "homogeneous", "lights_inside", "occluded", "grid_loss_4", "surface_gap")


#: the least spread of each feature used in distances: a quarter of its usual range
MIN_SPREAD = (0.5, 0.5, 0.5, 0.25, 0.25, 0.25, 0.5, 0.5, 0.5, 0.1, 0.1)
#: the features that describe the scene's layout rather than its optical depth and albedo
#: (which the multiple_scattering feature s carries): the gap's calibration c and a
#: method's share of the higher orders are properties of the layout (a point light inside,
#: meshes shadowing, a voxel grid and its detail), so their weights use these features,
#: the others at OTHER_WEIGHT of theirs (a denser or darker variant of a scene keeps its
#: layout's calibration)
GEOMETRY = ("homogeneous", "lights_inside", "occluded")
OTHER_WEIGHT = 0.1
#: the features a single-scattering method's own error (against single_reference) does not
#: depend on: changing the albedo at a fixed extinction scales the single-scattering image
#: by the same factor everywhere, so its relative error is unchanged
OWN_IGNORES = ("albedo", "multiple_scattering")
#: the features carried in the rows but left out of every distance (version 5: the surface
#: gap enters the predicted gap directly, so scenes without meshes keep 4.1's weights)
DISTANCE_IGNORES = ("surface_gap",)
#: how the medium's gap g_m = c s / (1 + c s) and the surface term g_s (the scene's
#: surface_gap feature) make the predicted gap: "quadrature" sqrt(g_m^2 + g_s^2) (min 0.99),
#: "linear" 1 - (1 - g_m)(1 - g_s); None: the medium's alone (version 4)
GAP_COMBINE = "linear"
#: the reference of single-scattering methods: rows measured against it get the gap model
SINGLE = "single_reference"
#: the full solution: rows measured against it (multiple scattering) scale with the gap
FULL = "reference"


def feature_vector(f, names=FEATURES) -> list[float]:
    """SceneFeatures -> the vector of ``names`` (default FEATURES; a saved model's own list,
    so a model fitted before a feature was added predicts as it did)."""
    every = {"log_camera_tau": math.log1p(f.camera_tau[0]), "log_camera_tau_p90": math.log1p(f.camera_tau[1]),
             "log_light_tau": math.log1p(f.light_tau[0]), "albedo": f.albedo, "g": f.g,
             "multiple_scattering": f.multiple_scattering, "homogeneous": float(f.homogeneous),
             "lights_inside": float(bool(f.lights_inside)), "occluded": float(bool(f.occluded_lights)),
             "grid_loss_4": float(f.grid_detail.get(4, 0.0)),
             "surface_gap": float(getattr(f, "surface_gap", 0.0) or 0.0)}
    return [every[n] for n in names]


def params_key(params: dict) -> str:
    return json.dumps(params, sort_keys=True, default=str)


def setting_key(method: str, params: dict) -> str:
    """One candidate setting's name, "method {params}", as runs, tables and probes key it."""
    return f"{method} {params_key(params)}"


def beyond_floor(e: float, floor: float) -> float:
    """A measured error beyond its reference's noise floor (in quadrature); f / 2 at the floor."""
    e, floor = float(e), float(floor or 0.0)
    if floor > 0 and e <= floor * 1.0000001:
        return 0.5 * floor
    return math.sqrt(max(0.0, e * e - floor * floor))


def _warm_ups(records: list[dict]) -> tuple[set, dict]:
    """The records that were the first frame of their method on their scene (the bench
    renders a method's settings in order, and that first frame pays the method's warm-up:
    shader compiles and the driver's first draws, which ``shaders_compiled`` undercounts:
    0.5 s first frames with 0 counted), and per setting the median one-time cost of those."""
    first, seen, costs = set(), set(), {}
    for i, r in enumerate(records):
        if (r["scene"], r["method"]) in seen or r.get("one_time_seconds") is None:
            continue
        seen.add((r["scene"], r["method"]))
        first.add(i)
        costs.setdefault((r["method"], params_key(r["params"])), []).append(max(0.0, float(r["one_time_seconds"])))
    return first, {k: float(np.median(v)) for k, v in costs.items()}


def scene_seconds(r: dict, warm_up: float | None = None) -> float:
    """A record's one-time cost per scene (map builds, uploads: what a user waits for again
    after changing the medium, beside the frame): its first frame minus its timed frame;
    for a method's first frame on a scene, less ``warm_up`` (the median of those first
    frames' one-time costs over the scenes: the warm-up itself, once per session)."""
    one = r.get("one_time_seconds")
    if one is None:
        return 0.0
    return max(0.0, float(one) - (warm_up or 0.0))


def fit(records: list[dict], features_by_scene: dict, meta: dict | None = None, gap_combine: str | None = GAP_COMBINE) -> dict:
    """The model from benchmark records (dicts as cli.py bench writes them) and the
    SceneFeatures of their scenes at the benchmark's size. Rows without an error against
    the full solution, references and peers (Cycles) are left out as candidates; the
    most accurate single_reference row of a scene gives its multiple-scattering gap."""
    from ..evaluation.benchmark import FULL_SOLUTION, error_against

    full_floor = {r["scene"]: float(r["noise_floor"]) for r in records
                  if r.get("reference") == FULL_SOLUTION and r.get("noise_floor") and not r.get("peer")}
    rows, gaps = [], {}
    first, warm_ups = _warm_ups(records)
    for i, r in enumerate(records):
        err = error_against(r, "full")
        if r.get("peer") or err is None or r["scene"] not in features_by_scene or r["method"] == "auto":
            continue
        f = features_by_scene[r["scene"]]
        own = r.get("rel_rmse_scored", r.get("rel_rmse"))
        row = {"method": r["method"], "params": r["params"], "scene": r["scene"],
               "features": feature_vector(f), "seconds": float(r["seconds"]),
               "pixels": int(r["width"]) * int(r["height"]), "lights": max(1, f.lights),
               "error": beyond_floor(err, full_floor.get(r["scene"], 0.0)), "measured_error": float(err),
               "scene_seconds": scene_seconds(r, warm_ups.get((r["method"], params_key(r["params"]))) if i in first else None),
               "own_reference": r.get("reference"),
               "own_error": None if own is None else beyond_floor(own, r.get("noise_floor", 0.0)),
               "device": r["device"]}
        rows.append(row)
        if r["method"] == SINGLE and row["own_error"] is not None:
            best = gaps.get(r["scene"])
            if best is None or row["own_error"] < best[0]:
                gaps[r["scene"]] = (row["own_error"], row["error"])
    vectors = np.array([feature_vector(f) for f in features_by_scene.values()], float)
    spread = vectors.std(axis=0) if len(vectors) > 1 else np.ones(len(FEATURES))
    spread = np.maximum(np.where(spread > 1e-6, spread, 1.0), MIN_SPREAD)
    scene_gaps = {}
    for name, (_, gap) in gaps.items():
        entry = scene_gap(features_by_scene[name], gap, gap_combine)
        if entry is not None:
            scene_gaps[name] = entry
    return {"version": 5 if gap_combine else 4, "features": list(FEATURES), "spread": spread.tolist(),
            "kernel": {"geometry": list(GEOMETRY), "other_weight": OTHER_WEIGHT, "own_ignores": list(OWN_IGNORES),
                       "distance_ignores": list(DISTANCE_IGNORES)},
            "gap": {"combine": gap_combine, "medium_floor": MEDIUM_FLOOR},
            "scenes": sorted(features_by_scene), "rows": rows, "scene_gaps": scene_gaps,
            "fitted_from": meta or {}}


#: the least medium part of a measured gap, as a fraction of it, when the surface term alone
#: would explain more than the whole gap (the calibration's c then stays positive)
MEDIUM_FLOOR = 0.1


def combine_gaps(medium: float, surface: float, how: str | None) -> float:
    """The predicted gap from the medium's part and the surface term (GAP_COMBINE)."""
    if not how or surface <= 0:
        return medium
    if how == "quadrature":
        return min(0.99, math.hypot(medium, surface))
    if how == "linear":
        return 1.0 - (1.0 - medium) * (1.0 - min(surface, 0.99))
    raise ValueError(f"unknown gap combination {how!r}")


def medium_part(gap: float, surface: float, how: str | None, floor: float = MEDIUM_FLOOR) -> float:
    """The inverse of combine_gaps in its medium part: what of a measured gap the medium's
    own higher orders leave once the surface term is taken out (at least ``floor`` x gap)."""
    if not how or surface <= 0:
        return gap
    if how == "quadrature":
        g = math.sqrt(max(0.0, gap * gap - surface * surface))
    elif how == "linear":
        g = 1.0 - (1.0 - gap) / (1.0 - min(surface, 0.99))
    else:
        raise ValueError(f"unknown gap combination {how!r}")
    return max(g, floor * gap)


def scene_gap(features, gap: float | None, combine: str | None = None) -> dict | None:
    """A scene's measured gap (single scattering against all orders) as calibration data:
    c = g_m / (s (1 - g_m)), s its multiple_scattering feature and g_m the gap's medium part
    (medium_part: the whole gap when ``combine`` is None); None where it cannot calibrate."""
    ms = features.multiple_scattering
    if gap is None or not (0 < gap < 1) or ms <= 0:
        return None
    gs = float(getattr(features, "surface_gap", 0.0) or 0.0)
    gm = medium_part(gap, gs, combine)
    return {"features": feature_vector(features), "gap": gap, "multiple_scattering": ms, "surface_gap": gs,
            "medium_gap": gm, "c": gm / (ms * (1.0 - gm))}


#: own_factors: the least cases per setting, and the clip of its factor
OWN_MIN_CASES = 5
OWN_CLIP = 3.0


def own_factors(pairs) -> dict:
    """Per setting key ("method params"), a factor on the predicted own error of a
    single-scattering setting from measured cases ``pairs`` (key, predicted own error,
    measured own error; both over 1%): exp(-median log(predicted / measured)), clipped to
    [1 / OWN_CLIP, OWN_CLIP], for settings with at least OWN_MIN_CASES cases."""
    logs: dict = {}
    for key, pred, meas in pairs:
        if pred > 0.01 and meas > 0.01:
            logs.setdefault(key, []).append(math.log(pred / meas))
    return {k: float(np.clip(math.exp(-float(np.median(v))), 1.0 / OWN_CLIP, OWN_CLIP))
            for k, v in sorted(logs.items()) if len(v) >= OWN_MIN_CASES}


def load(path: Path | None = None) -> dict | None:
    p = MODEL_PATH if path is None else Path(path)
    if not p.is_file():
        return None
    return json.loads(p.read_text())


def save(model: dict, path: Path | None = None) -> Path:
    p = MODEL_PATH if path is None else Path(path)
    p.write_text(json.dumps(model, indent=1, default=float) + "\n")
    return p


@dataclass(frozen=True)
class Prediction:
    """error: relative RMSE against the full solution; seconds: the frame. For a
    single-scattering setting, ``own`` is its own error (against single_reference) and
    ``gap`` the scene's, error = own (1 - gap) + gap; ``measured`` says own was measured on
    the scene (auto's probe, core/analysis/own_probe.py) rather than predicted.
    ``scene_seconds``: its rows' per-scene one-time cost, seconds (map builds; not in ``seconds``
    when the model leaves it out)."""

    method: str
    params: dict
    error: float
    seconds: float
    distance: float
    nearest: str
    own: float | None = None
    gap: float | None = None
    measured: bool = False
    #: the per-scene one-time cost (map builds) its rows measured, apart from ``seconds``
    scene_seconds: float = 0.0

    @property
    def key(self) -> str:
        return setting_key(self.method, self.params)

    def with_own(self, own: float) -> Prediction:
        """This prediction with its own error measured (single-scattering settings only)."""
        if self.gap is None:
            raise ValueError(f"{self.method}: not a single-scattering prediction, its own error is not separable")
        return replace(self, own=float(own), error=float(own) * (1.0 - self.gap) + self.gap, measured=True)

    def with_measured(self, error: float) -> Prediction:
        """This prediction with its error against all orders measured on the scene (auto's
        truth probe, core/analysis/truth_probe.py: the measurement and the prediction combined)."""
        return replace(self, error=float(error), measured=True)

    def to_json(self) -> dict:
        out = {"method": self.method, "params": self.params, "error": self.error, "seconds": self.seconds,
               "distance": self.distance, "nearest_scene": self.nearest}
        if self.measured:
            out["own_error_measured"] = self.own
        return out


def _names(model: dict) -> list:
    return list(model.get("features", FEATURES[:10]))


def _base_scale(model: dict) -> np.ndarray:
    """1, or ~0 for the features no distance uses (the kernel's distance_ignores)."""
    ignore = (model.get("kernel") or {}).get("distance_ignores") or ()
    return np.array([1e-6 if n in ignore else 1.0 for n in _names(model)], float)


def _layout_scale(model: dict) -> np.ndarray | None:
    """Per-feature factors on the distance for layout-driven quantities (module docstring)."""
    k = model.get("kernel")
    if not k:
        return None
    names = _names(model)
    return _base_scale(model) * np.array([1.0 if n in k["geometry"] else math.sqrt(k["other_weight"]) for n in names], float)


def _own_scale(model: dict) -> np.ndarray | None:
    k = model.get("kernel")
    if not k or not k.get("own_ignores"):
        return None
    names = _names(model)
    return _base_scale(model) * np.array([1e-6 if n in k["own_ignores"] else 1.0 for n in names], float)


def _weights(vectors, x, spread, scale=None) -> tuple[np.ndarray, np.ndarray]:
    if scale is not None:
        spread = spread / scale
    d = np.array([np.linalg.norm((np.asarray(v, float) - x) / spread) for v in vectors])
    w = 1.0 / (d**2 + 1e-3)
    return w / w.sum(), d


def _geomean(w, values, floor=1e-6) -> float:
    return float(np.exp(np.sum(w * np.log([max(float(v), floor) for v in values]))))


def _weighted_median(w, values) -> float:
    order = np.argsort(values)
    cw = np.cumsum(np.asarray(w, float)[order])
    return float(np.asarray(values, float)[order][np.searchsorted(cw, 0.5 * cw[-1])])


def predicted_gap(model: dict, features) -> float | None:
    """The predicted relative RMSE of single scattering against all orders (see the module
    docstring), None without single_reference rows in the model."""
    gaps = model.get("scene_gaps") or {}
    if not gaps:
        return None
    x = np.array(feature_vector(features, _names(model)), float)
    w, _ = _weights([g["features"] for g in gaps.values()], x, np.array(model["spread"], float), _layout_scale(model))
    c = _geomean(w, [g["c"] for g in gaps.values()])
    s = max(0.0, float(features.multiple_scattering))
    medium = c * s / (1.0 + c * s)
    how = (model.get("gap") or {}).get("combine")
    return combine_gaps(medium, float(getattr(features, "surface_gap", 0.0) or 0.0), how)


def predict(model: dict, features, pixels: int, lights: int, methods=None, gap: float | None = None
            ) -> list[Prediction]:
    """One Prediction per (method, parameters) of the model (of ``methods`` when given);
    ``gap``: the scene's gap measured (core/analysis/gap_probe.py) instead of predicted."""
    x = np.array(feature_vector(features, _names(model)), float)
    spread = np.array(model["spread"], float)
    if gap is None or not model.get("scene_gaps"):
        gap = predicted_gap(model, features)
    base = _base_scale(model)
    groups: dict = {}
    for row in model["rows"]:
        if methods is not None and row["method"] not in methods:
            continue
        groups.setdefault((row["method"], params_key(row["params"])), []).append(row)
    out = []
    layout, own_scale = _layout_scale(model), _own_scale(model)
    for (method, _), rows in groups.items():
        w, d = _weights([r["features"] for r in rows], x, spread, base)
        single = gap is not None and all(r.get("own_reference") == SINGLE and r.get("own_error") is not None
                                         for r in rows)
        scene_gaps = model.get("scene_gaps") or {}
        multiple = gap is not None and all(r.get("own_reference") == FULL and r["scene"] in scene_gaps for r in rows)
        if single:
            wo = w if own_scale is None else _weights([r["features"] for r in rows], x, spread, own_scale)[0]
            own = _geomean(wo, [r["own_error"] for r in rows]) * (model.get("own_factor") or {}).get(
                setting_key(method, rows[0]["params"]), 1.0)
            err = own * (1.0 - gap) + gap
        elif multiple:  # the fraction of the higher orders it gets wrong, times this scene's gap
            wl = w if layout is None else _weights([r["features"] for r in rows], x, spread, layout)[0]
            err = _geomean(wl, [r["error"] / scene_gaps[r["scene"]]["gap"] for r in rows]) * gap
        else:
            err = _geomean(w, [r["error"] for r in rows])
        once = 1.0 if model.get("time", {}).get("scene_seconds", True) else 0.0
        per_row = [(r["seconds"] * pixels / r["pixels"] + once * r.get("scene_seconds", 0.0)) * max(1, lights)
                   / max(1, r["lights"]) for r in rows]
        once_rows = [r.get("scene_seconds", 0.0) for r in rows]
        if layout is None:
            secs, once_secs = float(np.sum(w * per_row)), float(np.sum(w * once_rows))
        else:  # time follows the layout (grid or not, lights), not the albedo: the layout weights' median
            wl = _weights([r["features"] for r in rows], x, spread, layout)[0]
            secs, once_secs = _weighted_median(wl, per_row), _weighted_median(wl, once_rows)
        k = int(np.argmin(d))
        out.append(Prediction(method, dict(rows[0]["params"]), err, secs, float(d[k]), rows[k]["scene"],
                              own if single else None, gap if single else None, scene_seconds=once_secs))
    return out
