"""Emitting media (core/model/media.py Medium.emission): closed forms in numpy for
``absorption`` and ``raymarch``, the converged reference, and the GPU paths against numpy."""

import dataclasses

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.model.lights import SunLight
from participating_media.core.model.media import BoxDensity, Medium
from participating_media.core.model.scene import Scene
from participating_media.core.numerics import macrogrid

SIGMA_A = np.array([1.0, 0.5, 0.2])
EMISSION = np.array([2.0, 1.0, 0.5])
BACKGROUND = np.array([0.1, 0.2, 0.3])


def run(method, scene, **params):
    spec = methods.get(method)
    return methods.run_numpy(spec, scene, spec.params(params))[0]


def slab_scene(sigma_s=0.0, depth=1.5, lights=()):
    med = Medium(BoxDensity((-5, -5, 0), (5, 5, depth)), sigma_s=sigma_s, sigma_a=SIGMA_A, emission=EMISSION)
    cam = Camera.look_at((0, 0, 10), (0, 0, 0), np.radians(5), 8, 8, up=(0, 1, 0))
    return Scene(cam, lights, (med,), background=BACKGROUND)


def slab_closed_form(scene, depth=1.5):
    """L = e / sigma_t (1 - exp(-sigma_t s)) + exp(-sigma_t s) B over the slab path s."""
    _, d = scene.camera.rays()
    s = (depth / np.abs(d[..., 2]))[..., None]
    T = np.exp(-SIGMA_A * s)
    return EMISSION / SIGMA_A * (1.0 - T) + T * BACKGROUND, 1.0 - T.mean(-1)


def test_emission_is_validated_and_zero_means_none():
    box = BoxDensity((0, 0, 0), (1, 1, 1))
    with pytest.raises(InputError, match=r"emission must be >= 0 \(W/\(m\^3 sr\)\)"):
        Medium(box, 1.0, 0.0, emission=(-1.0, 0.0, 0.0))
    plain = Medium(box, 1.0, 0.0)
    zero = Medium(box, 1.0, 0.0, emission=(0.0, 0.0, 0.0))
    assert zero.emission is None and not zero.emits
    # a medium that does not emit keeps its cache key
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), np.radians(20), 4, 4, up=(0, 1, 0))
    assert Scene(cam, (), (plain,)).fingerprint() == Scene(cam, (), (zero,)).fingerprint()
    assert Scene(cam, (), (plain,)).fingerprint() != Scene(
        cam, (), (dataclasses.replace(plain, emission=(0.0, 1.0, 0.0)),)).fingerprint()


@pytest.mark.parametrize("method", ["absorption", "raymarch"])
def test_emitting_absorbing_slab_matches_closed_form(method):
    scene = slab_scene()
    img = run(method, scene, steps=16)
    rgb, alpha = slab_closed_form(scene)
    np.testing.assert_allclose(img[..., :3], rgb, rtol=1e-5)
    np.testing.assert_allclose(img[..., 3], alpha, rtol=1e-5)


def test_emission_only_medium_is_not_skipped():
    """A medium with emission and no extinction is occupied in the macro grid (else
    raymarch's empty-space skipping would drop it): L = e s."""
    med = Medium(BoxDensity((-5, -5, 0), (5, 5, 1.5)), sigma_s=0.0, sigma_a=0.0, emission=EMISSION)
    cam = Camera.look_at((0, 0, 10), (0, 0, 0), np.radians(5), 8, 8, up=(0, 1, 0))
    scene = Scene(cam, (), (med,))
    assert macrogrid.build(scene).data.max() > 0
    img = run("raymarch", scene, steps=8, skip=True)
    _, d = cam.rays()
    np.testing.assert_allclose(img[..., :3], EMISSION * (1.5 / np.abs(d[..., 2]))[..., None], rtol=1e-6)


def test_raymarch_adds_emission_to_in_scattering():
    """Lit and emitting: the image is the lit image of the same medium without emission
    plus the emitted closed form minus what the background adds once."""
    sun = SunLight(direction=(0.3, 0.2, -1.0), irradiance=(2.0, 2.0, 2.0))
    scene = slab_scene(sigma_s=0.4, lights=(sun,))
    dark = Scene(scene.camera, scene.lights, (dataclasses.replace(scene.media[0], emission=None),),
                 background=np.zeros(3))
    lit = run("raymarch", scene, steps=32, light_steps=8)
    lit_only = run("raymarch", dark, steps=32, light_steps=8)
    _, d = scene.camera.rays()
    s = (1.5 / np.abs(d[..., 2]))[..., None]
    st = SIGMA_A + 0.4
    T = np.exp(-st * s)
    np.testing.assert_allclose(lit[..., :3], lit_only[..., :3] + EMISSION / st * (1 - T) + T * BACKGROUND,
                               rtol=1e-5)


def emitting_smoke(width=32, height=32):
    scene = builtin_scenes.build("smoke", width, height)
    media = tuple(dataclasses.replace(m, emission=(3.0, 1.5, 0.3)) for m in scene.media)
    return dataclasses.replace(scene, media=media)


def test_absorption_reference_converges_on_emission():
    scene = emitting_smoke(24, 24)
    spec = methods.get("absorption_reference")
    ref, info = methods.run_numpy(spec, scene, spec.params())
    coarse, fine = run("absorption", scene, steps=8), run("absorption", scene, steps=256)
    mask = ref[..., 3] > 1e-3
    assert mask.sum() > 50 and ref[..., :3].max() > 0.1
    err = [rel_rmse(x, ref, mask) for x in (coarse, fine)]
    assert err[1] < err[0] and err[1] < 1e-3, err
    assert 0 < info["error_estimate"] < 1e-4


@pytest.mark.parametrize("method", ["absorption", "raymarch"])
def test_gpu_matches_numpy_with_emission(gpu, method):
    from participating_media.operators import pipeline

    scene = emitting_smoke(48, 48)
    cpu = pipeline.render(scene, method, "cpu")
    gpu_result = pipeline.render(scene, method, "gpu")
    assert gpu_result.device == "gpu" and cpu.device == "cpu"
    mask = cpu.image[..., 3] > 1e-4
    assert mask.sum() > 100
    # the emission is most of the image: without it the GPU image would be far off
    plain = pipeline.render(builtin_scenes.build("smoke", 48, 48), method, "cpu")
    assert rel_rmse(plain.image, cpu.image, mask) > 0.1
    assert rel_rmse(gpu_result.image, cpu.image, mask) < 1e-3


def test_raymarch_says_emission_is_not_scattered():
    spec = methods.get("raymarch")
    assert not any("emit" in w for w in spec.check(slab_scene(), spec.params()))
    warnings = spec.check(slab_scene(sigma_s=0.4), spec.params())
    assert any("emit and scatter" in w for w in warnings), warnings


def test_methods_that_leave_out_emission_say_so():
    """MethodSpec.models: raymarch and absorption render emission; a method that does not
    (shadowmap here) renders with a warning naming it, never silently."""
    from participating_media.operators import pipeline

    base = builtin_scenes.build("smoke", 12)
    scene = dataclasses.replace(base, media=(dataclasses.replace(base.media[0], emission=np.array([0.5, 0.2, 0.1])),))
    assert not any("emission" in w for w in pipeline.render(scene, "raymarch", "cpu", {"steps": 8}).warnings)
    sm = pipeline.render(scene, "shadowmap", "cpu", {"steps": 8})
    assert any("shadowmap leaves out the media's emission" in w for w in sm.warnings), sm.warnings
