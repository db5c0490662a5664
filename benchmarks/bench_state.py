"""Benchmark of the muscle-state posterior.

Simulated muscles: relaxed f_0 12-18 Hz, Pi_d 0.10-0.26, Pi_T 0.2-7 (uniform), 8 taps
per state, SNR 20-45 dB (uniform per muscle), tap scatter 3 % in n and 1 % in omega_n,
the paper's model (shared decay rate). Prints

1. the median absolute relative error of the posterior mean of Pi_T (target <= 2 %),
   with two baselines on the same muscles: the device-style D averaged per state
   then eq. (20) (the paper's small-beta recipe), and per-tap least squares (each
   tap's best-fitting decrement, averaged per state, exact relation);
2. the coverage of the 95 % intervals of Pi_T and Pi_d (target 92-98 %);
3. the wall time per muscle (16 taps, stage 1 + stage 2), one process per core.

``--mismatch`` simulates with the exact three-element layer (time constant 0.5-2 ms)
and a third mode instead: no target; it shows how robust the answer is.

Usage::

    python benchmarks/bench_state.py --muscles 200 --workers 2
    python benchmarks/bench_state.py --muscles 200 --workers 2 --mismatch
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

from bayesmuscle.device import device_parameters  # noqa: E402
from bayesmuscle.inference.state import analyze_state, estimate_tap  # noqa: E402
from bayesmuscle.model import MuscleState, complexes_from_decrements  # noqa: E402
from bayesmuscle.simulate import simulate_muscle  # noqa: E402


def one_muscle(args):
    """Simulate and analyse one muscle; returns a dict of truths, estimates and timing."""
    seed, mismatch = args
    gen = np.random.default_rng(seed)
    state = MuscleState(
        Pi_d=gen.uniform(0.10, 0.26), Pi_T=gen.uniform(0.2, 7.0), f0_hz=gen.uniform(12, 18)
    )
    snr = gen.uniform(20, 45)
    extra = {}
    if mismatch:
        extra = {"layer_time_constant_s": gen.uniform(0.5e-3, 2e-3), "n_modes": 2}
    n_modes = extra.pop("n_modes", 1)
    scan = simulate_muscle(
        state,
        k_relaxed=8,
        k_tensed=8,
        n_modes=n_modes,
        snr_db=snr,
        cv_n=0.03,
        cv_omega=0.01,
        rng=gen,
        **extra,
    )
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est_r = [estimate_tap(r) for r in scan.relaxed]
        est_t = [estimate_tap(r) for r in scan.tensed]
        res = analyze_state(est_r, est_t, rng=gen)
    elapsed = time.perf_counter() - t0
    # baselines
    try:
        dev_r = np.mean([device_parameters(r).D for r in scan.relaxed])
        dev_t = np.mean([device_parameters(r).D for r in scan.tensed])
        _, pt_device = complexes_from_decrements(dev_r, dev_t, method="paper")
    except ValueError:  # the device's peak picking fails (e.g. a negative D)
        pt_device = np.nan
    _, pt_ls = complexes_from_decrements(
        np.mean([e.beta for e in est_r]), np.mean([e.beta for e in est_t])
    )
    s = res.summaries
    return {
        "Pi_T": state.Pi_T,
        "Pi_d": state.Pi_d,
        "snr_db": snr,
        "Pi_T_mean": s["Pi_T"].mean,
        "Pi_T_lo": s["Pi_T"].hdi_low,
        "Pi_T_hi": s["Pi_T"].hdi_high,
        "Pi_d_mean": s["Pi_d"].mean,
        "Pi_d_lo": s["Pi_d"].hdi_low,
        "Pi_d_hi": s["Pi_d"].hdi_high,
        "Pi_T_device_eq20": float(pt_device),
        "Pi_T_ls_decrement": float(pt_ls),
        "converged": res.converged,
        "elapsed_s": elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--muscles", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--mismatch", action="store_true", help="three-element layer + mode 3")
    parser.add_argument("--json", metavar="OUT", help="write the per-muscle records")
    args = parser.parse_args()
    seeds = np.random.SeedSequence(args.seed).spawn(args.muscles)
    jobs = [(s, args.mismatch) for s in seeds]
    t0 = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as ex:
            rows = list(ex.map(one_muscle, jobs))
    else:
        rows = [one_muscle(j) for j in jobs]
    wall = time.perf_counter() - t0
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    pt = np.array([r["Pi_T"] for r in rows])
    pdd = np.array([r["Pi_d"] for r in rows])

    def mare(key):
        return 100 * float(np.nanmedian(np.abs(np.array([r[key] for r in rows]) / pt - 1)))

    cov_t = 100 * np.mean([r["Pi_T_lo"] < r["Pi_T"] < r["Pi_T_hi"] for r in rows])
    cov_d = 100 * np.mean([r["Pi_d_lo"] < r["Pi_d"] < r["Pi_d_hi"] for r in rows])
    times = np.array([r["elapsed_s"] for r in rows])
    label = "model mismatch (exact SLS layer + mode 3)" if args.mismatch else "paper's model"
    print(f"muscles: {len(rows)} ({label}); seed {args.seed}; workers {args.workers}")
    print(
        f"1. median |rel. error| of Pi_T: posterior mean {mare('Pi_T_mean'):.2f} %  "
        f"(device D averaged + eq. 20: {mare('Pi_T_device_eq20'):.2f} %, "
        f"per-tap least squares, decrements: {mare('Pi_T_ls_decrement'):.2f} %)"
    )
    mare_d = 100 * float(np.median(np.abs(np.array([r["Pi_d_mean"] for r in rows]) / pdd - 1)))
    print(f"   median |rel. error| of Pi_d: {mare_d:.2f} %")
    print(
        f"2. coverage of 95 % intervals: Pi_T {cov_t:.1f} %, Pi_d {cov_d:.1f} % "
        f"(binomial sd {100 * np.sqrt(0.95 * 0.05 / len(rows)):.1f} points)"
    )
    print(
        f"3. wall time per muscle (16 taps): median {np.median(times):.2f} s, "
        f"max {times.max():.2f} s; converged {np.mean([r['converged'] for r in rows]):.1%}"
    )
    print(f"   total wall {wall:.0f} s")


if __name__ == "__main__":
    main()
