"""``bayesmuscle myoton --population`` / ``--pair-by side`` end to end on simulated exports.

Each cohort is written as a device export (:func:`bayesmuscle.population.simulate.
simulate_cohort_export`) and analysed through :func:`bayesmuscle.cli.main` as a user
would; the population mean change is checked against scipy's paired t test of the
same subjects' condition means.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from scipy import stats

from bayesmuscle.cli import main
from bayesmuscle.population.simulate import TRUTH, QuantityTruth, simulate_cohort_export

SUMMARY_KEYS = {"mean", "sd", "hdi95"}
ROW_KEYS = {
    "reference_pattern",
    "loaded_pattern",
    "side",
    "quantity",
    "mean_change",
    "ratio",
    "between_subject_sd",
    "p_increase",
    "n_subjects",
    "subjects",
    "classical",
}
#: HDI width / paired t CI width: the uniform prior on the between-subject sd costs one
#: degree of freedom (t_{n-2} against t_{n-1}) and the within-subject sds add a little;
#: with 10 subjects the ratio is about 1.05-1.15.
WIDTH_FACTOR = (0.9, 1.35)


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _pop(path, *extra, reference="Prone", loaded="Sit."):
    """argv of a device-only population analysis."""
    return [
        "myoton",
        path,
        "--reference",
        reference,
        "--loaded",
        loaded,
        "--population",
        "--device-only",
        *extra,
    ]


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    path = tmp_path_factory.mktemp("cohort") / "export.csv"
    truth = simulate_cohort_export(path, 10, rng=3)
    return path, truth


def _paired(conditions, side, quantity):
    """Per-subject condition means (reference, loaded) of one side, by subject."""
    ref, load = {}, {}
    for c in conditions:
        if c["side"] != side:
            continue
        target = ref if "Prone" in c["pattern"] else load
        target[c["subject"]] = c[f"{quantity}_mean"]
    subjects = sorted(ref)
    return np.array([ref[s] for s in subjects]), np.array([load[s] for s in subjects])


def test_population_json_agrees_with_paired_t(cohort, tmp_path):
    path, _ = cohort
    code, out, err = _run(
        [
            "myoton",
            path,
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--population",
            "--device-only",
            "--quantities",
            "F_hz",
            "S_n_per_m",
            "D",
            "--plot",
            tmp_path / "overview.png",
            "--json",
        ]
    )
    assert code == 0, err
    d = json.loads(out)
    rows = d["population"]
    assert {(r["side"], r["quantity"]) for r in rows} >= {
        (s, q) for s in ("Left", "Right") for q in ("F_hz", "S_n_per_m", "D")
    }
    assert (tmp_path / "overview.png").stat().st_size > 1000
    for r in rows:
        assert set(r) >= ROW_KEYS
        for k in ("mean_change", "ratio", "between_subject_sd"):
            assert set(r[k]) == SUMMARY_KEYS
        assert r["reference_pattern"] == "F. TLB Prone L2-3"
        assert r["loaded_pattern"] == "F. TLB Sit. L2-3"
        assert r["n_subjects"] == 10
        assert len(r["subjects"]) == 10
        assert all(set(s["shrunken"]) == SUMMARY_KEYS for s in r["subjects"])
        if r["quantity"] not in TRUTH:
            continue
        ref, load = _paired(d["conditions"], r["side"], r["quantity"])
        t = stats.ttest_rel(load, ref)
        ci = t.confidence_interval(0.95)
        est = float(np.mean(load - ref))
        lo, hi = r["mean_change"]["hdi95"]
        assert lo <= est <= hi
        width = (hi - lo) / (ci.high - ci.low)
        assert WIDTH_FACTOR[0] <= width <= WIDTH_FACTOR[1], (r["quantity"], width)
        assert r["classical"]["mean"] == pytest.approx(est, rel=1e-9, abs=1e-12)


def test_population_table_and_covariates(cohort, tmp_path):
    path, _ = cohort
    code, out, err = _run(
        [
            "myoton",
            path,
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--population",
            "--device-only",
            "--covariates",
            "gender",
            "bmi",
            "--quantities",
            "F_hz",
            "--figures",
            tmp_path / "figs",
        ]
    )
    assert code == 0, err
    assert "Population effects" in out
    assert "paired t" in out
    assert "coefficient of gender[Male]" in out
    assert "coefficient of bmi" in out
    names = sorted(p.stem.split("_")[0] for p in (tmp_path / "figs").glob("*.png"))
    assert names == ["densities", "densities", "forest", "forest", "overview"]


def test_population_recovers_a_known_change(tmp_path):
    """A large cohort with small between-subject sd: the HDI covers the true mean."""
    path = tmp_path / "e.csv"
    truth = {**TRUTH, "F_hz": QuantityTruth(14.0, 2.0, 4.0, 1.0, 0.3, 1)}
    simulate_cohort_export(path, 30, truth=truth, sides=("Left",), rng=11)
    code, out, err = _run(_pop(path, "--quantities", "F_hz", "--json"))
    assert code == 0, err
    (row,) = [r for r in json.loads(out)["population"] if r["quantity"] == "F_hz"]
    lo, hi = row["mean_change"]["hdi95"]
    assert lo <= 4.0 <= hi
    lo, hi = row["between_subject_sd"]["hdi95"]
    assert lo <= 1.0 <= hi


def test_no_pairs_is_a_clear_error_with_a_hint(cohort):
    path, _ = cohort
    code, out, err = _run(_pop(path, "--json", loaded="Sitting"))
    assert code == 2
    e = json.loads(out)["error"]
    assert "did you mean 'F. TLB Sit. L2-3'" in e["problem"]
    assert "Traceback" not in err


def test_no_reference_state_or_pattern(cohort):
    path, _ = cohort
    code, _, err = _run(_pop(path, reference="Pron."))
    assert code == 2
    assert "Prone" in err  # the closest name


def test_population_needs_reference_and_loaded(cohort):
    path, _ = cohort
    code, _, err = _run(["myoton", path, "--population", "--device-only"])
    assert code == 2
    assert "--reference" in err


def test_study_options_without_population_are_refused(cohort, tmp_path):
    path, _ = cohort
    code, _, err = _run(["myoton", path, "--device-only", "--covariates", "bmi"])
    assert code == 2
    assert "--covariates" in err


def test_pair_by_side(cohort, tmp_path):
    path, truth = cohort
    code, out, err = _run(
        [
            "myoton",
            path,
            "--pair-by",
            "side",
            "--band",
            "5",
            "--json",
            "--quantities",
            "F_hz",
            "--figures",
            tmp_path / "figs",
        ]
    )
    assert code == 0, err
    d = json.loads(out)
    rows = [r for r in d["asymmetry"] if r["quantity"] == "F_hz"]
    assert len(rows) == 2  # prone and sitting
    for r in rows:
        assert r["band_percent"] == 5.0
        assert set(r["population_si"]) == SUMMARY_KEYS
        assert r["n_subjects"] == 10
        assert sum(r["flags"].values()) == 10
        for s in r["subjects"]:
            assert s["flag"] in {"within", "outside", "uncertain"}
            lo, hi = s["si"]["hdi95"]
            # the F taps have sd 0.3 Hz on ~14-20 Hz: the SI interval is a few % wide
            assert hi - lo < 10.0
    # the simulated SI is exact at the reference level (the sides' changes differ)
    (prone,) = [r for r in rows if "Prone" in r["pattern"]]
    covered = np.mean(
        [
            s["si"]["hdi95"][0] <= truth["si"][s["subject"]] <= s["si"]["hdi95"][1]
            for s in prone["subjects"]
        ]
    )
    assert covered >= 0.7  # 10 subjects at 95 %: P(< 0.7) ~ 0.1 %
    assert len(list((tmp_path / "figs").glob("asymmetry_*.png"))) >= 2


def test_pair_by_side_table_and_refusals(cohort):
    path, _ = cohort
    code, out, err = _run(["myoton", path, "--pair-by", "side", "--quantities", "D"])
    assert code == 0, err
    assert "Asymmetry" in out
    assert "band ±10 %" in out
    code, _, err = _run(["myoton", path, "--pair-by", "side", "--reference", "Prone"])
    assert code == 2
    assert "--pair-by side" in err
    code, _, err = _run(["myoton", path, "--pair-by", "side", "--band", "-3"])
    assert code == 2
    assert "band" in err


def test_parser_constants_match_the_analysis():
    from bayesmuscle.cli import population as cli_pop
    from bayesmuscle.population import asymmetry, cohort, quantities

    assert cli_pop.COVARIATES == cohort.COVARIATES
    assert cli_pop.BAND_PERCENT == asymmetry.BAND_PERCENT
    assert set(cli_pop.QUANTITIES) == set(quantities.CONDITION_QUANTITIES) | set(
        quantities.PAIR_QUANTITIES
    )
    assert cli_pop.COND_QUANTITIES == quantities.CONDITION_QUANTITIES


# ---------------------------------------------------------------------------
# from the store: db population and the report
# ---------------------------------------------------------------------------

NS = "{http://www.w3.org/1999/xhtml}"


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with two visits (19 and 26 March) of 8 subjects, device conditions only."""
    folder = tmp_path_factory.mktemp("store")
    db = folder / "s.sqlite"
    assert _run(["db", "init", db])[0] == 0
    for k, day in enumerate(("19/03/2026", "26/03/2026")):
        path = folder / f"visit{k}.csv"
        simulate_cohort_export(path, 8, date=day, rng=20 + k)
        code, _, err = _run(["myoton", path, "--device-only", "--db", db])
        assert code == 0, err
    return db


def test_db_population_from_the_store(stored, tmp_path):
    code, out, err = _run(
        [
            "db",
            "population",
            "--db",
            stored,
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--quantities",
            "F_hz",
            "D",
            "--plot",
            tmp_path / "o.png",
            "--json",
        ]
    )
    assert code == 0, err
    d = json.loads(out)
    assert d["n_conditions"] == 2 * 8 * 4
    rows = d["population"]
    assert {(r["side"], r["quantity"]) for r in rows} == {
        (s, q) for s in ("Left", "Right") for q in ("F_hz", "D")
    }
    for r in rows:
        assert r["n_subjects"] == 8
        assert set(r["mean_change"]) == SUMMARY_KEYS
        assert any("first date used" in n for n in r["notes"])
    assert (tmp_path / "o.png").stat().st_size > 1000


def test_db_population_matches_myoton_on_the_same_visit(stored, tmp_path):
    """The first visit's population effect is the same from the store and the export."""
    path = tmp_path / "v.csv"
    simulate_cohort_export(path, 8, date="19/03/2026", rng=20)
    argv = ["--reference", "Prone", "--loaded", "Sit.", "--quantities", "F_hz", "--json"]
    code, out, err = _run(["db", "population", "--db", stored, *argv])
    assert code == 0, err
    code2, out2, err2 = _run(["myoton", path, "--population", "--device-only", *argv])
    assert code2 == 0, err2
    a = {r["side"]: r for r in json.loads(out)["population"]}
    b = {r["side"]: r for r in json.loads(out2)["population"]}
    for side in ("Left", "Right"):
        assert a[side]["classical"]["mean"] == pytest.approx(b[side]["classical"]["mean"])
        assert a[side]["mean_change"]["mean"] == pytest.approx(
            b[side]["mean_change"]["mean"], abs=0.05 * b[side]["mean_change"]["sd"]
        )


def test_db_population_covariates_from_an_export(stored):
    folder = stored.parent
    code, out, err = _run(
        [
            "db",
            "population",
            "--db",
            stored,
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--quantities",
            "F_hz",
            "--covariates",
            "gender",
            "--info",
            folder / "visit0.csv",
            "--json",
        ]
    )
    assert code == 0, err
    for r in json.loads(out)["population"]:
        assert [c["name"] for c in r["covariates"]] == ["gender[Male]"]
    code, _, err = _run(
        [
            "db",
            "population",
            "--db",
            stored,
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--covariates",
            "bmi",
        ]
    )
    assert code == 2
    assert "--info" in err


def test_db_population_side_and_errors(stored):
    code, out, err = _run(
        ["db", "population", "--db", stored, "--pair-by", "side", "--quantities", "F_hz"]
    )
    assert code == 0, err
    assert "Asymmetry" in out
    code, _, err = _run(["db", "population", "--db", stored, "--reference", "Prone"])
    assert code == 2
    assert "--loaded" in err
    code, out, _ = _run(
        ["db", "population", "--db", stored, "--reference", "Prone", "--loaded", "Sat", "--json"]
    )
    assert code == 2
    assert "did you mean 'F. TLB Sit. L2-3'" in json.loads(out)["error"]["problem"]
    code, _, err = _run(
        [
            "db",
            "population",
            "--db",
            stored,
            "--reference",
            "Prone",
            "--loaded",
            "Sit.",
            "--subject",
            "S99",
        ]
    )
    assert code == 2
    assert "S99" in err


def test_report_html_is_strict_html5_with_figures_and_tables(stored, tmp_path):
    html5lib = pytest.importorskip("html5lib")
    out_html, out_xlsx = tmp_path / "S01.html", tmp_path / "S01.xlsx"
    code, out, err = _run(
        [
            "report",
            "--db",
            stored,
            "--subject",
            "S01",
            "--out",
            out_html,
            "--xlsx",
            out_xlsx,
            "--json",
        ]
    )
    assert code == 0, err
    d = json.loads(out)
    assert len(d["sites"]) == 4  # prone and sitting, both sides
    assert any("since 19 March 2026" in c["sentence"] for c in d["changes"])
    assert all("MDC" in c["sentence"] for c in d["changes"])
    text = out_html.read_text(encoding="utf-8")
    doc = html5lib.HTMLParser(strict=True).parse(text)  # raises on any parse error
    imgs = doc.findall(f".//{NS}img")
    assert len(imgs) >= 4  # one history figure per site
    assert all(i.get("src").startswith("data:image/png;base64,") for i in imgs)
    captions = [t.find(f"{NS}caption").text for t in doc.findall(f".//{NS}table")]
    assert "Latest changes" in captions
    assert any(c.startswith("Device parameters") for c in captions)
    assert any(c.startswith("History of F") for c in captions)
    assert "http://" not in text.replace("http://www.w3.org", "")  # self-contained
    assert out_xlsx.stat().st_size > 1000


def test_report_errors(stored, tmp_path):
    code, _, err = _run(
        ["report", "--db", stored, "--subject", "S1", "--out", tmp_path / "r.html"]
    )
    assert code == 2
    assert "S01" in err  # the close match
    code, _, err = _run(
        ["report", "--db", stored, "--subject", "S01", "--out", tmp_path / "r.pdf"]
    )
    assert code == 2
    assert "--out" in err
    code, _, err = _run(
        [
            "report",
            "--db",
            stored,
            "--subject",
            "S01",
            "--out",
            tmp_path / "r.html",
            "--activation",
            "1",
            "0",
        ]
    )
    assert code == 2
    assert "--fatigue-muscle" in err
