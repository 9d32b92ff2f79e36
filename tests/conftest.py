"""Test setup: import the repository root as the package ``participating_media``.

Fixtures:
- ``gpu``: a GPU context, or a skip that states the probe's reason;
- ``shared``: the ../shared folder beside the clone, or a skip saying it is absent;
- ``tmp_user_resources``: a temporary BLENDER_USER_RESOURCES for extension installs.
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from cli import load_package  # noqa: E402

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
