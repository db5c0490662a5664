"""Benchmark of the session trend (``db trend``): coverage on simulated multi-week histories.

Each history: 6-10 weeks, 2-4 sessions a week at irregular times, a training load
3-5 times a week (random sizes, a deload week), session sds of 2-5 % (the
posterior sds a store holds), parameters drawn per history: recovery time constant
tau_d log-uniform 0.5-7 days, gain -0.004 to -0.012 per load unit (a load of 5
lowers the level by 2-6 %), disturbance q 1-6 %, day-to-day scatter 1-5 %. Fitted
by ``bayesmuscle.fatigue.trend.fit_trend`` (MAP parameters, exact Kalman filter and
smoother). Figures: coverage of the 95 % filtered and smoothed bands of the true
level (target about 95 %), the same with the true parameters (the exact filter:
95 % by construction), median error of the recovery forecast's days to baseline
(against the true-parameter forecast from the true state), time per fit.

``python benchmarks/bench_fatigue_trend.py --n-histories 50``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from datetime import datetime, timedelta

import numpy as np

from bayesmuscle.fatigue.trend import TrainingLoad, fit_trend
from bayesmuscle.fatigue.trend_model import TrendParameters, simulate_history

Z95 = 1.959963984540054


def _history(rng: np.random.Generator, misspecified: bool = False):
    weeks = int(rng.integers(6, 11))
    t = []
    for w in range(weeks):
        k = int(rng.integers(2, 5))
        t += list(7 * w + np.sort(rng.uniform(0, 7, k)))
    t = np.array(t)
    lt = []
    for w in range(weeks):
        k = 0 if w == weeks // 2 else int(rng.integers(3, 6))  # a deload week
        lt += list(7 * w + np.sort(rng.uniform(0, 7, k)))
    lt = np.array(lt)
    lv = rng.uniform(2.0, 8.0, lt.size)
    sd = rng.uniform(0.02, 0.05, t.size)
    p = TrendParameters(
        tau_days=float(math.exp(rng.uniform(math.log(0.5), math.log(7.0)))),
        gain=float(-rng.uniform(0.004, 0.012)),
        q=float(rng.uniform(0.01, 0.06)),
        sigma_day=float(rng.uniform(0.01, 0.05)),
    )
    # misspecified: the sessions' true scatter is 1.5 times the sd they state (as for
    # posteriors that leave out part of the session-to-session variability)
    sd_true = 1.5 * sd if misspecified else sd
    y, truth = simulate_history(t, sd_true, p, math.log(3.0), load_t_days=lt, load=lv, rng=rng)
    return t, sd, lt, lv, p, y, truth


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-histories", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--misspecified",
        action="store_true",
        help="sessions scatter 1.5 times more than their stated sd",
    )
    args = ap.parse_args(argv)
    print(
        f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    rng = np.random.default_rng(args.seed)
    t0 = datetime(2026, 1, 5, 8)
    hits = {"filtered": 0, "smoothed": 0, "smoothed_true_params": 0, "last_smoothed": 0}
    n_sessions, walls, day_err = 0, [], []
    for _ in range(args.n_histories):
        t, sd, lt, lv, p, y, truth = _history(rng, args.misspecified)
        when = tuple(t0 + timedelta(days=float(d)) for d in t)
        load = TrainingLoad(tuple(t0 + timedelta(days=float(d)) for d in lt), lv)
        mean = np.exp(y)
        a = time.perf_counter()
        res = fit_trend(when, mean, mean * sd, load=load)
        walls.append(time.perf_counter() - a)
        exact = fit_trend(when, mean, mean * sd, load=load, params=p)
        for key, m, s in (
            ("filtered", res.filtered_mean, res.filtered_sd),
            ("smoothed", res.smoothed_mean, res.smoothed_sd),
            ("smoothed_true_params", exact.smoothed_mean, exact.smoothed_sd),
        ):
            hits[key] += int(np.sum(np.abs(truth - m) <= Z95 * s))
        hits["last_smoothed"] += int(
            abs(truth[-1] - res.smoothed_mean[-1]) <= Z95 * res.smoothed_sd[-1]
        )
        n_sessions += t.size
        dev_true = truth[-1] - math.log(3.0)
        d_true = 0.0 if abs(dev_true) <= 0.02 else p.tau_days * math.log(abs(dev_true) / 0.02)
        day_err.append(abs(res.days_to_baseline - d_true))
    n = args.n_histories
    print(f"{n} histories, {n_sessions} sessions")
    for key in ("filtered", "smoothed", "smoothed_true_params"):
        cov = 100 * hits[key] / n_sessions
        print(f"coverage of the 95 % {key} band of the true level: {cov:.1f} %")
    cov = 100 * hits["last_smoothed"] / n
    print(f"coverage at the last session (smoothed = filtered): {cov:.1f} %")
    print(
        f"days to baseline: median absolute error {np.median(day_err):.2f} days "
        f"(against the true parameters and state)"
    )
    print(f"fit time: median {1e3 * np.median(walls):.0f} ms, max {1e3 * np.max(walls):.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
