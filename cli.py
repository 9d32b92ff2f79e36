#!/usr/bin/env python3
"""Participating Media command line.

    .venv/bin/python cli.py <command> ...        (Blender as a Python module)
    blender -b -P cli.py -- <command> ...        (inside the Blender executable)

Run ``cli.py --help`` for the commands. Errors in the input print one line and exit 2.
"""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
PACKAGE = "participating_media"


def load_package():
    """Import this folder as the package ``participating_media`` whatever the folder is
    called (the repository root is the extension itself)."""
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE]
    spec = importlib.util.spec_from_file_location(
        PACKAGE, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = module
    spec.loader.exec_module(module)
    return module


def cli_args(argv):
    """Arguments after '--' inside Blender, else everything after the script name."""
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    return argv[1:]


def main(argv=None) -> int:
    load_package()
    from participating_media.commands import main as run

    return run(cli_args(sys.argv) if argv is None else argv)


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.exit(code)
