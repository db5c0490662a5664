"""The device-export path on the bundled real export."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from bayesmuscle.export import analyze_export, find_pairs, shared_alpha_check
from bayesmuscle.inference.sampling import SamplerConfig
from bayesmuscle.recording import read_device_export

EXPORT = Path(__file__).resolve().parents[1] / "data" / "myoton_export_anon.csv"
DEVICE_RTOL = 0.02  # posterior mean of beta/f within 2 % of the taps' mean (10 taps, CV < 10 %)


@pytest.fixture(scope="module")
def export_df():
    return read_device_export(EXPORT)


@pytest.fixture(scope="module")
def s04(export_df):
    return analyze_export(
        export_df,
        pair_by="pattern",
        reference="Prone",
        loaded="Sit.",
        rng=4,
        select=lambda d: d[d["subject"] == "S04"],
    )


def test_pairs_by_pattern_on_the_bundled_export(export_df):
    pairs = find_pairs(export_df, "pattern", "Prone", "Sit.")
    first_visit = [p for p in pairs if "(3)" not in p[0][5]]
    assert len(first_visit) == 108  # 27 subjects x 2 sides x 2 levels (the bundled export's count)
    for ref, load in pairs:
        assert ref[:4] == load[:4]
        assert load[5] == ref[5].replace("Prone", "Sit.")
    with pytest.raises(InputError, match="reference and a different loaded"):
        find_pairs(export_df, "pattern", "Prone", None)


def test_condition_posteriors_agree_with_device_averages(s04):
    c = s04.conditions
    assert len(c) == 8  # S04: 2 sides x {Prone, Sit.} x {L2-3, L4-5}
    assert np.allclose(c["beta_mean"], c["D_mean"], rtol=DEVICE_RTOL)
    assert np.allclose(c["f_hz_mean"], c["F_mean"], rtol=DEVICE_RTOL)
    assert (c["beta_hdi95_low"] < c["beta_mean"]).all()
    assert c["converged"].all()
    # Pi_d only for the reference (prone) conditions
    assert c.loc[c["role"] == "loaded", "Pi_d_mean"].isna().all()
    assert c.loc[c["role"] == "reference", "Pi_d_mean"].notna().all()


def test_pairs_report_all_three_readings(s04):
    p = s04.pairs
    assert len(p) == 4
    # Pi_T from decrements agrees with the device-style recipe on the mean decrements
    assert np.allclose(p["Pi_T_decrement_mean"], p["Pi_T_device"], atol=0.15, rtol=0.15)
    check = shared_alpha_check(p)
    assert check["n_pairs"] == 4
    assert check["median_r_alpha"] > 1.0  # sitting raises the decay rate in this subject


def test_cli_json_and_bad_file(tmp_path, capsys):
    code = main(
        [
            "myoton",
            str(EXPORT),
            "--pair-by",
            "pattern",
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--subject",
            "S07",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["model"] == "joint"
    assert {"conditions", "pairs", "shared_alpha"} <= set(out)
    assert {"Pi_T_mean", "Pi_T_hdi95_low", "r_alpha_mean", "Pi_T_decrement_mean"} <= set(
        out["pairs"][0]
    )
    bad = tmp_path / "bad.csv"
    bad.write_text("Subject,Frequency\nS,1\n")
    assert main(["myoton", str(bad)]) == 2
    assert "missing column(s) Decrement" in capsys.readouterr().err


# ------------------------------------------------- sessions, device quantities, drops
QUICK = SamplerConfig(
    n_walkers=16,
    n_ensembles=2,
    n_warmup=40,
    n_steps=80,
    max_steps=80,
    min_ess=0,
    rhat_max=10,
    iat_factor=0,
    progress=False,
)
COLUMNS = (
    "Measurement ID",
    "Measurement time",
    "Iteration",
    "Subject",
    "Pattern",
    "Object",
    "Location",
    "Side",
    "State",
    "Frequency",
    "Stiffness",
    "Decrement",
    "Relaxation",
    "Creep",
)


def _comma(x: float, digits: int) -> str:
    return f"{x:.{digits}f}".replace(".", ",")


def _taps(mid, day, subject, f0, *, pattern="P", side="Left", state="Relaxed", n=4):
    """``n`` taps of one multiscan, F about f0 (values differ in the last digit)."""
    rows = []
    for i in range(n):
        f = f0 + 0.1 * ((i * 7) % 5 - 2)
        rows.append(
            [
                mid,
                day,
                i + 1,
                subject,
                pattern,
                "Biceps",
                "Central",
                side,
                state,
                _comma(f, 1),
                300 + 3 * i,
                _comma(1.1 + 0.01 * i, 2),
                _comma(20 + 0.1 * i, 1),
                _comma(1.5 + 0.01 * i, 2),
            ]
        )
    return rows


def _csv(tmp_path, rows, name="e.csv"):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    w.writerows(rows)
    p = tmp_path / name
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


def test_the_later_visit_is_its_own_condition(tmp_path, capsys):
    rows = _taps(1, "16/03/2026", "S01", 15.0) + _taps(2, "23/03/2026", "S01", 17.0)
    res = analyze_export(_csv(tmp_path, rows), config=QUICK, rng=0)
    c = res.conditions
    assert list(c["date"]) == ["2026-03-16", "2026-03-23"]
    assert list(c["measurement_id"]) == ["1", "2"]
    assert c["F_hz_mean"].tolist() == pytest.approx([15.0, 17.0], abs=0.05)
    # the same condition apart from the date (and id): said so
    res2 = analyze_export(
        _csv(tmp_path, [["1", *r[1:]] for r in rows], "b.csv"), config=QUICK, rng=0
    )
    assert len(res2.conditions) == 2
    assert any("several dates" in n for n in res2.notes)
    assert main(["myoton", str(tmp_path / "b.csv"), "--date", "2026-03-23", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [c["date"] for c in out["conditions"]] == ["2026-03-23"]
    assert {"conditions", "pairs", "shared_alpha", "model", "dropped", "notes"} <= set(out)


def test_a_numpy_integer_seed_gives_the_numbers_of_the_same_int(tmp_path):
    rows = _taps(1, "16/03/2026", "S01", 15.0, n=4)
    path = _csv(tmp_path, rows)
    a = analyze_export(path, config=QUICK, rng=0).conditions
    b = analyze_export(path, config=QUICK, rng=np.int64(0)).conditions
    assert a.equals(b)


def test_device_quantities_have_the_closed_form_posterior(tmp_path):
    from scipy import stats

    rows = _taps(1, "16/03/2026", "S01", 15.0, n=5) + _taps(1, "16/03/2026", "S01", 15.4, n=5)
    res = analyze_export(_csv(tmp_path, rows), config=QUICK, rng=0)
    r = res.conditions.iloc[0]
    assert r.n_taps == 10 and r.n_multiscans == 2
    df = read_device_export(tmp_path / "e.csv")
    f = df["F_hz"].to_numpy()
    ms = np.repeat([0, 1], 5)
    # Student-t posterior of the mean: pooled within-multiscan variance on n - M dof
    sw2 = sum(((f[ms == j] - f[ms == j].mean()) ** 2).sum() for j in (0, 1)) / (10 - 2)
    half = stats.t.ppf(0.975, 8) * np.sqrt(sw2 / 10)
    assert r.F_hz_mean == pytest.approx(f.mean())
    assert r.F_hz_sd == pytest.approx(f.std(ddof=1))
    assert r.F_hz_cv_percent == pytest.approx(100 * f.std(ddof=1) / f.mean())
    assert r.F_hz_posterior_hdi95_low == pytest.approx(f.mean() - half)
    assert r.F_hz_posterior_sd == pytest.approx(np.sqrt(sw2 / 10 * 8 / 6))
    for q in ("S_n_per_m", "D", "R_ms", "C"):
        assert np.isfinite(r[f"{q}_posterior_mean"])


def test_identical_taps_keep_the_rounding_uncertainty():
    from bayesmuscle.reliability.session import session_value

    v = session_value("F_hz", [15.2] * 5)
    assert v.sd == 0 and v.scale == pytest.approx(0.1 / np.sqrt(12 * 5))
    assert v.posterior.hdi_high > 15.2


def test_one_tap_per_condition_is_not_an_empty_success(tmp_path, capsys):
    rows = [*_taps(1, "16/03/2026", "S01", 15.0, n=1), *_taps(1, "16/03/2026", "S02", 15.0, n=1)]
    path = _csv(tmp_path, rows)
    with pytest.raises(InputError, match=r"nothing to analyse.*fewer than 2 taps"):
        analyze_export(path, config=QUICK)
    assert main(["myoton", str(path)]) == 2
    assert "nothing to analyse" in capsys.readouterr().err
    # one good condition: the one-tap condition is listed as dropped, with the reason
    rows += _taps(1, "16/03/2026", "S03", 15.0)
    res = analyze_export(_csv(tmp_path, rows, "m.csv"), config=QUICK, rng=0)
    assert list(res.conditions["subject"]) == ["S03"]
    assert [d["key"]["subject"] for d in res.dropped] == ["S01", "S02"]
    assert "at least 2" in res.dropped[0]["reason"]


def test_pairings_that_match_nothing_name_the_closest(tmp_path, export_df, capsys):
    s04 = export_df[export_df["subject"] == "S04"]
    with pytest.raises(
        InputError,
        match=r"no Pattern 'F. TLB Sit L2-3'.*did you mean "
        r"'F. TLB Sit. L2-3'",
    ):
        analyze_export(s04, pair_by="pattern", reference="Prone", loaded="Sit")
    with pytest.raises(InputError, match=r"no State 'relaxed' \(did you mean 'Relaxed'\?\)"):
        analyze_export(s04, reference="relaxed", loaded="Contracted")
    with pytest.raises(InputError, match="no Pattern contains 'Supine'"):
        analyze_export(s04, pair_by="pattern", reference="Supine", loaded="Sit.")
    code = main(
        [
            "myoton",
            str(EXPORT),
            "--subject",
            "S04",
            "--pair-by",
            "pattern",
            "--reference",
            "Prone",
            "--loaded",
            "Sit",
        ]
    )
    assert code == 2 and "did you mean 'F. TLB Sit. L2-3'" in capsys.readouterr().err


def test_filters_name_what_the_export_has(capsys):
    assert main(["myoton", str(EXPORT), "--subject", "S99"]) == 2
    assert "no subject 'S99'" in capsys.readouterr().err
    assert main(["myoton", str(EXPORT), "--subject", "S04", "--date", "2026-03-10"]) == 2
    assert "it has: 2026-03-19" in capsys.readouterr().err
    assert main(["myoton", str(EXPORT), "--date", "19/03/2026"]) == 2
    assert "YYYY-MM-DD" in capsys.readouterr().err


def test_pairs_are_made_within_a_date(tmp_path):
    rows = []
    for mid, day, f in ((1, "16/03/2026", 15.0), (2, "23/03/2026", 15.5)):
        rows += _taps(mid, day, "S01", f, pattern="Prone")
        rows += _taps(mid, day, "S01", f + 3, pattern="Sit.")
    path = _csv(tmp_path, rows)
    res = analyze_export(
        path, pair_by="pattern", reference="Prone", loaded="Sit.", config=QUICK, rng=1
    )
    p = res.pairs
    assert list(p["date"]) == ["2026-03-16", "2026-03-23"]
    assert p["delta_F_hz_mean"].tolist() == pytest.approx([3.0, 3.0], abs=0.05)
    assert (p["p_loaded_gt_reference_F_hz"] > 0.99).all()
    assert set(res.conditions["role"]) == {"reference", "loaded"}


def test_multiscans_of_the_bundled_export(export_df):
    from bayesmuscle.export import assign_multiscans, condition_keys

    df = assign_multiscans(condition_keys(export_df))
    g = df[(df.subject == "S01") & (df.pattern == "F. TLB Prone L2-3") & (df.side == "Right")]
    assert sorted(g.groupby("multiscan").size().items()) == [(1, 5), (2, 5)]
    # the file's rows 12-16 and 22-26 (right, left, right, left in file order)
    assert list(g[g.multiscan == 2]["row"]) == list(range(22, 27))
