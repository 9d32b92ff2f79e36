"""cli.py --json (issue 11): for every subcommand the JSON is the only thing on stdout
(Blender's own messages go to stderr), and bad sizes, budgets and paths end in one
`error: ...` line with exit code 2, never a traceback."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli

ROOT = Path(__file__).resolve().parents[1]


def cli(*args):
    return run_cli(*args)


def only_json(proc):
    """stdout is exactly one line, and it parses."""
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout[:2000]
    return json.loads(lines[0])


def fx_vdb(tmp_path):
    pytest.importorskip("bpy")
    from participating_media.operators.vdb_io import write_vdb

    z, y, x = np.meshgrid(*(np.linspace(-1, 1, 8),) * 3, indexing="ij")
    data = np.clip(1 - (x**2 + y**2 + z**2), 0, None).astype(np.float32)
    return write_vdb(tmp_path / "fx.vdb", data, np.diag([0.25, 0.25, 0.25, 1.0]))


def test_info_json():
    assert only_json(cli("info", "--json"))["blender"].startswith("5.2")


def test_render_json_names_the_vdb_file_as_the_scene(tmp_path):
    line = only_json(cli("render", "--vdb", fx_vdb(tmp_path), "--method", "absorption", "--width", 12,
                         "--out", tmp_path / "v.exr", "--device", "cpu", "--json"))
    assert line["scene"] == "fx.vdb" and line["grid"] == "density" and line["film"] == "opaque"


def test_render_transparent_film_writes_the_transmittance_layer(tmp_path):
    from participating_media.operators.image_io import exr_channel_names, read_exr

    out_o, out_t = tmp_path / "o.exr", tmp_path / "t_####.exr"
    common = ("render", "--scene", "smoke", "--method", "raymarch", "--width", 16, "--steps", 16,
              "--light-steps", 4, "--device", "cpu", "--json")
    only_json(cli(*common, "--out", out_o))
    line = only_json(cli(*common, "--out", out_t, "--film", "transparent"))
    assert line["out"].endswith("t_0001.exr")  # '#' is the frame number (1 on the command line)
    names = exr_channel_names(line["out"])
    assert "Transmittance.G" in names
    opaque, clear = read_exr(out_o), read_exr(line["out"])
    rgb = clear[..., [names.index(c) for c in "RGB"]]
    T = clear[..., [names.index(f"Transmittance.{c}") for c in "RGB"]]
    assert np.all(opaque[..., 3] == 1.0)
    assert np.abs(rgb + T * 0.0 - opaque[..., :3]).max() < 1e-5  # smoke's world is black


def test_export_json(tmp_path):
    line = only_json(cli("export", "--scene", "fog_point", "--width", 8, "--out", tmp_path / "f.blend", "--json"))
    assert Path(line["out"]).is_file()


def test_sky_json_with_blend_keeps_blenders_messages_off_stdout(tmp_path):
    proc = cli("sky", "--width", 16, "--device", "cpu", "--out", tmp_path / "s.exr", "--blend", tmp_path / "s.blend",
               "--json")
    line = only_json(proc)
    assert line["blend"].endswith("s.blend") and "Saved" in proc.stderr


def test_demo_json(tmp_path):
    line = only_json(cli("demo", "--out", tmp_path / "demo", "--scenes", "fog_point", "--methods", "absorption",
                         "--size", 8, "--skies", "--json"))
    assert [r["method"] for r in line["rows"]] == ["absorption"] and Path(line["index"]).is_file()


def test_stability_and_bench_json_on_stdout(tmp_path):
    doc = only_json(cli("stability", "--methods", "absorption", "--json", "-"))
    assert doc["rows"] and all(r["method"] == "absorption" for r in doc["rows"])
    doc = only_json(cli("bench", "--scenes", "fog_point", "--methods", "absorption", "--width", 8, "--sweep-points",
                        1, "--no-flip", "--no-equal-error", "--json", "-", "--chart", tmp_path / "c.png"))
    assert any(r["method"] == "absorption" for r in doc["records"])


def test_unwritable_blend_outputs_are_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    for args in (("sky", "--width", 16, "--out", tmp_path / "s.exr", "--blend", tmp_path / "file" / "s.blend"),
                 ("export", "--scene", "fog_point", "--out", tmp_path / "file" / "f.blend")):
        proc = cli(*args, "--json")
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and proc.stdout == "", proc.stderr
        assert lines[-1].startswith("error: cannot create the output folder") and "Traceback" not in proc.stderr


@pytest.mark.parametrize("args,message", [
    (("--width", 100000), "--width 100000 exceeds"),
    (("--width", 20000, "--height", 20000), "20000x20000 render needs about"),
    (("--width", 0), "--width must be at least 1"),
    (("--budget-mib", 0), "--budget-mib must be more than 0"),
    (("--memory-limit-mib", 0), "--memory-limit-mib must be more than 0"),
    (("--out", "//x.exr"), "never been saved"),
    (("--out", "/proc/pm/x.exr"), "cannot create the output folder"),
    (("--out", "x.png"), "output must be an .exr file"),
])
def test_bad_sizes_budgets_and_paths_are_one_line(tmp_path, args, message):
    base = {"--out": tmp_path / "x.exr"}
    rest = list(args)
    if "--out" in rest:
        base.pop("--out")
    flat = [x for k, v in base.items() for x in (k, v)]
    proc = cli("render", "--scene", "smoke", "--method", "raymarch", *flat, *rest)
    # refused up front by the estimate (its message), not after allocating: no image was written
    assert proc.returncode == 2 and proc.stdout == ""
    assert not (tmp_path / "x.exr").exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], proc.stderr


def test_list_methods_exists():
    proc = cli("render", "--list-methods")
    assert proc.returncode == 0 and "raymarch" in proc.stdout
    assert "--list-methods" in cli("render", "--help").stdout
