"""``bayesmuscle fatigue``: fit the fatigue-curve posterior, or simulate protocol files.

``bayesmuscle fatigue fit --series SERIES.csv [--endurance ENDURANCE.csv]`` (or
``--manifest MANIFEST.csv`` instead of ``--series``) samples the posterior of
``(Pi_T_max, c_inf, tau_F_s, tau_R_s, b0_s, b1)``
(:func:`~bayesmuscle.fatigue.posterior.fit_fatigue`,
:func:`~bayesmuscle.fatigue.posterior.fit_protocol_manifest`). With ``--json``,
stdout is one JSON object::

    {"Pi_T_max": SUMMARY, "c_inf": SUMMARY, "tau_F_s": SUMMARY, "tau_R_s": SUMMARY,
     "b0_s": SUMMARY, "b1": SUMMARY,
     "diagnostics": {"ess_bulk_min": .., "rhat_max": .., "converged": .., ...},
     "prior_only": ["b0_s", "b1"], "note": "..." | null}

SUMMARY is ``{"mean": .., "sd": .., "hdi95": [low, high]}``. ``prior_only`` lists the
parameters the data do not inform (without endurance trials ``b0_s`` and ``b1``: their
summaries are then their priors), ``note`` says why.

``bayesmuscle fatigue design --hold-s 120 --rest-s 780 --probes 28 [--duty ON/OFF]
[--probe-sd 0.05] [--min-gap-s 5] [--loads 0.3,0.5,0.7,0.9] [--joint J] [--json]
[--out SERIES_PLAN.csv]`` proposes probe times for a planned protocol by the expected
posterior sd of ``tau_F_s`` and ``tau_R_s``
(:func:`~bayesmuscle.fatigue.design.design_probes`); with ``--json``::

    {"time_s": [..], "activation": [..], "n_probes": N,
     "expected_sd": {"Pi_T_max": .., "c_inf": .., "tau_F_s": .., "tau_R_s": .., ..},
     "baseline": {"time_s": [..], "expected_sd": {..}}, "criterion_path": [..]}

(sds of the logs: relative sds of the positive parameters; ``baseline`` is the evenly
spaced schedule of the same budget).

``bayesmuscle fatigue simulate --out DIR`` writes ``SERIES.csv`` (the benchmark
protocol: a 2-min maximal hold probed every 10 s, rest to 15 min), ``ENDURANCE.csv``
and ``truth.json`` from given parameters; with ``--taps K`` also tap recordings of
every probe and their ``MANIFEST.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import warnings
from pathlib import Path

from .._random import spawn
from ..errors import InputError
from ..fatigue.capacity import ENDURANCE_POWER_LAW, FatigueCurves
from ..fatigue.posterior import (
    FATIGUE_PARAMETERS,
    FATIGUE_SAMPLER_CONFIG,
    FatiguePrior,
    FatigueResult,
    fit_fatigue,
    fit_protocol_manifest,
    plot_fatigue_fit,
    reference_curves,
    simulate_probe_manifest,
)
from ..fatigue.series import (
    BENCHMARK_ENDURANCE_LOADS,
    read_endurance,
    read_series,
    simulate_endurance_trials,
    simulate_protocol,
    write_endurance,
    write_series,
)
from ..inference.sampling import save_netcdf
from ..recording import atomic_write_text
from ._common import (
    add_json,
    add_progress,
    add_seed,
    example,
    fmt,
    format_table,
    print_json,
    save_figure,
    summary_text,
)

_UNITS = {"Pi_T_max": "", "c_inf": "", "tau_F_s": "s", "tau_R_s": "s", "b0_s": "s", "b1": ""}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``fatigue`` subcommand with its ``fit`` and ``simulate`` actions."""
    p = sub.add_parser(
        "fatigue",
        help="posterior of fatigue-curve parameters from a probe series; simulate protocols",
        description=(
            "Fatigue: the capacity c(t) of a muscle under a known effort, measured by\n"
            "maximal-effort probes of Pi_T = Pi_T_max c(t), with fatigue curve (c_inf,\n"
            "tau_F_s), recovery curve (tau_R_s) and endurance function ET = b0_s u^b1.\n"
            "'fit' samples their posterior; 'simulate' writes protocol files."
        ),
        epilog=example(
            "bayesmuscle fatigue simulate --out sim/ --seed 1\n"
            "bayesmuscle fatigue fit --series sim/SERIES.csv --endurance sim/ENDURANCE.csv --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = p.add_subparsers(dest="fatigue_command", metavar="ACTION")
    actions.required = True
    _register_fit(actions)
    _register_simulate(actions)
    _register_design(actions)


def _register_fit(actions: argparse._SubParsersAction) -> None:
    p = actions.add_parser(
        "fit",
        help="sample the posterior of (Pi_T_max, c_inf, tau_F_s, tau_R_s, b0_s, b1)",
        description=(
            "Sample the posterior of Pi_T_max, c_inf, tau_F_s, tau_R_s, b0_s and b1 from a\n"
            "probe series (SERIES.csv: time_s,activation,Pi_T_mean,Pi_T_sd; a row's\n"
            "activation, 0..1, holds until the next row's time) or from tap recordings\n"
            "listed in a MANIFEST.csv (time_s,state,file[,activation]; state relaxed or\n"
            "probe; files relative to the manifest), optionally with endurance trials\n"
            "(ENDURANCE.csv: relative_load,endurance_s). Without endurance trials b0_s and\n"
            "b1 are their priors, and the output says so (prior_only)."
        ),
        epilog=example(
            "bayesmuscle fatigue fit --series SERIES.csv\n"
            "bayesmuscle fatigue fit --series SERIES.csv --endurance ENDURANCE.csv "
            "--seed 1 --json --plot fit.png\n"
            "bayesmuscle fatigue fit --manifest taps/MANIFEST.csv --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--series", metavar="SERIES.csv", help="probe series file")
    src.add_argument(
        "--manifest",
        metavar="MANIFEST.csv",
        help="tap recordings of the probes (a muscle-state posterior per probe)",
    )
    p.add_argument("--endurance", metavar="ENDURANCE.csv", help="fresh holds to failure")
    p.add_argument(
        "--joint",
        choices=tuple(ENDURANCE_POWER_LAW),
        default="general",
        help="centre the priors on this joint region's published numbers (default general)",
    )
    p.add_argument(
        "--tap-ms",
        type=float,
        default=15.0,
        metavar="MS",
        help="with --manifest: duration of the tap force [ms] (default 15)",
    )
    p.add_argument("--plot", metavar="OUT.png", help="write the posterior predictive figure")
    p.add_argument("--save", metavar="RESULT.nc", help="save the ArviZ InferenceData (netCDF)")
    add_seed(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run_fit)


def _register_simulate(actions: argparse._SubParsersAction) -> None:
    g = reference_curves("general")
    p = actions.add_parser(
        "simulate",
        help="write SERIES.csv and ENDURANCE.csv (and tap files) from given parameters",
        description=(
            "Simulate the benchmark protocol from given parameters: a maximal hold (default\n"
            "2 min, probed every 10 s), then rest to 15 min probed at growing spacing,\n"
            "each probe measuring Pi_T_max c(t) with a relative error --probe-sd; and\n"
            "fresh endurance holds at --loads with log-normal scatter --scatter. Writes\n"
            "DIR/SERIES.csv, DIR/ENDURANCE.csv and DIR/truth.json; with --taps K also K\n"
            "simulated taps per probe and a relaxed reference in DIR/taps/ with its\n"
            "MANIFEST.csv. Parameters not given are the published values of --joint."
        ),
        epilog=example(
            "bayesmuscle fatigue simulate --out sim/ --tau-f-s 80 --tau-r-s 60 --seed 1\n"
            "bayesmuscle fatigue simulate --out sim/ --joint knee --no-endurance\n"
            "bayesmuscle fatigue simulate --out sim/ --taps 6 --seed 2"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--joint",
        choices=tuple(ENDURANCE_POWER_LAW),
        default="general",
        help="default parameters from this joint region (default general: "
        f"c_inf {g.c_inf:.3f}, tau_F_s {g.tau_F_s:.1f}, tau_R_s {g.tau_R_s:.1f}, "
        f"b0_s {g.b0_s:g}, b1 {g.b1:g})",
    )
    p.add_argument("--pi-t-max", type=float, default=3.0, help="fresh maximal Pi_T (default 3)")
    p.add_argument("--c-inf", type=float, help="asymptotic capacity, 0..1")
    p.add_argument("--tau-f-s", type=float, help="fatigue time constant [s]")
    p.add_argument("--tau-r-s", type=float, help="recovery time constant [s]")
    p.add_argument("--b0-s", type=float, help="endurance scale b0 [s]")
    p.add_argument("--b1", type=float, help="endurance exponent b1 (< 0)")
    p.add_argument(
        "--probe-sd",
        type=float,
        default=0.05,
        help="relative sd of a probe (default 0.05 = 5 %%)",
    )
    p.add_argument("--hold-s", type=float, default=120.0, help="maximal hold [s] (default 120)")
    p.add_argument(
        "--loads",
        default=",".join(f"{u:g}" for u in BENCHMARK_ENDURANCE_LOADS),
        help="relative loads of the endurance trials (default 0.3,0.5,0.7,0.9)",
    )
    p.add_argument(
        "--scatter",
        type=float,
        default=0.08,
        help="log-scale scatter of endurance times (default 0.08)",
    )
    p.add_argument("--no-endurance", action="store_true", help="do not write ENDURANCE.csv")
    p.add_argument(
        "--taps",
        type=int,
        default=0,
        metavar="K",
        help="also simulate K taps per probe (and 8 relaxed) with a MANIFEST.csv",
    )
    p.add_argument("--pi-d", type=float, default=0.16, help="with --taps: Pi_d (default 0.16)")
    p.add_argument(
        "--f0-hz", type=float, default=15.0, help="with --taps: relaxed frequency [Hz] (15)"
    )
    p.add_argument("--snr-db", type=float, default=30.0, help="with --taps: tap SNR [dB] (30)")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run_simulate)


def _register_design(actions: argparse._SubParsersAction) -> None:
    p = actions.add_parser(
        "design",
        help="propose probe times for a planned hold and rest (expected sd of tau_F_s, tau_R_s)",
        description=(
            "Propose the probe times of a planned protocol: a maximal hold (or, with\n"
            "--duty, intermittent maximal efforts) of --hold-s seconds, then a rest of\n"
            "--rest-s seconds, with --probes probes in all. The times are chosen greedily\n"
            "to minimise the expected posterior variance of ln tau_F_s + ln tau_R_s\n"
            "(Laplace approximation at the prior's median and a few prior draws, probe sd\n"
            "--probe-sd relative). Prints the schedule and its expected relative sds\n"
            "against evenly spaced probes; --out writes it as a SERIES.csv template\n"
            "(Pi_T_mean and Pi_T_sd to be filled in: written as 0 and 1)."
        ),
        epilog=example(
            "bayesmuscle fatigue design --hold-s 120 --rest-s 780 --probes 28\n"
            "bayesmuscle fatigue design --hold-s 180 --duty 10/5 --rest-s 600 --probes 40 --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--hold-s", type=float, required=True, help="planned effort phase [s]")
    p.add_argument("--rest-s", type=float, required=True, help="planned rest after it [s]")
    p.add_argument("--probes", type=int, required=True, help="probe budget (all probes)")
    p.add_argument(
        "--duty",
        metavar="ON/OFF",
        help="intermittent efforts: seconds on and off, e.g. 10/5 (default: sustained)",
    )
    p.add_argument(
        "--effort", type=float, default=1.0, help="effort of the on phases, 0..1 (default 1)"
    )
    p.add_argument(
        "--probe-sd", type=float, default=0.05, help="relative sd of a probe (default 0.05)"
    )
    p.add_argument(
        "--min-gap-s",
        type=float,
        default=5.0,
        help="shortest time between probes [s] (default 5)",
    )
    p.add_argument(
        "--loads",
        default=None,
        help="relative loads of planned endurance trials, e.g. 0.3,0.5,0.7,0.9",
    )
    p.add_argument(
        "--joint",
        choices=tuple(ENDURANCE_POWER_LAW),
        default="general",
        help="centre the prior on this joint region (default general)",
    )
    p.add_argument("--out", metavar="SERIES_PLAN.csv", help="write the schedule as a template")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run_design)


def _duty(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        on, off = (float(v) for v in text.split("/"))
    except ValueError:
        raise InputError(
            "--duty", f"{text!r} is not ON/OFF seconds", "give e.g. --duty 10/5"
        ) from None
    if not (on > 0 and off > 0):
        raise InputError("--duty", "both phases must be positive", "give e.g. --duty 10/5")
    return on, off


def run_design(args: argparse.Namespace) -> int:
    """Propose the probe times; print them (and write the template)."""
    import numpy as np

    from ..fatigue.design import design_probes
    from ..fatigue.protocols import Protocol
    from ..fatigue.series import ProbeSeries

    for name, value in (("--hold-s", args.hold_s), ("--min-gap-s", args.min_gap_s)):
        if not value > 0:
            raise InputError(name, "must be positive", f"give e.g. {name} 120")
    if not args.rest_s >= 0:
        raise InputError("--rest-s", "must be >= 0", "give e.g. --rest-s 780")
    if not args.probe_sd > 0:
        raise InputError("--probe-sd", "must be positive", "give e.g. --probe-sd 0.05")
    if not 0 < args.effort <= 1:
        raise InputError("--effort", "must lie in (0, 1]", "give e.g. --effort 1")
    out = _check_output(args.out, "--out") if args.out else None
    duty = _duty(args.duty)
    loads = None if args.loads is None else np.array(_loads(args.loads))
    protocol = Protocol(
        hold_s=args.hold_s,
        probe_interval_s=args.min_gap_s,
        rest_s=args.rest_s,
        duty_on_s=None if duty is None else duty[0],
        duty_off_s=None if duty is None else duty[1],
        effort=args.effort,
    )
    try:
        res = design_probes(
            protocol,
            args.probes,
            min_gap_s=args.min_gap_s,
            probe_rel_sd=args.probe_sd,
            prior=FatiguePrior.for_joint(args.joint),
            loads=loads,
            rng=args.seed,
        )
    except ValueError as exc:
        raise InputError("--probes", str(exc), "give a larger --probes budget") from None
    if out is not None:
        n = res.time_s.size
        write_series(
            out, ProbeSeries(res.time_s, res.activation, np.zeros(n), np.ones(n), source="design")
        )
    if args.json:
        print_json(res.to_dict())
        return 0
    rows = [[f"{t:g}", f"{u:g}"] for t, u in zip(res.time_s, res.activation, strict=True)]
    print(format_table(rows, ["time [s]", "activation"]))
    e, b = res.expected_sd, res.baseline_sd
    print(
        f"expected relative sd: tau_F_s {100 * e['tau_F_s']:.1f} %, tau_R_s "
        f"{100 * e['tau_R_s']:.1f} % (evenly spaced: {100 * b['tau_F_s']:.1f} %, "
        f"{100 * b['tau_R_s']:.1f} %)"
    )
    if out is not None:
        print(f"wrote {out}")
    return 0


# ---------------------------------------------------------------------------
# fit
# ---------------------------------------------------------------------------


def _check_output(path: str, option: str) -> Path:
    p = Path(path)
    if p.is_dir():
        raise InputError(option, f"{path} is a directory", "give a file name")
    if not p.parent.exists():
        raise InputError(option, f"the folder {p.parent} does not exist", "create it first")
    return p


def run_fit(args: argparse.Namespace) -> int:
    """Fit the posterior; print the JSON object or a table."""
    if not args.tap_ms > 0:
        raise InputError("--tap-ms", "must be positive", "give the tap duration in ms, e.g. 15")
    plot = _check_output(args.plot, "--plot") if args.plot else None
    save = _check_output(args.save, "--save") if args.save else None
    prior = FatiguePrior.for_joint(args.joint)
    config = dataclasses.replace(FATIGUE_SAMPLER_CONFIG, progress=args.progress)
    endurance = read_endurance(args.endurance) if args.endurance else None
    if args.manifest:
        res = fit_protocol_manifest(
            args.manifest,
            endurance,
            prior=prior,
            config=config,
            tap_duration_s=args.tap_ms / 1e3,
            rng=args.seed,
        )
    else:
        res = fit_fatigue(
            read_series(args.series), endurance, prior=prior, config=config, rng=args.seed
        )
    if plot is not None:
        save_figure(plot_fatigue_fit(res), plot)
    if save is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            save_netcdf(res.idata, save)
    if args.json:
        print_json(res.to_dict())
    else:
        print(_text(res))
    return 0


def _text(res: FatigueResult) -> str:
    rows = []
    for name in FATIGUE_PARAMETERS:
        flag = "prior only" if name in res.prior_only else ""
        rows.append([name, _UNITS[name], summary_text(res.summaries[name].to_dict()), flag])
    out = [format_table(rows, ["parameter", "unit", "mean ± sd [95 % HDI]", ""])]
    d = res.diagnostics
    out.append(
        f"MCMC: {'converged' if d.converged else 'NOT converged'} (R-hat {fmt(d.rhat_max)}, "
        f"bulk ESS {fmt(d.ess_bulk_min)}, {res.n_probes} probes, {res.n_trials} endurance trials)"
    )
    if not d.converged:
        out.append("  " + "; ".join(d.reasons))
    if res.probes is not None:
        s = res.probes.series
        prow = [
            [t, u, f"{m:.4g} ± {sd:.2g}"]
            for t, u, m, sd in zip(s.time_s, s.activation, s.Pi_T_mean, s.Pi_T_sd, strict=True)
        ]
        out.append("")
        out.append(format_table(prow, ["time [s]", "activation", "Pi_T (state posterior)"]))
        for f, e in res.probes.rejected:
            out.append(f"rejected tap {f}: {e}")
    if res.note:
        out.append("note: " + res.note)
    return "\n".join(out)


# ---------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------


def _loads(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(
            "--loads",
            f"{text!r} is not a list of numbers",
            "give comma-separated loads, e.g. 0.3,0.5,0.7,0.9",
        ) from None
    if not values or not all(0.0 < v < 1.0 for v in values):
        raise InputError(
            "--loads",
            f"{text!r}: loads must lie in (0, 1)",
            "give fractions of fresh MVC, e.g. 0.3,0.5,0.7,0.9",
        )
    return values


def run_simulate(args: argparse.Namespace) -> int:
    """Simulate and write the protocol files."""
    base = reference_curves(args.joint)
    values = {
        "c_inf": args.c_inf,
        "tau_F_s": args.tau_f_s,
        "tau_R_s": args.tau_r_s,
        "b0_s": args.b0_s,
        "b1": args.b1,
    }
    params = {k: (getattr(base, k) if v is None else v) for k, v in values.items()}
    try:
        curves = FatigueCurves(**params)
    except (TypeError, ValueError) as exc:
        raise InputError(
            "arguments", str(exc), "see bayesmuscle fatigue simulate --help"
        ) from None
    if not args.pi_t_max > 0:
        raise InputError("--pi-t-max", "must be positive", "give e.g. --pi-t-max 3")
    if not args.probe_sd > 0:
        raise InputError("--probe-sd", "must be positive", "give e.g. --probe-sd 0.05")
    if not args.scatter >= 0:
        raise InputError("--scatter", "must be >= 0", "give e.g. --scatter 0.08")
    if args.taps < 0 or args.taps == 1:
        raise InputError("--taps", "must be 0 or at least 2", "give e.g. --taps 6")
    loads = None if args.no_endurance else _loads(args.loads)
    gen_series, gen_trials, gen_taps = spawn(args.seed, 3)
    try:
        series = simulate_protocol(
            curves, args.pi_t_max, probe_rel_sd=args.probe_sd, hold_s=args.hold_s, rng=gen_series
        )
    except ValueError as exc:
        raise InputError("--hold-s", str(exc), "give a multiple of 10 s, e.g. 120") from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("--out", f"{out} is a file", "give a folder")
    written = [write_series(out / "SERIES.csv", series)]
    if loads is not None:
        trials = simulate_endurance_trials(curves, loads, scatter=args.scatter, rng=gen_trials)
        written.append(write_endurance(out / "ENDURANCE.csv", trials))
    if args.taps:
        try:
            written.append(
                simulate_probe_manifest(
                    out / "taps",
                    curves,
                    args.pi_t_max,
                    time_s=series.time_s,
                    activation=series.activation,
                    Pi_d=args.pi_d,
                    f0_hz=args.f0_hz,
                    k_probe=args.taps,
                    snr_db=args.snr_db,
                    rng=gen_taps,
                )
            )
        except ValueError as exc:
            raise InputError(
                "arguments", str(exc), "see bayesmuscle fatigue simulate --help"
            ) from None
    truth = {
        "Pi_T_max": args.pi_t_max,
        **params,
        "probe_rel_sd": args.probe_sd,
        "endurance_log_sd": None if loads is None else args.scatter,
        "seed": args.seed,
    }
    atomic_write_text(out / "truth.json", json.dumps(truth, indent=2) + "\n")
    if args.json:
        print_json({"files": [str(p) for p in written], "truth": str(out / "truth.json")})
        return 0
    print(f"wrote {', '.join(str(p) for p in written)} and {out / 'truth.json'}")
    return 0
