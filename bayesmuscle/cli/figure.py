"""``bayesmuscle figure``: the paper's figures from the model."""

from __future__ import annotations

import argparse
import math

from ..errors import InputError
from ._common import FIGURE_SUFFIXES, add_json, check_output_file, example, print_json, save_figure


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``figure`` subcommand."""
    p = sub.add_parser(
        "figure",
        help="draw the paper's figures (universal curve, tension surface)",
        description="Draw the model's figures: the universal curve Pi_T(x) (Fig. 8) "
        "and the tension surface T(k, L) at a given Pi_T (Fig. 9).",
        epilog=example(
            "bayesmuscle figure universal-curve -o fig8.png\n"
            "bayesmuscle figure tension-surface --pi-t 6 -o fig9.png"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    figs = p.add_subparsers(dest="figure", metavar="FIGURE")
    figs.required = True
    u = figs.add_parser(
        "universal-curve",
        help="Pi_T against x = beta/beta_0: the paper's curve and the exact ones",
        description="The universal curve Pi_T(x) (Fig. 8), the paper's small-beta form "
        "and the exact curves for the given relaxed decrements.",
        epilog=example("bayesmuscle figure universal-curve --beta0 0.5 1.0 1.6 -o fig8.png"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    u.add_argument("-o", "--output", required=True, metavar="F.png", help="image file to write")
    u.add_argument(
        "--beta0",
        type=float,
        nargs="+",
        default=[0.5, 1.0, 1.6],
        metavar="B",
        help="relaxed decrements for the exact curves (default 0.5 1.0 1.6)",
    )
    add_json(u)
    u.set_defaults(func=run)
    t = figs.add_parser(
        "tension-surface",
        help="the surface T(k, L) at a given Pi_T",
        description="Active tension T = Pi_T k L^2 / pi^2 over layer stiffness k and "
        "fibre length L (Fig. 9).",
        epilog=example("bayesmuscle figure tension-surface --pi-t 6 -o fig9.png"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    t.add_argument("-o", "--output", required=True, metavar="F.png", help="image file to write")
    t.add_argument("--pi-t", type=float, default=6.0, help="tension complex Pi_T (default 6)")
    add_json(t)
    t.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Draw the requested figure and write it."""
    out = check_output_file(args.output, "-o/--output", FIGURE_SUFFIXES)
    if args.figure == "universal-curve":
        if any(not (b > 0 and math.isfinite(b)) for b in args.beta0):
            raise InputError("--beta0", "decrements must be positive", "give values like 1.0")
    elif not (args.pi_t >= 0 and math.isfinite(args.pi_t)):
        raise InputError("--pi-t", "Pi_T must be >= 0 and finite", "give a value like 6")
    from ..plots import plot_tension_surface, plot_universal_curve

    if args.figure == "universal-curve":
        fig = plot_universal_curve(args.beta0)
    else:
        fig = plot_tension_surface(args.pi_t)
    written = save_figure(fig, out)
    if args.json:
        print_json({"figure": args.figure, "path": str(written)})
    else:
        print(f"wrote {written}")
    return 0
