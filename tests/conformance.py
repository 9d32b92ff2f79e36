"""What every registered method must satisfy (the method contract, core/methods/contract.py), as
plain functions: tests/test_conformance.py runs them over the registry, and
tests/test_toy_method.py over a method written as a new one would be.

Each check takes a MethodSpec and raises AssertionError with what is wrong."""

from __future__ import annotations

import numpy as np
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError, MethodRangeError

#: camera size the conformance renders use (small: they run for every method)
SIZE = 16


def check_schema(spec) -> None:
    """Typed, documented parameters whose defaults are inside their own range."""
    assert spec.summary, spec.name
    assert spec.kind in ("image", "sky"), spec.kind
    assert (spec.role == "sky") == (spec.kind == "sky"), (spec.name, spec.role, spec.kind)
    for p in spec.parameters:
        assert p.doc and p.name.isidentifier(), (spec.name, p.name)
        assert p.type in (bool, int, float, str), (spec.name, p.name, p.type)
        assert p.coerce(p.default, spec.name) == p.default, (spec.name, p.name)
        assert p.cost in (-1, 0, 1), (spec.name, p.name)


def _cli_text(p, value) -> str:
    if p.type is float:
        return repr(float(value))
    return str(value).lower() if p.type is bool else str(value)


def other_value(p):
    """A valid value of ``p`` other than its default (None when there is none)."""
    if p.type is bool:
        return not p.default
    if p.choices:
        return next((c for c in p.choices if c != p.default), None)
    if p.type is int:
        for v in (p.default + 1, p.default - 1):
            if (p.min is None or v >= p.min) and (p.max is None or v <= p.max):
                return v
        return None
    if p.type is float:
        for v in (p.default * 0.5, p.default + 0.25, p.default - 0.25):
            if v != p.default and (p.min is None or v >= p.min) and (p.max is None or v <= p.max):
                return v
        return None
    return p.default + "x"


def check_cli_round_trip(spec) -> None:
    """Every parameter written as its command-line text comes back as the same value, as
    ``--param name=value`` and, for image methods, as ``cli.py render`` options listed in
    ``render --method NAME --help``."""
    from participating_media.commands import build_parser
    from participating_media.commands.render import method_params

    for p in spec.parameters:
        for v in (p.default, other_value(p)):
            if v is not None:
                assert spec.params({p.name: _cli_text(p, v)})[p.name] == v, (spec.name, p.name, v)
    if spec.kind != "image":
        return
    argv = ["render", "--scene", "smoke", "--method", spec.name, "--out", "x.exr"]
    parser = build_parser(argv)
    text = parser.commands["render"].format_help()
    changed = {p.name: other_value(p) for p in spec.parameters if other_value(p) is not None}
    extra = []
    for name, v in changed.items():
        flag = "--" + name.replace("_", "-")
        assert flag in text, (spec.name, flag)
        extra += [flag, _cli_text(spec.parameter(name), v)]
    args = parser.parse_args(argv + extra)
    assert spec.params(method_params(args, spec)) == {**spec.defaults, **changed}, spec.name


def check_property_round_trip(spec, bl_scene) -> None:
    """Every parameter set in the scene's panel group comes back from panel_params."""
    from participating_media.operators.properties import panel_params, set_panel_params

    if spec.kind != "image":
        return
    assert panel_params(bl_scene, spec.name) == spec.defaults, spec.name
    changed = {p.name: other_value(p) for p in spec.parameters if other_value(p) is not None}
    set_panel_params(bl_scene, spec.name, changed)
    got = panel_params(bl_scene, spec.name)
    for k, v in changed.items():
        want = float(str(np.float32(v))) if spec.parameter(k).type is float else v  # Blender's float32
        assert got[k] == want, (spec.name, k, got[k], v)
    set_panel_params(bl_scene, spec.name, spec.defaults)


def check_links(spec) -> None:
    """Its reference and fallback exist and are of its kind; a reference's quality
    settings are valid parameters of it; state_params are parameters."""
    registry = methods.all_methods()
    for other in (spec.reference, spec.fallback):
        if other is not None:
            assert other in registry, (spec.name, other)
            assert registry[other].kind == spec.kind, (spec.name, other)
    if spec.reference:
        assert registry[spec.reference].is_reference or spec.reference == spec.name, (spec.name, spec.reference)
    for qp in spec.quality_params.values():
        spec.params(qp)  # raises on an unknown or out-of-range parameter
    if spec.kind == "image" and not spec.is_reference:
        assert methods.reference_of(spec) is not None, f"{spec.name} has no reference to be measured against"


def _costs(spec, point: dict) -> list:
    full = spec.params(point)
    out = []
    for p in spec.parameters:
        if p.cost == 0:
            continue
        v = full[p.name]
        key = p.choices.index(v) if p.choices else v
        out.append(p.cost * float(key))
    return out


def check_sweep_ordered(spec) -> None:
    """The benchmark sweep is valid and cheapest first: every later point is no cheaper in
    any cost-ordered parameter, and costlier in at least one."""
    for point in spec.sweep:
        spec.params(point)
    for a, b in zip(spec.sweep, spec.sweep[1:]):
        ca, cb = _costs(spec, a), _costs(spec, b)
        assert all(y >= x for x, y in zip(ca, cb)) and ca != cb, (spec.name, a, b)


def check_stability_claims(spec) -> list:
    """Each stability case's inside_range agrees with check(): a case inside the range
    raises nothing and gives no warning; one outside gets a warning, a MethodRangeError or
    a refusal (InputError). Returns the cases."""
    cases = spec.stability() if spec.stability else []
    for case in cases:
        try:
            p = spec.params(case.params)
            warnings = list(spec.check(case.scene, p)) if spec.check else []
            flagged = bool(warnings)
        except (MethodRangeError, InputError):
            flagged = True
        assert flagged != case.inside_range, (spec.name, case.label, case.inside_range)
    return cases


def small(case):
    """The case's scene at most SIZE pixels wide (sky cases: their own size)."""
    if case.scene is None:
        return None
    cam = case.scene.camera
    w = min(cam.width, SIZE)
    return case.scene.with_resolution(w, max(1, round(cam.height * w / cam.width)))


def first_claimed_case(spec):
    cases = spec.stability() if spec.stability else []
    return next((c for c in cases if c.inside_range), None)


def check_renders_finite(spec, case, device: str = "cpu") -> object:
    """The case renders through the pipeline to finite, non-negative pixels, and the raw
    output needed no repair where the method claims the case."""
    from participating_media.operators import pipeline

    raw: list = []
    result = pipeline.render(small(case), spec.name, device, case.params, raw_out=raw)
    assert np.isfinite(result.image).all() and (result.image >= 0).all(), (spec.name, case.label)
    if case.inside_range:
        assert np.isfinite(raw[-1]).all() and (raw[-1] >= 0).all(), (spec.name, case.label)
    return result


def check_gpu_matches_numpy(spec, case) -> float:
    """On a case it claims, the GPU family (device asserted) matches the numpy core within
    the method's gpu_tolerance. Returns the relative RMSE."""
    from participating_media.operators import pipeline

    scene = small(case)
    cpu = pipeline.render(scene, spec.name, "cpu", case.params)
    gpu = pipeline.render(scene, spec.name, "gpu", case.params)
    assert cpu.device == "cpu" and gpu.device == "gpu", (spec.name, gpu.warnings)
    mask = cpu.image[..., 3] > 1e-4 if spec.kind == "image" else None
    if mask is not None and mask.sum() < 10:
        mask = None
    err = rel_rmse(gpu.image, cpu.image, mask)
    assert err <= spec.gpu_tolerance, (spec.name, case.label, err)
    return err


def check_second_render_is_free(spec, case) -> None:
    """A second GPU render of the unchanged case compiles no shader and uploads no texture
    (gpu_shaders/runtime.py: shader cache, content-addressed texture cache; the pipeline's
    prepared-state cache)."""
    from participating_media.gpu_shaders import runtime
    from participating_media.operators import pipeline

    scene = small(case)
    first = pipeline.render(scene, spec.name, "gpu", case.params)
    assert first.device == "gpu", (spec.name, first.warnings)
    shaders, uploads = runtime.compiled_shader_count(), runtime.UPLOADS.uploads
    again = pipeline.render(scene, spec.name, "gpu", case.params)
    assert again.device == "gpu"
    assert runtime.compiled_shader_count() == shaders, (spec.name, "compiled a shader again")
    assert runtime.UPLOADS.uploads == uploads, (spec.name, runtime.UPLOADS.uploads - uploads, "textures uploaded again")
