"""Blender 5's phase functions (core/numerics/phase.py): normalised over the sphere, their
mean cosines, their sampling, and raymarch's GPU path against numpy with each."""

import dataclasses

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core.model import builtin_scenes
from participating_media.core.numerics import phase as P

PHASES = [P.HenyeyGreenstein(0.6), P.Rayleigh(), P.Draine(0.4, 0.8), P.Draine(-0.3, 2.0),
          P.Mie(0.05), P.Mie(0.8), P.Mie(3.0), P.Mie(20.0), P.FournierForand(0.1, 1.33), P.FournierForand(0.3, 1.05)]
IDS = [f"{type(p).__name__}{p.code[1:]}" for p in PHASES]


def sphere_moments(phase):
    """(integral of p over the sphere, mean cosine) by a quadrature in x = 1 - cos,
    geometric near the forward peak."""
    x = np.concatenate([np.geomspace(1e-14, 1e-3, 100000), np.linspace(1e-3, 2.0, 100000)[1:]])
    p = 2.0 * np.pi * phase.eval(1.0 - x)
    total = np.trapezoid(p, x)
    return total, np.trapezoid(p * (1.0 - x), x) / total


@pytest.mark.parametrize("phase", PHASES, ids=IDS)
def test_normalised_and_mean_cosine(phase):
    total, mean = sphere_moments(phase)
    assert total == pytest.approx(1.0, abs=2e-4)
    assert phase.g == pytest.approx(mean, abs=1e-3)
    assert np.all(phase.eval(np.linspace(-1, 1, 101)[:-1]) >= 0)


@pytest.mark.parametrize("phase", PHASES, ids=IDS)
def test_sampling_follows_the_phase(phase):
    """Samples' mean cosine and the fraction beyond 90 degrees match the phase's."""
    u = np.random.default_rng(1).random(200_000)
    c = phase.sample(u)
    assert np.all(np.abs(c) <= 1.0)
    x = np.linspace(0.0, 1.0, 200001)
    back = np.trapezoid(2.0 * np.pi * phase.eval(-x), x)
    assert np.mean(c) == pytest.approx(phase.g, abs=6e-3)
    assert np.mean(c < 0) == pytest.approx(back, abs=4e-3)


def test_special_cases_are_the_named_phases():
    c = np.linspace(-1, 1, 41)
    np.testing.assert_allclose(P.Draine(0.0, 1.0).eval(c), P.rayleigh(c), rtol=1e-12)
    np.testing.assert_allclose(P.Draine(0.5, 0.0).eval(c), P.henyey_greenstein(c, 0.5), rtol=1e-12)
    np.testing.assert_allclose(P.rayleigh(c), 3 / (16 * np.pi) * (1 + c * c))


@pytest.mark.parametrize("phase", [P.Rayleigh(), P.Draine(0.4, 0.8), P.Mie(3.0), P.FournierForand(0.1, 1.33)],
                         ids=["rayleigh", "draine", "mie", "fournier-forand"])
def test_raymarch_gpu_matches_numpy(gpu, phase):
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("shafts", 48, 36)
    media = tuple(dataclasses.replace(m, phase_function=phase) for m in scene.media)
    scene = dataclasses.replace(scene, media=media)
    cpu = pipeline.render(scene, "raymarch", "cpu", {"steps": 64, "light_steps": 8})
    g = pipeline.render(scene, "raymarch", "gpu", {"steps": 64, "light_steps": 8})
    assert g.device == "gpu" and cpu.device == "cpu"
    hg = pipeline.render(builtin_scenes.build("shafts", 48, 36), "raymarch", "cpu", {"steps": 64, "light_steps": 8})
    mask = cpu.image[..., 3] > 1e-4
    assert rel_rmse(hg.image, cpu.image, mask) > 0.02  # the phase shows in the image
    assert rel_rmse(g.image, cpu.image, mask) < 1e-3
