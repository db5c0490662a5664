"""``bayesmuscle report``: one self-contained HTML page of a subject, from the store.

The page (:func:`bayesmuscle.population.report.render_report`) has, for every site of
the subject in the store: a plain-language line per quantity ("F rose 1.9 Hz since
3 March 2026, above its MDC of 0.9 Hz"), the history (posterior mean and 95 % HDI
per session) as a figure and tables, the latest change (previous to latest session)
against the site's MDC95 (:func:`bayesmuscle.store.compare_sessions`), the device
parameters of the latest session and, with ``--fatigue-muscle`` and
``--activation``, the fitted fatigue curve. Figures are embedded PNGs; nothing is
loaded from elsewhere, so the file can be mailed and opened offline.
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap

from ..errors import InputError
from ._common import add_json, add_seed, check_output_file, example, print_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand."""
    p = sub.add_parser(
        "report",
        help="one self-contained HTML page of a subject: history, changes vs MDC, device",
        description=textwrap.fill(
            "Write one self-contained HTML file (figures embedded) of a subject "
            "in the store: every site's history with 95 % bands, the latest change of F, S, D "
            "(and Pi_T where analysed) against the site's MDC95, a plain-language line per "
            "change, the device parameters of the latest session and, where asked, the "
            "fitted fatigue curve. Optionally also the tables as an xlsx workbook.",
            79,
        ),
        epilog=example(
            "bayesmuscle report --db cohort.sqlite --subject S01 --out S01.html --xlsx S01.xlsx"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--db", required=True, metavar="PATH", help="the store (an SQLite file)")
    p.add_argument("--subject", required=True, metavar="S", help="subject name or code")
    p.add_argument("--out", required=True, metavar="REPORT.html", help="the HTML file to write")
    p.add_argument("--xlsx", metavar="REPORT.xlsx", help="also write the tables (needs openpyxl)")
    p.add_argument(
        "--muscle",
        nargs="+",
        metavar="M",
        help="only these sites (muscle names as 'bayesmuscle db history' gives them)",
    )
    p.add_argument(
        "--fatigue-muscle",
        metavar="M",
        help="fit and show the fatigue curve of this site (its analysed sessions as "
        "maximal-effort probes of Pi_T; with --activation)",
    )
    p.add_argument("--fatigue-side", metavar="L|R", default=None, help="side of --fatigue-muscle")
    p.add_argument(
        "--activation",
        nargs="+",
        type=float,
        metavar="U",
        help="effort (0..1) from each analysed session of --fatigue-muscle until the next",
    )
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run)


def _fatigue(args: argparse.Namespace):
    """``{(muscle, side): FatigueCurve}`` of ``--fatigue-muscle`` (empty without it)."""
    if not args.fatigue_muscle and not args.activation:
        return {}
    if not (args.fatigue_muscle and args.activation):
        raise InputError(
            "--fatigue-muscle/--activation",
            "a fatigue curve needs both",
            "give --fatigue-muscle M and --activation U U U ...",
        )
    if not all(math.isfinite(u) and 0 <= u <= 1 for u in args.activation):
        raise InputError("--activation", "efforts must lie in [0, 1]", "give e.g. 1 1 0")
    from .. import store
    from ..population.report import fatigue_curve

    side = store.normalize_side(args.fatigue_side) if args.fatigue_side else None
    result = store.fit_history_fatigue(
        args.db, args.subject, args.fatigue_muscle, args.activation, side=side, rng=args.seed
    )
    hist = store.history(args.db, args.subject, args.fatigue_muscle, side=side)
    series = store.history_series(hist, "Pi_T")
    return {(args.fatigue_muscle, hist.side or ""): fatigue_curve(result, series)}


def run(args: argparse.Namespace) -> int:
    """Build and write the report."""
    from ..population.report import describe_change, write_report
    from ..population.stored import subject_report

    check_output_file(args.out, "--out", (".html", ".htm"))
    check_output_file(args.xlsx, "--xlsx", (".xlsx",))
    curves = _fatigue(args)
    report = subject_report(
        args.db, args.subject, muscles=args.muscle, fatigue=curves, rng=args.seed
    )
    path = write_report(report, args.out, xlsx=args.xlsx)
    lines = [
        {"site": s.label, "quantity": c.quantity, "sentence": describe_change(c)}
        for s in report.sites
        for c in s.changes
    ]
    if args.json:
        print_json(
            {
                "out": str(path),
                "xlsx": str(args.xlsx) if args.xlsx else None,
                "subject": report.subject,
                "sites": [s.label for s in report.sites],
                "changes": lines,
            }
        )
        return 0
    for line in lines:
        print(f"{line['site']}: {line['sentence']}")
    print(f"wrote {path}" + (f" and {args.xlsx}" if args.xlsx else ""), file=sys.stderr)
    return 0
