"""Benchmark of population effects and asymmetry on cohorts simulated as device exports.

Each cohort is written as a device export CSV (the bundled export's columns, decimal
commas, 10 taps per condition rounded to the device's resolution), read back with
``read_device_export`` and analysed as a user would: per-condition posteriors
(``condition_summaries``), ``population_effects`` (Prone -> Sit., both sides) and
``asymmetry`` (Left against Right). The truth is known:

* per subject a reference value (F ~ N(14, 2) Hz, S ~ N(300, 50) N/m, D ~ N(1.3,
  0.12)) and per side a true change drawn from the between-subject distribution
  with population mean ``mu`` (F +6.5 Hz, S +300 N/m, D -0.25) and sd ``tau``
  (F 3 Hz, S 150 N/m, D 0.15);
* per subject a true symmetry index of F, SI ~ N(-1 %, 4 %), applied to both levels;
* tap scatter F 0.3 Hz, S 10 N/m, D 0.05.

Scenarios (``--scenario``; default all):

``normal``   normal between-subject changes: coverage of the 95 % HDIs of the
             population mean change and of the between-subject sd (target 90-98 %),
             agreement with the paired t test (scipy) on the same cohorts;
``small``    the same with 8 subjects;
``heavy``    changes ~ Student-t with 4 degrees of freedom (sd ``tau``, excess
             kurtosis infinite): the normal model and the robust Student-t model
             (nu = 4), on half as many cohorts (its MCMC is slower);
``skewed``   changes ~ a shifted lognormal (sd ``tau``, skewness 1.2);
``session``  an extra per-multiscan variation (sd 0.4 tau / sqrt 2 per condition) that
             the tap scatter does not show: the model's between-subject sd then
             measures sqrt(tau^2 + that variation^2), so its coverage of tau alone drops;
             both truths are reported.

Asymmetry: coverage of each subject's 95 % SI interval of its true SI (the
noise-free L and R) and of the population SI's interval of the population mean SI.

``--export EXPORT.csv`` instead analyses a real export: the prone -> sitting effect on
F, S, D (condition posteriors) and on Pi_T and r_alpha (the joint two-state model of
every pair, MCMC) per level and side, next to the classical paired t analysis.

Usage::

    python benchmarks/bench_population.py --cohorts 200
    python benchmarks/bench_population.py --cohorts 40 --scenario normal
    python benchmarks/bench_population.py --export data/myoton_export_anon.csv --workers 1
    python benchmarks/bench_population.py --cohorts 100 --scenario normal small --via export
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import csv  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from bayesmuscle.population import condition_summaries, population_effects  # noqa: E402
from bayesmuscle.population.asymmetry import asymmetry  # noqa: E402
from bayesmuscle.recording import read_device_export  # noqa: E402

HEADER = [
    "Measurement ID",
    "Measurement time",
    "Iteration",
    "Subject ID",
    "Subject",
    "Gender",
    "Height",
    "Weight",
    "BMI",
    "Dominant side",
    "Pattern",
    "Object",
    "Location",
    "Position",
    "Side",
    "State",
    "Frequency",
    "Stiffness",
    "Decrement",
    "Relaxation",
    "Creep",
    "Taptime",
    "Year",
    "Month",
    "Week",
    "Weekday",
    "Period",
]
#: quantity: (reference mean, reference sd, mu, tau, tap sd, export decimals)
TRUTH = {
    "F_hz": (14.0, 2.0, 6.5, 3.0, 0.3, 1),
    "S_n_per_m": (300.0, 50.0, 300.0, 150.0, 10.0, 0),
    "D": (1.3, 0.12, -0.25, 0.15, 0.05, 2),
}
#: Smallest loaded value simulated (heavier tails are redrawn; changes the mean < 0.1 %).
FLOOR = {"F_hz": 3.0, "S_n_per_m": 50.0, "D": 0.3}
SI_MEAN, SI_SD = -1.0, 4.0
LEVELS = (("F. TLB Prone L2-3", "prone"), ("F. TLB Sit. L2-3", "sit"))
TAPS = 10
SCENARIOS = ("normal", "small", "heavy", "skewed", "session")


def _between(gen, kind: str, n: int) -> np.ndarray:
    """Standardised between-subject deviations (mean 0, sd 1)."""
    if kind == "heavy":
        return gen.standard_t(4, n) / math.sqrt(2.0)
    if kind == "skewed":
        s = 0.35  # lognormal sigma: skewness 1.2, excess kurtosis 2.6
        x = gen.lognormal(0.0, s, n)
        return (x - math.exp(s**2 / 2)) / math.sqrt((math.exp(s**2) - 1) * math.exp(s**2))
    return gen.standard_normal(n)


def _cell(x: float, decimals: int) -> str:
    return f"{x:.{decimals}f}".replace(".", ",")


def simulate_export(path: Path, n_subjects: int, kind: str, session_sd: float, gen) -> dict:
    """Write one cohort as a device export; returns the truth."""
    truth: dict = {"change": {}, "si": {}}
    rows = []
    for i in range(n_subjects):
        subject = f"S{i + 1:02d}"
        gender = "Male" if gen.random() < 0.6 else "Female"
        height = gen.normal(172, 8)
        weight = gen.normal(68, 9)
        si = SI_MEAN + SI_SD * gen.standard_normal()
        truth["si"][subject] = si
        values: dict = {}
        for q, (m0, s0, mu, tau, _, _) in TRUTH.items():
            ref = m0 + s0 * gen.standard_normal()  # one reference per subject: the SI is exact
            for side in ("Left", "Right"):
                delta = mu + tau * _between(gen, kind, 1)[0]
                while ref + delta < FLOOR[q]:  # a rare tail draw below the device's range
                    delta = mu + tau * _between(gen, kind, 1)[0]
                truth["change"][(q, side, subject)] = delta
                values[(q, side)] = (ref, ref + delta)
        for side in ("Left", "Right"):
            factor = 1 + si / 200 if side == "Left" else 1 - si / 200
            for k, (pattern, _) in enumerate(LEVELS):
                cond = {q: values[(q, side)][k] for q in TRUTH}
                cond["F_hz"] *= factor  # the SI acts on F (both levels)
                for q in TRUTH:
                    cond[q] += session_sd * TRUTH[q][3] * gen.standard_normal()
                for it in range(TAPS, 0, -1):
                    tap = {q: cond[q] + TRUTH[q][4] * gen.standard_normal() for q in TRUTH}
                    rows.append(
                        [
                            "1",
                            "09/03/2026",
                            str(it),
                            "",
                            subject,
                            gender,
                            f"{height:.0f}",
                            f"{weight:.0f}",
                            _cell(weight / (height / 100) ** 2, 1),
                            "Right",
                            pattern,
                            "Lumbar Fascia",
                            "Central",
                            "Lying",
                            side,
                            "Relaxed",
                            _cell(tap["F_hz"], 1),
                            _cell(tap["S_n_per_m"], 0),
                            _cell(tap["D"], 2),
                            _cell(gen.normal(18, 1), 1),
                            _cell(gen.normal(1.1, 0.05), 2),
                            "13",
                            "2026",
                            "3",
                            "11",
                            "1",
                            "Day",
                        ]
                    )
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER)
        w.writerows(rows)
    return truth


def one_cohort(seed: int, kind: str, n_subjects: int, via: str = "summaries") -> dict:
    """Simulate, analyse and score one cohort.

    ``via="export"``: the condition posteriors of ``analyze_export(fit=False)`` (what
    ``bayesmuscle myoton --population --device-only`` uses: the Student-t posterior of
    each condition's true mean with the export's rounding as a floor of the scatter)
    instead of ``condition_summaries``.
    """
    gen = np.random.default_rng(seed)
    session_sd = 0.4 / math.sqrt(2) if kind == "session" else 0.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "export.csv"
        truth = simulate_export(path, n_subjects, kind, session_sd, gen)
        taps = read_device_export(path, dayfirst=True)  # the dates 09/03/2026 are day-first
    if via == "export":
        from bayesmuscle.export import analyze_export

        cond = analyze_export(taps, fit=False).conditions
    else:
        cond = condition_summaries(taps, quantities=list(TRUTH))
    out: dict = {"rows": [], "asym": None}
    tails_list = ("normal", "student") if kind == "heavy" else ("normal",)
    for tails in tails_list:
        quantities = ["F_hz"] if tails == "student" else list(TRUTH)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            eff = population_effects(
                cond,
                reference="Prone",
                loaded="Sit.",
                quantities=quantities,
                tails=tails,
                rng=seed,
            )
        for r in eff.rows:
            q, side = r.quantity, r.keys["side"]
            mu, tau = TRUTH[q][2], TRUTH[q][3]
            tau_obs = tau * math.sqrt(1 + 2 * session_sd**2)
            m, s = r.change.mean_summary(), r.change.between_sd_summary()
            y = r.change.estimate
            t = stats.ttest_1samp(y, 0.0)
            ci = t.confidence_interval()
            se = (ci.high - ci.low) / (2 * stats.t.ppf(0.975, y.size - 1))
            out["rows"].append(
                {
                    "tails": tails,
                    "quantity": q,
                    "side": side,
                    "cover_mu": m.hdi_low <= mu <= m.hdi_high,
                    "cover_tau": s.hdi_low <= tau <= s.hdi_high,
                    "cover_tau_obs": s.hdi_low <= tau_obs <= s.hdi_high,
                    "cover_mu_t": ci.low <= mu <= ci.high,
                    "t_in_hdi": m.hdi_low <= y.mean() <= m.hdi_high,
                    "shift_se": abs(m.mean - y.mean()) / se,
                    "width_ratio": (m.hdi_high - m.hdi_low) / (ci.high - ci.low),
                    "err_mu": m.mean - mu,
                    "flagged": any("does not fit" in note for note in r.notes),
                }
            )
    if kind in ("normal", "small"):
        res = asymmetry(cond, quantities=["F_hz"], rng=seed)
        prone = next(r for r in res.rows if "Prone" in r.keys["pattern"])
        subj = [s.si.hdi_low <= truth["si"][s.subject] <= s.si.hdi_high for s in prone.subjects]
        pop = prone.population.mean_summary()
        out["asym"] = {
            "subjects": float(np.mean(subj)),
            "population": pop.hdi_low <= SI_MEAN <= pop.hdi_high,
        }
    return out


def _pct(x) -> str:
    return f"{100 * float(np.mean(x)):5.1f} %"


def report(kind: str, results: list[dict], n_subjects: int, elapsed: float) -> None:
    n = len(results)
    print(
        f"\n== scenario {kind}: {n} cohorts of {n_subjects} subjects, "
        f"{elapsed / max(n, 1):.2f} s per cohort =="
    )
    rows = [r for res in results for r in res["rows"]]
    for tails in dict.fromkeys(r["tails"] for r in rows):
        for q in dict.fromkeys(r["quantity"] for r in rows if r["tails"] == tails):
            sel = [r for r in rows if r["tails"] == tails and r["quantity"] == q]
            line = (
                f"  {tails:7s} {q:10s} coverage: mean change {_pct([r['cover_mu'] for r in sel])}"
                f" (paired t CI {_pct([r['cover_mu_t'] for r in sel])}), between-subject sd "
                f"{_pct([r['cover_tau'] for r in sel])}"
            )
            if kind == "session":
                line += f" [of sqrt(tau^2 + session^2): {_pct([r['cover_tau_obs'] for r in sel])}]"
            print(line + f"   ({len(sel)} rows)")
        sel = [r for r in rows if r["tails"] == tails]
        print(
            f"  {tails:7s} all        coverage: mean change {_pct([r['cover_mu'] for r in sel])}, "
            f"between-subject sd {_pct([r['cover_tau'] for r in sel])}"
        )
        if tails == "normal":
            print(
                f"  residual check flags the normal model in {_pct([r['flagged'] for r in sel])}"
                " of rows"
            )
            shift = np.array([r["shift_se"] for r in sel])
            width = np.array([r["width_ratio"] for r in sel])
            print(
                f"  agreement with the paired t test: its estimate inside the HDI in "
                f"{_pct([r['t_in_hdi'] for r in sel])} of rows; |posterior mean - t estimate| "
                f"median {np.median(shift):.3f} SE (max {shift.max():.3f}); width HDI/CI median "
                f"{np.median(width):.3f} (range {width.min():.3f}-{width.max():.3f})"
            )
    asym = [res["asym"] for res in results if res["asym"] is not None]
    if asym:
        print(
            f"  asymmetry of F: subjects' 95 % SI intervals cover their true SI "
            f"{_pct([a['subjects'] for a in asym])}; population SI interval covers the "
            f"population mean SI {_pct([a['population'] for a in asym])}"
        )


def real_export(path: str, workers: int, seed: int) -> None:
    """The prone -> sitting effect on a real export, per level and side."""
    from bayesmuscle.export import analyze_export

    taps = read_device_export(path)
    taps = taps[taps["pattern"].str.contains("Prone|Sit\\.", regex=True)]
    cond = condition_summaries(taps, quantities=list(TRUTH))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        analysis = analyze_export(
            taps, pair_by="pattern", reference="Prone", loaded="Sit.", workers=workers, rng=seed
        )
    t_pairs = time.perf_counter() - t0
    eff = population_effects(
        cond,
        reference="Prone",
        loaded="Sit.",
        pairs=analysis.pairs,
        quantities=[*TRUTH, "Pi_T", "r_alpha"],
        rng=seed,
    )
    print(f"{len(analysis.pairs)} pairs (joint model) in {t_pairs:.0f} s with {workers} worker(s)")
    print(
        "| level | side | quantity | n | mean change [95 % HDI] | ratio [95 % HDI] | "
        "between-subject sd [95 % HDI] | P(increase) | paired t: mean [95 % CI], p |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")

    def f(x, d):
        return f"{x:.{d}f}"

    for r in eff.rows:
        d = {"F_hz": 2, "S_n_per_m": 0, "D": 3}.get(r.quantity, 3)
        m, s, ratio, c = (
            r.change.mean_summary(),
            r.change.between_sd_summary(),
            r.ratio_summary(),
            r.classical,
        )
        rt = (
            "–"
            if ratio is None
            else (f"{ratio.mean:.3f} [{ratio.hdi_low:.3f}, {ratio.hdi_high:.3f}]")
        )
        print(
            f"| {r.keys['reference_pattern'].replace('F. TLB Prone ', '')} | "
            f"{r.keys['side']} | {r.quantity} | {r.change.n_subjects} | "
            f"{f(m.mean, d)} [{f(m.hdi_low, d)}, {f(m.hdi_high, d)}] | {rt} | "
            f"{f(s.mean, d)} [{f(s.hdi_low, d)}, {f(s.hdi_high, d)}] | "
            f"{r.change.p_increase:.3f} | {f(c.mean, d)} [{f(c.ci95_low, d)}, "
            f"{f(c.ci95_high, d)}], {c.p_value:.1e} |"
        )
    for r in eff.rows:
        if r.notes:
            print(
                f"note {r.keys['reference_pattern']} {r.keys['side']} {r.quantity}: "
                + "; ".join(r.notes)
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cohorts", type=int, default=200, help="cohorts per scenario (200)")
    parser.add_argument("--subjects", type=int, default=27, help="subjects per cohort (27)")
    parser.add_argument("--scenario", choices=SCENARIOS, nargs="+", default=list(SCENARIOS))
    parser.add_argument("--seed", type=int, default=0, help="base seed (0)")
    parser.add_argument("--export", metavar="CSV", help="analyse this real export instead")
    parser.add_argument("--workers", type=int, default=1, help="processes of --export (1)")
    parser.add_argument(
        "--via",
        choices=("summaries", "export"),
        default="summaries",
        help="condition posteriors of condition_summaries (default) or of analyze_export "
        "(fit=False), as the command line's --population --device-only",
    )
    args = parser.parse_args()
    load = os.getloadavg()
    print(
        f"bench_population  {date.today().isoformat()}  {platform.machine()}  "
        f"nproc {os.cpu_count()}  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    if args.export:
        real_export(args.export, args.workers, args.seed)
        return
    for kind in args.scenario:
        k = SCENARIOS.index(kind)
        n_subj = 8 if kind == "small" else args.subjects
        n_coh = max(args.cohorts // 2, 1) if kind == "heavy" else args.cohorts
        t0 = time.perf_counter()
        results = [
            one_cohort(args.seed * 100_000 + 10_000 * k + c, kind, n_subj, args.via)
            for c in range(n_coh)
        ]
        report(kind, results, n_subj, time.perf_counter() - t0)


if __name__ == "__main__":
    main()
