"""``halfangle`` (core/methods/halfangle.py, gpu_shaders/halfangle.py): the half vector and
its flip, the in-cone fraction, convergence to single_reference without the blur (both
compositing orders, chromatic media, two suns), the GPU against numpy, the fallback."""

import dataclasses

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError, MethodRangeError
from participating_media.core.methods import run_numpy
from participating_media.core.methods.halfangle import cone_fraction, view_light_scene
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import PointLight, SunLight
from participating_media.core.model.media import Medium
from participating_media.core.numerics import phase, slices


def test_half_vector_flips_past_90_degrees():
    v = np.array([0.0, 1.0, 0.0])
    for deg in (0.0, 30.0, 90.0, 91.0, 150.0, 180.0):
        a = np.radians(deg)
        l_ = np.array([0.0, np.cos(a), np.sin(a)])
        h, flipped, cos_half = slices.half_angle_axis(v, l_)
        assert flipped == (deg > 90.0)
        vv = -v if flipped else v
        theta = np.arccos(np.clip(vv @ l_, -1, 1))  # theta' between the vectors sliced on
        assert np.linalg.norm(h) == pytest.approx(1.0)
        assert h @ vv == pytest.approx(h @ l_) and cos_half == pytest.approx(np.cos(theta / 2))
    assert slices.half_angle_axis(v, [0.0, 0.0, 1.0])[1] is False  # exactly 90: not flipped


@pytest.mark.parametrize("g", [0.0, 0.2, 0.8, -0.5])
def test_cone_fraction_integrates_henyey_greenstein(g):
    for c in np.radians([5.0, 20.0, 60.0, 180.0]):
        mu = np.linspace(np.cos(c), 1.0, 20001)
        p = phase.henyey_greenstein(mu, g) * 2 * np.pi
        assert cone_fraction(g, c) == pytest.approx(np.trapezoid(p, mu), abs=2e-4)


def _ref(sc):
    spec = methods.get("single_reference")
    return run_numpy(spec, sc, spec.params())[0]


@pytest.mark.parametrize("angle", [20.0, 90.0, 150.0])
def test_without_blur_it_converges_to_single_reference_in_both_orders(angle):
    sc = view_light_scene(builtin_scenes.build("smoke", 20, 20), angle)
    spec = methods.get("halfangle")
    ref = _ref(sc)
    errs = [rel_rmse(run_numpy(spec, sc, spec.params({"slices": n, "blur": False, "light_buffer": 128}))[0], ref)
            for n in (16, 64)]
    print(angle, "deg: halfangle error at 16, 64 slices", np.round(errs, 4))
    assert errs[1] < errs[0] and errs[1] < 0.02


def test_chromatic_medium_and_two_suns_match_single_reference():
    base = builtin_scenes.build("smoke", 20, 20)
    med = base.media[0]
    coloured = Medium(med.density, sigma_s=med.sigma_s * np.array([1.0, 0.6, 0.3]),
                      sigma_a=med.sigma_a + np.array([0.0, 1.5, 3.0]), g=med.g)
    suns = (base.lights[0], SunLight(direction=np.array([0.6, -0.2, -0.77]), irradiance=np.array([1.0, 0.8, 2.0])))
    sc = dataclasses.replace(base, media=(coloured,), lights=suns)
    spec = methods.get("halfangle")
    img = run_numpy(spec, sc, spec.params({"slices": 64, "blur": False, "light_buffer": 128}))[0]
    ref = _ref(sc)
    assert np.ptp(ref[..., :3].mean(axis=(0, 1))) > 0.1 * ref[..., :3].mean()  # really chromatic
    assert rel_rmse(img, ref) < 0.02


def test_blur_adds_light_the_single_scattering_image_lacks():
    sc = builtin_scenes.build("cloud", 16, 16)
    spec = methods.get("halfangle")
    off = run_numpy(spec, sc, spec.params({"slices": 48, "blur": False, "light_buffer": 64}))[0]
    on = run_numpy(spec, sc, spec.params({"slices": 48, "light_buffer": 64}))[0]
    assert on[..., :3].mean() > 1.2 * off[..., :3].mean()
    assert np.allclose(on[..., 3], off[..., 3])  # the camera rays' transmittance is the same


def test_point_lights_fall_back_to_slicing():
    from participating_media.operators import pipeline

    base = builtin_scenes.build("smoke", 12, 12)
    sc = dataclasses.replace(base, lights=(PointLight(np.array([2.0, -2.0, 3.0]), np.array([5.0, 5.0, 5.0])),))
    with pytest.raises(MethodRangeError, match="sun light only"):
        methods.get("halfangle").check(sc, methods.get("halfangle").params())
    r = pipeline.render(sc, "halfangle", "cpu", {"slices": 16})
    assert r.method == "slicing" or any("slicing" in w for w in r.warnings), (r.method, r.warnings)


def test_bad_light_buffer_is_one_line():
    with pytest.raises(InputError, match=r"halfangle.light_buffer takes int in \[8, 4096\], got 4"):
        methods.get("halfangle").params({"light_buffer": 4})


@pytest.mark.parametrize("angle,blur", [(0.0, True), (90.0, False), (91.0, True), (180.0, False)])
def test_gpu_matches_numpy(gpu, angle, blur):
    from participating_media.operators import pipeline

    sc = view_light_scene(builtin_scenes.build("smoke", 20, 20), angle)
    p = {"slices": 32, "light_buffer": 64, "blur": blur}
    cpu = pipeline.render(sc, "halfangle", "cpu", p)
    g = pipeline.render(sc, "halfangle", "gpu", p)
    assert cpu.device == "cpu" and g.device == "gpu"
    assert cpu.info["flipped"] == (angle > 90.0)
    assert rel_rmse(g.image, cpu.image, cpu.image[..., 3] > 1e-4) < 1e-3


def test_gpu_matches_numpy_with_two_suns_and_a_mesh(gpu):
    from participating_media.operators import pipeline

    base = builtin_scenes.build("smoke_occluded", 20, 20)
    suns = base.lights + (SunLight(direction=np.array([0.6, 0.7, -0.4]), irradiance=np.array([1.0, 0.8, 2.0])),)
    sc = dataclasses.replace(base, lights=suns)
    p = {"slices": 32, "light_buffer": 64}
    cpu = pipeline.render(sc, "halfangle", "cpu", p)
    g = pipeline.render(sc, "halfangle", "gpu", p)
    assert cpu.device == "cpu" and g.device == "gpu"
    assert rel_rmse(g.image, cpu.image, cpu.image[..., 3] > 1e-4) < 1e-3
