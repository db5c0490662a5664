"""``bayesmuscle myoton``: posteriors from a device export (per-tap F and D)."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from ..export import analyze_export, shared_alpha_check
from ..inference.state import MODELS
from ..recording import atomic_write_text
from ._common import (
    add_json,
    add_seed,
    check_output_file,
    check_workers,
    example,
    format_table,
    print_json,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``myoton`` subcommand."""
    p = sub.add_parser(
        "myoton",
        help="analyse a device export (per-tap F and D): per-condition and paired posteriors",
        description="Hierarchical posteriors of the decrement and frequency of every "
        "condition (subject, site, State, Pattern) of a myotonometer export, with the "
        "tap scatter estimated, and Pi_d, Pi_T, Pi_T_decrement and r_alpha for every "
        "reference/loaded pair of the same site. Assumes D is the one-period "
        "logarithmic decrement and F the damped frequency.",
        epilog=example(
            "bayesmuscle myoton data/myoton_export_anon.csv --pair-by pattern "
            "--reference Prone --loaded Sit. --subject S01 --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("export", metavar="EXPORT.csv", help="the device's per-tap export")
    p.add_argument(
        "--pair-by",
        choices=("state", "pattern"),
        default=None,
        help="pair conditions by State or by Pattern (default: by State when the export "
        "has more than one)",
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
        help="store the reference/loaded pairs in this store (made by 'bayesmuscle db init'); "
        "each pair's site is its muscle, its measurement date its session",
    )
    add_seed(p)
    add_json(p)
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
    csv_paths = _csv_paths(args.csv) if args.csv else None
    if args.db:
        from ..store import store_info  # imported here: the store is optional

        store_info(args.db)  # a missing or bad store fails before the analysis

    def select(df):
        if args.subject:
            df = df[df["subject"].isin(args.subject)]
        if args.object:
            df = df[df["object"].isin(args.object)]
        return df

    result = analyze_export(
        args.export,
        pair_by=args.pair_by,
        reference=args.reference,
        loaded=args.loaded,
        model=args.model,
        select=select,
        workers=args.workers,
        rng=args.seed,
    )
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
    rows = [
        (
            r.subject,
            r.object,
            r.side,
            r.pattern or r.state,
            r.n_taps,
            r.D_mean,
            f"{r.beta_mean:.3f} [{r.beta_hdi95_low:.3f}, {r.beta_hdi95_high:.3f}]",
            r.F_mean,
            f"{r.f_hz_mean:.2f} [{r.f_hz_hdi95_low:.2f}, {r.f_hz_hdi95_high:.2f}]",
            r.scatter_n,
        )
        for r in c.itertuples()
    ]
    print("Conditions (posterior mean [95 % HDI]; D and F: the device's averages)")
    print(
        format_table(
            rows,
            [
                "subject",
                "object",
                "side",
                "condition",
                "taps",
                "D",
                "beta",
                "F",
                "f_hz",
                "scatter_n",
            ],
        )
    )
    if len(result.pairs):
        p = result.pairs
        rows = [
            (
                r.subject,
                r.side,
                f"{r.reference_pattern or r.reference_state} -> "
                f"{r.loaded_pattern or r.loaded_state}",
                f"{r.Pi_T_mean:.2f} [{r.Pi_T_hdi95_low:.2f}, {r.Pi_T_hdi95_high:.2f}]",
                f"{r.Pi_T_decrement_mean:.2f}",
                f"{r.r_alpha_mean:.2f}",
                r.Pi_T_device,
                "yes" if r.converged else "NO",
            )
            for r in p.itertuples()
        ]
        print(f"\nPairs ({result.model} model)")
        print(
            format_table(
                rows,
                [
                    "subject",
                    "side",
                    "pair",
                    "Pi_T",
                    "Pi_T_dec",
                    "r_alpha",
                    "Pi_T_device",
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


def _stored_text(stored) -> str:
    """What ``--db`` stored (a :class:`~bayesmuscle.store.ExportStoreResult`)."""
    lines = [
        f"\nStore {stored.db}: {stored.added} pair analysis(es) added, "
        f"{stored.already_stored} already stored (export SHA-256 "
        f"{stored.export_sha256[:12]}...)"
    ]
    if stored.unpaired:
        lines.append(f"{stored.unpaired} condition(s) without a pair were not stored")
    rows = [
        (r.subject, r.muscle, r.side or "-", r.session, r.status, r.analysis_id)
        for r in stored.rows
    ]
    if rows:
        lines.append(format_table(rows, ["subject", "muscle", "side", "session", "status", "id"]))
        r = stored.rows[0]
        side = f" --side {r.side}" if r.side else ""
        lines.append(
            f"see them with: bayesmuscle db history --db {shlex.quote(str(stored.db))} "
            f"--subject {shlex.quote(r.subject)} --muscle {shlex.quote(r.muscle)}{side}"
        )
    else:
        lines.append(
            "nothing stored: the analysis has no reference/loaded pairs "
            "(give --pair-by, --reference and --loaded)"
        )
    return "\n".join(lines)
