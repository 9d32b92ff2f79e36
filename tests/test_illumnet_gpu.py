"""illumnet on the GPU: the same iterations as the numpy core (device asserted), the same
image within 1% relative RMSE, and the solution itself within float32 rounding."""

import numpy as np
import pytest
from helpers import rel_rmse
from participating_media.core import methods
from participating_media.core.methods import illumnet
from participating_media.core.model import builtin_scenes
from participating_media.core.numerics import illumination_network as nw


@pytest.mark.parametrize("transport,directions", [("sweep", 24), ("hop", 24), ("sweep", 6), ("hop", 10)])
def test_gpu_iteration_matches_numpy(gpu, transport, directions):
    from participating_media.gpu_shaders import illumnet as gpu_illumnet

    sc = builtin_scenes.build("cloud", 16, 16)
    spec = methods.get("illumnet")
    # 1500 particles: several texture rows, a partly used last row; D = 6 and 10 leave the
    # scatter pass's last group of four directions partly used
    p = spec.params({"particles": 1500, "directions": directions, "transport": transport, "iterations": 12,
                     "tolerance": 0.0, "warm_start": False})
    parts, net, _, _ = illumnet.network(sc, p)
    q, _ = nw.direct_source(net, parts, illumnet.light_terms(sc, parts, net, p))
    jumps = net.sweep_jumps if transport == "sweep" else 0
    cpu = nw.iterate(net, parts.albedo, q, 12, 0.0, jumps)
    gpu_sol = nw.iterate(net, parts.albedo, q, 12, 0.0, jumps,
                         stepper=gpu_illumnet.stepper_for(net, parts.albedo, q, jumps))
    assert cpu.iterations == gpu_sol.iterations == 12
    assert np.abs(gpu_sol.I - cpu.I).sum() / np.abs(cpu.I).sum() < 1e-4


def test_gpu_image_matches_numpy_within_one_percent(gpu):
    from participating_media.operators import pipeline

    sc = builtin_scenes.build("cloud", 24, 24)
    p = {"particles": 800, "directions": 32, "warm_start": False, "iteration_device": "gpu"}
    c = pipeline.render(sc, "illumnet", "cpu", p)
    g = pipeline.render(sc, "illumnet", "gpu", p)
    assert c.device == "cpu" and g.device == "gpu", g.warnings
    assert c.one_time["iteration_device"] == "cpu" and g.one_time["iteration_device"] == "gpu"
    assert c.one_time["iterations"] == g.one_time["iterations"]
    m = c.image[..., 3] > 1e-4
    assert m.sum() > 50
    assert rel_rmse(g.image, c.image, m) < 0.01


def test_auto_iterates_on_the_faster_device_measured_once_per_network(gpu):
    from participating_media.operators import pipeline

    sc = builtin_scenes.build("cloud", 16, 16)
    p = {"particles": 400, "directions": 16, "warm_start": False, "iterations": 8, "tolerance": 0.0}
    illumnet.DEVICE_CHOICE.clear()
    pipeline.STATES.clear()
    first = pipeline.render(sc, "illumnet", "gpu", p)
    assert first.device == "gpu"
    dev, trial = first.one_time["iteration_device"], first.one_time["device_trial"]
    assert set(trial) == {"gpu", "cpu"} and all(t > 0 for t in trial.values())
    assert dev == min(trial, key=trial.get)
    assert len(illumnet.DEVICE_CHOICE) == 1
    pipeline.STATES.clear()
    again = pipeline.render(sc, "illumnet", "gpu", {**p, "seed": 0})
    assert again.one_time["iteration_device"] == dev and again.one_time["device_trial"] == trial
    assert len(illumnet.DEVICE_CHOICE) == 1
    # the choice changes where the iteration runs, not its result
    forced = pipeline.render(sc, "illumnet", "gpu", {**p, "iteration_device": "gpu" if dev == "cpu" else "cpu"})
    m = again.image[..., 3] > 1e-4
    assert rel_rmse(forced.image, again.image, m) < 0.01
