"""``bayesmuscle myoton``: posteriors from a device export (per-tap F and D)."""

from __future__ import annotations

import argparse
import difflib
import os
import shlex
import sys
from datetime import date
from pathlib import Path

from ..errors import InputError
from ..export import analyze_export, shared_alpha_check
from ..inference.state import MODELS
from ..recording import atomic_write_text
from ._common import (
    add_json,
    add_progress,
    add_seed,
    check_output_file,
    check_workers,
    example,
    format_table,
    print_json,
)


def add_read_options(p: argparse.ArgumentParser) -> None:
    """``--encoding`` and ``--dayfirst/--monthfirst`` (how to read a device export)."""
    p.add_argument(
        "--encoding",
        metavar="NAME",
        help="the export's text encoding, e.g. windows-1251 (default: UTF-8, else a "
        "reported guess)",
    )
    order = p.add_mutually_exclusive_group()
    order.add_argument(
        "--dayfirst",
        dest="dayfirst",
        action="store_const",
        const=True,
        default=None,
        help="read dates such as 09/03/2026 as 9 March (needed only when no date of the "
        "file settles it; ISO dates are always year-month-day)",
    )
    order.add_argument(
        "--monthfirst",
        dest="dayfirst",
        action="store_const",
        const=False,
        help="read dates such as 09/03/2026 as 3 September",
    )


def _iso_dates(values: list[str]) -> list[str]:
    out = []
    for v in values:
        try:
            out.append(date.fromisoformat(v.strip()).isoformat())
        except ValueError:
            raise InputError(
                "--date", f"{v[:24]!r} is not a date YYYY-MM-DD", "give e.g. 2026-03-09"
            ) from None
    return out


def export_filter(args: argparse.Namespace):
    """``select(df)`` keeping the ``--subject``, ``--object`` and ``--date`` asked for.

    A value the export does not have is an error naming the values it has (with the
    closest one), so a typo never yields an empty analysis.
    """
    dates = _iso_dates(args.date) if getattr(args, "date", None) else None

    def select(df):
        for option, column, wanted in (
            ("--subject", "subject", args.subject),
            ("--object", "object", getattr(args, "object", None)),
            ("--date", "date", dates),
        ):
            if not wanted:
                continue
            have = sorted({str(v) for v in df[column]}) if column in df else []
            for w in wanted:
                if w not in have:
                    close = difflib.get_close_matches(w, have, n=1, cutoff=0.5)
                    hint = f" (did you mean {close[0]!r}?)" if close else ""
                    more = f" and {len(have) - 12} more" if len(have) > 12 else ""
                    listed = ", ".join(have[:12]) + more
                    raise InputError(
                        option,
                        f"the export has no {column} {w!r}{hint}; it has: {listed or 'none'}",
                        f"give {option} as the export writes it",
                    )
            df = df[df[column].astype(str).isin(wanted)]
        return df

    return select


def print_notes(notes, dropped=()) -> None:
    """What the user should know, on stderr (``note: ...``)."""
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    for d in list(dropped)[:10]:
        key = " ".join(v for v in d["key"].values() if v)
        print(f"note: left out {d['what']} {key}: {d['reason']}", file=sys.stderr)
    if len(dropped) > 10:
        print(f"note: ... and {len(dropped) - 10} more left out", file=sys.stderr)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``myoton`` subcommand."""
    p = sub.add_parser(
        "myoton",
        help="analyse a device export (per-tap F and D): per-condition and paired posteriors",
        description="Hierarchical posteriors of the decrement and frequency of every "
        "condition (subject, site, State, Pattern, date) of a myotonometer export, with "
        "the tap scatter estimated; the mean, sd, CV and posterior of the device's own F, "
        "S, D, R and C; and Pi_d, Pi_T, Pi_T_decrement, r_alpha, dF and dS for every "
        "reference/loaded pair of the same site and date. Assumes D is the one-period "
        "logarithmic decrement and F the damped frequency. What is left out (conditions "
        "with one tap) is said on stderr.",
        epilog=example(
            "bayesmuscle myoton data/myoton_export_anon.csv --pair-by pattern "
            "--reference Prone --loaded Sit. --subject S01 --json\n"
            "bayesmuscle myoton data/myoton_export_anon.csv --reference Prone --loaded Sit. "
            "--population --device-only --plot overview.png\n"
            "bayesmuscle myoton data/myoton_export_anon.csv --pair-by side --band 10"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("export", metavar="EXPORT.csv", help="the device's per-tap export")
    p.add_argument(
        "--pair-by",
        choices=("state", "pattern", "side"),
        default=None,
        help="pair conditions by State or by Pattern (default: by State when the export "
        "has more than one); side: Left against Right of the same subject, site and date "
        "(the symmetry index per subject and in the cohort, each subject flagged against "
        "--band)",
    )
    p.add_argument("--reference", help="reference State, or Pattern text (e.g. Prone)")
    p.add_argument("--loaded", help="loaded State, or the Pattern text replacing it (e.g. Sit.)")
    p.add_argument(
        "--model",
        choices=MODELS,
        default="joint",
        help="two-state model of the pairs (default joint)",
    )
    p.add_argument("--subject", nargs="+", metavar="S", help="analyse only these subjects")
    p.add_argument("--object", nargs="+", metavar="O", help="analyse only these Objects")
    p.add_argument(
        "--date",
        nargs="+",
        metavar="YYYY-MM-DD",
        help="analyse only the taps measured on these dates",
    )
    add_read_options(p)
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument(
        "--csv",
        metavar="PREFIX",
        help="also write PREFIX_conditions.csv/_pairs.csv (DIR/ writes DIR/conditions.csv, "
        "DIR/pairs.csv)",
    )
    p.add_argument(
        "--db",
        metavar="PATH",
        help="store every condition (the device's F, S, D, R, C) and every reference/loaded "
        "pair in this store (made by 'bayesmuscle db init'); a site is a muscle, a "
        "measurement date a session",
    )
    p.add_argument(
        "--device-only",
        action="store_true",
        help="only the device's own quantities per condition (closed form, fast): no "
        "decrement/frequency posteriors and no pairs",
    )
    from . import population  # the study options (--population, --covariates, ...)

    population.add_options(p)
    add_seed(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def _csv_paths(prefix: str) -> tuple[Path, Path]:
    """``--csv``: ``PREFIX_conditions.csv``/``_pairs.csv``, or inside a folder named with ``/``.

    Checked before the analysis (:func:`~bayesmuscle.cli._common.check_output_file`).
    """
    p = Path(prefix)
    if prefix.endswith(("/", os.sep)) or p.is_dir():
        paths = (p / "conditions.csv", p / "pairs.csv")
    else:
        paths = (p.with_name(p.name + "_conditions.csv"), p.with_name(p.name + "_pairs.csv"))
    for path in paths:
        check_output_file(path, "--csv")
    return paths


def run(args: argparse.Namespace) -> int:
    """Analyse the export and print the tables."""
    args.workers = check_workers(args.workers)
    if args.population or args.pair_by == "side":
        from .population import run_myoton

        return run_myoton(args)
    from .population import refuse_study_options

    refuse_study_options(args)
    if args.device_only and (args.pair_by or args.reference or args.loaded):
        raise InputError(
            "--device-only",
            "has no pairs",
            "leave out --pair-by/--reference/--loaded, or --device-only",
        )
    csv_paths = _csv_paths(args.csv) if args.csv else None
    if args.db:
        from ..store import store_info  # imported here: the store is optional

        store_info(args.db)  # a missing or bad store fails before the analysis

    result = analyze_export(
        args.export,
        pair_by=args.pair_by,
        reference=args.reference,
        loaded=args.loaded,
        model=args.model,
        select=export_filter(args),
        workers=args.workers,
        encoding=args.encoding,
        dayfirst=args.dayfirst,
        fit=not args.device_only,
        progress=args.progress,
        rng=args.seed,
    )
    print_notes(result.notes, result.dropped)
    check = shared_alpha_check(result.pairs)
    if csv_paths:
        from .._io import spreadsheet_safe_frame  # text cells never run as formulas

        for path, table in zip(csv_paths, (result.conditions, result.pairs), strict=True):
            atomic_write_text(path, spreadsheet_safe_frame(table).to_csv(index=False))
            print(f"wrote {path}", file=sys.stderr)
    stored = None
    if args.db:
        from ..store import store_export  # imported here: the store is optional

        stored = store_export(args.db, result, source=args.export, seed=args.seed)
    if args.json:
        extra = {"db": stored.to_dict()} if stored is not None else {}
        print_json({**result.to_dict(), "shared_alpha": check, **extra})
        return 0
    c = result.conditions
    if args.device_only:
        _print_device_table(c)
        if stored is not None:
            print(_stored_text(stored))
        return 0
    rows = [
        (
            r.subject,
            r.object,
            r.side,
            r.pattern or r.state,
            r.date or "-",
            r.n_taps,
            r.D_mean,
            f"{r.beta_mean:.3f} [{r.beta_hdi95_low:.3f}, {r.beta_hdi95_high:.3f}]",
            r.F_mean,
            f"{r.f_hz_mean:.2f} [{r.f_hz_hdi95_low:.2f}, {r.f_hz_hdi95_high:.2f}]",
            r.S_n_per_m_mean,
            r.scatter_n,
        )
        for r in c.itertuples()
    ]
    print("Conditions (posterior mean [95 % HDI]; D, F and S: the device's averages)")
    print(
        format_table(
            rows,
            [
                "subject",
                "object",
                "side",
                "condition",
                "date",
                "taps",
                "D",
                "beta",
                "F",
                "f_hz",
                "S",
                "scatter_n",
            ],
        )
    )
    if len(result.pairs):
        p = result.pairs
        pair_rows = [
            (
                r.subject,
                r.side,
                r.date or "-",
                f"{r.reference_pattern or r.reference_state} -> "
                f"{r.loaded_pattern or r.loaded_state}",
                f"{r.Pi_T_mean:.2f} [{r.Pi_T_hdi95_low:.2f}, {r.Pi_T_hdi95_high:.2f}]",
                f"{r.Pi_T_decrement_mean:.2f}",
                f"{r.r_alpha_mean:.2f}",
                r.Pi_T_device,
                f"{r.delta_F_hz_mean:+.2f}",
                f"{r.p_loaded_gt_reference_F_hz:.3f}",
                "yes" if r.converged else "NO",
            )
            for r in p.itertuples()
        ]
        print(f"\nPairs ({result.model} model)")
        print(
            format_table(
                pair_rows,
                [
                    "subject",
                    "side",
                    "date",
                    "pair",
                    "Pi_T",
                    "Pi_T_dec",
                    "r_alpha",
                    "Pi_T_device",
                    "dF_hz",
                    "P(F up)",
                    "converged",
                ],
            )
        )
        print(
            f"\nShared decay rate? median r_alpha {check['median_r_alpha']:.2f}; its 95 % "
            f"interval excludes 1 in {100 * check['r_alpha_ne_1']:.0f} % of "
            f"{check['n_pairs']} pairs. Median Pi_T from frequencies "
            f"{check['median_Pi_T']:.2f}, from decrements {check['median_Pi_T_decrement']:.2f}."
        )
    if stored is not None:
        print(_stored_text(stored))
    return 0


def _print_device_table(c) -> None:
    """The device quantities of every condition (``--device-only``)."""

    def post(r, q: str) -> str:
        m, lo, hi = (getattr(r, f"{q}_posterior_{k}") for k in ("mean", "hdi95_low", "hdi95_high"))
        return "-" if m != m else f"{m:.4g} [{lo:.4g}, {hi:.4g}]"

    qs = ("F_hz", "S_n_per_m", "D", "R_ms", "C")
    rows = [
        (
            r.subject,
            r.object,
            r.side,
            r.pattern or r.state,
            r.date or "-",
            r.n_taps,
            *(post(r, q) for q in qs),
        )
        for r in c.itertuples()
    ]
    print("Conditions: the device's quantities (posterior mean of the true value [95 % HDI])")
    print(format_table(rows, ["subject", "object", "side", "condition", "date", "taps", *qs]))


def _stored_text(stored) -> str:
    """What ``--db`` stored (a :class:`~bayesmuscle.store.ExportStoreResult`)."""
    lines = [
        f"\nStore {stored.db}: {stored.added} pair analysis(es) added, "
        f"{stored.already_stored} already stored; {stored.conditions_added} condition(s) "
        f"added, {stored.conditions_already_stored} already stored (export SHA-256 "
        f"{stored.export_sha256[:12]}...)"
    ]
    rows = [
        (r.subject, r.muscle, r.side or "-", r.session, "pair", r.status, r.analysis_id)
        for r in stored.rows
    ] + [
        (r.subject, r.muscle, r.side or "-", r.session, "condition", r.status, r.condition_id)
        for r in stored.condition_rows
    ]
    if rows:
        shown = rows[:20]
        lines.append(
            format_table(shown, ["subject", "muscle", "side", "session", "kind", "status", "id"])
        )
        if len(rows) > len(shown):
            lines.append(f"... and {len(rows) - len(shown)} more")
        r = stored.rows[0] if stored.rows else stored.condition_rows[0]
        side = f" --side {r.side}" if r.side else ""
        lines.append(
            f"see them with: bayesmuscle db history --db {shlex.quote(str(stored.db))} "
            f"--subject {shlex.quote(r.subject)} --muscle {shlex.quote(r.muscle)}{side}"
        )
    return "\n".join(lines)
