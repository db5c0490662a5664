"""Reliability studies from device exports: designs, rows, the CLI, Bland-Altman."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from bayesmuscle.recording import read_device_export
from bayesmuscle.reliability.design import (
    ROW_KEYS,
    reliability_table,
    sessions_from_export,
)
from bayesmuscle.reliability.simulate import simulate_study, write_export

EXPORT = Path(__file__).resolve().parents[2] / "data" / "myoton_export_anon.csv"
pg = pytest.importorskip("pingouin")
#: Posterior means within this many posterior sds of pingouin on the same session means
#: (ICC(2,1) wider: tests/reliability/test_variance.py, AGREE_SD_ICC2).
AGREE_SD, AGREE_SD_ICC2 = 0.3, 0.8


@pytest.fixture(scope="module")
def retest(tmp_path_factory):
    path = tmp_path_factory.mktemp("retest") / "retest.csv"
    study = simulate_study(20, 2, n_multiscans=2, n_taps=5, rng=7, operators=("Anna", "Ben"))
    write_export(study, path, operator_column=True)
    return path, study


def test_sessions_of_a_test_retest_export(retest):
    path, study = retest
    s = sessions_from_export(read_device_export(path), "date")
    f = s[s["parameter"] == "F_hz"]
    assert len(f) == 40 and set(f["occasion"]) == {1, 2}
    # a session's value is its condition's mean of 10 taps
    df = read_device_export(path)
    one = df[(df["subject"] == "S03") & (df["date"] == study.dates[1].isoformat())]
    row = f[(f["subject"] == "S03") & (f["occasion"] == 2)].iloc[0]
    assert row["value"] == pytest.approx(one["F_hz"].mean())


def test_rows_agree_with_pingouin_on_the_session_means(retest):
    path, _ = retest
    s = sessions_from_export(read_device_export(path), "date")
    table = reliability_table(s, "date", parameters=["F_hz"], rng=1)
    (row,) = table.rows
    f = s[s["parameter"] == "F_hz"]
    icc = pg.intraclass_corr(f, targets="unit", raters="occasion", ratings="value")
    icc = icc.set_index("Type")["ICC"]
    assert abs(row.icc.mean - icc.get("ICC(A,1)", icc.get("ICC2"))) < AGREE_SD_ICC2 * row.icc.sd
    assert abs(row.icc_3_1.mean - icc.get("ICC(C,1)", icc.get("ICC3"))) < (
        AGREE_SD * row.icc_3_1.sd
    )
    assert row.n_subjects == 20 and set(row.to_dict()) == set(ROW_KEYS)


def test_multiscans_of_the_bundled_export():
    df = read_device_export(EXPORT)
    df = df[df["subject"].isin(["S01", "S02", "S03", "S04"])]
    s = sessions_from_export(df, "multiscan")
    f = s[(s["parameter"] == "F_hz") & (s["pattern"] == "F. TLB Prone L2-3")]
    f = f[f["side"] == "Left"]
    assert set(f["occasion"]) == {1, 2} and f["unit"].nunique() == 4  # one visit each
    # a multiscan's known variance: its 5 taps' variance shrunk to the site's, over 5
    assert (f["within_var"] > 0).all() and (f["within_var"] < f["value"].var()).all()
    with pytest.raises(InputError, match=r"one date only.*--by multiscan"):
        sessions_from_export(df, "date")
    with pytest.raises(InputError, match="Operator"):
        sessions_from_export(df, "rater")


def test_pi_t_rows_from_pairs(retest):
    path, _ = retest
    df = read_device_export(path)
    keys = df[["subject", "object", "location", "side", "date", "measurement_id"]]
    pairs = keys.drop_duplicates().assign(
        operator="",
        reference_state="Relaxed",
        reference_pattern="Gastrocnemius",
        Pi_T_mean=lambda d: 1.0 + 0.1 * np.arange(len(d)) % 7,
        Pi_T_sd=0.05,
    )
    s = sessions_from_export(df, "date", pairs=pairs)
    assert (s["parameter"] == "Pi_T").sum() == len(pairs)
    assert s.loc[s["parameter"] == "Pi_T", "within_var"].iloc[0] == pytest.approx(0.0025)


def test_cli_json_rows_and_plot(retest, tmp_path, capsys):
    path, _ = retest
    out_png = tmp_path / "ba.png"
    code = main(
        [
            "reliability",
            str(path),
            "--by",
            "date",
            "--parameter",
            "F_hz",
            "D",
            "--json",
            "--plot",
            str(out_png),
        ]
    )
    rows = json.loads(capsys.readouterr().out)
    assert code == 0 and out_png.stat().st_size > 0
    assert [(r["pattern"], r["side"], r["parameter"]) for r in rows] == [
        ("Gastrocnemius", "Left", "F_hz"),
        ("Gastrocnemius", "Left", "D"),
    ]
    for r in rows:
        assert tuple(r) == ROW_KEYS
        for key in ("icc", "icc_3_1", "sem", "mdc95"):
            assert set(r[key]) == {"mean", "sd", "hdi95"}
        assert r["mdc95"]["mean"] == pytest.approx(1.96 * np.sqrt(2) * r["sem"]["mean"])
    # raters: the operators alternate between the two visits
    assert main(["reliability", str(path), "--by", "rater", "--parameter", "F_hz"]) == 0
    assert "Gastrocnemius" in capsys.readouterr().out


def test_cli_refuses_designs_the_data_do_not_have(capsys):
    assert main(["reliability", str(EXPORT), "--by", "date"]) == 2
    assert "--by multiscan" in capsys.readouterr().err
    assert main(["reliability", str(EXPORT), "--by", "rater"]) == 2
    assert "Operator" in capsys.readouterr().err
    assert main(["reliability"]) == 2
    assert "either an export file or --db" in capsys.readouterr().err
    assert main(["reliability", str(EXPORT), "--plot", "x.txt"]) == 2


def test_cli_multiscan_on_the_bundled_export(capsys):
    code = main(
        [
            "reliability",
            str(EXPORT),
            "--by",
            "multiscan",
            "--subject",
            "S01",
            "S02",
            "S03",
            "--parameter",
            "F_hz",
            "--json",
        ]
    )
    rows = json.loads(capsys.readouterr().out)
    assert code == 0
    sites = {(r["pattern"], r["side"]) for r in rows}
    assert ("F. TLB Prone L2-3", "Left") in sites
    assert all(r["n_subjects"] == 3 for r in rows if r["pattern"] == "F. TLB Prone L2-3")
    assert isinstance(pd.DataFrame(rows), pd.DataFrame)


def test_session_values_are_those_of_each_condition(retest):
    """The vectorised sessions equal session_value of each condition (the one definition)."""
    from bayesmuscle.export import assign_multiscans, condition_keys
    from bayesmuscle.reliability.session import session_value

    path, _ = retest
    df = read_device_export(path)
    s = sessions_from_export(df, "date")
    d = assign_multiscans(condition_keys(df))
    for (subject, date), g in list(d.groupby(["subject", "date"]))[:5]:
        for q in ("F_hz", "D"):
            v = session_value(q, g[q], g["multiscan"], resolution=df.attrs["resolution"][q])
            row = s[(s["subject"] == subject) & (s["date"] == date) & (s["parameter"] == q)]
            assert row["value"].item() == pytest.approx(v.mean)
            assert row["within_var"].item() == pytest.approx(v.within_var)


@pytest.mark.slow
def test_cli_pi_t_rows_from_fitted_pairs(tmp_path, capsys):
    sites = (("TLB Prone", "Left"), ("TLB Sit.", "Left"))
    path = tmp_path / "pairs.csv"
    write_export(simulate_study(3, 2, sites=sites, object_name="Fascia", rng=5), path)
    argv = "--by date --pair-by pattern --reference Prone --loaded Sit. --parameter Pi_T --json"
    code = main(["reliability", str(path), *argv.split()])
    rows = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [(r["pattern"], r["parameter"], r["n_subjects"]) for r in rows] == [
        ("TLB Prone", "Pi_T", 3)
    ]
    assert 0 < rows[0]["icc"]["mean"] < 1
