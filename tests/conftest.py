"""Test setup: import the repository root as the package ``participating_media``.

Fixtures:
- ``gpu``: a GPU context, or a skip that states the probe's reason;
- ``shared``: the ../shared folder beside the clone, or a skip saying it is absent;
- ``tmp_user_resources``: a temporary BLENDER_USER_RESOURCES for extension installs;
- ``blank``: an empty factory-settings Blender file with the extension registered (the
  context), unregistered afterwards.

Shared helpers (the image metric, scenes built by script) are in ``helpers.py``.
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/helpers.py as ``helpers``
from cli import load_package

load_package()


def pytest_configure(config):
    os.environ.setdefault("PYTHONHASHSEED", "0")


@pytest.fixture(scope="session")
def gpu():
    from participating_media.gpu_shaders import runtime

    status = runtime.ensure_context()
    if not status.available:
        pytest.skip(f"no GPU context here: {status.reason}")
    return status


@pytest.fixture(scope="session")
def shared():
    path = ROOT.parent / "shared"
    if not (path / "data").is_dir():
        pytest.skip(f"{path} is absent (the real-world test data lives there)")
    return path


@pytest.fixture
def tmp_user_resources(tmp_path, monkeypatch):
    monkeypatch.setenv("BLENDER_USER_RESOURCES", str(tmp_path / "blender_user"))
    return tmp_path / "blender_user"


@pytest.fixture
def blank():
    import bpy
    import participating_media as pm

    bpy.ops.wm.read_factory_settings(use_empty=True)
    pm.register()
    yield bpy.context
    pm.unregister()
