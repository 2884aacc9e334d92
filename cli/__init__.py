"""The `aermani-place` command line: one entry point, one module per group of subcommands.

Each module in COMMAND_MODULES exposes `register(subparsers)`, adding its subcommands with
`set_defaults(func=...)`; func(args) returns the process exit code. Modules import their heavy
dependencies inside func so that `aermani-place --help` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = [
    "cli.place",      # place, sample-task
    "cli.segment",    # segment
    "cli.vehicle",    # sim-vehicle, execute
    "cli.bench",
    "cli.models",
    "cli.serve",      # the operator console + REST API
    "cli.capture",    # capture (a recording or live camera -> a task directory)
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="aermani-place",
                                     description="Language-guided object placement with aerial manipulators.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
