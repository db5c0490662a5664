"""Population effects and asymmetry on the command line: options, tables and figures.

Shared by ``bayesmuscle myoton EXPORT --population`` / ``--pair-by side`` (this
module's :func:`run_myoton`) and ``bayesmuscle db population``
(:mod:`bayesmuscle.cli.db_population`). The analysis is
:mod:`bayesmuscle.population`; this module only reads the options, prints and draws.

JSON
    ``"population"``: one row per site pair, side and quantity
    (:meth:`bayesmuscle.population.PopulationRow.to_dict`: ``reference_pattern``,
    ``loaded_pattern``, ``side``, ``quantity``, ``mean_change``, ``ratio``,
    ``between_subject_sd`` as SUMMARY ``{"mean", "sd", "hdi95"}``, ``p_increase``,
    ``n_subjects``, ``subjects`` with each one's shrunken estimate, ``covariates``,
    ``classical`` (the paired t analysis), ``checks``, ``notes``);
    ``"population_skipped"``: the site pairs and quantities with too few subjects.
    ``"asymmetry"`` (``--pair-by side``): one row per site and quantity
    (:meth:`bayesmuscle.population.asymmetry.AsymmetryRow.to_dict`), and
    ``"asymmetry_skipped"``.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._common import (
    FIGURE_SUFFIXES,
    check_output_dir,
    check_output_file,
    format_table,
    print_json,
    save_figure,
)

#: ``--covariates`` choices (:data:`bayesmuscle.population.cohort.COVARIATES`, written out so
#: the parser does not import the analysis; a test checks they are the same).
COVARIATES = ("gender", "bmi", "dominant_side")
#: ``--quantities`` choices (:data:`bayesmuscle.population.quantities.CONDITION_QUANTITIES`
#: and ``PAIR_QUANTITIES``).
QUANTITIES = ("F_hz", "S_n_per_m", "D", "R_ms", "C", "Pi_T", "r_alpha")
#: Default normal band of ``|SI|`` [%] (:data:`bayesmuscle.population.asymmetry.BAND_PERCENT`).
BAND_PERCENT = 10.0


def add_model_options(p: argparse.ArgumentParser) -> None:
    """``--tails``, ``--band``, ``--plot`` and ``--figures`` (myoton and db population)."""
    p.add_argument(
        "--tails",
        choices=("normal", "student"),
        default="normal",
        help="between-subject distribution of the population model: normal (exact "
        "posterior, default) or Student-t with 4 degrees of freedom (robust to an odd "
        "subject; MCMC, slower)",
    )
    p.add_argument(
        "--quantities",
        nargs="+",
        choices=QUANTITIES,
        metavar="Q",
        default=None,
        help="only these quantities: %(choices)s (default: every one the analysis has)",
    )
    p.add_argument(
        "--band",
        type=float,
        default=BAND_PERCENT,
        metavar="PERCENT",
        help="normal band of the symmetry index |SI| for --pair-by side, in %% (default "
        "%(default)g: a side difference above 10 %% is called asymmetric)",
    )
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="draw the cohort overview (every site pair's population effect; for "
        "--pair-by side the forest plot of the first site)",
    )
    p.add_argument(
        "--figures",
        metavar="DIR",
        help="write every figure into DIR: the cohort overview, a forest plot per row "
        "(subjects' shrunken estimates and the population diamond) and the posterior "
        "densities of each condition's population mean",
    )


def add_options(p: argparse.ArgumentParser) -> None:
    """The options ``bayesmuscle myoton`` adds for studies."""
    g = p.add_argument_group(
        "studies",
        "population effects of --reference -> --loaded across subjects (--population), "
        "or Left against Right (--pair-by side)",
    )
    g.add_argument(
        "--population",
        action="store_true",
        help="the population effect of the loaded condition on F_hz, S_n_per_m, D, R_ms, "
        "C (and Pi_T, r_alpha from the pairs' fits unless --device-only): a "
        "hierarchical model over subjects fed by each subject's posterior of its change, "
        "per site pair and side, next to the classical paired t test",
    )
    g.add_argument(
        "--covariates",
        nargs="+",
        choices=COVARIATES,
        metavar="NAME",
        default=(),
        help="regressors from the export's own columns: gender, bmi, dominant_side "
        "(whether the measured side is the dominant one); their coefficients are reported",
    )
    add_model_options(g)  # type: ignore[arg-type]


def refuse_study_options(args: argparse.Namespace) -> None:
    """Study options given without ``--population`` or ``--pair-by side`` are an error."""
    given = [
        name
        for name, default in (
            ("--covariates", ()),
            ("--plot", None),
            ("--figures", None),
            ("--quantities", None),
            ("--tails", "normal"),
            ("--band", BAND_PERCENT),
        )
        if getattr(args, name[2:].replace("-", "_")) not in (default, [], ())
    ]
    if given:
        raise InputError(
            given[0],
            "applies to population effects or the asymmetry only",
            "add --population (with --reference and --loaded) or --pair-by side",
        )


def check_outputs(args: argparse.Namespace) -> None:
    """``--plot`` and ``--figures`` are checked before any work."""
    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    check_output_dir(args.figures, "--figures")


# ---------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------


def _s(summary: dict[str, Any] | None, digits: int = 3) -> str:
    if summary is None or summary.get("mean") is None:
        return "-"
    lo, hi = summary["hdi95"]

    def f(x):
        return "-" if x is None else f"{x:.{digits}g}"

    return f"{f(summary['mean'])} [{f(lo)}, {f(hi)}]"


def _pair_label(d: dict[str, Any]) -> str:
    ref = d.get("reference_pattern") or d.get("reference_state") or ""
    load = d.get("loaded_pattern") or d.get("loaded_state") or ""
    return f"{ref} -> {load}"


def population_text(effects) -> str:
    """The human-readable table of :class:`~bayesmuscle.population.PopulationEffects`."""
    rows = []
    for d in effects.to_dict():
        c = d["classical"]
        rows.append(
            (
                _pair_label(d),
                d.get("side") or "-",
                d["quantity"],
                d["n_subjects"],
                _s(d["mean_change"]),
                _s(d["ratio"]),
                _s(d["between_subject_sd"]),
                f"{d['p_increase']:.3f}",
                f"{c['mean']:.3g} [{c['ci95'][0]:.3g}, {c['ci95'][1]:.3g}], p {c['p_value']:.1e}",
            )
        )
    lines = [
        "Population effects (posterior mean [95 % HDI]; change = loaded - reference, for "
        "Pi_T the value, for r_alpha r_alpha - 1; ratio = loaded/reference)",
        format_table(
            rows,
            [
                "pair",
                "side",
                "quantity",
                "n",
                "mean change",
                "ratio",
                "between-subject sd",
                "P(increase)",
                "paired t: mean [95 % CI]",
            ],
        ),
    ]
    for r in effects.rows:
        for k, v in r.change.coefficient_summaries().items():
            lines.append(
                f"{_pair_label(r.keys)} {r.keys.get('side', '')} {r.quantity}: coefficient "
                f"of {k} {v.mean:.3g} [{v.hdi_low:.3g}, {v.hdi_high:.3g}] per unit"
            )
        for note in r.notes:
            lines.append(
                f"note: {_pair_label(r.keys)} {r.keys.get('side', '')} {r.quantity}: {note}"
            )
    for s in effects.skipped:
        lines.append(
            f"left out: {_pair_label(s)} {s.get('side', '')} {s['quantity']}: {s['reason']} "
            f"({s['n_subjects']})"
        )
    return "\n".join(lines)


def asymmetry_text(result) -> str:
    """The human-readable tables of :class:`~bayesmuscle.population.asymmetry.AsymmetryResult`."""
    lines = []
    for d in result.to_dict():
        site = d.get("pattern") or d.get("state") or "-"
        lines.append(
            f"\n{d.get('object', '')} {d.get('location', '')} {site}, {d['quantity']}: "
            f"population SI {_s(d['population_si'])} %, between-subject sd "
            f"{_s(d['between_subject_sd'])} %, P(left higher) {d['p_left_higher']:.3f}, "
            f"{d['n_subjects']} subjects; band ±{d['band_percent']:g} %: "
            + ", ".join(f"{k} {v}" for k, v in d["flags"].items())
        )
        rows = [
            (
                s["subject"],
                s["date"] or "-",
                f"{s['left_mean']:.4g}",
                f"{s['right_mean']:.4g}",
                _s(s["si"]),
                _s(s["shrunken"]),
                f"{s['p_outside_band']:.2f}",
                s["flag"],
            )
            for s in d["subjects"]
        ]
        lines.append(
            format_table(
                rows,
                [
                    "subject",
                    "date",
                    "left",
                    "right",
                    "SI % [95 % HDI]",
                    "shrunken",
                    "P(|SI|>band)",
                    "flag",
                ],
            )
        )
    head = "Asymmetry: SI = (L - R) / ((L + R) / 2) x 100 % (posterior mean [95 % HDI])"
    tail = [
        f"left out: {s.get('pattern') or s.get('state')} {s['quantity']}: {s['reason']}"
        for s in result.skipped
    ]
    return "\n".join([head, *lines, *tail])


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")[:60] or "row"


def write_figures(
    args: argparse.Namespace, effects=None, asym=None, conditions=None
) -> list[Path]:
    """``--plot`` and ``--figures`` of population rows and/or asymmetry rows."""
    from ..population.figures import (
        forest_plot,
        plot_cohort_overview,
        plot_condition_densities,
    )

    written: list[Path] = []
    if args.plot:
        if effects is not None and effects.rows:
            fig = plot_cohort_overview(effects)
        elif asym is not None and asym.rows:
            fig = forest_plot(asym.rows[0])
        else:
            raise InputError("--plot", "there is nothing to draw", "see the notes above")
        written.append(save_figure(fig, args.plot))
    if args.figures:
        folder = Path(args.figures)
        folder.mkdir(parents=True, exist_ok=True)
        if effects is not None and effects.rows:
            written.append(save_figure(plot_cohort_overview(effects), folder / "overview.png"))
            for k, r in enumerate(effects.rows, 1):
                name = f"{_pair_label(r.keys)}_{r.keys.get('side', '')}_{r.quantity}"
                written.append(
                    save_figure(forest_plot(r), folder / f"forest_{k:02d}_{_slug(name)}.png")
                )
                if conditions is not None and r.quantity in COND_QUANTITIES:
                    from ..population.cohort import condition_levels

                    levels = condition_levels(conditions, r, rng=args.seed)
                    if levels:
                        written.append(
                            save_figure(
                                plot_condition_densities(
                                    levels,
                                    r.quantity,
                                    title=f"{_pair_label(r.keys)} ({r.keys.get('side', '')}): "
                                    "population mean per condition",
                                ),
                                folder / f"densities_{k:02d}_{_slug(name)}.png",
                            )
                        )
        if asym is not None:
            for k, r in enumerate(asym.rows, 1):
                name = f"{r.keys.get('pattern') or r.keys.get('state')}_{r.quantity}"
                written.append(
                    save_figure(forest_plot(r), folder / f"asymmetry_{k:02d}_{_slug(name)}.png")
                )
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    return written


#: Condition quantities (densities per condition are drawn for them).
COND_QUANTITIES = ("F_hz", "S_n_per_m", "D", "R_ms", "C")


def _quantities(args: argparse.Namespace, *, pairs: bool, conditions=None) -> list[str] | None:
    """``--quantities`` checked against what the analysis has (``None``: the default)."""
    if args.quantities is None:
        return None
    cond = [q for q in args.quantities if q in COND_QUANTITIES]
    pair = [q for q in args.quantities if q not in COND_QUANTITIES]
    if pair and not pairs:
        raise InputError(
            "--quantities",
            f"{', '.join(pair)} come from the pairs' two-state fits, which this analysis "
            "does not have",
            "leave out --device-only (and --pair-by side), or those quantities",
        )
    if conditions is not None:
        cond = [q for q in cond if f"{q}_posterior_mean" in conditions]
    return list(dict.fromkeys([*cond, *pair]))


# ---------------------------------------------------------------------------
# bayesmuscle myoton --population / --pair-by side
# ---------------------------------------------------------------------------


def run_myoton(args: argparse.Namespace) -> int:
    """``bayesmuscle myoton EXPORT --population`` or ``--pair-by side``."""
    from ..export import analyze_export, shared_alpha_check
    from ..population import population_effects, subject_info
    from ..population.asymmetry import asymmetry
    from ..population.pairing import guess_pair_by
    from ..recording import atomic_write_text, read_device_export
    from .myoton import _csv_paths, _stored_text, export_filter, print_notes

    side = args.pair_by == "side"
    if side and (args.reference or args.loaded):
        raise InputError(
            "--pair-by side",
            "pairs Left against Right of the same condition; --reference/--loaded pair "
            "two conditions",
            "leave out --reference and --loaded, or pair by state or pattern with --population",
        )
    if not side and not (args.reference and args.loaded):
        raise InputError(
            "--population",
            "needs the reference and the loaded condition",
            "give --reference and --loaded (e.g. --reference Prone --loaded Sit.)",
        )
    if side and args.covariates:
        raise InputError("--covariates", "apply to --population effects", "leave out --covariates")
    check_outputs(args)
    csv_paths = _csv_paths(args.csv) if args.csv else None
    if args.db:
        from ..store import store_info

        store_info(args.db)
    taps = read_device_export(args.export, encoding=args.encoding, dayfirst=args.dayfirst)
    select = export_filter(args)
    fit = not (args.device_only or side)
    pair_by = None
    if not side:
        pair_by = args.pair_by or guess_pair_by(select(taps), args.reference)
    result = analyze_export(
        taps,
        pair_by=pair_by if fit else None,
        reference=args.reference if fit else None,
        loaded=args.loaded if fit else None,
        model=args.model,
        select=select,
        workers=args.workers,
        singles=False,  # only pairs enter a population effect
        fit=fit,
        rng=args.seed,
    )
    print_notes(result.notes, result.dropped)
    if csv_paths:
        from .._io import spreadsheet_safe_frame

        for path, table in zip(csv_paths, (result.conditions, result.pairs), strict=True):
            atomic_write_text(path, spreadsheet_safe_frame(table).to_csv(index=False))
            print(f"wrote {path}", file=sys.stderr)
    effects = asym = None
    if side:
        asym = asymmetry(
            result.conditions,
            quantities=_quantities(args, pairs=False),
            band_percent=args.band,
            tails=args.tails,
            rng=args.seed,
        )
        if not asym.rows:
            raise InputError(
                "--pair-by side",
                "no site has both sides measured in enough subjects "
                f"({'; '.join(sorted({s['reason'] for s in asym.skipped})) or 'no sides'})",
                "export Left and Right of the same site, subject and date",
            )
    else:
        pairs = result.pairs if fit and len(result.pairs) else None
        effects = population_effects(
            result.conditions,
            reference=args.reference,
            loaded=args.loaded,
            pair_by=pair_by,  # type: ignore[arg-type]
            pairs=pairs,
            quantities=_quantities(args, pairs=pairs is not None, conditions=result.conditions),
            covariates=tuple(args.covariates),
            info=subject_info(select(taps)) if args.covariates else None,
            tails=args.tails,
            rng=args.seed,
        )
        if not effects.rows:
            raise InputError(
                "--population",
                "no site pair has enough subjects for a population effect "
                f"({'; '.join(sorted({s['reason'] for s in effects.skipped}))})",
                "analyse an export with more subjects, or fewer --covariates",
            )
    stored = None
    if args.db:
        from ..store import store_export

        stored = store_export(args.db, result, source=args.export, seed=args.seed)
    write_figures(args, effects, asym, result.conditions)
    if args.json:
        out: dict[str, Any] = result.to_dict()
        if fit and len(result.pairs):
            out["shared_alpha"] = shared_alpha_check(result.pairs)
        if effects is not None:
            out["population"] = effects.to_dict()
            out["population_skipped"] = [dict(s) for s in effects.skipped]
        if asym is not None:
            out["asymmetry"] = asym.to_dict()
            out["asymmetry_skipped"] = [dict(s) for s in asym.skipped]
        if stored is not None:
            out["db"] = stored.to_dict()
        print_json(out)
        return 0
    print(population_text(effects) if effects is not None else asymmetry_text(asym))
    if stored is not None:
        print(_stored_text(stored))
    return 0
