"""The ``bayesmuscle`` command line: one entry point, one module per subcommand.

Each subcommand module defines ``register(subparsers)`` adding its parser with
``set_defaults(func=run)``, where ``run(args) -> int`` returns the exit status.

Start-up
    Only the subcommand being run is imported (its module imports the analysis
    code it needs when it runs); ``bayesmuscle --help`` lists the commands from
    :data:`HELP` without importing any of them.

Exit status (every command)
    0 success; 1 an analysis failed or did not converge; 2 bad input (a bad file,
    argument or output path; nothing was analysed or stored then); 130
    interrupted. With ``--json`` a failure also prints
    ``{"error": {"source": .., "problem": .., "fix": ..}}`` on stdout.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from .._version import __version__
from ..errors import InputError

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
    "report",
)

#: One-line help of each subcommand, listed by ``bayesmuscle --help`` without
#: importing the subcommand modules (a test checks it matches their parsers).
HELP = {
    "demo": "run the main analysis on the bundled data and write figures and tables",
    "simulate": "simulate relaxed/tensed multiscans of a muscle and write tap CSVs",
    "figure": "draw the paper's figures (universal curve, tension surface)",
    "taps": "device-style F, S, D, R, C and the Bayesian posterior of each tap CSV",
    "filter": "track q(tau) and the damping n(tau) of one tap (unscented Kalman filter)",
    "state": "posterior of Pi_d and Pi_T from relaxed and tensed multiscans",
    "fatigue": "posterior of fatigue-curve parameters from a probe series; simulate protocols",
    "myoton": "analyse a device export (per-tap F and D): per-condition and paired posteriors",
    "reliability": "reliability of repeated sessions: ICC(2,1), ICC(3,1), SEM, MDC95 per site",
    "db": "the store: keep taps and analyses of sessions, history, export, change",
    "batch": "analyse a cohort manifest (many muscles) in parallel, resumably",
    "report": "one self-contained HTML page of a subject: history, changes vs MDC, device",
}

#: Exit statuses.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

#: Set while :func:`main` runs with ``--json``: usage errors are also printed as JSON.
_json_errors = False


def error_object(source: str, problem: str, fix: str) -> dict[str, dict[str, str]]:
    """The JSON error object printed with ``--json`` on failure."""
    return {"error": {"source": str(source), "problem": str(problem), "fix": str(fix)}}


def _print_json_error(source: str, problem: str, fix: str) -> None:
    import json

    sys.stdout.write(json.dumps(error_object(source, problem, fix), indent=2) + "\n")
    sys.stdout.flush()


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are also JSON under ``--json``."""

    def error(self, message: str):
        if _json_errors:
            _print_json_error(self.prog, message, f"see {self.prog} --help")
        super().error(message)


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (its first non-option word), if any."""
    for word in argv:
        if not word.startswith("-"):
            return word
        if word in ("-h", "--help", "--version"):
            return None
    return None


def build_parser(command: str | None = "*") -> argparse.ArgumentParser:
    """The top-level parser.

    Parameters
    ----------
    command : str or None, default "*"
        ``"*"``: every subcommand registered in full (imports every subcommand
        module). A subcommand's name: only that one in full, the others as stubs
        carrying their one-line help. ``None``: stubs only (for ``--help``).
    """
    parser = _Parser(
        prog="bayesmuscle",
        description=(
            "Bayesian estimation of skeletal-muscle state from myotonometry taps. "
            "Run 'bayesmuscle COMMAND --help' for each command. Exit status: 0 ok, "
            "1 an analysis failed or did not converge, 2 bad input."
        ),
    )
    parser.add_argument("--version", action="version", version=f"bayesmuscle {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        if command == "*" or name == command:
            importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
        else:
            sub.add_parser(name, help=HELP[name])
    return parser


def _report(command: str, exc: InputError, as_json: bool) -> None:
    print(f"bayesmuscle {command}: error: {exc}", file=sys.stderr)
    if as_json:
        _print_json_error(exc.source, exc.problem, exc.fix)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (also used by ``sys.exit``).

    Bad input (:class:`~bayesmuscle.errors.InputError`, or an operating-system
    error such as a full disk) exits 2 with the message on stderr; any other
    failure exits 1 with a one-line message (set ``BAYESMUSCLE_DEBUG=1`` for the
    traceback). Neither prints a traceback.
    """
    global _json_errors
    words = list(sys.argv[1:] if argv is None else argv)
    as_json = "--json" in words
    _json_errors = as_json
    try:
        parser = build_parser(_command_of(words))
        args = parser.parse_args(words)
        command = str(args.command)
        try:
            from ._common import check_seed

            check_seed(args)
            return int(args.func(args) or 0)
        except InputError as exc:
            _report(command, exc, as_json)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except OSError as exc:  # a full disk, a vanished folder: not an analysis failure
            if os.environ.get("BAYESMUSCLE_DEBUG"):
                raise
            where = exc.filename or "output"
            why = exc.strerror or str(exc)
            _report(
                command,
                InputError(
                    str(where),
                    f"cannot be written or read ({why})",
                    "check the path, its permissions and the free disk "
                    "space; nothing half-written was kept",
                ),
                as_json,
            )
            return EXIT_BAD_INPUT
        except Exception as exc:  # never a traceback for the user
            if os.environ.get("BAYESMUSCLE_DEBUG"):
                raise
            _report(
                command,
                InputError(
                    "analysis",
                    f"failed ({type(exc).__name__}: {exc})",
                    "this is a bug: report it with the command and input (run with "
                    "BAYESMUSCLE_DEBUG=1 for the traceback)",
                ),
                as_json,
            )
            return EXIT_FAILED
    finally:
        _json_errors = False
