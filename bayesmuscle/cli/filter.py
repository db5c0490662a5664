"""``bayesmuscle filter``: track a tap's modal amplitude and damping with the UKF."""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..recording import atomic_write_text, read_tap_csv
from ._common import (
    FIGURE_SUFFIXES,
    add_json,
    check_output_file,
    check_tap_ms,
    example,
    fmt,
    print_json,
    save_figure,
)

if TYPE_CHECKING:
    from ..ukf import FilterResult

#: Header of the ``--track`` CSV.
TRACK_HEADER = ("time_s", "q_m", "q_sd_m", "n", "n_sd", "beta", "beta_sd")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``filter`` subcommand."""
    p = sub.add_parser(
        "filter",
        help="track q(tau) and the damping n(tau) of one tap (unscented Kalman filter)",
        description="Run the unscented Kalman filter and RTS smoother over the free "
        "oscillation of one tap (a tap CSV with header time_s,acceleration_m_s2). The "
        "state is the first mode's amplitude q [m] (its second derivative is the "
        "acceleration), dq/dtau, the damping ratio n and log T_* (both random walks) "
        "and the offset; the process and measurement noise are chosen by maximum "
        "likelihood. Prints the smoothed n, beta and f_hz where n is best determined, "
        "and the mean normalised innovation squared (NIS, about 1 when the model fits). "
        "Exit status 1 if the filter diverged (the reason is printed).",
        epilog=example(
            "bayesmuscle filter tap.csv --track track.csv --plot filter.png\n"
            "bayesmuscle filter tap.csv --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE", help="tap CSV (time_s,acceleration_m_s2)")
    p.add_argument(
        "--track",
        metavar="OUT.csv",
        default=None,
        help="write one row per filtered sample: " + ",".join(TRACK_HEADER),
    )
    p.add_argument("--plot", metavar="OUT.png", default=None, help="save the filter figure")
    p.add_argument(
        "--tap-ms",
        type=float,
        default=15.0,
        help="duration of the tap force [ms]; filtering starts after it (default 15)",
    )
    add_json(p)
    p.set_defaults(func=run)


def _track_text(result: FilterResult) -> str:
    sm = result.smoothed
    cols = (result.time_s, sm.q_m, sm.q_sd_m, sm.n, sm.n_sd, sm.beta, sm.beta_sd)
    buf = io.StringIO()
    buf.write(",".join(TRACK_HEADER) + "\n")
    for row in zip(*cols, strict=True):
        buf.write(",".join("nan" if not math.isfinite(v) else f"{v:.10g}" for v in row) + "\n")
    return buf.getvalue()


def run(args: argparse.Namespace) -> int:
    """Filter one tap and report."""
    check_tap_ms(args.tap_ms)
    check_output_file(args.track, "--track")
    check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    from ..ukf import filter_tap, plot_filter

    rec = read_tap_csv(args.file, tap_duration_s=args.tap_ms / 1e3)
    result = filter_tap(rec)
    if args.track:
        atomic_write_text(Path(args.track), _track_text(result))
    if args.plot:
        save_figure(plot_filter(result, rec), args.plot)
    status = 1 if result.diverged else 0
    notes = [*rec.metadata.get("notes", ()), *result.notes]
    for note in notes:
        print(f"note: {args.file}: {note}", file=sys.stderr)
    if args.json:
        print_json(
            {"file": str(args.file), **result.to_dict(), **({"notes": notes} if notes else {})}
        )
        return status
    print(f"file      {args.file}")
    print(f"samples   {result.time_s.size} filtered (from t = {result.time_s[0]:.4f} s)")
    for name, est, digits in (
        ("n", result.n, 4),
        ("beta", result.beta, 4),
        ("f_hz", result.f_hz, 5),
    ):
        print(f"{name:<9} {fmt(est.mean, digits)} ± {fmt(est.sd, 2)}")
    print(
        f"          (smoothed, at t = {result.time_s[result.summary_index]:.4f} s where n "
        "is best determined)"
    )
    lo, hi = float(np.nanmin(result.smoothed.n)), float(np.nanmax(result.smoothed.n))
    print(f"n range   {fmt(lo)} .. {fmt(hi)} over the recording (smoothed)")
    print(f"NIS mean  {fmt(result.nis_mean, 3)} (about 1 when the model fits)")
    noise = result.noise
    print(
        f"noise     sigma_n {fmt(noise.sigma_n_per_sqrt_s, 2)} s^-1/2, sigma_logT "
        f"{fmt(noise.sigma_log_T_per_sqrt_s, 2)} s^-1/2, measurement sd "
        f"{fmt(noise.measurement_sd_m_s2, 3)} m/s^2 (maximum likelihood)"
    )
    if result.diverged:
        print(f"DIVERGED  {result.reason}")
    if args.track:
        print(f"wrote track to {args.track}")
    if args.plot:
        print(f"wrote figure to {args.plot}")
    return status
