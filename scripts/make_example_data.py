"""Regenerate the bundled example data set ``data/example/`` (fixed seed).

One muscle, relaxed and tensed multiscans of 8 taps each, simulated with the
paper's model (shared decay rate), 3 % / 1 % tap-to-tap scatter of n / omega_n,
SNR 30 dB. Run from the repository root::

    python scripts/make_example_data.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle

#: The example muscle: relaxed decrement about 1.03 at 15 Hz, Pi_T = 2.5.
EXAMPLE_STATE = MuscleState(Pi_d=0.16, Pi_T=2.5, f0_hz=15.0)
EXAMPLE_SEED = 20261213


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="data/example", help="output folder")
    args = parser.parse_args()
    ms = simulate_muscle(
        EXAMPLE_STATE,
        k_relaxed=8,
        k_tensed=8,
        rng=EXAMPLE_SEED,
        snr_db=30.0,
        cv_n=0.03,
        cv_omega=0.01,
    )
    paths = save_multiscan(ms, Path(args.out))
    print(f"wrote {len(paths)} taps to {args.out}")


if __name__ == "__main__":
    main()
