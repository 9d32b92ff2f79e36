"""raymarch: convergence to the single-scattering reference, GPU against numpy, offsets
bit for bit, skipping and early termination, stability, bad input."""

import itertools

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.model import builtin_scenes
from participating_media.core.model.lights import PointLight, SpotLight, SunLight
from participating_media.core.model.media import Medium, NoiseDensity, SphereDensity
from participating_media.core.model.scene import Scene
from participating_media.core.numerics import macrogrid, noise


def params(**kw):
    return methods.get("raymarch").params(kw)


def run(scene, **kw):
    img, _ = methods.run_numpy(methods.get("raymarch"), scene, params(**kw))
    return img


def mixed_scene(w=32, h=32):
    """Noise + sphere media, sun + point + spot lights: every branch of the GLSL."""
    base = builtin_scenes.build("smoke", w, h)
    noise_med = Medium(NoiseDensity((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), density=3.0, cell=0.3, seed=5,
                                    octaves=2, cutoff=0.3), sigma_s=(0.8, 0.9, 1.0), sigma_a=0.1, g=0.3)
    ball = Medium(SphereDensity((0.3, -0.2, 1.2), 0.5, density=2.0, falloff=2.0), sigma_s=1.5, sigma_a=0.2, g=-0.2)
    lights = (SunLight((0.3, 0.5, -0.8), 2.0), PointLight((0.5, -1.5, 1.8), (3.0, 2.0, 1.0)),
              SpotLight((-0.8, -1.2, 2.5), 6.0, direction=(0.3, 0.4, -0.8), spot_size=0.9, blend=0.3))
    return Scene(base.camera, lights, (noise_med, ball), name="mixed")


@pytest.fixture(scope="module")
def smoke_reference():
    scene = builtin_scenes.build("smoke", 32, 32)
    spec = methods.get("single_reference")
    ref, info = methods.run_numpy(spec, scene, spec.params())
    return scene, ref, info


def test_converges_to_the_single_scattering_reference(smoke_reference):
    scene, ref, info = smoke_reference
    mask = ref[..., 3] > 1e-3
    assert mask.sum() > 100 and ref[..., :3][mask].mean() > 0
    errs = {}
    for n, m in ((8, 2), (16, 4), (32, 8), (64, 8), (128, 16), (256, 32)):
        errs[(n, m)] = rel_rmse(run(scene, steps=n, light_steps=m)[..., :3], ref[..., :3], mask)
    seq = list(errs.values())
    # The error falls with the step counts (allow the reference's own error as slack).
    slack = 2 * info["error_estimate"]
    assert all(b <= a + slack for a, b in itertools.pairwise(seq)), errs
    assert seq[-1] < seq[0] / 20, errs
    assert errs[(256, 32)] <= 0.01, errs
    assert errs[(32, 8)] <= 0.05, errs


def test_macro_grid_bounds_the_extinction():
    rng = np.random.default_rng(3)
    for scene in (builtin_scenes.build("smoke", 8, 8), mixed_scene(8, 8), builtin_scenes.build("shafts", 8, 8)):
        grid = macrogrid.build(scene)
        lo, hi = scene.bounds()
        x = lo + rng.random((20000, 3)) * (hi - lo)
        st = scene.extinction(x).max(axis=-1)
        assert np.all(grid.lookup(x) >= st * (1 - 1e-6))
        assert (grid.data == 0).any() or scene.name != "smoke"  # the plume leaves empty cells


def test_skipping_and_early_termination_keep_the_image():
    scene = builtin_scenes.build("smoke", 24, 24)
    a = run(scene, steps=64, light_steps=8, skip=False)
    b = run(scene, steps=64, light_steps=8, skip=True)
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-9)
    dense = builtin_scenes.build("cloud", 24, 24)
    full = run(dense, steps=64, light_steps=8, threshold=0.0)
    cut = run(dense, steps=64, light_steps=8, threshold=1e-3)
    mask = full[..., 3] > 1e-3
    assert rel_rmse(cut, full, mask) < 2e-3
    assert np.all(np.isfinite(cut)) and np.all(cut >= 0)


def test_offsets_are_in_range_and_deterministic():
    for mode in noise.OFFSET_MODES:
        u = noise.pixel_offsets(mode, 40, 24, seed=3)
        assert u.shape == (24, 40) and u.dtype == np.float32
        assert np.all((u >= 0) & (u < 1))
        np.testing.assert_array_equal(u, noise.pixel_offsets(mode, 40, 24, seed=3))
    tile = noise.blue_noise_tile()
    assert len(np.unique(tile)) == tile.size  # a permutation of the ranks
    # Blue noise has little low-frequency energy compared with white noise.
    def low(a):
        f = np.abs(np.fft.fft2(a - a.mean())) ** 2
        return f[:4, :4].sum() / f.sum()
    assert low(tile) < 0.25 * low(noise.white_noise(32, 32, 0))


def test_jittered_offsets_converge_to_the_same_image():
    scene = builtin_scenes.build("smoke", 24, 24)
    mid = run(scene, steps=256, light_steps=32)
    mask = mid[..., 3] > 1e-3
    for mode in ("white", "blue", "ign"):
        coarse = run(scene, steps=16, light_steps=4, offset=mode, seed=1)
        fine = run(scene, steps=256, light_steps=32, offset=mode, seed=1)
        assert rel_rmse(fine, mid, mask) < rel_rmse(coarse, mid, mask)
        assert rel_rmse(fine, mid, mask) < 0.01


def test_noise_density_is_deterministic_and_bounded():
    dens = NoiseDensity((0, 0, 0), (1, 1, 1), density=2.0, cell=0.2, seed=9, octaves=3, cutoff=0.2)
    x = np.random.default_rng(0).random((5000, 3))
    v = dens.sample(x)
    assert np.all((v >= 0) & (v <= 2.0)) and v.std() > 0.05
    np.testing.assert_array_equal(v, dens.sample(x))
    assert np.all(dens.sample(x + 2.0) == 0)  # outside its box


def test_stability_cases_are_finite_and_non_negative():
    spec = methods.get("raymarch")
    cases = spec.stability()
    assert any("steps=1" in c.label for c in cases) and any("100" in c.label for c in cases)
    for case in cases:
        scene = case.scene.with_resolution(12, 12)
        img, _ = methods.run_numpy(spec, scene, spec.params(case.params))
        assert np.all(np.isfinite(img)) and np.all(img >= 0), case.label


def test_bad_parameters_and_mesh_warning():
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("smoke", 8, 8)
    with pytest.raises(InputError, match="offset"):
        pipeline.render(scene, "raymarch", "cpu", {"offset": "sobol"})
    with pytest.raises(InputError, match=r"raymarch.steps takes int in \[1, 1000000\], got 0"):
        pipeline.render(scene, "raymarch", "cpu", {"steps": 0})
    result = pipeline.render(builtin_scenes.build("shafts", 8, 8), "raymarch", "cpu", {"steps": 8, "light_steps": 2})
    assert any("ignores shadows of opaque meshes" in w for w in result.warnings)
    assert spec_sweep_is_ordered()


def spec_sweep_is_ordered():
    sweep = methods.get("raymarch").sweep
    cost = [p["steps"] * p["light_steps"] for p in sweep]
    return cost == sorted(cost) and sweep[0] == {"steps": 8, "light_steps": 2} and sweep[-1]["steps"] == 512


def test_cli_render(tmp_path):
    from participating_media.commands import main

    out = tmp_path / "rm.exr"
    code = main(["render", "--scene", "smoke", "--width", "16", "--height", "16", "--method", "raymarch",
                 "--steps", "16", "--light-steps", "4", "--device", "cpu", "--out", str(out)])
    assert code == 0 and out.is_file()


# --------------------------------------------------------------------------- GPU


def test_gpu_offsets_match_numpy_bit_for_bit(gpu):
    import gpu as bgpu
    from participating_media.gpu_shaders import raymarch as family
    from participating_media.gpu_shaders import runtime
    from participating_media.gpu_shaders.scene_block import add_scene_resources, scene_resources

    def build():
        info = bgpu.types.GPUShaderCreateInfo()
        add_scene_resources(info)
        family.add_march_resources(info)
        info.image(0, "RGBA32F", "FLOAT_2D", "result", qualifiers={"WRITE"})
        info.push_constant("INT", "seed")
        info.local_group_size(8, 8)
        info.compute_source(runtime.glsl("common/scene.glsl", "common/march.glsl") + """
void main() {
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) return;
  ivec2 pix = pixel_from_top(gid);
  vec3 n, a;
  float t = opaque_surface(vec3(0.0), vec3(0.0, 0.0, 1.0), n, a);
  imageStore(result, gid, vec4(pixel_offset(pix, OFFSET_WHITE, seed, blue_tile),
                               pixel_offset(pix, OFFSET_BLUE, seed, blue_tile),
                               pixel_offset(pix, OFFSET_IGN, seed, blue_tile), t > 0.0 ? 0.5 : 0.5));
}""")
        return info

    shader = runtime.cached_shader("test_offsets", build)
    w, h = 77, 45  # odd sizes: partial work groups, blue tile wrap
    scene = builtin_scenes.build("smoke", w, h)
    res = scene_resources(scene)
    albedo = family.albedo_texture(scene)
    blue = family.blue_texture()
    for seed in (0, 7):
        out = runtime.output_image(w, h)
        shader.bind()
        res.bind(shader)
        shader.uniform_sampler("blue_tile", blue)
        shader.uniform_sampler("surface_albedo", albedo)
        shader.uniform_int("seed", seed)
        shader.image("result", out)
        runtime.dispatch(shader, w, h)
        img = runtime.read_image(out, w, h)
        for c, mode in enumerate(("white", "blue", "ign")):
            np.testing.assert_array_equal(img[..., c], noise.pixel_offsets(mode, w, h, seed), err_msg=mode)


def test_gpu_matches_numpy(gpu):
    from participating_media.operators import pipeline

    scenes = [builtin_scenes.build(n, 32, 32) for n in builtin_scenes.BUILTIN] + [mixed_scene()]
    for scene in scenes:
        for offset in ("midpoint", "ign"):
            p = {"steps": 32, "light_steps": 6, "offset": offset, "seed": 2}
            cpu = pipeline.render(scene, "raymarch", "cpu", p)
            g = pipeline.render(scene, "raymarch", "gpu", p)
            assert g.device == "gpu", g.warnings
            mask = cpu.image[..., 3] > 1e-4
            assert mask.sum() > 50, scene.name
            assert rel_rmse(g.image, cpu.image, mask) < 5e-3, (scene.name, offset)


def test_gpu_long_marches_are_split_into_passes(gpu):
    """llvmpipe stops loops after ~65535 iterations; 512 x 64 steps needs several passes."""
    from participating_media.gpu_shaders import raymarch as family
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("smoke", 16, 16)
    p = {"steps": 512, "light_steps": 64}
    assert family.samples_per_pass(scene, params(**p)) < 512
    cpu = pipeline.render(scene, "raymarch", "cpu", p)
    g = pipeline.render(scene, "raymarch", "gpu", p)
    assert g.device == "gpu", g.warnings
    mask = cpu.image[..., 3] > 1e-4
    assert rel_rmse(g.image, cpu.image, mask) < 1e-3


def test_gpu_skipping_and_termination_keep_the_image(gpu):
    from participating_media.operators import pipeline

    for name in ("smoke", "cloud"):
        scene = builtin_scenes.build(name, 32, 32)
        base = pipeline.render(scene, "raymarch", "gpu", {"steps": 64, "light_steps": 8, "skip": False, "threshold": 0.0})
        assert base.device == "gpu", base.warnings
        mask = base.image[..., 3] > 1e-4
        skip = pipeline.render(scene, "raymarch", "gpu", {"steps": 64, "light_steps": 8, "skip": True, "threshold": 0.0})
        assert skip.device == "gpu", skip.warnings
        assert rel_rmse(skip.image, base.image, mask) < 1e-5, name
        both = pipeline.render(scene, "raymarch", "gpu", {"steps": 64, "light_steps": 8})
        assert rel_rmse(both.image, base.image, mask) < 2e-3, name


def test_occupied_box_bounds_every_occupied_cell(gpu):  # gpu: the module imports Blender's gpu
    """gpu_shaders/raymarch.py occupied_box: every macro cell that holds medium lies inside
    it (the GPU marches only the samples near it); on the cloud it is well inside the media
    box; a grid with no medium gives an empty box."""
    import dataclasses

    from participating_media.core.numerics import macrogrid
    from participating_media.gpu_shaders.raymarch import occupied_box

    for name in ("cloud", "smoke"):
        scene = builtin_scenes.build(name, 8, 8)
        grid = macrogrid.build(scene)
        box = occupied_box(grid)
        lo, hi = box[0, :3], box[1, :3]
        full = np.argwhere(grid.data > 0)[:, ::-1]  # (x, y, z) cell indices
        assert len(full) > 0
        assert np.all(grid.lo + full * grid.cell >= lo) and np.all(grid.lo + (full + 1) * grid.cell <= hi), name
        if name == "cloud":
            m_lo, m_hi = scene.bounds()
            assert np.prod(hi - lo) < 0.5 * np.prod(np.asarray(m_hi) - np.asarray(m_lo))
    empty = dataclasses.replace(grid, data=np.zeros_like(grid.data))
    box = occupied_box(empty)
    assert np.all(box[0, :3] > box[1, :3])


def test_gpu_specialised_variants_match_the_generic_shader(gpu, monkeypatch):
    """What gpu_shaders/raymarch.py compiles out for a scene (Variant: no meshes, no world
    image, one pass, no emission, the suns set up per ray, an orthographic light volume)
    and the march limited to the occupied box give the image of the generic shader."""
    from participating_media.gpu_shaders import raymarch as family
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("cloud", 24, 24)
    cases = [{"steps": 40, "light_steps": 8},
             {"steps": 40, "light_transmittance": "dsm", "light_map_size": 32, "light_slices": 16,
              "light_map_samples": 32}]
    state = family.prepare(scene, params(**cases[1]))[0]
    plan = family.pass_plan(scene, params(**cases[1]), state.mapped)
    assert family.variant_of(scene, plan, state.volumes) == family.Variant(
        meshes=False, environment=False, single_pass=True, emission=False, suns=1, ortho=True, grey=True)
    special = [pipeline.render(scene, "raymarch", "gpu", p) for p in cases]
    generic = family.Variant(meshes=True, environment=False, single_pass=False, emission=True, suns=0, ortho=False)
    monkeypatch.setattr(family, "variant_of", lambda *a: generic)
    box = np.array([[-1e3, -1e3, -1e3, 0.0], [1e3, 1e3, 1e3, 0.0]], np.float32)  # every sample marched
    monkeypatch.setattr(family, "occupied_box", lambda grid: box)
    pipeline.STATES.clear()
    plain = [pipeline.render(scene, "raymarch", "gpu", p) for p in cases]
    pipeline.STATES.clear()
    for s, g, p in zip(special, plain, cases):
        assert s.device == g.device == "gpu", (s.warnings, g.warnings)
        assert s.image[..., 3].max() > 0.5
        np.testing.assert_allclose(s.image, g.image, rtol=1e-5, atol=1e-6, err_msg=str(p))


def test_gpu_dispatch_rectangle_keeps_full_images_and_crops(gpu):
    """gpu_shaders/raymarch.py screen_rect: only the pixels around the occupied box's
    projection are marched, the rest cleared to the background; the full image equals the
    one marched everywhere (skip off), and a crop (Camera.crop) equals that part of it."""
    import dataclasses

    from participating_media.core.numerics import macrogrid
    from participating_media.gpu_shaders import raymarch as family
    from participating_media.operators import pipeline

    scene = builtin_scenes.build("cloud", 40, 32)
    box = family.occupied_box(macrogrid.build(scene))
    x0, y0, w, h = family.screen_rect(scene.camera, box)
    assert 0 < w * h < 0.9 * 40 * 32  # the rectangle leaves pixels out
    p = {"steps": 32, "light_steps": 8, "threshold": 0.0}
    full = pipeline.render(scene, "raymarch", "gpu", p)
    every = pipeline.render(scene, "raymarch", "gpu", {**p, "skip": False})
    assert full.device == every.device == "gpu"
    np.testing.assert_array_equal(full.image, every.image)
    # the rectangle misses no lit pixel: every pixel outside it is the background
    gl = full.image[::-1]  # GL rows
    outside = np.ones(gl.shape[:2], bool)
    outside[y0:y0 + h, x0:x0 + w] = False
    assert np.all(gl[outside][:, 3] == 0.0) and gl[~outside][:, 3].max() > 0.5
    crop = dataclasses.replace(scene, camera=scene.camera.crop(3, 5, 30, 20))
    part = pipeline.render(crop, "raymarch", "gpu", p)
    np.testing.assert_array_equal(part.image, full.image[5:25, 3:33])
