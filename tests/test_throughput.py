"""The GPU throughput probe (gpu_shaders/throughput.py, ``cli.py info --probe``)."""

import json

import numpy as np
from helpers import run_cli


def test_probe_measures_positive_rates_on_the_gpu(gpu):
    from participating_media.gpu_shaders import throughput

    t = throughput.measure(size=64, count=64, repeats=1)
    assert t.device == "gpu"
    assert np.isfinite(t.fetches_per_second) and t.fetches_per_second > 1e5
    assert np.isfinite(t.flops_per_second) and t.flops_per_second > 1e6


def test_info_probe_prints_the_rates(gpu):
    proc = run_cli("info", "--probe", "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert info["fetches_per_second"] > 0 and info["flops_per_second"] > 0
