"""cli.py as a user runs it: info, render to EXR with a JSON line, and clear errors."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, env=None):
    return run_cli(*args, env=env)


def test_info_reports_versions_and_gpu():
    proc = cli("info", "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert info["blender"].startswith("5.2") and info["openvdb"].startswith("13")
    assert info["python"].startswith("3.13")
    assert info["gpu"] == bool(info["gpu_backend"])
    if not info["gpu"]:
        assert info["gpu_reason"]


def test_render_builtin_scene_writes_exr_and_json(tmp_path):
    out = tmp_path / "smoke.exr"
    proc = cli("render", "--scene", "smoke", "--method", "absorption", "--out", str(out),
               "--width", "32", "--height", "24", "--steps", "32", "--json")
    assert proc.returncode == 0, proc.stderr
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    assert {"method", "device", "seconds", "out"} <= set(line)
    assert line["method"] == "absorption" and line["out"] == str(out) and line["seconds"] > 0
    from participating_media.operators.image_io import read_exr

    img = read_exr(out)
    assert img.shape == (24, 32, 4) and img[..., 3].max() > 0.5


def test_render_vdb_with_default_camera(tmp_path, shared):
    out = tmp_path / "v.exr"
    proc = cli("render", "--vdb", str(shared / "data" / "smoke.vdb"), "--method", "absorption",
               "--out", str(out), "--width", "32", "--device", "cpu", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["device"] == "cpu"


def test_forced_cpu_says_why(tmp_path):
    import os

    env = {**os.environ, "PM_DEVICE": "cpu"}
    proc = cli("render", "--scene", "cloud", "--method", "absorption", "--out", str(tmp_path / "c.exr"),
               "--width", "16", "--device", "auto", "--json", env=env)
    assert proc.returncode == 0, proc.stderr
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    assert line["device"] == "cpu" and any("PM_DEVICE=cpu" in w for w in line["warnings"])
    assert "warning: no GPU" in proc.stderr
    # an explicit --device gpu does not fall back: one line saying why, exit 2
    proc = cli("render", "--scene", "cloud", "--method", "absorption", "--out", str(tmp_path / "g.exr"),
               "--width", "16", "--device", "gpu", env=env)
    assert proc.returncode == 2 and not (tmp_path / "g.exr").exists()
    assert proc.stderr.strip().splitlines() == ["error: absorption cannot run on the GPU: no GPU: PM_DEVICE=cpu is set"]


@pytest.mark.parametrize("args, message", [
    (["--vdb", "/nonexistent.vdb"], "no such file"),
    (["--scene", "smoke", "--method", "nope"], "unknown method"),
    (["--scene", "smoke", "--steps", "0"], "absorption.steps takes int in [1, 1000000], got 0"),
    (["--scene", "smoke", "--spp", "4"], "unrecognized arguments: --spp 4"),
    (["--scene", "smoke", "--width", "0"], "at least 1"),
    (["--scene", "smoke", "--param", "bogus=1"], "no parameter 'bogus'"),
])
def test_bad_input_is_one_clear_line(tmp_path, args, message):
    base = ["render", "--out", str(tmp_path / "x.exr")]
    if "--method" not in args:
        base += ["--method", "absorption"]
    proc = cli(*base, *args)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_not_an_exr_output_is_refused(tmp_path):
    proc = cli("render", "--scene", "smoke", "--method", "absorption", "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 2 and ".exr" in proc.stderr


def test_vec3_only_vdb_is_refused(tmp_path):
    from participating_media.operators.vdb_io import openvdb_module

    vdb = openvdb_module()
    g = vdb.Vec3SGrid()
    g.name = "v"
    g.getAccessor().setValueOn((0, 0, 0), (1.0, 2.0, 3.0))
    vdb.write(str(tmp_path / "v.vdb"), grids=[g])
    proc = cli("render", "--vdb", str(tmp_path / "v.vdb"), "--method", "absorption", "--out", str(tmp_path / "x.exr"))
    assert proc.returncode == 2 and "no Float or Double grid" in proc.stderr


def test_demo_gallery(tmp_path):
    proc = cli("demo", "--out", str(tmp_path), "--size", "24", "--methods", "absorption", "--skies", "preetham")
    assert proc.returncode == 0, proc.stderr
    from participating_media.core.model import builtin_scenes

    for scene in builtin_scenes.BUILTIN:
        assert (tmp_path / f"{scene}_absorption.exr").is_file()
        assert (tmp_path / f"{scene}_absorption.png").is_file()
    assert (tmp_path / "sky_preetham.exr").is_file()
    assert "| smoke | absorption |" in (tmp_path / "index.md").read_text()
    np.testing.assert_equal(len(json.loads((tmp_path / "demo.json").read_text())), len(builtin_scenes.BUILTIN) + 1)
    # one page of the whole gallery, linked from the index
    assert (tmp_path / "contact_sheet.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "(contact_sheet.png)" in (tmp_path / "index.md").read_text()
