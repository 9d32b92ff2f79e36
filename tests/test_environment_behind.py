"""An environment image seen behind the medium (core/model/world_light.py EnvironmentMap,
Scene.environment): its mapping, raymarch and absorption on numpy and the GPU, the film."""

import dataclasses

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.model import builtin_scenes
from participating_media.core.model.world_light import EnvironmentMap
from participating_media.core.sky.common import direction_to_pixel, equirect_directions


def sky_image(w=64, h=32):
    """A smooth sky: brighter toward the zenith, bluer toward +Y, with a warm band."""
    d = equirect_directions(w, h)
    return np.stack([0.2 + 0.5 * np.maximum(d[..., 2], 0) + 0.3 * (d[..., 0] > 0.5),
                     0.3 + 0.4 * np.maximum(d[..., 2], 0),
                     0.4 + 0.4 * (d[..., 1] + 1) / 2], axis=-1)


def test_pixel_centres_read_back_their_pixels():
    img = sky_image()
    env = EnvironmentMap(img)
    d = equirect_directions(64, 32)
    np.testing.assert_allclose(env.radiance(d), img, rtol=1e-6, atol=1e-7)
    for v in ([1.0, 0.2, 0.3], [-0.4, -0.7, -0.2], [0.0, 1.0, 0.0]):
        r, c = direction_to_pixel(v, 64, 32)
        # bilinear: within the range of the pixel and its neighbours
        patch = env.image.astype(float)[max(r - 1, 0):r + 2, :][:, [(c - 1) % 64, c, (c + 1) % 64]]
        val = env.radiance(np.asarray(v) / np.linalg.norm(v))
        assert np.all(val >= patch.min(axis=(0, 1)) - 1e-9) and np.all(val <= patch.max(axis=(0, 1)) + 1e-9)


def scene_with_environment(width=40, height=40):
    scene = builtin_scenes.build("smoke", width, height)
    return dataclasses.replace(scene, environment=EnvironmentMap(sky_image()))


def test_raymarch_sees_the_environment_through_the_medium():
    scene = scene_with_environment()
    spec = methods.get("raymarch")
    p = spec.params({"steps": 32, "light_steps": 4})
    with_env = methods.run_numpy(spec, scene, p)[0]
    plain = methods.run_numpy(spec, dataclasses.replace(scene, environment=None), p)[0]
    T = 1.0 - plain[..., 3]  # grey smoke: T is the same in every channel
    world = scene.background_radiance(scene.camera.rays()[1])
    np.testing.assert_allclose(with_env[..., :3], plain[..., :3] + T[..., None] * world, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("method", ["raymarch", "absorption"])
def test_gpu_matches_numpy(gpu, method):
    from participating_media.operators import pipeline

    scene = scene_with_environment()
    if method == "absorption":  # the environment shows where the media emit (the physical mode)
        scene = dataclasses.replace(scene, media=tuple(dataclasses.replace(m, emission=(1.0, 0.5, 0.2))
                                                       for m in scene.media))
    cpu = pipeline.render(scene, method, "cpu")
    g = pipeline.render(scene, method, "gpu")
    assert g.device == "gpu" and cpu.device == "cpu"
    assert rel_rmse(g.image, cpu.image) < 1e-3
    # the sky varies across the frame: a constant background would not match
    assert np.ptp(cpu.image[0, :, 2]) > 0.01 or np.ptp(cpu.image[:, 0, 2]) > 0.01


def test_transparent_film_takes_the_environment_out():
    from participating_media.operators import film, pipeline

    scene = scene_with_environment(24, 24)
    result = pipeline.render(scene, "raymarch", "cpu", {"steps": 32, "light_steps": 4})
    transparent, _ = film.make_film(scene, result, True)
    plain = pipeline.render(dataclasses.replace(scene, environment=None), "raymarch", "cpu",
                            {"steps": 32, "light_steps": 4})
    np.testing.assert_allclose(transparent.image[..., :3], plain.image[..., :3], atol=1e-5)
    world = scene.background_radiance(scene.camera.rays()[1])
    np.testing.assert_allclose(transparent.image[..., :3] + transparent.transmittance * world,
                               result.image[..., :3], atol=1e-5)
