"""The ``hybrid-drive`` command line (its contract: docs/design.md, "The command line").

One module per command group; each adds its commands to the parser (``add_commands``) and
turns the library's errors into one line. Bad input (unknown names, malformed files,
impossible values) ends with one line on stderr that names the problem and exit code 2,
before anything is written.
"""

from __future__ import annotations

import argparse
import sys

from . import bench, data, docs, highway, perception, runs, sweep, train
from ._common import EXIT_BAD_INPUT, InputError, Parser

__all__ = ["EXIT_BAD_INPUT", "InputError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hybrid-drive``."""
    parser = Parser(prog="hybrid-drive",
                    description="The CMA model of Chen et al. as a classical-control hybrid.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for group in (runs, sweep, data, train, perception, highway, bench, docs):
        group.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as exc:
        print(f"hybrid-drive: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"hybrid-drive: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("hybrid-drive: interrupted", file=sys.stderr)
        return 130
