"""The scene model without bpy: cameras, lights, media, phase, geometry, scenes."""

import numpy as np
import pytest
from participating_media.core.errors import InputError, SceneError
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.model.geometry import Mesh, intersect_aabb
from participating_media.core.model.lights import PointLight, SpotLight, SunLight
from participating_media.core.model.media import (
    BoxDensity,
    Medium,
    SphereDensity,
    VoxelGrid,
    principled_coefficients,
    sanitize_density,
    trilinear,
)
from participating_media.core.model.scene import Scene
from participating_media.core.numerics.phase import henyey_greenstein, sample_henyey_greenstein


def test_camera_rays_hit_projected_pixels():
    cam = Camera.look_at((1, -5, 2), (0, 0, 1), np.radians(50), 40, 30)
    o, d = cam.rays()
    assert np.allclose(np.linalg.norm(d, axis=-1), 1)
    pts = o + 3.0 * d
    px = cam.project(pts)
    cols, rows = np.meshgrid(np.arange(40) + 0.5, np.arange(30) + 0.5)
    assert np.allclose(px[..., 0], cols) and np.allclose(px[..., 1], rows)
    # the centre ray looks at the target; row 0 is the top of the image
    centre = cam.project(np.array([0.0, 0.0, 1.0]))
    assert np.allclose(centre, (20, 15))
    assert cam.project(np.array([0.0, 0.0, 3.0]))[1] < 15


def test_camera_fov_spans_the_image_width():
    cam = Camera.look_at((0, 0, 0), (0, 1, 0), np.radians(90), 100, 50)
    _, d = cam.rays(offset=(0.0, 0.5))
    left = d[25, 0]
    assert np.isclose(np.degrees(np.arctan2(-left[0], left[1])), 45, atol=1e-9)
    with pytest.raises(SceneError):
        Camera(np.eye(4), 0.0, 10, 10)


def test_lights_follow_inverse_square_and_spot_cone():
    p = PointLight((0, 0, 0), 2.0)
    _, dist, e = p.incident(np.array([[0, 0, 2.0]]))
    assert np.isclose(dist[0], 2) and np.allclose(e, 0.5)
    assert np.allclose(PointLight.from_power((0, 0, 0), 4 * np.pi).intensity, 1)
    s = SpotLight((0, 0, 0), 1.0, direction=(0, 0, -1), spot_size=np.radians(60), blend=0.0)
    _, _, inside = s.incident(np.array([[0, 0, -1.0]]))
    _, _, outside = s.incident(np.array([[1, 0, -0.5]]))
    assert np.allclose(inside, 1) and np.allclose(outside, 0)
    sun = SunLight((0, 0, -2), 3.0)
    to_light, dist, e = sun.incident(np.zeros((2, 3)))
    assert np.allclose(to_light, (0, 0, 1)) and np.isinf(dist).all() and np.allclose(e, 3)
    with pytest.raises(SceneError):
        PointLight((0, 0, 0), -1.0)


def test_principled_mapping_matches_cycles():
    s, a = principled_coefficients((0.9, 0.5, 0.1), 2.0, (0.25, 0.0, 1.0))
    assert np.allclose(s, [1.8, 1.0, 0.2])
    assert np.allclose(a, [0.1 * 0.5 * 2, 0.5 * 1.0 * 2, 0.0])
    m = Medium.from_principled(BoxDensity((0, 0, 0), (1, 1, 1)), color=0.9, density_scale=5)
    assert np.allclose(m.sigma_t, 5) and np.allclose(m.albedo, 0.9)


def test_bad_coefficients_are_refused():
    box = BoxDensity((0, 0, 0), (1, 1, 1))
    with pytest.raises(InputError, match="sigma_s"):
        Medium(box, sigma_s=-1.0, sigma_a=0.0)
    with pytest.raises(InputError, match="finite"):
        Medium(box, sigma_s=np.nan, sigma_a=0.0)
    with pytest.raises(InputError, match="g must"):
        Medium(box, sigma_s=1.0, sigma_a=0.0, g=1.0)
    with pytest.raises(InputError):
        principled_coefficients(0.5, -2.0)


def test_trilinear_matches_gl_clamp_to_edge_and_padding_fades_to_zero():
    rng = np.random.default_rng(3)
    data = rng.random((4, 5, 6)).astype(np.float32)
    # at voxel centres the samples are the data
    k, j, i = np.meshgrid(range(4), range(5), range(6), indexing="ij")
    p = np.stack([i, j, k], -1).astype(float)
    assert np.allclose(trilinear(data, p), data)
    # halfway between two voxels along x: the mean
    assert np.isclose(trilinear(data, np.array([2.5, 1.0, 1.0])), data[1, 1, 2:4].mean())
    # beyond the last centre the edge value is held (GL CLAMP_TO_EDGE)
    assert np.isclose(trilinear(data, np.array([5.4, 1.0, 1.0])), data[1, 1, 5])
    grid = VoxelGrid.from_array(np.ones((3, 3, 3)), np.eye(4))
    assert grid.data.shape == (5, 5, 5)
    assert np.isclose(grid.sample(np.array([1.0, 1.0, 1.0])), 1.0)
    assert np.isclose(grid.sample(np.array([2.5, 1.0, 1.0])), 0.5)  # half way to the zero pad
    assert np.allclose(grid.bounds()[0], -1.5) and np.allclose(grid.bounds()[1], 3.5)


def test_sanitize_counts_repairs():
    a = np.array([[[1.0, np.nan, -2.0, np.inf]]])
    b, rep = sanitize_density(a)
    assert b.tolist() == [[[1.0, 0.0, 0.0, 0.0]]]
    assert (rep.nonfinite, rep.negative) == (2, 1)
    assert "2 NaN or infinite voxels set to 0" in rep.messages()
    with pytest.raises(SceneError):
        VoxelGrid(np.array([[[np.nan]]]), np.eye(4))


def test_sphere_and_box_densities():
    s = SphereDensity((0, 0, 0), 2.0, density=3.0, falloff=2.0)
    assert np.isclose(s.sample(np.zeros(3)), 3.0) and s.sample(np.array([2.1, 0, 0])) == 0
    assert np.isclose(s.sample(np.array([1.0, 0, 0])), 3.0 * 0.75**2)
    b = BoxDensity((0, 0, 0), (1, 2, 3), 0.5)
    assert b.sample(np.array([0.5, 1.5, 2.5])) == 0.5 and b.sample(np.array([1.5, 0, 0])) == 0


def test_hg_is_normalised_and_sampling_matches_density():
    mu = np.linspace(-1, 1, 200001)
    for g in (0.0, 0.3, 0.8, -0.5):
        integral = np.trapezoid(henyey_greenstein(mu, g), mu) * 2 * np.pi
        assert np.isclose(integral, 1.0, rtol=1e-4)
    samples = sample_henyey_greenstein(np.random.default_rng(0).random(200000), 0.6)
    assert np.isclose(samples.mean(), 0.6, atol=0.01)  # the mean cosine of HG is g


def test_ray_box_and_mesh_hits():
    o = np.array([[0.0, -5.0, 0.5]])
    d = np.array([[0.0, 1.0, 0.0]])
    t0, t1 = intersect_aabb(o, d, (-1, -1, 0), (1, 1, 1))
    assert np.allclose([t0[0], t1[0]], [4, 6])
    wall = Mesh.box((-1, 0, 0), (1, 0.1, 1))
    scene = Scene(Camera.look_at((0, -5, 0.5), (0, 0, 0.5), 1.0, 4, 4), (), (), (wall,))
    t, k = scene.opaque_hit(o, d)
    assert np.isclose(t[0], 5.0) and k[0] == 0


def test_scene_validation_names_what_is_missing():
    cam = Camera.look_at((0, -5, 0), (0, 0, 0), 1.0, 4, 4)
    with pytest.raises(SceneError, match="no camera"):
        Scene(None, media=(Medium(BoxDensity((0, 0, 0), (1, 1, 1)), 1.0, 0.0),)).validate()
    with pytest.raises(SceneError, match="no volume"):
        Scene(cam).validate()


def test_builtin_scenes_are_deterministic_and_documented():
    for name, build in builtin_scenes.BUILTIN.items():
        a, b = build(), build()
        assert a.fingerprint() == b.fingerprint(), name
        assert a.validate(need_lights=True) and a.description
        assert name in builtin_scenes.__doc__
    assert builtin_scenes.build("smoke").fingerprint() != builtin_scenes.build("cloud").fingerprint()
    smoke = builtin_scenes.build("smoke")
    grid = smoke.media[0].density
    assert grid.data.shape == (66, 66, 66) and np.isclose(smoke.media[0].albedo, 0.9).all()
    cloud = builtin_scenes.build("cloud").media[0]
    assert np.isclose(cloud.albedo, 0.99).all() and cloud.g == 0.8
    with pytest.raises(InputError, match="unknown scene"):
        builtin_scenes.build("nope")
    assert builtin_scenes.build("smoke", 40).camera.height == 40


def test_core_imports_without_blender():
    """Every core module imports in a Python where bpy, gpu and openvdb cannot be imported."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    code = (
        "import sys, pkgutil, importlib\n"
        "for m in ('bpy', 'gpu', 'openvdb', 'mathutils'): sys.modules[m] = None\n"
        f"sys.path.insert(0, {str(root)!r})\n"
        "from cli import load_package; load_package()\n"
        "import participating_media.core as core\n"
        "names = [m.name for m in pkgutil.walk_packages(core.__path__, 'participating_media.core.')]\n"
        "for n in names: importlib.import_module(n)\n"
        "from participating_media.core import methods; methods.all_methods()\n"
        "print(len(names))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert int(proc.stdout.split()[-1]) >= 10


def test_smoke_detail_has_detail_that_block_averaging_loses():
    """smoke_detail (128^3) against smoke (64^3) at the same physical block sizes
    (1/32, 1/16, 1/8 m): its wisps and holes make block averaging lose at least 1.5x more."""
    scene = builtin_scenes.build("smoke_detail")
    assert scene.media[0].density.data.shape == (130, 130, 130)  # 128^3 with the zero border
    from participating_media.core.analysis.scene_features import block_average_loss

    smoke, detail = builtin_scenes.smoke_density(64), builtin_scenes.smoke_detail_density(128)
    for k in (2, 4, 8):
        assert block_average_loss(detail, 2 * k) > 1.5 * block_average_loss(smoke, k), k
    assert np.isfinite(detail).all() and detail.min() == 0.0 and 1.0 <= detail.max() <= 1.5
