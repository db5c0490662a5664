"""``bayesmuscle taps``: device-style parameters and the posterior of each tap CSV.

For every file: read it (:func:`~bayesmuscle.recording.read_tap_csv`), compute the
device-style F, D, S, R, C (:func:`~bayesmuscle.device.device_parameters`), choose the
tap's model (third mode, relaxation, creep, white or AR(1) noise) and draw the posterior
of the decrement and frequency (:func:`~bayesmuscle.inference.tap.analyze_tap`), with
QC flags and residual checks. Files are analysed in order; a file that cannot be
analysed gets an entry with an ``"error"`` message, the others are still analysed, and
the exit status is 1 if any file failed.

With ``--json``, stdout is one JSON array, one object per file, in order::

    {"file": "...",
     "device": {"F_hz": .., "D": .., "S_n_per_m": ..|null, "R_ms": .., "C": ..},
     "beta": SUMMARY, "n": SUMMARY, "f_hz": SUMMARY,
     "diagnostics": {"ess_bulk_min": .., "rhat_max": .., "converged": true|false},
     "tap_model": "modes=1,relaxation=no,creep=no,noise=white",
     "qc": {"flags": [..], "reasons": [..]},
     "residual_checks": {"ljung_box_q": .., "ljung_box_p": .., "ljung_box_lags": 20,
                         "ppp": .., "max_abs_z": .., "snr_db": .., "n_positive_peaks": ..},
     "posterior_method": {"method": "psis"|"emcee", "khat": ..|null},
     "extra": {"rho_noise": SUMMARY, "f3_hz": SUMMARY, ...},
     "models_tried": [{"tap_model": "...", "log_evidence": ..}, ..]}

SUMMARY is ``{"mean": .., "sd": .., "hdi95": [low, high]}``; a failed file gives
``{"file": "...", "error": "..."}``. Device values that could not be computed are
``null``. ``qc.flags`` are the device's categories (``insufficient_oscillation``,
``probe_jump_off``, ``excessive_noise``), each with a reason; a flagged tap is still
analysed and reported. ``ppp`` is the posterior predictive p-value of the Ljung-Box
statistic of the residuals. ``extra`` holds the posterior summaries of the chosen
model's further terms (noise correlation, third mode, relaxation, creep). File ``i``
(0-based) is analysed with the ``i``-th child generator of ``--seed``
(:func:`bayesmuscle._random.spawn`), so its numbers do not depend on the other files.
An entry may carry ``"notes"``, a list of what was assumed about the file (for example
a time axis measured from the first sample). The exit status is 1 if any file failed
or did not converge, 2 for a bad argument. ``--plot OUT.png`` draws one row per
analysed file: the data in its 95 % posterior predictive band, the residuals, and the
residual autocorrelation.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

from ..device import DEFAULT_PROBE_MASS_KG
from ..errors import InputError
from ..recording import read_tap_csv
from ._common import (
    FIGURE_SUFFIXES,
    add_json,
    add_progress,
    add_seed,
    check_finite,
    check_output_file,
    check_tap_ms,
    example,
    format_table,
    print_json,
    save_figure,
    summary_text,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``taps`` subcommand."""
    p = sub.add_parser(
        "taps",
        help="device-style F, S, D, R, C and the Bayesian posterior of each tap CSV",
        description=(
            "Analyse tap recordings (CSV time_s,acceleration_m_s2, one tap per file):\n"
            "the device-style parameters a myotonometer reports (F, S, D, R, C) and the\n"
            "posterior of the logarithmic decrement beta, the damping ratio n and the\n"
            "damped frequency f (mean, sd, 95 % HDI), with MCMC convergence diagnostics.\n"
            "A file that cannot be analysed is reported, the others are still analysed,\n"
            "and the exit status is 1 if any file failed."
        ),
        epilog=example(
            "bayesmuscle taps data/example/relaxed_01.csv data/example/tensed_01.csv\n"
            "bayesmuscle taps taps/*.csv --seed 1 --json > taps.json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="tap CSV files")
    p.add_argument(
        "--tap-ms",
        type=float,
        default=15.0,
        metavar="MS",
        help="duration of the tap force [ms]; the free oscillation starts after it (default 15)",
    )
    p.add_argument(
        "--probe-mass-kg",
        type=float,
        default=DEFAULT_PROBE_MASS_KG,
        metavar="KG",
        help=f"probe mass for the stiffness S [kg] (default {DEFAULT_PROBE_MASS_KG})",
    )
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="draw each tap: data with the 95 %% predictive band, residuals, residual ACF",
    )
    add_seed(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def _analyse(path: str, args: argparse.Namespace, rng, config):
    from ..inference.tap import analyze_tap

    rec = read_tap_csv(path, tap_duration_s=args.tap_ms / 1e3)
    res = analyze_tap(
        rec,
        config=config,
        m_probe_kg=args.probe_mass_kg,
        pointwise=False,
        predictive=bool(args.plot),
        rng=rng,
    )
    notes = list(rec.metadata.get("notes", ()))
    return {"file": path, **res.to_dict(), **({"notes": notes} if notes else {})}, res


def run(args: argparse.Namespace) -> int:
    """Analyse the files; print the JSON array or a table; 1 if any file failed."""
    check_tap_ms(args.tap_ms)
    check_finite(args.probe_mass_kg, "--probe-mass-kg", positive=True, example="0.039")
    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    from .._random import spawn
    from ..inference.tap import TAP_SAMPLER_CONFIG

    config = dataclasses.replace(TAP_SAMPLER_CONFIG, progress=args.progress)
    rngs = spawn(args.seed, len(args.files))
    entries: list[dict[str, Any]] = []
    results = []
    for path, rng in zip(args.files, rngs, strict=True):
        try:
            entry, res = _analyse(path, args, rng, config)
            entries.append(entry)
            results.append((path, res))
        except InputError as exc:
            entries.append({"file": path, "error": str(exc)})
        except Exception as exc:  # one bad file must not stop the others
            entries.append({"file": path, "error": f"{type(exc).__name__}: {exc}"})
    failed = [e for e in entries if "error" in e]
    unconverged = [e for e in entries if "error" not in e and not e["diagnostics"]["converged"]]
    if args.plot and results:
        from ..inference.tap_plot import plot_taps

        fig = plot_taps([r for _, r in results], labels=[p for p, _ in results])
        save_figure(fig, args.plot)
    if args.json:
        print_json(entries)
    else:
        print(_table(entries))
        for e in entries:
            for note in e.get("notes", ()):
                print(f"note: {e['file']}: {note}", file=sys.stderr)
        for e in failed:
            print(f"error: {e['error']}", file=sys.stderr)
    return 1 if failed or unconverged else 0


def _table(entries: list[dict[str, Any]]) -> str:
    rows = []
    for e in entries:
        if "error" in e:
            rows.append([e["file"], "error", "", "", "", "", "", "", "", ""])
            continue
        d = e["device"]
        rows.append(
            [
                e["file"],
                d["F_hz"],
                d["D"],
                d["S_n_per_m"],
                summary_text(e["beta"]),
                summary_text(e["n"]),
                summary_text(e["f_hz"]),
                "yes" if e["diagnostics"]["converged"] else "NO",
                _short_model(e.get("tap_model", "")),
                ",".join(e.get("qc", {}).get("flags", [])) or "-",
            ]
        )
    header = ["file", "F [Hz]", "D", "S [N/m]", "beta", "n", "f [Hz]", "converged", "model", "QC"]
    note = (
        "beta, n, f: posterior mean ± sd [95 % HDI]; F, D, S: device-style values;\n"
        "model: modes (1 or 1+3), R relaxation, C creep, AR1 coloured noise; QC: device flags"
    )
    return format_table(rows, header) + "\n" + note


def _short_model(descriptor: str) -> str:
    """``modes=1+3,decay3=own,relaxation=yes,creep=no,noise=ar1`` -> ``1+3 R AR1``."""
    if not descriptor:
        return ""
    items = dict(part.split("=", 1) for part in descriptor.split(",") if "=" in part)
    out = [items.get("modes", "1")]
    if items.get("relaxation") == "yes":
        out.append("R")
    if items.get("creep") == "yes":
        out.append("C")
    if items.get("noise") == "ar1":
        out.append("AR1")
    return " ".join(out)
