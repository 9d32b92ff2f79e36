"""The built zip passes Blender's validation, installs and enables inside the bpy module
from a temporary user folder, and registers and unregisters cleanly."""

import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    sys.path.insert(0, str(ROOT / "tools"))
    import build_zip

    return build_zip.build(tmp_path_factory.mktemp("dist"))


def test_zip_contents(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "wheels/colour_science-0.4.7-py3-none-any.whl" in names
    assert "gpu_shaders/absorption.glsl" in names and "core/model/scene.py" in names
    for excluded in (".venv/", "tests/", "__pycache__/", "out/", ".git/"):
        assert not any(n.startswith(excluded) or f"/{excluded}" in n for n in names), excluded
    assert not any(n.endswith(".pyc") for n in names)


def test_install_enable_register_unregister(built_zip, tmp_user_resources):
    script = textwrap.dedent(f"""
        import bpy
        import addon_utils
        r = bpy.ops.extensions.package_install_files(filepath={str(built_zip)!r}, repo="user_default",
                                                     enable_on_install=True)
        assert r == {{"FINISHED"}}, r
        mod = "bl_ext.user_default.participating_media"
        assert addon_utils.check(mod) == (True, True), addon_utils.check(mod)
        assert hasattr(bpy.types.Scene, "participating_media")
        assert "PM_PT_main" in dir(bpy.types)
        settings = bpy.context.scene.participating_media
        assert set(["params_raymarch", "params_absorption", "params_analytic"]) <= set(dir(settings))
        assert settings.params_raymarch.steps == 128 and settings.params_raymarch.offset == "midpoint"
        # the factory scene has a camera but no volume: the operator says so and changes nothing
        n_images = len(bpy.data.images)
        try:
            bpy.ops.participating_media.render(method="absorption", device="cpu", width=8, height=8)
            raise AssertionError("rendered a scene without volume")
        except RuntimeError as exc:  # an operator's ERROR report, in background mode
            assert "the scene has no volume" in str(exc), exc
        assert settings.last_report == "error: the scene has no volume (no medium to render)", settings.last_report
        assert len(bpy.data.images) == n_images
        import colour  # the bundled wheel is importable
        addon_utils.disable(mod)
        assert not hasattr(bpy.types.Scene, "participating_media")
        assert "PM_PT_main" not in dir(bpy.types)
        addon_utils.enable(mod)
        assert hasattr(bpy.types.Scene, "participating_media")
        print("EXTENSION_OK")
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=False)
    assert "EXTENSION_OK" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert (tmp_user_resources / "extensions" / "user_default" / "participating_media").is_dir()
