"""``bayesmuscle state``: Pi_d and Pi_T posteriors from relaxed and tensed multiscans.

Each tap file is read once; files of identical content (SHA-256, as ``db add``
recognises them) are one tap, listed in the JSON's ``"duplicates"`` and said on
stderr. Exit status 1 if the analysis did not converge, 2 for bad input.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from typing import Any

from ..errors import ConvergenceWarning, InputError
from ..recording import content_sha256, parse_tap_csv, read_input_bytes
from ._common import (
    FIGURE_SUFFIXES,
    STATE_MODELS,
    add_json,
    add_seed,
    check_output_file,
    check_tap_ms,
    example,
    format_table,
    print_json,
    save_figure,
    summary_text,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``state`` subcommand."""
    p = sub.add_parser(
        "state",
        help="posterior of Pi_d and Pi_T from relaxed and tensed multiscans",
        description="Muscle state from a relaxed and a tensed multiscan (tap CSVs): the "
        "posterior of the damping complex Pi_d and the tension complex Pi_T with 95 %% "
        "intervals, the tap scatter modelled hierarchically, and (by default) the "
        "models compared by LOO. The default model 'auto' fits 'sls' (the exact "
        "three-element layer) and 'joint' and keeps 'sls' unless LOO prefers 'joint' by "
        "more than 2; taps that the "
        "quality checks flag are left out (listed with their reasons), and a tensed tap's "
        "third mode, where its tap model has one, informs Pi_T through its frequency ratio.",
        epilog=example(
            "bayesmuscle state --relaxed data/example/relaxed_*.csv "
            "--tensed data/example/tensed_*.csv --seed 1 --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--relaxed", nargs="+", required=True, metavar="FILE", help="relaxed taps")
    p.add_argument("--tensed", nargs="+", required=True, metavar="FILE", help="tensed taps")
    p.add_argument(
        "--model",
        choices=STATE_MODELS,
        default="auto",
        metavar="MODEL",
        help="state model: %(choices)s (default auto: sls, or joint where LOO clearly prefers it)",
    )
    p.add_argument(
        "--keep-flagged",
        dest="exclude_flagged",
        action="store_false",
        help="use the taps the quality checks flag as well (default: leave them out)",
    )
    p.add_argument(
        "--no-mode3",
        dest="mode3",
        action="store_false",
        help="do not use the tensed taps' third mode",
    )
    p.add_argument(
        "--no-loo",
        dest="loo",
        action="store_false",
        help="do not fit the other models for the LOO comparison (faster; loo is null)",
    )
    p.add_argument("--tap-ms", type=float, default=15.0, help="tap duration [ms] (default 15)")
    p.add_argument("--save", metavar="RESULT.nc", help="save the posterior as netCDF")
    p.add_argument("--plot", metavar="OUT.png", help="draw the universal curve and signals")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run)


def _read_taps(relaxed: list[str], tensed: list[str], tap_s: float):
    """Each file read once: Recordings (or the path, for the analysis to reject it).

    Returns the inputs of each state, the ``(duplicate, original)`` pairs left out
    and the notes of the recordings (e.g. a time axis from the first sample).
    """
    seen: dict[str, tuple[str, str]] = {}
    duplicates: list[tuple[str, str]] = []
    notes: list[str] = []
    inputs: dict[str, list[Any]] = {"relaxed": [], "tensed": []}
    for state, files in (("relaxed", relaxed), ("tensed", tensed)):
        for path in files:
            try:
                content = read_input_bytes(path, "a tap CSV")
            except InputError:
                inputs[state].append(path)  # rejected by the analysis with its reason
                continue
            sha = content_sha256(content)
            if sha in seen:
                first, first_state = seen[sha]
                if first_state != state:
                    raise InputError(
                        path,
                        f"has the same content as the {first_state} tap {first}",
                        "a tap is relaxed or tensed, not both: give it once",
                    )
                duplicates.append((path, first))
                continue
            seen[sha] = (path, state)
            try:
                rec = parse_tap_csv(content, path, tap_duration_s=tap_s, check=False)
            except InputError:
                inputs[state].append(path)
                continue
            notes += [f"{path}: {n}" for n in rec.metadata.get("notes", ())]
            inputs[state].append(rec)
    return inputs, duplicates, notes


def run(args: argparse.Namespace) -> int:
    """Analyse the multiscans and print the result (1 if not converged)."""
    tap_s = check_tap_ms(args.tap_ms) / 1e3
    save = check_output_file(args.save, "--save")
    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    inputs, duplicates, notes = _read_taps(args.relaxed, args.tensed, tap_s)
    from ..inference.state import analyze_state, plot_state, save_state_result

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        result = analyze_state(
            inputs["relaxed"],
            inputs["tensed"],
            model=args.model,
            compare=args.loo,
            tap_duration_s=tap_s,
            rng=args.seed,
            exclude_flagged=args.exclude_flagged,
            mode3=args.mode3,
        )
    if save is not None:
        save_state_result(result, save)
    if args.plot:
        first = [[r for r in inputs[s] if not isinstance(r, str)][:1] for s in inputs]
        save_figure(plot_state(result, *first, rng=args.seed), args.plot)
    out_dict = result.to_dict()
    out_dict["duplicates"] = [{"file": d, "same_as": o} for d, o in duplicates]
    out_dict["notes"] = notes
    for d, o in duplicates:
        print(f"note: {d} has the same content as {o}: counted once", file=sys.stderr)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        print_json(out_dict)
    else:
        rows = [
            (name, summary_text(out_dict[key]))
            for name, key in (
                ("Pi_d", "Pi_d"),
                ("Pi_T", "Pi_T"),
                ("Pi_T from decrements", "Pi_T_decrement"),
                ("Pi_T from frequencies", "Pi_T_frequency"),
                ("r_alpha", "r_alpha"),
            )
        ]
        for st in ("relaxed", "tensed"):
            rows.append((f"{st} beta", summary_text(out_dict[st]["beta"])))
            rows.append((f"{st} f_hz", summary_text(out_dict[st]["f_hz"])))
        if out_dict.get("layer"):
            rows.append(("layer B [ms]", summary_text(out_dict["layer"]["B_ms"])))
        chosen = f"{result.model} model" + (" (auto)" if result.auto_loo else "")
        print(
            f"Muscle state ({chosen}; {len(result.relaxed)} relaxed, "
            f"{len(result.tensed)} tensed taps; third mode used in {out_dict['mode3_taps']})"
        )
        print(format_table(rows, ["quantity", "mean ± sd [95 % HDI]"]))
        if result.loo:
            loo = result.loo
            best = max(loo, key=lambda m: loo[m])
            elpd = ", ".join(f"{m} {v:.1f}" for m, v in result.loo.items())
            print(f"LOO ELPD: {elpd} -> the data prefer '{best}'")
        d = result.diagnostics
        print(f"converged: {'yes' if d.converged else 'NO (' + '; '.join(d.reasons) + ')'}")
        for f, e in result.rejected:
            print(f"rejected {f}: {e}")
        for t in result.excluded:
            print(f"left out {t.source} ({t.state}): {'; '.join(t.reasons)}")
        for t in result.outliers:
            print(f"outlier {t.source} ({t.state}): tail probability {t.p_value:.1e}")
    for w in caught:
        if not args.json:
            print(f"warning: {w.message}")
    if args.save:
        print(f"wrote {save}", file=sys.stderr)
    if args.plot:
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0 if result.diagnostics.converged else 1
