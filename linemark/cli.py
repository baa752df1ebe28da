"""The ``linemark`` command line: one entry point, one module per subcommand in ``linemark.commands``.

Each command module defines ``add_parser(subparsers) -> argparse.ArgumentParser`` and ``run(args) -> int``.
User errors (:class:`~linemark.errors.LineMarkError`) print one line ``error: ...`` and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from linemark.errors import LineMarkError

# subcommand -> module; order is the order of ``linemark --help``.
COMMANDS: dict[str, str] = {
    "rig": "linemark.commands.rig",
    "stitch": "linemark.commands.stitch",
    "generate": "linemark.commands.generate",
    "demo": "linemark.commands.demo",
    "profile": "linemark.commands.profile",
    "train": "linemark.commands.train",
    "export": "linemark.commands.export",
    "calibrate": "linemark.commands.calibrate",
    "run": "linemark.commands.run",
    "eval": "linemark.commands.eval",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="linemark",
        description="LineMark: line-landmark detection for valet parking from a surround-view fisheye rig.",
        epilog="Run 'linemark COMMAND --help' for the options of a command.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS.values():
        mod = importlib.import_module(module)
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 1
    try:
        return int(args._run(args) or 0)
    except LineMarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
