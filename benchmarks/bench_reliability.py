"""Benchmark of reliability and calibrated change (sessions, ICC/SEM/MDC, db compare).

Simulated test-retest studies are written IN THE DEVICE'S CSV FORMAT
(:func:`bayesmuscle.reliability.simulate.write_export`: MyotonPRO columns, decimal
commas, day-first dates) with known variance components per quantity (subjects'
true values, systematic visit effects, day-to-day variation, multiscan-to-multiscan
variation, tap noise, rounding to the device's resolution), and read back through
the same path users take. Prints

1. coverage of the 95 % intervals of ICC(2,1), ICC(3,1), SEM and MDC95 of every
   device quantity (target 90-98 %), for normal effects and for heavy-tailed ones
   (Student-t, 4 dof: misspecified), ``--by date``;
2. agreement of the posterior means with pingouin's ICC2/ICC3 on the same session
   means (in posterior sds and absolute);
3. ``db compare`` on the store the ``myoton --db`` path fills (40 subjects, two
   visits, 4 of them with a true rise of F of 1.5 MDC95): the false-alarm rate on
   unchanged subjects (flag: the 95 % interval of the change excludes 0, i.e.
   ``max(P(increase), P(decrease)) > 0.975`` at ``--threshold 0``; target <= 5 %) and
   the detection of the true changes (target >= 80 %), with the between-session
   variance estimated from the store (the default), with ``--mdc95`` of a separate
   simulated reliability study (20 unchanged subjects, ``bayesmuscle
   reliability``), with the true MDC95, and without calibration (the posteriors
   alone, the behaviour before the between-session variance); next to them the
   ideal z-test that knows the true noise sd of a difference (sessions and visits),
   the ceiling of any test at the 95 % level;
4. ``--by multiscan`` on the bundled real export (one visit, two multiscans per
   site): the rows of F_hz.

Usage::

    python benchmarks/bench_reliability.py --studies 200 --subjects 20
    python benchmarks/bench_reliability.py --studies 40 --subjects 20 --quick
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from bayesmuscle.recording import read_device_export  # noqa: E402
from bayesmuscle.reliability.design import reliability_table, sessions_from_export  # noqa: E402
from bayesmuscle.reliability.session import DEVICE_QUANTITIES  # noqa: E402
from bayesmuscle.reliability.simulate import simulate_study, write_export  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SITE = ("Gastrocnemius", "Left")
QUANTITIES = ("icc", "icc_3_1", "sem", "mdc95")


def one_study(args):
    """Simulate one study, write and read its export, and check every interval."""
    seed, n_subjects, dof = args
    import pingouin as pg

    study = simulate_study(
        n_subjects, 2, n_multiscans=2, n_taps=5, sites=(SITE,), dof=dof, rng=seed
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "retest.csv"
        write_export(study, path)
        t0 = time.perf_counter()
        df = read_device_export(path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = reliability_table(sessions_from_export(df, "date"), "date", rng=seed)
        seconds = time.perf_counter() - t0
    res = df.attrs["resolution"]
    out = {"seed": seed, "seconds": seconds, "rows": []}
    for row in table.rows:
        q = row.parameter
        t = study.truth[q]
        truth = {
            "icc": study.icc_2_1(SITE, q, res[q]),
            "icc_3_1": t.icc_3_1(2, 5, res[q]),
            "sem": t.sem(2, 5, res[q]),
            "mdc95": t.mdc95(2, 5, res[q]),
        }
        s = table.sessions
        s = s[s["parameter"] == q]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            icc = pg.intraclass_corr(s, targets="unit", raters="occasion", ratings="value")
        icc = icc.set_index("Type")["ICC"]
        pg2 = float(icc.get("ICC(A,1)", icc.get("ICC2")))
        pg3 = float(icc.get("ICC(C,1)", icc.get("ICC3")))
        r = {"parameter": q, "converged": row.components.converged}
        for name in QUANTITIES:
            summ = getattr(row, name)
            r[f"{name}_covered"] = bool(summ.hdi_low <= truth[name] <= summ.hdi_high)
            r[f"{name}_mean"], r[f"{name}_sd"] = summ.mean, summ.sd
        r["pingouin_icc2"], r["pingouin_icc3"] = pg2, pg3
        out["rows"].append(r)
    return out


def coverage_section(n_studies: int, n_subjects: int, dof, workers: int, seed0: int):
    jobs = [(seed0 + i, n_subjects, dof) for i in range(n_studies)]
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            results = list(ex.map(one_study, jobs))
    else:
        results = [one_study(j) for j in jobs]
    wall = time.perf_counter() - t0
    rows = pd.DataFrame([r for res in results for r in res["rows"]])
    cov = rows.groupby("parameter")[[f"{n}_covered" for n in QUANTITIES]].mean() * 100
    cov = cov.reindex(DEVICE_QUANTITIES)
    agree = {}
    for name, pgcol in (("icc", "pingouin_icc2"), ("icc_3_1", "pingouin_icc3")):
        diff = rows[f"{name}_mean"] - rows[pgcol]
        ok = rows[pgcol] > 0.2  # where the ANOVA estimate is not at the boundary
        sd = rows[f"{name}_sd"]
        agree[name] = {
            "median_abs_diff": float(diff[ok].abs().median()),
            "max_abs_diff": float(diff[ok].abs().max()),
            "median_abs_diff_in_sd": float((diff[ok].abs() / sd[ok]).median()),
            "max_abs_diff_in_sd": float((diff[ok].abs() / sd[ok]).max()),
            "share_within_0.3_sd": float((diff[ok].abs() < 0.3 * sd[ok]).mean()),
        }
    return {
        "studies": n_studies,
        "subjects": n_subjects,
        "dof": dof,
        "coverage_percent": cov.round(1).to_dict(orient="index"),
        "pooled_coverage_percent": {
            n: float(rows[f"{n}_covered"].mean() * 100) for n in QUANTITIES
        },
        "agreement_with_pingouin": agree,
        "converged": float(rows["converged"].mean()),
        "seconds_per_study_median": float(np.median([r["seconds"] for r in results])),
        "wall_s": wall,
    }


def compare_study(args):
    """One simulated test-retest store: db compare of F_hz for every subject."""
    seed, n_subjects, n_changed = args
    from dataclasses import replace

    from bayesmuscle import store
    from bayesmuscle.export import analyze_export
    from bayesmuscle.reliability.simulate import DEFAULT_TRUTH

    t = DEFAULT_TRUTH["F_hz"]
    mdc = t.mdc95(2, 5, 0.1)
    # sd of an unchanged subject's difference of visit means: two sessions' errors
    # and the two visits' systematic effects
    ideal_sd = math.sqrt(2 * (t.sem(2, 5, 0.1) ** 2 + t.sd_occasion**2))
    truth = dict(DEFAULT_TRUTH)
    truth["F_hz"] = replace(t, change=1.5 * mdc)
    study = simulate_study(
        n_subjects,
        2,
        n_multiscans=2,
        n_taps=5,
        sites=(SITE,),
        truth=truth,
        changed=range(n_changed),
        rng=seed,
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path, db = Path(tmp) / "retest.csv", Path(tmp) / "cohort.sqlite"
        write_export(study, path)
        # a separate reliability study (20 unchanged subjects, two visits): its MDC95
        reliability = simulate_study(
            20, 2, n_multiscans=2, n_taps=5, sites=(SITE,), rng=seed + 500_000
        )
        write_export(reliability, Path(tmp) / "reliability.csv")
        rel = read_device_export(Path(tmp) / "reliability.csv")
        table = reliability_table(
            sessions_from_export(rel, "date"), "date", parameters=["F_hz"], rng=seed
        )
        study_mdc = table.rows[0].mdc95.mean
        store.init_store(db)
        t0 = time.perf_counter()
        analysis = analyze_export(path, fit=False)
        store.store_export(db, analysis, source=path, seed=None)
        muscle = store.condition_muscle_name(SITE[0], "Central", SITE[0], "Relaxed")
        d0, d1 = (d.isoformat() for d in study.dates)
        for i in range(n_subjects):
            subject = f"S{i + 1:02d}"
            row = {"subject": subject, "changed": subject in study.changed}
            for key, calibrate, given in (
                ("calibrated", True, None),
                ("uncalibrated", False, None),
                ("true_mdc", True, mdc),
                ("study_mdc", True, study_mdc),
            ):
                cmp_ = store.compare_sessions(
                    db,
                    subject,
                    muscle,
                    d0,
                    d1,
                    side="L",
                    quantities=["F_hz"],
                    threshold=0.0,
                    calibrate=calibrate,
                    mdc95=given,
                    rng=seed,
                )
                c = cmp_.changes["F_hz"]
                row[f"{key}_flag"] = bool(max(c.p_increase, c.p_decrease) > 0.975)
                if key == "uncalibrated":  # the ideal z-test: the true noise sd known
                    d = c.to_summary.mean - c.from_summary.mean
                    row["ideal_flag"] = bool(abs(d) > 1.96 * ideal_sd)
                if key == "calibrated":
                    row["exceeds_mdc95"] = bool(c.exceeds_mdc95)
                    row["source"] = c.calibration["source"]
                    row["mdc95_estimate"] = c.mdc95.mean
            rows.append(row)
        seconds = time.perf_counter() - t0
    return {"seed": seed, "rows": rows, "seconds": seconds, "mdc95_true": mdc}


def compare_section(n_studies: int, n_subjects: int, n_changed: int, workers: int, seed0: int):
    jobs = [(seed0 + i, n_subjects, n_changed) for i in range(n_studies)]
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            results = list(ex.map(compare_study, jobs))
    else:
        results = [compare_study(j) for j in jobs]
    rows = pd.DataFrame([r for res in results for r in res["rows"]])
    same, moved = rows[~rows["changed"]], rows[rows["changed"]]
    return {
        "studies": n_studies,
        "subjects": n_subjects,
        "changed_per_study": n_changed,
        "true_change": f"1.5 MDC95 of F_hz (MDC95 {results[0]['mdc95_true']:.3f} Hz)",
        "false_alarm_percent": float(same["calibrated_flag"].mean() * 100),
        "false_alarm_uncalibrated_percent": float(same["uncalibrated_flag"].mean() * 100),
        "detection_percent": float(moved["calibrated_flag"].mean() * 100),
        "detection_uncalibrated_percent": float(moved["uncalibrated_flag"].mean() * 100),
        "false_alarm_ideal_z_percent": float(same["ideal_flag"].mean() * 100),
        "detection_ideal_z_percent": float(moved["ideal_flag"].mean() * 100),
        "false_alarm_true_mdc_percent": float(same["true_mdc_flag"].mean() * 100),
        "detection_true_mdc_percent": float(moved["true_mdc_flag"].mean() * 100),
        "false_alarm_study_mdc_percent": float(same["study_mdc_flag"].mean() * 100),
        "detection_study_mdc_percent": float(moved["study_mdc_flag"].mean() * 100),
        "exceeds_mdc95_unchanged_percent": float(same["exceeds_mdc95"].mean() * 100),
        "exceeds_mdc95_changed_percent": float(moved["exceeds_mdc95"].mean() * 100),
        "between_session_source": rows["source"].value_counts().to_dict(),
        "mdc95_estimate_median": float(rows["mdc95_estimate"].median()),
        "comparisons": {"unchanged": len(same), "changed": len(moved)},
        "seconds_per_study_median": float(np.median([r["seconds"] for r in results])),
        "wall_s": time.perf_counter() - t0,
    }


def bundled_section():
    from bayesmuscle.reliability.design import reliability_table as table_of

    df = read_device_export(ROOT / "data" / "myoton_export_anon.csv")
    t0 = time.perf_counter()
    table = table_of(sessions_from_export(df, "multiscan"), "multiscan", rng=0)
    seconds = time.perf_counter() - t0
    s = table.summary()
    f = s[s["parameter"] == "F_hz"][
        [
            "pattern",
            "side",
            "n_subjects",
            "icc",
            "icc_3_1",
            "sem",
            "mdc95",
            "mdc95_hdi95_low",
            "mdc95_hdi95_high",
        ]
    ]
    return {"rows": len(s), "seconds": seconds, "F_hz": f.round(3).to_dict(orient="records")}


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--studies", type=int, default=200)
    p.add_argument("--subjects", type=int, default=20)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--compare-studies", type=int, default=25)
    p.add_argument("--compare-subjects", type=int, default=40)
    p.add_argument("--changed", type=int, default=4, help="subjects with a true change")
    p.add_argument(
        "--skip", nargs="*", default=[], choices=("coverage", "misspecified", "compare", "bundled")
    )
    p.add_argument("--json", metavar="OUT.json")
    args = p.parse_args()
    report = {
        "load_average": os.getloadavg(),
        "cpus": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    if "coverage" not in args.skip:
        report["coverage"] = coverage_section(
            args.studies, args.subjects, None, args.workers, args.seed
        )
        print(json.dumps(report["coverage"], indent=1))
    if "misspecified" not in args.skip:
        report["misspecified"] = coverage_section(
            args.studies, args.subjects, 4.0, args.workers, args.seed + 10_000
        )
        print(json.dumps(report["misspecified"], indent=1))
    if "compare" not in args.skip:
        report["compare"] = compare_section(
            args.compare_studies,
            args.compare_subjects,
            args.changed,
            args.workers,
            args.seed + 20_000,
        )
        print(json.dumps(report["compare"], indent=1))
    if "bundled" not in args.skip:
        report["bundled_multiscan"] = bundled_section()
        print(json.dumps(report["bundled_multiscan"], indent=1))
    report["load_average_end"] = os.getloadavg()
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
