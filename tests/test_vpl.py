"""``vpl``: VPL generation, the clamped gather and its compensation, interleaving, GPU
against numpy (core/methods/vpl.py, core/numerics/vpl_generation.py, vpl_gather.py)."""

import numpy as np
import pytest
from participating_media.core.methods import get
from participating_media.core.model import builtin_scenes
from participating_media.core.model.camera import Camera
from participating_media.core.model.lights import PointLight
from participating_media.core.model.media import BoxDensity, Medium
from participating_media.core.model.scene import Scene
from participating_media.core.numerics import vpl_gather, vpl_generation

SPEC = get("vpl")


def infinite_fog(sigma_t=1.0, albedo=0.8, half=40.0, light=True):
    """A homogeneous isotropic box 2 half mean free paths wide (infinite for the VPLs:
    e^-40 of the light leaves it), a point light of intensity 1 W/sr at its centre."""
    med = Medium(BoxDensity(np.full(3, -half), np.full(3, half)), sigma_s=albedo * sigma_t,
                 sigma_a=(1 - albedo) * sigma_t, g=0.0)
    cam = Camera.look_at((0.0, -2.0, 0.0), (0.0, 0.0, 0.0), np.radians(40.0), 8, 8)
    lights = (PointLight(np.zeros(3), (1.0, 1.0, 1.0)),) if light else ()
    return Scene(cam, lights, (med,), name="infinite fog")


def test_generation_is_seeded_and_reproducible():
    sc = builtin_scenes.build("smoke", 8, 8)
    a = vpl_generation.generate(sc, 300, seed=3)
    b = vpl_generation.generate(sc, 300, seed=3)
    c = vpl_generation.generate(sc, 300, seed=4)
    assert len(a) >= 300 and len(a) == len(b)
    assert np.array_equal(a.position, b.position) and np.array_equal(a.flux, b.flux)
    assert len(c) != len(a) or not np.array_equal(a.position, c.position)


def test_generation_conserves_energy_in_an_infinite_medium():
    """A point light of power 4 pi I in an infinite medium of albedo a: the first vertices
    carry a 4 pi I, all vertices sum_n a^n 4 pi I = a / (1 - a) 4 pi I."""
    a = 0.8
    sc = infinite_fog(albedo=a)
    v = vpl_generation.generate(sc, 20000, seed=1)
    first = v.flux[v.depth == 1, 0].sum()
    total = v.flux[:, 0].sum()
    power = 4 * np.pi
    n = v.paths
    # analog tracking: each path's first vertex weighs the same, binomial noise
    assert abs(first / (a * power) - 1) < 4 * np.sqrt((1 - a) / (a * n))
    assert abs(total / (a / (1 - a) * power) - 1) < 0.05
    assert np.all(v.sigma_t == pytest.approx(1.0))


def received_fraction(clamp, sigma_t=1.0, albedo=0.8, compensate=False):
    """Share of one isotropic VPL's power (1 W at the origin of an infinite medium) that the
    gather's in-scattered light integrates to over space, divided by the albedo: a radial
    quadrature of gather_points' output, (4 pi)^2 / a \\int S r^2 dr (1 unclamped).
    With ``compensate`` the compensation term of march_indirect (no direct light) is added."""
    sc = infinite_fog(sigma_t, albedo, light=False)
    v = vpl_generation.VPLSet(np.zeros((1, 3)), np.ones((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.zeros(1),
                              np.array([sigma_t]), np.ones(1, np.int64), 1)
    # log-spaced shells from 1e-4 mean free paths to 30, midpoint rule in log r
    edges = np.geomspace(1e-4, 30.0, 4001) / sigma_t
    r = np.sqrt(edges[1:] * edges[:-1])
    dr = np.diff(edges)
    x = np.stack([r, np.zeros_like(r), np.zeros_like(r)], axis=-1)
    d = np.broadcast_to([0.0, 1.0, 0.0], x.shape).copy()
    S, J = vpl_gather.gather_points(sc, x, d, v, clamp, 1)
    if compensate and clamp > 0:
        af = albedo * vpl_gather.clamp_loss(clamp)
        S = S + af * J / (1 - af)
    # 4 pi r^2 dr the shell, 4 pi the camera phase integrated over directions
    return float(16 * np.pi**2 / albedo * np.sum(S[:, 0] * r * r * dr))


@pytest.mark.parametrize("x", [0.01, 0.03, 0.1, 0.3, 1.0])
def test_clamped_energy_loss_matches_f(x):
    """Loss 1 - E_clamped / E_unclamped against f(x) = 1 - e^-x - (2 - e^-x (x^2+2x+2)) / x^2."""
    full = received_fraction(0.0)
    assert full == pytest.approx(1.0, abs=2e-3)  # the quadrature itself
    loss = 1.0 - received_fraction(x) / full
    f = float(vpl_gather.clamp_loss(x))
    assert loss == pytest.approx(f, rel=0.10), (x, loss, f)


def test_clamp_loss_closed_form_values():
    f = vpl_gather.clamp_loss(np.array([1e-4, 0.01, 0.1, 1.0]))
    assert f[0] == pytest.approx(2e-4 / 3, rel=1e-3)
    assert f[1] == pytest.approx(0.0066, rel=0.01)
    assert f[3] == pytest.approx(0.4715, abs=1e-3)


def test_measured_losses_printed():
    """The measured losses beside f (printed for the README; asserted above)."""
    full = received_fraction(0.0)
    for x in (0.01, 0.03, 0.1, 0.3, 1.0):
        loss = 1 - received_fraction(x) / full
        print(f"x={x:g}: measured loss {loss:.5f}, f(x) {float(vpl_gather.clamp_loss(x)):.5f}")
    assert full == pytest.approx(1.0, abs=2e-3)


def uniform_sources(x, albedo=0.8, half=8.0, side=28, seed=0):
    """An infinite homogeneous medium at equilibrium: VPLs on a jittered side^3 lattice
    filling a box of half-width ``half`` mean free paths (source density n Phi / (4 pi)
    W/(m^3 sr), Phi = 1 W), gathered with clamp ``x`` at 128 points within 2 mfp of the
    centre. Returns (unclamped expectation a j, clamped J_c, compensated J) as channel-0
    means over the points. At equilibrium the direct source is j_d = (1 - a) j."""
    rng = np.random.default_rng(seed)
    sc = infinite_fog(1.0, albedo, half=half + 2.0, light=False)
    cell = 2 * half / side
    g = (np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3) + rng.random((side**3, 3)))
    pos = -half + cell * g
    k = len(pos)
    v = vpl_generation.VPLSet(pos, np.ones((k, 3)), np.tile([0.0, 0.0, 1.0], (k, 1)), np.zeros(k), np.ones(k),
                              np.ones(k, np.int64), 1)
    pts = rng.uniform(-2.0, 2.0, (128, 3))
    d = np.tile([0.0, 1.0, 0.0], (128, 1))
    _, J = vpl_gather.gather_points(sc, pts, d, v, x, 1)
    j = 1.0 / cell**3 / (4 * np.pi)
    af = albedo * float(vpl_gather.clamp_loss(x)) if x > 0 else 0.0
    comp = J + af * ((1 - albedo) * j + J) / (1 - af)
    return albedo * j, float(J[:, 0].mean()), float(comp[:, 0].mean())


@pytest.mark.parametrize("x", [0.1, 0.3, 1.0])
def test_compensation_removes_most_of_the_clamped_energy(x):
    """In an infinite homogeneous medium the clamped gather loses f(x) of the VPL light (here
    measured against the exact a j); the compensation brings back at least half of it."""
    exact, clamped, compensated = uniform_sources(x)
    loss = 1 - clamped / exact
    left = abs(1 - compensated / exact)
    print(f"x={x}: loss {loss:.4f} (f {float(vpl_gather.clamp_loss(x)):.4f}), after compensation {left:.4f}")
    assert loss == pytest.approx(float(vpl_gather.clamp_loss(x)), rel=0.15)
    assert left <= 0.5 * loss


@pytest.mark.parametrize("name,extra", [("smoke", {"interleave": 1}), ("cloud", {"interleave": 2, "clamp": 1.0, "isotropic_from": 4}),
                                        ("fog_point", {"compensate": False, "interleave": 1}),
                                        ("smoke", {"interleave": 2, "indirect_scale": 3}),
                                        ("smoke", {"vpls": 2500, "gather_steps": 2, "steps": 8, "interleave": 1})])
def test_gpu_gather_matches_numpy(gpu, name, extra):
    """The same VPL set (the numpy core's prepared state) gathered on the GPU, device asserted."""
    from helpers import rel_rmse
    from participating_media.operators import pipeline

    sc = builtin_scenes.build(name, 16, 16)
    p = {"vpls": 256, "gather_steps": 8, **extra}  # 2500 VPLs: three texture rows
    c = pipeline.render(sc, "vpl", "cpu", p)
    g = pipeline.render(sc, "vpl", "gpu", p)
    assert c.device == "cpu" and g.device == "gpu", g.warnings
    direct = pipeline.render(sc, "raymarch", "cpu", {k: v for k, v in SPEC.params(p).items()
                                                     if k in get("raymarch").defaults})
    assert c.image[..., :3].mean() > 1.1 * direct.image[..., :3].mean()  # the gather adds light
    m = c.image[..., 3] > 1e-4
    assert rel_rmse(g.image, c.image, m) < 0.01


def test_a_fixed_seed_gives_the_same_image_twice():
    from participating_media.core.methods.contract import run_numpy

    sc = builtin_scenes.build("smoke", 12, 12)
    p = SPEC.params({"vpls": 128, "gather_steps": 6, "interleave": 2})
    a, _ = run_numpy(SPEC, sc, p)
    b, _ = run_numpy(SPEC, sc, p)
    c, _ = run_numpy(SPEC, sc, dict(p, vpl_seed=1))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def turned(scene, degrees):
    """The scene seen by its camera turned about the world z axis through the eye."""
    import dataclasses

    cam = scene.camera
    a = np.radians(degrees)
    rot = np.array([[np.cos(a), -np.sin(a), 0, 0], [np.sin(a), np.cos(a), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    m = cam.to_world.copy()
    m[:3, :3] = rot[:3, :3] @ m[:3, :3]
    return dataclasses.replace(scene, camera=dataclasses.replace(cam, to_world=m))


def two_view_difference(method, params, scene, second=None):
    """Relative RMSE between the views (the second with ``second`` parameters, if given)."""
    from helpers import rel_rmse
    from participating_media.core.methods.contract import run_numpy

    spec = get(method)
    p = spec.params(params)
    state = spec.prepare(scene, p)[0] if spec.prepare else None
    a = run_numpy(spec, scene, p, state=state)[0]
    p2 = spec.params({**params, **(second or {})})
    b = run_numpy(spec, turned(scene, 0.5), p2, state=None if second else state)[0]
    return rel_rmse(b, a, a[..., 3] > 1e-3)


def test_two_views_half_a_degree_apart_are_as_stable_as_the_references():
    """A fixed VPL set, interleaving anchored to the world: two views 0.5 deg apart differ by
    no more than the path tracer's images of the same two views (plus 1%)."""
    sc = builtin_scenes.build("smoke", 16, 16)
    ref = two_view_difference("reference", {"spp": 256, "target_noise": 0.0}, sc)
    p = {"vpls": 512, "gather_steps": 16, "interleave": 2}
    ours = two_view_difference("vpl", p, sc)
    redrawn = two_view_difference("vpl", p, sc, {"vpl_seed": 1})  # VPLs re-drawn per view: flicker
    print(f"two views 0.5 deg apart: vpl {ours:.4f} (VPLs re-drawn: {redrawn:.4f}), reference {ref:.4f}")
    assert ours <= ref + 0.01
    assert ours < redrawn


def test_homogeneity_is_one_inside_a_homogeneous_medium_and_falls_at_its_edge():
    """h: 1 where the medium is homogeneous within r_c, about 1/2 on a face of a box (the probes
    outside find no medium), 0 outside; the compensation scales with it."""
    sc = infinite_fog(sigma_t=2.0, half=1.0, light=False)  # a 2 m box, sigma_t 2: r_c 0.05 m at clamp 0.1
    x = np.array([[0.0, 0.0, 0.0], [0.97, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.5]])
    sig = sc.extinction(x).mean(axis=-1)
    h = vpl_gather.homogeneity(sc, x, sig, 0.1)
    assert h[0] == pytest.approx(1.0) and h[1] == pytest.approx(1.0)  # 0.03 m from the face: probes reach 0.025
    assert 0.4 < h[2] < 0.7  # on the face
    assert 0.0 < h[3] < h[2]  # a corner: most probes outside
    assert h[4] == 0.0  # outside: no medium, no compensation
    assert vpl_gather.homogeneity(sc, x, sig, 1.0)[1] < 1.0  # a wider clamp reaches past the face


def test_reduced_camera_keeps_the_frustum_and_the_upsampling_keeps_a_smooth_image():
    """The indirect pass's camera sees the same directions at 1/s of the pixels; a smooth
    field sampled at its pixels and upsampled matches the field at the image's pixels, and
    the opacity guide keeps the light off pixels the medium does not cover."""
    cam = Camera.look_at((0.0, -4.0, 0.0), (0.0, 0.0, 0.0), np.radians(50.0), 40, 30)
    low = vpl_gather.reduced_camera(cam, 4)
    assert (low.width, low.height) == (10, 8)
    assert vpl_gather.reduced_camera(cam, 1) is cam and vpl_gather.reduced_camera(cam.crop(0, 0, 8, 8), 2).width == 8

    def field(c):
        d = c.rays()[1]
        return np.stack([1 + d[..., 0], 1 + d[..., 2], 1 + d[..., 0] * d[..., 2]], axis=-1)

    full_alpha = np.ones((30, 40))
    up = vpl_gather.upsample(field(low), np.ones((8, 10)), low, cam, full_alpha)
    inner = (slice(4, -4), slice(4, -4))  # bilinear inside; the border rows extrapolate flat
    assert np.abs(up[inner] - field(cam)[inner]).max() < 2e-3
    # the medium only on the left half: the guide keeps the right half dark and the left's mean source
    la = np.zeros((8, 10))
    la[:, :5] = 1.0
    fa = np.zeros((30, 40))
    fa[:, :20] = 1.0
    up = vpl_gather.upsample(np.ones((8, 10, 3)) * la[..., None], la, low, cam, fa)
    assert np.all(up[:, 20:] == 0.0)
    assert np.allclose(up[:, :20], 1.0)  # no darkening toward the edge (plain bilinear: 0.5 at it)


@pytest.mark.slow
def test_compensated_pixels_are_no_brighter_than_the_unclamped_estimate_beyond_its_noise(gpu):
    """smoke 24x24, 1024 VPLs, 16 VPL seeds each of the default clamp (0.1 mean free paths,
    compensated) and of no clamp: per pixel the difference of the means over their standard
    errors, z; at most 2 of the medium's ~157 pixels above z = 3 (Student's t with 15 degrees of
    freedom leaves about 0.7 there by chance). Without the homogeneity factor 26 pixels were, all
    on the silhouette, 2-5% bright: there are no VPLs outside the medium."""
    from participating_media.operators import pipeline

    sc = builtin_scenes.build("smoke", 24, 24)
    base = {"vpls": 1024, "interleave": 1, "gather_steps": 16, "transmittance_steps": 4, "steps": 32,
            "light_steps": 16}
    comp, free = [], []
    for seed in range(16):
        c = pipeline.render(sc, "vpl", "gpu", {**base, "vpl_seed": seed})
        u = pipeline.render(sc, "vpl", "gpu", {**base, "vpl_seed": seed, "clamp": 0.0, "compensate": False})
        assert c.device == "gpu" and u.device == "gpu"
        comp.append(c.image[..., :3].mean(axis=-1))
        free.append(u.image[..., :3].mean(axis=-1))
    comp, free = np.array(comp), np.array(free)
    m = c.image[..., 3] > 1e-2
    se = np.sqrt(comp.var(axis=0, ddof=1) / len(comp) + free.var(axis=0, ddof=1) / len(free))
    z = (comp.mean(axis=0) - free.mean(axis=0)) / np.maximum(se, 1e-30)
    ratio = comp.mean(axis=0)[m].sum() / free.mean(axis=0)[m].sum()
    print(f"compensated against unclamped: {int((z[m] > 3).sum())} of {int(m.sum())} pixels above z = 3 "
          f"(max z {z[m].max():.2f}), means {ratio:.4f}x")
    assert int((z[m] > 3).sum()) <= 2
    assert 0.98 < ratio < 1.02


def test_deep_vpls_emit_isotropically_from_the_given_vertex():
    sc = builtin_scenes.build("cloud", 8, 8)
    v = vpl_generation.generate(sc, 400, seed=2)
    assert v.depth.max() > 4 and np.all(v.g > 0.5)  # the cloud's g 0.8, paths of many vertices
    e = vpl_gather.emitting(v, 4)
    assert np.all(e.g[v.depth >= 4] == 0.0) and np.array_equal(e.g[v.depth < 4], v.g[v.depth < 4])
    assert np.array_equal(e.position, v.position) and np.array_equal(e.flux, v.flux)
    assert vpl_gather.emitting(v, 0) is v


def test_an_early_isotropic_vertex_is_warned():
    sc = builtin_scenes.build("cloud", 8, 8)  # g 0.8: directions spread after about 5 scatterings
    assert any("isotropic_from=3" in w for w in SPEC.check(sc, SPEC.params({"isotropic_from": 3})))
    assert not any("isotropic_from" in w for w in SPEC.check(sc, SPEC.params({"isotropic_from": 8})))
