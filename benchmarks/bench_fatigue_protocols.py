"""Benchmark of the fatigue posterior on a broad family of protocols, against least squares.

Protocols (``bayesmuscle.fatigue.protocols.simulate_family``): holds of 30-300 s,
sustained or intermittent (10/5, 5/5, 20/10 s duty cycles), probe spacing 5-30 s,
rests of 2-20 min probed at growing spacing, probe sd 2-10 %; four fresh holds to
failure at loads drawn from 0.2-0.9 with 8 % log-normal scatter about
``ET = b0 u^b1``; the capacity law of ``bayesmuscle.fatigue.capacity``. True
parameters drawn independently of the inference prior (``truth_distribution``:
c_inf 0.05-0.6, tau_F_s 30-300 s, tau_R_s 30-900 s log-uniform, a published joint's
power law scaled, Pi_T_max 1-8).

Each series is fitted by the default ``fit_fatigue`` and by the weighted
least-squares reference ``fit_wls`` (same curves, same weights). Figures:

1. median relative error of tau_F_s and tau_R_s, posterior median vs WLS, overall and
   per subfamily (hold, duty, probe spacing, rest, probe sd, probes in each phase);
   target: posterior <= WLS on every subfamily;
2. coverage of the 95 % HDI of all six parameters (target 90-98 %), and of WLS's Wald
   intervals;
3. how often the identifiability warning fires, and the errors with and without it;
4. with ``--sensitivity K``: posterior median of tau_F_s and tau_R_s against the prior
   scale (sds times 0.5, 1, 2, 4) for the first K protocols.

``python benchmarks/bench_fatigue_protocols.py --n-protocols 20`` for a quick check.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

from bayesmuscle.fatigue.posterior import FATIGUE_PARAMETERS, FatiguePrior, fit_fatigue  # noqa: E402
from bayesmuscle.fatigue.protocols import simulate_family  # noqa: E402
from bayesmuscle.fatigue.wls import fit_wls  # noqa: E402

COVERAGE_TARGET = (0.90, 0.98)
SCALES = (0.5, 1.0, 2.0, 4.0)


def _member(seed: int, index: int, sd_of: str):
    return simulate_family(1, rng=np.random.default_rng([seed, index]), sd_of=sd_of)[0]


def _summ(res, name: str) -> dict:
    x = res.draws(name)
    s = res.summaries[name]
    return {
        "mean": float(x.mean()),
        "median": float(np.median(x)),
        "hdi95": [s.hdi_low, s.hdi_high],
    }


def _one(task: tuple[int, int, str]) -> dict:
    seed, index, sd_of = task
    sp = _member(seed, index, sd_of)
    t0 = time.perf_counter()
    w = fit_wls(sp.series, sp.endurance)
    t_wls = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fit_fatigue(sp.series, sp.endurance, rng=index)
    t_post = time.perf_counter() - t0
    ident = res.identifiability
    return {
        "index": index,
        "features": sp.features,
        "truth": sp.truth,
        "wls": {"estimate": w.estimate, "ci95": w.ci95, "success": w.success},
        "post": {n: _summ(res, n) for n in FATIGUE_PARAMETERS},
        "converged": res.converged,
        "separable": True if ident is None else ident.separable,
        "wall_s": {"wls": t_wls, "posterior": t_post},
    }


def _sensitivity(task: tuple[int, int, str]) -> dict:
    seed, index, sd_of = task
    sp = _member(seed, index, sd_of)
    base = FatiguePrior()
    out = {"index": index, "features": sp.features, "truth": sp.truth, "scales": {}}
    for k in SCALES:
        prior = dataclasses.replace(
            base,
            **{n: (getattr(base, n)[0], k * getattr(base, n)[1]) for n in ("tau_F_s", "tau_R_s")},
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fit_fatigue(sp.series, sp.endurance, prior=prior, rng=index)
        out["scales"][str(k)] = {n: _summ(res, n) for n in ("tau_F_s", "tau_R_s")}
    return out


def _err(r: dict, name: str, how: str) -> float:
    t = r["truth"][name]
    e = r["wls"]["estimate"][name] if how == "wls" else r["post"][name][how]
    return abs(e - t) / abs(t)


def _bins(r: dict) -> dict[str, str]:
    f = r["features"]

    def n_bin(n: int) -> str:
        return "<=6" if n <= 6 else ("7-15" if n <= 15 else ">15")

    return {
        "hold_s": f"{f['hold_s']:g}",
        "duty": str(f["duty"]),
        "probe_interval_s": f"{f['probe_interval_s']:g}",
        "rest_s": f"{f['rest_s']:g}",
        "probe_rel_sd": f"{f['probe_rel_sd']:g}",
        "n_fatigue_probes": n_bin(f["n_fatigue_probes"]),
        "n_recovery_probes": n_bin(f["n_recovery_probes"]),
    }


def _report(rows: list[dict]) -> dict:
    n = len(rows)
    out: dict = {"n_protocols": n, "overall": {}, "coverage": {}, "subfamilies": {}}
    print(f"{n} protocols; converged {100 * np.mean([r['converged'] for r in rows]):.0f} %")
    for name in ("tau_F_s", "tau_R_s", "c_inf", "Pi_T_max"):
        e = {
            h: float(np.median([_err(r, name, h) for r in rows]))
            for h in ("median", "mean", "wls")
        }
        out["overall"][name] = e
        print(
            f"median rel. error {name:9s}: posterior median {100 * e['median']:5.1f} %, "
            f"posterior mean {100 * e['mean']:5.1f} %, WLS {100 * e['wls']:5.1f} %"
        )
    cov_p, cov_w = [], []
    for name in FATIGUE_PARAMETERS:
        cp = float(
            np.mean(
                [
                    r["post"][name]["hdi95"][0] <= r["truth"][name] <= r["post"][name]["hdi95"][1]
                    for r in rows
                ]
            )
        )
        cw = float(
            np.mean(
                [
                    r["wls"]["ci95"][name][0] <= r["truth"][name] <= r["wls"]["ci95"][name][1]
                    for r in rows
                ]
            )
        )
        out["coverage"][name] = {"posterior": cp, "wls": cw}
        cov_p.append(cp)
        cov_w.append(cw)
    print(
        "95 % coverage, posterior HDI: "
        + ", ".join(f"{k} {100 * v['posterior']:.0f}" for k, v in out["coverage"].items())
        + f"; all six {100 * np.mean(cov_p):.1f} % (target 90-98 %)"
    )
    print(
        "95 % coverage, WLS Wald:      "
        + ", ".join(f"{k} {100 * v['wls']:.0f}" for k, v in out["coverage"].items())
        + f"; all six {100 * np.mean(cov_w):.1f} %"
    )
    out["coverage_all"] = {"posterior": float(np.mean(cov_p)), "wls": float(np.mean(cov_w))}
    print(f"{'feature':18s}{'level':>10s} {'n':>4s}  tau_F post / WLS   tau_R post / WLS")
    n_bad = 0
    for feat in _bins(rows[0]):
        levels = sorted({_bins(r)[feat] for r in rows}, key=lambda s: (len(s), s))
        for lv in levels:
            sub = [r for r in rows if _bins(r)[feat] == lv]
            vals = {
                (name, h): float(np.median([_err(r, name, h) for r in sub]))
                for name in ("tau_F_s", "tau_R_s")
                for h in ("median", "wls")
            }
            ok = all(vals[(nm, "median")] <= vals[(nm, "wls")] for nm in ("tau_F_s", "tau_R_s"))
            n_bad += not ok
            out["subfamilies"][f"{feat}={lv}"] = {
                "n": len(sub),
                **{f"{a}_{b}": v for (a, b), v in vals.items()},
            }
            pf, wf = 100 * vals[("tau_F_s", "median")], 100 * vals[("tau_F_s", "wls")]
            pr, wr = 100 * vals[("tau_R_s", "median")], 100 * vals[("tau_R_s", "wls")]
            flag = "" if ok else "posterior > WLS"
            print(
                f"{feat:18s}{lv:>10s} {len(sub):4d}  {pf:5.1f} / {wf:5.1f} %   "
                f"{pr:5.1f} / {wr:5.1f} %  {flag}"
            )
    out["subfamilies_posterior_worse"] = n_bad
    flagged = [r for r in rows if not r["separable"]]
    clean = [r for r in rows if r["separable"]]
    out["warned_fraction"] = len(flagged) / n
    for label, sub in (("warned", flagged), ("not warned", clean)):
        if sub:
            ef = np.median([_err(r, "tau_F_s", "median") for r in sub])
            er = np.median([_err(r, "tau_R_s", "median") for r in sub])
            print(
                f"{label:11s}: {len(sub):3d} protocols, median errors "
                f"tau_F {100 * ef:.1f} %, tau_R {100 * er:.1f} %"
            )
    wall = np.array([r["wall_s"]["posterior"] for r in rows])
    print(f"posterior wall time per fit: median {np.median(wall):.1f} s, max {wall.max():.1f} s")
    out["wall_s_median"] = float(np.median(wall))
    return out


def _report_sensitivity(rows: list[dict]) -> None:
    print(
        "prior sensitivity: posterior median [s] of tau_F_s / tau_R_s at prior sd x "
        + ", ".join(f"{k:g}" for k in SCALES)
    )
    for r in rows:
        f = r["features"]
        cells = [
            f"{r['scales'][str(k)]['tau_F_s']['median']:.0f}/{r['scales'][str(k)]['tau_R_s']['median']:.0f}"
            for k in SCALES
        ]
        head = f"  hold {f['hold_s']:g} s {f['duty']}, rest {f['rest_s']:g} s"
        truth = f"{r['truth']['tau_F_s']:.0f}/{r['truth']['tau_R_s']:.0f}"
        print(f"{head}, sd {f['probe_rel_sd']:g}: truth {truth}; " + ", ".join(cells))


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-protocols", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument(
        "--sd-of",
        choices=("truth", "observed"),
        default="truth",
        help="stated probe sd: of the true value, or of the observed one",
    )
    ap.add_argument("--sensitivity", type=int, default=0, metavar="K")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    print(
        f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"argv {' '.join(sys.argv[1:])}"
    )
    tasks = [(args.seed, i, args.sd_of) for i in range(args.n_protocols)]
    t0 = time.perf_counter()
    if args.jobs == 1:
        rows = [_one(t) for t in tasks]
    else:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(_one, tasks))
    summary = _report(rows) if rows else {}
    sens = []
    if args.sensitivity:
        sens_tasks = [(args.seed, i, args.sd_of) for i in range(args.sensitivity)]
        if args.jobs == 1:
            sens = [_sensitivity(t) for t in sens_tasks]
        else:
            with ProcessPoolExecutor(args.jobs) as pool:
                sens = list(pool.map(_sensitivity, sens_tasks))
        _report_sensitivity(sens)
    print(f"total {time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.1f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"summary": summary, "rows": rows, "sensitivity": sens}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
