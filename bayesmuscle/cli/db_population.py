"""``bayesmuscle db population``: population effects and asymmetry from the store.

The conditions stored by ``bayesmuscle myoton EXPORT --db`` (the device's F, S, D,
R, C of every condition) and the stored pair analyses (``Pi_T``, ``r_alpha``) feed
the same analysis as ``bayesmuscle myoton EXPORT --population`` (or ``--pair-by
side``): :func:`bayesmuscle.population.stored.stored_conditions`,
:func:`~bayesmuscle.population.stored.stored_pairs`, then
:func:`~bayesmuscle.population.population_effects` or
:func:`~bayesmuscle.population.asymmetry.asymmetry`. JSON as for ``myoton``:
``"population"`` / ``"population_skipped"`` or ``"asymmetry"`` /
``"asymmetry_skipped"``, and ``"n_conditions"``, ``"n_pairs"`` read from the store.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

from ..errors import InputError
from ._common import STATE_MODELS, add_json, add_seed, example, print_json
from .population import (
    COVARIATES,
    add_model_options,
    asymmetry_text,
    check_outputs,
    population_text,
)


def register(dbsub: argparse._SubParsersAction) -> None:
    """Add ``db population`` to the ``db`` subcommands."""
    p = dbsub.add_parser(
        "population",
        help="population effect of --reference -> --loaded, or Left against Right, "
        "across the stored subjects",
        description=textwrap.fill(
            "The population effect of the loaded condition across the subjects "
            "of the store (a hierarchical model over subjects fed by each subject's posterior "
            "of its change, next to the classical paired t test), per site pair, side and "
            "quantity: F_hz, S_n_per_m, D, R_ms, C of the stored device conditions and Pi_T, "
            "r_alpha of the stored pair analyses. With --pair-by side: the symmetry index "
            "Left against Right per subject, in the cohort, and each subject against --band.",
            79,
        ),
        epilog=example(
            "bayesmuscle db population --db cohort.sqlite --reference Prone --loaded Sit. "
            "--plot overview.png\n"
            "bayesmuscle db population --db cohort.sqlite --pair-by side --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--db", required=True, metavar="PATH", help="the store (an SQLite file)")
    p.add_argument("--reference", help="reference State, or Pattern text (e.g. Prone)")
    p.add_argument("--loaded", help="loaded State, or the Pattern text replacing it (e.g. Sit.)")
    p.add_argument(
        "--pair-by",
        choices=("state", "pattern", "side"),
        default=None,
        help="pair by State or Pattern (default: State if --reference is one, else "
        "Pattern), or side: Left against Right",
    )
    p.add_argument("--subject", nargs="+", metavar="S", help="only these subjects")
    p.add_argument(
        "--model",
        choices=STATE_MODELS,
        default=None,
        help="Pi_T and r_alpha from the pair analyses of this model (default: the latest)",
    )
    p.add_argument(
        "--covariates",
        nargs="+",
        choices=COVARIATES,
        metavar="NAME",
        default=(),
        help="regressors gender, bmi, dominant_side, read from --info (the store keeps "
        "no subject details)",
    )
    p.add_argument(
        "--info",
        metavar="EXPORT.csv",
        help="a device export whose Gender, BMI and Dominant side columns give the "
        "subjects' covariates",
    )
    add_model_options(p)
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Read the store and print the population effects or the asymmetry."""
    from ..population import population_effects
    from ..population.asymmetry import asymmetry
    from ..population.pairing import guess_pair_by
    from ..population.stored import stored_conditions, stored_pairs
    from .population import _quantities, write_figures

    side = args.pair_by == "side"
    if side and (args.reference or args.loaded):
        raise InputError(
            "--pair-by side",
            "pairs Left against Right; --reference/--loaded pair two conditions",
            "leave out --reference and --loaded",
        )
    if not side and not (args.reference and args.loaded):
        raise InputError(
            "db population",
            "needs the reference and the loaded condition (or --pair-by side)",
            "give --reference and --loaded (e.g. --reference Prone --loaded Sit.)",
        )
    if args.covariates and (side or not args.info):
        raise InputError(
            "--covariates",
            "apply to population effects and need the subjects' details"
            + ("" if side else ", which the store does not keep"),
            "leave out --pair-by side" if side else "give --info EXPORT.csv (a device export)",
        )
    check_outputs(args)
    info = None
    if args.covariates:
        from ..population import subject_info
        from ..recording import read_device_export

        info = subject_info(read_device_export(args.info))
    conditions = stored_conditions(args.db, subjects=args.subject)
    if len(conditions) == 0:
        raise InputError(
            args.db,
            "has no stored device conditions"
            + (f" of {', '.join(args.subject)}" if args.subject else ""),
            "store an export first: bayesmuscle myoton EXPORT.csv --db "
            f"{args.db} (add --device-only for the device's quantities only)",
        )
    if args.subject:
        missing = sorted(set(args.subject) - set(conditions["subject"]))
        if missing:
            raise InputError(
                "--subject", f"no stored conditions of {', '.join(missing)}", "check the names"
            )
    effects = asym = None
    out: dict[str, Any] = {"db": str(args.db), "n_conditions": len(conditions)}
    if side:
        asym = asymmetry(
            conditions,
            quantities=_quantities(args, pairs=False),
            band_percent=args.band,
            tails=args.tails,
            rng=args.seed,
        )
        if not asym.rows:
            raise InputError(
                "--pair-by side",
                "no stored site has both sides of enough subjects",
                "store exports with Left and Right of the same site, subject and date",
            )
        out["asymmetry"] = asym.to_dict()
        out["asymmetry_skipped"] = [dict(s) for s in asym.skipped]
    else:
        pair_by = args.pair_by or guess_pair_by(conditions, args.reference)
        pairs = stored_pairs(args.db, model=args.model)
        if len(pairs):
            pairs = pairs[pairs["subject"].isin(set(conditions["subject"]))]
        out["n_pairs"] = len(pairs)
        effects = population_effects(
            conditions,
            reference=args.reference,
            loaded=args.loaded,
            pair_by=pair_by,
            pairs=pairs if len(pairs) else None,
            quantities=_quantities(args, pairs=bool(len(pairs)), conditions=conditions),
            covariates=tuple(args.covariates),
            info=info,
            tails=args.tails,
            rng=args.seed,
        )
        if not effects.rows:
            raise InputError(
                "db population",
                "no site pair has enough subjects for a population effect "
                f"({'; '.join(sorted({s['reason'] for s in effects.skipped}))})",
                "store the exports of more subjects",
            )
        out["population"] = effects.to_dict()
        out["population_skipped"] = [dict(s) for s in effects.skipped]
    write_figures(args, effects, asym, conditions)
    if args.json:
        print_json(out)
        return 0
    print(population_text(effects) if effects is not None else asymmetry_text(asym))
    return 0
