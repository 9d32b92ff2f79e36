"""Subcommands of cli.py: one module each, with ``add_parser(subparsers)`` and
``run(args) -> exit code``. Adding a command is a module and a line in COMMANDS."""

from __future__ import annotations

import argparse
import importlib
import sys

from ..core.errors import InputError

COMMANDS = ["info", "render", "demo", "export", "sky", "bench", "stability"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cli.py", description="Participating Media: real-time media methods, measured.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"{__package__}.{name}").add_parser(sub)
    return parser


def main(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
