"""Subcommands of cli.py: one module each, with ``add_parser(subparsers)`` and
``run(args) -> exit code``. Adding a command is a module and a line in COMMANDS.

stdout carries the commands' own output only (one JSON line with ``--json``): while a
command runs, file descriptor 1 points at stderr, so what Blender prints from C ("Info:
Saved as ...", "Read blend: ...") lands on stderr, and Python's ``print`` writes to the real
stdout through its own descriptor. Bad input ends in one ``error: ...`` line and exit 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import sys

from ..core.errors import InputError

COMMANDS = ["info", "render", "demo", "export", "sky", "bench", "stability", "auto_fit", "auto_validate", "clouds"]


class OneLineParser(argparse.ArgumentParser):
    """Bad arguments are one ``error: ...`` line and exit code 2, like every other error."""

    def error(self, message):
        print(f"error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(2)


def build_parser(argv=()) -> argparse.ArgumentParser:
    """The parser; a command module's optional ``refine_parser(parser, argv)`` may add
    options that depend on the command line (render: the chosen method's parameters)."""
    parser = OneLineParser(prog="cli.py", description="Participating Media: real-time media methods, measured.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        mod = importlib.import_module(f"{__package__}.{name}")
        mod.add_parser(sub)
        if argv and argv[0] == name and hasattr(mod, "refine_parser"):
            mod.refine_parser(sub.choices[name], list(argv[1:]))
    parser.commands = sub.choices  # each command's own parser, by name
    return parser


def _writes_to_fd1(stream) -> bool:
    try:
        return stream.fileno() == 1
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return False  # captured (pytest's capsys, an embedding application): leave it


@contextlib.contextmanager
def stdout_only_for_output():
    """fd 1 (C-level prints) -> stderr for the block; sys.stdout, when it is fd 1, is moved
    to a copy of the real stdout so the command's own print() still lands there."""
    sys.stdout.flush()
    try:
        real = os.dup(1)
    except OSError:
        yield
        return
    saved = sys.stdout
    out = None
    if _writes_to_fd1(saved):
        out = io.TextIOWrapper(os.fdopen(os.dup(real), "wb", buffering=0), encoding="utf-8", line_buffering=True)
    try:
        os.dup2(2, 1)
        if out is not None:
            sys.stdout = out
        yield
    finally:
        sys.stdout.flush()
        sys.stdout = saved
        os.dup2(real, 1)
        os.close(real)
        if out is not None:
            out.close()


def main(argv) -> int:
    try:
        parser = build_parser(argv)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    with stdout_only_for_output():
        try:
            return int(args.func(args) or 0)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except MemoryError:
            print("error: out of memory (render smaller, or lower --budget-mib)", file=sys.stderr)
            return 2
        except OSError as exc:  # a file that cannot be read or written
            where = f" '{exc.filename}'" if getattr(exc, "filename", None) else ""
            print(f"error: {exc.strerror or exc}{where}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
