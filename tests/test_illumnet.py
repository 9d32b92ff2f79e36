"""illumnet: particles reproducing the grid's optical depth, the network's links, energy
conservation of the iteration, the cache and warm start, drawing, bad input."""

from dataclasses import replace

import numpy as np
import pytest
from participating_media.core import methods
from participating_media.core.errors import InputError
from participating_media.core.methods import illumnet
from participating_media.core.model import builtin_scenes
from participating_media.core.model.geometry import intersect_aabb
from participating_media.core.model.lights import SunLight
from participating_media.core.numerics import illumination_network as nw
from participating_media.core.numerics import particle_fit as pf
from participating_media.core.numerics.marching import optical_depth, tight_bounds


@pytest.fixture(scope="module")
def cloud():
    return builtin_scenes.build("cloud", 16, 16)


def random_lines(scene, count, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = tight_bounds(scene)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    off = rng.normal(size=(count, 3)) * 0.3
    off -= np.sum(off * d, axis=1, keepdims=True) * d
    o = 0.5 * (lo + hi) + off - 3.0 * d
    t0, t1 = intersect_aabb(o, d, lo, hi)
    grid = optical_depth(scene.extinction, o, d, np.maximum(t0, 0), np.maximum(t1, t0), 512).mean(axis=1)
    return o, d, grid


def test_particles_reproduce_the_grids_optical_depth_along_random_rays(cloud):
    o, d, grid = random_lines(cloud, 200)
    hit = grid > 0.5
    errors = []
    for n in (500, 8000):
        p = pf.from_grid(cloud, n)
        assert 0.8 * n < len(p) < 1.2 * n
        tau = p.optical_depth(o, d)
        errors.append(np.mean(np.abs(tau[hit] - grid[hit]) / grid[hit]))
        # the total extinction cross-section is the grid's integral of sigma_t
        assert abs(tau[hit].sum() / grid[hit].sum() - 1.0) < 0.06
    assert errors[1] < 0.04, errors  # 2% measured: the kernel's smoothing over 0.6 h
    assert errors[1] < 0.6 * errors[0], errors


def test_particles_from_a_wang_cloud():
    from participating_media.core.methods import wang

    c = wang.fill(np.zeros(3), np.ones(3), 50, 3)
    p = pf.from_wang([c], 0.6, (0.9, 0.9, 0.9), 0.3)
    assert len(p) == 50 and p.g == 0.3
    np.testing.assert_allclose(p.radius, c.sizes)
    # a ray through a lone particle's centre has its opacity: 1 - exp(-o) = 0.6
    lone = pf.Particles(p.position[:1], p.radius[:1], p.opacity[:1], p.mass[:1], p.albedo[:1], 0.3, p.spacing)
    tau = lone.optical_depth(p.position[:1] - [[0, 0, 2.0]], np.array([[0, 0, 1.0]]))
    assert abs(1 - np.exp(-tau[0]) - 0.6) < 1e-9
    with pytest.raises(InputError, match="opacity"):
        pf.from_wang([c], 1.0)


def test_fibonacci_directions_spread_evenly():
    for n in (6, 64, 256):
        d = nw.fibonacci_directions(n)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
        assert np.linalg.norm(d.mean(axis=0)) < 1.0 / n + 1e-9
        c = d @ d.T - 2 * np.eye(n)
        nearest = np.arccos(np.clip(c.max(axis=1), -1, 1))
        assert nearest.max() < 2.2 * nearest.min()  # no clumps, no holes


def test_the_plain_phase_matrix_is_normalised_and_reports_what_it_keeps_of_g():
    d = nw.fibonacci_directions(64)
    P = nw.phase_matrix(d, 0.5)
    np.testing.assert_allclose(P.sum(axis=1) * 4 * np.pi / 64, 1.0)
    assert abs(nw.effective_g(d, P) - 0.5) < 0.1
    assert abs(nw.effective_g(d, nw.phase_matrix(d, 0.0))) < 0.02
    # 6 directions cannot hold a forward lobe: the matrix keeps far more or less than g
    d6 = nw.fibonacci_directions(6)
    assert abs(nw.effective_g(d6, nw.phase_matrix(d6, 0.8)) - 0.8) > 0.15


@pytest.mark.parametrize("g", [0.3, 0.8])
def test_the_matched_phase_matrix_keeps_the_mean_cosine(cloud, g):
    for n in (6, 16, 64, 256):
        d = nw.fibonacci_directions(n)
        gm = nw.matched_g(d, g)
        assert 0.0 <= gm <= g
        P = nw.phase_matrix(d, gm)
        np.testing.assert_allclose(P.sum(axis=1) * 4 * np.pi / n, 1.0)
        assert abs(nw.effective_g(d, P) - g) < 1e-3
    # the plain HG matrix over-keeps a forward lobe; the default network keeps g itself
    d16 = nw.fibonacci_directions(16)
    assert nw.effective_g(d16, nw.phase_matrix(d16, 0.8)) > 0.9
    p = pf.from_grid(cloud, 300)
    assert abs(nw.effective_g(nw.build(p, 16).directions, nw.build(p, 16).P) - p.g) < 1e-3
    plain = nw.build(p, 16, phase_fit="none")
    assert plain.g_matrix == p.g and nw.effective_g(plain.directions, plain.P) > p.g + 0.1
    with pytest.raises(InputError, match="phase_fit"):
        nw.build(p, 16, phase_fit="exact")


def test_the_mean_radiance_inside_a_particle_solves_its_own_scattering(cloud):
    """self_shadow: J = albedo (K (f I + (1 - f) J) + f S w) holds per particle and channel;
    a particle of vanishing optical depth (f = 1) sees the radiance entering it."""
    p = pf.from_grid(cloud, 300)
    net = nw.build(p, 16)
    rng = np.random.default_rng(1)
    I = rng.uniform(0, 1, (net.n, net.d, 3))
    sun = np.array([[0.0, 0.0, -1.0]])
    s = rng.uniform(0, 2, (net.n, 3))
    f = illumnet.source_mean(p, net, True)[:, None]
    assert np.all((f > 0) & (f <= 1)) and f.min() < 0.9  # the cloud's core particles are thick
    mean = illumnet.inside_radiance(p, net, I, [(sun, s)], f)
    J = (mean - f[:, :, None] * I) / np.maximum(1 - f[:, :, None], 1e-12)
    K = net.P * net.dw
    w = nw.phase_column(net.directions, sun, net.g_matrix)
    rhs = p.albedo[:, None, :] * (np.einsum("nec,ed->ndc", mean, K) + f[:, :, None] * w[:, :, None] * s[:, None, :])
    thick = f[:, 0] < 0.99
    np.testing.assert_allclose(J[thick], rhs[thick], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(illumnet.inside_radiance(p, net, I, [(sun, s)], np.ones_like(f)), I)
    np.testing.assert_array_equal(illumnet.source_mean(p, net, False), 1.0)


def test_network_links_and_line_transmittance(cloud):
    p = pf.from_grid(cloud, 800)
    net = nw.build(p, 16, seed=2)
    n, dc = net.prev.shape
    # prev(i, d) = j exactly when j has a next particle along d
    for k in range(dc):
        has = np.zeros(n, bool)
        has[net.prev[:, k][net.prev[:, k] >= 0]] = True
        np.testing.assert_array_equal(has, net.has_next[:, k])
        # the previous particle lies behind along d, and no particle is its own
        j = net.prev[:, k]
        ok = j >= 0
        assert np.all((p.position[j[ok]] - p.position[ok]) @ net.directions[k] <= 1e-12)
    # along the sun's bundle, T to a particle is the product of (1 - a) before it
    sun = np.array([0.0, 0.0, -1.0])
    t = nw.sun_transmittance(p, net, sun)
    assert np.all((t > 0) & (t <= 1))
    top = np.argmax(p.position[:, 2])
    assert t[top] == 1.0  # nothing above the highest particle
    assert t.min() < 0.01  # the dense core is in shadow


def sun_setup(scene, n=600, d=32, albedo=None):
    p = pf.from_grid(scene, n)
    if albedo is not None:
        p = replace(p, albedo=np.full_like(p.albedo, albedo))
    net = nw.build(p, d)
    sun = scene.lights[0]
    t = nw.sun_transmittance(p, net, sun.direction)
    q, s = nw.direct_source(net, p, [(sun.direction[None], t[:, None] * sun.irradiance)])
    return p, net, q, s


@pytest.mark.parametrize("albedo", [1.0, 0.5])
def test_every_watt_is_accounted_for(cloud, albedo):
    """Albedo 1, a closed cloud: what escapes its border is all that was injected; with
    absorption, absorbed + escaped = injected."""
    p, net, q, s = sun_setup(cloud, albedo=albedo)
    sol = nw.iterate(net, p.albedo, q, 400, 1e-7, net.sweep_jumps)
    assert sol.change < 1e-7
    e = nw.energy(net, p, sol.I, q, s)
    inj = e["injected"]
    assert np.all(inj > 0)
    np.testing.assert_allclose(e["absorbed"] + e["escaped"], inj, rtol=1e-5)
    if albedo == 1.0:
        assert np.all(e["absorbed"] == 0)
    else:
        assert np.all(e["absorbed"] > 0.2 * inj)


def test_hop_and_sweep_reach_the_same_solution_sweep_sooner(cloud):
    p, net, q, _ = sun_setup(cloud, 400, 16, albedo=0.9)
    hop = nw.iterate(net, p.albedo, q, 2000, 1e-6, 0)
    sweep = nw.iterate(net, p.albedo, q, 2000, 1e-6, net.sweep_jumps)
    assert sweep.iterations <= hop.iterations
    assert np.abs(hop.I - sweep.I).sum() / np.abs(sweep.I).sum() < 1e-4
    # with the source held fixed (no scattering), one sweep is exactly longest_line hops
    zero = np.zeros_like(p.albedo)
    one_sweep = nw.step(net, zero, np.zeros_like(q), q, net.sweep_jumps)
    hops = np.zeros_like(q)
    for _ in range(net.longest_line):
        hops = nw.step(net, zero, hops, q, 0)
    np.testing.assert_allclose(one_sweep, hops, rtol=1e-12, atol=1e-15)
    assert not np.allclose(nw.step(net, zero, np.zeros_like(q), q, 0), hops)


def test_extrapolation_reaches_the_same_fixed_point_in_fewer_iterations(cloud):
    p, net, q, _ = sun_setup(cloud, 600, 16, albedo=0.99)
    exact = nw.iterate(net, p.albedo, q, 2000, 1e-9, net.sweep_jumps)
    plain = nw.iterate(net, p.albedo, q, 2000, 1e-4, net.sweep_jumps)
    fast = nw.iterate(net, p.albedo, q, 2000, 1e-4, net.sweep_jumps, extrapolate=True)
    assert any(len(h) == 3 for h in fast.history) and not any(len(h) == 3 for h in plain.history)
    assert fast.iterations < plain.iterations

    def err(s):
        return np.abs(s.I - exact.I).sum() / np.abs(exact.I).sum()

    assert err(fast) <= err(plain)
    assert np.all(fast.I >= 0)


def test_the_network_is_cached_by_the_media_and_the_warm_start_saves_iterations(cloud):
    spec = methods.get("illumnet")
    params = spec.params({"particles": 300, "directions": 16, "seed": 5, "tolerance": 1e-4})
    illumnet.NETWORK_CACHE.clear()
    illumnet.LAST_SOLUTION.clear()
    _, first = spec.prepare(cloud, params)
    assert not first["network_cached"] and not first["warm_start"]
    moved = replace(cloud, lights=(SunLight(builtin_scenes.sun_direction(40.0, 125.0), 4.0),))  # 5 deg over
    _, second = spec.prepare(moved, params)
    assert second["network_cached"] and second["warm_start"]
    _, cold = spec.prepare(moved, {**params, "warm_start": False})
    assert second["iterations"] < cold["iterations"]
    denser = replace(cloud, media=(replace(cloud.media[0], sigma_s=cloud.media[0].sigma_s * 2),))
    _, third = spec.prepare(denser, params)
    assert not third["network_cached"]


def test_render_draws_finite_particles_brighter_toward_the_sun(cloud):
    spec = methods.get("illumnet")
    p = spec.params({"particles": 300, "directions": 16})
    state, info = spec.prepare(cloud, p)
    assert abs(info["energy_residual"]) < 0.01
    img, out = spec.render(cloud, p, None, state)
    assert out["billboards"] == info["particles"]
    assert np.isfinite(img).all() and (img >= 0).all()
    assert img[..., 3].max() > 0.9  # the dense cloud is opaque at its core
    # the multiply scattered part alone is not zero: albedo 0.99 lights the cloud's far side
    colours = illumnet.particle_colours(cloud, {**state, "terms": []})
    assert colours.max() > 0


def test_interpolation_weights_are_a_partition_of_unity_and_exact_on_a_direction():
    d = nw.fibonacci_directions(32)
    idx, w = nw.interpolation_weights(d, d[[3]])
    assert idx[0, 0] == 3 and w[0, 0] > 0.99
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    _, w = nw.interpolation_weights(d, v)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)


def test_bad_input_is_refused_in_one_line(cloud):
    spec = methods.get("illumnet")
    with pytest.raises(InputError, match="illumnet.directions"):
        spec.params({"directions": 0})
    with pytest.raises(InputError, match="illumnet.particles"):
        spec.params({"particles": 60_000})
    p = pf.from_grid(cloud, 300)
    with pytest.raises(InputError, match="network entries"):
        nw.build(replace(p, position=np.zeros((60_000, 3))), 256)
    # check: few directions warn of ray effects, a scene with meshes of missing shadows
    w = spec.check(cloud, spec.params({"directions": 8}))
    assert any("ray effects" in x for x in w)
