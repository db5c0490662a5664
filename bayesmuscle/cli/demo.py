"""``bayesmuscle demo``: the main job on the bundled data, figures and tables into a folder."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import sys
import time
from pathlib import Path

from ..errors import InputError
from ..recording import atomic_write_text, read_tap_csv
from ._common import (
    add_json,
    add_progress,
    add_seed,
    check_output_dir,
    check_workers,
    example,
    format_table,
    jsonable,
    print_json,
    summary_text,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        "demo",
        help="run the main analysis on the bundled data and write figures and tables",
        description="The main job on the bundled data: the muscle-state posterior of the "
        "example muscle (data/example: 8 relaxed and 8 tensed taps) with the three models "
        "compared, and the real device export (data/myoton_export_anon.csv) analysed per "
        "condition and per prone/sitting pair. Figures and tables go to --out.",
        epilog=example("bayesmuscle demo --data data --out demo-results"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--data", default="data", metavar="DIR", help="bundled data folder (data)")
    p.add_argument("--out", default="demo-results", metavar="DIR", help="output folder")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes for the device-export fits (default: all cores; at most the cores)",
    )
    add_seed(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the demo (with ``--json``, the tables go to stderr and a summary to stdout)."""
    if not args.json:
        return _run(args)
    with contextlib.redirect_stdout(io.StringIO()) as text:
        code = _run(args)
    sys.stderr.write(text.getvalue())
    out = Path(args.out)
    print_json({"out": str(out), "files": sorted(str(p) for p in out.iterdir() if p.is_file())})
    return code


def _run(args: argparse.Namespace) -> int:
    from .._parallel import cores
    from ..device import device_parameters
    from ..export import analyze_export, shared_alpha_check
    from ..inference.state import (
        STATE_SAMPLER_CONFIG,
        analyze_state,
        plot_state,
        save_state_result,
    )
    from ..plots import plot_tension_surface, plot_universal_curve

    workers = check_workers(args.workers) or cores()
    t0 = time.perf_counter()
    data = Path(args.data)
    example_dir = data / "example"
    export_path = data / "myoton_export_anon.csv"
    for need in (example_dir, export_path):
        if not need.exists():
            raise InputError(
                str(need),
                "not found",
                "run from the repository root or give --data pointing to the bundled data",
            )
    out = check_output_dir(args.out, "--out") or Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 1. the model's figures
    plot_universal_curve().savefig(out / "fig8_universal_curve.png", dpi=120)
    plot_tension_surface(6.0).savefig(out / "fig9_tension_surface.png", dpi=120)

    # 2. the example muscle: device-style parameters and the state posterior
    relaxed = [read_tap_csv(p) for p in sorted(example_dir.glob("relaxed_*.csv"))]
    tensed = [read_tap_csv(p) for p in sorted(example_dir.glob("tensed_*.csv"))]
    rows = []
    for rec in (*relaxed, *tensed):
        dev = device_parameters(rec)
        rows.append((Path(rec.source or "").name, dev.F_hz, dev.D, dev.S_n_per_m, dev.R_ms, dev.C))
    print("Example muscle, device-style parameters per tap:")
    print(format_table(rows, ["file", "F_hz", "D", "S_n_per_m", "R_ms", "C"]))
    # a few seconds: no sampler bars (the export below has its own)
    quiet = dataclasses.replace(STATE_SAMPLER_CONFIG, progress=False)
    state = analyze_state(relaxed, tensed, compare=True, config=quiet, rng=args.seed)
    save_state_result(state, out / "example_state.nc")
    plot_state(state, relaxed, tensed, rng=args.seed).savefig(out / "example_state.png", dpi=120)
    result = state.to_dict()
    truth_file = example_dir / "truth.json"
    if truth_file.is_file():
        result["truth"] = json.loads(truth_file.read_text())["state"]
    atomic_write_text(out / "example_state.json", json.dumps(jsonable(result), indent=2) + "\n")
    print(f"\nExample muscle, state posterior ({state.model} model):")
    for key in ("Pi_d", "Pi_T", "Pi_T_decrement", "r_alpha"):
        print(f"  {key:15s} {summary_text(result[key])}")
    if "truth" in result:
        print(
            f"  (simulated truth: Pi_d {result['truth']['Pi_d']}, Pi_T {result['truth']['Pi_T']})"
        )
    loo = state.loo or {}
    best = max(loo, key=lambda m: loo[m])
    print(
        f"  LOO ELPD {', '.join(f'{m} {v:.1f}' for m, v in loo.items())}: the data prefer '{best}'"
    )

    # 3. the real device export: every condition, and prone vs sitting pairs
    exp = analyze_export(
        export_path,
        pair_by="pattern",
        reference="Prone",
        loaded="Sit.",
        workers=workers,
        progress=args.progress,
        rng=args.seed,
    )
    from .._io import spreadsheet_safe_frame

    for name, table in (
        ("export_conditions.csv", exp.conditions),
        ("export_pairs.csv", exp.pairs),
    ):
        atomic_write_text(out / name, spreadsheet_safe_frame(table).to_csv(index=False))
    check = shared_alpha_check(exp.pairs)
    atomic_write_text(out / "export_shared_alpha.json", json.dumps(check, indent=2) + "\n")
    _export_figure(exp.pairs).savefig(out / "export_pairs.png", dpi=120)
    print(
        f"\nDevice export: {len(exp.conditions)} conditions, {check['n_pairs']} prone/sitting "
        f"pairs. Median r_alpha = {check['median_r_alpha']:.2f} (95 % interval excludes 1 in "
        f"{100 * check['r_alpha_ne_1']:.0f} % of pairs); median Pi_T from frequencies "
        f"{check['median_Pi_T']:.2f}, from decrements {check['median_Pi_T_decrement']:.2f}."
    )
    print(f"\nfigures and tables written to {out}/ in {time.perf_counter() - t0:.0f} s")
    return 0


def _export_figure(pairs):
    """r_alpha and the two readings of Pi_T over the export's pairs."""
    from ..plots import new_figure

    fig = new_figure(width_in=10.0, height_in=4.0)
    ax1, ax2 = fig.subplots(1, 2)
    ax1.hist(pairs["r_alpha_mean"], bins=25, color="C0", alpha=0.8)
    ax1.axvline(1.0, color="k", ls="--", label="paper: shared decay rate")
    ax1.set_xlabel("r_α = α_sitting / α_prone (posterior mean)")
    ax1.set_ylabel("pairs")
    ax1.legend()
    ax2.scatter(pairs["Pi_T_decrement_mean"], pairs["Pi_T_mean"], s=10)
    lo = min(pairs["Pi_T_decrement_mean"].min(), pairs["Pi_T_mean"].min(), 0.0)
    hi = max(pairs["Pi_T_decrement_mean"].max(), pairs["Pi_T_mean"].max())
    ax2.plot([lo, hi], [lo, hi], "k--", lw=1, label="equal")
    ax2.set_xlabel("Π_T from decrements")
    ax2.set_ylabel("Π_T from frequencies")
    ax2.set_title("Lumbar fascia, prone → sitting")
    ax2.legend()
    return fig
