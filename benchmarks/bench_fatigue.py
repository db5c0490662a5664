"""Benchmark of the fatigue posterior: calibration, accuracy and speed.

Simulated protocols: parameters ``(Pi_T_max, c_inf, tau_F_s, tau_R_s, b0_s, b1)``
drawn from the prior used for inference (``FatiguePrior()``, the general joint
region; so the posterior is calibrated by construction if the sampler is right);
the benchmark protocol (``series.benchmark_protocol``: a 2-min maximal hold probed
every 10 s, then rest to 15 min probed at growing spacing, 28 probes) with 5 %
probe sd (``simulate_protocol``), and four endurance trials at 30/50/70/90 % MVC
with 8 % log-normal scatter (``simulate_endurance_trials``). Each protocol is
fitted by the default ``fit_fatigue`` (one process, one thread).

Figures (and their targets):

1. Coverage of the central (equal-tailed) 90 % posterior intervals of each of the
   six parameters (target 82-97 %); also of the 90 % HDI.
2. Median relative error ``|posterior mean - truth| / truth`` of ``tau_F_s`` and
   ``tau_R_s`` (target <= 12 %); the other parameters for reference.
3. Wall time per fit, median and maximum (target <= 20 s on one core); MCMC
   convergence rate and autocorrelation times.

Run ``python benchmarks/bench_fatigue.py --help``; a quick check:
``python benchmarks/bench_fatigue.py --n-protocols 8``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

from bayesmuscle.errors import ConvergenceWarning  # noqa: E402
from bayesmuscle.fatigue.capacity import FatigueCurves  # noqa: E402
from bayesmuscle.fatigue.posterior import (  # noqa: E402
    FATIGUE_PARAMETERS,
    FatiguePrior,
    fit_fatigue,
)
from bayesmuscle.fatigue.series import (  # noqa: E402
    BENCHMARK_ENDURANCE_LOADS,
    simulate_endurance_trials,
    simulate_protocol,
)
from bayesmuscle.inference.sampling import arviz  # noqa: E402

PROBE_REL_SD = 0.05
ENDURANCE_SCATTER = 0.08
LEVEL = 0.90
COVERAGE_TARGET = (0.82, 0.97)
REL_ERROR_TARGET = 0.12
TIME_TARGET_S = 20.0


def _warm() -> None:
    """Import the lazily imported libraries (not part of a fit's time)."""
    import emcee  # noqa: F401

    arviz()


def _one(task: tuple[int, int]) -> dict:
    seed, index = task
    gen = np.random.default_rng([seed, index])
    prior = FatiguePrior()
    truth = {k: float(v[0]) for k, v in prior.sample(1, gen).items()}
    curves = FatigueCurves(*(truth[k] for k in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")))
    series = simulate_protocol(curves, truth["Pi_T_max"], probe_rel_sd=PROBE_REL_SD, rng=gen)
    trials = simulate_endurance_trials(
        curves, BENCHMARK_ENDURANCE_LOADS, scatter=ENDURANCE_SCATTER, rng=gen
    )
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = fit_fatigue(series, trials, prior=prior, rng=gen)
    wall = time.perf_counter() - t0
    az = arviz()
    out = {
        "index": index,
        "truth": truth,
        "wall_s": wall,
        "converged": res.diagnostics.converged,
        "iat": res.diagnostics.iat_max_steps,
        "n_steps": res.diagnostics.n_steps,
        "ess_bulk_min": res.diagnostics.ess_bulk_min,
        "params": {},
    }
    lo_q, hi_q = 0.5 - LEVEL / 2, 0.5 + LEVEL / 2
    for name in FATIGUE_PARAMETERS:
        x = res.draws(name)
        lo, hi = np.quantile(x, (lo_q, hi_q))
        h_lo, h_hi = az.hdi(x, hdi_prob=LEVEL)
        out["params"][name] = {
            "mean": float(x.mean()),
            "median": float(np.median(x)),
            "central": [float(lo), float(hi)],
            "hdi": [float(h_lo), float(h_hi)],
        }
    return out


def _report(rows: list[dict], args: argparse.Namespace, total_s: float) -> dict:
    n = len(rows)
    summary: dict = {"n_protocols": n, "params": {}}
    print(f"{n} protocols, seed {args.seed}, {args.jobs} job(s), total {total_s:.0f} s")
    print(
        f"{'parameter':10s} {'cov90 central':>14s} {'cov90 HDI':>10s} "
        f"{'med rel err':>12s} {'med rel sd':>11s}"
    )
    for name in FATIGUE_PARAMETERS:
        truth = np.array([r["truth"][name] for r in rows])
        mean = np.array([r["params"][name]["mean"] for r in rows])
        cen = np.array([r["params"][name]["central"] for r in rows])
        hdi = np.array([r["params"][name]["hdi"] for r in rows])
        cov_c = float(np.mean((cen[:, 0] <= truth) & (truth <= cen[:, 1])))
        cov_h = float(np.mean((hdi[:, 0] <= truth) & (truth <= hdi[:, 1])))
        rel = np.abs(mean - truth) / np.abs(truth)
        width = (cen[:, 1] - cen[:, 0]) / (2 * 1.645) / np.abs(truth)
        summary["params"][name] = {
            "coverage_central": cov_c,
            "coverage_hdi": cov_h,
            "median_rel_error": float(np.median(rel)),
            "median_rel_sd": float(np.median(width)),
        }
        ok = COVERAGE_TARGET[0] <= cov_c <= COVERAGE_TARGET[1]
        print(
            f"{name:10s} {100 * cov_c:13.0f}% {100 * cov_h:9.0f}% {100 * np.median(rel):11.1f}%"
            f" {100 * np.median(width):10.1f}%  {'ok' if ok else 'OUT OF TARGET'}"
        )
    se = np.sqrt(LEVEL * (1 - LEVEL) / n)
    print(f"(binomial sd of a coverage at n = {n}: {100 * se:.1f} points)")
    for name in ("tau_F_s", "tau_R_s"):
        e = summary["params"][name]["median_rel_error"]
        print(
            f"median relative error {name}: {100 * e:.1f} % "
            f"(target <= {100 * REL_ERROR_TARGET:.0f} %)"
        )
    wall = np.array([r["wall_s"] for r in rows])
    conv = np.array([r["converged"] for r in rows])
    iat = np.array([r["iat"] for r in rows])
    steps = np.array([r["n_steps"] for r in rows])
    summary.update(
        {
            "wall_s_median": float(np.median(wall)),
            "wall_s_p90": float(np.quantile(wall, 0.9)),
            "wall_s_max": float(wall.max()),
            "converged_fraction": float(conv.mean()),
            "iat_median": float(np.median(iat)),
            "iat_max": float(iat.max()),
            "n_steps_median": float(np.median(steps)),
            "n_steps_max": int(steps.max()),
        }
    )
    print(
        f"wall time per fit: median {np.median(wall):.1f} s,"
        f" 90 % {np.quantile(wall, 0.9):.1f} s, max {wall.max():.1f} s"
        f" (target <= {TIME_TARGET_S:.0f} s)"
    )
    print(
        f"converged {100 * conv.mean():.0f} %; autocorrelation time median {np.median(iat):.1f},"
        f" max {iat.max():.1f} steps; kept steps median {np.median(steps):.0f},"
        f" max {steps.max()}"
    )
    return summary


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-protocols", type=int, default=100, help="simulated protocols (100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the protocols (0)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (1: timing on one core)")
    ap.add_argument("--json", metavar="FILE", help="write per-protocol results and summary")
    args = ap.parse_args(argv)
    if args.n_protocols < 1 or args.jobs < 1:
        ap.error("--n-protocols and --jobs must be positive")
    print(
        f"python {platform.python_version()}, {platform.machine()}, "
        f"{os.cpu_count()} CPUs; argv {' '.join(sys.argv[1:])}"
    )
    tasks = [(args.seed, i) for i in range(args.n_protocols)]
    t0 = time.perf_counter()
    if args.jobs == 1:
        _warm()
        rows = []
        for k, task in enumerate(tasks):
            rows.append(_one(task))
            if (k + 1) % 10 == 0:
                print(f"  {k + 1}/{len(tasks)} fits, {time.perf_counter() - t0:.0f} s", flush=True)
    else:
        with ProcessPoolExecutor(args.jobs, initializer=_warm) as pool:
            rows = list(pool.map(_one, tasks))
    summary = _report(rows, args, time.perf_counter() - t0)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"summary": summary, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
