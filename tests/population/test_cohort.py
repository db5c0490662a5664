"""Population effects of a condition across a cohort: pairing, summaries, covariates, JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bayesmuscle.errors import InputError
from bayesmuscle.population import (
    condition_summaries,
    population_effects,
    subject_info,
)
from bayesmuscle.recording import read_device_export

EXPORT = Path(__file__).resolve().parents[2] / "data" / "myoton_export_anon.csv"
SUMMARY_KEYS = {"mean", "sd", "hdi95"}
#: Posterior mean vs classical mean with tiny within-subject sds (MC error of 4000 draws).
MEAN_ATOL_SE = 0.15


def _cohort(n=20, change=6.0, tau=2.0, sd=0.05, rng=0, gender_effect=0.0, two_dates=()):
    """A conditions table: each subject Prone and Sit. on one site, both sides."""
    gen = np.random.default_rng(rng)
    rows, info = [], []
    for i in range(n):
        subject = f"S{i + 1:02d}"
        male = i % 2
        for side in ("Left", "Right"):
            ref = gen.normal(15.0, 2.0)
            delta = change + gender_effect * (male - 0.5) + tau * gen.standard_normal()
            dates = ["2026-03-01", "2026-03-08"] if subject in two_dates else ["2026-03-01"]
            for date in dates:
                for pattern, value in (("TLB Prone L2", ref), ("TLB Sit. L2", ref + delta)):
                    rows.append(
                        {
                            "subject": subject,
                            "object": "Lumbar",
                            "location": "Central",
                            "side": side,
                            "state": "Relaxed",
                            "pattern": pattern,
                            "date": date,
                            "F_hz_posterior_mean": value,
                            "F_hz_posterior_sd": sd,
                            "D_posterior_mean": 1.2 - 0.02 * (value - 15),
                            "D_posterior_sd": 0.01,
                        }
                    )
        info.append(
            {
                "subject": subject,
                "gender": "Male" if male else "Female",
                "bmi": 20 + i * 0.3,
                "dominant_side": "R" if i % 3 else "L",
            }
        )
    return pd.DataFrame(rows), pd.DataFrame(info).set_index("subject")


def test_rows_agree_with_paired_t_test():
    cond, _ = _cohort()
    eff = population_effects(cond, reference="Prone", loaded="Sit.", rng=1)
    assert [(r.keys["side"], r.quantity) for r in eff.rows] == [
        ("Left", "F_hz"),
        ("Left", "D"),
        ("Right", "F_hz"),
        ("Right", "D"),
    ]
    row = eff.rows[0]
    left = cond[cond["side"] == "Left"].pivot(
        index="subject", columns="pattern", values="F_hz_posterior_mean"
    )
    t = stats.ttest_rel(left["TLB Sit. L2"], left["TLB Prone L2"])
    ci = t.confidence_interval()
    est = float((left["TLB Sit. L2"] - left["TLB Prone L2"]).mean())
    s = row.change.mean_summary()
    assert s.hdi_low < est < s.hdi_high
    se = (ci.high - ci.low) / (2 * stats.t.ppf(0.975, t.df))
    assert abs(s.mean - est) < MEAN_ATOL_SE * se
    assert row.classical.p_value == pytest.approx(t.pvalue)
    ratio = (left["TLB Sit. L2"] / left["TLB Prone L2"]).to_numpy()
    gm = math.exp(np.mean(np.log(ratio)))
    r = row.ratio_summary()
    assert r.hdi_low < gm < r.hdi_high


def test_json_row_has_the_contract():
    cond, _ = _cohort(n=8)
    eff = population_effects(cond, reference="Prone", loaded="Sit.", quantities=["F_hz"], rng=1)
    rows = json.loads(json.dumps(eff.to_dict()))
    assert len(rows) == 2
    row = rows[0]
    for key in (
        "reference_pattern",
        "loaded_pattern",
        "side",
        "quantity",
        "mean_change",
        "ratio",
        "between_subject_sd",
        "p_increase",
        "n_subjects",
    ):
        assert key in row
    for key in ("mean_change", "ratio", "between_subject_sd"):
        assert set(row[key]) == SUMMARY_KEYS
    assert row["reference_pattern"] == "TLB Prone L2"
    assert row["loaded_pattern"] == "TLB Sit. L2"
    assert row["n_subjects"] == 8
    assert row["unit"] == "Hz"
    assert row["p_increase"] > 0.99
    assert len(row["subjects"]) == 8 and set(row["subjects"][0]["shrunken"]) == SUMMARY_KEYS
    assert "ttest" not in row and set(row["classical"]) >= {"mean", "ci95", "p_value", "ratio"}
    table = eff.summary()
    assert {"mean_change_mean", "ratio_hdi95_low", "classical_p"} <= set(table.columns)


def test_rows_do_not_depend_on_other_rows():
    cond, _ = _cohort(n=8)
    both = population_effects(cond, reference="Prone", loaded="Sit.", rng=3)
    one = population_effects(
        cond[cond["side"] == "Right"], reference="Prone", loaded="Sit.", quantities=["D"], rng=3
    )
    a = next(r for r in both.rows if r.keys["side"] == "Right" and r.quantity == "D")
    assert np.array_equal(a.change.mean, one.rows[0].change.mean)


def test_first_date_only_and_noted():
    cond, _ = _cohort(n=6, two_dates=("S02", "S05"))
    eff = population_effects(cond, reference="Prone", loaded="Sit.", quantities=["F_hz"], rng=0)
    row = eff.rows[0]
    assert row.change.n_subjects == 6
    assert any("2 later-date" in n for n in row.notes)


def test_covariates_recover_a_gender_effect():
    cond, info = _cohort(n=30, tau=1.0, gender_effect=4.0, rng=5)
    eff = population_effects(
        cond,
        reference="Prone",
        loaded="Sit.",
        quantities=["F_hz"],
        covariates=("gender", "bmi", "dominant_side"),
        info=info,
        rng=2,
    )
    row = eff.rows[0]
    assert row.change.covariates == ("gender[Male]", "bmi", "measured_side_dominant")
    g = row.change.coefficient_summaries()["gender[Male]"]
    assert g.hdi_low < 4.0 < g.hdi_high
    assert g.hdi_low > 0
    d = row.to_dict()
    assert d["covariates"][0]["name"] == "gender[Male]"
    assert set(d["covariates"][0]["coefficient"]) == SUMMARY_KEYS


def test_constant_covariate_is_left_out_with_a_note():
    cond, info = _cohort(n=8)
    info["gender"] = "Female"
    eff = population_effects(
        cond,
        reference="Prone",
        loaded="Sit.",
        quantities=["F_hz"],
        covariates=("gender",),
        info=info,
        rng=0,
    )
    assert eff.rows[0].change.covariates == ()
    assert any("gender left out" in n for n in eff.rows[0].notes)
    with pytest.raises(InputError, match="unknown covariate"):
        population_effects(cond, reference="Prone", loaded="Sit.", covariates=("age",), info=info)


def test_implausible_or_missing_covariates():
    cond, info = _cohort(n=10)
    info.loc["S03", "bmi"] = 351.1  # Height and Weight swapped in the export
    eff = population_effects(
        cond,
        reference="Prone",
        loaded="Sit.",
        quantities=["F_hz"],
        covariates=("bmi",),
        info=info,
        rng=0,
    )
    row = eff.rows[0]
    assert row.change.n_subjects == 9 and "S03" not in row.change.subjects
    assert any("S03 left out" in n and "implausible" in n for n in row.notes)
    info["bmi"] = np.nan
    info.loc["S01", "bmi"] = 22.0
    eff = population_effects(
        cond,
        reference="Prone",
        loaded="Sit.",
        quantities=["F_hz"],
        covariates=("bmi",),
        info=info,
        rng=0,
    )
    assert eff.rows[0].change.n_subjects == 10 and eff.rows[0].change.covariates == ()
    assert any("bmi left out: unusable for 9 of 10" in n for n in eff.rows[0].notes)


def test_too_few_subjects_are_skipped():
    cond, _ = _cohort(n=3)
    eff = population_effects(cond, reference="Prone", loaded="Sit.", rng=0)
    assert eff.rows == ()
    assert eff.skipped[0]["reason"] == "fewer than 4 subjects"


def test_pair_quantities_from_a_pairs_table():
    gen = np.random.default_rng(2)
    n = 10
    pi_t = gen.normal(1.5, 0.4, n)
    r_alpha = gen.normal(1.2, 0.1, n)
    pairs = pd.DataFrame(
        {
            "subject": [f"S{i}" for i in range(n)],
            "object": "Lumbar",
            "location": "Central",
            "side": "Left",
            "reference_state": "Relaxed",
            "reference_pattern": "TLB Prone L2",
            "loaded_state": "Relaxed",
            "loaded_pattern": "TLB Sit. L2",
            "Pi_T_mean": pi_t,
            "Pi_T_sd": 0.01,
            "r_alpha_mean": r_alpha,
            "r_alpha_sd": 0.01,
        }
    )
    cond, _ = _cohort(n=4)
    eff = population_effects(
        cond, reference="Prone", loaded="Sit.", pairs=pairs, quantities=["Pi_T", "r_alpha"], rng=0
    )
    by_q = {r.quantity: r for r in eff.rows}
    assert by_q["Pi_T"].classical.mean == pytest.approx(pi_t.mean())
    assert by_q["r_alpha"].classical.mean == pytest.approx(r_alpha.mean() - 1.0)
    gm = math.exp(np.mean(np.log(1 + pi_t)))
    r = by_q["Pi_T"].ratio_summary()
    assert r.hdi_low < gm < r.hdi_high
    assert "1 + Π_T" in by_q["Pi_T"].to_dict()["definition"]


def test_missing_posterior_columns_are_an_input_error():
    cond, _ = _cohort(n=5)
    with pytest.raises(InputError, match="no posterior of S_n_per_m"):
        population_effects(cond, reference="Prone", loaded="Sit.", quantities=["S_n_per_m"])
    with pytest.raises(InputError, match="no posterior of Pi_T"):
        population_effects(cond, reference="Prone", loaded="Sit.", quantities=["Pi_T"])


def test_bundled_export_summaries_and_subjects():
    taps = read_device_export(EXPORT)
    cond = condition_summaries(taps, quantities=["F_hz"])
    one = taps[
        (taps["subject"] == "S01")
        & (taps["pattern"] == "F. TLB Prone L2-3")
        & (taps["side"] == "Left")
    ]["F_hz"].to_numpy()
    row = cond[
        (cond["subject"] == "S01")
        & (cond["pattern"] == "F. TLB Prone L2-3")
        & (cond["side"] == "Left")
    ].iloc[0]
    n = one.size
    assert row["F_hz_posterior_mean"] == pytest.approx(one.mean())
    assert row["F_hz_mean"] == pytest.approx(one.mean())
    assert row["F_hz_sd"] == pytest.approx(one.std(ddof=1))
    assert row["F_hz_posterior_sd"] == pytest.approx(
        one.std(ddof=1) / math.sqrt(n) * math.sqrt((n - 1) / (n - 3))
    )
    assert row["date"] == "2026-03-09"
    info = subject_info(taps)
    assert info.loc["S02", "bmi"] == pytest.approx(22.6)
    assert set(info["dominant_side"]) <= {"L", "R"}
    assert set(info["gender"]) == {"Female", "Male"}


def test_ratio_of_a_few_subjects_stays_finite():
    """With 4 subjects the mean log ratio has t_2 tails; the ratio is e^E[mu], not E[e^mu]."""
    cond, _ = _cohort(n=4, change=6.0, tau=6.0, rng=8)
    eff = population_effects(cond, reference="Prone", loaded="Sit.", quantities=["F_hz"], rng=2)
    for row in eff.rows:
        r = row.ratio_summary()
        mu = row.log_ratio.mean_summary()
        assert r.mean == pytest.approx(math.exp(mu.mean))
        assert r.hdi_low == pytest.approx(math.exp(mu.hdi_low))
        assert r.hdi_low < r.mean < r.hdi_high < 10.0
        assert math.isfinite(r.sd)
