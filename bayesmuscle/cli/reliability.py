"""``bayesmuscle reliability``: ICC(2,1), ICC(3,1), SEM and MDC95 of repeated sessions."""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from ._common import add_json, add_seed, example, format_table, print_json, save_figure


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``reliability`` subcommand."""
    p = sub.add_parser(
        "reliability",
        help="reliability of repeated sessions: ICC(2,1), ICC(3,1), SEM, MDC95 per site",
        description=(
            "Bayesian variance components of repeated measurements (subjects, occasions, "
            "the variation between sessions and each session's own uncertainty from its "
            "taps), and from them ICC(2,1) (absolute agreement), ICC(3,1) (consistency), "
            "SEM and MDC95 = 1.96 sqrt(2) SEM, each with its posterior mean, sd and 95 % "
            "interval, for every site (Pattern, Side) and quantity (F_hz, S_n_per_m, D, "
            "R_ms, C; Pi_T where reference/loaded pairs are given). --by date: test-retest "
            "across days (each subject's visits); --by multiscan: the multiscans within "
            "one visit; --by rater: the operators of an Operator/Rater/Examiner column. "
            "The MDC95 is what 'db compare' weighs a change against."
        ),
        epilog=example(
            "bayesmuscle reliability data/myoton_export_anon.csv --by multiscan --json\n"
            "bayesmuscle reliability retest.csv --by date --plot bland_altman.png\n"
            "bayesmuscle reliability --db cohort.sqlite --by date"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("export", metavar="EXPORT.csv", nargs="?", help="the device's per-tap export")
    p.add_argument("--db", metavar="PATH", help="use the sessions of this store instead")
    p.add_argument(
        "--by",
        choices=("date", "multiscan", "rater"),
        default="date",
        help="what the repeated occasions are (default date)",
    )
    p.add_argument(
        "--parameter",
        nargs="+",
        metavar="Q",
        choices=("F_hz", "S_n_per_m", "D", "R_ms", "C", "Pi_T"),
        help="only these quantities (default all)",
    )
    p.add_argument("--subject", nargs="+", metavar="S", help="only these subjects")
    p.add_argument("--object", nargs="+", metavar="O", help="only these Objects")
    p.add_argument("--date", nargs="+", metavar="YYYY-MM-DD", help="only these dates")
    p.add_argument(
        "--pair-by",
        choices=("state", "pattern"),
        help="also Pi_T rows: fit the reference/loaded pairs (as 'bayesmuscle myoton')",
    )
    p.add_argument("--reference", help="reference State or Pattern text (with --pair-by)")
    p.add_argument("--loaded", help="loaded State or Pattern text (with --pair-by)")
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--plot", metavar="OUT.png", help="also draw Bland-Altman plots per site")
    from .myoton import add_read_options

    add_read_options(p)
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    if (args.export is None) == (args.db is None):
        raise InputError(
            "reliability", "give either an export file or --db", "e.g. reliability EXPORT.csv"
        )
    if args.workers < 1:
        raise InputError("--workers", "must be at least 1", "give a positive number")
    if args.db and (args.pair_by or args.reference or args.loaded):
        raise InputError("--pair-by", "pairs come from the store with --db", "leave out --pair-by")
    if args.plot and not str(args.plot).lower().endswith((".png", ".pdf", ".svg")):
        raise InputError(args.plot, "is not a figure file name", "end it .png, .pdf or .svg")


def _sessions(args: argparse.Namespace):
    """The sessions table and notes of the design asked for."""
    from ..reliability.design import sessions_from_export

    if args.db:
        from ..store import reliability_sessions  # imported here: the store is optional

        return reliability_sessions(args.db, args.by, subjects=args.subject), []
    from ..export import analyze_export
    from ..recording import read_device_export
    from .myoton import export_filter

    df = read_device_export(args.export, encoding=args.encoding, dayfirst=args.dayfirst)
    notes = []
    if df.attrs.get("encoding_guessed"):
        notes.append(
            f"{args.export} is not UTF-8: read as {df.attrs['encoding']} (a guess; "
            "give --encoding to choose)"
        )
    selected = export_filter(args)(df)
    selected.attrs.update(df.attrs)
    pairs = None
    if args.pair_by or args.reference or args.loaded:
        res = analyze_export(
            selected,
            pair_by=args.pair_by,
            reference=args.reference,
            loaded=args.loaded,
            workers=args.workers,
            singles=False,
            rng=args.seed,
        )
        pairs = res.pairs
        notes += list(res.notes)
    return sessions_from_export(selected, args.by, pairs=pairs), notes


def run(args: argparse.Namespace) -> int:
    """Estimate and print the reliability rows."""
    from ..reliability.design import reliability_table

    _check_args(args)
    sessions, notes = _sessions(args)
    table = reliability_table(
        sessions,
        args.by,
        parameters=args.parameter,
        workers=args.workers,
        rng=args.seed,
        notes=notes,
    )
    for note in table.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.plot:
        save_figure(table.plot(), args.plot)
    if args.json:
        print_json(table.to_list())
        return 0
    rows = [
        (
            r.pattern,
            r.side,
            r.parameter,
            r.n_subjects,
            _s(r.icc),
            _s(r.icc_3_1),
            _s(r.sem, 3),
            _s(r.mdc95, 3),
            "yes" if r.components.converged else "NO",
        )
        for r in table.rows
    ]
    print(f"Reliability (--by {args.by}): posterior mean [95 % HDI]")
    print(
        format_table(
            rows,
            [
                "pattern",
                "side",
                "parameter",
                "subjects",
                "ICC(2,1)",
                "ICC(3,1)",
                "SEM",
                "MDC95",
                "converged",
            ],
        )
    )
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _s(s, digits: int = 2) -> str:
    return f"{s.mean:.{digits}g} [{s.hdi_low:.{digits}g}, {s.hdi_high:.{digits}g}]"
