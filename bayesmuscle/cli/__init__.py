"""The ``bayesmuscle`` command line: one entry point, one module per subcommand.

Each subcommand module defines ``register(subparsers)`` adding its parser with
``set_defaults(func=run)``, where ``run(args) -> int`` returns the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .._version import __version__
from ..errors import InputError
from ._common import check_seed

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = (
    "demo",
    "simulate",
    "figure",
    "taps",
    "filter",
    "state",
    "fatigue",
    "myoton",
    "reliability",
    "db",
    "batch",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="bayesmuscle",
        description=(
            "Bayesian estimation of skeletal-muscle state from myotonometry taps. "
            "Run 'bayesmuscle COMMAND --help' for each command."
        ),
    )
    parser.add_argument("--version", action="version", version=f"bayesmuscle {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (also used by ``sys.exit``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_seed(args)
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"bayesmuscle {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
