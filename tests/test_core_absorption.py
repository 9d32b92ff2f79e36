"""absorption in numpy against closed forms, and the GPU path against numpy."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.model.media import BoxDensity, Medium
from participating_media.core.model.scene import Scene


def slab_scene(sigma_t=(0.5, 1.0, 2.0), depth=1.5):
    med = Medium(BoxDensity((-5, -5, 0), (5, 5, depth)), sigma_s=np.asarray(sigma_t) * 0.5,
                 sigma_a=np.asarray(sigma_t) * 0.5)
    cam = Camera.look_at((0, 0, 10), (0, 0, 0), np.radians(5), 8, 8, up=(0, 1, 0))
    return Scene(cam, (), (med,))


def test_homogeneous_slab_matches_beer_lambert():
    scene = slab_scene()
    img, _ = methods.run_numpy(methods.get("absorption"), scene, {"steps": 16})
    _, d = scene.camera.rays()
    path = 1.5 / np.abs(d[..., 2])  # each ray crosses the slab obliquely
    expected = 1.0 - np.exp(-path[..., None] * np.array([0.5, 1.0, 2.0]))
    np.testing.assert_allclose(img[..., :3], expected, rtol=1e-5)
    np.testing.assert_allclose(img[..., 3], 1 - np.exp(-path[..., None] * [0.5, 1.0, 2.0]).mean(-1), rtol=1e-5)


def test_reference_converges_and_reports_its_error():
    scene = builtin_scenes.build("smoke", 24, 24)
    ref, info = methods.run_numpy(methods.get("absorption_reference"), scene, methods.get("absorption_reference").params())
    coarse, _ = methods.run_numpy(methods.get("absorption"), scene, {"steps": 8})
    fine, _ = methods.run_numpy(methods.get("absorption"), scene, {"steps": 256})
    err = [np.abs(x - ref).max() for x in (coarse, fine)]
    assert err[1] < err[0]
    assert err[1] < 2e-3
    assert 0 < info["error_estimate"] < 1e-4


def test_gpu_matches_numpy_on_every_builtin_scene(gpu):
    from participating_media.operators import pipeline

    for name in builtin_scenes.BUILTIN:
        scene = builtin_scenes.build(name, 64, 48)
        cpu = pipeline.render(scene, "absorption", "cpu")
        gpu_result = pipeline.render(scene, "absorption", "gpu")
        assert gpu_result.device == "gpu" and cpu.device == "cpu"
        mask = cpu.image[..., 3] > 1e-4
        assert mask.sum() > 100, name
        assert rel_rmse(gpu_result.image, cpu.image, mask) < 1e-3, name


def test_cpu_fallback_says_why(monkeypatch):
    from participating_media.gpu_shaders import runtime
    from participating_media.operators import pipeline

    monkeypatch.setattr(runtime, "_status", runtime.GPUStatus(False, reason="test: no GPU"))
    result = pipeline.render(builtin_scenes.build("smoke", 16, 16), "absorption", "auto")
    assert result.device == "cpu"
    assert any("test: no GPU" in w for w in result.warnings)
    with pytest.raises(pipeline.DeviceError, match="absorption cannot run on the GPU: no GPU: test: no GPU"):
        pipeline.render(builtin_scenes.build("smoke", 16, 16), "absorption", "gpu")


def test_unknown_method_and_bad_params_are_refused():
    from participating_media.core.errors import InputError

    with pytest.raises(InputError, match="unknown method"):
        methods.get("nope")
    with pytest.raises(InputError, match="no parameter"):
        methods.get("absorption").params({"bogus": 1})
    with pytest.raises(InputError, match=r"absorption.steps takes int in \[1, 1000000\], got 'many'"):
        methods.get("absorption").params({"steps": "many"})
    with pytest.raises(InputError, match=r"absorption.steps takes int in \[1, 1000000\], got 0"):
        methods.get("absorption").params({"steps": 0})


def test_grid_too_big_for_the_gpu_renders_its_coarser_level_and_says_so(gpu, monkeypatch):
    from participating_media.gpu_shaders import runtime
    from participating_media.operators import pipeline

    monkeypatch.setattr(runtime, "MAX_TEXTURE_3D_VOXELS", 1000)
    pipeline.STATES.clear()  # uploads made under the real budget would be reused
    result = pipeline.render(builtin_scenes.build("smoke", 16, 16), "absorption", "gpu")
    assert result.device == "gpu"
    assert any("exceeds the GPU budget" in w and "coarser level" in w for w in result.warnings), result.warnings
    pipeline.STATES.clear()


def test_probe_survives_a_crashing_gpu_init(monkeypatch):
    import sys

    from participating_media.gpu_shaders import runtime

    crash = "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)"
    monkeypatch.setattr(runtime, "_status", None)
    monkeypatch.setattr(runtime, "_probe_command", lambda: [sys.executable, "-c", crash])
    status = runtime.probe()
    assert not status.available and "signal 11" in status.reason
    monkeypatch.setattr(runtime, "_status", None)  # let later tests probe for real


def test_output_guard_counts_bad_pixels():
    from participating_media.operators.pipeline import guard_image

    warnings = []
    img = np.array([[[1.0, np.nan, -0.5, np.inf]]], np.float32)
    out = guard_image(img, warnings)
    assert out.tolist() == [[[1.0, 0.0, 0.0, 0.0]]]
    assert warnings == ["output guard: 2 non-finite and 1 negative values set to 0"]


def test_gpu_failure_falls_back_with_the_reason(gpu, monkeypatch):
    from dataclasses import replace

    from participating_media import gpu_shaders
    from participating_media.operators import pipeline

    def broken(scene, params, progress=None, state=None):
        raise RuntimeError("shader compile failed")

    family = gpu_shaders.implementation("absorption")
    monkeypatch.setitem(gpu_shaders._load(), "absorption", replace(family, render=broken))
    result = pipeline.render(builtin_scenes.build("smoke", 8, 8), "absorption", "auto")
    assert result.device == "cpu" and np.isfinite(result.image).all()
    assert any("RuntimeError: shader compile failed" in w for w in result.warnings)
    with pytest.raises(pipeline.DeviceError, match="GPU path failed .RuntimeError: shader compile failed"):
        pipeline.render(builtin_scenes.build("smoke", 8, 8), "absorption", "gpu")


def test_long_gpu_march_is_split_into_passes(gpu):
    """llvmpipe ends loops near 65535 iterations: 40000 steps must still all be summed."""
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("smoke", 6, 6)
    cpu = pipeline.render(scene, "absorption", "cpu", {"steps": 40000})
    g = pipeline.render(scene, "absorption", "gpu", {"steps": 40000})
    assert g.device == "gpu"
    mask = cpu.image[..., 3] > 1e-4
    assert mask.any() and rel_rmse(g.image, cpu.image, mask) < 1e-3


def test_under_resolved_marches_are_flagged_not_silent():
    from participating_media.core.methods import raymarch
    from participating_media.core.numerics.marching import resolution_warnings

    smoke = builtin_scenes.build("smoke", 8, 8)
    assert any("under-resolved" in w for w in methods.get("absorption").check(smoke, {"steps": 4}))
    assert methods.get("absorption").check(smoke, {"steps": 64}) == []
    # constant density: the midpoint optical depth is exact, so no warning at any count
    assert resolution_warnings(slab_scene(), 1, exact_when_homogeneous=True) == []
    w = raymarch.METHOD.check(smoke, {**raymarch.METHOD.defaults, "steps": 16, "light_steps": 1})
    assert any("light_steps=1" in x for x in w)
    # every stability point the methods claim is inside their range agrees with check()
    for spec in (methods.get("absorption"), raymarch.METHOD):
        for case in spec.stability():
            # the under-resolution cases (conformance checks every case against any warning)
            if case.params.get("steps", 1) < 1 or set(case.params) - {"steps", "light_steps"}:
                continue
            warned = any("under-resolved" in x for x in spec.check(case.scene, spec.params(case.params)))
            assert warned == (not case.inside_range), case.label
