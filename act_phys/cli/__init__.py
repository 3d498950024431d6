"""The ``act-phys`` command line: one module per sub-command in this package.

A command module defines ``register(subparsers)``, which adds its parser and sets
``func`` to a callable taking the parsed arguments and returning an exit code. Modules
are found by name (``COMMANDS``), so adding a command is adding a file and a line.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from act_phys.errors import ActPhysError

__all__ = ["COMMANDS", "main"]

#: Sub-command modules, in the order ``--help`` lists them.
COMMANDS = (
    "demo",
    "inspect",
    "tracks",
    "build",
    "render",
    "check",
    "corrupt",
    "refine",
    "retarget",
    "simulate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="act-phys",
        description="Physics-grounded validation, refinement and robot retargeting "
        "for skeleton animation of any topology.",
    )
    from act_phys import __version__

    parser.add_argument("--version", action="version", version=f"act-phys {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"act_phys.cli.{name}")
        except ModuleNotFoundError as exc:
            # A command whose module is not written yet is simply not offered; any
            # other import failure is a bug and must surface.
            if exc.name == f"act_phys.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ActPhysError as exc:
        print(f"act-phys {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
