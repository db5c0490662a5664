"""``bayesmuscle db trend``: the fatigue trend of a muscle over sessions, and a recovery forecast.

``bayesmuscle db trend --db DB --subject S --muscle M [--side L|R] [--quantity Pi_T|F_hz|
S_n_per_m] [--load LOAD.csv] [--tolerance 0.02] [--json] [--plot OUT.png]`` fits a
state-space model over the stored sessions (:func:`bayesmuscle.store.fatigue.history_trend`,
:mod:`bayesmuscle.fatigue.trend`): each session's posterior mean and sd is a
measurement of the muscle's level, which deviates from its baseline with the training
load (LOAD.csv: ``date,load``) and recovers exponentially between sessions. With
``--json``, stdout is the object of :meth:`~bayesmuscle.fatigue.trend.TrendResult.to_dict`::

    {"quantity": "Pi_T", "sessions": [..], "t_days": [..], "observed": [..],
     "observed_rel_sd": [..],
     "filtered": {"mean": [..], "low95": [..], "high95": [..]},
     "smoothed": {"mean": [..], "low95": [..], "high95": [..]},
     "baseline": {"value": .., "low95": .., "high95": ..},
     "deviation": {"mean": .., "sd": ..},
     "parameters": {"tau_days": .., "gain_per_load": .., "q": .., "sigma_day": ..},
     "forecast": {"days_to_baseline": .., "tolerance": .., "message": "..",
                  "days": [..], "mean": [..], "low95": [..], "high95": [..]},
     "n_sessions": .., "n_loads": .., "log_likelihood": ..}
"""

from __future__ import annotations

import argparse
import math

from ..errors import InputError
from ._common import (
    FIGURE_SUFFIXES,
    add_json,
    check_output_file,
    format_table,
    print_json,
    save_figure,
)

TREND_QUANTITIES = ("Pi_T", "F_hz", "S_n_per_m")


def register(dbsub: argparse._SubParsersAction) -> None:
    """Add ``db trend`` (called by :func:`bayesmuscle.cli.db.register`)."""
    from .db import _add_db, _add_model_filter, _add_muscle, _add_parser, _add_source

    p = _add_parser(
        dbsub,
        "trend",
        help="fatigue trend over sessions (Kalman filter and smoother) and a recovery forecast",
        description=(
            "Follow a muscle's Pi_T (or the device's F or S) over its sessions with a "
            "state-space model: each session's posterior mean and sd measure the muscle's "
            "level, which deviates from baseline with the training load (--load "
            "LOAD.csv: date,load) and recovers exponentially between sessions. Prints the "
            "filtered and smoothed level with 95 % bands and when the muscle is expected "
            "back at baseline (within --tolerance) without further load."
        ),
        epilog=(
            "bayesmuscle db trend --db cohort.sqlite --subject S01 --muscle gastrocnemius "
            "--side L --load load.csv --plot trend.png"
        ),
    )
    _add_db(p)
    _add_muscle(p)
    p.add_argument(
        "--quantity",
        choices=TREND_QUANTITIES,
        default="Pi_T",
        help="Pi_T of the analyses (default) or the device's F_hz / S_n_per_m",
    )
    p.add_argument("--load", metavar="LOAD.csv", help="training loads: header date,load")
    p.add_argument(
        "--tolerance",
        type=float,
        default=0.02,
        metavar="T",
        help="relative deviation counted as back at baseline (default 0.02 = 2 %%)",
    )
    _add_model_filter(p, "analyses of this model: %(choices)s")
    _add_source(p, "use only")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="draw the trend")
    add_json(p)
    p.set_defaults(func=run_trend)


def run_trend(args: argparse.Namespace) -> int:
    """Fit the trend and print it."""
    from ..fatigue.plot import plot_trend
    from ..fatigue.trend import read_load
    from ..store.fatigue import history_trend
    from .db import _source

    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    if not (math.isfinite(args.tolerance) and 0 < args.tolerance < 1):
        raise InputError(
            "--tolerance",
            f"must lie in (0, 1), got {args.tolerance!r}",
            "give a relative deviation, e.g. --tolerance 0.02",
        )
    load = read_load(args.load) if args.load else None
    res = history_trend(
        args.db,
        args.subject,
        args.muscle,
        quantity=args.quantity,
        side=args.side,
        model=args.model,
        source=_source(args),
        load=load,
        tolerance=args.tolerance,
    )
    if args.plot:
        save_figure(plot_trend(res), args.plot)
    if args.json:
        print_json(res.to_dict())
        return 0
    d = res.to_dict()
    rows = [
        [
            s,
            f"{o:.4g}",
            f"{fm:.4g} [{fl:.4g}, {fh:.4g}]",
            f"{sm:.4g} [{sl:.4g}, {sh:.4g}]",
        ]
        for s, o, fm, fl, fh, sm, sl, sh in zip(
            d["sessions"],
            d["observed"],
            d["filtered"]["mean"],
            d["filtered"]["low95"],
            d["filtered"]["high95"],
            d["smoothed"]["mean"],
            d["smoothed"]["low95"],
            d["smoothed"]["high95"],
            strict=True,
        )
    ]
    print(f"{args.subject} {args.muscle}: {res.quantity} over {len(rows)} sessions")
    print(format_table(rows, ["session", "observed", "filtered [95 %]", "smoothed [95 %]"]))
    p = d["parameters"]
    print(
        f"baseline {d['baseline']['value']:.4g} [{d['baseline']['low95']:.4g}, "
        f"{d['baseline']['high95']:.4g}]; recovery time constant {p['tau_days']:.2g} days, "
        f"day-to-day sd {100 * p['sigma_day']:.1f} %, {res.n_loads} loads"
    )
    print(res.message)
    if args.plot:
        print(f"wrote {args.plot}")
    return 0
