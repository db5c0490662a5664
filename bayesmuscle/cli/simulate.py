"""``bayesmuscle simulate``: write simulated multiscans as tap CSVs.

Every simulated tap is checked as the analyses check a tap
(:func:`~bayesmuscle.recording.check_tap`) before anything is written: settings
whose taps the package would reject (sampling too slow, too short, NaN noise)
are refused with exit status 2.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from .._random import as_generator
from ..deviations import SPOIL_KINDS, Deviations, Spoil
from ..errors import InputError
from ..model import MuscleState
from ..recording import MAX_FREQUENCY_HZ, MIN_FREQUENCY_HZ, check_tap
from ._common import (
    add_json,
    add_seed,
    check_finite,
    check_output_dir,
    check_tap_ms,
    example,
    print_json,
)

#: Largest settings ``simulate`` accepts: taps per state, odd modes, recording
#: length [s] and sampling rate [Hz] (a tap is 0.4 s at 3.2 kHz).
MAX_TAPS, MAX_MODES, MAX_DURATION_S, MAX_FS_HZ = 1000, 25, 10.0, 200_000.0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = sub.add_parser(
        "simulate",
        help="simulate relaxed/tensed multiscans of a muscle and write tap CSVs",
        description="Simulate what a myotonometer records for a muscle given its state "
        "(Pi_d, Pi_T, relaxed frequency): k taps per state with tap-to-tap scatter, "
        "written as tap CSVs (time_s,acceleration_m_s2) plus truth.json.",
        epilog=example(
            "bayesmuscle simulate --out taps/ --pi-d 0.16 --pi-t 3 --f0-hz 15 --snr-db 30 --seed 1"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the tap CSVs")
    p.add_argument("--pi-d", type=float, default=0.16, help="damping complex Pi_d (0.16)")
    p.add_argument("--pi-t", type=float, default=3.0, help="tension complex Pi_T (3)")
    p.add_argument("--f0-hz", type=float, default=15.0, help="relaxed damped frequency [Hz]")
    p.add_argument(
        "--r-alpha",
        type=float,
        default=1.0,
        help="decay-rate ratio tensed/relaxed (1 = the paper's model)",
    )
    p.add_argument(
        "--state",
        choices=("relaxed", "tensed", "both"),
        default="both",
        help="which multiscans to write (default both)",
    )
    p.add_argument("--k", type=int, default=8, help="taps per state (default 8)")
    p.add_argument("--snr-db", type=float, default=30.0, help="signal-to-noise ratio [dB]")
    p.add_argument("--cv-n", type=float, default=0.03, help="tap-to-tap scatter of n (0.03)")
    p.add_argument(
        "--cv-omega", type=float, default=0.01, help="tap-to-tap scatter of omega_n (0.01)"
    )
    p.add_argument("--n-modes", type=int, default=1, help="odd modes per tap (default 1)")
    p.add_argument(
        "--layer-time-constant-s",
        type=float,
        default=None,
        metavar="B",
        help="use the exact three-element layer with this time constant [s]",
    )
    g = p.add_argument_group(
        "deviations from the one-mode model",
        "real taps are not one damped sinusoid in white noise; each option adds one "
        "deviation (their truth stays Pi_d and Pi_T of the physical parameters)",
    )
    g.add_argument(
        "--noise-rho",
        type=float,
        default=0.0,
        metavar="RHO",
        help="AR(1) noise with this lag-1 correlation (0 = white; SNR on its variance)",
    )
    g.add_argument(
        "--creep-fraction",
        type=float,
        default=0.0,
        metavar="F",
        help="baseline creep after the tap, signed fraction of the peak (e.g. 0.03)",
    )
    g.add_argument(
        "--creep-ms",
        type=float,
        default=100.0,
        metavar="MS",
        help="time constant of the creep [ms] (default 100)",
    )
    g.add_argument(
        "--third-mode-fraction",
        type=float,
        default=0.0,
        metavar="F",
        help="tensed taps get mode 3 at this fraction of mode 1's amplitude (e.g. 0.1)",
    )
    g.add_argument(
        "--spoil",
        choices=SPOIL_KINDS,
        default=None,
        help="spoil one tap per multiscan (a random tap; parameters drawn at random)",
    )
    g.add_argument(
        "--random-deviations",
        type=float,
        default=None,
        metavar="P",
        help="draw a random mix of deviations, each present with probability P "
        "(not with the options above)",
    )
    p.add_argument("--fs-hz", type=float, default=3200.0, help="sampling rate [Hz]")
    p.add_argument("--duration-s", type=float, default=0.4, help="recording length [s]")
    p.add_argument("--tap-ms", type=float, default=15.0, help="tap duration [ms]")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    """Every argument, before anything is simulated."""
    for option, value in (
        ("--pi-d", args.pi_d),
        ("--pi-t", args.pi_t),
        ("--f0-hz", args.f0_hz),
        ("--r-alpha", args.r_alpha),
        ("--snr-db", args.snr_db),
    ):
        check_finite(value, option, example="1")
    check_finite(args.cv_n, "--cv-n", non_negative=True, example="0.03")
    check_finite(args.cv_omega, "--cv-omega", non_negative=True, example="0.01")
    if args.layer_time_constant_s is not None:
        check_finite(
            args.layer_time_constant_s, "--layer-time-constant-s", positive=True, example="0.01"
        )
    check_tap_ms(args.tap_ms)
    for option, value, top in (("--k", args.k, MAX_TAPS), ("--n-modes", args.n_modes, MAX_MODES)):
        if not 1 <= value <= top:
            raise InputError(option, f"must be from 1 to {top}, got {value}", "give a count")
    check_finite(args.duration_s, "--duration-s", positive=True, example="0.4")
    check_finite(args.fs_hz, "--fs-hz", positive=True, example="3200")
    if args.duration_s > MAX_DURATION_S or args.fs_hz > MAX_FS_HZ:
        raise InputError(
            "--duration-s/--fs-hz",
            f"at most {MAX_DURATION_S:g} s at {MAX_FS_HZ:g} Hz",
            "a tap is recorded for about 0.4 s at 3200 Hz",
        )


def run(args: argparse.Namespace) -> int:
    """Simulate, check and write the taps."""
    _check_args(args)
    out = check_output_dir(args.out, "--out") or Path(args.out)
    try:
        state = MuscleState(args.pi_d, args.pi_t, args.f0_hz, args.r_alpha)
    except ValueError as exc:
        raise InputError("arguments", str(exc), "see bayesmuscle simulate --help") from None
    from ..simulate import save_multiscan, simulate_muscle

    k_rel = args.k if args.state in ("relaxed", "both") else 0
    k_ten = args.k if args.state in ("tensed", "both") else 0
    try:
        deviations = _deviations(args, state, k_rel, k_ten)
        ms = simulate_muscle(
            state,
            k_relaxed=k_rel,
            k_tensed=k_ten,
            n_modes=args.n_modes,
            rng=args.seed,
            snr_db=args.snr_db,
            cv_n=args.cv_n,
            cv_omega=args.cv_omega,
            fs_hz=args.fs_hz,
            duration_s=args.duration_s,
            tap_duration_s=args.tap_ms / 1e3,
            layer_time_constant_s=args.layer_time_constant_s,
            deviations=deviations,
        )
    except InputError as exc:
        raise InputError(
            "arguments",
            f"the simulated taps are not valid: {exc.problem}",
            "see bayesmuscle simulate --help",
        ) from None
    except ValueError as exc:
        raise InputError("arguments", str(exc), "see bayesmuscle simulate --help") from None
    for rec in (*ms.relaxed, *ms.tensed):
        f_hz = float(getattr(getattr(rec.truth, "effective_mode", None), "f_hz", math.nan))
        if not MIN_FREQUENCY_HZ <= f_hz <= MAX_FREQUENCY_HZ:
            raise InputError(
                "arguments",
                f"{rec.source} would oscillate at {f_hz:.3g} Hz, outside the "
                f"{MIN_FREQUENCY_HZ:g}-{MAX_FREQUENCY_HZ:g} Hz the analyses admit",
                "choose --f0-hz and --pi-t so that both states lie in that range",
            )
        try:
            check_tap(rec)
        except InputError as exc:
            raise InputError(
                "arguments",
                f"the analyses would reject these taps ({rec.source}: {exc.problem})",
                f"change the settings: {exc.fix}",
            ) from None
    paths = save_multiscan(ms, out)
    if args.json:
        print_json(
            {"out": str(out), "files": [str(p) for p in paths], "truth": str(out / "truth.json")}
        )
    else:
        print(f"wrote {len(paths)} taps and truth.json to {out}")
        if deviations is not None and deviations.labels:
            print(f"deviations: {', '.join(deviations.labels)}")
    return 0


def _deviations(
    args: argparse.Namespace, state: MuscleState, k_rel: int, k_ten: int
) -> Deviations | None:
    """The deviations the options ask for (``None`` for a clean simulation).

    Their random parts (the spoiled tap, a random mix) come from a child stream of
    ``--seed``, so that the taps' own draws do not depend on them.
    """
    explicit = (
        args.noise_rho != 0
        or args.creep_fraction != 0
        or args.third_mode_fraction != 0
        or args.spoil is not None
    )
    if args.random_deviations is None and not explicit:
        return None
    if not args.creep_ms > 0:
        raise ValueError("--creep-ms must be positive")
    gen = as_generator(args.seed).spawn(1)[0]
    if args.random_deviations is not None:
        if explicit or args.layer_time_constant_s is not None:
            raise ValueError("give --random-deviations alone, without the single deviations")
        return Deviations.draw(
            state, gen, probability=args.random_deviations, k_relaxed=k_rel, k_tensed=k_ten
        )
    period_s = 1.0 / state.f0_hz
    spoils = [
        Spoil.draw(gen, k=k, period_s=period_s, kind=args.spoil)
        if args.spoil is not None and k > 0
        else None
        for k in (k_rel, k_ten)
    ]
    return Deviations(
        third_mode_fraction=args.third_mode_fraction,
        noise_ar1_rho=args.noise_rho,
        creep_fraction=args.creep_fraction,
        creep_time_constant_s=args.creep_ms / 1e3,
        spoil_relaxed=spoils[0],
        spoil_tensed=spoils[1],
    )
