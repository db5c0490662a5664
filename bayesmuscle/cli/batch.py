"""``bayesmuscle batch``: every muscle state of a cohort manifest, resumable, in parallel.

Reads ``MANIFEST.csv`` (``subject,muscle,side,session,state,file``, one tap file per
row, paths relative to the manifest's folder), analyses each ``(subject, muscle,
side, session)`` -- its relaxed with its tensed taps -- on local worker processes or
a Dask cluster, and writes ``RESULTS_DIR/results.csv`` (and ``results.parquet``
with pyarrow) plus one netCDF posterior and JSON record per analysis under
``RESULTS_DIR/analyses/`` (:mod:`bayesmuscle.batch`). Rerunning the same command
skips what is finished. Exit status: 0 if every analysis succeeded, 1 if any
failed or did not converge (each failure is in the table's ``error`` column and
listed on stderr), 2 for a bad manifest or argument. ``--json`` prints the
summary (:meth:`~bayesmuscle.batch.BatchSummary.to_dict`) with ``"not_converged"``.
"""

from __future__ import annotations

import argparse
import sys

from ._common import (
    STATE_MODELS,
    add_json,
    add_progress,
    add_seed,
    check_output_dir,
    check_output_file,
    check_tap_ms,
    check_workers,
    example,
    print_json,
)

#: Failed analyses listed on stderr (all are in results.csv).
MAX_LISTED_FAILURES = 20


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``batch`` subcommand."""
    p = sub.add_parser(
        "batch",
        help="analyse a cohort manifest (many muscles) in parallel, resumably",
        description=(
            "Muscle state (Pi_d, Pi_T) of every subject, muscle, side and session listed\n"
            "in MANIFEST.csv (header subject,muscle,side,session,state,file; one tap file\n"
            "per row, state relaxed or tensed, paths relative to the manifest's folder).\n"
            "Runs on local worker processes (one per core, each single-threaded) or, with\n"
            "--scheduler, on a Dask cluster (needs the dask extra; workers must see the\n"
            "files under the same paths). Writes RESULTS_DIR/results.csv (+ .parquet with\n"
            "pyarrow), one row per analysis, and each posterior as netCDF. Interrupted?\n"
            "Run the same command again: finished analyses are skipped. The same --seed\n"
            "gives the same numbers with any executor and worker count. A failed analysis\n"
            "is recorded (column error) and the others go on; the exit status is then 1."
        ),
        epilog=example(
            "bayesmuscle batch cohort/MANIFEST.csv --out results --seed 1\n"
            "bayesmuscle batch cohort/MANIFEST.csv --out results --scheduler tcp://10.0.0.5:8786\n"
            "bayesmuscle batch cohort/MANIFEST.csv --out results --db cohort.sqlite"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("manifest", metavar="MANIFEST.csv", help="the cohort manifest")
    p.add_argument("--out", required=True, metavar="RESULTS_DIR", help="results folder")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes (default: one per core)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run on this Dask scheduler instead of local processes",
    )
    p.add_argument(
        "--db",
        default=None,
        metavar="PATH",
        help="also add every analysis to this store (created if missing; sessions must "
        "then be ISO 8601 timestamps)",
    )
    p.add_argument(
        "--root",
        default=None,
        metavar="DIR",
        help="refuse tap files outside this folder (symlinks followed); default: anywhere",
    )
    p.add_argument(
        "--model",
        choices=STATE_MODELS,
        default="joint",
        metavar="MODEL",
        help="state model: %(choices)s (default joint)",
    )
    p.add_argument(
        "--tap-ms",
        type=float,
        default=15.0,
        metavar="MS",
        help="duration of the tap force [ms] (default 15)",
    )
    add_seed(p)
    add_progress(p)
    add_json(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the batch, print the summary; 1 if any analysis failed or did not converge."""
    check_tap_ms(args.tap_ms)
    check_output_dir(args.out, "--out")
    check_output_file(args.db, "--db")
    workers = check_workers(args.workers)
    from ..batch import run_batch

    summary = run_batch(
        args.manifest,
        args.out,
        workers=workers,
        scheduler=args.scheduler,
        db=args.db,
        model=args.model,
        seed=args.seed,
        tap_duration_s=args.tap_ms / 1e3,
        progress=args.progress,
        root=args.root,
    )
    unconverged = [
        " ".join(str(r.get(k) or "") for k in ("subject", "muscle", "side", "session")).strip()
        for r in summary.records
        if r.get("converged") is False
    ]
    if args.json:
        print_json({**summary.to_dict(), "not_converged": unconverged})
        return 1 if summary.n_failed or unconverged else 0
    print(
        f"{summary.n_analyses} analyses: {summary.n_done} done, {summary.n_skipped} skipped, "
        f"{summary.n_failed} failed, {len(unconverged)} not converged "
        f"({summary.elapsed_s:.1f} s; {summary.executor})"
    )
    tables = [str(summary.results_csv)]
    if summary.results_parquet is not None:
        tables.append(str(summary.results_parquet))
    print("results: " + ", ".join(tables))
    for name, error in summary.failures[:MAX_LISTED_FAILURES]:
        print(f"failed: {name}: {error}", file=sys.stderr)
    if len(summary.failures) > MAX_LISTED_FAILURES:
        more = len(summary.failures) - MAX_LISTED_FAILURES
        print(f"... and {more} more failures (column error of results.csv)", file=sys.stderr)
    return 1 if summary.n_failed or unconverged else 0
