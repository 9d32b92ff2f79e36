"""Leave-one-scene-out on the training rows: how auto's model would do on a scene it was
not fitted on, judged like the held-out validation but with the training rows as the
brute force (so design choices, the margin, the time terms and run-time probing, are
decided on training data, never on held-out results).

For each training scene S: the model is fitted on the other scenes' rows, auto's choice is
made from its predictions for S (over the settings S has rows for), and the choice is
judged against S's own rows (measured error against the full solution beyond the noise,
frame seconds) with validation.verdict, for 5% and 20% (and 1% where S's measured
multiple-scattering gap is under 1%).

``probe``: simulate choosing by measurement (probe_shortlist): the candidates
predicted within the budget whose predicted time is within ``ratio`` x the cheapest's,
up to ``seconds`` of predicted time in all, each "rendered" once (one of its measured
frames, ``frames``: {row key: [seconds...]}, the first after the warm-up), and the fastest
measured is chosen. ``budgets``: other budgets than the validation's (the 8 training scenes
at 5% and 20% give 16 cases of which few are meetable: a denser grid of budgets gives the
choices more cases).
"""

from __future__ import annotations

from . import auto_model, validation


def probe_shortlist(preds: list, budget: float, safety: float, ratio: float = 3.0, seconds: float = 2.0) -> list:
    """The candidates worth timing before choosing: predicted within ``safety`` x budget and
    predicted at most ``ratio`` x the cheapest of those, cheapest first, while their predicted
    times add up to at most ``seconds`` (the cheapest always)."""
    from ..methods import auto

    ok = auto.feasible(preds, budget, safety)
    out, total = [], 0.0
    for p in ok:
        if p.seconds > ratio * ok[0].seconds or (out and total + p.seconds > seconds):
            break
        out.append(p)
        total += p.seconds
    return out


def row_key(scene: str, method: str, params: dict) -> str:
    return f"{scene} {method} {auto_model.params_key(params)}"


def leave_one_scene_out(records: list[dict], features_by_scene: dict, meta: dict | None = None, safety: float = 0.8,
                        scene_seconds: bool = True, probe: dict | None = None, frames: dict | None = None,
                        budgets=None, gap_combine=auto_model.GAP_COMBINE) -> dict:
    from ..methods import auto

    full = auto_model.fit(records, features_by_scene, meta, gap_combine)
    allowed = auto.candidate_methods()
    cases = []
    for name in sorted(features_by_scene):
        train = [r for r in records if r["scene"] != name]
        m = auto_model.fit(train, {k: v for k, v in features_by_scene.items() if k != name}, meta, gap_combine)
        m["time"] = {"scene_seconds": scene_seconds}
        own = [r for r in full["rows"] if r["scene"] == name and r["method"] in allowed]
        if not own:
            continue
        cands = [{"key": auto_model.setting_key(r["method"], r["params"]), "error": r["error"],
                  "seconds": r["seconds"]} for r in own]
        keys = {c["key"] for c in cands}
        f = features_by_scene[name]
        preds = [p for p in auto_model.predict(m, f, own[0]["pixels"], own[0]["lights"], allowed)
                 if p.key in keys]
        if not preds:
            continue
        gap = (full.get("scene_gaps") or {}).get(name, {}).get("gap")
        for budget in budgets or validation.budgets_for(gap):
            pick, met = auto.select(preds, budget, safety)
            probed = 0.0
            if probe and met:
                short = probe_shortlist(preds, budget, safety, probe.get("ratio", 3.0), probe.get("seconds", 2.0))
                measured = {}
                for p in short:
                    fr = (frames or {}).get(row_key(name, p.method, p.params))
                    measured[id(p)] = fr[0] if fr else next(c["seconds"] for c in cands if c["key"] == p.key)
                    probed += measured[id(p)]
                if short:
                    pick = min(short, key=lambda p: measured[id(p)])
            v = validation.verdict(cands, pick.key, met, budget)
            v.update(variant=name, predicted_error=pick.error, predicted_seconds=pick.seconds, probe_seconds=probed)
            cases.append(v)
    return {"safety": safety, "scene_seconds": scene_seconds, "probe": probe, "cases": cases,
            "summary": validation.summary(cases)}


def variant_rows(entry: dict, features, references: dict, combine: str | None = None) -> tuple[list, dict | None]:
    """A measured held-out variant (an ``auto-validate`` run's entry) as training data: its
    measured candidates as model rows and its measured gap as a scene gap. ``features``:
    the variant's SceneFeatures; ``references``: method -> the reference its benchmark rows
    are scored against. The run measured errors against the full solution only, so a
    single-scattering row's own error is the model's own relation inverted,
    e_own = (e - gap) / (1 - gap) (at least 1e-3). ``combine``: the model's gap combination
    (its scene gap calibrates the medium's part, auto_model.scene_gap)."""
    gap = entry.get("ms_gap")
    vec = auto_model.feature_vector(features)
    rows = []
    for c in entry["candidates"]:
        if c.get("error") is None:
            continue
        ref = references.get(c["method"])
        own = None
        if ref == auto_model.SINGLE and gap is not None and 0 < gap < 1:
            own = max(1e-3, (c["error"] - gap) / (1 - gap))
        rows.append({"method": c["method"], "params": c["params"], "scene": entry["name"], "features": vec,
                     "seconds": float(c["seconds"]), "pixels": int(entry["width"]) * int(entry["height"]),
                     "lights": max(1, features.lights), "error": float(c["error"]),
                     "measured_error": float(c.get("measured", c["error"])), "scene_seconds": 0.0,
                     "own_reference": ref, "own_error": own, "device": c.get("device")})
    return rows, auto_model.scene_gap(features, gap, combine)


def with_variants(model: dict, data: dict, leave_out: str | None = None) -> dict:
    """``model`` with other held-out variants' rows and gaps added (``data``: name ->
    variant_rows(...)), all but ``leave_out``: to ask whether measured variants, used as
    training, would have helped on a variant they do not include."""
    import copy

    m = copy.deepcopy(model)
    for name, (rows, gap) in data.items():
        if name == leave_out:
            continue
        m["rows"] += rows
        if gap is not None:
            m.setdefault("scene_gaps", {})[name] = gap
    return m
