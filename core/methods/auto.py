"""``auto``: the cheapest method and settings predicted to meet an error budget.

The budget is a relative RMSE against the full solution (the path tracer ``reference``,
all orders of scattering), so a single-scattering method is only chosen where the orders
it leaves out cost less than the budget. For a scene, ``choose``:

1. measures its features (core/analysis/scene_features.py);
2. predicts, for every rendering method and quality setting with benchmark rows in the
   fitted model (core/analysis/auto_model.py), its error and frame time at this view size;
3. with ``gap_probe`` on (the default) measures the gap, what single scattering leaves out,
   on the scene at most 32 px wide by a short path trace, instead of predicting it
   (core/analysis/gap_probe.py); with ``probe`` on too and a renderer from the caller (the
   pipeline's GPU families, or the numpy cores), measures the candidates that could be
   picked against that trace, combined with their predictions (core/analysis/truth_probe.py);
   with ``probe`` alone, the single-scattering candidates' own errors (own_probe.py);
4. keeps the candidates inside their own valid range (their ``check``) whose predicted
   error is within the model's margin (``safety`` in the model, 1.0 in version 4; ``SAFETY``
   for a model without one) x budget, and picks the fastest; when none is predicted to
   meet the budget it picks the most accurate (the fastest of those within 2% of the best
   error) and says that the budget is not met.

The pipeline then renders the chosen method (GPU or numpy, with its own fallbacks), and
reports ``chosen``, ``predicted`` and ``why``. ``candidates`` is the set it chooses from,
which the held-out validation (commands/auto_validate.py, core/analysis/validation.py)
brute-forces. Not yet: simplifications of the medium (coarser grids, homogeneous stand-ins)
as candidates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputError, MethodRangeError
from .contract import MethodSpec, Param, StabilityCase, run_numpy

#: a candidate must be predicted within this fraction of the budget, for a model that does not
#: carry its own ``safety`` (versions before 4; version 4 chose 1.0 by leave-one-scene-out)
SAFETY = 0.8

BUDGET = Param("budget", 0.05, "relative RMSE against the full solution (reference, all orders) the image may have",
               min=1e-4, max=1.0, unit="1", cost=-1)
PROBE = Param("probe", True, "measure candidates on the scene (at most 32 px wide, a few seconds once per scene): "
              "against the gap probe's trace with gap_probe on, else the single-scattering ones' own errors")
GAP_PROBE = Param("gap_probe", True, "measure what single scattering leaves out on the scene with a short path "
                  "trace (at most 32 px wide, about a second once per scene) instead of predicting it")


@dataclass(frozen=True)
class Choice:
    method: str
    params: dict
    predicted_error: float
    predicted_seconds: float
    met: bool
    why: str
    rejected: list = field(default_factory=list)
    probe: dict | None = None  # truth_probe.TruthProbe (or own_probe.Probe) .to_json() when candidates were measured
    gap: dict | None = None  # gap_probe.GapProbe.to_json() when the gap was measured

    def info(self) -> dict:
        """What a render reports: chosen, predicted, why (and the probe and the measured gap,
        when there were)."""
        out = {"chosen": {"method": self.method, "params": self.params},
               "predicted": {"error": self.predicted_error, "seconds": self.predicted_seconds,
                             "budget_met": self.met},
               "why": self.why}
        if self.probe is not None:
            out["probe"] = self.probe
        if self.gap is not None:
            out["gap"] = self.gap
        return out


def _in_range(spec, scene, params) -> bool:
    if spec.check is None:
        return True
    try:
        spec.check(scene, spec.params(params))
        return True
    except (MethodRangeError, InputError):
        return False


_CHOICES: dict = {}  # (scene fingerprint, budget) -> Choice, the last few


def candidate_methods() -> set:
    """The methods auto may choose: the rendering image methods (not the references, not auto)."""
    from . import all_methods

    return {n for n, s in all_methods().items() if s.kind == "image" and not s.is_reference and s.choose is None}


def candidates(scene, model: dict, features=None, gap: float | None = None) -> list:
    """auto_model.Prediction per candidate (method, setting) of ``model`` that takes ``scene``
    (its check passes): what auto chooses among, and what the validation brute-forces;
    ``gap``: the scene's measured gap (gap_probe.py), else the model predicts it."""
    from ..analysis import auto_model
    from ..analysis.scene_features import analyse
    from . import all_methods

    registry = all_methods()
    features = analyse(scene) if features is None else features
    preds = auto_model.predict(model, features, scene.camera.width * scene.camera.height, len(scene.lights),
                               candidate_methods(), gap=gap)
    return [p for p in preds if _in_range(registry[p.method], scene, p.params)]


def feasible(preds: list, budget: float, safety: float = SAFETY) -> list:
    """The predictions within ``safety`` x budget, fastest first."""
    return sorted((p for p in preds if p.error <= safety * budget), key=lambda p: p.seconds)


def select(preds: list, budget: float, safety: float = SAFETY):
    """(the Prediction to render, budget met?): the fastest predicted within ``safety`` x
    budget; when none is, the most accurate (among those within 2% of its error, the same
    error measured, the fastest)."""
    ok = feasible(preds, budget, safety)
    if ok:
        return ok[0], True
    best = min(p.error for p in preds)
    return min((p for p in preds if p.error <= 1.02 * best), key=lambda p: p.seconds), False


_PROBES: dict = {}  # (scene fingerprint, model id) -> own_probe.Probe, the last few
#: rounds of probe and select: a pick whose probed error is over the budget moves to a slower
#: candidate, whose faster single-scattering peers are then probed too
PROBE_ROUNDS = 4


def _remember(cache: dict, key, value, most: int = 16):
    """``cache[key] = value``, the oldest entry dropped once it holds ``most``; returns value."""
    if key not in cache and len(cache) >= most:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


def probed(scene, preds: list, budget: float, safety: float, render, model_key, truth=None) -> tuple:
    """(predictions with measured errors, the probe): the candidates predicted no slower than
    the current pick are measured on the scene (``render`` the caller's renderer), the pick
    made again, until no faster unmeasured one is left (PROBE_ROUNDS at most). With ``truth``
    (the gap probe's trace, gap_probe.GapProbe) every candidate against all orders
    (truth_probe.measure), else the single-scattering ones' own errors (own_probe.measure).
    The probe is kept per scene, so every budget shares it."""
    from ..analysis import own_probe, truth_probe

    if truth is not None:
        fp = (scene.fingerprint(), model_key, "truth")
        probe = _PROBES.get(fp) or truth_probe.TruthProbe()

        def eligible(p):
            return True

        def step(todo, probe):
            return truth_probe.measure(scene, todo, render, truth, probe)
    else:
        fp = (scene.fingerprint(), model_key)
        probe = _PROBES.get(fp) or own_probe.Probe()
        proxy = own_probe.proxy_of(preds)

        def eligible(p):
            return p.own is not None and proxy is not None

        def step(todo, probe):
            return own_probe.measure(scene, todo, render, probe, proxy)
    cur = probe.apply(preds)
    for _ in range(PROBE_ROUNDS):
        pick, _ = select(cur, budget, safety)
        todo = [p for p in cur if eligible(p) and not p.measured and p.key not in probe.skipped
                and p.seconds <= pick.seconds]
        if not todo:
            break
        probe = step(todo, probe)
        cur = probe.apply(preds)
        if truth is None and probe.proxy is None:  # the own errors' proxy did not render: nothing to measure against
            break
    return cur, _remember(_PROBES, fp, probe)


_GAPS: dict = {}  # scene fingerprint -> gap_probe.GapProbe, the last few


def measured_gap(scene, model: dict, features):
    """The scene's gap_probe.GapProbe (kept per scene, so every budget shares it), or None when
    the model carries no gap (no single-scattering rows) to measure it for."""
    from ..analysis import auto_model, gap_probe

    predicted = auto_model.predicted_gap(model, features)
    if predicted is None:
        return None
    fp = scene.fingerprint()
    return _GAPS[fp] if fp in _GAPS else _remember(_GAPS, fp, gap_probe.measure(scene, predicted=predicted))


def _choose(scene, budget: float, model: dict | None = None, render=None, gap_on: bool = False) -> Choice:
    from ..analysis import auto_model
    from ..analysis.scene_features import analyse

    model_key = str(auto_model.MODEL_PATH) if model is None else id(model)
    model = auto_model.load() if model is None else model
    if model is None or not model["rows"]:
        raise InputError("auto has no fitted model (core/analysis/auto_model.json); run cli.py auto-fit BENCH.json")
    features = analyse(scene)
    gap = measured_gap(scene, model, features) if gap_on else None
    preds = candidates(scene, model, features, None if gap is None else gap.gap)
    if not preds:
        raise InputError("auto: no method with benchmark rows takes this scene")
    safety = float(model.get("safety", SAFETY))
    probe = None
    if render is not None:
        traced = gap if gap is not None and gap.single is not None else None  # None: nothing scatters
        preds, probe = probed(scene, preds, budget, safety, render, model_key, traced)
    pick, met = select(preds, budget, safety)
    faster = sorted((p for p in preds if p.seconds < pick.seconds), key=lambda p: p.seconds)[:3]
    best_other = {}
    for p in sorted(preds, key=lambda p: p.seconds):
        if p.method != pick.method:
            best_other.setdefault(p.method, p)
    rejected = [f"{p.method} {p.params} ({100 * p.error:.2g}%, {p.seconds:.3g} s)" for p in faster]
    params = ", ".join(f"{k}={v}" for k, v in pick.params.items())
    why = (f"{features.describe()}. "
           + (f"{gap.describe()}. " if gap is not None else "")
           + (f"{probe.describe()}. " if probe is not None else "")
           + f"Chose {pick.method}{f' ({params})' if params else ''}: "
           f"{('measured on the scene and predicted, combined: ' if gap is not None else 'own error measured, ') if pick.measured else ''}predicted "
           f"{100 * pick.error:.2g}% from the full solution in {pick.seconds:.3g} s "
           f"(nearest training scene {pick.nearest}, feature distance {pick.distance:.2g})"
           + ("" if met else f"; no candidate is predicted within the {100 * budget:.2g}% budget: this is the closest")
           + (f". Faster but predicted over {100 * safety * budget:.2g}%: " + "; ".join(rejected) if rejected else "")
           + ". Other methods at their fastest: "
           + "; ".join(f"{p.method} {100 * p.error:.2g}% in {p.seconds:.3g} s" for p in best_other.values()))
    return Choice(pick.method, pick.params, pick.error, pick.seconds, met, why, rejected,
                  None if probe is None else probe.to_json(), None if gap is None else gap.to_json())


def choose(scene, params: dict, model: dict | None = None, render=None) -> Choice:
    """The Choice for ``scene`` under ``params['budget']`` (cached per scene and budget);
    ``model``: another fitted model than core/analysis/auto_model.json (not cached).
    ``render(scene, method, params) -> (image, device) or None``: the caller's renderer, with
    which the single-scattering candidates' own errors are measured on the scene when
    ``params['probe']`` is on (own_probe.py); without one, every error is predicted."""
    budget = float(params["budget"])
    probe_on = bool(params.get("probe", PROBE.default))
    gap_on = bool(params.get("gap_probe", GAP_PROBE.default))
    render = render if probe_on else None
    if model is not None:
        return _choose(scene, budget, model, render, gap_on)
    key = (scene.fingerprint(), budget, render is not None, gap_on)
    if render is None and probe_on and (key[0], budget, True, gap_on) in _CHOICES:
        return _CHOICES[(key[0], budget, True, gap_on)]  # check() after the pipeline's probed choice: the same one
    if key not in _CHOICES:
        _remember(_CHOICES, key, _choose(scene, budget, None, render, gap_on))
    return _CHOICES[key]


def check(scene, params) -> list[str]:
    """A budget no candidate is predicted to meet is said (the closest is rendered)."""
    c = choose(scene, params)
    if c.met:
        return []
    return [(f"auto: no method is predicted within the {100 * float(params['budget']):.2g}% budget against all "
             f"orders; rendering the closest, {c.method}, predicted {100 * c.predicted_error:.2g}%")]


def _stability() -> list:
    """A budget the fitted model meets (inside) and one nothing meets (outside: warned)."""
    from ..model import builtin_scenes

    return [StabilityCase("fog_point, budget 20%", builtin_scenes.build("fog_point", 16), {"budget": 0.2}, True),
            StabilityCase("cloud, budget 1%", builtin_scenes.build("cloud", 16), {"budget": 0.01}, False)]


def render(scene, params, progress=None):
    """numpy: the chosen method's numpy core (the pipeline resolves auto itself, so that the
    chosen method's GPU family runs there)."""
    from . import get

    c = choose(scene, params, render=numpy_probe_render)
    image, info = run_numpy(get(c.method), scene, get(c.method).params(c.params), progress)
    return image, {**info, **c.info()}


def numpy_probe_render(scene, method: str, params: dict):
    """The probe's renderer on the numpy cores (the pipeline passes its own: the GPU family)."""
    from . import get

    spec = get(method)
    return run_numpy(spec, scene, spec.params(params))[0], "cpu"


METHOD = MethodSpec(
    name="auto",
    summary="the cheapest method and settings predicted to meet a relative RMSE budget against all orders",
    render=render,
    parameters=(BUDGET, PROBE, GAP_PROBE),
    check=check,
    role="choice",
    reference="reference",
    choose=choose,
    stability=_stability,
)
