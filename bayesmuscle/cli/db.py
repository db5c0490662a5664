"""``bayesmuscle db``: the store of subjects, sessions, taps and analyses.

Subcommands (see :mod:`bayesmuscle.store` for the store itself)::

    bayesmuscle db init PATH
    bayesmuscle db add --db PATH --subject S --muscle M [--side L|R] --session ISO8601
        --relaxed FILE... [--tensed FILE...] [--probe FILE...] [--model joint|shared|decrement]
        [--seed N] [--notes TEXT] [--tap-ms MS] [--json]
    bayesmuscle db history --db PATH --subject S --muscle M [--side L|R] [--model M]
        [--source taps|device] [--quantity Q] [--json] [--plot OUT.png]
    bayesmuscle db export --db PATH OUT.csv
    bayesmuscle db compare --db PATH --subject S --muscle M [--side L|R] --from A --to B
        [--threshold 0.1] [--quantity F_hz|S_n_per_m|D|R_ms|C|Pi_T|Pi_d|both] [--model M]
        [--source taps|device] [--mdc95 X] [--no-calibration] [--seed N] [--json]
    bayesmuscle db trend --db PATH --subject S --muscle M [--side L|R] [--quantity Q]
        [--load LOAD.csv] [--tolerance 0.02] [--json] [--plot OUT.png]
    bayesmuscle db check --db PATH [--json]
    bayesmuscle db population --db PATH (--reference R --loaded L | --pair-by side)
        [--subject S...] [--quantities Q...] [--covariates NAME... --info EXPORT.csv]
        [--tails normal|student] [--band PERCENT] [--plot OUT.png] [--figures DIR]
        [--seed N] [--json]

``add`` stores the taps and analyses all relaxed and tensed taps of the session and
muscle; with fewer than 2 taps of a state (e.g. relaxed only) the taps are stored,
nothing is analysed, and the output says so (``"status": "not analysed"`` and a
``"reason"``); adding the tensed taps to the same session later analyses them
together. Re-adding files already stored is recognised by their SHA-256 and changes
nothing. JSON objects (``--json``) are those of the ``to_dict()`` methods of
:class:`~bayesmuscle.store.AddResult`, :class:`~bayesmuscle.store.History`,
:class:`~bayesmuscle.store.Comparison`, :class:`~bayesmuscle.store.StoreInfo` and
:class:`~bayesmuscle.store.StoreCheck`; summaries are ``{"mean", "sd", "hdi95"}``.
Errors (a bad file, an unknown subject, a store of a newer version, ...) are printed
without a traceback and exit with status 2; nothing is stored then.

Device exports are stored by ``bayesmuscle myoton EXPORT.csv ... --db PATH``
(:func:`~bayesmuscle.store.store_export`): one analysis per reference/loaded pair,
under the site as the muscle (e.g. ``"Lumbar Fascia Central F. TLB L2-3"``, side
``L``/``R``) and the measurement date as the session, and every condition with the
device's F, S, D, R, C under its own site (e.g. ``"Lumbar Fascia Central F. TLB Prone
L2-3"``). ``history``, ``export`` and ``compare`` include them, marked by their
source (``taps`` or ``device export``; ``--source taps|device`` to choose).
``compare`` weighs a change against the site's between-session variance (its SEM,
from every subject's sessions of the site in the store, or a published prior where
they are too few, or ``--mdc95`` of a reliability study) and says whether it
exceeds the site's MDC95.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import textwrap
from typing import TYPE_CHECKING, Any

from .. import store
from ..errors import InputError
from ._common import (
    FIGURE_SUFFIXES,
    add_json,
    add_progress,
    add_seed,
    check_output_file,
    check_tap_ms,
    example,
    fmt,
    format_table,
    print_json,
    save_figure,
    summary_text,
)
from ._common import STATE_MODELS as MODELS

if TYPE_CHECKING:
    from ..inference.state import StateResult

#: The device's quantities (``--quantity``; :data:`bayesmuscle.reliability.session.
#: DEVICE_QUANTITIES`, written out so that the parser does not import the analyses;
#: a test checks they are the same).
DEVICE_QUANTITIES = ("F_hz", "S_n_per_m", "D", "R_ms", "C")

#: ``--source`` choices, each the index of the store's source name in ``store.SOURCES``.
_SOURCES = {"taps": 0, "device": 1}


def _desc(text: str) -> str:
    """A description wrapped to 79 columns (paragraphs kept)."""
    return "\n\n".join(textwrap.fill(" ".join(par.split()), 79) for par in text.split("\n\n"))


def _add_parser(
    sub: argparse._SubParsersAction, name: str, *, help: str, description: str, epilog: str
) -> argparse.ArgumentParser:
    """A subcommand's parser: ``description`` wrapped (:func:`_desc`), ``epilog`` an example."""
    return sub.add_parser(
        name,
        help=help,
        description=_desc(description),
        epilog=example(epilog),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``db`` subcommand and its own subcommands."""
    p = _add_parser(
        sub,
        "db",
        help="the store: keep taps and analyses of sessions, history, export, change",
        description=(
            "A store of subjects, muscles, sessions, tap files and analyses in one SQLite\n"
            "file, with the posteriors as netCDF files in a folder beside it. Follow a\n"
            "muscle session after session and ask whether its state really changed."
        ),
        epilog=(
            "bayesmuscle db init cohort.sqlite\n"
            "bayesmuscle db add --db cohort.sqlite --subject S01 --muscle gastrocnemius "
            "--side L \\\n    --session 2024-05-01T09:30 --relaxed taps/relaxed_*.csv "
            "--tensed taps/tensed_*.csv\n"
            "bayesmuscle db history --db cohort.sqlite --subject S01 --muscle gastrocnemius"
        ),
    )
    dbsub = p.add_subparsers(dest="db_command", metavar="DB_COMMAND")
    dbsub.required = True
    _register_init(dbsub)
    _register_add(dbsub)
    _register_history(dbsub)
    _register_export(dbsub)
    _register_compare(dbsub)
    _register_fatigue(dbsub)
    from .db_trend import register as _register_trend

    _register_trend(dbsub)
    _register_check(dbsub)
    from . import db_population  # population effects from the store

    db_population.register(dbsub)


def _add_db(p: argparse.ArgumentParser) -> None:
    p.add_argument("--db", required=True, metavar="PATH", help="the store (an SQLite file)")


def _add_model_filter(p: argparse.ArgumentParser, help_text: str) -> None:
    """``--model``: which stored analyses a query uses (default: as ``help_text`` says)."""
    p.add_argument("--model", choices=MODELS, default=None, metavar="MODEL", help=help_text)


def _add_source(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--source",
        choices=tuple(_SOURCES),
        default=None,
        help=f"{what} analyses of tap files or of device exports (bayesmuscle myoton --db)",
    )


def _source(args: argparse.Namespace) -> str | None:
    """The store's source name of ``--source`` (``None``: every source)."""
    return store.SOURCES[_SOURCES[args.source]] if args.source else None


def _add_muscle(p: argparse.ArgumentParser) -> None:
    p.add_argument("--subject", required=True, metavar="S", help="subject name or code")
    p.add_argument("--muscle", required=True, metavar="M", help="muscle name")
    p.add_argument(
        "--side",
        type=_side_arg,
        default=None,
        metavar="L|R",
        help="side of the muscle, L or R (left/right also read); leave out for a muscle "
        "without a side, or its only side",
    )


def _side_arg(text: str) -> str:
    """``--side``: the store's one spelling (``L``/``R``; left, right, l, r read as them)."""
    try:
        return store.normalize_side(text) or ""
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.problem) from None


def _register_init(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "init",
        help="create a store (an existing one is left as it is, migrated if older)",
        description=(
            "Create a store: the SQLite file and the folder <stem>_posteriors "
            "beside it. An existing store is left as it is (an older one is migrated after "
            "a backup copy PATH.v<N>.bak); any other file is never overwritten."
        ),
        epilog="bayesmuscle db init cohort.sqlite",
    )
    p.add_argument("path", metavar="PATH", help="the database file to create")
    add_json(p)
    p.set_defaults(func=run_init)


def run_init(args: argparse.Namespace) -> int:
    """Create the store."""
    info = store.init_store(args.path)
    if args.json:
        print_json(info.to_dict())
    else:
        what = "created" if info.created else "already a store"
        print(
            f"{info.path}: {what} (schema v{info.schema_version}); posteriors in "
            f"{store.posteriors_dir(info.path)}"
        )
    return 0


def _register_add(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "add",
        help="store a session's tap files of a muscle and analyse them",
        description=(
            "Store the tap files of one muscle in one session (created if new) and the\n"
            "posterior of Pi_d and Pi_T from all relaxed and tensed taps of that session\n"
            "(bayesmuscle.inference.state.analyze_state). Files already stored are\n"
            "recognised by their SHA-256 and not stored again; an identical analysis is not\n"
            "run again. With fewer than 2 taps of a state (e.g. relaxed only) the taps are\n"
            "stored and nothing is analysed (Pi_T needs tensed taps): add the others to the\n"
            "same --session later. One add is one transaction: if a file is bad or the\n"
            "analysis fails, nothing is stored."
        ),
        epilog=(
            "bayesmuscle db add --db cohort.sqlite --subject S01 --muscle gastrocnemius "
            "--side L \\\n    --session 2024-05-01T09:30 --relaxed taps/relaxed_*.csv "
            "--tensed taps/tensed_*.csv --seed 1"
        ),
    )
    _add_db(p)
    _add_muscle(p)
    p.add_argument(
        "--session",
        required=True,
        metavar="ISO8601",
        help="session time, e.g. 2024-05-01T09:30 or 2024-05-01",
    )
    p.add_argument("--relaxed", nargs="+", default=[], metavar="FILE", help="relaxed tap CSVs")
    p.add_argument("--tensed", nargs="+", default=[], metavar="FILE", help="tensed tap CSVs")
    p.add_argument(
        "--probe",
        nargs="+",
        default=[],
        metavar="FILE",
        help="probe tap CSVs (stored, not analysed)",
    )
    p.add_argument(
        "--model",
        choices=MODELS,
        default="joint",
        metavar="MODEL",
        help="state model: %(choices)s (default joint)",
    )
    p.add_argument("--notes", default=None, metavar="TEXT", help="notes of the session")
    p.add_argument(
        "--tap-ms",
        type=float,
        default=15.0,
        metavar="MS",
        help="duration of the tap force [ms] (default 15)",
    )
    add_seed(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run_add)


def _analyze(relaxed, tensed, **kwargs) -> StateResult:
    """The state analysis, with unexpected failures reported as input errors."""
    from ..inference.state import analyze_state

    try:
        return analyze_state(relaxed, tensed, **kwargs)
    except InputError:
        raise
    except Exception as exc:  # a failing analysis must not print a traceback
        raise InputError(
            "analysis",
            f"failed ({type(exc).__name__}: {exc})",
            "nothing was stored; check the tap files (bayesmuscle taps FILE...)",
        ) from exc


def run_add(args: argparse.Namespace) -> int:
    """Store and analyse; print the result."""
    check_tap_ms(args.tap_ms)
    if not (args.relaxed or args.tensed or args.probe):
        raise InputError("db add", "no tap files given", "give --relaxed and --tensed FILEs")
    from ..inference.state import STATE_SAMPLER_CONFIG

    config = dataclasses.replace(STATE_SAMPLER_CONFIG, progress=args.progress)
    res = store.add_session(
        args.db,
        args.subject,
        args.muscle,
        args.session,
        side=args.side,
        relaxed=args.relaxed,
        tensed=args.tensed,
        probe=args.probe,
        notes=args.notes,
        model=args.model,
        seed=args.seed,
        tap_duration_s=args.tap_ms / 1e3,
        config=config,
        analyze=_analyze,
    )
    unconverged = bool(res.summaries) and not res.summaries["diagnostics"]["converged"]
    if args.json:
        print_json(res.to_dict())
        return 1 if unconverged else 0
    print(_add_text(res))
    if res.reason:
        print(f"note: not analysed: {res.reason}", file=sys.stderr)
    elif unconverged:
        print(
            "warning: the analysis did not converge (stored with converged = false)",
            file=sys.stderr,
        )
    return 1 if unconverged else 0


def _muscle_label(subject: str, muscle: str, side: str | None) -> str:
    return f"{subject} {muscle}{' ' + side if side else ''}"


def _add_text(res: store.AddResult) -> str:
    def counts(d: dict[str, int]) -> str:
        return ", ".join(f"{n} {s}" for s, n in d.items() if n) or "none"

    lines = [
        f"session {res.session} of {_muscle_label(res.subject, res.muscle, res.side)}: "
        f"stored {counts(res.new_taps)} new tap(s); already stored: "
        f"{counts(res.duplicate_taps)}; in all {counts(res.total_taps)}"
    ]
    if res.analysis_id is None:
        lines.append("no analysis")
        return "\n".join(lines)
    s = res.summaries or {}
    conv = "converged" if s.get("diagnostics", {}).get("converged") else "NOT converged"
    lines.append(f"analysis {res.analysis_id} ({s.get('model')} model): {res.status}, {conv}")
    lines += [f"  {q:<8}{summary_text(s.get(q))}" for q in ("Pi_d", "Pi_T", "r_alpha")]
    lines.append(f"posterior: {res.posterior_path}")
    return "\n".join(lines)


def _register_history(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "history",
        help="Pi_d, Pi_T and the device's F, S, ... of a muscle per session, 95 %% intervals",
        description=(
            "Pi_d and Pi_T (posterior mean ± sd [95 % HDI]) of every session of "
            "a muscle, oldest first, from the latest analysis of each session: of its "
            "tap files, and of device exports stored by 'bayesmuscle myoton --db' (one "
            "row each; for a device export, taps r/t are the reference/loaded taps)."
        ),
        epilog=(
            "bayesmuscle db history --db cohort.sqlite --subject S01 --muscle gastrocnemius "
            "--side L --plot history.png"
        ),
    )
    _add_db(p)
    _add_muscle(p)
    _add_model_filter(
        p, "use the analyses of this model, %(choices)s (default: the latest of each session)"
    )
    _add_source(p, "only")
    p.add_argument(
        "--quantity",
        choices=DEVICE_QUANTITIES,
        default=None,
        help="also show this device quantity of the stored conditions (default: F_hz and "
        "S_n_per_m where the muscle has conditions)",
    )
    p.add_argument("--plot", default=None, metavar="OUT.png", help="also draw the history")
    add_json(p)
    p.set_defaults(func=run_history)


def run_history(args: argparse.Namespace) -> int:
    """Print (and plot) a muscle's history."""
    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    hist = store.history(
        args.db, args.subject, args.muscle, side=args.side, model=args.model, source=_source(args)
    )
    if args.plot:
        save_figure(store.plot_history(hist), args.plot)
    if args.json:
        print_json(hist.to_dict())
        return 0
    has_conditions = any(r.kind == "condition" for r in hist.rows)
    shown = [args.quantity] if args.quantity else (["F_hz", "S_n_per_m"] if has_conditions else [])
    rows = [
        [
            r.session,
            r.source if r.kind != "condition" else "device condition",
            r.model or "-",
            _summ(r.Pi_d),
            _summ(r.Pi_T),
            *(_device_summ(r, q) for q in shown),
            f"{r.n_taps['relaxed']}/{r.n_taps['tensed']}",
            "-" if r.converged is None else ("yes" if r.converged else "NO"),
        ]
        for r in hist.rows
    ]
    print(f"{_muscle_label(hist.subject, hist.muscle, hist.side)}: {len(rows)} session(s)")
    print(
        format_table(
            rows, ["session", "source", "model", "Pi_d", "Pi_T", *shown, "taps r/t", "converged"]
        )
    )
    for r in hist.rows:
        if r.device and "delta_F_hz" in r.device:
            print(
                f"{r.session}: pair dF_hz {summary_text(r.device['delta_F_hz'], 3)}, "
                f"P(F loaded > reference) = {fmt(r.device['p_loaded_gt_reference_F_hz'], 3)}"
                + (
                    f"; dS_n_per_m {summary_text(r.device['delta_S_n_per_m'], 3)}, "
                    "P(S loaded > reference) = "
                    f"{fmt(r.device['p_loaded_gt_reference_S_n_per_m'], 3)}"
                    if "delta_S_n_per_m" in r.device
                    else ""
                )
            )
    pairs = sorted({(r.reference, r.loaded) for r in hist.rows if r.loaded})
    for ref, load in pairs:
        print(f"device export: reference {ref} -> loaded {load}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _summ(s: Any) -> str:
    return "-" if s is None else summary_text(s.to_dict())


def _device_summ(row: Any, quantity: str) -> str:
    """A condition row's device quantity: posterior mean ± sd [95 % interval]."""
    v = (row.quantities or {}).get(quantity)
    return "-" if v is None or not v.dof > 0 else summary_text(v.posterior.to_dict())


def _register_export(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "export",
        help="every analysis as one row of a tidy CSV",
        description=(
            "Write every analysis as one row of a CSV: subject, muscle, side, "
            "session, model, seed, version, converged, tap counts, and mean, sd and 95 % "
            "HDI of Pi_d, Pi_T, Pi_T_decrement, Pi_T_frequency, r_alpha, beta and f of "
            "both states; its source (taps or device export) and, for device exports, "
            "the reference and loaded conditions, the device-style Pi_T and the export "
            "file and its SHA-256."
        ),
        epilog="bayesmuscle db export --db cohort.sqlite cohort.csv",
    )
    _add_db(p)
    p.add_argument("out", metavar="OUT.csv", help="the CSV to write")
    add_json(p)
    p.set_defaults(func=run_export)


def run_export(args: argparse.Namespace) -> int:
    """Write the CSV."""
    check_output_file(args.out, "OUT.csv")
    res = store.export_csv(args.db, args.out)
    if args.json:
        print_json({"path": str(res.path), "n_rows": res.n_rows})
        return 0
    print(f"wrote {res.n_rows} analyses to {res.path}")
    return 0


def _register_compare(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "compare",
        help="posterior probability that a muscle's F, S, D, R, C, Pi_T or Pi_d changed",
        description=(
            "The posterior probability that the true underlying value X of a quantity of a\n"
            "muscle (Pi_T, Pi_d of its analyses, or the device's F_hz, S_n_per_m, D, R_ms,\n"
            "C of its stored conditions) changed by more than a relative threshold between\n"
            "sessions A (--from) and B (--to): P(|X_B/X_A - 1| > t), P(X_B > X_A(1+t)),\n"
            "P(X_B < X_A(1-t)), each with its Monte Carlo standard error, the posterior of\n"
            "the ratio X_B/X_A and of the change X_B - X_A with their 95 % HDIs. Each\n"
            "session's posterior is widened by the site's between-session variance (the\n"
            "SEM of reliability studies), estimated from every subject's sessions of the\n"
            "site in the store, or a published prior where they are too few (said in the\n"
            "output), or --mdc95 of a reliability study; the output says whether the change\n"
            "exceeds the site's MDC95. --threshold 0 gives P(increase) and P(decrease).\n"
            "--no-calibration compares the posteriors as they are. Sessions are given as\n"
            "stored or by a unique prefix such as a date."
        ),
        epilog=(
            "bayesmuscle db compare --db cohort.sqlite --subject S01 --muscle gastrocnemius "
            "--side L \\\n    --from 2024-05-01 --to 2024-05-08 --threshold 0.1 --json\n"
            'bayesmuscle db compare --db cohort.sqlite --subject S01 --muscle "Gastrocnemius '
            'Central Gastrocnemius" \\\n    --side L --from 2026-03-16 --to 2026-03-23 '
            "--quantity F_hz --threshold 0"
        ),
    )
    _add_db(p)
    _add_muscle(p)
    p.add_argument("--from", dest="from_", required=True, metavar="A", help="session A")
    p.add_argument("--to", required=True, metavar="B", help="session B")
    p.add_argument(
        "--threshold",
        type=float,
        default=0.1,
        metavar="T",
        help="relative change, e.g. 0.1 for 10 %% (default 0.1)",
    )
    p.add_argument(
        "--quantity",
        choices=(*DEVICE_QUANTITIES, "Pi_T", "Pi_d", "both"),
        default="both",
        help="what to compare: a device quantity of the stored conditions, or Pi_T / Pi_d "
        "of the analyses ('both', the default)",
    )
    p.add_argument(
        "--mdc95",
        type=float,
        default=None,
        metavar="X",
        help="the site's MDC95 of the quantity from a reliability study (its unit), "
        "instead of the store's repeated sessions; taken as exact (a small study's MDC is "
        "uncertain: storing the study lets the store's sessions calibrate instead)",
    )
    p.add_argument(
        "--no-calibration",
        dest="calibrate",
        action="store_false",
        help="compare the sessions' posteriors as they are (within-session uncertainty "
        "only, no between-session variance)",
    )
    _add_model_filter(
        p, "compare analyses of this model, %(choices)s (default: that of A's latest analysis)"
    )
    _add_source(p, "compare")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run_compare)


def run_compare(args: argparse.Namespace) -> int:
    """Print the change probabilities."""
    if not (math.isfinite(args.threshold) and args.threshold >= 0):
        raise InputError(
            "--threshold",
            f"must be a finite relative change >= 0, got {args.threshold!r}",
            "give e.g. --threshold 0.1",
        )
    qs = ("Pi_T", "Pi_d") if args.quantity == "both" else (args.quantity,)
    if args.mdc95 is not None and len(qs) != 1:
        raise InputError("--mdc95", "applies to one quantity", "give --quantity too")
    cmp_ = store.compare_sessions(
        args.db,
        args.subject,
        args.muscle,
        args.from_,
        args.to,
        side=args.side,
        quantities=qs,
        threshold=args.threshold,
        model=args.model,
        source=_source(args),
        calibrate=args.calibrate,
        mdc95=args.mdc95,
        rng=args.seed,
    )
    if args.json:
        print_json(cmp_.to_dict())
        return 0
    t = args.threshold
    what = "condition" if cmp_.kind == "condition" else "analysis"
    model = f" ({cmp_.model} model)" if cmp_.model else ""
    print(
        f"{_muscle_label(cmp_.subject, cmp_.muscle, cmp_.side)}{model}: "
        f"{cmp_.from_session} ({what} {cmp_.from_analysis}) -> {cmp_.to_session} "
        f"({what} {cmp_.to_analysis})"
    )
    if cmp_.kind == "condition":
        print(f"device condition: {cmp_.reference}")
    elif cmp_.source != store.SOURCES[0]:
        print(f"device export: reference {cmp_.reference} -> loaded {cmp_.loaded}")
    rows = [
        [
            q,
            _summ(c.from_summary),
            _summ(c.to_summary),
            _summ(c.ratio),
            _p(c.p_change, c.mcse_change),
            _p(c.p_increase, c.mcse_increase),
            _p(c.p_decrease, c.mcse_decrease),
        ]
        for q, c in cmp_.changes.items()
    ]
    pct = f"{t:.0%}" if t * 100 == round(t * 100) else f"{t:g}"
    print(
        format_table(
            rows,
            [
                "quantity",
                "from",
                "to",
                "ratio to/from",
                f"P(|change| > {pct})",
                f"P(up > {pct})",
                f"P(down > {pct})",
            ],
        )
    )
    for q, c in cmp_.changes.items():
        if c.calibration:
            cal = c.calibration
            verdict = "exceeds" if c.exceeds_mdc95 else "does not exceed"
            print(
                f"{q}: true-value change {summary_text(c.change.to_dict(), 3)}; "
                f"{verdict} the site's MDC95 {fmt(c.mdc95.mean, 3)}; between-session "
                f"sd {summary_text(cal['between_session_sd'], 3)}, {cal['detail']}"
            )
        else:
            print(f"{q}: posteriors compared as they are (no between-session variance)")
    if not all(cmp_.converged):
        print("warning: an analysis compared did not converge", file=sys.stderr)
    return 0


def _p(p: float, mcse: float) -> str:
    return f"{fmt(p, 3)} ± {fmt(mcse, 2)}"


def _register_fatigue(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "fatigue",
        help="fit fatigue and recovery curves to sessions that follow a protocol",
        description=(
            "Take each analysed session of a muscle as a maximal-effort probe of Pi_T at "
            "its time, with the effort given by --activation from that session until the "
            "next, and fit the fatigue-curve parameters (as 'bayesmuscle fatigue fit')."
        ),
        epilog=(
            "bayesmuscle db fatigue --db cohort.sqlite --subject S01 --muscle biceps "
            "--activation 1 1 1 0 0 0 --json"
        ),
    )
    _add_db(p)
    _add_muscle(p)
    p.add_argument(
        "--activation",
        nargs="+",
        type=float,
        required=True,
        metavar="U",
        help="effort (0..1) from each analysed session until the next, in session order",
    )
    p.add_argument("--endurance", metavar="ENDURANCE.csv", help="fresh holds to failure")
    _add_model_filter(p, "analyses of this model: %(choices)s")
    _add_source(p, "use only")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="draw the fit")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run_fatigue)


def run_fatigue(args: argparse.Namespace) -> int:
    """Fit the fatigue curves to the history."""
    from ..fatigue.posterior import plot_fatigue_fit
    from ..fatigue.series import read_endurance

    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    if not all(math.isfinite(u) and 0 <= u <= 1 for u in args.activation):
        raise InputError(
            "--activation", "efforts must lie in [0, 1]", "give e.g. --activation 1 0"
        )

    endurance = read_endurance(args.endurance) if args.endurance else None
    result = store.fit_history_fatigue(
        args.db,
        args.subject,
        args.muscle,
        args.activation,
        side=args.side,
        model=args.model,
        source=_source(args),
        endurance=endurance,
        rng=args.seed,
        warn_identifiability=False,
    )
    from .fatigue import warn_identifiability

    warn_identifiability(result)
    if args.plot:
        save_figure(plot_fatigue_fit(result), args.plot)
    out = result.to_dict()
    if args.json:
        print_json(out)
    else:
        for name in ("Pi_T_max", "c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1"):
            print(f"{name:9s} {summary_text(out[name])}")
        if out.get("note"):
            print(out["note"])
    return 0


def _register_check(dbsub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        dbsub,
        "check",
        help="check the database and its posterior files",
        description=(
            "Run SQLite's integrity and foreign-key checks and look for posterior "
            "files that are missing or that no analysis refers to, empty stored taps, "
            "and pending posteriors left by a killed add. With --repair, those stale "
            "pending files are removed (nothing else is ever removed). Exit status 1 if "
            "something is wrong."
        ),
        epilog="bayesmuscle db check --db cohort.sqlite --repair",
    )
    _add_db(p)
    p.add_argument(
        "--repair",
        action="store_true",
        help="remove stale .pending-* files left by killed adds",
    )
    add_json(p)
    p.set_defaults(func=run_check)


def run_check(args: argparse.Namespace) -> int:
    """Check the store."""
    res = store.check_store(args.db, repair=args.repair)
    if args.json:
        print_json(res.to_dict())
    else:
        print(f"integrity: {res.integrity}; foreign-key errors: {res.foreign_key_errors}")
        print(f"missing posterior files: {', '.join(res.missing_posteriors) or 'none'}")
        print(f"unreferenced files: {', '.join(res.unreferenced_files) or 'none'}")
        print(f"empty stored taps: {', '.join(res.empty_taps) or 'none'}")
        stale = [f for f in res.stale_pending if f not in res.removed]
        print(
            f"stale pending files: {', '.join(stale) or 'none'}"
            + ("" if not stale else " (remove them with --repair)")
        )
        if res.removed:
            print(f"removed: {', '.join(res.removed)}")
    return 0 if res.ok else 1
