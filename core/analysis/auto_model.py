"""The cost and error model ``auto`` chooses with, fitted from measured benchmark rows.

Data, not code: ``auto_model.json`` beside this file holds the training rows, one per
benchmark record (scene x method x quality setting): the scene's features
(scene_features.analyse, as the vector FEATURES), the frame time and pixel count, and the
error against the full solution (the path tracer ``reference``, all orders;
core/evaluation/benchmark.error_against). ``cli.py auto-fit BENCH.json`` refits it from a
``cli.py bench`` document; a method joins ``auto`` by having rows there, with no code here.

Prediction for a new scene, per candidate (method, parameters) with rows:

- error: the inverse-square-distance weighted geometric mean of its rows' errors, the
  distance taken between feature vectors scaled by each feature's spread over the
  training scenes (nearest scenes dominate; a scene like a training scene gets its error);
- seconds: the same weighting of its rows' seconds x (pixels / row pixels) x (lights /
  row lights) (the scaling study's exponents are about 1 in both), so time follows the
  view size;
- ``distance``: the distance to the nearest training scene, so the *why* says how far
  the prediction reaches.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MODEL_PATH = Path(__file__).with_name("auto_model.json")

#: the feature vector (log1p of optical depths: they span 0.01 to 100)
FEATURES = ("log_camera_tau", "log_camera_tau_p90", "log_light_tau", "albedo", "g", "multiple_scattering",
            "homogeneous", "lights_inside", "occluded", "grid_loss_4")


def feature_vector(f) -> list[float]:
    """SceneFeatures -> the FEATURES vector."""
    return [math.log1p(f.camera_tau[0]), math.log1p(f.camera_tau[1]), math.log1p(f.light_tau[0]), f.albedo, f.g,
            f.multiple_scattering, float(f.homogeneous), float(bool(f.lights_inside)),
            float(bool(f.occluded_lights)), float(f.grid_detail.get(4, 0.0))]


def params_key(params: dict) -> str:
    return json.dumps(params, sort_keys=True, default=str)


def fit(records: list[dict], features_by_scene: dict, meta: dict | None = None) -> dict:
    """The model from benchmark records (dicts as cli.py bench writes them) and the
    SceneFeatures of their scenes at the benchmark's size. Rows without an error against
    the full solution, references and peers (Cycles) are left out."""
    from ..evaluation.benchmark import error_against

    rows = []
    for r in records:
        err = error_against(r, "full")
        if r.get("peer") or err is None or r["scene"] not in features_by_scene or r["method"] == "auto":
            continue
        f = features_by_scene[r["scene"]]
        rows.append({"method": r["method"], "params": r["params"], "scene": r["scene"],
                     "features": feature_vector(f), "seconds": float(r["seconds"]),
                     "pixels": int(r["width"]) * int(r["height"]), "lights": max(1, f.lights),
                     "error": float(err), "device": r["device"]})
    vectors = np.array([feature_vector(f) for f in features_by_scene.values()], float)
    spread = vectors.std(axis=0) if len(vectors) > 1 else np.ones(len(FEATURES))
    spread = np.where(spread > 1e-6, spread, 1.0)
    return {"version": 1, "features": list(FEATURES), "spread": spread.tolist(),
            "scenes": sorted(features_by_scene), "rows": rows, "fitted_from": meta or {}}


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
    method: str
    params: dict
    error: float
    seconds: float
    distance: float
    nearest: str

    def to_json(self) -> dict:
        return {"method": self.method, "params": self.params, "error": self.error, "seconds": self.seconds,
                "distance": self.distance, "nearest_scene": self.nearest}


def predict(model: dict, features, pixels: int, lights: int, methods=None) -> list[Prediction]:
    """One Prediction per (method, parameters) of the model (of ``methods`` when given)."""
    x = np.array(feature_vector(features), float)
    spread = np.array(model["spread"], float)
    groups: dict = {}
    for row in model["rows"]:
        if methods is not None and row["method"] not in methods:
            continue
        groups.setdefault((row["method"], params_key(row["params"])), []).append(row)
    out = []
    for (method, _), rows in groups.items():
        d = np.array([np.linalg.norm((np.array(r["features"]) - x) / spread) for r in rows])
        w = 1.0 / (d**2 + 1e-3)
        w /= w.sum()
        err = float(np.exp(np.sum(w * np.log([max(r["error"], 1e-6) for r in rows]))))
        secs = float(np.sum(w * [r["seconds"] * pixels / r["pixels"] * max(1, lights) / max(1, r["lights"])
                                 for r in rows]))
        k = int(np.argmin(d))
        out.append(Prediction(method, dict(rows[0]["params"]), err, secs, float(d[k]), rows[k]["scene"]))
    return out
