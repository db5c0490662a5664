"""Check of the protocol designer: its predicted sds of tau_F_s and tau_R_s, realised.

For a planned protocol (default: a 2-min maximal hold, a 13-min rest, 20 probes, 5 %
probe sd, four endurance trials) ``design_probes`` proposes probe times and predicts
their relative posterior sds; the evenly spaced schedule of the same budget is the
baseline. Series are then simulated at truths drawn from the prior (the designer's
own assumption) and fitted by weighted least squares (``fit_wls``); the realised
spread (sd of ln estimate / truth) of tau_F_s and tau_R_s is compared with the
prediction for both schedules.

``python benchmarks/bench_fatigue_design.py --n 200``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from bayesmuscle.fatigue.capacity import FatigueCurves, probe_pi_t
from bayesmuscle.fatigue.design import design_probes
from bayesmuscle.fatigue.prior import FatiguePrior
from bayesmuscle.fatigue.protocols import Protocol
from bayesmuscle.fatigue.series import ProbeSeries, simulate_endurance_trials
from bayesmuscle.fatigue.wls import fit_wls

LOADS = np.array([0.3, 0.5, 0.7, 0.9])


def main(argv: list[str] | None = None) -> int:
    """Run the check and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--hold-s", type=float, default=120.0)
    ap.add_argument("--rest-s", type=float, default=780.0)
    ap.add_argument("--probes", type=int, default=20)
    ap.add_argument("--probe-sd", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(
        f"load {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"hold {args.hold_s:g} s, rest {args.rest_s:g} s, {args.probes} probes"
    )
    proto = Protocol(hold_s=args.hold_s, probe_interval_s=5.0, rest_s=args.rest_s)
    res = design_probes(proto, args.probes, probe_rel_sd=args.probe_sd, loads=LOADS)
    schedules = {"designed": res.time_s, "evenly spaced": res.baseline_time_s}
    predicted = {"designed": res.expected_sd, "evenly spaced": res.baseline_sd}
    prior = FatiguePrior()
    rng = np.random.default_rng(args.seed)
    draws = prior.sample(args.n, rng)
    errs: dict[str, list[tuple[float, float]]] = {k: [] for k in schedules}
    for i in range(args.n):
        cv = FatigueCurves(
            *(float(draws[k][i]) for k in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1"))
        )
        pi = float(draws["Pi_T_max"][i])
        trials = simulate_endurance_trials(cv, LOADS, rng=rng)
        for name, t in schedules.items():
            u = np.where(t < args.hold_s, 1.0, 0.0)
            mu = probe_pi_t(t, u, cv, pi)
            y = mu * (1 + args.probe_sd * rng.standard_normal(t.size))
            w = fit_wls(ProbeSeries(t, u, y, args.probe_sd * mu), trials)
            errs[name].append(
                (
                    np.log(w.estimate["tau_F_s"] / cv.tau_F_s),
                    np.log(w.estimate["tau_R_s"] / cv.tau_R_s),
                )
            )
    for name in schedules:
        e = np.array(errs[name])
        # robust spread: 1.4826 MAD (WLS has wild fits where the data do not inform)
        mad = 1.4826 * np.median(np.abs(e - np.median(e, axis=0)), axis=0)
        p = predicted[name]
        print(
            f"{name:14s} predicted rel. sd tau_F {100 * p['tau_F_s']:.1f} %, tau_R "
            f"{100 * p['tau_R_s']:.1f} %; realised (WLS, 1.48 MAD of ln error) tau_F "
            f"{100 * mad[0]:.1f} %, tau_R {100 * mad[1]:.1f} %"
        )
    print("designed probe times [s]:", " ".join(f"{x:g}" for x in res.time_s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
