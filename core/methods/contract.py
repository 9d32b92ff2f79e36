"""The method contract: typed parameters (``Param``), one method (``MethodSpec``), its
result (``RenderResult``) and its stability cases. The registry is ``core/methods/__init__``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..numerics.marching import Progress


@dataclass
class RenderResult:
    """A rendered image and how it was made.

    image: float32 (height, width, 4), scene-linear RGB radiance W/(m^2 sr) (background
    included) and alpha = 1 - T, the opacity of the camera ray (mean over channels).
    one_time: costs paid once per prepared state or per process, not per frame
    (``prepare_seconds``, ``shaders_compiled``, table builds ...), and whether the state
    was reused (``state_reused``).
    """

    image: np.ndarray
    method: str
    device: str = "cpu"
    seconds: float = 0.0
    params: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    one_time: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"method": self.method, "device": self.device, "seconds": round(self.seconds, 6),
                "params": self.params, "warnings": self.warnings, "one_time": self.one_time,
                **{k: v for k, v in self.info.items() if not isinstance(v, np.ndarray)}}


@dataclass(frozen=True)
class StabilityCase:
    """One point of a stability sweep.

    label: what is varied, e.g. "steps=1" or "T_sv=20, gamma=170deg".
    scene: the Scene to render (None for sky methods).
    params: method parameters for this point.
    inside_range: whether the method claims to be valid here (its check() should agree).
    """

    label: str
    scene: Any
    params: dict
    inside_range: bool = True


_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


@dataclass(frozen=True)
class Param:
    """One typed method parameter: the CLI help, the validation, the Blender property and
    the panel's row are all generated from it.

    name: identifier (``--param name=value``; the property's name).
    default: its value when not given; its Python type (bool, int, float, str) is the
        parameter's type.
    doc: one line for the help and the tooltip.
    unit: SI unit of the value ("m", "1/m", "rad", ...; "" when dimensionless). Angles are
        radians in code; the CLI takes them in degrees with a "deg" suffix too.
    min, max: inclusive range of numbers (None: unbounded).
    choices: the allowed strings, in order of increasing cost where they have one.
    cost: +1 when a larger value (or a later choice) costs more time, -1 when a smaller
        one does (a tolerance), 0 when it does not order cost (a seed, an offset mode).
    """

    name: str
    default: Any
    doc: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    choices: tuple = ()
    cost: int = 0

    @property
    def type(self) -> type:
        return type(self.default)

    def describe_range(self) -> str:
        if self.choices:
            return "one of " + ", ".join(map(str, self.choices))
        if self.type is bool:
            return "true or false"
        def fmt(v):
            return str(int(v)) if self.type is int else f"{v:g}"

        lo = "-inf" if self.min is None else fmt(self.min)
        hi = "inf" if self.max is None else fmt(self.max)
        return f"{self.type.__name__} in [{lo}, {hi}]" + (f" {self.unit}" if self.unit else "")

    def help(self) -> str:
        default = f"{math.degrees(self.default):g} deg" if self.unit == "rad" else f"{self.default!r}"
        return f"{self.doc} ({self.describe_range()}; default {default})"

    def coerce(self, value, method: str = ""):
        """``value`` (possibly a command-line string) as this parameter's type, checked
        against its range or choices; InputError naming the parameter otherwise."""
        what = f"{method}.{self.name}" if method else self.name
        t = self.type
        try:
            if t is bool:
                if isinstance(value, str):
                    if value.lower() not in _TRUE + _FALSE:
                        raise ValueError
                    value = value.lower() in _TRUE
                elif not isinstance(value, (bool, np.bool_, int, np.integer)) or int(value) not in (0, 1):
                    raise ValueError
                value = bool(value)
            elif t is int:
                if isinstance(value, (bool, np.bool_)):
                    raise ValueError
                if isinstance(value, (float, np.floating)) and not float(value).is_integer():
                    raise ValueError
                value = int(value)
            elif t is float:
                if isinstance(value, str) and self.unit == "rad" and value.strip().lower().endswith("deg"):
                    value = math.radians(float(value.strip()[:-3]))
                value = float(value)
                if not math.isfinite(value):
                    raise ValueError
            else:
                value = str(value)
        except (TypeError, ValueError):
            raise InputError(f"{what} takes {self.describe_range()}, got '{value}'") from None
        if self.choices and value not in self.choices:
            raise InputError(f"{what} takes {self.describe_range()}, got '{value}'")
        if t in (int, float) and ((self.min is not None and value < self.min)
                                  or (self.max is not None and value > self.max)):
            raise InputError(f"{what} takes {self.describe_range()}, got {value:g}")
        return value


#: What a method computes (MethodSpec.role).
ROLES = ("emission", "single", "multiple", "sky", "choice")

#: scene features a method declares it renders (MethodSpec.models), with what is left out
#: when it does not
SCENE_FEATURES = {
    "emission": "the media's emission",
    "phase_functions": "phase functions other than Henyey-Greenstein (HG with their mean cosine is used)",
    "environment": "the environment image behind the medium (black is drawn there)",
}


def scene_features_used(scene) -> list[str]:
    """Which SCENE_FEATURES ``scene`` has."""
    from ..numerics.phase import HenyeyGreenstein

    out = []
    if any(m.emits for m in scene.media):
        out.append("emission")
    if any(not isinstance(m.phase, HenyeyGreenstein) for m in scene.media):
        out.append("phase_functions")
    if getattr(scene, "environment", None) is not None:
        out.append("environment")
    return out


def unmodelled_features(spec, scene) -> list[str]:
    """One warning per scene feature ``spec`` does not render."""
    return [f"{spec.name} leaves out {SCENE_FEATURES[f]}" for f in scene_features_used(scene) if f not in spec.models]


@dataclass(frozen=True)
class MethodSpec:
    """One rendering method.

    render: numpy implementation, (scene, params, progress=None, state=None) -> image
        (H, W, 4) or (image, info dict). ``state`` is what ``prepare`` returned.
    parameters: the typed parameters (``Param``), in the order the UI lists them.
    check: (scene, params) -> list of warnings; raises MethodRangeError when the method is
        outside its valid regime (the pipeline then runs ``fallback`` if there is one).
    role: what it computes: "emission" (emission-absorption), "single" or "multiple"
        scattering, or "sky" (kind "sky").
    is_reference: ground truth (its benchmark rows measure its own convergence; it is not
        a candidate for the demo gallery or ``auto``).
    stochastic: its images carry Monte Carlo noise (two seeds give its noise floor).
    previewable: a warm frame at viewport size (160x90) well under a second on the GPU, so
        the viewport preview offers it (needs a GPU implementation; one with ``dispatch``
        draws without a readback).
    reference: name of the method whose image is this method's ground truth.
    reference_params: parameters that reference runs with when it measures this method
        inside the method's range (analytic: the referee's surface_scattering).
    quality_params: for a reference, the parameters it runs with per quality
        ("standard", "quick") when it serves as another method's ground truth.
    fallback: the method run instead when ``check`` raises MethodRangeError.
    needs_lights: refuse a scene without lights.
    kind: "image" (scene -> (H, W, 4) image) or "sky" (scene None, params -> equirect sky).
    sweep: quality settings (param dicts, cheapest first) the benchmark runs.
    stability: () -> list of StabilityCase, the points where the method is known to break.
    prepare: (scene, params, progress=None) -> (state, info), the per-scene work a frame
        reuses (tables, grids, maps) and what it cost; cached by the pipeline by the
        scene's content (not the camera) and the parameters named in ``state_params``.
    state_params: the parameters ``prepare`` reads.
    gpu_tolerance: the relative RMSE within which the GPU family must match the numpy
        core (conformance test).
    models: the scene features beyond sun/point/spot lights and HG media that the method
        renders (a subset of SCENE_FEATURES: "emission", "phase_functions" other than HG,
        "environment" seen behind the medium); the pipeline warns when a scene has one the
        method leaves out (unmodelled_features), so nothing is dropped silently.
    choose: for a method that picks another (``auto``, role "choice"): (scene, params) ->
        a choice with ``method``, ``params`` and ``info()``; the pipeline renders the chosen
        method and reports the choice.
    """

    name: str
    summary: str
    render: Callable[..., Any]
    parameters: tuple[Param, ...] = ()
    check: Callable[..., list] | None = None
    role: str = "single"
    is_reference: bool = False
    stochastic: bool = False
    previewable: bool = False
    reference: str | None = None
    reference_params: dict = field(default_factory=dict)
    quality_params: dict = field(default_factory=dict)
    fallback: str | None = None
    needs_lights: bool = False
    kind: str = "image"
    sweep: tuple = ()
    stability: Callable[[], list] | None = None
    prepare: Callable[..., Any] | None = None
    state_params: tuple[str, ...] = ()
    gpu_tolerance: float = 1e-3
    choose: Callable[..., Any] | None = None
    models: tuple[str, ...] = ()

    def __post_init__(self):
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise ValueError(f"method '{self.name}' declares a parameter twice: {names}")
        if self.role not in ROLES:
            raise ValueError(f"method '{self.name}': role must be one of {ROLES}, got '{self.role}'")
        if set(self.models) - set(SCENE_FEATURES):
            raise ValueError(f"method '{self.name}': models {sorted(set(self.models) - set(SCENE_FEATURES))} "
                             f"are not among {SCENE_FEATURES}")
        unknown = set(self.state_params) - set(names)
        if unknown:
            raise ValueError(f"method '{self.name}': state_params {sorted(unknown)} are not parameters")

    @property
    def defaults(self) -> dict:
        return {p.name: p.default for p in self.parameters}

    def parameter(self, name: str) -> Param:
        for p in self.parameters:
            if p.name == name:
                return p
        raise InputError(f"method '{self.name}' has no parameter '{name}' "
                         f"(it has: {', '.join(p.name for p in self.parameters) or 'none'})")

    def params(self, overrides: dict | None = None) -> dict:
        """Defaults updated by the non-None overrides, each coerced and range-checked;
        unknown names are refused."""
        p = self.defaults
        for k, v in (overrides or {}).items():
            if v is None:
                continue
            p[k] = self.parameter(k).coerce(v, self.name)
        return p

    def shared_params(self, params: dict | None) -> dict:
        """The entries of ``params`` this method also takes (for a fallback)."""
        own = {p.name for p in self.parameters}
        return {k: v for k, v in (params or {}).items() if k in own}


def split_output(out) -> tuple[np.ndarray, dict]:
    """A render function's (image, info) from either form it may return."""
    image, info = out if isinstance(out, tuple) else (out, {})
    return np.ascontiguousarray(image, dtype=np.float32), dict(info)


def run_numpy(spec: MethodSpec, scene, params: dict, progress: Progress | None = None, state=None):
    """Run a method's numpy implementation; returns (image float32, info dict)."""
    if spec.prepare is not None:
        if state is None:
            state = spec.prepare(scene, params, progress)[0]
        return split_output(spec.render(scene, params, progress, state))
    return split_output(spec.render(scene, params, progress))
